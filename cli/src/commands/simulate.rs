//! `kanegen simulate SCENE.toml [-o OUT.csv]`.

use std::io::Write;
use std::path::Path;

use crate::CliError;
use crate::atomic::AtomicFile;
use crate::engine::{self, Stop};
use crate::scene::Scene;

/// Run one scene and write its CSV (to `output`, or standard output).
///
/// A run that diverges (a tip displacement beyond the beam length) is not an
/// error: the rows up to the divergence are written and a warning says when.
/// A solver failure is an error: the rows computed so far are written to
/// `OUT.incomplete.csv` (marked incomplete by its name), and an existing
/// `OUT.csv` is left untouched, so a failed rerun never destroys a finished
/// result.
///
/// # Errors
/// A bad scene, a model that cannot be derived or assembled, a solver
/// failure, or an output that cannot be written.
pub fn run(scene_path: &Path, output: Option<&Path>) -> Result<(), CliError> {
    let scene = Scene::load(scene_path)?;
    let history = engine::run(&scene, &|_| {})?;
    let write = |w: &mut dyn Write| engine::write_csv(w, &history, &scene.solve.outputs);
    let failed = matches!(history.stop, Some(Stop::SolverFailed { .. }));
    let incomplete = output.map(incomplete_path);
    let target = if failed {
        incomplete.as_deref()
    } else {
        output
    };
    match target {
        Some(path) => {
            let mut f = AtomicFile::create(path)
                .map_err(|e| CliError::new(format!("{}: cannot create: {e}", path.display())))?;
            write(&mut f)
                .and_then(|()| f.commit())
                .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))?;
        }
        None => {
            let stdout = std::io::stdout();
            let mut lock = stdout.lock();
            write(&mut lock).map_err(|e| CliError::new(format!("standard output: {e}")))?;
        }
    }
    match &history.stop {
        None => Ok(()),
        Some(Stop::Diverged { time, reason }) => {
            eprintln!(
                "warning: the {} model diverged at t = {time} s ({reason}); the rows stop there",
                history.model
            );
            eprintln!(
                "cause: a motion-dependent stiffness made the linearized system unstable (for CL: a spin \
                 above the first bending frequency, which CL cannot stiffen against); remedy: use the hdv \
                 model, or check the motion with `kanegen frequencies`"
            );
            Ok(())
        }
        Some(Stop::SolverFailed { time, message }) => Err(CliError {
            reason: match &incomplete {
                Some(p) => format!(
                    "the solver stopped at t = {time} s; the rows computed until then are in {} (incomplete)",
                    p.display()
                ),
                None => {
                    format!("the solver stopped at t = {time} s; the rows above are incomplete")
                }
            },
            detail: vec![message.clone()],
        }),
    }
}

/// `OUT.csv` -> `OUT.incomplete.csv`.
fn incomplete_path(path: &Path) -> std::path::PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(|| "out".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(|| "csv".into(), |e| e.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.incomplete.{ext}"))
}
