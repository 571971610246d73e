//! `kanegen`: derive, audit, generate and run the linearized equations of a
//! flexible beam on a moving base, and reproduce the seed paper's study of
//! classical linear (CL) modeling against the hybrid deformation variable
//! (HDV) modeling.
//!
//! Every command exits with a nonzero status on error, with a one-line reason
//! first (`error: ...`) and any detail after it.

mod atomic;
mod commands;
mod engine;
mod heatmap;
mod judge;
mod plot;
mod report;
mod scene;
mod seeds;
mod sweep;
mod workprecision;
mod wpplot;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Kane's-method equations of flexible beams on moving bases: simulate
/// scenes, reproduce the seed paper, audit and generate the kernels.
#[derive(Debug, Parser)]
#[command(name = "kanegen", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one scene file and write the tip displacements as CSV
    /// (header `t,tip_u1,tip_u2,tip_u3`, metres and seconds).
    Simulate {
        /// The scene file (TOML).
        scene: PathBuf,
        /// Output CSV file; standard output when omitted. An existing file
        /// is replaced only once the new one is complete.
        #[arg(short, long, value_name = "OUT.csv")]
        output: Option<PathBuf>,
    },
    /// Reproduce the seed paper's five scenes (spin-up with Ts = 240 s and
    /// Ts = 15 s), each with CL and HDV: CSVs, plots (PNG, SVG) and
    /// report.md with a computed verdict on CL per scene.
    Reproduce {
        /// Output folder (created if missing).
        #[arg(long, value_name = "DIR", default_value = "kanegen-out")]
        out: PathBuf,
        /// Worker threads (default: the machine's cores).
        #[arg(long, value_name = "N")]
        jobs: Option<usize>,
        /// Coarser settings for tests: fewer modes where possible, looser
        /// tolerances, no plots.
        #[arg(long, hide = true)]
        quick: bool,
    },
    /// Show the derived equations of a model (`cl`, `hdv` or a description
    /// file).
    Audit {
        /// `cl`, `hdv`, or the path of a description file.
        model: String,
        /// Output format.
        #[arg(long, value_enum, default_value_t = commands::audit::Format::Markdown)]
        format: commands::audit::Format,
        /// Also list what specializing to this scene drops, and why.
        #[arg(long, value_name = "SCENE.toml")]
        scene: Option<PathBuf>,
        /// Show only the terms in which MODEL and OTHER differ.
        #[arg(long, value_name = "OTHER")]
        diff: Option<String>,
    },
    /// Print the generated kernel source for a model and mode counts, as
    /// `build.rs` would produce it.
    Generate {
        /// `cl`, `hdv`, or the path of a description file.
        model: String,
        /// Mode counts per field, in the description's field order
        /// (e.g. `2,3,0`).
        #[arg(long, value_name = "A,B,C", value_delimiter = ',', required = true)]
        modes: Vec<usize>,
        /// Specialize the kernel to this scene.
        #[arg(long, value_name = "SCENE.toml")]
        scene: Option<PathBuf>,
        /// Output file; standard output when omitted.
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// Work-precision benchmarks: error of the tip deflection history
    /// against a reference versus solve time, for every integrator, seed
    /// scene and model; CSV, diagrams (PNG, SVG) and summary.md.
    Bench {
        /// Output folder (created if missing).
        #[arg(long, value_name = "DIR", default_value = "kanegen-bench")]
        out: PathBuf,
        /// Smoke mode: one tiny case, a few seconds (what CI runs).
        #[arg(long)]
        quick: bool,
    },
    /// Where CL modeling can be trusted: sweep one or two scene parameters
    /// (`--vary KEY=START:STOP:COUNT`), run CL and HDV at each point, and
    /// write a CSV, a heat map (PNG, SVG) of CL's error and summary.md.
    ValidityMap(commands::validity_map::Args),
    /// Join the CSVs of `validity-map --shard K/N` runs into one map
    /// (`--plot` draws it).
    Merge(commands::merge::Args),
    /// Natural frequencies versus spin speed (Campbell diagram, PNG and
    /// SVG, CL and HDV side by side), stability, and CL's critical speed.
    Frequencies(commands::frequencies::FrequenciesArgs),
}

/// An error for the user: a one-line reason, then optional detail lines.
#[derive(Debug)]
pub struct CliError {
    /// The one-line reason.
    pub reason: String,
    /// Further lines (causes, hints).
    pub detail: Vec<String>,
}

impl CliError {
    /// An error with a reason only.
    pub fn new(reason: impl Into<String>) -> CliError {
        let reason: String = reason.into();
        // Keep the first line the reason; anything after it is detail.
        let mut lines = reason.lines();
        let first = lines.next().unwrap_or_default().to_string();
        let detail = lines.map(str::to_string).collect();
        CliError {
            reason: first,
            detail,
        }
    }
}

impl<E: std::fmt::Display> From<E> for CliError {
    fn from(e: E) -> CliError {
        CliError::new(e.to_string())
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    atomic::install_interrupt_handler();
    let result = match cli.command {
        Command::Simulate { scene, output } => commands::simulate::run(&scene, output.as_deref()),
        Command::Reproduce { out, jobs, quick } => commands::reproduce::run(&out, jobs, quick),
        Command::Audit {
            model,
            format,
            scene,
            diff,
        } => commands::audit::run(&model, format, scene.as_deref(), diff.as_deref()),
        Command::Generate {
            model,
            modes,
            scene,
            output,
        } => commands::generate::run(&model, &modes, scene.as_deref(), output.as_deref()),
        Command::Bench { out, quick } => commands::bench::run(&out, quick),
        Command::ValidityMap(args) => commands::validity_map::run(&args),
        Command::Merge(args) => commands::merge::run(&args),
        Command::Frequencies(args) => commands::frequencies::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", e.reason);
            for line in &e.detail {
                eprintln!("{line}");
            }
            ExitCode::FAILURE
        }
    }
}
