//! `kanegen frequencies MODEL --modes A,B,C --spin w3 --speeds 0:12:1
//! [--dimensionless] [--hub-ratio R/L] [--axial-acceleration a]
//! [--constant NAME=VALUE] [-o OUT.csv]`: natural frequencies versus spin
//! speed (computed by [`kanegen_engine::campbell`]) and the Campbell
//! diagram, drawn here.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use kanegen_engine::campbell::{Computed, Request, Sweep, compute, summary, write_csv};
use kanegen_engine::output::AtomicFile;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::CliError;

/// Arguments of `kanegen frequencies`.
#[derive(Debug, Clone, clap::Args)]
pub struct FrequenciesArgs {
    /// `cl`, `hdv`, `both` (CL and HDV), or the path of a description file.
    /// The CSV holds this model's rows (both models' for `both`); the
    /// Campbell diagram always shows CL and HDV side by side (and a panel for
    /// a description file).
    pub model: String,
    /// Mode counts per field, in the description's field order (e.g.
    /// `2,6,6` for axial, u2, u3).
    #[arg(long, value_name = "A,B,C", value_delimiter = ',', required = true)]
    pub modes: Vec<usize>,
    /// The spin axis: `w1` (the beam's own axis), `w2` or `w3`.
    #[arg(long, value_name = "AXIS", default_value = "w3")]
    pub spin: String,
    /// Spin speeds `START:END:STEP` (END included), in rad/s, or as the
    /// dimensionless `gamma = w sqrt(rho L^4/EI)` with `--dimensionless`.
    #[arg(long, value_name = "START:END:STEP", default_value = "0:12:1")]
    pub speeds: String,
    /// Read speeds (and `--axial-acceleration`) as dimensionless numbers
    /// (`gamma`, and `rho a L^3 / EI`), write `frequency` in the same
    /// dimensionless units, and plot dimensionless axes. The `dimensionless`
    /// column is always `omega sqrt(rho L^4 / EI)`; `growth_rate` is in 1/s.
    #[arg(long)]
    pub dimensionless: bool,
    /// Hub radius over beam length, `R/L`: the beam's root sits at `R a1`
    /// from the spin axis (the model is re-derived with
    /// `position r = (R + x) * a1;`).
    #[arg(long, value_name = "R/L")]
    pub hub_ratio: Option<f64>,
    /// A constant axial base acceleration `dv1` (m/s^2) added to every
    /// speed; positive compresses the beam (the clamp pushes it).
    #[arg(long, value_name = "A")]
    pub axial_acceleration: Option<f64>,
    /// Output CSV (standard output when omitted), with the columns
    /// `speed,mode,frequency,dimensionless,growth_rate,field,model,stable,damping_ratio`;
    /// `damping_ratio` is `zeta = -Re(s)/|s|` of the mode's eigenvalue `s`
    /// (0 for an undamped mode, negative for a growing one; with damping,
    /// `frequency` is the damped one, `omega sqrt(1 - zeta^2)`). The
    /// Campbell diagram is written next to it, with the extensions `.png`
    /// and `.svg`. A model with a free speed (a hub of inertia `J`, `free
    /// w3 angle theta3;`) is linearized about its steady torque-free spin
    /// (the elastic equilibrium under the centrifugal load, the hub angle
    /// and speed among the perturbations): its rigid-body mode is the first
    /// row of each speed, with `frequency` 0 and `field` the free speed's
    /// name (`w3`); no critical speed is searched.
    #[arg(short, long, value_name = "OUT.csv")]
    pub output: Option<PathBuf>,
    /// Where to write the Campbell diagram (`STEM.png`, `STEM.svg`);
    /// default: the CSV's path without its extension, no plot without `-o`.
    #[arg(long, value_name = "STEM")]
    pub plot: Option<PathBuf>,
    /// Lowest modes per model drawn in the diagram.
    #[arg(long, value_name = "N", default_value_t = 6)]
    pub plot_modes: usize,
    /// Beam length L, m.
    #[arg(long, value_name = "M", default_value_t = 10.0)]
    pub length: f64,
    /// Mass per unit length rho, kg/m.
    #[arg(long, value_name = "KG/M", default_value_t = 1.2)]
    pub mass_per_length: f64,
    /// Axial stiffness EA, N.
    #[arg(long, value_name = "N", default_value_t = 2.8e7)]
    pub ea: f64,
    /// Bending stiffness EI (both EIzz and EIyy), N m^2.
    #[arg(long, value_name = "N M^2", default_value_t = 1.4e4)]
    pub ei: f64,
    /// Set a further constant of a description (repeatable), e.g.
    /// `m_tip=0.5`, or override one of the beam's.
    #[arg(long = "constant", value_name = "NAME=VALUE", value_parser = crate::parse_constant)]
    pub constants: Vec<(String, f64)>,
    /// Modal damping ratio of a field (repeatable), e.g. `u2=0.01`, as a
    /// scene's `[damping]` table gives it: in the field's own elastic modes
    /// at rest. The `damping_ratio` column shows the coupled, stiffened
    /// modes' effective ratios.
    #[arg(long = "damping", value_name = "FIELD=ZETA", value_parser = crate::parse_constant)]
    pub damping: Vec<(String, f64)>,
}

impl FrequenciesArgs {
    /// The library's request.
    fn request(&self) -> Request {
        Request {
            model: self.model.clone(),
            modes: self.modes.clone(),
            spin: self.spin.clone(),
            speeds: self.speeds.clone(),
            dimensionless: self.dimensionless,
            hub_ratio: self.hub_ratio,
            axial_acceleration: self.axial_acceleration,
            length: self.length,
            mass_per_length: self.mass_per_length,
            ea: self.ea,
            ei: self.ei,
            constants: self.constants.clone(),
            damping: self.damping.clone(),
        }
    }
}

/// Run `kanegen frequencies`.
///
/// # Errors
/// Bad arguments, a model that cannot be derived or assembled, an
/// eigen-analysis that fails, or an output that cannot be written.
pub fn run(args: &FrequenciesArgs) -> Result<(), CliError> {
    let request = args.request();
    let c = compute(&request)?;
    match &args.output {
        Some(path) => {
            let mut f = AtomicFile::create(path)
                .map_err(|e| CliError::new(format!("{}: cannot create: {e}", path.display())))?;
            write_csv(&mut f, &c, &request)
                .and_then(|()| f.commit())
                .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))?;
        }
        None => {
            let stdout = std::io::stdout();
            let mut lock = stdout.lock();
            write_csv(&mut lock, &c, &request)
                .map_err(|e| CliError::new(format!("standard output: {e}")))?;
        }
    }
    let stem = args
        .plot
        .clone()
        .or_else(|| args.output.as_ref().map(|p| p.with_extension("")));
    if let Some(stem) = &stem {
        write_plot(&c, args, stem).map_err(CliError::new)?;
    }
    eprint!("{}", summary(&c, &request, stem.as_deref()));
    Ok(())
}

// ---- Campbell diagram ------------------------------------------------------

const FIELD_COLOURS: [RGBColor; 4] = [
    RGBColor(0, 90, 181),
    RGBColor(200, 50, 40),
    RGBColor(20, 140, 60),
    RGBColor(120, 60, 160),
];

/// One curve: dominant field, rank within the field, points.
type Branch = (String, usize, Vec<(f64, f64)>);

/// Curves of one model: per (dominant field, rank within the field), the
/// points `(speed, frequency)`, so that a branch stays one curve when modes
/// of different fields cross.
fn branches(c: &Computed, sweep: &Sweep, args: &FrequenciesArgs) -> Vec<Branch> {
    let fscale = if args.dimensionless { c.scale } else { 1.0 };
    let mut out: Vec<Branch> = Vec::new();
    for (speed, a) in c.speeds.iter().zip(&sweep.analyses) {
        let mut rank: BTreeMap<String, usize> = BTreeMap::new();
        for mode in a.modes.iter().take(args.plot_modes) {
            let field = mode.dominant_field().to_string();
            let r = rank.entry(field.clone()).or_insert(0);
            let point = (*speed, mode.frequency / fscale);
            match out.iter_mut().find(|(f, k, _)| *f == field && k == r) {
                Some((_, _, pts)) => pts.push(point),
                None => out.push((field, *r, vec![point])),
            }
            *r += 1;
        }
    }
    out
}

fn write_plot(c: &Computed, args: &FrequenciesArgs, stem: &Path) -> Result<(), String> {
    // CL and HDV always; a description file's panel too.
    let panels: Vec<usize> = (0..c.sweeps.len()).collect();
    let size = (700 * panels.len() as u32, 560);
    crate::plot::write_drawing(
        &Campbell {
            c,
            args,
            panels: &panels,
        },
        size,
        stem,
    )
}

/// What [`write_plot`] draws.
struct Campbell<'a> {
    c: &'a Computed,
    args: &'a FrequenciesArgs,
    panels: &'a [usize],
}

impl crate::plot::Drawing for Campbell<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self.c, self.args, self.panels)
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    c: &Computed,
    args: &FrequenciesArgs,
    panels: &[usize],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let areas = root.split_evenly((1, panels.len()));
    let x0 = c.speeds.first().copied().unwrap_or(0.0);
    let mut x1 = c.speeds.last().copied().unwrap_or(1.0);
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    // A common frequency axis for the panels.
    let mut ymax: f64 = 0.0;
    let all: Vec<_> = panels
        .iter()
        .map(|&p| branches(c, &c.sweeps[p], args))
        .collect();
    for b in &all {
        for (_, _, pts) in b {
            for (_, y) in pts {
                ymax = ymax.max(*y);
            }
        }
    }
    let ymax = if ymax > 0.0 { ymax * 1.05 } else { 1.0 };
    let axis = ["w1", "w2", "w3"][c.axis];
    let (xdesc, ydesc) = if args.dimensionless {
        (
            format!("spin speed gamma = {axis} sqrt(rho L^4/EI)"),
            "frequency omega sqrt(rho L^4/EI)".to_string(),
        )
    } else {
        (
            format!("spin speed {axis} (rad/s)"),
            "natural frequency (rad/s)".to_string(),
        )
    };
    for ((area, &p), curves) in areas.iter().zip(panels).zip(&all) {
        let sweep = &c.sweeps[p];
        let mut title = format!("{}: Campbell diagram", sweep.label);
        if let Some(r) = args.hub_ratio {
            let _ = write!(title, ", R/L = {r}");
        }
        let mut chart = ChartBuilder::on(area)
            .caption(&title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(46)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, 0.0..ymax)?;
        chart
            .configure_mesh()
            .x_desc(xdesc.as_str())
            .y_desc(ydesc.as_str())
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        // The 1P excitation line (frequency = spin speed).
        let grey = RGBColor(150, 150, 150).stroke_width(1);
        let one_p = vec![(x0, x0), (x1, x1)];
        chart
            .draw_series(DashedLineSeries::new(one_p, 6, 4, grey))?
            .label("1P (frequency = speed)")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], grey));
        let fields: Vec<String> = sweep.analyses[0]
            .layout
            .iter()
            .map(|b| b.field.clone())
            .collect();
        let mut labelled = std::collections::BTreeSet::new();
        for (field, _, pts) in curves {
            let fi = fields.iter().position(|f| f == field).unwrap_or(0);
            let colour = FIELD_COLOURS[fi % FIELD_COLOURS.len()];
            let style = colour.stroke_width(2);
            let series = chart.draw_series(LineSeries::new(pts.clone(), style))?;
            if labelled.insert(field.clone()) {
                series
                    .label(format!("{field} modes"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
            chart.draw_series(
                pts.iter()
                    .map(|&(x, y)| Circle::new((x, y), 2, colour.filled())),
            )?;
        }
        // Unstable speeds: a red band along the axis.
        let red = RGBColor(220, 30, 30);
        chart.draw_series(
            c.speeds
                .iter()
                .zip(&sweep.analyses)
                .filter(|(_, a)| !a.stability.is_bounded())
                .map(|(&s, _)| Cross::new((s, ymax * 0.015), 4, red.stroke_width(2))),
        )?;
        if let Some(w) = sweep.critical {
            let x = w / if args.dimensionless { c.scale } else { 1.0 };
            if x >= x0 && x <= x1 {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x, 0.0), (x, ymax)],
                        red.stroke_width(1),
                    )))?
                    .label(format!("critical speed {x:.4} (x: unstable)"))
                    .legend(move |(lx, ly)| {
                        PathElement::new(vec![(lx, ly), (lx + 24, ly)], red.stroke_width(1))
                    });
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}
