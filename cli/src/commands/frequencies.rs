//! `kanegen frequencies MODEL --modes A,B,C --spin w3 --speeds 0:12:1
//! [--dimensionless] [--hub-ratio R/L] [--axial-acceleration a] [-o OUT.csv]`:
//! natural frequencies versus spin speed (a Campbell diagram), stability,
//! and the classical linear model's critical speed.
//!
//! For each speed the model is linearized about the steady motion (spin at
//! that constant rate about the chosen axis, plus an optional constant
//! axial base acceleration) and the gyroscopic quadratic eigenproblem
//! `M s^2 + G s + K_eff = 0` is solved
//! ([`kanegen_runtime::frequencies`]).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Once;

use kanegen_runtime::frequencies::{
    Analysis, EigenOptions, SteadyModel, characteristic_frequency, steady_spin,
};
use kanegen_runtime::generic::Parameters;
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::motion::MotionState;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::CliError;
use crate::atomic::{AtomicFile, AtomicPath};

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
    /// Output CSV (standard output when omitted). The Campbell diagram is
    /// written next to it, with the extensions `.png` and `.svg`.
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
}

/// The CSV header.
pub const HEADER: &str = "speed,mode,frequency,dimensionless,growth_rate,field,model,stable";

/// One model's sweep.
struct Sweep {
    label: String,
    analyses: Vec<Analysis>,
    critical: Option<f64>,
    beyond: Option<Analysis>,
}

/// Parse `START:END:STEP` (END included, to a relative tolerance of 1e-9 of
/// STEP).
fn parse_speeds(text: &str) -> Result<Vec<f64>, CliError> {
    let bad = || {
        CliError::new(format!(
            "`--speeds {text}`: expected START:END:STEP with finite numbers, STEP > 0 and END >= START (e.g. 0:12:1)"
        ))
    };
    let parts: Vec<f64> = text
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let [start, end, step] = parts[..] else {
        return Err(bad());
    };
    if !(start.is_finite() && end.is_finite() && step.is_finite() && step > 0.0 && end >= start) {
        return Err(bad());
    }
    let count = ((end - start) / step + 1e-9).floor() as usize;
    if count > 100_000 {
        return Err(CliError::new(format!(
            "`--speeds {text}`: {count} speeds is too many"
        )));
    }
    Ok((0..=count).map(|k| start + k as f64 * step).collect())
}

fn spin_axis(text: &str) -> Result<usize, CliError> {
    match text {
        "w1" | "1" | "a1" => Ok(0),
        "w2" | "2" | "a2" => Ok(1),
        "w3" | "3" | "a3" => Ok(2),
        _ => Err(CliError::new(format!(
            "`--spin {text}`: expected w1, w2 or w3"
        ))),
    }
}

/// The description text of `model` (shipped name or path).
fn source_of(model: &str) -> Result<(String, String), CliError> {
    if let Some(src) = kanegen::models::shipped(model) {
        return Ok((src.to_string(), format!("<shipped model `{model}`>")));
    }
    std::fs::read_to_string(model)
        .map(|s| (s, model.to_string()))
        .map_err(|e| CliError::new(format!("model `{model}`: cannot read: {e}")))
}

/// The description with a hub: `position r = x * a1;` becomes
/// `position r = (R + x) * a1;` and the constant `R` is declared.
///
/// # Errors
/// The description does not contain that line exactly once, has no
/// `constants ...;` line, or already has a constant `R`.
pub fn with_hub(source: &str, file: &str) -> Result<String, CliError> {
    const LINE: &str = "position r = x * a1;";
    if source.matches(LINE).count() != 1 {
        return Err(CliError::new(format!(
            "{file}: `--hub-ratio` needs the line `{LINE}` exactly once in the description"
        )));
    }
    let mut out = String::with_capacity(source.len() + 16);
    let mut declared = false;
    for line in source.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if !declared && trimmed.starts_with("constants ") {
            let Some(semi) = line.find(';') else {
                return Err(CliError::new(format!(
                    "{file}: the `constants` declaration must end on its line for `--hub-ratio`"
                )));
            };
            let names = &line[line.find("constants").unwrap_or(0) + 9..semi];
            if names.split(',').any(|n| n.trim() == "R") {
                return Err(CliError::new(format!(
                    "{file}: the description already has a constant `R`; `--hub-ratio` cannot add one"
                )));
            }
            out.push_str(&line[..semi]);
            out.push_str(", R");
            out.push_str(&line[semi..]);
            declared = true;
        } else {
            out.push_str(line);
        }
    }
    if !declared {
        return Err(CliError::new(format!(
            "{file}: no `constants ...;` line to add the hub radius `R` to"
        )));
    }
    Ok(out.replace(LINE, "position r = (R + x) * a1;"))
}

fn derive(model: &str, hub: bool) -> Result<DerivedSystem, CliError> {
    if !hub {
        return kanegen::derive_model(model)
            .map(|d| d.system)
            .map_err(|e| CliError::new(format!("model `{model}`: {e}")));
    }
    let (src, file) = source_of(model)?;
    let src = with_hub(&src, &file)?;
    kanegen::derive_source(&src, &file)
        .map(|d| d.system)
        .map_err(|e| CliError::new(format!("model `{model}` with a hub: {e}")))
}

fn build(
    system: &DerivedSystem,
    args: &FrequenciesArgs,
    model: &str,
) -> Result<SteadyModel, CliError> {
    if args.modes.len() != system.fields.len() {
        let names: Vec<&str> = system.fields.iter().map(|f| f.name.as_str()).collect();
        return Err(CliError::new(format!(
            "`--modes`: model `{model}` has {} fields ({}), so give {} counts, got {}",
            names.len(),
            names.join(", "),
            names.len(),
            args.modes.len()
        )));
    }
    let mut all = BTreeMap::new();
    for (k, v) in [
        ("L", args.length),
        ("rho", args.mass_per_length),
        ("EA", args.ea),
        ("EIzz", args.ei),
        ("EIyy", args.ei),
        ("R", args.hub_ratio.unwrap_or(0.0) * args.length),
    ] {
        all.insert(k.to_string(), v);
    }
    let mut constants = BTreeMap::new();
    for c in &system.constants {
        let v = all.get(c).ok_or_else(|| {
            CliError::new(format!(
                "model `{model}` needs the constant `{c}`, which `kanegen frequencies` does not set (it sets L, rho, EA, EIzz, EIyy, R)"
            ))
        })?;
        constants.insert(c.clone(), *v);
    }
    let mode_counts = system
        .fields
        .iter()
        .zip(&args.modes)
        .map(|(f, n)| (f.name.clone(), *n))
        .collect();
    let params = Parameters {
        constants,
        mode_counts,
        ..Parameters::default()
    };
    SteadyModel::new(system, &params).map_err(|e| CliError::new(format!("model `{model}`: {e}")))
}

/// Validate the numeric arguments.
fn check(args: &FrequenciesArgs) -> Result<(), CliError> {
    for (name, v) in [
        ("--length", args.length),
        ("--mass-per-length", args.mass_per_length),
        ("--ea", args.ea),
        ("--ei", args.ei),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(CliError::new(format!(
                "`{name} {v}`: must be positive and finite"
            )));
        }
    }
    if let Some(r) = args.hub_ratio
        && !(r.is_finite() && r >= 0.0)
    {
        return Err(CliError::new(format!(
            "`--hub-ratio {r}`: must be a non-negative number"
        )));
    }
    if let Some(a) = args.axial_acceleration
        && !a.is_finite()
    {
        return Err(CliError::new(format!(
            "`--axial-acceleration {a}`: must be finite"
        )));
    }
    if args.modes.iter().all(|&n| n == 0) {
        return Err(CliError::new(
            "`--modes`: at least one count must be positive",
        ));
    }
    Ok(())
}

/// Everything computed, before anything is written.
struct Computed {
    speeds: Vec<f64>,
    scale: f64,
    sweeps: Vec<Sweep>,
    /// Indices into `sweeps` of the models whose rows go to the CSV.
    csv: Vec<usize>,
    axis: usize,
}

fn compute(args: &FrequenciesArgs) -> Result<Computed, CliError> {
    check(args)?;
    let axis = spin_axis(&args.spin)?;
    let speeds = parse_speeds(&args.speeds)?;
    let mut consts = BTreeMap::new();
    consts.insert("L".to_string(), args.length);
    consts.insert("rho".to_string(), args.mass_per_length);
    consts.insert("EI".to_string(), args.ei);
    let scale = characteristic_frequency(&consts, "EI")
        .ok_or_else(|| CliError::new("the beam properties give no characteristic frequency"))?;
    let unit = if args.dimensionless { scale } else { 1.0 };
    let accel = args.axial_acceleration.map(|a| {
        if args.dimensionless {
            a * args.ei / (args.mass_per_length * args.length.powi(3))
        } else {
            a
        }
    });
    let motion = |w: f64| -> MotionState {
        let mut m = steady_spin(axis, w);
        if let Some(a) = accel {
            m.values[3][1] = a;
        }
        m
    };
    let hub = args.hub_ratio.is_some_and(|r| r > 0.0);
    let mut names: Vec<String> = vec!["cl".into(), "hdv".into()];
    let csv: Vec<usize> = match args.model.as_str() {
        "cl" => vec![0],
        "hdv" => vec![1],
        "both" => vec![0, 1],
        other => {
            names.push(other.to_string());
            vec![2]
        }
    };
    let top = speeds.last().copied().unwrap_or(0.0).max(0.0) * unit;
    let mut opts = EigenOptions::default();
    opts.shapes = false;
    let mut sweeps = Vec::new();
    for name in &names {
        let system = derive(name, hub)?;
        let model = build(&system, args, name)?;
        let analyses = speeds
            .iter()
            .map(|&s| model.analyze(&motion(s * unit), &opts))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| CliError::new(format!("model `{name}`: {e}")))?;
        // The critical speed: where K_eff stops being positive definite,
        // searched up to the top speed (at least 4 x the first frequency).
        let limit = top.max(4.0 * analyses[0].modes[0].frequency.max(scale));
        let critical = model
            .critical_parameter(motion, limit, 512)
            .map_err(|e| CliError::new(format!("model `{name}`: {e}")))?;
        let beyond = match critical {
            Some(c) => Some(
                model
                    .analyze(&motion(1.01 * c), &opts)
                    .map_err(|e| CliError::new(format!("model `{name}`: {e}")))?,
            ),
            None => None,
        };
        let label = match name.as_str() {
            "cl" => "CL".to_string(),
            "hdv" => "HDV".to_string(),
            other => other.to_string(),
        };
        sweeps.push(Sweep {
            label,
            analyses,
            critical,
            beyond,
        });
    }
    Ok(Computed {
        speeds,
        scale,
        sweeps,
        csv,
        axis,
    })
}

/// A float for the CSV: the shortest text that reads back to the same
/// value (deterministic), in exponent form only for very small or large
/// magnitudes.
fn num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-4..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn model_name(args: &FrequenciesArgs, index: usize) -> String {
    match index {
        0 => "cl".into(),
        1 => "hdv".into(),
        _ => args.model.clone(),
    }
}

fn write_csv(w: &mut dyn Write, c: &Computed, args: &FrequenciesArgs) -> std::io::Result<()> {
    writeln!(w, "{HEADER}")?;
    for &m in &c.csv {
        let sweep = &c.sweeps[m];
        let name = model_name(args, m);
        for (speed, a) in c.speeds.iter().zip(&sweep.analyses) {
            let stable = a.stability.is_bounded();
            for (k, mode) in a.modes.iter().enumerate() {
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{}",
                    num(*speed),
                    k + 1,
                    // In the units of `speed`: rad/s, or dimensionless.
                    num(if args.dimensionless {
                        mode.frequency / c.scale
                    } else {
                        mode.frequency
                    }),
                    num(mode.frequency / c.scale),
                    num(mode.growth_rate),
                    mode.dominant_field(),
                    name,
                    stable
                )?;
            }
        }
    }
    Ok(())
}

/// Run `kanegen frequencies`.
///
/// # Errors
/// Bad arguments, a model that cannot be derived or assembled, an
/// eigen-analysis that fails, or an output that cannot be written.
pub fn run(args: &FrequenciesArgs) -> Result<(), CliError> {
    let c = compute(args)?;
    match &args.output {
        Some(path) => {
            let mut f = AtomicFile::create(path)
                .map_err(|e| CliError::new(format!("{}: cannot create: {e}", path.display())))?;
            write_csv(&mut f, &c, args)
                .and_then(|()| f.commit())
                .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))?;
        }
        None => {
            let stdout = std::io::stdout();
            let mut lock = stdout.lock();
            write_csv(&mut lock, &c, args)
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
    eprint!("{}", summary(&c, args, stem.as_deref()));
    Ok(())
}

fn summary(c: &Computed, args: &FrequenciesArgs, stem: Option<&Path>) -> String {
    let axis = ["w1", "w2", "w3"][c.axis];
    let mut s = String::new();
    let unit = |v: f64| {
        if args.dimensionless {
            format!("gamma = {v}")
        } else {
            format!("{v} rad/s")
        }
    };
    for sweep in &c.sweeps {
        let at_rest_unstable = sweep
            .analyses
            .first()
            .is_some_and(|a| !a.stability.is_bounded());
        match (&sweep.critical, &sweep.beyond) {
            (Some(w), Some(b)) => {
                let _ = writeln!(
                    s,
                    "{} critical spin speed ({axis}): {w:.6} rad/s (gamma = {:.6}): the effective stiffness loses definiteness there; just above it the motion is {} ({} negative stiffness eigenvalue{}).",
                    sweep.label,
                    w / c.scale,
                    b.stability.label(),
                    b.negative_stiffness_count,
                    if b.negative_stiffness_count == 1 {
                        ""
                    } else {
                        "s"
                    }
                );
            }
            _ if at_rest_unstable => {
                let _ = writeln!(
                    s,
                    "{}: already {} at the first speed (the effective stiffness is not positive definite there: the axial acceleration buckles the beam?).",
                    sweep.label,
                    sweep.analyses[0].stability.label()
                );
            }
            _ => {
                let top = c.speeds.last().copied().unwrap_or(0.0);
                let _ = writeln!(
                    s,
                    "{}: no critical spin speed ({axis}) up to {} (the effective stiffness stays positive definite).",
                    sweep.label,
                    unit(top)
                );
            }
        }
        let unstable: Vec<f64> = c
            .speeds
            .iter()
            .zip(&sweep.analyses)
            .filter(|(_, a)| !a.stability.is_bounded())
            .map(|(s, _)| *s)
            .collect();
        if let (Some(first), Some(last)) = (unstable.first(), unstable.last()) {
            let _ = writeln!(
                s,
                "{}: unstable at {} of {} speeds (from {} to {}).",
                sweep.label,
                unstable.len(),
                c.speeds.len(),
                unit(*first),
                unit(*last)
            );
        }
    }
    if let Some(stem) = stem {
        let _ = writeln!(
            s,
            "Campbell diagram: {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
    }
    s
}

// ---- Campbell diagram ------------------------------------------------------

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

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
    register_font();
    // CL and HDV always; a description file's panel too.
    let panels: Vec<usize> = (0..c.sweeps.len()).collect();
    let size = (700 * panels.len() as u32, 560);
    let png = stem.with_extension("png");
    let tmp = AtomicPath::new(&png);
    {
        let root = BitMapBackend::new(tmp.path(), size).into_drawing_area();
        draw(&root, c, args, &panels)
            .map_err(|e| format!("{}: cannot draw: {e}", png.display()))?;
        root.present()
            .map_err(|e| format!("{}: cannot write: {e}", png.display()))?;
    }
    tmp.commit()
        .map_err(|e| format!("{}: cannot write: {e}", png.display()))?;
    let svg_path = stem.with_extension("svg");
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw(&root, c, args, &panels)
            .map_err(|e| format!("{}: cannot draw: {e}", svg_path.display()))?;
        root.present()
            .map_err(|e| format!("{}: cannot draw: {e}", svg_path.display()))?;
    }
    crate::atomic::write(&svg_path, svg.as_bytes())
        .map_err(|e| format!("{}: cannot write: {e}", svg_path.display()))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn args(model: &str) -> FrequenciesArgs {
        FrequenciesArgs {
            model: model.into(),
            modes: vec![0, 4, 4],
            spin: "w3".into(),
            speeds: "0:8:2".into(),
            dimensionless: true,
            hub_ratio: None,
            axial_acceleration: None,
            output: None,
            plot: None,
            plot_modes: 6,
            length: 10.0,
            mass_per_length: 1.2,
            ea: 2.8e7,
            ei: 1.4e4,
        }
    }

    #[test]
    fn speeds_parse_inclusively() {
        assert_eq!(parse_speeds("0:12:1").unwrap().len(), 13);
        assert_eq!(parse_speeds("0:1:0.1").unwrap().len(), 11);
        assert!(parse_speeds("0:1").is_err());
        assert!(parse_speeds("1:0:1").is_err());
        assert!(parse_speeds("0:1:0").is_err());
    }

    #[test]
    fn hub_transformation() {
        let src = kanegen::models::shipped("hdv").unwrap();
        let hub = with_hub(src, "hdv").unwrap();
        assert!(hub.contains("position r = (R + x) * a1;"));
        assert!(hub.contains("constants L, rho, EA, EIzz, EIyy, R;"));
        assert!(with_hub(&hub, "again").is_err());
    }

    #[test]
    fn csv_is_deterministic_and_cl_has_its_critical_speed() {
        let a = args("both");
        let c1 = compute(&a).unwrap();
        let c2 = compute(&a).unwrap();
        let mut b1 = Vec::new();
        let mut b2 = Vec::new();
        write_csv(&mut b1, &c1, &a).unwrap();
        write_csv(&mut b2, &c2, &a).unwrap();
        assert_eq!(b1, b2);
        let text = String::from_utf8(b1).unwrap();
        assert!(text.starts_with("speed,mode,frequency,"));
        // 5 speeds x 8 modes x 2 models + header.
        assert_eq!(text.lines().count(), 1 + 5 * 8 * 2);
        let cl = c1.sweeps[0].critical.unwrap() / c1.scale;
        assert!((cl - 3.516_015).abs() < 1e-5, "{cl}");
        assert!(c1.sweeps[1].critical.is_none());
        assert!(text.contains(",cl,false"));
    }
}
