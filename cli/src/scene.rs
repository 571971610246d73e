//! Scene files: loading, validation and the typed [`Scene`].
//!
//! A scene is a TOML file (the format of issue 5, a contract: extend it,
//! don't change it):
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
//! Every problem is reported as a [`SceneError`] naming the file, the line
//! and column, the dotted key and what was expected.

use kanegen_runtime::profile::{TableError, TableProfile};
use serde::Deserialize;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// The names of the six motion signals, in the order of the derived systems.
pub const SIGNAL_NAMES: [&str; 6] = ["w1", "w2", "w3", "v1", "v2", "v3"];

/// The output names a scene may ask for, in CSV column order.
pub const OUTPUT_NAMES: [&str; 3] = ["tip_u1", "tip_u2", "tip_u3"];

/// The profile kinds a motion signal may have.
pub const PROFILE_KINDS: [&str; 7] = [
    "zero",
    "constant",
    "ramp",
    "spin-up",
    "one-minus-cos",
    "sine",
    "table",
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

/// Mode counts per displacement direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Modes {
    /// Modes of the field in direction `a1` (CL: `u1`, HDV: the stretch `s`).
    pub axial: usize,
    /// Modes of `u2` (bending in the `a1 a2` plane).
    pub u2: usize,
    /// Modes of `u3` (bending in the `a1 a3` plane).
    pub u3: usize,
}

impl Modes {
    /// The counts as `[axial, u2, u3]`.
    #[must_use]
    pub fn as_array(&self) -> [usize; 3] {
        [self.axial, self.u2, self.u3]
    }

    /// Total number of generalized coordinates.
    #[must_use]
    pub fn total(&self) -> usize {
        self.axial + self.u2 + self.u3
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
        }
    }
}

/// Initial tip deflections (the first mode of the field, scaled).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Initial {
    /// Tip deflection in `a2`, m, carried by the first `u2` mode.
    pub tip_u2: f64,
    /// Tip deflection in `a3`, m, carried by the first `u3` mode.
    pub tip_u3: f64,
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
    /// Wanted outputs, in CSV column order (a subset of [`OUTPUT_NAMES`]).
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
    /// The six motion signals, `w1 w2 w3 v1 v2 v3`.
    pub motion: [Signal; 6],
    /// Initial condition.
    pub initial: Initial,
    /// Integration settings.
    pub solve: Solve,
    /// Further constants of a description file's model (an extension of the
    /// issue's format: an optional `[constants]` table, e.g. `R = 0.5` for a
    /// hub offset), by the description's names.
    pub constants: Vec<(String, f64)>,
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
        let ctx = Ctx { text, file };
        let doc = DeTable::parse(text).map_err(|e| ctx.toml_error(&e, None))?;
        let raw: RawScene =
            toml::from_str(text).map_err(|e| ctx.toml_error(&e, Some(doc.get_ref())))?;
        ctx.validate(raw, dir)
    }
}

// ---------------------------------------------------------------------------
// Raw (serde) form.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    model: Spanned<String>,
    beam: Spanned<RawBeam>,
    modes: Spanned<RawModes>,
    #[serde(default)]
    motion: Option<Spanned<RawMotion>>,
    #[serde(default)]
    initial: Option<RawInitial>,
    solve: Spanned<RawSolve>,
    #[serde(default)]
    constants: Option<std::collections::BTreeMap<String, Spanned<f64>>>,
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
#[serde(deny_unknown_fields)]
struct RawModes {
    axial: Spanned<u32>,
    u2: Spanned<u32>,
    u3: Spanned<u32>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawMotion {
    w1: Option<Spanned<RawSignal>>,
    w2: Option<Spanned<RawSignal>>,
    w3: Option<Spanned<RawSignal>>,
    v1: Option<Spanned<RawSignal>>,
    v2: Option<Spanned<RawSignal>>,
    v3: Option<Spanned<RawSignal>>,
}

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
#[serde(deny_unknown_fields)]
struct RawInitial {
    tip_u2: Option<Spanned<f64>>,
    tip_u3: Option<Spanned<f64>>,
}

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
const ROOT_KEYS: [&str; 7] = [
    "model",
    "beam",
    "modes",
    "motion",
    "initial",
    "solve",
    "constants",
];

/// The integrator names a scene may give.
pub const METHOD_NAMES: [&str; 5] = ["rk4", "dopri5", "dop853", "sdirk4", "exact"];

// ---------------------------------------------------------------------------
// Validation.

struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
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
            "cl" | "hdv" => model_name,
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

        // modes
        let m = raw.modes.get_ref();
        let modes = Modes {
            axial: *m.axial.get_ref() as usize,
            u2: *m.u2.get_ref() as usize,
            u3: *m.u3.get_ref() as usize,
        };
        for (key, v) in [
            ("modes.axial", &m.axial),
            ("modes.u2", &m.u2),
            ("modes.u3", &m.u3),
        ] {
            if *v.get_ref() > 60 {
                return Err(self.err(
                    key,
                    v.span(),
                    format!("expected at most 60 modes, got {}", v.get_ref()),
                ));
            }
        }
        if modes.total() == 0 {
            return Err(self.err(
                "modes",
                raw.modes.span(),
                "expected at least one mode in total, got axial = u2 = u3 = 0",
            ));
        }

        let s = raw.solve.get_ref();
        let t_end = self.positive("solve.t_end", &s.t_end, "end time in s")?;

        // motion
        let mut motion: [Signal; 6] = Default::default();
        if let Some(raw_motion) = &raw.motion {
            let rm = raw_motion.get_ref();
            let entries = [&rm.w1, &rm.w2, &rm.w3, &rm.v1, &rm.v2, &rm.v3];
            for (k, entry) in entries.into_iter().enumerate() {
                if let Some(sig) = entry {
                    motion[k] = self.signal(SIGNAL_NAMES[k], sig, dir, t_end)?;
                }
            }
        }

        // initial
        let mut initial = Initial::default();
        if let Some(ri) = &raw.initial {
            if let Some(v) = &ri.tip_u2 {
                initial.tip_u2 = self.finite("initial.tip_u2", v)?;
                if initial.tip_u2 != 0.0 && modes.u2 == 0 {
                    return Err(self.err(
                        "initial.tip_u2",
                        v.span(),
                        format!(
                            "needs at least one u2 mode, but modes.u2 = 0 (line {})",
                            self.position(m.u2.span().start).0
                        ),
                    ));
                }
            }
            if let Some(v) = &ri.tip_u3 {
                initial.tip_u3 = self.finite("initial.tip_u3", v)?;
                if initial.tip_u3 != 0.0 && modes.u3 == 0 {
                    return Err(self.err(
                        "initial.tip_u3",
                        v.span(),
                        format!(
                            "needs at least one u3 mode, but modes.u3 = 0 (line {})",
                            self.position(m.u3.span().start).0
                        ),
                    ));
                }
            }
        }

        // solve
        let method = match &s.method {
            None => "dop853".to_string(),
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
        let outputs = match &s.outputs {
            None => OUTPUT_NAMES.iter().map(|s| (*s).to_string()).collect(),
            Some(list) => {
                let mut wanted = [false; 3];
                for name in list.get_ref() {
                    let Some(k) = OUTPUT_NAMES.iter().position(|o| o == name.get_ref()) else {
                        return Err(self.err(
                            "solve.outputs",
                            name.span(),
                            format!(
                                "unknown output \"{}\", expected one of {}",
                                name.get_ref(),
                                quoted_list(&OUTPUT_NAMES)
                            ),
                        ));
                    };
                    let needs = match k {
                        0 if model == "cl" => (modes.axial == 0).then_some("an axial mode"),
                        0 => None,
                        1 => (modes.u2 == 0).then_some("a u2 mode"),
                        _ => (modes.u3 == 0).then_some("a u3 mode"),
                    };
                    if let Some(what) = needs {
                        return Err(self.err(
                            "solve.outputs",
                            name.span(),
                            format!(
                                "output \"{}\" needs at least {what}, but the [modes] give none",
                                name.get_ref()
                            ),
                        ));
                    }
                    wanted[k] = true;
                }
                if !wanted.iter().any(|w| *w) {
                    return Err(self.err(
                        "solve.outputs",
                        list.span(),
                        format!("expected at least one of {}", quoted_list(&OUTPUT_NAMES)),
                    ));
                }
                OUTPUT_NAMES
                    .iter()
                    .zip(wanted)
                    .filter(|(_, w)| *w)
                    .map(|(n, _)| (*n).to_string())
                    .collect()
            }
        };

        let mut constants = Vec::new();
        for (name, v) in raw.constants.iter().flatten() {
            constants.push((name.clone(), self.finite(&format!("constants.{name}"), v)?));
        }

        Ok(Scene {
            constants,
            file: self.file.to_string(),
            model,
            beam,
            modes,
            motion,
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

    fn signal(
        &self,
        name: &str,
        raw: &Spanned<RawSignal>,
        dir: &Path,
        t_end: f64,
    ) -> Result<Signal, SceneError> {
        let r = raw.get_ref();
        let kind = r.kind.get_ref().as_str();
        let base = format!("motion.{name}");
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
            _ => unreachable!("kind checked above"),
        })
    }
}

fn quoted_list(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| format!("\"{n}\""))
        .collect::<Vec<_>>()
        .join(", ")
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

    #[test]
    fn the_issue_example_parses() {
        let s = Scene::parse(GOOD, "good.toml", Path::new(".")).unwrap();
        assert_eq!(s.model, "hdv");
        assert_eq!(s.modes.as_array(), [3, 3, 0]);
        assert_eq!(
            s.motion[2],
            Signal::SpinUp {
                final_value: 6.0,
                ramp_time: 15.0
            }
        );
        assert_eq!(s.solve.outputs, ["tip_u1", "tip_u2", "tip_u3"]);
    }
}
