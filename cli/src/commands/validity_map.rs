//! `kanegen validity-map SCENE.toml --vary KEY=START:STOP:COUNT [--vary ...]
//! [--metric ...] [--out DIR] [--tolerance TOL] [--resume] [--shard K/N]`:
//! where classical linear (CL) modeling can be trusted, over one or two
//! scene parameters. The sweep is [`kanegen_engine::validity`]; this file
//! shows its progress and draws the map ([`crate::heatmap`]).

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use kanegen_engine::reproduce::Progress;
use kanegen_engine::sweep::Metric;
use kanegen_engine::validity::{self, MapRequest};

use crate::CliError;
use crate::commands::reproduce::Bar;
use crate::heatmap;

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
    /// CL's error measure against HDV: one of peak-relative-difference,
    /// max-abs-difference, frequency-error; or hdv-linearization-error,
    /// linear HDV's own error estimated by HDV at order 3 (it judges linear
    /// HDV, not CL).
    #[arg(
        long,
        value_name = "METRIC",
        default_value = "peak-relative-difference"
    )]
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
    /// Set a constant of the model at every point (repeatable), e.g.
    /// `m_tip=0.5`; overrides the scene's.
    #[arg(long = "constant", value_name = "NAME=VALUE", value_parser = crate::parse_constant)]
    pub constants: Vec<(String, f64)>,
}

/// Progress: a bar on a terminal, else a line every 10 s (batch logs).
struct Shown {
    bar: Bar,
    total: Mutex<(u64, Instant, Instant)>,
}

impl Progress for Shown {
    fn start(&self, label: &str, total: u64) {
        self.bar.start(label, total);
        if let Ok(mut t) = self.total.lock() {
            *t = (total, Instant::now(), Instant::now());
        }
    }

    fn set(&self, done: u64) {
        self.bar.set(done);
        if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            return;
        }
        if let Ok(mut t) = self.total.lock() {
            let (total, start, last) = *t;
            if last.elapsed() > Duration::from_secs(10) || done == total {
                let el = start.elapsed();
                let eta = el.mul_f64((total - done.min(total)) as f64 / done.max(1) as f64);
                eprintln!(
                    "validity-map: {done}/{total} points, {} elapsed, about {} left",
                    validity::human(el),
                    validity::human(eta)
                );
                t.2 = Instant::now();
            }
        }
    }

    fn finish(&self) {
        self.bar.finish();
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

/// Run the sweep, print its summary and draw the map.
///
/// # Errors
/// As [`validity::run`], or a map that cannot be drawn.
pub fn run(args: &Args) -> Result<(), CliError> {
    let request = MapRequest {
        scene: args.scene.clone(),
        vary: args.vary.clone(),
        metric: args.metric,
        out: args.out.clone(),
        tolerance: args.tolerance.clone(),
        resume: args.resume,
        shard: args.shard.clone(),
        jobs: args.jobs,
        constants: args.constants.clone(),
        command: command_line(),
    };
    let shown = Shown {
        bar: Bar::new("points [{bar:40}] {pos}/{len}, {elapsed} elapsed, ETA {eta}"),
        total: Mutex::new((0, Instant::now(), Instant::now())),
    };
    let outcome = validity::run(&request, &shown, &|line: &str| eprintln!("{line}"))?;
    print!("{}", outcome.summary);
    match (outcome.shard, &outcome.summary_file) {
        (None, Some(md)) => {
            let stem = args.out.join("map");
            heatmap::write(&outcome.table, outcome.tolerance, &stem).map_err(CliError::new)?;
            eprintln!(
                "wrote {}, {}, {} and {}",
                outcome.csv.display(),
                stem.with_extension("png").display(),
                stem.with_extension("svg").display(),
                md.display()
            );
        }
        (Some(s), _) => eprintln!(
            "wrote {} (shard {}/{}); join the shards with `kanegen merge SHARD.csv... -o MAP.csv --plot`",
            outcome.csv.display(),
            s.k,
            s.n
        ),
        (None, None) => {}
    }
    Ok(())
}
