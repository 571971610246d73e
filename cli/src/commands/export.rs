//! `kanegen export {fmu,c,state-space} SCENE.toml -o OUT`.

use std::path::PathBuf;

use clap::Subcommand;
use kanegen_engine::Scene;
use kanegen_engine::export;

use crate::CliError;

/// What to export.
#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// A self-contained FMI 2.0 FMU (model exchange and co-simulation) of
    /// the scene's specialized kernel, compiled for this platform with the
    /// system C compiler (`cc`, or `$CC`).
    Fmu {
        /// The scene file (TOML).
        scene: PathBuf,
        /// The FMU to write.
        #[arg(short, long, value_name = "OUT.fmu")]
        output: PathBuf,
    },
    /// A C99 header and source of the scene's specialized kernel
    /// (right-hand side, outputs, Jacobian, state layout), no dependencies.
    C {
        /// The scene file (TOML).
        scene: PathBuf,
        /// The folder to write into (created if missing).
        #[arg(short, long, value_name = "DIR")]
        output: PathBuf,
        /// The C identifier prefixed to every symbol and naming the files
        /// (`PREFIX.h`, `PREFIX.c`, `PREFIX_rhs`, ...); default: the scene
        /// file's stem, made an identifier (`lateral-translation.toml` gives
        /// `lateral_translation`).
        #[arg(long, value_name = "PREFIX")]
        prefix: Option<String>,
    },
    /// The matrices `A, B, C, D`, the initial state and the names of states,
    /// inputs and outputs, as JSON, for a scene whose system is
    /// time-invariant after specialization.
    StateSpace {
        /// The scene file (TOML).
        scene: PathBuf,
        /// The JSON file to write.
        #[arg(short, long, value_name = "SS.json")]
        output: PathBuf,
        /// Freeze a time-varying system's coefficients at this time, s (the
        /// motion's values and rates at that instant): a frozen-time
        /// linearization, exact at that instant only, not a time average.
        #[arg(long, value_name = "TIME")]
        at: Option<f64>,
    },
}

/// Run one export.
///
/// # Errors
/// A bad scene, a scene the format cannot carry, a missing tool, or an
/// output that cannot be written.
pub fn run(cmd: &ExportCommand) -> Result<(), CliError> {
    match cmd {
        ExportCommand::Fmu { scene, output } => {
            let started = std::time::Instant::now();
            let scene = Scene::load(scene)?;
            export::fmu::fmu(&scene, output)?;
            eprintln!(
                "wrote {} ({:.2} s)",
                output.display(),
                started.elapsed().as_secs_f64()
            );
            Ok(())
        }
        ExportCommand::C {
            scene,
            output,
            prefix,
        } => {
            let scene = Scene::load(scene)?;
            let prefix = prefix.clone().unwrap_or_else(|| scene.ident());
            let files = export::c::c_files(&scene, &prefix)?;
            export::c::write_files(&files, output)?;
            Ok(())
        }
        ExportCommand::StateSpace { scene, output, at } => {
            let scene = Scene::load(scene)?;
            let json = export::state_space::state_space_json(&scene, *at)?;
            kanegen_engine::output::write(output, json.as_bytes())
                .map_err(|e| CliError::new(format!("{}: cannot write: {e}", output.display())))
        }
    }
}
