//! Plots in the style of the seed paper's Figs. 3-7: tip transverse
//! displacement against time, CL dashed, HDV solid, as PNG and SVG; and
//! one panel per output of a run (`kanegen simulate --plot`).
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (Bitstream Vera /
//! DejaVu licence, which permits bundling; see `cli/assets/`), so no system
//! font or fontconfig is needed.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;
use std::sync::Once;

use kanegen_engine::output::AtomicPath;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Register the embedded font (once per process).
pub(crate) fn register_font() {
    REGISTER.call_once(|| {
        // The embedded font is valid; a failure here would be a build error
        // in spirit, and text would then fail to draw with a clear message.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One curve.
#[derive(Clone, Debug)]
pub struct Curve<'a> {
    /// Legend text.
    pub label: String,
    /// Times, s.
    pub times: &'a [f64],
    /// Values, m.
    pub values: &'a [f64],
    /// Dashed (CL) or solid (HDV).
    pub dashed: bool,
    /// Colour slot (0 = first transverse direction, 1 = second).
    pub colour: usize,
}

/// A whole figure.
#[derive(Clone, Debug)]
pub struct Figure<'a> {
    /// Title above the plot.
    pub title: String,
    /// Curves to draw.
    pub curves: Vec<Curve<'a>>,
    /// Time axis end, s.
    pub t_end: f64,
    /// Half-height of the displacement axis, m (curves leaving it are cut
    /// where they cross it).
    pub y_limit: f64,
    /// An optional note drawn in the plot (e.g. where CL diverged).
    pub note: Option<String>,
}

const COLOURS: [RGBColor; 3] = [
    RGBColor(0, 90, 181),
    RGBColor(200, 50, 40),
    RGBColor(20, 140, 60),
];

/// A picture drawn the same way on any plotters backend, so that the PNG
/// and the SVG of every figure come from one drawing function.
pub(crate) trait Drawing {
    /// Draw on `root`.
    ///
    /// # Errors
    /// The backend's error.
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// Write `picture` as PNG (`stem.png`) and SVG (`stem.svg`) of `size`
/// pixels, each atomically (an existing file is replaced only by a complete
/// one).
///
/// # Errors
/// A message naming the file that could not be drawn or written.
pub(crate) fn write_drawing(
    picture: &impl Drawing,
    size: (u32, u32),
    stem: &Path,
) -> Result<(), String> {
    register_font();
    let png = stem.with_extension("png");
    let tmp = AtomicPath::new(&png);
    {
        let root = BitMapBackend::new(tmp.path(), size).into_drawing_area();
        picture
            .draw_on(&root)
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
        picture
            .draw_on(&root)
            .map_err(|e| format!("{}: cannot draw: {e}", svg_path.display()))?;
        root.present()
            .map_err(|e| format!("{}: cannot draw: {e}", svg_path.display()))?;
    }
    kanegen_engine::output::write(&svg_path, svg.as_bytes())
        .map_err(|e| format!("{}: cannot write: {e}", svg_path.display()))
}

impl Drawing for Figure<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self)
    }
}

/// Write the figure as PNG (`stem.png`) and SVG (`stem.svg`), each
/// atomically.
///
/// # Errors
/// A message naming the file that could not be drawn or written.
pub fn write_png_and_svg(fig: &Figure<'_>, stem: &Path) -> Result<(), String> {
    write_drawing(fig, (1000, 600), stem)
}

/// One panel of [`write_panels`]: an output's history.
#[derive(Clone, Debug)]
pub struct Panel<'a> {
    /// The axis label (the output's name, with its unit if known).
    pub label: String,
    /// Values at the run's output times.
    pub values: &'a [f64],
}

/// Write one panel per output, stacked over a shared time axis, as PNG
/// (`stem.png`) and SVG (`stem.svg`), each atomically. Outputs of different
/// kinds (a hub angle, a rate, a tip deflection) get their own scales.
///
/// # Errors
/// A message naming the file that could not be drawn or written.
pub fn write_panels(
    title: &str,
    times: &[f64],
    panels: &[Panel<'_>],
    stem: &Path,
) -> Result<(), String> {
    let size = (
        1000,
        40 + 260 * u32::try_from(panels.len().max(1)).unwrap_or(1),
    );
    write_drawing(
        &Panels {
            title,
            times,
            panels,
        },
        size,
        stem,
    )
}

/// What [`write_panels`] draws.
struct Panels<'a> {
    title: &'a str,
    times: &'a [f64],
    panels: &'a [Panel<'a>],
}

impl Drawing for Panels<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw_panels(root, self.title, self.times, self.panels)
    }
}

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    times: &[f64],
    panels: &[Panel<'_>],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    let t_end = times.last().copied().filter(|t| *t > 0.0).unwrap_or(1.0);
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (k, (panel, area)) in panels.iter().zip(&areas).enumerate() {
        let finite = || panel.values.iter().copied().filter(|v| v.is_finite());
        let (lo, hi) = finite().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            let pad = 0.05 * (hi - lo);
            (lo - pad, hi + pad)
        } else if lo.is_finite() {
            (lo - 1.0, lo + 1.0)
        } else {
            (-1.0, 1.0)
        };
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(if k + 1 == panels.len() { 45 } else { 20 })
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..t_end, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc(if k + 1 == panels.len() {
                "time t (s)"
            } else {
                ""
            })
            .y_desc(panel.label.as_str())
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        let points = times
            .iter()
            .zip(panel.values)
            .filter(|(_, v)| v.is_finite())
            .map(|(t, v)| (*t, *v));
        chart.draw_series(LineSeries::new(
            points,
            COLOURS[(2 * k) % COLOURS.len()].stroke_width(2),
        ))?;
    }
    Ok(())
}

/// Cut a polyline where it leaves `|y| <= limit`: the points inside, with the
/// crossing point interpolated, in pieces.
fn clip(times: &[f64], values: &[f64], limit: f64) -> Vec<Vec<(f64, f64)>> {
    let mut pieces = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let inside = |v: f64| v.is_finite() && v.abs() <= limit;
    for k in 0..times.len().min(values.len()) {
        let (t, v) = (times[k], values[k]);
        if inside(v) {
            if cur.is_empty() && k > 0 && values[k - 1].is_finite() {
                let (t0, v0) = (times[k - 1], values[k - 1]);
                let edge = limit.copysign(v0);
                cur.push((t0 + (t - t0) * (edge - v0) / (v - v0), edge));
            }
            cur.push((t, v));
        } else {
            if !cur.is_empty() && v.is_finite() {
                let (t0, v0) = *cur.last().expect("nonempty");
                let edge = limit.copysign(v);
                cur.push((t0 + (t - t0) * (edge - v0) / (v - v0), edge));
            }
            if cur.len() > 1 {
                pieces.push(std::mem::take(&mut cur));
            }
            cur.clear();
        }
    }
    if cur.len() > 1 {
        pieces.push(cur);
    }
    pieces
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let lim = if fig.y_limit.is_finite() && fig.y_limit > 0.0 {
        fig.y_limit
    } else {
        1.0
    };
    let mut chart = ChartBuilder::on(root)
        .caption(&fig.title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..fig.t_end, -lim..lim)?;
    chart
        .configure_mesh()
        .x_desc("time t (s)")
        .y_desc("tip transverse displacement (m)")
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;

    for c in &fig.curves {
        let colour = COLOURS[(2 * c.colour + usize::from(c.dashed)) % COLOURS.len()];
        let style = colour.stroke_width(2);
        let mut first = true;
        for piece in clip(c.times, c.values, lim) {
            let series = if c.dashed {
                chart.draw_series(DashedLineSeries::new(piece, 8, 5, style))?
            } else {
                chart.draw_series(LineSeries::new(piece, style))?
            };
            if first {
                let dashed = c.dashed;
                series.label(c.label.clone()).legend(move |(x, y)| {
                    let (dash, gap) = if dashed { (6, 4) } else { (30, 1) };
                    plotters::element::DashedPathElement::new(
                        vec![(x, y), (x + 24, y)],
                        dash,
                        gap,
                        style,
                    )
                });
                first = false;
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    if let Some(note) = &fig.note {
        let (w, h) = root.dim_in_pixel();
        root.draw(&Text::new(
            note.clone(),
            (w as i32 - 460, h as i32 - 100),
            ("sans-serif", 16).into_font().color(&BLACK),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("kanegen-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t: Vec<f64> = (0..200).map(|k| k as f64 * 0.05).collect();
        let a: Vec<f64> = t.iter().map(|t| 0.1 * (3.8 * t).cos()).collect();
        let b: Vec<f64> = t.iter().map(|t| 0.1 * (3.3 * t).cos()).collect();
        let fig = Figure {
            title: "test".into(),
            curves: vec![
                Curve {
                    label: "HDV tip_u2".into(),
                    times: &t,
                    values: &a,
                    dashed: false,
                    colour: 0,
                },
                Curve {
                    label: "CL tip_u2".into(),
                    times: &t,
                    values: &b,
                    dashed: true,
                    colour: 0,
                },
            ],
            t_end: 10.0,
            y_limit: 0.12,
            note: Some("a note".into()),
        };
        write_png_and_svg(&fig, &dir.join("fig")).unwrap();
        let png = std::fs::read(dir.join("fig.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(dir.join("fig.svg")).unwrap();
        assert!(svg.contains("time t (s)") && svg.contains("tip transverse displacement (m)"));
        assert!(svg.contains("stroke-dasharray") || svg.matches("<polyline").count() > 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn clip_cuts_at_the_limit() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let v = [0.0, 0.5, 2.0, 0.0];
        let pieces = clip(&t, &v, 1.0);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[0].last().unwrap().1, 1.0);
        assert_eq!(pieces[1].first().unwrap().1, 1.0);
    }
}
