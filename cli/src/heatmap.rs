//! Validity-map images: a heat map of CL's error over two swept parameters
//! (or a line plot over one), as PNG and SVG.
//!
//! - colour: the metric, on a logarithmic scale (viridis; colour bar at the
//!   right, with the tolerance marked);
//! - white line: the measured boundary, where the metric passes the
//!   tolerance (CL's divergence counts as above it);
//! - dark cells with a cross: CL diverged there; a magenta frame: the HDV
//!   reference diverged or a solver failed (not judged); grey: no data;
//! - red line: the cheap predictor's error estimate (the geometric to
//!   elastic stiffness ratio of the first bending mode) at the tolerance;
//! - cyan line: where the peak spin reaches CL's critical spin speed
//!   (predicted divergence); orange line: where the peak axial acceleration
//!   reaches HDV's buckling acceleration.
//!
//! Contours are drawn by marching squares between the grid points.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

use kanegen_engine::sweep::{Metric, Record, Table};

/// The grid of a table: axis values per index and the records by cell.
struct Map<'a> {
    keys: Vec<String>,
    metric: Metric,
    tol: f64,
    axes: Vec<Vec<f64>>,
    cells: Vec<Option<&'a Record>>,
}

impl Map<'_> {
    fn at(&self, i: usize, j: usize) -> Option<&Record> {
        let nj = self.axes.get(1).map_or(1, Vec::len);
        self.cells[i * nj + j]
    }
}

fn build(table: &Table, tol: f64) -> Result<Map<'_>, String> {
    let first = table
        .records
        .first()
        .ok_or("no points to draw (the CSV has no rows)")?;
    let shape = first.grid.clone();
    let dims = shape.len();
    let mut axes = Vec::new();
    for a in 0..dims {
        let mut known: Vec<Option<f64>> = vec![None; shape[a]];
        for r in &table.records {
            known[r.index[a]] = Some(r.values[a]);
        }
        let present: Vec<(usize, f64)> = known
            .iter()
            .enumerate()
            .filter_map(|(k, v)| v.map(|v| (k, v)))
            .collect();
        let (i0, v0) = present[0];
        let (i1, v1) = present[present.len() - 1];
        let step = if i1 > i0 {
            (v1 - v0) / (i1 - i0) as f64
        } else {
            1.0
        };
        axes.push(
            known
                .iter()
                .enumerate()
                .map(|(k, v)| v.unwrap_or(v0 + (k as f64 - i0 as f64) * step))
                .collect::<Vec<f64>>(),
        );
    }
    let nj = if dims == 2 { shape[1] } else { 1 };
    let mut cells = vec![None; shape.iter().product()];
    for r in &table.records {
        let k = if dims == 2 {
            r.index[0] * nj + r.index[1]
        } else {
            r.index[0]
        };
        cells[k] = Some(r);
    }
    Ok(Map {
        keys: table.keys.clone(),
        metric: table.metric,
        tol,
        axes,
        cells,
    })
}

/// Draw the map of `table` as `stem.png` and `stem.svg` (each written
/// atomically): a heat map for two keys, a line plot for one.
///
/// # Errors
/// No rows, or a file that cannot be drawn or written (named).
pub fn write(table: &Table, tol: f64, stem: &Path) -> Result<(), String> {
    let map = build(table, tol)?;
    crate::plot::write_drawing(&map, (1100, 760), stem)
}

impl crate::plot::Drawing for Map<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self)
    }
}

const VIRIDIS: [(u8, u8, u8); 10] = [
    (68, 1, 84),
    (72, 40, 120),
    (62, 74, 137),
    (49, 104, 142),
    (38, 130, 142),
    (31, 158, 137),
    (53, 183, 121),
    (109, 205, 89),
    (180, 222, 44),
    (253, 231, 37),
];

fn colour(u: f64) -> RGBColor {
    let u = if u.is_finite() {
        u.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = u * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + f * (f64::from(q) - f64::from(p))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The decades shown: `(lo, hi)` of log10 of the metric over the points
/// where CL stayed bounded, including the tolerance, at most 6 decades.
fn log_range(map: &Map<'_>) -> (f64, f64) {
    let mut lo = map.tol.log10();
    let mut hi = lo;
    for r in map.cells.iter().flatten() {
        if !r.cl_diverged && r.metric > 0.0 && r.metric.is_finite() {
            lo = lo.min(r.metric.log10());
            hi = hi.max(r.metric.log10());
        }
    }
    let (mut lo, hi) = (lo.floor(), hi.ceil().max(lo.floor() + 1.0));
    if hi - lo > 6.0 {
        lo = hi - 6.0;
    }
    (lo, hi)
}

/// Cell edges around grid values (midpoints; half a step beyond the ends).
fn edges(v: &[f64]) -> Vec<f64> {
    if v.len() == 1 {
        let w = if v[0] == 0.0 { 0.5 } else { 0.1 * v[0].abs() };
        return vec![v[0] - w, v[0] + w];
    }
    let mut e = vec![v[0] - 0.5 * (v[1] - v[0])];
    for k in 1..v.len() {
        e.push(0.5 * (v[k - 1] + v[k]));
    }
    let n = v.len();
    e.push(v[n - 1] + 0.5 * (v[n - 1] - v[n - 2]));
    e
}

type Segment = [(f64, f64); 2];

/// A contour layer: label, colour, width and the signed margin per point.
type Layer<'a> = (
    &'a str,
    RGBColor,
    u32,
    Box<dyn Fn(&Record) -> Option<f64> + 'a>,
);

/// Marching squares: the segments where `f` crosses zero, on the grid
/// `xs x ys` (`f(i, j)`; `None` cells are skipped).
fn contour(xs: &[f64], ys: &[f64], f: &dyn Fn(usize, usize) -> Option<f64>) -> Vec<Segment> {
    let mut out = Vec::new();
    if xs.len() < 2 || ys.len() < 2 {
        return out;
    }
    for i in 0..xs.len() - 1 {
        for j in 0..ys.len() - 1 {
            let corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let vals: Option<Vec<f64>> = corners.iter().map(|(a, b)| f(*a, *b)).collect();
            let Some(v) = vals else { continue };
            if v.iter().any(|x| !x.is_finite()) {
                continue;
            }
            let pos = |k: usize| (xs[corners[k].0], ys[corners[k].1]);
            let mut cross: Vec<Option<(f64, f64)>> = vec![None; 4];
            for e in 0..4 {
                let (a, b) = (e, (e + 1) % 4);
                if (v[a] >= 0.0) != (v[b] >= 0.0) {
                    let t = v[a] / (v[a] - v[b]);
                    let (pa, pb) = (pos(a), pos(b));
                    cross[e] = Some((pa.0 + t * (pb.0 - pa.0), pa.1 + t * (pb.1 - pa.1)));
                }
            }
            let pts: Vec<(usize, (f64, f64))> = cross
                .iter()
                .enumerate()
                .filter_map(|(e, p)| p.map(|p| (e, p)))
                .collect();
            match pts.len() {
                2 => out.push([pts[0].1, pts[1].1]),
                4 => {
                    let centre = v.iter().sum::<f64>() / 4.0;
                    let p = |e: usize| cross[e].expect("four crossings");
                    if (centre >= 0.0) == (v[0] >= 0.0) {
                        out.push([p(0), p(1)]);
                        out.push([p(2), p(3)]);
                    } else {
                        out.push([p(3), p(0)]);
                        out.push([p(1), p(2)]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

const DIVERGED: RGBColor = RGBColor(45, 45, 45);
const MISSING: RGBColor = RGBColor(200, 200, 200);
const MEASURED: RGBColor = RGBColor(255, 255, 255);
const PRED_ERROR: RGBColor = RGBColor(230, 40, 40);
const PRED_DIVERGE: RGBColor = RGBColor(0, 220, 255);
const PRED_BUCKLE: RGBColor = RGBColor(255, 150, 0);

fn title(map: &Map<'_>) -> String {
    let tol = match map.metric {
        Metric::MaxAbsDifference => format!("{} m", map.tol),
        _ => format!("{} %", 100.0 * map.tol),
    };
    let (judged, reference) = map.metric.judged();
    format!(
        "{judged} against {reference}: {} (tolerance {tol})",
        map.metric.name().replace('-', " ")
    )
}

/// The signed margin whose zero is the measured boundary: log10(metric /
/// tol), with CL's divergence far above.
fn measured_margin(r: &Record, tol: f64) -> Option<f64> {
    if !r.judgeable() {
        return None;
    }
    if r.cl_diverged {
        return Some(3.0);
    }
    (r.metric.is_finite() && r.metric >= 0.0).then(|| (r.metric.max(1e-300) / tol).log10())
}

fn divergence_margin(r: &Record) -> Option<f64> {
    let p = &r.pred;
    if p.peak_spin > 0.0 && p.critical_speed.is_finite() {
        return Some(p.peak_spin / p.critical_speed - 1.0);
    }
    if p.peak_spin > 0.0 && p.critical_speed.is_infinite() {
        return Some(-1.0);
    }
    (!p.cl_stiffness_min.is_nan()).then_some(-p.cl_stiffness_min)
}

fn buckling_margin(r: &Record) -> Option<f64> {
    let p = &r.pred;
    if p.buckling_accel.is_nan() {
        return None;
    }
    if p.buckling_accel.is_infinite() {
        return Some(-1.0);
    }
    Some(p.peak_accel / p.buckling_accel - 1.0)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &Map<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    if map.axes.len() == 2 {
        draw_heat(root, map)
    } else {
        draw_line(root, map)
    }
}

fn draw_heat<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &Map<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = root.dim_in_pixel();
    let (main, bar) = root.split_horizontally(w - 150);
    let (lo, hi) = log_range(map);
    let (xs, ys) = (&map.axes[0], &map.axes[1]);
    let (xe, ye) = (edges(xs), edges(ys));
    let mut chart = ChartBuilder::on(&main)
        .caption(title(map), ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(xe[0]..xe[xe.len() - 1], ye[0]..ye[ye.len() - 1])?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(map.keys[0].as_str())
        .y_desc(map.keys[1].as_str())
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .draw()?;
    for i in 0..xs.len() {
        for j in 0..ys.len() {
            let rect = [(xe[i], ye[j]), (xe[i + 1], ye[j + 1])];
            let fill = match map.at(i, j) {
                None => MISSING,
                Some(r) if r.cl_diverged => DIVERGED,
                Some(r) if r.metric.is_finite() => {
                    colour((r.metric.max(1e-300).log10() - lo) / (hi - lo))
                }
                Some(_) => MISSING,
            };
            chart.draw_series(std::iter::once(Rectangle::new(rect, fill.filled())))?;
            let Some(r) = map.at(i, j) else { continue };
            if r.cl_diverged {
                let (dx, dy) = (0.3 * (xe[i + 1] - xe[i]), 0.3 * (ye[j + 1] - ye[j]));
                let (cx, cy) = (xs[i], ys[j]);
                let style = RGBColor(170, 170, 170).stroke_width(1);
                chart.draw_series([
                    PathElement::new(vec![(cx - dx, cy - dy), (cx + dx, cy + dy)], style),
                    PathElement::new(vec![(cx - dx, cy + dy), (cx + dx, cy - dy)], style),
                ])?;
            }
            if !r.judgeable() {
                chart.draw_series(std::iter::once(Rectangle::new(
                    rect,
                    MAGENTA.stroke_width(3),
                )))?;
            }
        }
    }
    let at = |i: usize, j: usize| map.at(i, j);
    let layers: [Layer<'_>; 4] = [
        (
            "measured: error = tolerance",
            MEASURED,
            3,
            Box::new(|r: &Record| measured_margin(r, map.tol)),
        ),
        (
            "predicted: geometric/elastic stiffness = tolerance",
            PRED_ERROR,
            2,
            Box::new(|r: &Record| {
                r.predicted_error(map.metric)
                    .map(|e| (e.abs().max(1e-300) / map.tol).log10())
            }),
        ),
        (
            "predicted: peak spin = CL critical speed",
            PRED_DIVERGE,
            2,
            Box::new(divergence_margin),
        ),
        (
            "predicted: axial acceleration = HDV buckling",
            PRED_BUCKLE,
            2,
            Box::new(buckling_margin),
        ),
    ];
    for (label, c, width, f) in &layers {
        let segs = contour(xs, ys, &|i, j| at(i, j).and_then(f));
        if segs.is_empty() {
            continue;
        }
        let style = c.stroke_width(*width);
        chart
            .draw_series(
                segs.into_iter()
                    .map(move |s| PathElement::new(s.to_vec(), style)),
            )?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    if map.cells.iter().flatten().any(|r| r.cl_diverged) {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
            .label("CL diverges")
            .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 24, y + 6)], DIVERGED.filled()));
    }
    if map.cells.iter().flatten().any(|r| !r.judgeable()) {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
            .label("HDV diverged / solver failed")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 6), (x + 24, y + 6)], MAGENTA.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;

    // Colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(60)
        .margin_bottom(64)
        .margin_right(14)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels((hi - lo) as usize + 1)
        .y_label_formatter(&|v: &f64| format!("1e{}", v.round() as i64))
        .label_style(("sans-serif", 14))
        .y_desc(format!("{} ({})", map.metric.name(), map.metric.unit()))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    let n = 120;
    cb.draw_series((0..n).map(|k| {
        let a = lo + (hi - lo) * k as f64 / n as f64;
        let b = lo + (hi - lo) * (k + 1) as f64 / n as f64;
        Rectangle::new([(0.0, a), (1.0, b)], colour((a - lo) / (hi - lo)).filled())
    }))?;
    let t = map.tol.log10();
    cb.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, t), (1.0, t)],
        MEASURED.stroke_width(3),
    )))?;
    cb.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, t), (1.0, t)],
        BLACK.stroke_width(1),
    )))?;
    Ok(())
}

fn draw_line<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &Map<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (lo, mut hi) = log_range(map);
    let xs = &map.axes[0];
    let pred: Vec<Option<f64>> = (0..xs.len())
        .map(|i| {
            map.at(i, 0)
                .and_then(|r| r.predicted_error(map.metric))
                .map(|e| e.abs().max(1e-300).log10())
        })
        .collect();
    if let Some(m) = pred.iter().flatten().copied().reduce(f64::max) {
        hi = hi.max(m.ceil()).min(lo + 8.0);
    }
    let xe = edges(xs);
    let (x0, x1) = if xs.len() == 1 {
        (xe[0], xe[1])
    } else {
        (xs[0].min(xs[xs.len() - 1]), xs[0].max(xs[xs.len() - 1]))
    };
    let mut chart = ChartBuilder::on(root)
        .caption(title(map), ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc(map.keys[0].as_str())
        .y_desc(format!(
            "{} ({}), log10",
            map.metric.name(),
            map.metric.unit()
        ))
        .y_label_formatter(&|v: &f64| format!("1e{:.1}", v))
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let clamp = |v: f64| v.clamp(lo, hi);
    let measured: Vec<(f64, f64)> = (0..xs.len())
        .filter_map(|i| {
            let r = map.at(i, 0)?;
            (r.metric.is_finite() && !r.cl_diverged)
                .then(|| (xs[i], clamp(r.metric.max(1e-300).log10())))
        })
        .collect();
    let blue = RGBColor(0, 90, 181);
    chart
        .draw_series(LineSeries::new(measured.clone(), blue.stroke_width(2)))?
        .label("measured")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], blue.stroke_width(2)));
    chart.draw_series(measured.iter().map(|p| Circle::new(*p, 4, blue.filled())))?;
    let diverged: Vec<(f64, f64)> = (0..xs.len())
        .filter_map(|i| {
            let r = map.at(i, 0)?;
            r.cl_diverged.then_some((xs[i], hi - 0.05 * (hi - lo)))
        })
        .collect();
    if !diverged.is_empty() {
        chart
            .draw_series(
                diverged
                    .iter()
                    .map(|p| Cross::new(*p, 7, DIVERGED.stroke_width(3))),
            )?
            .label("CL diverges")
            .legend(|(x, y)| Cross::new((x + 12, y), 6, DIVERGED.stroke_width(3)));
    }
    let t = map.tol.log10();
    chart
        .draw_series(DashedLineSeries::new(
            vec![(x0, t), (x1, t)],
            8,
            5,
            BLACK.stroke_width(1),
        ))?
        .label("tolerance")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(1)));
    let pred_pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(&pred)
        .filter_map(|(x, p)| p.map(|p| (*x, clamp(p))))
        .collect();
    if !pred_pts.is_empty() {
        chart
            .draw_series(DashedLineSeries::new(
                pred_pts,
                8,
                5,
                PRED_ERROR.stroke_width(2),
            ))?
            .label("predicted: geometric/elastic stiffness ratio")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], PRED_ERROR.stroke_width(2))
            });
    }
    // Predicted divergence / buckling boundaries: vertical lines where the
    // margin crosses zero between neighbouring points.
    for (label, c, f) in [
        (
            "predicted: peak spin = CL critical speed",
            RGBColor(0, 160, 200),
            divergence_margin as fn(&Record) -> Option<f64>,
        ),
        (
            "predicted: axial acceleration = HDV buckling",
            PRED_BUCKLE,
            buckling_margin,
        ),
    ] {
        let m: Vec<Option<f64>> = (0..xs.len()).map(|i| map.at(i, 0).and_then(f)).collect();
        let mut first = true;
        for k in 1..xs.len() {
            if let (Some(a), Some(b)) = (m[k - 1], m[k])
                && (a >= 0.0) != (b >= 0.0)
            {
                let x = xs[k - 1] + (xs[k] - xs[k - 1]) * a / (a - b);
                let s = chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x, lo), (x, hi)],
                    c.stroke_width(2),
                )))?;
                if first {
                    s.label(label).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2))
                    });
                    first = false;
                }
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contour_of_a_plane() {
        let xs = [0.0, 1.0, 2.0];
        let ys = [0.0, 1.0];
        // f = x - 0.5: the line x = 0.5.
        let segs = contour(&xs, &ys, &|i, _| Some(xs[i] - 0.5));
        assert_eq!(segs.len(), 1);
        assert!((segs[0][0].0 - 0.5).abs() < 1e-12 && (segs[0][1].0 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn edges_surround_values() {
        assert_eq!(edges(&[1.0, 2.0, 3.0]), vec![0.5, 1.5, 2.5, 3.5]);
        assert_eq!(colour(0.0), RGBColor(68, 1, 84));
        assert_eq!(colour(1.0), RGBColor(253, 231, 37));
    }
}
