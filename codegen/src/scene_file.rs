//! Scene files: loading, validation and the typed [`Scene`], the one scene
//! concept that `kanegen simulate` runs and that a build script
//! specializes kernels to ([`crate::Config::scene_file`],
//! [`Scene::spec`]).
//!
//! A scene is a TOML file (the format of issue 5, a contract: extend it,
//! don't change it). Its `[modes]`, `[motion]`, `[initial]` and
//! `solve.outputs` keys are names from the model's description: field
//! names (or the name of a mode family that exactly one field uses, so
//! that the shipped models' axial field, `s` in HDV and `u1` in CL, is
//! `axial`), signal names and output names. The file is therefore
//! validated against the derived model:
//!
//! ```toml
//! model = "hdv"                 # "cl", "hdv", or a path to a description file
//! [beam]
//! length = 10.0                 # m
//! mass_per_length = 1.2         # kg/m
//! ea = 2.8e7                    # N
//! ei_zz = 1.4e4                 # N m^2, bending in u2
//! ei_yy = 1.4e4                 # N m^2, bending in u3
//! [modes]
//! axial = 3
//! u2 = 3
//! u3 = 0
//! [motion]                      # w1 w2 w3 v1 v2 v3; a signal left out is identically zero
//! w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }
//! [initial]
//! tip_u2 = 0.1
//! [solve]
//! t_end = 30.0
//! method = "dop853"
//! rtol = 1e-10
//! atol = 1e-12
//! output_every = 0.1
//! ```
//!
//! An optional `[damping]` table (an extension) gives a modal damping
//! ratio per field, keyed like `[modes]` (`u2 = 0.02`). For a damped field
//! with mass block `M_ff` and *elastic* stiffness block `K_ff` (the constant
//! stiffness terms, not the motion-dependent corrections), the field's own
//! modes at rest are `K_ff phi_k = omega_k^2 M_ff phi_k`, `Phi^T M_ff Phi =
//! I`, and `C_ff = M_ff Phi diag(2 zeta omega_k) Phi^T M_ff` joins the
//! velocity matrix: the issue's `C = 2 zeta sqrt(K) sqrt(M)` in modal
//! coordinates, each mode alone decaying as `exp(-zeta omega_k t)`
//! ([`kanegen_runtime::generic::damping`]). Blocks between fields get none.
//! Coupling between fields and motion-dependent stiffness change the modes
//! of the running system, so its effective damping ratios differ from the
//! ratios given (they are defined on the elastic modes at rest). A ratio
//! must be finite, `>= 0` and `< 1` (overdamping is refused: a ratio of 2
//! is more likely a misspelt 2 %), and a field with 0 modes cannot be
//! damped (an error, as an `[initial]` value for it is).
//!
//! An optional top-level `order = K` (a contract; default 1, the
//! linearized model) asks for the equations of order `K`: every term of
//! total degree at most `K` in the elastic coordinates and their rates
//! (`docs/higher-order.md`). The supported orders are 1, 2 and 3; any other
//! value, or one the model's description is not accurate enough for (its
//! `accurate_to order` item), is an error at the key.
//!
//! # Free speeds and inputs (issue 14)
//!
//! A model with free rigid speeds and applied loads
//! (`examples/models/hub-beam.kane`: `w3` free with angle `theta3`, the
//! input torque `T`; [`DerivedSystem::free_speeds`],
//! [`DerivedSystem::inputs`]) extends the format:
//!
//! ```toml
//! model = "../models/hub-beam.kane"
//! [constants]
//! R = 0.5
//! J = 10.0
//! [inputs]                      # each applied load's input signal; one left out is zero
//! T = { kind = "constant", value = 63.2 }
//! [initial]
//! w3 = 3.0                      # a free speed's initial value (default 0)
//! theta3 = 0.0                  # its angle's (default 0)
//! tip_u2 = 0.1                  # outputs as before
//! [solve]
//! outputs = ["tip_u2", "w3", "theta3"]
//! ```
//!
//! - `[inputs]` takes the profiles of `[motion]` (the same kinds and
//!   parameters, a `table` included; [`PROFILE_KINDS`]), by the model's
//!   input names: [`Scene::inputs`], served with the motion by
//!   [`Scene::signal`] and [`Scene::profiles`].
//! - `[initial]` also takes each free speed and its angle:
//!   [`Initial::free`], [`Scene::initial_free`].
//! - `solve.outputs` may also name them; their columns come before the
//!   model's outputs (each speed before its angle), and without `solve.outputs`
//!   every output, speed and angle is written.
//! - A free speed or angle in `[motion]` or `[inputs]` is an error at the key
//!   (its value is a state: "set its initial value in `[initial]` instead"),
//!   as is an input in `[motion]` (pointing to `[inputs]`), a prescribed
//!   signal in `[inputs]` (pointing to `[motion]`), a name in `[inputs]`
//!   that is not an input (listing the model's inputs) and a name in
//!   `[initial]` that is neither an output nor a free speed or angle
//!   (listing them).
//!
//! For specialization ([`Scene::spec`]) an input left out is zero
//! ([`crate::scene::SceneSpec::zero_inputs`]) and a free speed is never
//! known ([`crate::scene::SceneSpec::free_speeds`]).
//!
//! Every problem is reported as a [`SceneError`] naming the file, the line
//! and column, the dotted key and what was expected.

use kanegen_runtime::ir::{DerivedSystem, FieldInfo};
use kanegen_runtime::profile::{TableError, TableProfile};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// The derived term table of a model (`cl`, `hdv` or a description path),
/// derived once per model and process: scenes are validated against it,
/// and every run of a sweep shares it.
///
/// # Errors
/// The generator's error (unknown model, unreadable file, a located
/// problem of the description).
pub fn derived_system(model: &str) -> Result<Arc<DerivedSystem>, crate::Error> {
    derived_system_order(model, 1)
}

/// [`derived_system`] at a given order of the derivation (cached per model
/// and order).
///
/// # Errors
/// The generator's error, also an unsupported order or a description not
/// accurate enough for it.
pub fn derived_system_order(model: &str, order: u8) -> Result<Arc<DerivedSystem>, crate::Error> {
    type Cache = Mutex<HashMap<(String, u8), Arc<DerivedSystem>>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    let key = (model.to_string(), order);
    if let Some(d) = cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
        return Ok(d);
    }
    let system = Arc::new(crate::derive_model_order(model, order)?.system);
    if let Ok(mut c) = cache.lock() {
        c.insert(key, system.clone());
    }
    Ok(system)
}

/// The field a `[modes]` key counts: the field of that name, else the one
/// field whose mode family has that name (`axial` in the shipped models).
#[must_use]
pub fn field_for_key<'a>(system: &'a DerivedSystem, key: &str) -> Option<&'a FieldInfo> {
    if let Some(f) = system.fields.iter().find(|f| f.name == key) {
        return Some(f);
    }
    let mut by_family = system.fields.iter().filter(|f| f.family == key);
    match (by_family.next(), by_family.next()) {
        (Some(f), None) => Some(f),
        _ => None,
    }
}

/// The `[modes]` key a scene file uses for a field: the family name where
/// it names this field alone (the shipped models' `axial`), else the
/// field's name.
#[must_use]
pub fn key_for_field(system: &DerivedSystem, field: &FieldInfo) -> String {
    match field_for_key(system, &field.family) {
        Some(f) if f.name == field.name => field.family.clone(),
        _ => field.name.clone(),
    }
}

/// The field that carries an output linearly (`tip_u2` is carried by the
/// field `u2`; HDV's `tip_u1` by the stretch `s`, its bending shortening
/// being quadratic): the field whose first mode an `[initial]` value sets.
///
/// # Errors
/// The model has no such output, or it is linear in no field or in several.
pub fn linear_field_of(system: &DerivedSystem, output: &str) -> Result<String, String> {
    let Some(o) = system.outputs.iter().find(|o| o.name == output) else {
        return Err(format!("model `{}` has no output `{output}`", system.model));
    };
    let mut fields: Vec<&str> = o
        .terms
        .iter()
        .filter(|t| t.coordinates.len() == 1 && t.coordinates[0].order == 0)
        .map(|t| t.coordinates[0].field.as_str())
        .collect();
    fields.sort_unstable();
    fields.dedup();
    match fields.as_slice() {
        [f] => Ok((*f).to_string()),
        [] => Err(format!("output `{output}` is linear in no field")),
        many => Err(format!(
            "output `{output}` is linear in several fields ({}), so one initial value cannot set it",
            many.join(", ")
        )),
    }
}

/// The fields an output depends on at all (linearly or quadratically).
#[must_use]
pub fn fields_of_output(system: &DerivedSystem, output: &str) -> Vec<String> {
    let mut fields: Vec<String> = system
        .outputs
        .iter()
        .filter(|o| o.name == output)
        .flat_map(|o| o.terms.iter())
        .flat_map(|t| t.coordinates.iter().map(|c| c.field.clone()))
        .collect();
    fields.sort_unstable();
    fields.dedup();
    fields
}

/// The profile kinds a motion signal may have.
pub const PROFILE_KINDS: [&str; 8] = [
    "zero",
    "constant",
    "ramp",
    "spin-up",
    "one-minus-cos",
    "sine",
    "table",
    "input",
];

/// A problem with a scene file, located as precisely as possible.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SceneError {
    /// The scene file as the user named it.
    pub file: String,
    /// 1-based line and column, when the problem has a place in the file.
    pub position: Option<(usize, usize)>,
    /// The dotted key (`beam.length`, `motion.w3.kind`), when known.
    pub key: Option<String>,
    /// What is wrong and what was expected.
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some((line, col)) = self.position {
            write!(f, ":{line}:{col}")?;
        }
        write!(f, ": ")?;
        if let Some(key) = &self.key {
            write!(f, "`{key}`: ")?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for SceneError {}

/// Beam properties (SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beam {
    /// Length `L`, m.
    pub length: f64,
    /// Mass per unit length `rho`, kg/m.
    pub mass_per_length: f64,
    /// Axial stiffness `EA`, N.
    pub ea: f64,
    /// Bending stiffness for `u2`, `EIzz`, N m^2.
    pub ei_zz: f64,
    /// Bending stiffness for `u3`, `EIyy`, N m^2.
    pub ei_yy: f64,
}

/// Mode counts by `[modes]` key, in the model's field order.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Modes {
    /// `(key as written in the scene, count)`; the key is a field name, or
    /// a mode family that one field alone uses (see [`field_for_key`]).
    pub counts: Vec<(String, usize)>,
}

impl Modes {
    /// The count given under `key`, if any.
    #[must_use]
    pub fn get(&self, key: &str) -> Option<usize> {
        self.counts.iter().find(|(k, _)| k == key).map(|(_, c)| *c)
    }

    /// The count of a model's field (by its key or name); 0 if not given.
    #[must_use]
    pub fn of_field(&self, system: &DerivedSystem, field: &str) -> usize {
        counting(&self.counts, system, field).map_or(0, |(_, c)| *c)
    }

    /// Set the count under `key` (added if missing).
    pub fn set(&mut self, key: &str, count: usize) {
        match self.counts.iter_mut().find(|(k, _)| k == key) {
            Some(slot) => slot.1 = count,
            None => self.counts.push((key.to_string(), count)),
        }
    }

    /// Total number of generalized coordinates.
    #[must_use]
    pub fn total(&self) -> usize {
        self.counts.iter().map(|(_, c)| c).sum()
    }
}

/// One prescribed motion signal, as a function of time.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Signal {
    /// Identically zero.
    #[default]
    Zero,
    /// `value`.
    Constant {
        /// The constant value.
        value: f64,
    },
    /// `rate * t` (a constant acceleration for a velocity signal).
    Ramp {
        /// The slope.
        rate: f64,
    },
    /// The seed paper's spin-up (eq. 27): `final * [t/T - sin(2 pi t/T)/(2 pi)]`
    /// for `t <= T`, `final` after, with `T = ramp_time`.
    SpinUp {
        /// The value reached (`Omega_s`).
        final_value: f64,
        /// The time taken (`T_s`), s.
        ramp_time: f64,
    },
    /// `amplitude * (1 - cos(frequency * t))`, frequency in rad/s.
    OneMinusCos {
        /// Amplitude.
        amplitude: f64,
        /// Angular frequency, rad/s.
        frequency: f64,
    },
    /// `amplitude * sin(frequency * t)`, frequency in rad/s.
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Angular frequency, rad/s.
        frequency: f64,
    },
    /// Tabulated `(time, value)` pairs read from a CSV file.
    Table {
        /// The file, resolved against the scene's folder.
        file: PathBuf,
        /// The points, times strictly increasing.
        points: Vec<(f64, f64)>,
    },
    /// An input of an exported model (`kanegen export fmu`,
    /// `export state-space`): its value and rate come from outside. The
    /// scene's specialization treats it as time-varying, so no term it
    /// multiplies is dropped; `kanegen simulate` holds it at zero (there is
    /// no outside to read it from).
    Input,
}

impl Signal {
    /// Whether the signal is identically zero.
    #[must_use]
    pub fn is_zero(&self) -> bool {
        matches!(self, Signal::Zero)
    }

    /// Multiply the signal's size by `factor` (its amplitude, rate or final
    /// value; a table's values).
    #[must_use]
    pub fn scaled(&self, factor: f64) -> Signal {
        match self.clone() {
            Signal::Zero => Signal::Zero,
            Signal::Constant { value } => Signal::Constant {
                value: value * factor,
            },
            Signal::Ramp { rate } => Signal::Ramp {
                rate: rate * factor,
            },
            Signal::SpinUp {
                final_value,
                ramp_time,
            } => Signal::SpinUp {
                final_value: final_value * factor,
                ramp_time,
            },
            Signal::OneMinusCos {
                amplitude,
                frequency,
            } => Signal::OneMinusCos {
                amplitude: amplitude * factor,
                frequency,
            },
            Signal::Sine {
                amplitude,
                frequency,
            } => Signal::Sine {
                amplitude: amplitude * factor,
                frequency,
            },
            Signal::Table { file, points } => Signal::Table {
                file,
                points: points.into_iter().map(|(t, v)| (t, v * factor)).collect(),
            },
            Signal::Input => Signal::Input,
        }
    }
}

/// Initial values by output name: `tip_u2 = 0.1` sets the first mode of
/// the field that carries `tip_u2` linearly ([`linear_field_of`]) so that
/// the output starts at 0.1. A model's free speeds and their angles are
/// states too: `w3 = 3.0`, `theta3 = 0.5` set them ([`Initial::free`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Initial {
    /// `(output name, value)`, in the model's output order; outputs not
    /// named start at zero.
    pub values: Vec<(String, f64)>,
    /// `(free speed or angle name, value)` for every free speed of the
    /// model and its angle, in the order of [`DerivedSystem::free_speeds`],
    /// each speed before its angle; 0 for one `[initial]` does not name.
    pub free: Vec<(String, f64)>,
}

impl Initial {
    /// The initial value of an output, a free speed or a free angle (0 if
    /// not given).
    #[must_use]
    pub fn get(&self, name: &str) -> f64 {
        self.values
            .iter()
            .chain(&self.free)
            .find(|(k, _)| k == name)
            .map_or(0.0, |(_, v)| *v)
    }
}

/// How to integrate.
#[derive(Clone, Debug, PartialEq)]
pub struct Solve {
    /// End time, s.
    pub t_end: f64,
    /// Integrator name (validated against the runtime's list).
    pub method: String,
    /// Relative tolerance (adaptive methods).
    pub rtol: f64,
    /// Absolute tolerance (adaptive methods).
    pub atol: f64,
    /// Fixed step, s (fixed-step methods).
    pub step: Option<f64>,
    /// Output interval, s.
    pub output_every: f64,
    /// Wanted outputs by name, in the CSV column order: first the free
    /// speeds and angles wanted (`w3`, `theta3`: each speed before its
    /// angle, in the order of [`DerivedSystem::free_speeds`]), then the
    /// model's outputs in the model's order, each column named by its
    /// output. Without `solve.outputs`, all of them.
    pub outputs: Vec<String>,
}

/// A validated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The file name as given (for messages).
    pub file: String,
    /// The model: `cl`, `hdv`, or a description file resolved against the
    /// scene's folder.
    pub model: String,
    /// Beam properties.
    pub beam: Beam,
    /// Mode counts.
    pub modes: Modes,
    /// The motion signals the scene gives, by the model's signal names, in
    /// the model's order; a signal not listed is identically zero. Never a
    /// free speed (its value is a state, [`Scene::initial_free`]) nor an
    /// input ([`Scene::inputs`]).
    pub motion: Vec<(String, Signal)>,
    /// The profiles of the model's input signals (its applied loads' `T`,
    /// `F`; the `[inputs]` table) the scene gives, in the order of
    /// [`DerivedSystem::inputs`]; an input not listed is identically zero.
    /// [`Scene::signal`] and [`Scene::profiles`] serve them like motion.
    pub inputs: Vec<(String, Signal)>,
    /// Initial condition.
    pub initial: Initial,
    /// Integration settings.
    pub solve: Solve,
    /// Further constants of a description file's model (an extension of the
    /// issue's format: an optional `[constants]` table, e.g. `R = 0.5` for a
    /// hub offset), by the description's names.
    pub constants: Vec<(String, f64)>,
    /// The order of the equations (top-level `order = K`, default 1): every
    /// term of total degree at most `K` in the elastic coordinates and their
    /// rates is kept (see `docs/higher-order.md`).
    pub order: u8,
    /// Modal damping ratios (an extension of the issue's format: an
    /// optional `[damping]` table, keyed like `[modes]`), `(key as written,
    /// ratio)` in the model's field order; a field not listed is undamped.
    /// See the module documentation for what a ratio means.
    pub damping: Vec<(String, f64)>,
}

impl Scene {
    /// Read and validate a scene file.
    ///
    /// # Errors
    /// A [`SceneError`] for an unreadable file or any invalid content.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            file: file.clone(),
            position: None,
            key: None,
            message: format!("cannot read the scene file: {e}"),
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Scene::parse(&text, &file, dir)
    }

    /// Validate scene text; `file` names it in messages, `dir` resolves
    /// relative paths (table files, description files).
    ///
    /// # Errors
    /// A [`SceneError`] for any invalid content.
    pub fn parse(text: &str, file: &str, dir: &Path) -> Result<Scene, SceneError> {
        let ctx = Ctx {
            text,
            file,
            doc: None,
        };
        let doc = DeTable::parse(text).map_err(|e| ctx.toml_error(&e, None))?;
        let raw: RawScene =
            toml::from_str(text).map_err(|e| ctx.toml_error(&e, Some(doc.get_ref())))?;
        let ctx = Ctx {
            doc: Some(doc.get_ref()),
            ..ctx
        };
        ctx.validate(raw, dir)
    }

    /// The derived term table of the scene's model (cached per process).
    ///
    /// # Errors
    /// The model cannot be derived (it was derivable when the scene was
    /// loaded, so only a description file changed since can fail).
    pub fn system(&self) -> Result<Arc<DerivedSystem>, crate::Error> {
        derived_system_order(&self.model, self.order)
    }

    /// The order of the equations the scene asks for (the top-level key
    /// `order`; 1, the linearized model, when absent).
    #[must_use]
    pub fn order(&self) -> u8 {
        self.order
    }

    /// The profile of a signal: a motion signal's (`[motion]`) or an
    /// input's (`[inputs]`); zero if the scene does not give it (and for a
    /// free speed, whose value is a state: see [`Scene::initial_free`]).
    #[must_use]
    pub fn signal(&self, name: &str) -> Signal {
        self.motion
            .iter()
            .chain(&self.inputs)
            .find(|(n, _)| n == name)
            .map_or(Signal::Zero, |(_, s)| s.clone())
    }

    /// Every profile the scene gives, by signal name: [`Scene::motion`]
    /// then [`Scene::inputs`] (together in the order of the model's
    /// [`DerivedSystem::signals`], the inputs being appended there). A
    /// signal not listed is identically zero, so filling a run time's
    /// motion from this list fills every prescribed signal and input.
    #[must_use]
    pub fn profiles(&self) -> Vec<(String, Signal)> {
        self.motion.iter().chain(&self.inputs).cloned().collect()
    }

    /// The initial values of all the free speeds and angles of the scene's
    /// model ([`DerivedSystem::free_speeds`]): `(speed, value)` then
    /// `(angle, value)` per free speed, in that order (`[("w3", 3.0),
    /// ("theta3", 0.0)]`), 0 for one the scene's `[initial]` does not name.
    /// Empty without free speeds. One value: [`Initial::get`].
    #[must_use]
    pub fn initial_free(&self) -> Vec<(String, f64)> {
        self.initial.free.clone()
    }

    /// The scene's constants: the beam properties under the shipped models'
    /// names (`L`, `rho`, `EA`, `EIzz`, `EIyy`), then its `[constants]`
    /// table (which may override them).
    #[must_use]
    pub fn constants(&self) -> Vec<(String, f64)> {
        let b = &self.beam;
        let mut c: Vec<(String, f64)> = [
            ("L", b.length),
            ("rho", b.mass_per_length),
            ("EA", b.ea),
            ("EIzz", b.ei_zz),
            ("EIyy", b.ei_yy),
        ]
        .into_iter()
        .map(|(n, v)| (n.to_string(), v))
        .collect();
        for (n, v) in &self.constants {
            c.retain(|(m, _)| m != n);
            c.push((n.clone(), *v));
        }
        c
    }

    /// The value of one constant of [`Scene::constants`], by name.
    #[must_use]
    pub fn constant(&self, name: &str) -> Option<f64> {
        self.constants()
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v)
    }

    /// Set (or override) constants of the model, as `--constant NAME=VALUE`
    /// does.
    pub fn set_constants(&mut self, overrides: &[(String, f64)]) {
        for (n, v) in overrides {
            self.constants.retain(|(m, _)| m != n);
            self.constants.push((n.clone(), *v));
        }
    }

    /// A Rust identifier fragment naming the scene (from the file stem):
    /// what names its generated kernel type.
    #[must_use]
    pub fn ident(&self) -> String {
        let stem = Path::new(&self.file)
            .file_stem()
            .map_or_else(|| "scene".to_string(), |s| s.to_string_lossy().into_owned());
        let mut name: String = stem
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() {
                    c.to_ascii_lowercase()
                } else {
                    '_'
                }
            })
            .collect();
        if name.is_empty() || name.starts_with(|c: char| c.is_ascii_digit()) {
            name.insert_str(0, "scene_");
        }
        name
    }

    /// The mode counts by field name of `system` (the scene's own model, or
    /// another with the same `[modes]` keys, as `validity-map` runs CL and
    /// HDV on one scene).
    ///
    /// # Errors
    /// A field of the model that no `[modes]` key counts.
    pub fn field_modes(&self, system: &DerivedSystem) -> Result<Vec<(String, usize)>, String> {
        system
            .fields
            .iter()
            .map(|f| {
                counting(&self.modes.counts, system, &f.name)
                    .map(|(_, c)| (f.name.clone(), *c))
                    .ok_or_else(|| {
                        format!(
                            "model `{}`: no `[modes]` entry counts its field `{}` (give `{}`)",
                            system.model,
                            f.name,
                            key_for_field(system, f)
                        )
                    })
            })
            .collect()
    }

    /// The modal damping ratios by field name of `system` (the scene's own
    /// model, or another with the same `[modes]` keys), in field order;
    /// fields without a ratio are left out, as are ratios of 0.
    ///
    /// # Errors
    /// A `[damping]` key that names no field of `system`.
    pub fn field_damping(&self, system: &DerivedSystem) -> Result<Vec<(String, f64)>, String> {
        let mut out = Vec::new();
        for (key, ratio) in &self.damping {
            let Some(field) = field_for_key(system, key) else {
                return Err(format!(
                    "`damping.{key}`: model `{}` has no field `{key}` (its [damping] keys: {})",
                    system.model,
                    mode_keys(system).join(", ")
                ));
            };
            if *ratio != 0.0 {
                out.push((field.name.clone(), *ratio));
            }
        }
        out.sort_by_key(|(f, _)| system.fields.iter().position(|g| &g.name == f));
        Ok(out)
    }

    /// What the generator's specialization needs to know about the scene:
    /// the class of each signal (zero, constant, constant rate,
    /// time-varying), the wanted outputs and the fields that start nonzero.
    /// The model's inputs are classed by their `[inputs]` profiles (one
    /// left out is zero, [`crate::scene::SceneSpec::zero_inputs`]), its
    /// free speeds are never known ([`crate::scene::SceneSpec::free_speeds`]).
    #[must_use]
    pub fn spec(&self, system: &DerivedSystem) -> crate::scene::SceneSpec {
        use crate::scene::{SceneSpec, SignalClass};
        let class = |sig: &Signal| match sig {
            Signal::Zero => SignalClass::Zero,
            Signal::Constant { value } => SignalClass::Constant(Some(*value)),
            Signal::Ramp { rate } => SignalClass::ConstantRate(Some(*rate)),
            _ => SignalClass::TimeVarying,
        };
        let mut spec = SceneSpec::at_rest(&self.ident());
        for (name, sig) in &self.motion {
            spec = spec.signal(name, class(sig));
        }
        for name in input_names(system) {
            spec = spec.input(&name, class(&self.signal(&name)));
        }
        for (speed, _) in free_names(system) {
            spec = spec.free_speed(&speed);
        }
        spec.outputs.clone_from(&self.solve.outputs);
        // Unknown keys are reported where the ratios are used
        // (`field_damping`'s callers); here only the resolved ones travel.
        if let Ok(damping) = self.field_damping(system) {
            spec.damping = damping.into_iter().collect();
        }
        for (output, value) in &self.initial.values {
            if *value != 0.0
                && let Ok(field) = linear_field_of(system, output)
                && !spec.initially_nonzero.contains(&field)
            {
                spec.initially_nonzero.push(field);
            }
        }
        spec
    }
}

// ---------------------------------------------------------------------------
// Raw (serde) form.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    model: Spanned<String>,
    #[serde(default)]
    order: Option<Spanned<i64>>,
    beam: Spanned<RawBeam>,
    modes: Spanned<RawModes>,
    #[serde(default)]
    motion: Option<Spanned<RawMotion>>,
    #[serde(default)]
    inputs: Option<Spanned<RawMotion>>,
    #[serde(default)]
    initial: Option<RawInitial>,
    solve: Spanned<RawSolve>,
    #[serde(default)]
    constants: Option<std::collections::BTreeMap<String, Spanned<f64>>>,
    #[serde(default)]
    damping: Option<Spanned<BTreeMap<String, Spanned<f64>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBeam {
    length: Spanned<f64>,
    mass_per_length: Spanned<f64>,
    ea: Spanned<f64>,
    ei_zz: Spanned<f64>,
    ei_yy: Spanned<f64>,
}

#[derive(Deserialize)]
struct RawModes(BTreeMap<String, Spanned<u32>>);

#[derive(Deserialize, Default)]
struct RawMotion(BTreeMap<String, Spanned<RawSignal>>);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSignal {
    kind: Spanned<String>,
    #[serde(rename = "final")]
    final_value: Option<Spanned<f64>>,
    ramp_time: Option<Spanned<f64>>,
    value: Option<Spanned<f64>>,
    rate: Option<Spanned<f64>>,
    amplitude: Option<Spanned<f64>>,
    frequency: Option<Spanned<f64>>,
    file: Option<Spanned<String>>,
}

#[derive(Deserialize, Default)]
struct RawInitial(BTreeMap<String, Spanned<f64>>);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSolve {
    t_end: Spanned<f64>,
    method: Option<Spanned<String>>,
    rtol: Option<Spanned<f64>>,
    atol: Option<Spanned<f64>>,
    step: Option<Spanned<f64>>,
    output_every: Spanned<f64>,
    outputs: Option<Spanned<Vec<Spanned<String>>>>,
}

/// The keys of the top level of a scene.
const ROOT_KEYS: [&str; 10] = [
    "model",
    "order",
    "beam",
    "modes",
    "motion",
    "inputs",
    "initial",
    "solve",
    "constants",
    "damping",
];

/// The integrator names a scene may give.
pub const METHOD_NAMES: [&str; 8] = [
    "auto", "rk4", "dopri5", "dop853", "sdirk4", "radau5", "magnus4", "exact",
];

// ---------------------------------------------------------------------------
// Validation.

struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
    /// The parsed document, for the spans of keys (serde gives values').
    doc: Option<&'a DeTable<'a>>,
}

impl Ctx<'_> {
    fn position(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let before = &self.text[..offset];
        let line = before.matches('\n').count() + 1;
        let col = before.rfind('\n').map_or(before.chars().count(), |nl| {
            before[nl + 1..].chars().count()
        }) + 1;
        (line, col)
    }

    /// The span of the key `table.name` (a `[table]` entry), if found.
    fn key_span(&self, table: &str, name: &str) -> Option<Range<usize>> {
        let (_, t) = self.doc?.iter().find(|(k, _)| k.get_ref() == table)?;
        let DeValue::Table(inner) = t.get_ref() else {
            return None;
        };
        inner
            .iter()
            .find(|(k, _)| k.get_ref() == name)
            .map(|(k, _)| k.span())
    }

    /// `unknown key `name`, expected one of ...` at the key.
    fn unknown_key(
        &self,
        table: &str,
        name: &str,
        value: Range<usize>,
        known: &[String],
        what: &str,
    ) -> SceneError {
        let expected: Vec<String> = known.iter().map(|k| format!("`{k}`")).collect();
        self.err(
            &format!("{table}.{name}"),
            self.key_span(table, name).unwrap_or(value),
            format!(
                "unknown key `{name}`, expected one of {}{what}",
                expected.join(", ")
            ),
        )
    }

    /// Why the signal `name` does not belong in `[table]` (`motion` or
    /// `inputs`), if it is a free speed or angle (a state), an input given
    /// in `[motion]` or a prescribed signal given in `[inputs]`.
    fn not_here(
        &self,
        system: &DerivedSystem,
        table: &str,
        name: &str,
        inputs: &[String],
        free: &[(String, String)],
    ) -> Option<String> {
        let model = &system.model;
        if let Some((w, a)) = free.iter().find(|(w, a)| w == name || a == name) {
            return Some(if w == name {
                format!(
                    "{w} is a free speed of model `{model}` (its value is a state): set its initial value in [initial] instead"
                )
            } else {
                format!(
                    "{a} is the angle of the free speed {w} of model `{model}` (a state): set its initial value in [initial] instead"
                )
            });
        }
        match table {
            "motion" if inputs.iter().any(|i| i == name) => Some(format!(
                "{name} is an input (an applied load) of model `{model}`: give its profile in [inputs] instead"
            )),
            "inputs"
                if !inputs.iter().any(|i| i == name)
                    && system.signals.iter().any(|s| s == name) =>
            {
                Some(format!(
                    "{name} is a prescribed motion signal of model `{model}`, not an input: give its profile in [motion] instead"
                ))
            }
            _ => None,
        }
    }

    fn err(&self, key: &str, span: Range<usize>, message: impl Into<String>) -> SceneError {
        SceneError {
            file: self.file.to_string(),
            position: Some(self.position(span.start)),
            key: Some(key.to_string()),
            message: message.into(),
        }
    }

    fn toml_error(&self, e: &toml::de::Error, doc: Option<&DeTable<'_>>) -> SceneError {
        let span = e.span();
        let mut message = e.message().trim().to_string();
        let mut position = span.clone().map(|s| self.position(s.start));
        let mut key = match (span.clone(), doc) {
            (Some(span), Some(doc)) => key_at(doc, span.start, ""),
            _ => None,
        };
        if let Some(field) = message
            .strip_prefix("missing field `")
            .and_then(|m| m.strip_suffix('`'))
        {
            // serde points at the table that lacks the key.
            let table = match (span.clone(), doc) {
                // The top-level keys appear nowhere else in the schema.
                _ if ROOT_KEYS.contains(&field) => None,
                (Some(span), Some(doc)) => table_at(doc, span.start, ""),
                _ => None,
            };
            key = Some(match &table {
                Some(t) => format!("{t}.{field}"),
                None => field.to_string(),
            });
            message = match (&table, position) {
                (Some(t), Some((line, _))) => {
                    format!("missing required key (table [{t}] at line {line})")
                }
                _ => "missing required key (at the top level of the file)".to_string(),
            };
            if table.is_none() {
                position = None;
            }
        }
        message = message
            .replace("unknown field", "unknown key")
            .replace("expected u32", "expected a whole number >= 0")
            .replace("expected i64", "expected a whole number")
            .replace("expected f64", "expected a number")
            .replace("expected a string", "expected a quoted string");
        SceneError {
            file: self.file.to_string(),
            position,
            key,
            message,
        }
    }

    fn finite(&self, key: &str, v: &Spanned<f64>) -> Result<f64, SceneError> {
        let x = *v.get_ref();
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(key, v.span(), format!("expected a finite number, got {x}")))
        }
    }

    fn positive(&self, key: &str, v: &Spanned<f64>, what: &str) -> Result<f64, SceneError> {
        let x = self.finite(key, v)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(
                key,
                v.span(),
                format!("expected a positive {what}, got {x}"),
            ))
        }
    }

    fn validate(&self, raw: RawScene, dir: &Path) -> Result<Scene, SceneError> {
        // model
        let model_name = raw.model.get_ref().trim().to_string();
        let model = match model_name.as_str() {
            "cl" | "hdv" => model_name.clone(),
            "" => {
                return Err(self.err(
                    "model",
                    raw.model.span(),
                    "expected \"cl\", \"hdv\" or the path of a description file",
                ));
            }
            other => {
                let p = dir.join(other);
                if !p.is_file() {
                    return Err(self.err(
                        "model",
                        raw.model.span(),
                        format!(
                            "expected \"cl\", \"hdv\" or the path of a description file; no file {}",
                            p.display()
                        ),
                    ));
                }
                p.display().to_string()
            }
        };
        // Every further name (fields, signals, outputs) is the model's.
        let derive_error = |e: crate::Error, lead: String| {
            let text = e.to_string();
            let mut lines = text.lines();
            let first = lines.next().unwrap_or_default();
            let rest: Vec<&str> = lines.collect();
            let mut message = format!("{lead}{first}");
            for line in rest {
                message.push('\n');
                message.push_str(line);
            }
            message
        };
        let system = derived_system(&model).map_err(|e| {
            let message = derive_error(e, format!("model `{model_name}` cannot be derived: "));
            self.err("model", raw.model.span(), message)
        })?;
        // order: the model derives at order 1 (above); what fails beyond is
        // the order's problem, reported at its key.
        let order = match &raw.order {
            None => 1,
            Some(v) => {
                let k = *v.get_ref();
                let Some(k) = u8::try_from(k)
                    .ok()
                    .filter(|k| crate::derive::SUPPORTED_ORDERS.contains(k))
                else {
                    return Err(self.err(
                        "order",
                        v.span(),
                        crate::derive::unsupported_order_message(k),
                    ));
                };
                k
            }
        };
        let system = if order == 1 {
            system
        } else {
            derived_system_order(&model, order).map_err(|e| {
                let span = raw.order.as_ref().map_or(raw.model.span(), Spanned::span);
                let message = derive_error(
                    e,
                    format!("model `{model_name}` cannot be derived at order {order}: "),
                );
                self.err("order", span, message)
            })?
        };

        // beam
        let b = raw.beam.get_ref();
        let beam = Beam {
            length: self.positive("beam.length", &b.length, "length in m")?,
            mass_per_length: self.positive(
                "beam.mass_per_length",
                &b.mass_per_length,
                "mass per length in kg/m",
            )?,
            ea: self.positive("beam.ea", &b.ea, "axial stiffness in N")?,
            ei_zz: self.positive("beam.ei_zz", &b.ei_zz, "bending stiffness in N m^2")?,
            ei_yy: self.positive("beam.ei_yy", &b.ei_yy, "bending stiffness in N m^2")?,
        };

        // modes: one count per field of the model, by field (or family) name
        let m = &raw.modes.get_ref().0;
        let mut counts: Vec<(String, usize)> = Vec::new();
        for (key, v) in m {
            let k = format!("modes.{key}");
            let Some(field) = field_for_key(&system, key) else {
                return Err(self.unknown_key("modes", key, v.span(), &mode_keys(&system), ""));
            };
            if let Some((other, _)) = counting(&counts, &system, &field.name) {
                return Err(self.err(
                    &k,
                    v.span(),
                    format!("counts the field `{}` again (`modes.{other}`)", field.name),
                ));
            }
            if *v.get_ref() > 60 {
                return Err(self.err(
                    &k,
                    v.span(),
                    format!("expected at most 60 modes, got {}", v.get_ref()),
                ));
            }
            counts.push((key.clone(), *v.get_ref() as usize));
        }
        let mut ordered = Vec::new();
        for f in &system.fields {
            match counting(&counts, &system, &f.name) {
                Some(c) => ordered.push(c.clone()),
                None => {
                    let line = self.position(raw.modes.span().start).0;
                    return Err(SceneError {
                        file: self.file.to_string(),
                        position: None,
                        key: Some(format!("modes.{}", key_for_field(&system, f))),
                        message: format!("missing required key (table [modes] at line {line})"),
                    });
                }
            }
        }
        let modes = Modes { counts: ordered };
        if modes.total() == 0 {
            let zeros: Vec<String> = modes.counts.iter().map(|(k, _)| k.clone()).collect();
            return Err(self.err(
                "modes",
                raw.modes.span(),
                format!(
                    "expected at least one mode in total, got {} = 0",
                    zeros.join(" = ")
                ),
            ));
        }
        let count_of = |field: &str| modes.of_field(&system, field);
        let count_line = |field: &str| -> (String, usize) {
            let key = counting(&modes.counts, &system, field)
                .map_or_else(|| field.to_string(), |(k, _)| k.clone());
            let line = m.get(&key).map_or(0, |v| self.position(v.span().start).0);
            (key, line)
        };

        let s = raw.solve.get_ref();
        let t_end = self.positive("solve.t_end", &s.t_end, "end time in s")?;

        // motion: by the model's signal names (the prescribed ones: not a
        // free speed, whose value is a state, nor an input, see [inputs])
        let inputs = input_names(&system);
        let free = free_names(&system);
        let prescribed: Vec<String> = system
            .signals
            .iter()
            .filter(|n| !inputs.contains(n) && !free.iter().any(|(w, _)| w == *n))
            .cloned()
            .collect();
        let mut given: Vec<(String, Signal)> = Vec::new();
        if let Some(raw_motion) = &raw.motion {
            for (name, sig) in &raw_motion.get_ref().0 {
                let at = self.key_span("motion", name).unwrap_or(sig.span());
                if let Some(why) = self.not_here(&system, "motion", name, &inputs, &free) {
                    return Err(self.err(&format!("motion.{name}"), at, why));
                }
                if !prescribed.contains(name) {
                    return Err(self.unknown_key("motion", name, sig.span(), &prescribed, ""));
                }
                given.push((name.clone(), self.signal("motion", name, sig, dir, t_end)?));
            }
        }
        let motion: Vec<(String, Signal)> = system
            .signals
            .iter()
            .filter_map(|n| given.iter().find(|(g, _)| g == n).cloned())
            .collect();

        // inputs: the applied loads' input signals, profiled like motion
        let mut given: Vec<(String, Signal)> = Vec::new();
        if let Some(raw_inputs) = &raw.inputs {
            for (name, sig) in &raw_inputs.get_ref().0 {
                let at = self.key_span("inputs", name).unwrap_or(sig.span());
                if let Some(why) = self.not_here(&system, "inputs", name, &inputs, &free) {
                    return Err(self.err(&format!("inputs.{name}"), at, why));
                }
                if !inputs.contains(name) {
                    if inputs.is_empty() {
                        return Err(self.err(
                            &format!("inputs.{name}"),
                            at,
                            format!(
                                "model `{}` has no inputs (its description applies no loads), so [inputs] must be empty",
                                system.model
                            ),
                        ));
                    }
                    return Err(self.unknown_key(
                        "inputs",
                        name,
                        sig.span(),
                        &inputs,
                        &format!(" (the inputs of model `{}`)", system.model),
                    ));
                }
                given.push((name.clone(), self.signal("inputs", name, sig, dir, t_end)?));
            }
        }
        let input_profiles: Vec<(String, Signal)> = inputs
            .iter()
            .filter_map(|n| given.iter().find(|(g, _)| g == n).cloned())
            .collect();

        // initial: by output name, free speed or free angle
        let mut initial = Initial {
            values: Vec::new(),
            free: free
                .iter()
                .flat_map(|(w, a)| [(w.clone(), 0.0), (a.clone(), 0.0)])
                .collect(),
        };
        if let Some(ri) = &raw.initial {
            for o in &system.outputs {
                let Some(v) = ri.0.get(&o.name) else { continue };
                let key = format!("initial.{}", o.name);
                let value = self.finite(&key, v)?;
                if value != 0.0 {
                    let field = linear_field_of(&system, &o.name)
                        .map_err(|e| self.err(&key, v.span(), e))?;
                    if count_of(&field) == 0 {
                        let (mkey, line) = count_line(&field);
                        return Err(self.err(
                            &key,
                            v.span(),
                            format!(
                                "needs at least one {field} mode, but modes.{mkey} = 0 (line {line})"
                            ),
                        ));
                    }
                }
                initial.values.push((o.name.clone(), value));
            }
            // free speeds and their angles: states, default 0
            for (speed, angle) in &free {
                for name in [speed, angle] {
                    if let Some(v) = ri.0.get(name) {
                        let value = self.finite(&format!("initial.{name}"), v)?;
                        if let Some(slot) = initial.free.iter_mut().find(|(n, _)| n == name) {
                            slot.1 = value;
                        }
                    }
                }
            }
            if let Some((name, v)) = ri.0.iter().find(|(n, _)| {
                !system.outputs.iter().any(|o| &&o.name == n)
                    && !free.iter().any(|(w, a)| w == *n || a == *n)
            }) {
                let mut names: Vec<String> =
                    system.outputs.iter().map(|o| o.name.clone()).collect();
                names.extend(free.iter().flat_map(|(w, a)| [w.clone(), a.clone()]));
                let hint = if inputs.contains(name) {
                    format!(
                        " (`{name}` is an input of model `{}`: give its profile in [inputs])",
                        system.model
                    )
                } else if prescribed.contains(name) {
                    format!(
                        " (`{name}` is a prescribed signal of model `{}`: give its profile in [motion])",
                        system.model
                    )
                } else {
                    String::new()
                };
                return Err(self.unknown_key("initial", name, v.span(), &names, &hint));
            }
        }

        // solve
        let method = match &s.method {
            // The default never fails on stiffness (the runtime's Method::Auto).
            None => "auto".to_string(),
            Some(v) => {
                let name = v.get_ref().to_ascii_lowercase();
                if !METHOD_NAMES.contains(&name.as_str()) {
                    return Err(self.err(
                        "solve.method",
                        v.span(),
                        format!(
                            "unknown method \"{}\", expected one of {}",
                            v.get_ref(),
                            quoted_list(&METHOD_NAMES)
                        ),
                    ));
                }
                name
            }
        };
        let rtol = match &s.rtol {
            None => 1e-10,
            Some(v) => self.positive("solve.rtol", v, "relative tolerance")?,
        };
        let atol = match &s.atol {
            None => 1e-12,
            Some(v) => self.positive("solve.atol", v, "absolute tolerance")?,
        };
        let step = match &s.step {
            None => None,
            Some(v) => Some(self.positive("solve.step", v, "step in s")?),
        };
        if let (Some(v), "auto") = (&s.step, method.as_str()) {
            return Err(self.err(
                "solve.step",
                v.span(),
                "`solve.method` \"auto\" (the default) chooses its own steps: remove `solve.step`, or name a fixed-step method (`method = \"rk4\"`)",
            ));
        }
        if method == "rk4" && step.is_none() {
            return Err(self.err(
                "solve.method",
                s.method.as_ref().map_or(raw.solve.span(), Spanned::span),
                "method \"rk4\" needs a fixed step: add `step = ...` (s) to [solve]",
            ));
        }
        let output_every = self.positive(
            "solve.output_every",
            &s.output_every,
            "output interval in s",
        )?;
        // each free speed and its angle (the rigid motion), then the
        // model's outputs
        let mut output_names: Vec<String> = free
            .iter()
            .flat_map(|(w, a)| [w.clone(), a.clone()])
            .collect();
        output_names.extend(system.outputs.iter().map(|o| o.name.clone()));
        let outputs = match &s.outputs {
            None => output_names.clone(),
            Some(list) => {
                let mut wanted = vec![false; output_names.len()];
                for name in list.get_ref() {
                    let Some(k) = output_names.iter().position(|o| o == name.get_ref()) else {
                        return Err(self.err(
                            "solve.outputs",
                            name.span(),
                            format!(
                                "unknown output \"{}\", expected one of {}",
                                name.get_ref(),
                                quoted_list(&output_names)
                            ),
                        ));
                    };
                    let fields = fields_of_output(&system, name.get_ref());
                    let is_state = free
                        .iter()
                        .any(|(w, a)| w == name.get_ref() || a == name.get_ref());
                    if !is_state && !fields.iter().any(|f| count_of(f) > 0) {
                        let what: Vec<String> = fields
                            .iter()
                            .map(|f| {
                                let key = count_line(f).0;
                                if key == "axial" {
                                    "an axial mode".to_string()
                                } else {
                                    format!("a {key} mode")
                                }
                            })
                            .collect();
                        return Err(self.err(
                            "solve.outputs",
                            name.span(),
                            format!(
                                "output \"{}\" needs at least {}, but the [modes] give none",
                                name.get_ref(),
                                what.join(" or ")
                            ),
                        ));
                    }
                    wanted[k] = true;
                }
                if !wanted.iter().any(|w| *w) {
                    return Err(self.err(
                        "solve.outputs",
                        list.span(),
                        format!("expected at least one of {}", quoted_list(&output_names)),
                    ));
                }
                output_names
                    .iter()
                    .zip(wanted)
                    .filter(|(_, w)| *w)
                    .map(|(n, _)| n.clone())
                    .collect()
            }
        };

        let mut constants = Vec::new();
        for (name, v) in raw.constants.iter().flatten() {
            constants.push((name.clone(), self.finite(&format!("constants.{name}"), v)?));
        }

        // damping: one modal damping ratio per field, keyed like [modes]
        let mut damping: Vec<(String, f64)> = Vec::new();
        if let Some(table) = &raw.damping {
            for (key, v) in table.get_ref() {
                let k = format!("damping.{key}");
                let Some(field) = field_for_key(&system, key) else {
                    return Err(self.unknown_key(
                        "damping",
                        key,
                        v.span(),
                        &mode_keys(&system),
                        "",
                    ));
                };
                if let Some((other, _)) = damping
                    .iter()
                    .find(|(d, _)| field_for_key(&system, d).is_some_and(|f| f.name == field.name))
                {
                    return Err(self.err(
                        &k,
                        v.span(),
                        format!("damps the field `{}` again (`damping.{other}`)", field.name),
                    ));
                }
                let ratio = self.finite(&k, v)?;
                if !(0.0..1.0).contains(&ratio) {
                    return Err(self.err(
                        &k,
                        v.span(),
                        format!(
                            "expected a damping ratio (a fraction of critical damping) >= 0 and < 1, got {ratio}; 0.02 is 2 %, and overdamped ratios (>= 1) are not accepted"
                        ),
                    ));
                }
                if count_of(&field.name) == 0 {
                    let (mkey, line) = count_line(&field.name);
                    return Err(self.err(
                        &k,
                        v.span(),
                        format!(
                            "damps the field `{}`, but modes.{mkey} = 0 (line {line}): give it modes or remove the ratio",
                            field.name
                        ),
                    ));
                }
                damping.push((key.clone(), ratio));
            }
        }
        damping.sort_by_key(|(k, _)| {
            field_for_key(&system, k)
                .and_then(|f| system.fields.iter().position(|g| g.name == f.name))
        });

        Ok(Scene {
            order,
            damping,
            constants,
            file: self.file.to_string(),
            model,
            beam,
            modes,
            motion,
            inputs: input_profiles,
            initial,
            solve: Solve {
                t_end,
                method,
                rtol,
                atol,
                step,
                output_every,
                outputs,
            },
        })
    }

    /// The profile `raw` of the signal `table.name` (`table` is `motion` or
    /// `inputs`: the same kinds and parameters).
    fn signal(
        &self,
        table: &str,
        name: &str,
        raw: &Spanned<RawSignal>,
        dir: &Path,
        t_end: f64,
    ) -> Result<Signal, SceneError> {
        let r = raw.get_ref();
        let kind = r.kind.get_ref().as_str();
        let base = format!("{table}.{name}");
        let params: [(&str, Option<Range<usize>>); 7] = [
            ("final", r.final_value.as_ref().map(Spanned::span)),
            ("ramp_time", r.ramp_time.as_ref().map(Spanned::span)),
            ("value", r.value.as_ref().map(Spanned::span)),
            ("rate", r.rate.as_ref().map(Spanned::span)),
            ("amplitude", r.amplitude.as_ref().map(Spanned::span)),
            ("frequency", r.frequency.as_ref().map(Spanned::span)),
            ("file", r.file.as_ref().map(Spanned::span)),
        ];
        let wanted: &[&str] = match kind {
            "zero" => &[],
            "constant" => &["value"],
            "ramp" => &["rate"],
            "spin-up" => &["final", "ramp_time"],
            "one-minus-cos" | "sine" => &["amplitude", "frequency"],
            "table" => &["file"],
            "input" => &[],
            _ => {
                return Err(self.err(
                    &format!("{base}.kind"),
                    r.kind.span(),
                    format!(
                        "unknown profile kind \"{kind}\", expected one of {}",
                        quoted_list(&PROFILE_KINDS)
                    ),
                ));
            }
        };
        let expect = if wanted.is_empty() {
            "no parameters".to_string()
        } else {
            wanted.join(", ")
        };
        for (p, span) in &params {
            if let Some(span) = span
                && !wanted.contains(p)
            {
                return Err(self.err(
                    &format!("{base}.{p}"),
                    span.clone(),
                    format!("not a parameter of kind \"{kind}\" (it takes {expect})"),
                ));
            }
        }
        for p in wanted {
            if params.iter().any(|(q, s)| q == p && s.is_none()) {
                return Err(self.err(
                    &base,
                    raw.span(),
                    format!("missing required key `{p}` for kind \"{kind}\" (it takes {expect})"),
                ));
            }
        }
        let num = |p: &str, v: &Option<Spanned<f64>>| -> Result<f64, SceneError> {
            self.finite(&format!("{base}.{p}"), v.as_ref().expect("checked present"))
        };
        let pos = |p: &str, v: &Option<Spanned<f64>>, what: &str| -> Result<f64, SceneError> {
            self.positive(
                &format!("{base}.{p}"),
                v.as_ref().expect("checked present"),
                what,
            )
        };
        Ok(match kind {
            "zero" => Signal::Zero,
            "constant" => Signal::Constant {
                value: num("value", &r.value)?,
            },
            "ramp" => Signal::Ramp {
                rate: num("rate", &r.rate)?,
            },
            "spin-up" => Signal::SpinUp {
                final_value: num("final", &r.final_value)?,
                ramp_time: pos("ramp_time", &r.ramp_time, "ramp time in s")?,
            },
            "one-minus-cos" => Signal::OneMinusCos {
                amplitude: num("amplitude", &r.amplitude)?,
                frequency: num("frequency", &r.frequency)?,
            },
            "sine" => Signal::Sine {
                amplitude: num("amplitude", &r.amplitude)?,
                frequency: num("frequency", &r.frequency)?,
            },
            "table" => {
                let f = r.file.as_ref().expect("checked present");
                let path = dir.join(f.get_ref());
                let key = format!("{base}.file");
                let shown = path.display().to_string();
                let table = TableProfile::from_csv_file(&path).map_err(|e| match e {
                    TableError::Io { source, .. } => self.err(
                        &key,
                        f.span(),
                        format!("{shown}: cannot read the table: {source}"),
                    ),
                    other => self.err(&key, f.span(), format!("{shown}: {other}")),
                })?;
                table.covers(0.0, t_end).map_err(|e| {
                    self.err(
                        &key,
                        f.span(),
                        format!("{shown}: {e} (the scene runs from 0 to t_end = {t_end} s)"),
                    )
                })?;
                let points = table
                    .times()
                    .iter()
                    .copied()
                    .zip(table.values().iter().copied())
                    .collect();
                Signal::Table { file: path, points }
            }
            "input" => Signal::Input,
            _ => unreachable!("kind checked above"),
        })
    }
}

fn quoted_list<S: AsRef<str>>(names: &[S]) -> String {
    names
        .iter()
        .map(|n| format!("\"{}\"", n.as_ref()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The `(key, count)` entry of `counts` that counts the model's `field`.
fn counting<'a>(
    counts: &'a [(String, usize)],
    system: &DerivedSystem,
    field: &str,
) -> Option<&'a (String, usize)> {
    counts
        .iter()
        .find(|(k, _)| field_for_key(system, k).is_some_and(|f| f.name == field))
}

/// The names of a model's input signals (its applied loads' `T`, `F`), in
/// the order of [`DerivedSystem::inputs`].
#[must_use]
pub fn input_names(system: &DerivedSystem) -> Vec<String> {
    system
        .inputs
        .iter()
        .filter_map(|&i| system.signals.get(usize::from(i)).cloned())
        .collect()
}

/// A model's free speeds with their angles, `(speed, angle)` (`("w3",
/// "theta3")`), in the order of [`DerivedSystem::free_speeds`].
#[must_use]
pub fn free_names(system: &DerivedSystem) -> Vec<(String, String)> {
    kanegen_runtime::ir::free_speed_names(system)
        .into_iter()
        .zip(system.free_speeds.iter().map(|f| f.angle.clone()))
        .collect()
}

/// The `[modes]` keys of a model, in field order.
fn mode_keys(system: &DerivedSystem) -> Vec<String> {
    system
        .fields
        .iter()
        .map(|f| key_for_field(system, f))
        .collect()
}

/// The dotted path of the deepest key whose key or value contains `offset`
/// (tables declared by a `[header]` have a span that does not cover their
/// entries, so every table is searched).
fn key_at(table: &DeTable<'_>, offset: usize, prefix: &str) -> Option<String> {
    let mut best: Option<String> = None;
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.get_ref().to_string()
        } else {
            format!("{prefix}.{}", k.get_ref())
        };
        if let DeValue::Table(inner) = v.get_ref()
            && let Some(deeper) = key_at(inner, offset, &path)
        {
            return Some(deeper);
        }
        if k.span().contains(&offset) || v.span().contains(&offset) {
            best = Some(path);
        }
    }
    best
}

/// The dotted path of the table whose span starts at `offset` (for a
/// missing key, serde points at the table that lacks it).
fn table_at(table: &DeTable<'_>, offset: usize, prefix: &str) -> Option<String> {
    for (k, v) in table {
        if let DeValue::Table(inner) = v.get_ref() {
            let path = if prefix.is_empty() {
                k.get_ref().to_string()
            } else {
                format!("{prefix}.{}", k.get_ref())
            };
            if v.span().start == offset || k.span().start == offset {
                return Some(path);
            }
            if let Some(deeper) = table_at(inner, offset, &path) {
                return Some(deeper);
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
model = "hdv"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 3
u2 = 3
u3 = 0
[motion]
w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }
[initial]
tip_u2 = 0.1
[solve]
t_end = 30.0
method = "dop853"
rtol = 1e-10
atol = 1e-12
output_every = 0.1
"#;

    fn with_order(line: &str, model: &str) -> Result<Scene, SceneError> {
        let text = GOOD.replacen(
            "model = \"hdv\"",
            &format!("model = \"{model}\"\n{line}"),
            1,
        );
        assert_ne!(text, GOOD, "the model line is in the scene");
        Scene::parse(&text, "order.toml", Path::new("."))
    }

    #[test]
    fn order_defaults_to_one_and_selects_the_derivation() {
        let s = Scene::parse(GOOD, "good.toml", Path::new(".")).unwrap();
        assert_eq!(s.order(), 1);
        assert_eq!(s.system().unwrap().order, 1);
        let s3 = with_order("order = 3", "hdv").unwrap();
        assert_eq!(s3.order(), 3);
        let sys = s3.system().unwrap();
        assert_eq!(sys.order, 3);
        assert!(
            sys.equations
                .iter()
                .flat_map(|e| &e.terms)
                .any(|t| t.degree() == 3),
            "order 3 keeps cubic terms"
        );
    }

    #[test]
    fn a_bad_order_is_located_at_its_key() {
        // Line 3 of the scene: `model = ...` is line 2 (GOOD starts with a
        // newline), the inserted `order` line 3.
        let e = with_order("order = 4", "hdv").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("order"));
        assert_eq!(e.position, Some((3, 9)));
        assert!(
            e.message
                .contains("unsupported order 4: the supported orders are 1, 2, 3"),
            "{e}"
        );
        let e = with_order("order = -1", "hdv").unwrap_err();
        assert!(e.message.contains("unsupported order -1"), "{e}");
        let e = with_order("order = 2.5", "hdv").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("order"), "{e}");
        assert!(e.message.contains("expected a whole number"), "{e}");
        let e = with_order("order = \"3\"", "hdv").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("order"), "{e}");
    }

    #[test]
    fn an_order_the_description_is_not_accurate_for_is_refused_at_the_key() {
        // CL declares no accuracy: it is a linear model.
        let e = with_order("order = 3", "cl").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("order"));
        assert_eq!(e.position.map(|p| p.0), Some(3));
        assert!(e.message.contains("accurate to order 1 only"), "{e}");
        assert!(e.message.contains("accurate_to order 3;"), "{e}");
    }

    #[test]
    fn the_issue_example_parses() {
        let s = Scene::parse(GOOD, "good.toml", Path::new(".")).unwrap();
        assert_eq!(s.model, "hdv");
        assert_eq!(
            s.modes.counts,
            [
                ("axial".to_string(), 3),
                ("u2".to_string(), 3),
                ("u3".to_string(), 0)
            ]
        );
        assert_eq!(
            s.signal("w3"),
            Signal::SpinUp {
                final_value: 6.0,
                ramp_time: 15.0
            }
        );
        assert_eq!(s.solve.outputs, ["tip_u1", "tip_u2", "tip_u3"]);
    }

    #[test]
    fn an_input_signal_is_time_varying_for_specialization_and_takes_no_parameters() {
        let text = GOOD.replace(
            r#"w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }"#,
            r#"w3 = { kind = "input" }"#,
        );
        let s = Scene::parse(&text, "in.toml", Path::new(".")).unwrap();
        assert_eq!(s.signal("w3"), Signal::Input);
        let system = s.system().unwrap();
        let spec = s.spec(&system);
        assert_eq!(
            spec.signals.get("w3"),
            Some(&crate::scene::SignalClass::TimeVarying)
        );

        let bad = GOOD.replace(
            r#"w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }"#,
            r#"w3 = { kind = "input", value = 1.0 }"#,
        );
        let e = Scene::parse(&bad, "in.toml", Path::new(".")).unwrap_err();
        assert!(e.to_string().contains("motion.w3.value"), "{e}");
        assert!(
            e.to_string().contains("not a parameter of kind \"input\""),
            "{e}"
        );
    }

    fn with_damping(table: &str) -> Result<Scene, SceneError> {
        let text = GOOD.replace("[solve]", &format!("[damping]\n{table}\n[solve]"));
        Scene::parse(&text, "d.toml", Path::new("."))
    }

    #[test]
    fn damping_is_keyed_like_modes_and_kept_in_field_order() {
        let s = with_damping("u2 = 0.01\naxial = 0.005").unwrap();
        assert_eq!(
            s.damping,
            [("axial".to_string(), 0.005), ("u2".to_string(), 0.01)]
        );
        let system = s.system().unwrap();
        // By field name: HDV's axial field is `s`.
        assert_eq!(
            s.field_damping(&system).unwrap(),
            [("s".to_string(), 0.005), ("u2".to_string(), 0.01)]
        );
        // Without the table, nothing is damped.
        let plain = Scene::parse(GOOD, "good.toml", Path::new(".")).unwrap();
        assert!(plain.damping.is_empty());
    }

    #[test]
    fn a_field_damped_twice_is_refused_at_the_second_key() {
        let e = with_damping("axial = 0.01\ns = 0.02").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("damping.s"));
        assert!(
            e.message
                .contains("damps the field `s` again (`damping.axial`)"),
            "{e}"
        );
        assert!(e.position.is_some());
    }

    /// A scene of the hub-beam model (free `w3`, angle `theta3`, input
    /// torque `T`): `motion`, `inputs`, `initial` are the bodies of those
    /// tables, `solve` extra `[solve]` lines. Line 1 is the `model` line.
    fn hub_text(motion: &str, inputs: &str, initial: &str, solve: &str) -> String {
        format!(
            r#"model = "examples/models/hub-beam.kane"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[constants]
R = 0.5
J = 10.0
[modes]
axial = 1
u2 = 2
u3 = 0
[motion]
{motion}
[inputs]
{inputs}
[initial]
{initial}
[solve]
t_end = 2.0
output_every = 0.1
{solve}
"#
        )
    }

    /// The workspace root: hub scenes name the model from there.
    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    fn hub(motion: &str, inputs: &str, initial: &str, solve: &str) -> Result<Scene, SceneError> {
        Scene::parse(
            &hub_text(motion, inputs, initial, solve),
            "hub.toml",
            &root(),
        )
    }

    const TORQUE: &str = r#"T = { kind = "constant", value = 63.2 }"#;

    #[test]
    fn a_hub_scene_gives_inputs_free_initial_values_and_free_outputs() {
        let s = hub(
            "",
            TORQUE,
            "w3 = 3.0\ntip_u2 = 0.1",
            r#"outputs = ["theta3", "w3", "tip_u2"]"#,
        )
        .unwrap();
        assert!(s.motion.is_empty());
        assert_eq!(
            s.inputs,
            [("T".to_string(), Signal::Constant { value: 63.2 })]
        );
        assert_eq!(s.signal("T"), Signal::Constant { value: 63.2 });
        // A free speed has no profile: its value is a state.
        assert_eq!(s.signal("w3"), Signal::Zero);
        assert_eq!(s.profiles(), s.inputs);
        assert_eq!(
            s.initial_free(),
            [("w3".to_string(), 3.0), ("theta3".to_string(), 0.0)]
        );
        assert_eq!(s.initial.get("w3"), 3.0);
        assert_eq!(s.initial.get("theta3"), 0.0);
        assert_eq!(s.initial.values, [("tip_u2".to_string(), 0.1)]);
        // Columns: each free speed and its angle, then the model's outputs.
        assert_eq!(s.solve.outputs, ["w3", "theta3", "tip_u2"]);
        assert_eq!(s.constant("J"), Some(10.0));

        // Defaults: an input left out is zero, the states start at zero,
        // all outputs and states are written.
        let s = hub("", "", "theta3 = 0.5", "").unwrap();
        assert!(s.inputs.is_empty());
        assert_eq!(s.signal("T"), Signal::Zero);
        assert_eq!(
            s.initial_free(),
            [("w3".to_string(), 0.0), ("theta3".to_string(), 0.5)]
        );
        assert_eq!(
            s.solve.outputs,
            ["w3", "theta3", "tip_u1", "tip_u2", "tip_u3"]
        );

        // Prescribed signals stay in [motion] beside the inputs.
        let s = hub(
            r#"w1 = { kind = "sine", amplitude = 0.1, frequency = 2.0 }"#,
            r#"T = { kind = "ramp", rate = 5.0 }"#,
            "",
            "",
        )
        .unwrap();
        assert_eq!(
            s.profiles(),
            [
                (
                    "w1".to_string(),
                    Signal::Sine {
                        amplitude: 0.1,
                        frequency: 2.0
                    }
                ),
                ("T".to_string(), Signal::Ramp { rate: 5.0 }),
            ]
        );

        // Without free speeds, nothing changes.
        let plain = Scene::parse(GOOD, "good.toml", Path::new(".")).unwrap();
        assert!(plain.inputs.is_empty());
        assert!(plain.initial_free().is_empty());
    }

    #[test]
    fn the_spec_knows_zero_inputs_and_never_knows_a_free_speed() {
        use crate::scene::SignalClass;
        let s = hub("", TORQUE, "", "").unwrap();
        let system = s.system().unwrap();
        let spec = s.spec(&system);
        assert_eq!(spec.inputs, ["T"]);
        assert_eq!(spec.free_speeds, ["w3"]);
        assert_eq!(spec.class_of("T"), SignalClass::Constant(Some(63.2)));
        // Not in [motion], yet not zero: its value is a state.
        assert_eq!(spec.class_of("w3"), SignalClass::TimeVarying);
        assert!(!spec.class_of("w3").is_zero(0) && !spec.class_of("w3").is_zero(1));
        assert_eq!(spec.class_of("w1"), SignalClass::Zero);
        assert!(spec.zero_inputs().is_empty());
        assert!(!spec.is_constant_motion());
        assert!(
            spec.describe_for(&system.signals)
                .starts_with("w3: free, T: constant 63.2;"),
            "{}",
            spec.describe_for(&system.signals)
        );

        // An input left out (or given zero) is known to be zero.
        for inputs in ["", r#"T = { kind = "zero" }"#] {
            let s = hub("", inputs, "", "").unwrap();
            let spec = s.spec(&system);
            assert_eq!(spec.class_of("T"), SignalClass::Zero, "{inputs}");
            assert_eq!(spec.zero_inputs(), ["T"], "{inputs}");
        }
        // A table or an exported input is time-varying.
        let s = hub("", r#"T = { kind = "input" }"#, "", "").unwrap();
        assert_eq!(s.signal("T"), Signal::Input);
        assert_eq!(s.spec(&system).class_of("T"), SignalClass::TimeVarying);
    }

    #[test]
    fn the_shipped_slew_scene_loads() {
        let s = Scene::load(&root().join("examples/scenes/hub-slew.toml")).unwrap();
        let Signal::Table { points, .. } = s.signal("T") else {
            panic!("T is a table: {:?}", s.signal("T"));
        };
        assert_eq!(points.first(), Some(&(0.0, 118.25)));
        assert_eq!(points.last(), Some(&(6.0, 0.0)));
        let at = |t: f64| {
            points
                .iter()
                .find(|(u, _)| (u - t).abs() < 1e-9)
                .map(|p| p.1)
        };
        assert_eq!(at(1.0), Some(118.25));
        assert_eq!(at(3.0), Some(-118.25));
        assert_eq!(at(5.0), Some(0.0));
        // The rigid slew (J_tot = 473 kg m^2) turns the hub by T0 t1^2 / J_tot.
        let (r, l, rho, j) = (
            s.constant("R").unwrap(),
            s.constant("L").unwrap(),
            s.constant("rho").unwrap(),
            s.constant("J").unwrap(),
        );
        let j_tot = j + rho * ((r + l).powi(3) - r.powi(3)) / 3.0;
        assert!((j_tot - 473.0).abs() < 1e-9, "{j_tot}");
        assert!((118.25 * 2.0f64.powi(2) / j_tot - 1.0).abs() < 1e-12);
        assert_eq!(s.solve.outputs, ["w3", "theta3", "tip_u2"]);
        assert_eq!(
            s.initial_free(),
            [("w3".to_string(), 0.0), ("theta3".to_string(), 0.0)]
        );
        let system = s.system().unwrap();
        assert_eq!(
            crate::scene_file::free_names(&system),
            [("w3".to_string(), "theta3".to_string())]
        );
        assert_eq!(input_names(&system), ["T"]);
    }

    /// The error of `r` as `file:line:col: `key`: message`, checked to be
    /// located at `key`.
    fn located(r: Result<Scene, SceneError>, key: &str) -> String {
        let e = r.expect_err("refused");
        assert_eq!(e.key.as_deref(), Some(key), "{e}");
        assert!(e.position.is_some(), "{e}");
        e.to_string()
    }

    #[test]
    fn states_and_inputs_in_the_wrong_table_are_refused_at_the_key() {
        // The entries of [motion], [inputs] and [initial] are lines 16, 18
        // and 20 (an empty body is a blank line), `outputs` line 24.
        let e = located(
            hub(r#"w3 = { kind = "constant", value = 3.0 }"#, "", "", ""),
            "motion.w3",
        );
        assert_eq!(
            e,
            "hub.toml:16:1: `motion.w3`: w3 is a free speed of model `hub_beam` (its value is a state): set its initial value in [initial] instead"
        );
        let e = located(
            hub(r#"theta3 = { kind = "ramp", rate = 1.0 }"#, "", "", ""),
            "motion.theta3",
        );
        assert_eq!(
            e,
            "hub.toml:16:1: `motion.theta3`: theta3 is the angle of the free speed w3 of model `hub_beam` (a state): set its initial value in [initial] instead"
        );
        let e = located(hub(TORQUE, "", "", ""), "motion.T");
        assert_eq!(
            e,
            "hub.toml:16:1: `motion.T`: T is an input (an applied load) of model `hub_beam`: give its profile in [inputs] instead"
        );
        // An unknown motion signal lists the prescribed ones only.
        let e = located(hub(r#"w4 = { kind = "zero" }"#, "", "", ""), "motion.w4");
        assert_eq!(
            e,
            "hub.toml:16:1: `motion.w4`: unknown key `w4`, expected one of `w1`, `w2`, `v1`, `v2`, `v3`"
        );

        // [inputs]
        let e = located(
            hub("", r#"Q = { kind = "constant", value = 1.0 }"#, "", ""),
            "inputs.Q",
        );
        assert_eq!(
            e,
            "hub.toml:18:1: `inputs.Q`: unknown key `Q`, expected one of `T` (the inputs of model `hub_beam`)"
        );
        let e = located(
            hub("", r#"w1 = { kind = "constant", value = 1.0 }"#, "", ""),
            "inputs.w1",
        );
        assert_eq!(
            e,
            "hub.toml:18:1: `inputs.w1`: w1 is a prescribed motion signal of model `hub_beam`, not an input: give its profile in [motion] instead"
        );
        let e = located(
            hub("", r#"w3 = { kind = "constant", value = 1.0 }"#, "", ""),
            "inputs.w3",
        );
        assert!(
            e.starts_with("hub.toml:18:1: `inputs.w3`: w3 is a free speed of model `hub_beam`"),
            "{e}"
        );
        // A model without loads has no inputs.
        let text = GOOD.replace("[initial]", "[inputs]\nT = { kind = \"zero\" }\n[initial]");
        let e = located(Scene::parse(&text, "good.toml", Path::new(".")), "inputs.T");
        assert_eq!(
            e,
            "good.toml:16:1: `inputs.T`: model `hdv` has no inputs (its description applies no loads), so [inputs] must be empty"
        );

        // [initial]
        let e = located(hub("", "", "omega = 1.0", ""), "initial.omega");
        assert_eq!(
            e,
            "hub.toml:20:1: `initial.omega`: unknown key `omega`, expected one of `tip_u1`, `tip_u2`, `tip_u3`, `w3`, `theta3`"
        );
        let e = located(hub("", "", "T = 1.0", ""), "initial.T");
        assert!(
            e.ends_with("(`T` is an input of model `hub_beam`: give its profile in [inputs])"),
            "{e}"
        );
        let e = located(hub("", "", "w1 = 1.0", ""), "initial.w1");
        assert!(
            e.ends_with(
                "(`w1` is a prescribed signal of model `hub_beam`: give its profile in [motion])"
            ),
            "{e}"
        );
        let e = located(hub("", "", "w3 = inf", ""), "initial.w3");
        assert_eq!(
            e,
            "hub.toml:20:6: `initial.w3`: expected a finite number, got inf"
        );
        // Without free speeds: the model's outputs only (and the hint).
        let text = GOOD.replace("tip_u2 = 0.1", "w3 = 3.0");
        let e = located(
            Scene::parse(&text, "good.toml", Path::new(".")),
            "initial.w3",
        );
        assert_eq!(
            e,
            "good.toml:16:1: `initial.w3`: unknown key `w3`, expected one of `tip_u1`, `tip_u2`, `tip_u3` (`w3` is a prescribed signal of model `hdv`: give its profile in [motion])"
        );

        // outputs: the free speeds and angles are allowed, others listed
        let e = located(hub("", "", "", r#"outputs = ["omega"]"#), "solve.outputs");
        assert_eq!(
            e,
            "hub.toml:24:12: `solve.outputs`: unknown output \"omega\", expected one of \"w3\", \"theta3\", \"tip_u1\", \"tip_u2\", \"tip_u3\""
        );
        assert_eq!(
            hub("", "", "", r#"outputs = ["theta3"]"#)
                .unwrap()
                .solve
                .outputs,
            ["theta3"]
        );
    }

    #[test]
    fn an_input_profile_is_parsed_and_checked_like_motion() {
        let e = located(hub("", r#"T = { kind = "step" }"#, "", ""), "inputs.T.kind");
        assert!(
            e.starts_with("hub.toml:18:14: `inputs.T.kind`: unknown profile kind \"step\", expected one of \"zero\", \"constant\""),
            "{e}"
        );
        let e = located(hub("", r#"T = { kind = "constant" }"#, "", ""), "inputs.T");
        assert_eq!(
            e,
            "hub.toml:18:5: `inputs.T`: missing required key `value` for kind \"constant\" (it takes value)"
        );
        let e = located(
            hub(
                "",
                r#"T = { kind = "constant", value = 1.0, rate = 2.0 }"#,
                "",
                "",
            ),
            "inputs.T.rate",
        );
        assert!(
            e.contains("not a parameter of kind \"constant\" (it takes value)"),
            "{e}"
        );
        let e = located(
            hub(
                "",
                r#"T = { kind = "constant", value = 1.0, extra = 2.0 }"#,
                "",
                "",
            ),
            "inputs.T.extra",
        );
        assert!(
            e.contains("unknown key `extra`, expected one of `kind`"),
            "{e}"
        );
        let e = located(
            hub("", r#"T = { kind = "constant", value = nan }"#, "", ""),
            "inputs.T.value",
        );
        assert!(e.ends_with("expected a finite number, got NaN"), "{e}");
        let e = located(
            hub(
                "",
                r#"T = { kind = "table", file = "missing.csv" }"#,
                "",
                "",
            ),
            "inputs.T.file",
        );
        assert!(e.contains("missing.csv: cannot read the table"), "{e}");
        // A table shorter than the run.
        let text = hub_text(
            "",
            r#"T = { kind = "table", file = "examples/scenes/hub-slew-torque.csv" }"#,
            "",
            "",
        )
        .replace("t_end = 2.0", "t_end = 7.0");
        let e = located(Scene::parse(&text, "hub.toml", &root()), "inputs.T.file");
        assert!(e.contains("(the scene runs from 0 to t_end = 7 s)"), "{e}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 64, ..Default::default() })]

        /// Any signal-like name in `[motion]`, `[inputs]` or `[initial]` of
        /// the hub model: accepted exactly where it belongs (a prescribed
        /// signal in `[motion]`, the input `T` in `[inputs]`, an output, the
        /// free speed `w3` or its angle `theta3` in `[initial]`), with a
        /// finite value; otherwise a located error at `TABLE.NAME` (or
        /// deeper, `TABLE.NAME.value` for a bad number). Never a panic.
        #[test]
        fn any_name_in_motion_inputs_or_initial_is_accepted_or_located(
            table in proptest::sample::select(vec!["motion", "inputs", "initial"]),
            name in proptest::sample::select(vec!["w1", "v3", "w3", "theta3", "T", "Q", "tip_u2", "u2"]),
            v in proptest::prop_oneof![
                -100.0f64..100.0,
                proptest::strategy::Just(f64::NAN),
                proptest::strategy::Just(f64::INFINITY),
            ],
        ) {
            let value = if v.is_nan() { "nan".to_string() } else if v.is_infinite() {
                "inf".to_string()
            } else { format!("{v:?}") };
            let entry = if table == "initial" {
                format!("{name} = {value}")
            } else {
                format!("{name} = {{ kind = \"constant\", value = {value} }}")
            };
            let r = match table {
                "motion" => hub(&entry, "", "", ""),
                "inputs" => hub("", &entry, "", ""),
                _ => hub("", "", &entry, ""),
            };
            let belongs = match table {
                "motion" => matches!(name, "w1" | "v3"),
                "inputs" => name == "T",
                _ => matches!(name, "w3" | "theta3" | "tip_u2"),
            };
            let good = belongs && v.is_finite();
            match r {
                Ok(s) => {
                    proptest::prop_assert!(good, "accepted [{table}] {entry}");
                    if table == "initial" {
                        proptest::prop_assert_eq!(s.initial.get(name), v);
                    } else {
                        proptest::prop_assert_eq!(s.signal(name), Signal::Constant { value: v });
                        let spec = s.spec(&s.system().unwrap());
                        proptest::prop_assert_eq!(
                            spec.class_of(name),
                            crate::scene::SignalClass::Constant(Some(v))
                        );
                    }
                    proptest::prop_assert_eq!(
                        s.initial_free().len(), 2, "w3 and theta3 always have a value"
                    );
                }
                Err(e) => {
                    proptest::prop_assert!(!good, "refused [{table}] {entry}: {e}");
                    let want = format!("{table}.{name}");
                    let key = e.key.clone().unwrap_or_default();
                    proptest::prop_assert!(
                        key == want || key.starts_with(&format!("{want}.")),
                        "{}", e
                    );
                    proptest::prop_assert!(e.position.is_some(), "{}", e);
                    proptest::prop_assert!(e.to_string().starts_with("hub.toml:"), "{}", e);
                    if !belongs {
                        // Where it belongs, or what is allowed, is named.
                        let m = &e.message;
                        proptest::prop_assert!(
                            m.contains("[initial]") || m.contains("[inputs]")
                                || m.contains("[motion]") || m.contains("expected one of"),
                            "{}", e
                        );
                    }
                }
            }
        }

        /// Any key and number in `[damping]`: accepted exactly when the key
        /// names a field with modes and the ratio is finite in `[0, 1)`;
        /// otherwise a located error at `damping.KEY`. Never a panic.
        #[test]
        fn any_damping_entry_is_accepted_or_located(
            key in proptest::sample::select(vec!["axial", "s", "u2", "u3", "u1", "w3", "U2"]),
            v in proptest::prop_oneof![
                proptest::num::f64::ANY,
                -2.0f64..2.0,
                proptest::strategy::Just(0.0),
                proptest::strategy::Just(1.0),
            ],
        ) {
            let value = if v.is_nan() { "nan".to_string() } else if v.is_infinite() {
                if v > 0.0 { "inf".to_string() } else { "-inf".to_string() }
            } else { format!("{v:?}") };
            let r = with_damping(&format!("{key} = {value}"));
            let has_modes = matches!(key, "axial" | "s" | "u2");
            let good = has_modes && v.is_finite() && (0.0..1.0).contains(&v);
            match r {
                Ok(s) => {
                    proptest::prop_assert!(good, "accepted {key} = {value}");
                    proptest::prop_assert_eq!(s.damping, vec![(key.to_string(), v)]);
                }
                Err(e) => {
                    proptest::prop_assert!(!good, "refused {key} = {value}: {e}");
                    let want = format!("damping.{key}");
                    proptest::prop_assert_eq!(e.key.as_deref(), Some(want.as_str()), "{}", e);
                    proptest::prop_assert!(e.position.is_some(), "{}", e);
                }
            }
        }
    }
}
