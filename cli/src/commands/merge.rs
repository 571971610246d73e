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

use std::path::PathBuf;

use kanegen_engine::validity;

use crate::CliError;
use crate::heatmap;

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

/// Merge the shards (and with `--plot`, draw and summarize the map).
///
/// # Errors
/// As [`validity::merge`], or a map that cannot be drawn.
pub fn run(args: &Args) -> Result<(), CliError> {
    let m = validity::merge(
        &args.shards,
        &args.output,
        &args.tolerance,
        &|line: &str| {
            eprintln!("{line}");
        },
    )?;
    if args.plot {
        let (summary, md) = validity::merge_summary(&m, &args.output)?;
        let stem = args.output.with_extension("");
        heatmap::write(&m.table, m.tolerance, &stem).map_err(CliError::new)?;
        print!("{summary}");
        eprintln!(
            "wrote {}, {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display(),
            md.display()
        );
    }
    Ok(())
}
