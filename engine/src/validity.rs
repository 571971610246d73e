//! Validity maps: where classical linear (CL) modeling can be trusted, over
//! one or two scene parameters (the study behind `kanegen validity-map` and
//! `kanegen merge`). See [`crate::sweep`] for the grid, the CSV and the
//! sharding rule.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::Error;
use crate::reproduce::Progress;
use crate::sweep::{self, Appender, Grid, Metric, Record, Shard, Table, Template, Vary};
use kanegen::scene_file::Scene;

/// A validity-map sweep to run.
#[derive(Debug, Clone)]
pub struct MapRequest {
    /// The scene file; its `model` is ignored: every point runs CL and HDV.
    pub scene: PathBuf,
    /// `KEY=START:STOP:COUNT`, once or twice.
    pub vary: Vec<String>,
    /// CL's error measure against HDV.
    pub metric: Metric,
    /// Output folder.
    pub out: PathBuf,
    /// A fraction (0.05) or a percentage (5%); metres for max-abs-difference.
    pub tolerance: String,
    /// Skip the points already in the folder's CSV.
    pub resume: bool,
    /// `K/N`: compute only that slice.
    pub shard: Option<String>,
    /// Worker threads (default: all cores).
    pub jobs: Option<usize>,
    /// Constants set on every point (`--constant NAME=VALUE`).
    pub constants: Vec<(String, f64)>,
    /// The command line, for the summary.
    pub command: String,
}

/// What a finished sweep leaves for the front end to show.
#[derive(Debug)]
pub struct MapOutcome {
    /// The whole table (this run's points and earlier ones).
    pub table: Table,
    /// The tolerance, parsed.
    pub tolerance: f64,
    /// The CSV written.
    pub csv: PathBuf,
    /// The shard computed, if any.
    pub shard: Option<Shard>,
    /// The summary (Markdown), also written to `summary.md` without a shard.
    pub summary: String,
    /// Where the summary went, if written.
    pub summary_file: Option<PathBuf>,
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
pub fn run(
    args: &MapRequest,
    progress: &dyn Progress,
    log: &(dyn Fn(&str) + Sync),
) -> Result<MapOutcome, Error> {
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
        return Err(Error::new("--jobs 0: expected at least 1"));
    }
    let template = Template::load(&args.scene)?;
    let known = sweep::numeric_keys(&*template.scene.system()?);
    for axis in &grid.axes {
        sweep::check_key(&axis.key, &known)?;
    }
    let keys: Vec<String> = grid.axes.iter().map(|a| a.key.clone()).collect();

    // Every scene of this run, validated before any work.
    let mut scenes: Vec<(usize, Scene)> = Vec::new();
    for p in (0..grid.len()).filter(|p| shard.is_none_or(|s| s.owns(*p))) {
        let index = grid.index(p);
        let values = grid.values_at(&index);
        let overrides: Vec<(&str, f64)> = keys.iter().map(String::as_str).zip(values).collect();
        let mut scene = template.scene_with(&overrides)?;
        scene.set_constants(&args.constants);
        scenes.push((p, scene));
    }

    std::fs::create_dir_all(&args.out).map_err(|e| {
        Error::new(format!(
            "--out {}: cannot create the folder: {e}",
            args.out.display()
        ))
    })?;
    let csv = args.out.join(csv_name(shard));
    let header = sweep::header(&keys, args.metric).join(",");
    let mut done = BTreeSet::new();
    let appender = if csv.exists() {
        if !args.resume {
            return Err(Error::new(format!(
                "{} exists: pass --resume to continue that sweep, or choose another --out",
                csv.display()
            )));
        }
        let table = sweep::read_table(&csv)?;
        check_resumable(&table, &header, &grid, &csv)?;
        if table.torn {
            log(&format!(
                "warning: {}: dropped a torn last line (an interrupted write); that point runs again",
                csv.display()
            ));
        }
        done.extend(table.records.iter().map(|r| grid.point(&r.index)));
        Appender::open(&csv, &header, Some(table.complete_len))
    } else {
        Appender::open(&csv, &header, None)
    }
    .map_err(|e| Error::new(format!("{}: cannot write: {e}", csv.display())))?;

    let todo: Vec<&(usize, Scene)> = scenes.iter().filter(|(p, _)| !done.contains(p)).collect();
    let threads = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    log(&format!(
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
    ));
    let computed = sweep_points(&todo, &grid, args.metric, threads, appender, progress)?;

    let table = sweep::read_table(&csv)?;
    let wall = started.elapsed();
    let mut text = summary(&table, tol, &grid.shape(), Some(&csv));
    text.push_str(&format!(
        "\nThis run: {computed} points computed in {} on {threads} threads (wall time).\n",
        human(wall)
    ));
    text.push_str(&format!("\nCommand: `{}`\n", args.command));
    let summary_file = if shard.is_none() {
        let md = args.out.join("summary.md");
        crate::output::write(&md, text.as_bytes())
            .map_err(|e| Error::new(format!("{}: cannot write: {e}", md.display())))?;
        Some(md)
    } else {
        None
    };
    Ok(MapOutcome {
        table,
        tolerance: tol,
        csv,
        shard,
        summary: text,
        summary_file,
    })
}

/// The CSV in DIR must come from the same sweep: same header, same grid,
/// same values at the same indices.
fn check_resumable(table: &Table, header: &str, grid: &Grid, csv: &Path) -> Result<(), Error> {
    if table.header != header {
        return Err(Error {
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
            return Err(Error::new(format!(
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
    progress: &dyn Progress,
) -> Result<usize, Error> {
    if todo.is_empty() {
        return Ok(0);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::new(format!("cannot start the worker threads: {e}")))?;
    progress.start("points", todo.len() as u64);
    let out = Mutex::new(appender);
    let error: Mutex<Option<Error>> = Mutex::new(None);
    let finished = AtomicUsize::new(0);
    pool.install(|| {
        todo.par_iter().with_max_len(1).for_each(|(p, scene)| {
            if error.lock().expect("lock").is_some() {
                return;
            }
            let index = grid.index(*p);
            let values = grid.values_at(&index);
            let result = sweep::measure(scene, metric, index, values, grid.shape()).and_then(|r| {
                let mut f = out.lock().expect("lock");
                f.append(&r)
                    .map_err(|e| Error::new(format!("{}: cannot write: {e}", f.path().display())))
            });
            if let Err(e) = result {
                let mut slot = error.lock().expect("lock");
                if slot.is_none() {
                    *slot = Some(e);
                }
                return;
            }
            let n = finished.fetch_add(1, Ordering::SeqCst) + 1;
            progress.set(n as u64);
        });
    });
    progress.finish();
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
    let (judged_model, reference) = m.judged();
    let _ = writeln!(
        s,
        "# Validity map: {judged_model} against {reference}, {}\n",
        m.name()
    );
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
        .filter(|r| r.measured_fails(m, tol) == Some(true))
        .count();
    let diverged = judged.iter().filter(|r| r.cl_diverged).count();
    if m == Metric::HdvLinearizationError {
        let _ = writeln!(
            s,
            "- tolerance: {tol_text}; linear HDV fails ({} above the tolerance) at {fails} of {} judged points ({}); CL diverges at {diverged}",
            m.name(),
            judged.len(),
            pct(fails, judged.len())
        );
    } else {
        let _ = writeln!(
            s,
            "- tolerance: {tol_text}; CL fails (diverges, or {} above the tolerance) at {fails} of {} judged points ({}); it diverges at {diverged}",
            m.name(),
            judged.len(),
            pct(fails, judged.len())
        );
    }
    let unjudged = rs.len() - judged.len();
    if unjudged > 0 {
        let _ = writeln!(
            s,
            "- not judged: {unjudged} points where the HDV reference diverged or a solver failed"
        );
    }
    let judges_cl = judged_model == "CL";
    let bounded = range_of(
        judged
            .iter()
            .filter(|r| !judges_cl || !r.cl_diverged)
            .map(|r| r.metric),
    );
    let _ = writeln!(
        s,
        "- {} {}: {}",
        m.name(),
        if judges_cl {
            "where CL stays bounded"
        } else {
            "over the judged points"
        },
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
            r.measured_fails(m, tol)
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
            .map(|r| (r.predicted_fails(m, tol), r.measured_fails(m, tol))),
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

fn same_measurement(a: &Record, b: &Record) -> bool {
    let eq = |x: f64, y: f64| x == y || (x.is_nan() && y.is_nan());
    eq(a.metric, b.metric) && a.cl_diverged == b.cl_diverged && a.status == b.status
}

/// Merge the shards.
///
/// # Errors
/// An unreadable or malformed CSV, headers or grids that differ, or an
/// output that cannot be written.
pub fn merge(
    shards: &[PathBuf],
    output: &Path,
    tolerance: &str,
    log: &dyn Fn(&str),
) -> Result<MergeOutcome, Error> {
    let tol = sweep::parse_tolerance(tolerance)?;
    let mut first: Option<(Table, PathBuf)> = None;
    let mut rows: BTreeMap<Vec<usize>, Record> = BTreeMap::new();
    let (mut read, mut duplicates, mut conflicting) = (0usize, 0usize, 0usize);
    for path in shards {
        let t = sweep::read_table(path)?;
        if t.torn {
            log(&format!(
                "warning: {}: ignored a torn last line (an interrupted write)",
                path.display()
            ));
        }
        if let Some((f, fpath)) = &first
            && t.header != f.header
        {
            return Err(Error {
                reason: format!(
                    "{}: its header differs from {}'s: not shards of one sweep",
                    path.display(),
                    fpath.display()
                ),
                detail: vec![
                    format!("  {}: {}", fpath.display(), f.header),
                    format!("  {}: {}", path.display(), t.header),
                ],
            });
        }
        for r in &t.records {
            read += 1;
            if let Some(f) = rows.values().next()
                && f.grid != r.grid
            {
                return Err(Error::new(format!(
                    "{}: a row on a {} grid, but the others are on a {} grid: not shards of one sweep",
                    path.display(),
                    shape(&r.grid),
                    shape(&f.grid)
                )));
            }
            match rows.get(&r.index) {
                Some(old) => {
                    duplicates += 1;
                    if !same_measurement(old, r) {
                        conflicting += 1;
                    }
                }
                None => {
                    rows.insert(r.index.clone(), r.clone());
                }
            }
        }
        if first.is_none() {
            first = Some((t, path.clone()));
        }
    }
    let (mut table, _) = first.ok_or_else(|| Error::new("merge: no shard CSV given"))?;
    table.records = rows.into_values().collect();
    table.torn = false;

    let mut text = format!("{}\n", table.header);
    for r in &table.records {
        text.push_str(&r.to_line());
    }
    crate::output::write(output, text.as_bytes())
        .map_err(|e| Error::new(format!("{}: cannot write: {e}", output.display())))?;

    let grid = table
        .records
        .first()
        .map(|r| r.grid.clone())
        .unwrap_or_default();
    let total: usize = grid.iter().product();
    let mut missing = Vec::new();
    if !grid.is_empty() {
        let have: std::collections::BTreeSet<&Vec<usize>> =
            table.records.iter().map(|r| &r.index).collect();
        for p in 0..total {
            let index = if grid.len() == 2 {
                vec![p / grid[1], p % grid[1]]
            } else {
                vec![p]
            };
            if !have.contains(&index) {
                missing.push(index);
            }
        }
    }
    log(&format!(
        "merge: {} rows from {} files -> {} points of {} in {}{}",
        read,
        shards.len(),
        table.records.len(),
        total,
        output.display(),
        if duplicates > 0 {
            format!(
                " ({duplicates} duplicates dropped{})",
                if conflicting > 0 {
                    format!(", {conflicting} of them with different values: the first file's kept")
                } else {
                    String::new()
                }
            )
        } else {
            String::new()
        }
    ));
    if !missing.is_empty() {
        let shown: Vec<String> = missing
            .iter()
            .take(10)
            .map(|ix| match ix.as_slice() {
                [i, j] => format!("(i={i}, j={j})"),
                [i] => format!("(i={i})"),
                _ => String::new(),
            })
            .collect();
        log(&format!(
            "warning: {} of {total} points missing: {}{}",
            missing.len(),
            shown.join(", "),
            if missing.len() > 10 { ", ..." } else { "" }
        ));
    }
    Ok(MergeOutcome {
        table,
        tolerance: tol,
        grid,
        missing: missing.len(),
    })
}

/// What `merge` leaves for the front end: the merged table, to draw.
#[derive(Debug)]
pub struct MergeOutcome {
    /// The merged table.
    pub table: Table,
    /// The tolerance, parsed.
    pub tolerance: f64,
    /// The grid's shape.
    pub grid: Vec<usize>,
    /// Points of the grid found in no shard.
    pub missing: usize,
}

/// Write a merged map's summary next to its CSV (`MAP.summary.md`) and
/// return it.
///
/// # Errors
/// The summary cannot be written, or there are no points.
pub fn merge_summary(m: &MergeOutcome, output: &Path) -> Result<(String, PathBuf), Error> {
    if m.table.records.is_empty() {
        return Err(Error::new("merge --plot: no points to draw"));
    }
    let summary = summary(&m.table, m.tolerance, &m.grid, Some(output));
    let md = output.with_extension("").with_extension("summary.md");
    crate::output::write(&md, summary.as_bytes())
        .map_err(|e| Error::new(format!("{}: cannot write: {e}", md.display())))?;
    Ok((summary, md))
}

fn shape(s: &[usize]) -> String {
    s.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("x")
}
