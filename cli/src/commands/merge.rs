//! `kanegen merge SHARD.csv... -o MAP.csv [--plot] [--tolerance TOL]`: join
//! the CSVs of `validity-map --shard K/N` runs into one map.
//!
//! The headers must match exactly (same keys, same metric). A point found in
//! several files is kept once (the first file's row; if the copies differ in
//! the measured values, the count is reported). Rows are sorted by their
//! grid indices (`i`, then `j`). Points of the grid found in no file are
//! listed as missing (a warning: the merged CSV is still written, and
//! `kanegen validity-map --resume` on it computes just those). With
//! `--plot`, the map is drawn as `MAP.png` and `MAP.svg` next to `MAP.csv`,
//! and the summary is written to `MAP.summary.md`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::CliError;
use crate::commands::validity_map;
use crate::heatmap;
use crate::sweep::{self, Record, Table};

/// The command line of `kanegen merge`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The shard CSVs written by `kanegen validity-map --shard K/N`.
    #[arg(value_name = "SHARD.csv", required = true, num_args = 1..)]
    pub shards: Vec<PathBuf>,
    /// The merged CSV (replaced only once complete).
    #[arg(short = 'o', long = "output", value_name = "MAP.csv", required = true)]
    pub output: PathBuf,
    /// Also draw the map (MAP.png, MAP.svg) and write MAP.summary.md.
    #[arg(long)]
    pub plot: bool,
    /// The tolerance for the plot and the summary: a fraction (0.05) or a
    /// percentage (5%); metres for max-abs-difference.
    #[arg(long, value_name = "TOL", default_value = "5%")]
    pub tolerance: String,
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
pub fn run(args: &Args) -> Result<(), CliError> {
    let tol = sweep::parse_tolerance(&args.tolerance)?;
    let mut first: Option<(Table, PathBuf)> = None;
    let mut rows: BTreeMap<Vec<usize>, Record> = BTreeMap::new();
    let (mut read, mut duplicates, mut conflicting) = (0usize, 0usize, 0usize);
    for path in &args.shards {
        let t = sweep::read_table(path)?;
        if t.torn {
            eprintln!(
                "warning: {}: ignored a torn last line (an interrupted write)",
                path.display()
            );
        }
        if let Some((f, fpath)) = &first
            && t.header != f.header
        {
            return Err(CliError {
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
                return Err(CliError::new(format!(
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
    let (mut table, _) = first.expect("at least one shard (clap requires it)");
    table.records = rows.into_values().collect();
    table.torn = false;

    let mut text = format!("{}\n", table.header);
    for r in &table.records {
        text.push_str(&r.to_line());
    }
    crate::atomic::write(&args.output, text.as_bytes())
        .map_err(|e| CliError::new(format!("{}: cannot write: {e}", args.output.display())))?;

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
    eprintln!(
        "merge: {} rows from {} files -> {} points of {} in {}{}",
        read,
        args.shards.len(),
        table.records.len(),
        total,
        args.output.display(),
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
    );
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
        eprintln!(
            "warning: {} of {total} points missing: {}{}",
            missing.len(),
            shown.join(", "),
            if missing.len() > 10 { ", ..." } else { "" }
        );
    }
    if args.plot {
        if table.records.is_empty() {
            return Err(CliError::new("merge --plot: no points to draw"));
        }
        let stem = args.output.with_extension("");
        heatmap::write(&table, tol, &stem).map_err(CliError::new)?;
        let summary = validity_map::summary(&table, tol, &grid, Some(&args.output));
        print!("{summary}");
        let md = stem.with_extension("summary.md");
        crate::atomic::write(&md, summary.as_bytes())
            .map_err(|e| CliError::new(format!("{}: cannot write: {e}", md.display())))?;
        eprintln!(
            "wrote {}, {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display(),
            md.display()
        );
    }
    Ok(())
}

fn shape(s: &[usize]) -> String {
    s.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("x")
}
