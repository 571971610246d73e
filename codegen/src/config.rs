//! The build-script API, shaped like `prost-build`'s `Config`.
//!
//! ```no_run
//! // build.rs
//! use kanegen::config::Config;
//! use kanegen::scene::{SceneSpec, SignalClass};
//!
//! fn main() {
//!     Config::new()
//!         .model("hdv")
//!         .modes(&[("s", 2), ("u2", 3), ("u3", 0)])
//!         .scene(SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying))
//!         .constants(&[("L", 10.0), ("rho", 1.2), ("EA", 2.8e7), ("EIzz", 1.4e4), ("EIyy", 1.4e4)])
//!         .out_name("hdv_spin_up")
//!         .compile_or_exit();
//! }
//! ```
//!
//! and in the crate:
//!
//! ```ignore
//! mod kernels {
//!     kanegen_runtime::include_kernels!("hdv_spin_up");
//! }
//! let k = kernels::HdvSpinUp::new(motion);
//! ```
//!
//! [`Config::generate`] is pure: it reads no environment variable and writes
//! nothing (a description given by path is read, and reported in
//! [`Generated::inputs`]). [`Config::compile`] writes to `OUT_DIR` (or
//! [`Config::out_dir`]) only when the content changed, and prints
//! `cargo:rerun-if-changed` for each description file read. Unwrapping its
//! result in a build script is fine; [`Config::compile_or_exit`] prints a
//! readable report instead of a panic.

use crate::emit::{
    BakedValues, EmitError, EmitOptions, KernelSummary, camel_case, emit_kernel, fnv1a,
    linear_part, linear_term_matrices, output_values, product_tensors, render_file,
};
use crate::scene::SceneSpec;
use crate::specialize::{SpecializeError, Specialized, specialize};
use kanegen_runtime::frequencies::Frozen;
use kanegen_runtime::generic::{GenericError, GenericSystem, Parameters};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::quadrature::QuadratureOptions;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where the model comes from.
#[derive(Clone, Debug)]
enum ModelSource {
    /// A shipped model name or a description file path.
    NameOrPath(String),
    /// Description text, with a file name for diagnostics.
    Source { text: String, file: String },
    /// An already derived system.
    System(Box<DerivedSystem>),
}

/// How mode counts were given.
#[derive(Clone, Debug)]
enum Modes {
    /// Per field (or count-parameter) name.
    Named(Vec<(String, usize)>),
    /// `mu1, mu2, mu3`: the fields whose count parameters are `mu1` ... `mu3`
    /// (else the fields in declaration order).
    Triple([usize; 3]),
}

/// Errors of [`Config::generate`] and [`Config::compile`], each naming what
/// to fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GenerateError {
    /// No model was given.
    #[error(
        "no model given: call `.model(\"cl\")` (a shipped model or a description path), `.source(..)` or `.system(..)`"
    )]
    NoModel,
    /// The model could not be derived.
    #[error(transparent)]
    Derive(#[from] crate::Error),
    /// No mode counts were given.
    #[error(
        "no mode counts given for model `{model}`: call `.modes(&[..])` with its fields ({fields}) or `.modes3(mu1, mu2, mu3)`"
    )]
    NoModes {
        /// Model.
        model: String,
        /// Its fields.
        fields: String,
    },
    /// Neither baked nor run-time constants were chosen.
    #[error(
        "model `{model}` needs beam properties ({constants}): call `.constants(&[..])` to bake them or `.runtime_constants()`"
    )]
    NoConstants {
        /// Model.
        model: String,
        /// Its constants.
        constants: String,
    },
    /// A baked constant value is missing or unknown.
    #[error("model `{model}`: {message}")]
    Constants {
        /// Model.
        model: String,
        /// What is wrong.
        message: String,
    },
    /// Two scenes share a name.
    #[error(
        "two scenes are named `{0}`; scene names must be unique (they name the generated types)"
    )]
    DuplicateScene(String),
    /// The scene or mode counts do not fit the model.
    #[error(transparent)]
    Specialize(#[from] SpecializeError),
    /// Baked kernels could not be evaluated.
    #[error("scene `{scene}`: cannot evaluate the kernels: {cause}")]
    Assemble {
        /// Scene.
        scene: String,
        /// Cause (its message is part of this one's).
        cause: GenericError,
    },
    /// A scene damps a field (modal damping, [`SceneSpec::damping`]) in a
    /// kernel with run-time beam properties: the damping matrix
    /// `2 zeta sqrt(K) sqrt(M)` is not polynomial in them.
    #[error(
        "scene `{scene}`: modal damping of `{field}` needs baked beam properties (`.constants(..)` or a scene file's values); kernels with run-time beam properties (`.runtime_constants()`) cannot carry it, since 2 zeta sqrt(K) sqrt(M) is not polynomial in them"
    )]
    DampingNeedsBakedConstants {
        /// Scene.
        scene: String,
        /// The damped field.
        field: String,
    },
    /// Emission failed.
    #[error("scene `{scene}`: {cause}")]
    Emit {
        /// Scene.
        scene: String,
        /// Cause (its message is part of this one's).
        cause: EmitError,
    },
    /// A scene file given to [`Config::scene_file`] is invalid, or does not
    /// agree with the rest of the configuration.
    #[error("{0}")]
    SceneFile(String),
    /// `OUT_DIR` is not set and no `.out_dir(..)` was given.
    #[error("OUT_DIR is not set (not running inside a build script?): call `.out_dir(path)`")]
    NoOutDir,
    /// Writing a file failed.
    #[error("cannot write `{}`: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// One generated kernel file's worth of results.
#[derive(Clone, Debug)]
pub struct Generated {
    /// `(file name, code)`; the file name is `<out_name>.rs`.
    pub files: Vec<(String, String)>,
    /// Description files read (for `cargo:rerun-if-changed`).
    pub inputs: Vec<PathBuf>,
    /// One summary per generated type.
    pub kernels: Vec<KernelSummary>,
    /// The specialized systems (with what was dropped and why), per scene.
    pub specialized: Vec<Specialized>,
}

/// The build-script configuration (prost-build style `&mut self` builder).
#[derive(Clone, Debug)]
pub struct Config {
    model: Option<ModelSource>,
    modes: Option<Modes>,
    scenes: Vec<SceneSpec>,
    scene_files: Vec<PathBuf>,
    constants: Option<Vec<(String, f64)>>,
    runtime_constants: bool,
    out_name: Option<String>,
    out_dir: Option<PathBuf>,
    header_version: bool,
    quadrature: QuadratureOptions,
    emit_rerun_if_changed: Option<bool>,
    order: Option<u8>,
}

impl Default for Config {
    fn default() -> Self {
        Config::new()
    }
}

impl Config {
    /// An empty configuration.
    #[must_use]
    pub fn new() -> Config {
        Config {
            model: None,
            modes: None,
            scenes: Vec::new(),
            scene_files: Vec::new(),
            constants: None,
            runtime_constants: false,
            out_name: None,
            out_dir: None,
            header_version: true,
            quadrature: QuadratureOptions::default(),
            emit_rerun_if_changed: None,
            order: None,
        }
    }

    /// The order of the equations derived from the model (default 1, the
    /// linearized model; 1, 2 or 3, see `docs/higher-order.md`): every term
    /// of total degree at most `order` in the coordinates and their rates
    /// is kept. Scene files given with [`Config::scene_file`] must ask for
    /// the same order (their top-level `order`) when this is set, and give
    /// it when not. An unsupported order, or one the description is not
    /// accurate enough for, is an error of [`Config::generate`]. Has no
    /// effect on [`Config::system`], which is already derived.
    pub fn order(&mut self, order: u8) -> &mut Self {
        self.order = Some(order);
        self
    }

    /// A shipped model (`cl`, `hdv`) or the path of a description file.
    pub fn model(&mut self, name_or_path: &str) -> &mut Self {
        self.model = Some(ModelSource::NameOrPath(name_or_path.into()));
        self
    }

    /// Description text; `file` names it in diagnostics.
    pub fn source(&mut self, text: &str, file: &str) -> &mut Self {
        self.model = Some(ModelSource::Source {
            text: text.into(),
            file: file.into(),
        });
        self
    }

    /// An already derived system (e.g. read back from `kanegen audit --format json`).
    pub fn system(&mut self, system: DerivedSystem) -> &mut Self {
        self.model = Some(ModelSource::System(Box::new(system)));
        self
    }

    /// Mode counts by field name (`u2`) or count-parameter name (`mu2`);
    /// every field needs one (0 drops the field).
    pub fn modes(&mut self, counts: &[(&str, usize)]) -> &mut Self {
        self.modes = Some(Modes::Named(
            counts.iter().map(|(f, c)| ((*f).to_string(), *c)).collect(),
        ));
        self
    }

    /// Mode counts `mu1, mu2, mu3` (axial, in-plane and out-of-plane bending).
    pub fn modes3(&mut self, mu1: usize, mu2: usize, mu3: usize) -> &mut Self {
        self.modes = Some(Modes::Triple([mu1, mu2, mu3]));
        self
    }

    /// Add a scene; each scene gives one generated type. Without any, the
    /// unspecialized [`SceneSpec::full`] is generated.
    pub fn scene(&mut self, scene: SceneSpec) -> &mut Self {
        self.scenes.push(scene);
        self
    }

    /// Specialize to the scene file that `kanegen simulate` runs: its model,
    /// mode counts (`[modes]`), constants (`[beam]` and `[constants]`,
    /// baked), and specialization (signal classes from `[motion]`, the
    /// wanted outputs, the initial state) give one generated type, named
    /// after the file's stem. What [`Config::model`], [`Config::modes`] or
    /// [`Config::constants`] set explicitly wins; several scene files must
    /// agree on model and mode counts. The file is read by
    /// [`Config::generate`] (errors are located in it) and listed in
    /// [`Generated::inputs`].
    pub fn scene_file(&mut self, path: impl Into<PathBuf>) -> &mut Self {
        self.scene_files.push(path.into());
        self
    }

    /// Resolve the scene files into model, modes, constants and scenes.
    fn with_scene_files(&self) -> Result<(Config, Vec<PathBuf>), GenerateError> {
        let mut cfg = self.clone();
        cfg.scene_files.clear();
        let mut read = Vec::new();
        let mut first: Option<(String, Vec<(String, usize)>)> = None;
        for path in &self.scene_files {
            let scene = crate::scene_file::Scene::load(path)
                .map_err(|e| GenerateError::SceneFile(e.to_string()))?;
            let sys = scene.system()?;
            // Unknown [damping] keys are located errors here; the resolved
            // ratios travel in the scene's spec (`Scene::spec`).
            scene
                .field_damping(&sys)
                .map_err(|e| GenerateError::SceneFile(format!("{}: {e}", path.display())))?;
            let modes = scene
                .field_modes(&sys)
                .map_err(|e| GenerateError::SceneFile(format!("{}: {e}", path.display())))?;
            let wanted = self.order.or(cfg.order).unwrap_or(scene.order());
            if scene.order() != wanted {
                return Err(GenerateError::SceneFile(format!(
                    "{}: the scene asks for order {} but the configuration derives order {wanted} \
                     (`Config::order` or the first scene file); one Config generates one model \
                     at one order",
                    path.display(),
                    scene.order()
                )));
            }
            cfg.order = Some(wanted);
            match &first {
                None => {
                    if self.model.is_none() {
                        cfg.model = Some(ModelSource::NameOrPath(scene.model.clone()));
                    }
                    if self.modes.is_none() {
                        cfg.modes = Some(Modes::Named(modes.clone()));
                    }
                    if self.constants.is_none() && !self.runtime_constants {
                        cfg.constants = Some(
                            scene
                                .constants()
                                .into_iter()
                                .filter(|(n, _)| sys.constants.contains(n))
                                .collect(),
                        );
                    }
                    first = Some((scene.model.clone(), modes));
                }
                Some((model, m)) => {
                    if *model != scene.model || *m != modes {
                        return Err(GenerateError::SceneFile(format!(
                            "{}: model `{}` with modes {modes:?} differs from the first scene file's (`{model}`, {m:?}); one Config generates one model at one set of mode counts",
                            path.display(),
                            scene.model
                        )));
                    }
                }
            }
            cfg.scenes.push(scene.spec(&sys));
            read.push(path.clone());
            for (_, sig) in scene.motion.iter().chain(&scene.inputs) {
                if let crate::scene_file::Signal::Table { file, .. } = sig {
                    read.push(file.clone());
                }
            }
        }
        Ok((cfg, read))
    }

    /// Add several scenes.
    pub fn scenes(&mut self, scenes: impl IntoIterator<Item = SceneSpec>) -> &mut Self {
        self.scenes.extend(scenes);
        self
    }

    /// Bake beam properties: kernels become literals computed at build time.
    pub fn constants(&mut self, values: &[(&str, f64)]) -> &mut Self {
        self.constants = Some(values.iter().map(|(n, v)| ((*n).to_string(), *v)).collect());
        self.runtime_constants = false;
        self
    }

    /// Leave beam properties as run-time parameters of the constructors
    /// (kernels are assembled once at construction by the runtime's quadrature).
    pub fn runtime_constants(&mut self) -> &mut Self {
        self.runtime_constants = true;
        self.constants = None;
        self
    }

    /// File stem of the generated file (default: the model name).
    pub fn out_name(&mut self, name: &str) -> &mut Self {
        self.out_name = Some(name.into());
        self
    }

    /// Directory [`Config::compile`] writes to (default: `OUT_DIR`).
    pub fn out_dir(&mut self, dir: impl Into<PathBuf>) -> &mut Self {
        self.out_dir = Some(dir.into());
        self
    }

    /// Whether the `@generated` header names the generator's version
    /// (default `true`; turn off for snapshots).
    pub fn header_version(&mut self, on: bool) -> &mut Self {
        self.header_version = on;
        self
    }

    /// Quadrature settings for baked kernels.
    pub fn quadrature(&mut self, options: QuadratureOptions) -> &mut Self {
        self.quadrature = options;
        self
    }

    /// Whether [`Config::compile`] prints `cargo:rerun-if-changed` lines
    /// (default: when the `CARGO` environment variable is set).
    pub fn emit_rerun_if_changed(&mut self, on: bool) -> &mut Self {
        self.emit_rerun_if_changed = Some(on);
        self
    }

    fn derive(&self) -> Result<(DerivedSystem, Vec<PathBuf>), GenerateError> {
        match &self.model {
            None => Err(GenerateError::NoModel),
            Some(ModelSource::NameOrPath(n)) => {
                let d = crate::derive_model_order(n, self.order.unwrap_or(1))?;
                Ok((d.system, d.source_path.into_iter().collect()))
            }
            Some(ModelSource::Source { text, file }) => Ok((
                crate::derive_source_order(text, file, self.order.unwrap_or(1))?.system,
                Vec::new(),
            )),
            Some(ModelSource::System(s)) => Ok(((**s).clone(), Vec::new())),
        }
    }

    fn mode_counts(&self, sys: &DerivedSystem) -> Result<Vec<(String, usize)>, GenerateError> {
        let fields = || {
            sys.fields
                .iter()
                .map(|f| f.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        match &self.modes {
            None => Err(GenerateError::NoModes {
                model: sys.model.clone(),
                fields: fields(),
            }),
            Some(Modes::Named(list)) => Ok(list
                .iter()
                .map(|(n, c)| {
                    let field = sys
                        .fields
                        .iter()
                        .find(|f| &f.name == n || &f.count == n)
                        .map_or_else(|| n.clone(), |f| f.name.clone());
                    (field, *c)
                })
                .collect()),
            Some(Modes::Triple(mu)) => {
                let mut out = Vec::new();
                for (k, f) in sys.fields.iter().enumerate() {
                    let c = match f.count.as_str() {
                        "mu1" => mu[0],
                        "mu2" => mu[1],
                        "mu3" => mu[2],
                        _ => *mu.get(k).ok_or_else(|| GenerateError::NoModes {
                            model: sys.model.clone(),
                            fields: fields(),
                        })?,
                    };
                    out.push((f.name.clone(), c));
                }
                Ok(out)
            }
        }
    }

    fn baked_constants(
        &self,
        sys: &DerivedSystem,
    ) -> Result<Option<BTreeMap<String, f64>>, GenerateError> {
        if self.runtime_constants {
            return Ok(None);
        }
        let Some(values) = &self.constants else {
            return Err(GenerateError::NoConstants {
                model: sys.model.clone(),
                constants: sys.constants.join(", "),
            });
        };
        let mut map = BTreeMap::new();
        for (n, v) in values {
            if !sys.constants.contains(n) {
                return Err(GenerateError::Constants {
                    model: sys.model.clone(),
                    message: format!(
                        "unknown constant `{n}` (the model has: {})",
                        sys.constants.join(", ")
                    ),
                });
            }
            if !v.is_finite() {
                return Err(GenerateError::Constants {
                    model: sys.model.clone(),
                    message: format!("constant `{n}` = {v} is not finite"),
                });
            }
            map.insert(n.clone(), *v);
        }
        let missing: Vec<&str> = sys
            .constants
            .iter()
            .filter(|c| !map.contains_key(*c))
            .map(String::as_str)
            .collect();
        if !missing.is_empty() {
            return Err(GenerateError::Constants {
                model: sys.model.clone(),
                message: format!("no value for constant(s) {}", missing.join(", ")),
            });
        }
        Ok(Some(map))
    }

    /// Generate the code in memory. Reads no environment; writes nothing.
    ///
    /// # Errors
    /// See [`GenerateError`].
    pub fn generate(&self) -> Result<Generated, GenerateError> {
        if !self.scene_files.is_empty() {
            let (cfg, read) = self.with_scene_files()?;
            let mut generated = cfg.generate()?;
            generated.inputs.extend(read);
            return Ok(generated);
        }
        let (sys, inputs) = self.derive()?;
        let modes = self.mode_counts(&sys)?;
        let constants = self.baked_constants(&sys)?;
        let scenes = if self.scenes.is_empty() {
            vec![SceneSpec::full()]
        } else {
            self.scenes.clone()
        };
        for (k, s) in scenes.iter().enumerate() {
            if scenes[..k].iter().any(|o| o.name == s.name) {
                return Err(GenerateError::DuplicateScene(s.name.clone()));
            }
        }
        let model_json = serde_json::to_string(&sys).unwrap_or_default();
        let model_hash = fnv1a(model_json.as_bytes());
        let mut items = proc_macro2::TokenStream::new();
        let mut kernels = Vec::new();
        let mut specialized = Vec::new();
        for scene in &scenes {
            let spec = specialize(&sys, scene, &modes)?;
            let type_name = camel_case(&format!("{}_{}", sys.model, scene.name));
            // A damped field that specialization left out has nothing to damp.
            let damping_ratios: BTreeMap<String, f64> = scene
                .damping
                .iter()
                .filter(|(f, z)| **z != 0.0 && spec.system.fields.iter().any(|g| &g.name == *f))
                .map(|(f, z)| (f.clone(), *z))
                .collect();
            let emitted = match &constants {
                Some(c) => {
                    let params = Parameters {
                        constants: c.clone(),
                        mode_counts: spec
                            .system
                            .fields
                            .iter()
                            .map(|f| f.name.clone())
                            .zip(spec.modes.iter().copied())
                            .collect(),
                        quadrature: self.quadrature,
                        damping_ratios,
                        ..Parameters::default()
                    };
                    let err = |cause| GenerateError::Assemble {
                        scene: scene.name.clone(),
                        cause,
                    };
                    let terms = linear_term_matrices(&spec.system, &params).map_err(err)?;
                    let tensors = product_tensors(&spec.system, &params).map_err(err)?;
                    let (outputs, output_tensors) =
                        output_values(&spec.system, &params).map_err(err)?;
                    // The modal damping matrix, from the kept fields' mass
                    // and elastic stiffness (the runtime's own assembly, so
                    // kernel and engine agree).
                    let damping = if params.damping_ratios.is_empty() {
                        None
                    } else {
                        let at_rest = Frozen(vec![[0.0; 2]; spec.system.signals.len()]);
                        let sys = GenericSystem::new(&linear_part(&spec.system), &params, at_rest)
                            .map_err(err)?;
                        Some(sys.damping_matrix().clone())
                    };
                    let opts = EmitOptions {
                        type_name,
                        baked: Some(BakedValues {
                            terms: &terms,
                            outputs: &outputs,
                            output_tensors: &output_tensors,
                            damping: damping.as_ref(),
                            tensors: &tensors,
                        }),
                    };
                    emit_kernel(&spec, &opts)
                }
                None if !damping_ratios.is_empty() => {
                    return Err(GenerateError::DampingNeedsBakedConstants {
                        scene: scene.name.clone(),
                        field: damping_ratios.keys().next().cloned().unwrap_or_default(),
                    });
                }
                None => emit_kernel(
                    &spec,
                    &EmitOptions {
                        type_name,
                        baked: None,
                    },
                ),
            }
            .map_err(|cause| GenerateError::Emit {
                scene: scene.name.clone(),
                cause,
            })?;
            items.extend(emitted.tokens);
            kernels.push(emitted.summary);
            specialized.push(spec);
        }
        let mut info = vec![
            if sys.order > 1 {
                format!(
                    "model: {} (order {}, term table fnv1a {model_hash:016x})",
                    sys.model, sys.order
                )
            } else {
                format!("model: {} (term table fnv1a {model_hash:016x})", sys.model)
            },
            format!(
                "modes: {}",
                modes
                    .iter()
                    .map(|(f, c)| format!("{f} = {c}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            match &constants {
                Some(c) => format!(
                    "constants (baked): {}",
                    c.iter()
                        .map(|(n, v)| format!("{n} = {v:?}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                None => "constants: run-time parameters".to_string(),
            },
        ];
        for (k, s) in kernels.iter().zip(&scenes) {
            info.push(format!(
                "{}: scene {}\n    kept {} -> state dimension {}{}",
                k.type_name,
                s.summary_for(&sys.signals),
                k.fields
                    .iter()
                    .map(|(f, c)| format!("{f} ({c})"))
                    .collect::<Vec<_>>()
                    .join(", "),
                k.state_dim,
                if k.time_invariant {
                    ", time-invariant"
                } else {
                    ""
                }
            ));
        }
        let version = self.header_version.then_some(env!("CARGO_PKG_VERSION"));
        let body = render_file(None, &[], items.clone()).map_err(|cause| GenerateError::Emit {
            scene: scenes
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            cause,
        })?;
        info.push(format!(
            "content hash: fnv1a {:016x}",
            fnv1a(body.as_bytes())
        ));
        let code = render_file(version, &info, items).map_err(|cause| GenerateError::Emit {
            scene: String::new(),
            cause,
        })?;
        let name = self.out_name.clone().unwrap_or_else(|| sys.model.clone());
        Ok(Generated {
            files: vec![(format!("{name}.rs"), code)],
            inputs,
            kernels,
            specialized,
        })
    }

    /// Generate and write to `OUT_DIR` (or [`Config::out_dir`]), only files
    /// whose content changed; print `cargo:rerun-if-changed` for each
    /// description file read. A generator bug that yields unparsable tokens
    /// writes them to `<out_name>.unformatted.rs` for inspection.
    ///
    /// # Errors
    /// See [`GenerateError`].
    pub fn compile(&self) -> Result<Generated, GenerateError> {
        let dir = match &self.out_dir {
            Some(d) => d.clone(),
            None => std::env::var_os("OUT_DIR")
                .map(PathBuf::from)
                .ok_or(GenerateError::NoOutDir)?,
        };
        let generated = match self.generate() {
            Ok(g) => g,
            Err(GenerateError::Emit {
                scene,
                cause: EmitError::Unparsable { message, tokens },
            }) => {
                let name = self.out_name.clone().unwrap_or_else(|| "kernels".into());
                let path = dir.join(format!("{name}.unformatted.rs"));
                let _ = std::fs::write(&path, &tokens);
                return Err(GenerateError::Emit {
                    scene,
                    cause: EmitError::Unparsable {
                        message: format!("{message} (raw tokens written to {})", path.display()),
                        tokens,
                    },
                });
            }
            Err(e) => return Err(e),
        };
        for (name, code) in &generated.files {
            write_if_changed(&dir.join(name), code)?;
        }
        let rerun = self
            .emit_rerun_if_changed
            .unwrap_or_else(|| std::env::var_os("CARGO").is_some());
        if rerun {
            for p in &generated.inputs {
                println!("cargo:rerun-if-changed={}", p.display());
            }
        }
        Ok(generated)
    }

    /// [`Config::compile`], printing a readable report and exiting with
    /// status 1 on error (for build scripts).
    pub fn compile_or_exit(&self) {
        if let Err(e) = self.compile() {
            eprintln!("\n\n{}\n\n", report(&e));
            std::process::exit(1);
        }
    }
}

/// `kanegen error: <error>` followed by its `Caused by:` chain.
#[must_use]
pub fn report(err: &dyn std::error::Error) -> String {
    let mut s = format!("kanegen error: {err}");
    let mut src = err.source();
    if src.is_some() {
        s.push_str("\n\nCaused by:");
    }
    while let Some(e) = src {
        s.push_str(&format!("\n    {e}"));
        src = e.source();
    }
    s
}

/// Write `content` to `path` unless the file already holds exactly it (so
/// unchanged output does not bump mtimes and trigger rebuilds).
///
/// # Errors
/// [`GenerateError::Io`].
pub fn write_if_changed(path: &Path, content: &str) -> Result<bool, GenerateError> {
    if std::fs::read(path).is_ok_and(|old| old == content.as_bytes()) {
        return Ok(false);
    }
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|source| GenerateError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    std::fs::write(path, content).map_err(|source| GenerateError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_clear() {
        let e = Config::new().generate().unwrap_err();
        assert!(e.to_string().starts_with("no model given"), "{e}");
        let sys = crate::specialize::tests::planar_cl();
        let e = Config::new().system(sys.clone()).generate().unwrap_err();
        assert!(e.to_string().contains("no mode counts"), "{e}");
        let e = Config::new()
            .system(sys.clone())
            .modes(&[("u1", 1), ("u2", 1)])
            .generate()
            .unwrap_err();
        assert!(e.to_string().contains("needs beam properties"), "{e}");
        let e = Config::new()
            .system(sys)
            .modes(&[("u1", 1), ("u2", 1)])
            .constants(&[("L", 1.0)])
            .generate()
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("no value for constant(s) rho, EA, EIzz"),
            "{e}"
        );
    }

    #[test]
    fn a_damped_scene_file_gives_a_damped_kernel_and_needs_baked_constants() {
        let dir =
            std::env::temp_dir().join(format!("kanegen-config-damped-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("damped.toml");
        let scene = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/scenes/damped-free-decay.toml"
        );
        std::fs::copy(scene, &p).unwrap();
        // Baked (the scene's values): the constant group carries the damping
        // (tests/tests/damping.rs checks the numbers against the runtime).
        let g = Config::new()
            .scene_file(&p)
            .out_dir(&dir)
            .generate()
            .unwrap();
        let code: String = g.files.iter().map(|(_, c)| c.as_str()).collect();
        assert!(
            code.contains("modal damping of `u2` (zeta = 0.02)"),
            "{code}"
        );
        // Run-time beam properties cannot carry it: refused, naming it.
        let e = Config::new()
            .scene_file(&p)
            .runtime_constants()
            .out_dir(&dir)
            .generate()
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("modal damping of `u2` needs baked beam properties"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn write_only_when_changed() {
        let dir = std::env::temp_dir().join(format!("kanegen-config-test-{}", std::process::id()));
        let p = dir.join("x.rs");
        assert!(write_if_changed(&p, "a").unwrap());
        assert!(!write_if_changed(&p, "a").unwrap());
        assert!(write_if_changed(&p, "b").unwrap());
        let _ = std::fs::remove_dir_all(dir);
    }
}
