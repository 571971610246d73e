//! Work-precision diagrams (SciML benchmark convention): log error against
//! log wall time, one line per method, one panel per model, PNG and SVG.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

use kanegen_engine::workprecision::{Point, Results};

use crate::plot::{Drawing, write_drawing};

const METHODS: [(&str, RGBColor); 7] = [
    ("auto", RGBColor(0, 0, 0)),
    ("rk4", RGBColor(120, 120, 120)),
    ("dopri5", RGBColor(0, 90, 181)),
    ("dop853", RGBColor(200, 50, 40)),
    ("sdirk4", RGBColor(20, 140, 60)),
    ("radau5", RGBColor(230, 150, 0)),
    ("exact", RGBColor(150, 60, 170)),
];

/// Errors are drawn no lower than this (an exact match would be log 0).
const FLOOR: f64 = 1e-16;

/// Write `wp-<scene>.png` and `.svg` into `dir`.
///
/// # Errors
/// A message naming the file that could not be drawn or written.
pub fn write(res: &Results, scene: &str, title: &str, dir: &Path) -> Result<(), String> {
    write_drawing(
        &Wp { res, scene, title },
        (1400, 640),
        &dir.join(format!("wp-{scene}")),
    )
}

/// What [`write`] draws.
struct Wp<'a> {
    res: &'a Results,
    scene: &'a str,
    title: &'a str,
}

impl Drawing for Wp<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self.res, self.scene, self.title)
    }
}

/// Decade bounds around the finite positive values.
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (1e-3, 1.0);
    }
    let lo = 10f64.powf(lo.log10().floor());
    let mut hi = 10f64.powf(hi.log10().ceil());
    if hi <= lo {
        hi = lo * 10.0;
    }
    (lo, hi)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    res: &Results,
    scene: &str,
    title: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (top, rest) = root.split_vertically(44);
    top.draw(&Text::new(
        title.to_string(),
        (16, 10),
        ("sans-serif", 22).into_font().color(&BLACK),
    ))?;
    let (body, foot) = rest.split_vertically(rest.dim_in_pixel().1 - 28);
    foot.draw(&Text::new(
        res.machine.line(),
        (16, 4),
        ("sans-serif", 14).into_font().color(&BLACK),
    ))?;
    let pts: Vec<&Point> = res.points.iter().filter(|p| p.scene == scene).collect();
    let (tx0, tx1) = bounds(pts.iter().map(|p| p.time_median));
    let (ey0, ey1) = bounds(pts.iter().map(|p| p.error.max(FLOOR)));
    let panels = body.split_evenly((1, 2));
    for (panel, model) in panels.iter().zip(["cl", "hdv"]) {
        let mut chart = ChartBuilder::on(panel)
            .caption(model.to_uppercase(), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d((tx0..tx1).log_scale(), (ey0..ey1).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("wall time of the solve (s)")
            .y_desc("error (relative to the peak)")
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        let mut drawn = false;
        for (name, colour) in METHODS {
            let mut line: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| p.model == model && p.setting.name() == name)
                .map(|p| (p.time_median, p.error.max(FLOOR)))
                .collect();
            if line.is_empty() {
                continue;
            }
            // Order along the sweep: loosest setting first (largest error).
            line.sort_by(|a, b| b.1.total_cmp(&a.1));
            drawn = true;
            let style = colour.stroke_width(2);
            chart
                .draw_series(LineSeries::new(line.clone(), style))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            chart.draw_series(
                line.iter()
                    .map(|&(x, y)| Circle::new((x, y), 4, colour.filled())),
            )?;
        }
        if !drawn {
            continue;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decade_bounds() {
        assert_eq!(bounds([2e-5, 3e-2].into_iter()), (1e-5, 1e-1));
        assert_eq!(bounds(std::iter::empty()), (1e-3, 1.0));
    }
}
