//! The exact beam against kanegen's model, over the deflection amplitude.
//!
//! ```text
//! cargo run --release -p kanegen-exact-beam --bin study -- --out DIR
//! ```
//!
//! For lateral translation `v2 = A (1 - cos t)` at several `A` and the
//! spin-up to several `Ws` in `Ts = 15 s`, it runs the exact beam and
//! kanegen's model (each order asked for, `--orders 1,3`; an order the
//! engine refuses is skipped with a message) and writes
//! `DIR/exact_vs_hdv.csv`, `DIR/fit.csv` (the fitted `c` of
//! `err = c (peak/L)^2`), `DIR/exact_convergence.csv` (the exact beam's own
//! discretization error at the largest amplitude) and the log-log plot
//! `DIR/exact_vs_hdv.svg`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use kanegen_exact_beam::compare::{Comparison, Request, compare};
use kanegen_exact_beam::{Beam, Model, Motion, Response, Settings, simulate};
use plotters::prelude::*;
use rayon::prelude::*;

#[derive(Parser, Debug)]
#[command(about = "Geometrically exact beam vs kanegen's model over the deflection amplitude")]
struct Args {
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Elements of the exact beam (chosen by the mesh-convergence check).
    #[arg(long, default_value_t = 32)]
    elements: usize,
    /// Time step of the exact beam, s (chosen by the step-convergence check).
    #[arg(long, default_value_t = 2.5e-4)]
    step: f64,
    /// kanegen's model: `hdv`, or a description file with the same fields
    /// and constants (to try what a model variant changes).
    #[arg(long, default_value = "hdv")]
    model: String,
    /// Modes per field of kanegen's model (axial and u2).
    #[arg(long, default_value_t = 5)]
    modes: usize,
    /// Model orders to compare, comma-separated (1 = linear HDV).
    #[arg(long, value_delimiter = ',', default_value = "1,3")]
    orders: Vec<usize>,
    /// Lateral amplitudes A, m/s.
    #[arg(long, value_delimiter = ',', default_value = "0.7,1.5,3,5,7,10,14")]
    lateral: Vec<f64>,
    /// Final spin rates Ws of the spin-up in Ts = 15 s, rad/s.
    #[arg(long, value_delimiter = ',', default_value = "1.5,3,6,10,15,22,30")]
    spin: Vec<f64>,
    /// Output interval of both runs, s.
    #[arg(long, default_value_t = 0.02)]
    output_every: f64,
}

/// One point of the study.
#[derive(Clone, Copy, Debug)]
struct Case {
    scene: &'static str,
    amplitude: f64,
    motion: Motion,
    t_end: f64,
}

/// A case run by the exact beam.
struct Exact {
    case: Case,
    response: Response,
}

/// One row of the CSV.
struct Row {
    case: Case,
    order: usize,
    peak_over_l: f64,
    cmp: Comparison,
    /// The model's `tip_u2` on the output grid.
    u2: Vec<f64>,
}

fn cases(args: &Args) -> Vec<Case> {
    // The scenes' own durations: examples/scenes/lateral-translation.toml
    // (20 s) and spin-up-ts15.toml (30 s).
    let mut v: Vec<Case> = args
        .lateral
        .iter()
        .map(|a| Case {
            scene: "lateral",
            amplitude: *a,
            motion: Motion::Lateral {
                amplitude: *a,
                frequency: 1.0,
            },
            t_end: 20.0,
        })
        .collect();
    v.extend(args.spin.iter().map(|w| Case {
        scene: "spin-up",
        amplitude: *w,
        motion: Motion::SpinUp {
            final_rate: *w,
            ramp_time: 15.0,
        },
        t_end: 30.0,
    }));
    v
}

/// `c` of `err = c x^2` (least squares in log space, exponent fixed) and the
/// free exponent `p` of `err = k x^p` (same, both free), from `(x, err)`.
fn fit(points: &[(f64, f64)]) -> (f64, f64) {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, e)| *x > 0.0 && *e > 0.0)
        .map(|(x, e)| (x.ln(), e.ln()))
        .collect();
    let n = pts.len() as f64;
    if pts.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let c = (pts.iter().map(|(x, e)| e - 2.0 * x).sum::<f64>() / n).exp();
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let me = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxe: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - me)).sum();
    let p = if sxx > 0.0 { sxe / sxx } else { f64::NAN };
    (c, p)
}

fn main() {
    if let Err(e) = run(&Args::parse()) {
        eprintln!("study: {e}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let beam = Beam::seed();
    let model = Model::new(beam, args.elements)?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    let settings = Settings::new(args.step, args.output_every);
    let cases = cases(args);
    let started = Instant::now();
    eprintln!(
        "exact beam: {} elements, step {} s, {} cases",
        args.elements,
        args.step,
        cases.len()
    );
    let exact: Vec<Exact> = cases
        .par_iter()
        .map(|case| {
            let t0 = Instant::now();
            let response = simulate(&model, &case.motion, case.t_end, &settings)?;
            eprintln!(
                "  exact {} {}: peak/L {:.4}, {} steps, {:.1} s",
                case.scene,
                case.amplitude,
                response.peak_u2() / beam.length,
                response.steps,
                t0.elapsed().as_secs_f64()
            );
            Ok(Exact {
                case: *case,
                response,
            })
        })
        .collect::<Result<_, kanegen_exact_beam::Error>>()?;

    // The exact beam's own error at the largest amplitude of each scene:
    // half the elements, and twice the step.
    let mut conv = String::from(
        "scene,amplitude,elements,step,diff_max_rel_half_mesh,diff_max_rel_double_step\n",
    );
    for scene in ["lateral", "spin-up"] {
        let Some(fine) = exact
            .iter()
            .filter(|e| e.case.scene == scene)
            .max_by(|a, b| a.case.amplitude.total_cmp(&b.case.amplitude))
        else {
            continue;
        };
        let coarse_mesh = Model::new(beam, (args.elements / 2).max(1))?;
        let coarse = Settings::new(2.0 * args.step, args.output_every);
        let (m2, s2) = rayon::join(
            || simulate(&coarse_mesh, &fine.case.motion, fine.case.t_end, &settings),
            || simulate(&model, &fine.case.motion, fine.case.t_end, &coarse),
        );
        let diff = |r: &Response| {
            r.tip_u2
                .iter()
                .zip(&fine.response.tip_u2)
                .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()))
                / fine.response.peak_u2()
        };
        let (dm, ds) = (diff(&m2?), diff(&s2?));
        eprintln!(
            "  exact-beam convergence, {scene} {}: max |tip_u2| change / peak {dm:.2e} at {} elements, {ds:.2e} at step {}",
            fine.case.amplitude,
            args.elements / 2,
            2.0 * args.step
        );
        writeln!(
            conv,
            "{scene},{},{},{},{dm:e},{ds:e}",
            fine.case.amplitude, args.elements, args.step
        )?;
    }
    std::fs::write(args.out.join("exact_convergence.csv"), conv)?;

    // Requests are plain values shared by the worker threads.
    let model: &'static str = Box::leak(args.model.clone().into_boxed_str());
    let mut rows: Vec<Row> = Vec::new();
    let mut orders_done = Vec::new();
    for order in &args.orders {
        let results: Vec<Result<Row, kanegen_exact_beam::Error>> = exact
            .par_iter()
            .map(|ex| {
                let req = Request {
                    model,
                    beam,
                    motion: ex.case.motion,
                    modes: args.modes,
                    order: *order,
                    t_end: ex.case.t_end,
                    output_every: args.output_every,
                };
                let (t, u2) = req.run()?;
                let cmp = compare(&ex.response, &t, &u2)?;
                Ok(Row {
                    case: ex.case,
                    order: *order,
                    peak_over_l: cmp.peak_exact / beam.length,
                    cmp,
                    u2,
                })
            })
            .collect();
        match results.into_iter().collect::<Result<Vec<Row>, _>>() {
            Ok(r) => {
                rows.extend(r);
                orders_done.push(*order);
            }
            Err(e) => eprintln!("order {order}: skipped, the engine refused or failed: {e}"),
        }
    }
    if rows.is_empty() {
        return Err("no model order could be run".into());
    }

    let mut csv = String::from(
        "scene,amplitude,peak_over_L,peak_exact,peak_model,order,err_peak_rel,err_max_rel\n",
    );
    for r in &rows {
        writeln!(
            csv,
            "{},{},{:.6},{:.9},{:.9},{},{:.6e},{:.6e}",
            r.case.scene,
            r.case.amplitude,
            r.peak_over_l,
            r.cmp.peak_exact,
            r.cmp.peak_model,
            r.order,
            r.cmp.err_peak_rel,
            r.cmp.err_max_rel
        )?;
    }
    std::fs::write(args.out.join("exact_vs_hdv.csv"), &csv)?;
    print!("{csv}");

    let mut fits = String::from("scene,order,metric,c,free_exponent\n");
    for scene in ["lateral", "spin-up"] {
        for order in &orders_done {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.case.scene == scene && r.order == *order)
                .collect();
            for (metric, get) in [
                (
                    "err_peak_rel",
                    (|r: &Row| r.cmp.err_peak_rel) as fn(&Row) -> f64,
                ),
                ("err_max_rel", |r: &Row| r.cmp.err_max_rel),
            ] {
                let pts: Vec<(f64, f64)> = sel.iter().map(|r| (r.peak_over_l, get(r))).collect();
                let (c, p) = fit(&pts);
                writeln!(fits, "{scene},{order},{metric},{c:.4},{p:.3}")?;
            }
        }
    }
    std::fs::write(args.out.join("fit.csv"), &fits)?;
    print!("{fits}");

    // The a-posteriori estimate (`kanegen simulate --linearization-error`):
    // order 3 against order 1, without the exact beam, against order 1's
    // true error. For planar motion the transverse tip displacement is
    // |tip_u2|, so these are `kanegen_engine::linearization::compare`'s
    // measures.
    if orders_done.contains(&1) && orders_done.contains(&3) {
        let mut est = String::from(
            "scene,amplitude,peak_over_L,err1_max_rel,est_max_rel,est_over_err_max,err1_peak_rel,est_peak_rel,est_over_err_peak,err3_max_rel,err3_over_err1_max,err3_peak_rel,err3_over_err1_peak\n",
        );
        for one in rows.iter().filter(|r| r.order == 1) {
            let Some(three) = rows.iter().find(|r| {
                r.order == 3
                    && r.case.scene == one.case.scene
                    && r.case.amplitude == one.case.amplitude
            }) else {
                continue;
            };
            let peak3 = three.cmp.peak_model;
            let est_max = one
                .u2
                .iter()
                .zip(&three.u2)
                .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()))
                / peak3;
            let est_peak = (one.cmp.peak_model - peak3).abs() / peak3;
            writeln!(
                est,
                "{},{},{:.6},{:.6e},{:.6e},{:.4},{:.6e},{:.6e},{:.4},{:.6e},{:.4},{:.6e},{:.4}",
                one.case.scene,
                one.case.amplitude,
                one.peak_over_l,
                one.cmp.err_max_rel,
                est_max,
                est_max / one.cmp.err_max_rel,
                one.cmp.err_peak_rel,
                est_peak,
                est_peak / one.cmp.err_peak_rel,
                three.cmp.err_max_rel,
                three.cmp.err_max_rel / one.cmp.err_max_rel,
                three.cmp.err_peak_rel,
                three.cmp.err_peak_rel / one.cmp.err_peak_rel,
            )?;
        }
        std::fs::write(args.out.join("estimate.csv"), &est)?;
        print!("{est}");
    }

    plot(&args.out.join("exact_vs_hdv.svg"), &rows, &orders_done)?;
    eprintln!(
        "wrote {}/exact_vs_hdv.csv, fit.csv, estimate.csv, exact_convergence.csv, exact_vs_hdv.svg in {:.0} s",
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// DejaVu Sans, the font the `kanegen` command embeds (its licence permits
/// bundling; see `cli/assets/`), so no system font is needed.
static FONT: &[u8] = include_bytes!("../../../../cli/assets/DejaVuSans.ttf");

/// The plot as SVG at `path` and as PNG beside it.
fn plot(
    path: &std::path::Path,
    rows: &[Row],
    orders: &[usize],
) -> Result<(), Box<dyn std::error::Error>> {
    let _ = plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT);
    draw(
        SVGBackend::new(path, (800, 560)).into_drawing_area(),
        rows,
        orders,
    )?;
    let png = path.with_extension("png");
    draw(
        BitMapBackend::new(&png, (800, 560)).into_drawing_area(),
        rows,
        orders,
    )
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    rows: &[Row],
    orders: &[usize],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let xs: Vec<f64> = rows.iter().map(|r| r.peak_over_l).collect();
    let es: Vec<f64> = rows
        .iter()
        .flat_map(|r| [r.cmp.err_peak_rel, r.cmp.err_max_rel])
        .filter(|e| *e > 0.0)
        .collect();
    let lo = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "kanegen vs geometrically exact beam (5 modes per field)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            ((lo(&xs) * 0.8)..(hi(&xs) * 1.25)).log_scale(),
            ((lo(&es) * 0.5)..(hi(&es) * 2.0)).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("peak |tip_u2| / L (exact beam)")
        .x_labels(12)
        .x_label_formatter(&|v| format!("{v:.2}"))
        .y_desc("error / peak")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    let mut k = 0;
    for scene in ["lateral", "spin-up"] {
        for order in orders {
            let color = palette[k % palette.len()];
            k += 1;
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.case.scene == scene && r.order == *order)
                .collect();
            let peak: Vec<(f64, f64)> = sel
                .iter()
                .map(|r| (r.peak_over_l, r.cmp.err_peak_rel))
                .filter(|p| p.1 > 0.0)
                .collect();
            let max: Vec<(f64, f64)> = sel
                .iter()
                .map(|r| (r.peak_over_l, r.cmp.err_max_rel))
                .filter(|p| p.1 > 0.0)
                .collect();
            chart
                .draw_series(LineSeries::new(peak.clone(), color.stroke_width(2)))?
                .label(format!("{scene}, order {order}: |peak error| / peak"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart.draw_series(peak.iter().map(|p| Circle::new(*p, 4, color.filled())))?;
            chart
                .draw_series(LineSeries::new(max.clone(), color.stroke_width(1)))?
                .label(format!("{scene}, order {order}: max_t |error| / peak"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1))
                });
            chart.draw_series(max.iter().map(|p| TriangleMarker::new(*p, 4, color)))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
