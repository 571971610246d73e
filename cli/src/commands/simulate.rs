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
/// A solver failure writes the rows computed so far and is an error.
///
/// # Errors
/// A bad scene, a model that cannot be derived or assembled, a solver
/// failure, or an output that cannot be written.
pub fn run(scene_path: &Path, output: Option<&Path>) -> Result<(), CliError> {
    let scene = Scene::load(scene_path)?;
    let history = engine::run(&scene, &|_| {})?;
    let write = |w: &mut dyn Write| engine::write_csv(w, &history, &scene.solve.outputs);
    match output {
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
            Ok(())
        }
        Some(Stop::SolverFailed { time, message }) => Err(CliError {
            reason: format!(
                "the solver stopped at t = {time} s; the rows computed until then were written"
            ),
            detail: vec![message.clone()],
        }),
    }
}
