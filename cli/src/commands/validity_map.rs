//! `kanegen validity-map SCENE.toml --vary KEY=START:STOP:COUNT [--vary ...]
//! [--metric ...] [--out DIR] [--tolerance TOL] [--resume] [--shard K/N]`:
//! where classical linear (CL) modeling can be trusted, over one or two
//! scene parameters. See [`crate::sweep`] for the grid, the CSV and the
//! sharding rule, [`crate::heatmap`] for the image.

use std::collections::BTreeSet;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::CliError;
use crate::heatmap;
use crate::scene::Scene;
use crate::sweep::{self, Appender, Grid, Metric, Shard, Table, Template, Vary};

/// The command line of `kanegen validity-map`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scene file (TOML); its `model` is ignored: every point runs CL
    /// and HDV.
    pub scene: PathBuf,
    /// A swept parameter: its dotted key in the scene file and COUNT evenly
    /// spaced values from START to STOP inclusive (e.g.
    /// `motion.w3.final=1:10:10`). Give it once (a line plot) or twice (a
    /// heat map).
    #[arg(long = "vary", value_name = "KEY=START:STOP:COUNT", required = true)]
    pub vary: Vec<String>,
    /// CL's error measure against HDV.
    #[arg(long, value_enum, default_value_t = Metric::PeakRelativeDifference)]
    pub metric: Metric,
    /// Output folder (created if missing): map.csv, map.png, map.svg,
    /// summary.md; with --shard, shard-K-of-N.csv only.
    #[arg(long, value_name = "DIR", default_value = "validity-map")]
    pub out: PathBuf,
    /// Where CL stops being trusted: a fraction (0.05) or a percentage (5%);
    /// metres for max-abs-difference.
    #[arg(long, value_name = "TOL", default_value = "5%")]
    pub tolerance: String,
    /// Continue the sweep in DIR: skip the points already in its CSV.
    #[arg(long)]
    pub resume: bool,
    /// Compute only the K-th of N disjoint slices (points whose number
    /// p = i * COUNT2 + j satisfies p mod N = K - 1); join them with
    /// `kanegen merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

/// The CSV's file name in DIR.
#[must_use]
pub fn csv_name(shard: Option<Shard>) -> String {
    match shard {
        None => "map.csv".to_string(),
        Some(s) => format!("shard-{}-of-{}.csv", s.k, s.n),
    }
}

/// Run the sweep.
///
/// # Errors
/// Bad arguments (one line each), an unwritable DIR, a CSV in DIR from
/// another sweep, or a model that cannot be assembled at some point. Every
/// point finished before an error stays in the CSV.
pub fn run(args: &Args) -> Result<(), CliError> {
    let started = Instant::now();
    let tol = sweep::parse_tolerance(&args.tolerance)?;
    let axes = args
        .vary
        .iter()
        .map(|s| Vary::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let grid = Grid::new(axes)?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    if args.jobs == Some(0) {
        return Err(CliError::new("--jobs 0: expected at least 1"));
    }
    let template = Template::load(&args.scene)?;
    let keys: Vec<String> = grid.axes.iter().map(|a| a.key.clone()).collect();

    // Every scene of this run, validated before any work.
    let mut scenes: Vec<(usize, Scene)> = Vec::new();
    for p in (0..grid.len()).filter(|p| shard.is_none_or(|s| s.owns(*p))) {
        let index = grid.index(p);
        let values = grid.values_at(&index);
        let overrides: Vec<(&str, f64)> = keys.iter().map(String::as_str).zip(values).collect();
        scenes.push((p, template.scene_with(&overrides)?));
    }

    std::fs::create_dir_all(&args.out).map_err(|e| {
        CliError::new(format!(
            "--out {}: cannot create the folder: {e}",
            args.out.display()
        ))
    })?;
    let csv = args.out.join(csv_name(shard));
    let header = sweep::header(&keys, args.metric).join(",");
    let mut done = BTreeSet::new();
    let appender = if csv.exists() {
        if !args.resume {
            return Err(CliError::new(format!(
                "{} exists: pass --resume to continue that sweep, or choose another --out",
                csv.display()
            )));
        }
        let table = sweep::read_table(&csv)?;
        check_resumable(&table, &header, &grid, &csv)?;
        if table.torn {
            eprintln!(
                "warning: {}: dropped a torn last line (an interrupted write); that point runs again",
                csv.display()
            );
        }
        done.extend(table.records.iter().map(|r| grid.point(&r.index)));
        Appender::open(&csv, &header, Some(table.complete_len))
    } else {
        Appender::open(&csv, &header, None)
    }
    .map_err(|e| CliError::new(format!("{}: cannot write: {e}", csv.display())))?;

    let todo: Vec<&(usize, Scene)> = scenes.iter().filter(|(p, _)| !done.contains(p)).collect();
    let threads = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    eprintln!(
        "validity-map: {} points{}, {} already in {}, {} to run on {threads} threads",
        scenes.len(),
        shard.map_or(String::new(), |s| format!(
            " (shard {}/{} of {})",
            s.k,
            s.n,
            grid.len()
        )),
        scenes.len() - todo.len(),
        csv.display(),
        todo.len()
    );
    let computed = sweep_points(&todo, &grid, args.metric, threads, appender)?;

    let table = sweep::read_table(&csv)?;
    let wall = started.elapsed();
    let mut text = summary(&table, tol, &grid.shape(), Some(&csv));
    text.push_str(&format!(
        "\nThis run: {computed} points computed in {} on {threads} threads (wall time).\n",
        human(wall)
    ));
    text.push_str(&format!("\nCommand: `{}`\n", command_line()));
    print!("{text}");
    match shard {
        None => {
            let stem = args.out.join("map");
            heatmap::write(&table, tol, &stem).map_err(CliError::new)?;
            let md = args.out.join("summary.md");
            crate::atomic::write(&md, text.as_bytes())
                .map_err(|e| CliError::new(format!("{}: cannot write: {e}", md.display())))?;
            eprintln!(
                "wrote {}, {}, {} and {}",
                csv.display(),
                stem.with_extension("png").display(),
                stem.with_extension("svg").display(),
                md.display()
            );
        }
        Some(s) => eprintln!(
            "wrote {} (shard {}/{}); join the shards with `kanegen merge SHARD.csv... -o MAP.csv --plot`",
            csv.display(),
            s.k,
            s.n
        ),
    }
    Ok(())
}

/// The CSV in DIR must come from the same sweep: same header, same grid,
/// same values at the same indices.
fn check_resumable(table: &Table, header: &str, grid: &Grid, csv: &Path) -> Result<(), CliError> {
    if table.header != header {
        return Err(CliError {
            reason: format!(
                "{}: its columns differ from this sweep's (another --vary or --metric?); remove it or choose another --out",
                csv.display()
            ),
            detail: vec![
                format!("  in the file: {}", table.header),
                format!("  this sweep:  {header}"),
            ],
        });
    }
    for r in &table.records {
        let expected = grid.values_at(&r.index);
        let same = r.grid == grid.shape()
            && expected
                .iter()
                .zip(&r.values)
                .all(|(a, b)| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300));
        if !same {
            return Err(CliError::new(format!(
                "{}: the row at {} has {} on a {} grid, but this sweep has {} there on a {} grid: another START:STOP:COUNT; remove it or choose another --out",
                csv.display(),
                index_label(&r.index),
                format_values(&r.values),
                shape_label(&r.grid),
                format_values(&expected),
                shape_label(&grid.shape())
            )));
        }
    }
    Ok(())
}

fn index_label(index: &[usize]) -> String {
    match index {
        [i] => format!("i={i}"),
        [i, j] => format!("i={i},j={j}"),
        _ => String::new(),
    }
}

fn shape_label(s: &[usize]) -> String {
    s.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("x")
}

fn format_values(v: &[f64]) -> String {
    v.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Run the points in parallel, appending each as it finishes. Returns how
/// many were computed.
fn sweep_points(
    todo: &[&(usize, Scene)],
    grid: &Grid,
    metric: Metric,
    threads: usize,
    appender: Appender,
) -> Result<usize, CliError> {
    if todo.is_empty() {
        return Ok(0);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| CliError::new(format!("cannot start the worker threads: {e}")))?;
    let bar = progress_bar(todo.len() as u64);
    let out = Mutex::new(appender);
    let error: Mutex<Option<CliError>> = Mutex::new(None);
    let finished = AtomicUsize::new(0);
    let start = Instant::now();
    let last_line = Mutex::new(Instant::now());
    pool.install(|| {
        todo.par_iter().with_max_len(1).for_each(|(p, scene)| {
            if error.lock().expect("lock").is_some() {
                return;
            }
            let index = grid.index(*p);
            let values = grid.values_at(&index);
            let result = sweep::measure(scene, metric, index, values, grid.shape()).and_then(|r| {
                let mut f = out.lock().expect("lock");
                f.append(&r).map_err(|e| {
                    CliError::new(format!("{}: cannot write: {e}", f.path().display()))
                })
            });
            if let Err(e) = result {
                let mut slot = error.lock().expect("lock");
                if slot.is_none() {
                    *slot = Some(e);
                }
                return;
            }
            let n = finished.fetch_add(1, Ordering::SeqCst) + 1;
            bar.inc(1);
            if bar.is_hidden() {
                let mut last = last_line.lock().expect("lock");
                if last.elapsed() > Duration::from_secs(10) || n == todo.len() {
                    let el = start.elapsed();
                    let eta = el.mul_f64((todo.len() - n) as f64 / n as f64);
                    eprintln!(
                        "validity-map: {n}/{} points, {} elapsed, about {} left",
                        todo.len(),
                        human(el),
                        human(eta)
                    );
                    *last = Instant::now();
                }
            }
        });
    });
    bar.finish_and_clear();
    let n = finished.load(Ordering::SeqCst);
    match error.into_inner().expect("lock") {
        Some(mut e) => {
            e.detail.push(format!(
                "the {n} points finished in this run are in the CSV; fix the cause and rerun with --resume"
            ));
            Err(e)
        }
        None => Ok(n),
    }
}

fn progress_bar(len: u64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("points [{bar:40}] {pos}/{len}, {elapsed} elapsed, ETA {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.enable_steady_tick(Duration::from_millis(500));
    bar
}

/// `1m 05s`, `12.3 s`.
#[must_use]
pub fn human(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s < 60.0 {
        format!("{s:.1} s")
    } else {
        let m = (s / 60.0).floor();
        format!("{m:.0} min {:02.0} s", s - 60.0 * m)
    }
}

fn command_line() -> String {
    let args: Vec<String> = std::env::args().collect();
    let mut parts = vec!["kanegen".to_string()];
    parts.extend(args.into_iter().skip(1).map(
        |a| {
            if a.contains(' ') { format!("'{a}'") } else { a }
        },
    ));
    parts.join(" ")
}

fn pct(a: usize, b: usize) -> String {
    if b == 0 {
        "-".into()
    } else {
        format!("{:.0} %", 100.0 * a as f64 / b as f64)
    }
}

/// Agreement of a prediction with a measurement over the points where both
/// are defined: `(agree, both defined, predicted only, measured only)`.
fn agreement(
    pairs: impl Iterator<Item = (Option<bool>, Option<bool>)>,
) -> (usize, usize, usize, usize) {
    let mut r = (0, 0, 0, 0);
    for (pred, meas) in pairs {
        if let (Some(p), Some(m)) = (pred, meas) {
            r.1 += 1;
            if p == m {
                r.0 += 1;
            } else if p {
                r.2 += 1;
            } else {
                r.3 += 1;
            }
        }
    }
    r
}

fn range_of(v: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    v.filter(|x| x.is_finite()).fold(None, |acc, x| match acc {
        None => Some((x, x)),
        Some((a, b)) => Some((a.min(x), b.max(x))),
    })
}

fn show_range(r: Option<(f64, f64)>, unit: &str) -> String {
    match r {
        None => "-".into(),
        Some((a, b)) if (a - b).abs() <= 1e-9 * a.abs().max(b.abs()) => {
            format!("{a:.4} {unit}").trim_end().to_string()
        }
        Some((a, b)) => format!("{a:.4} to {b:.4} {unit}").trim_end().to_string(),
    }
}

/// The summary (Markdown) of a validity map: points, where CL fails, and
/// how well the cheap predictors agree with the measurement.
#[must_use]
pub fn summary(table: &Table, tol: f64, shape: &[usize], csv: Option<&Path>) -> String {
    use std::fmt::Write as _;
    let m = table.metric;
    let rs = &table.records;
    let total: usize = shape.iter().product();
    let tol_text = match m {
        Metric::MaxAbsDifference => format!("{tol} m"),
        _ => format!("{} %", 100.0 * tol),
    };
    let mut s = String::new();
    let _ = writeln!(s, "# Validity map: CL against HDV, {}\n", m.name());
    if let Some(c) = csv {
        let _ = writeln!(s, "- CSV: `{}`", c.display());
    }
    for (a, key) in table.keys.iter().enumerate() {
        let r = range_of(rs.iter().map(|r| r.values[a]));
        let _ = writeln!(
            s,
            "- `{key}`: {} values, {}",
            shape.get(a).copied().unwrap_or(0),
            show_range(r, "")
        );
    }
    let cpu: f64 = rs.iter().map(|r| r.run_time).sum();
    let _ = writeln!(
        s,
        "- points: {} of {total} measured ({} missing); {} CPU time in all",
        rs.len(),
        total.saturating_sub(rs.len()),
        human(Duration::from_secs_f64(cpu))
    );
    let judged: Vec<_> = rs.iter().filter(|r| r.judgeable()).collect();
    let fails = judged
        .iter()
        .filter(|r| r.measured_fails(tol) == Some(true))
        .count();
    let diverged = judged.iter().filter(|r| r.cl_diverged).count();
    let _ = writeln!(
        s,
        "- tolerance: {tol_text}; CL fails (diverges, or {} above the tolerance) at {fails} of {} judged points ({}); it diverges at {diverged}",
        m.name(),
        judged.len(),
        pct(fails, judged.len())
    );
    let unjudged = rs.len() - judged.len();
    if unjudged > 0 {
        let _ = writeln!(
            s,
            "- not judged: {unjudged} points where the HDV reference diverged or a solver failed"
        );
    }
    let bounded = range_of(judged.iter().filter(|r| !r.cl_diverged).map(|r| r.metric));
    let _ = writeln!(
        s,
        "- {} where CL stays bounded: {}",
        m.name(),
        show_range(bounded, m.unit())
    );
    let _ = writeln!(s, "\n## Cheap predictors against the measurement\n");
    let crit = range_of(rs.iter().map(|r| r.pred.critical_speed));
    if crit.is_some() {
        let _ = writeln!(
            s,
            "- CL critical spin speed (CL's stiffness K - w^2 M of the bending modes loses definiteness at the first bending frequency): {}",
            show_range(crit, "rad/s")
        );
    }
    let div = agreement(rs.iter().map(|r| {
        (
            r.predicted_divergence(),
            r.judgeable().then_some(r.cl_diverged),
        )
    }));
    if div.1 > 0 {
        let _ = writeln!(
            s,
            "- CL diverges (predicted: the peak spin reaches the critical speed, or CL's first-mode stiffness turns negative): predictor and measurement agree at {} of {} points ({}); predicted only: {}, measured only: {}",
            div.0,
            div.1,
            pct(div.0, div.1),
            div.2,
            div.3
        );
    }
    let err = agreement(rs.iter().map(|r| {
        (
            r.predicted_error(m).map(|e| e.abs() > tol),
            r.measured_fails(tol)
                .filter(|_| !r.cl_diverged)
                .map(|_| r.metric > tol),
        )
    }));
    if err.1 > 0 {
        let _ = writeln!(
            s,
            "- error above the tolerance where CL stays bounded (predicted: the geometric to elastic stiffness ratio of the first bending mode, HDV minus CL, above the tolerance): agree at {} of {} points ({}); predicted only: {}, measured only: {}",
            err.0,
            err.1,
            pct(err.0, err.1),
            err.2,
            err.3
        );
    }
    let buck = agreement(
        rs.iter()
            .map(|r| (r.predicted_buckling(), Some(r.hdv_diverged))),
    );
    if rs.iter().any(|r| r.predicted_buckling().is_some()) {
        let _ = writeln!(
            s,
            "- HDV buckles (predicted: the peak axial acceleration reaches the buckling acceleration {}): agree at {} of {} points ({})",
            show_range(range_of(rs.iter().map(|r| r.pred.buckling_accel)), "m/s^2"),
            buck.0,
            buck.1,
            pct(buck.0, buck.1)
        );
    }
    let all = agreement(
        rs.iter()
            .map(|r| (r.predicted_fails(m, tol), r.measured_fails(tol))),
    );
    if all.1 > 0 {
        let _ = writeln!(
            s,
            "- **CL fails, all predictors combined vs measured: agree at {} of {} points ({})**; predicted only: {}, measured only: {}",
            all.0,
            all.1,
            pct(all.0, all.1),
            all.2,
            all.3
        );
    } else {
        let _ = writeln!(s, "- no cheap predictor applies to this sweep");
    }
    s
}
