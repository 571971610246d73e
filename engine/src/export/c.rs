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

use kanegen::emit_c::{CDamping, CExport, CSignal, check_prefix, emit_c};
use kanegen_runtime::generic::damping::modal_damping;
use kanegen_runtime::generic::separate::Part;
use kanegen_runtime::generic::separate::{Separated, separate};
use kanegen_runtime::generic::{GenericSystem, Parameters, output_matrices, term_matrices};
use kanegen_runtime::ir::{DerivedSystem, TermKind};
use kanegen_runtime::profile::BoundMotion;
use kanegen_runtime::profile::Profile;
use kanegen_runtime::system::{FirstOrderSystem as _, Outputs as _};
use nalgebra::DMatrix;
use std::collections::BTreeMap;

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
    // The emitter bakes term matrices; a product term (a scene of order > 1)
    // has a tensor, and leaving it out would export the order-1 model.
    if !a.system.is_affine() {
        return Err(Error::new(at(&format!(
            "export c: `order = {}`: the equations keep products of the coordinates and their rates ({} nonlinear terms), and the C kernel (also an FMU's) is emitted for linear equations only; export the scene with `order = 1`, or simulate it with `kanegen simulate`",
            scene.order(),
            a.system.product_terms().len()
        ))));
    }
    // The emitter needs the whole specialization (signal classes, scene spec).
    let spec = a
        .specialized
        .as_ref()
        .ok_or_else(|| Error::new("internal error: export c: the scene was not specialized"))?;
    let system = scene
        .system()
        .map_err(|e| Error::new(format!("model `{}`: {e}", scene.model)))?;
    let constant_values: Vec<f64> = spec
        .system
        .constants
        .iter()
        .map(|c| {
            scene.constant(c).ok_or_else(|| {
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
    let (separated, mut not_tunable) =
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
    // By the model's fields; a field specialization left out has nothing
    // to damp.
    let ratios: BTreeMap<String, f64> = scene
        .field_damping(&system)
        .map_err(|e| Error::new(at(&e)))?
        .into_iter()
        .filter(|(f, _)| spec.system.fields.iter().any(|g| &g.name == f))
        .collect();
    let (damping, damping_why) = c_damping(
        &spec.system,
        &a.system,
        &params.constants,
        &ratios,
        &separated,
        not_tunable.is_none(),
    )
    .map_err(|e| Error::new(at(&e)))?;
    if not_tunable.is_none()
        && let Some(why) = damping_why
    {
        // Everything else separated, the damping does not: bake it all
        // (the matrices are then the scene's, consistently).
        not_tunable = Some(why);
    }
    let (separated, damping) =
        if not_tunable.is_some() && damping.iter().any(|d| !d.under_sqrt.is_empty()) {
            let terms = term_matrices(&spec.system, &params).map_err(|e| model_err(&e))?;
            let outputs = output_matrices(&spec.system, &params).map_err(|e| model_err(&e))?;
            let baked = c_damping(
                &spec.system,
                &a.system,
                &params.constants,
                &ratios,
                &separated,
                false,
            )
            .map_err(|e| Error::new(at(&e)))?
            .0;
            (Separated::baked(&terms, &outputs), baked)
        } else {
            (separated, damping)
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
        spec,
        prefix,
        scene_file: &scene.file,
        constant_values: &constant_values,
        separated: &separated,
        not_tunable: not_tunable.clone(),
        damping: &damping,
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

/// How closely the separated modal damping must reproduce the assembled one
/// at the scene's constants (largest difference over the largest entry): a
/// Cholesky and a symmetric eigen-decomposition of a small well-conditioned
/// block on top of [`SEPARATION_TOLERANCE`].
pub const DAMPING_TOLERANCE: f64 = 1e-10;

/// The modal damping of each damped field of `system` (the specialized
/// system, assembled as `assembled` with the scene's damping ratios).
///
/// `tunable`: separate it in the constants. That needs the field's mass
/// block `M_ff` and elastic stiffness block `K_ff` each to be one monomial
/// in the constants times a unit-body matrix (`rho L` and `EIzz / L^3` in
/// the shipped models): then `C_ff = sqrt(c_K c_M) N_C`, `N_C` the modal
/// damping of the unit-body blocks (see [`modal_damping`]: `C` scales as
/// `M sqrt(M^-1 K)`). Otherwise, or when not `tunable`, the scene's `C_ff`
/// is baked, and the second value says why it could not be separated.
///
/// # Errors
/// A separated damping that does not reproduce the assembled one (an
/// internal error).
fn c_damping(
    system: &DerivedSystem,
    assembled: &GenericSystem<BoundMotion>,
    constants: &BTreeMap<String, f64>,
    ratios: &BTreeMap<String, f64>,
    separated: &Separated,
    tunable: bool,
) -> Result<(Vec<CDamping>, Option<String>), String> {
    let c = assembled.damping_matrix();
    let mut out = Vec::new();
    let mut why = None;
    let no_motion = vec![[0.0; 2]; system.signals.len()];
    for blk in assembled.coordinate_layout() {
        let (o, k) = (blk.offset, blk.count);
        let c_ff = c.view((o, o), (k, k)).into_owned();
        if c_ff.iter().all(|x| *x == 0.0) {
            continue;
        }
        let field = blk.field.clone();
        let baked = CDamping {
            field: field.clone(),
            coeff: 1.0,
            under_sqrt: Vec::new(),
            matrix: c_ff.clone(),
        };
        if !tunable {
            out.push(baked);
            continue;
        }
        // The field's own blocks, each as `monomial * unit-body matrix`.
        let mut mass: Vec<Part> = Vec::new();
        let mut stiffness: Vec<Part> = Vec::new();
        for st in &separated.terms {
            let eq = &system.equations[st.equation];
            let term = &eq.terms[st.term];
            let Some(coord) = &term.coordinate else {
                continue;
            };
            if eq.field != field || coord.field != field || !term.motion.is_constant() {
                continue;
            }
            let factor = term.motion.eval(&no_motion);
            let dest = match coord.order {
                2 => &mut mass,
                0 if term.kind == TermKind::Stiffness => &mut stiffness,
                _ => continue,
            };
            for p in &st.parts {
                dest.push(Part {
                    coeff: p.coeff * factor,
                    constants: p.constants.clone(),
                    matrix: p.matrix.clone(),
                });
            }
        }
        let single = |parts: &[Part], what: &str| -> Result<Monomial, String> {
            let Some(first) = parts.first() else {
                return Err(format!("the field `{field}` has no {what} terms"));
            };
            if parts.iter().any(|p| p.constants != first.constants) {
                return Err(format!(
                    "the {what} of the field `{field}` is not one monomial in the constants times a unit-body matrix"
                ));
            }
            let mut m = DMatrix::zeros(k, k);
            for p in parts {
                m += &p.matrix * p.coeff;
            }
            Ok((first.constants.clone(), m))
        };
        let (m_pow, n_m, k_pow, n_k) = match (
            single(&mass, "mass"),
            single(&stiffness, "elastic stiffness"),
        ) {
            (Ok((mp, nm)), Ok((kp, nk))) => (mp, nm, kp, nk),
            (Err(e), _) | (_, Err(e)) => {
                why.get_or_insert(format!("modal damping: {e}"));
                out.push(baked);
                continue;
            }
        };
        let Some(zeta) = ratios.get(&field).copied() else {
            return Err(format!(
                "internal error: export c: the field `{field}` is damped without a ratio"
            ));
        };
        let n_c = modal_damping(&n_m, &n_k, zeta)
            .map_err(|e| format!("modal damping of `{field}`: {e}"))?;
        let under_sqrt = merge(&m_pow, &k_pow);
        let d = CDamping {
            field: field.clone(),
            coeff: 1.0,
            under_sqrt,
            matrix: n_c,
        };
        let scale = Part {
            coeff: 1.0,
            constants: d.under_sqrt.clone(),
            matrix: DMatrix::zeros(0, 0),
        }
        .scale(constants)
        .sqrt();
        let err = (&d.matrix * scale - &c_ff).amax() / c_ff.amax();
        if err.is_nan() || err > DAMPING_TOLERANCE {
            return Err(format!(
                "internal error: export c: the separated modal damping of `{field}` differs from the assembled one by {err:e} (relative)"
            ));
        }
        out.push(d);
    }
    Ok((out, why))
}

/// A monomial in the constants (powers by name) times a unit-body matrix.
type Monomial = (Vec<(String, i32)>, DMatrix<f64>);

/// The product of two monomials (powers added, zero powers dropped, sorted
/// by name as [`Part::constants`] is).
fn merge(a: &[(String, i32)], b: &[(String, i32)]) -> Vec<(String, i32)> {
    let mut m: BTreeMap<String, i32> = BTreeMap::new();
    for (c, p) in a.iter().chain(b) {
        *m.entry(c.clone()).or_default() += p;
    }
    m.into_iter().filter(|(_, p)| *p != 0).collect()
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
