//! `kanegen export c`: the scene's specialized kernel as C99.
//!
//! Writes `DIR/PREFIX.h` and `DIR/PREFIX.c` (see [`kanegen::emit_c`] for
//! what they contain): the state layout and names, the scene's constants and
//! initial state, `PREFIX_init` (assembles the matrices for any constant
//! values when the kernels separate in the constants,
//! `PREFIX_CONSTANTS_TUNABLE`), `PREFIX_rhs`, `PREFIX_jacobian` and
//! `PREFIX_outputs`, with the scene's motion profiles built in and the
//! signals of kind `input` read from `u`.
//!
//! A user needs a C99 compiler and the C math library (`-lm`); the C has no
//! other dependency and never allocates.

use std::io::Write as _;
use std::path::Path;

use kanegen::emit_c::{CExport, CSignal, check_prefix, emit_c};
use kanegen_runtime::generic::separate::{Separated, separate};
use kanegen_runtime::generic::{Parameters, output_matrices, term_matrices};
use kanegen_runtime::profile::Profile;
use kanegen_runtime::system::Outputs as _;

use crate::output::AtomicFile;
use crate::run::{Specialize, assemble_with, initial_state};
use crate::{Error, Scene};

/// How closely the separated kernels must reproduce the direct assembly at
/// the scene's constants (largest difference over the largest entry of each
/// matrix). The quadrature converges to about `1e-13` relative to the
/// integrand's magnitude and the separation only rescales the variable, so a
/// larger difference is a bug, not rounding.
pub const SEPARATION_TOLERANCE: f64 = 1e-12;

/// The emitted C files of one scene.
#[derive(Clone, Debug)]
pub struct CFiles {
    /// File name of the header (`PREFIX.h`).
    pub header_name: String,
    /// The header's text.
    pub header: String,
    /// File name of the source (`PREFIX.c`).
    pub source_name: String,
    /// The source's text.
    pub source: String,
    /// Whether `PREFIX_init` assembles for any constants
    /// (`PREFIX_CONSTANTS_TUNABLE`).
    pub tunable: bool,
}

/// Emit the scene's specialized kernel as C, with symbols prefixed `prefix_`.
///
/// # Errors
/// A prefix that is not a C identifier, a scene that cannot be assembled,
/// or a kernel the separation check rejects (an internal error).
pub fn c_files(scene: &Scene, prefix: &str) -> Result<CFiles, Error> {
    check_prefix(prefix).map_err(|e| Error::new(format!("export c: {e}")))?;
    let at = |what: &str| format!("{}: {what}", scene.file);
    let a = assemble_with(scene, Specialize::Scene)?;
    // The same specialization `assemble_with` ran, kept whole (the emitter
    // needs the signal classes and the scene spec too).
    let system = scene
        .system()
        .map_err(|e| Error::new(format!("model `{}`: {e}", scene.model)))?;
    let modes = scene.field_modes(&system).map_err(|e| Error::new(at(&e)))?;
    let spec = kanegen::specialize::specialize(&system, &scene.spec(&system), &modes)
        .map_err(|e| Error::new(at(&e.to_string())))?;
    if spec.system != *a.derived {
        return Err(Error::new(
            "internal error: export c: the specialization differs from the assembled system's",
        ));
    }
    let values: Vec<(String, f64)> = scene.constants();
    let constant_values: Vec<f64> = spec
        .system
        .constants
        .iter()
        .map(|c| {
            values
                .iter()
                .rev()
                .find(|(n, _)| n == c)
                .map(|(_, v)| *v)
                .ok_or_else(|| {
                    Error::new(at(&format!(
                        "model `{}` needs the constant `{c}`",
                        scene.model
                    )))
                })
        })
        .collect::<Result<_, _>>()?;
    let params = Parameters {
        constants: spec
            .system
            .constants
            .iter()
            .cloned()
            .zip(constant_values.iter().copied())
            .collect(),
        mode_counts: a.modes.iter().cloned().collect(),
        ..Parameters::default()
    };
    let model_err =
        |e: &dyn std::fmt::Display| Error::new(at(&format!("model `{}`: {e}", scene.model)));
    let (separated, not_tunable) =
        match separate(&spec.system, &params, SEPARATION_TOLERANCE).map_err(|e| model_err(&e))? {
            Ok(s) => (s, None),
            Err(why) => {
                let terms = term_matrices(&spec.system, &params).map_err(|e| model_err(&e))?;
                let outputs = output_matrices(&spec.system, &params).map_err(|e| model_err(&e))?;
                let kernel = why
                    .kernel
                    .as_ref()
                    .map(|k| format!(" (kernel `{}`)", kanegen::specialize::render_kernel(k)))
                    .unwrap_or_default();
                (
                    Separated::baked(&terms, &outputs),
                    Some(format!("{}: `{}`{kernel}", why.reason, why.constant)),
                )
            }
        };
    let profiles = a.system.motion().profiles();
    let signals: Vec<CSignal> = spec
        .system
        .signals
        .iter()
        .enumerate()
        .map(|(k, name)| {
            if scene.signal(name) == crate::Signal::Input {
                CSignal::Input
            } else {
                CSignal::Profile(profiles.get(k).cloned().unwrap_or(Profile::Zero))
            }
        })
        .collect();
    let mut buf = vec![0.0; a.system.output_names().len()];
    let x0 = initial_state(scene, &a, &mut buf)?;
    let x0: Vec<f64> = x0.iter().copied().collect();
    let out = emit_c(&CExport {
        spec: &spec,
        prefix,
        scene_file: &scene.file,
        constant_values: &constant_values,
        separated: &separated,
        not_tunable: not_tunable.clone(),
        signals: &signals,
        x0: &x0,
    })
    .map_err(|e| Error::new(at(&e.to_string())))?;
    Ok(CFiles {
        header_name: format!("{prefix}.h"),
        header: out.header,
        source_name: format!("{prefix}.c"),
        source: out.source,
        tunable: not_tunable.is_none(),
    })
}

/// Write the files into `dir` (created if missing). Both are written to
/// temporary files first and renamed into place only when both are
/// complete; a folder this call created is removed again on failure.
///
/// # Errors
/// The folder cannot be created or a file cannot be written; the message
/// names the path.
pub fn write_files(files: &CFiles, dir: &Path) -> Result<(), Error> {
    let created = if dir.is_dir() {
        false
    } else {
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::new(format!("{}: cannot create the folder: {e}", dir.display())))?;
        true
    };
    let result = (|| {
        let mut pending = Vec::new();
        for (name, text) in [
            (&files.header_name, &files.header),
            (&files.source_name, &files.source),
        ] {
            let path = dir.join(name);
            let cannot =
                |e: std::io::Error| Error::new(format!("{}: cannot write: {e}", path.display()));
            let mut f = AtomicFile::create(&path).map_err(cannot)?;
            f.write_all(text.as_bytes()).map_err(cannot)?;
            pending.push((path, f));
        }
        for (path, f) in pending {
            f.commit()
                .map_err(|e| Error::new(format!("{}: cannot write: {e}", path.display())))?;
        }
        Ok(())
    })();
    if result.is_err() && created {
        let _ = std::fs::remove_dir(dir);
    }
    result
}
