//! `kanegen`: derive, audit, generate and run the linearized equations of a
//! flexible beam on a moving base, and reproduce the seed paper's study of
//! classical linear (CL) modeling against the hybrid deformation variable
//! (HDV) modeling.
//!
//! Every command exits with a nonzero status on error, with a one-line reason
//! first (`error: ...`) and any detail after it.

//!
//! The command is a thin shell: it parses arguments, calls
//! [`kanegen_engine`] (scenes, runs, studies) and `kanegen` (derivation,
//! audit, generation), and prints and draws the results.

mod commands;
mod heatmap;
mod plot;
mod wpplot;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Errors are the engine's: a one-line reason, then detail lines.
pub use kanegen_engine::Error as CliError;

/// `NAME=VALUE` of `--constant`.
pub fn parse_constant(text: &str) -> Result<(String, f64), String> {
    let Some((name, value)) = text.split_once('=') else {
        return Err(format!("`{text}`: expected NAME=VALUE, e.g. m_tip=0.5"));
    };
    let name = name.trim();
    if name.is_empty() || !name.chars().all(|c| c.is_alphanumeric() || c == '_') {
        return Err(format!("`{text}`: `{name}` is not a constant name"));
    }
    match value.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok((name.to_string(), v)),
        _ => Err(format!(
            "`{text}`: `{}` is not a finite number",
            value.trim()
        )),
    }
}

/// Ctrl-C: remove the temporary files of outputs in progress, say which
/// were not finished, exit 130.
fn install_interrupt_handler() {
    let _ = ctrlc::set_handler(|| {
        let names: Vec<String> = kanegen_engine::output::abandon_unfinished()
            .iter()
            .map(|d| d.display().to_string())
            .collect();
        if names.is_empty() {
            eprintln!("interrupted: every output written so far is complete");
        } else {
            eprintln!(
                "interrupted: every output written so far is complete; not finished: {}",
                names.join(", ")
            );
        }
        std::process::exit(130);
    });
}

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
        /// Also estimate the linear model's own linearization error: run
        /// the scene again at order 3 and report, on standard error, how far
        /// order 1 is from it (relative to the peak tip deflection). The
        /// model must be accurate to order 3 (`hdv` is, `cl` is not).
        #[arg(long)]
        linearization_error: bool,
        /// Also draw the run: one panel per output over time, written to
        /// STEM.png and STEM.svg (after the rows, from the rows computed).
        #[arg(long, value_name = "STEM")]
        plot: Option<PathBuf>,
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
        /// With `--scene`: set a constant of the model (repeatable), e.g.
        /// `m_tip=0.5`; checked against the model and shown with the
        /// specialization.
        #[arg(long = "constant", value_name = "NAME=VALUE", value_parser = parse_constant)]
        constants: Vec<(String, f64)>,
        /// The order of the equations: keep every term of total degree at
        /// most K in the coordinates and their rates (1, 2 or 3; default
        /// 1, or the `--scene`'s `order`).
        #[arg(long, value_name = "K")]
        order: Option<u8>,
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
        /// Set a constant of the model (repeatable), e.g. `m_tip=0.5`;
        /// overrides the scene's.
        #[arg(long = "constant", value_name = "NAME=VALUE", value_parser = parse_constant)]
        constants: Vec<(String, f64)>,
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
    /// Export a scene for other tools: an FMU, C kernels, or state-space
    /// matrices.
    #[command(subcommand)]
    Export(commands::export::ExportCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    install_interrupt_handler();
    let result = match cli.command {
        Command::Simulate {
            scene,
            output,
            linearization_error,
            plot,
        } => commands::simulate::run(
            &scene,
            output.as_deref(),
            linearization_error,
            plot.as_deref(),
        ),
        Command::Reproduce { out, jobs, quick } => commands::reproduce::run(&out, jobs, quick),
        Command::Audit {
            model,
            format,
            scene,
            diff,
            constants,
            order,
        } => commands::audit::run(
            &model,
            format,
            scene.as_deref(),
            diff.as_deref(),
            &constants,
            order,
        ),
        Command::Generate {
            model,
            modes,
            scene,
            output,
            constants,
        } => commands::generate::run(
            &model,
            &modes,
            scene.as_deref(),
            output.as_deref(),
            &constants,
        ),
        Command::Bench { out, quick } => commands::bench::run(&out, quick),
        Command::ValidityMap(args) => commands::validity_map::run(&args),
        Command::Merge(args) => commands::merge::run(&args),
        Command::Frequencies(args) => commands::frequencies::run(&args),
        Command::Export(cmd) => commands::export::run(&cmd),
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
