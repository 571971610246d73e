//! The scene specialization spec: what a build script states about the
//! prescribed motion, the wanted outputs and the initial state, so that the
//! generator can leave out every term and degree of freedom the scene does not
//! need (see [`crate::specialize`]).

use std::collections::BTreeMap;
use std::fmt;

/// The motion signals of the shipped models (`cl`, `hdv`: the frame's
/// angular velocity `w1 w2 w3` and base velocity `v1 v2 v3`), in their
/// order. Another description may name and count its signals differently:
/// look signals up by name in
/// [`kanegen_runtime::ir::DerivedSystem::signals`], never by position here.
pub const SIGNAL_NAMES: [&str; 6] = ["w1", "w2", "w3", "v1", "v2", "v3"];

/// What a scene says about one prescribed motion signal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SignalClass {
    /// Identically zero (so is its rate).
    Zero,
    /// Constant in time, so its rate is zero. `Some(value)` folds the value
    /// into the kernel at build time; `None` makes it a run-time parameter
    /// of the kernel's constructor.
    Constant(Option<f64>),
    /// Varies linearly in time: the signal itself is time-varying but its
    /// rate is constant (e.g. `v1 = 25 t`, a constant axial acceleration).
    /// `Some(rate)` folds the rate at build time; `None` makes it a run-time
    /// parameter.
    ConstantRate(Option<f64>),
    /// Any function of time, read from the motion source at every evaluation.
    TimeVarying,
}

impl SignalClass {
    /// Whether the signal (derivative 0) or its rate (derivative 1) is
    /// identically zero under this class.
    #[must_use]
    pub fn is_zero(self, derivative: u8) -> bool {
        match self {
            SignalClass::Zero => true,
            SignalClass::Constant(_) => derivative >= 1,
            SignalClass::ConstantRate(_) => derivative >= 2,
            SignalClass::TimeVarying => false,
        }
    }

    /// How the signal (`derivative` 0) or its rate (1) enters the kernel,
    /// provided it is not zero.
    #[must_use]
    pub fn value_kind(self, derivative: u8) -> ValueKind {
        match (self, derivative) {
            (SignalClass::Zero, _) => ValueKind::Known(0.0),
            (SignalClass::Constant(v), 0) | (SignalClass::ConstantRate(v), 1) => match v {
                Some(v) => ValueKind::Known(v),
                None => ValueKind::Parameter,
            },
            (SignalClass::Constant(_), _) => ValueKind::Known(0.0),
            (SignalClass::ConstantRate(_), d) if d >= 2 => ValueKind::Known(0.0),
            _ => ValueKind::Varying,
        }
    }
}

/// How a signal value enters a kernel (see [`SignalClass::value_kind`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ValueKind {
    /// Known at build time: folded into the literals.
    Known(f64),
    /// Constant, given to the kernel's constructor.
    Parameter,
    /// Read from the motion source at run time.
    Varying,
}

impl fmt::Display for SignalClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SignalClass::Zero => write!(f, "zero"),
            SignalClass::Constant(Some(v)) => write!(f, "constant {v:?}"),
            SignalClass::Constant(None) => write!(f, "constant (run-time parameter)"),
            SignalClass::ConstantRate(Some(v)) => write!(f, "constant rate {v:?}"),
            SignalClass::ConstantRate(None) => write!(f, "constant rate (run-time parameter)"),
            SignalClass::TimeVarying => write!(f, "time-varying"),
        }
    }
}

/// A scene: the class of each motion signal (by name), the wanted outputs
/// and the fields that start nonzero.
///
/// Signal names are the model's ([`kanegen_runtime::ir::DerivedSystem::signals`]);
/// they are checked when the scene is specialized
/// ([`crate::specialize::specialize`] reports a name the model lacks).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSpec {
    /// Scene name (a Rust identifier fragment, e.g. `spin_up`); names the
    /// generated type together with the model.
    pub name: String,
    /// Class of every signal not named in [`SceneSpec::signals`]
    /// ([`SignalClass::Zero`] for [`SceneSpec::at_rest`],
    /// [`SignalClass::TimeVarying`] for [`SceneSpec::full`]).
    pub default_signal: SignalClass,
    /// Class of each named signal.
    pub signals: BTreeMap<String, SignalClass>,
    /// Names of the wanted outputs (e.g. `tip_u2`); empty means all. From
    /// a scene file of a model with free speeds, this may also name free
    /// speeds and angles (`w3`, `theta3`: states, not outputs of the
    /// derived system, so not for specialization to resolve).
    pub outputs: Vec<String>,
    /// Fields whose initial state (coordinates or speeds) may be nonzero.
    pub initially_nonzero: Vec<String>,
    /// Modal damping ratio per field name (a scene file's `[damping]`):
    /// `C = 2 zeta sqrt(K) sqrt(M)` in the field's own elastic modes
    /// ([`kanegen_runtime::generic::damping_matrix`]). Baked kernels carry
    /// it in their constant velocity matrix; kernels with run-time beam
    /// properties refuse it (the matrix is not polynomial in them).
    pub damping: BTreeMap<String, f64>,
    /// The model's input signals (its applied loads' `T`, `F`; a scene
    /// file's `[inputs]`), by name. Their class is in
    /// [`SceneSpec::signals`] like a motion signal's: an input the scene
    /// leaves out is [`SignalClass::Zero`], so specialization may drop the
    /// terms it multiplies ([`SceneSpec::zero_inputs`]).
    pub inputs: Vec<String>,
    /// The model's free rigid speeds (`w3`), by name: signals whose value
    /// is a state, never known to be zero or constant.
    /// [`SceneSpec::class_of`] answers [`SignalClass::TimeVarying`] for
    /// them whatever [`SceneSpec::signals`] or
    /// [`SceneSpec::default_signal`] say, so that no term they multiply is
    /// dropped.
    pub free_speeds: Vec<String>,
}

impl SceneSpec {
    /// The unspecialized scene: every signal time-varying, all outputs
    /// wanted, every field possibly nonzero at the start.
    #[must_use]
    pub fn full() -> SceneSpec {
        SceneSpec {
            name: "full".into(),
            default_signal: SignalClass::TimeVarying,
            signals: BTreeMap::new(),
            outputs: Vec::new(),
            initially_nonzero: vec!["*".into()],
            damping: BTreeMap::new(),
            inputs: Vec::new(),
            free_speeds: Vec::new(),
        }
    }

    /// A scene named `name` with every signal zero, all outputs wanted and
    /// the beam at rest; refine it with [`SceneSpec::signal`],
    /// [`SceneSpec::outputs`] and [`SceneSpec::initially_nonzero`].
    #[must_use]
    pub fn at_rest(name: &str) -> SceneSpec {
        SceneSpec {
            name: name.into(),
            default_signal: SignalClass::Zero,
            signals: BTreeMap::new(),
            outputs: Vec::new(),
            initially_nonzero: Vec::new(),
            damping: BTreeMap::new(),
            inputs: Vec::new(),
            free_speeds: Vec::new(),
        }
    }

    /// Set the class of the model's signal `name` (e.g. `w3`). A name the
    /// model does not have is reported when the scene is specialized.
    #[must_use]
    pub fn signal(mut self, name: &str, class: SignalClass) -> SceneSpec {
        self.signals.insert(name.to_string(), class);
        self
    }

    /// Set the class of every signal not named with [`SceneSpec::signal`].
    #[must_use]
    pub fn other_signals(mut self, class: SignalClass) -> SceneSpec {
        self.default_signal = class;
        self
    }

    /// Declare `name` an input signal of the model (an applied load's `T`)
    /// with class `class` ([`SignalClass::Zero`] for an input the scene
    /// leaves out).
    #[must_use]
    pub fn input(mut self, name: &str, class: SignalClass) -> SceneSpec {
        if !self.inputs.iter().any(|i| i == name) {
            self.inputs.push(name.to_string());
        }
        self.signal(name, class)
    }

    /// Declare `name` a free speed of the model (`w3`): its value is a
    /// state, so its class is always [`SignalClass::TimeVarying`].
    #[must_use]
    pub fn free_speed(mut self, name: &str) -> SceneSpec {
        if !self.free_speeds.iter().any(|f| f == name) {
            self.free_speeds.push(name.to_string());
        }
        self
    }

    /// Whether `name` is a free speed ([`SceneSpec::free_speeds`]).
    #[must_use]
    pub fn is_free(&self, name: &str) -> bool {
        self.free_speeds.iter().any(|f| f == name)
    }

    /// The inputs ([`SceneSpec::inputs`]) that are identically zero under
    /// this scene (left out of the scene's `[inputs]`, or given `kind =
    /// "zero"`): the terms they multiply vanish.
    #[must_use]
    pub fn zero_inputs(&self) -> Vec<String> {
        self.inputs
            .iter()
            .filter(|i| self.class_of(i) == SignalClass::Zero)
            .cloned()
            .collect()
    }

    /// The class of signal `name` under this scene
    /// ([`SignalClass::TimeVarying`] for a free speed).
    #[must_use]
    pub fn class_of(&self, name: &str) -> SignalClass {
        if self.is_free(name) {
            return SignalClass::TimeVarying;
        }
        self.signals
            .get(name)
            .copied()
            .unwrap_or(self.default_signal)
    }

    /// The classes of a model's signals `signals`, in that order.
    #[must_use]
    pub fn classes(&self, signals: &[String]) -> Vec<SignalClass> {
        signals.iter().map(|s| self.class_of(s)).collect()
    }

    /// The signals this scene names that are not in `signals`, sorted.
    #[must_use]
    pub fn unknown_signals(&self, signals: &[String]) -> Vec<String> {
        self.signals
            .keys()
            .filter(|n| !signals.contains(n))
            .cloned()
            .collect()
    }

    /// Set the wanted outputs (empty: all).
    #[must_use]
    pub fn outputs(mut self, names: &[&str]) -> SceneSpec {
        self.outputs = names.iter().map(|s| (*s).to_string()).collect();
        self
    }

    /// Set the fields that start nonzero (`"*"` means every field).
    #[must_use]
    pub fn initially_nonzero(mut self, fields: &[&str]) -> SceneSpec {
        self.initially_nonzero = fields.iter().map(|s| (*s).to_string()).collect();
        self
    }

    /// Damp field `name` with modal damping ratio `zeta` (see
    /// [`SceneSpec::damping`]).
    #[must_use]
    pub fn damping(mut self, name: &str, zeta: f64) -> SceneSpec {
        self.damping.insert(name.to_string(), zeta);
        self
    }

    /// Whether field `name` may start nonzero.
    #[must_use]
    pub fn starts_nonzero(&self, name: &str) -> bool {
        self.initially_nonzero.iter().any(|f| f == name || f == "*")
    }

    /// Whether output `name` is wanted.
    #[must_use]
    pub fn wants_output(&self, name: &str) -> bool {
        self.outputs.is_empty() || self.outputs.iter().any(|o| o == name)
    }

    /// Whether no signal varies in time (every signal zero or constant):
    /// such a scene gives a linear time-invariant system. Never with free
    /// speeds (their values are states, see [`SceneSpec::free_speeds`]).
    #[must_use]
    pub fn is_constant_motion(&self) -> bool {
        self.free_speeds.is_empty()
            && std::iter::once(&self.default_signal)
                .chain(self.signals.values())
                .all(|c| matches!(c, SignalClass::Zero | SignalClass::Constant(_)))
    }

    /// One line describing the scene, for headers and audits: its name and
    /// [`SceneSpec::describe`].
    #[must_use]
    pub fn summary(&self) -> String {
        format!("{}: {}", self.name, self.describe())
    }

    /// [`SceneSpec::summary`] for a model with signals `signals`: see
    /// [`SceneSpec::describe_for`].
    #[must_use]
    pub fn summary_for(&self, signals: &[String]) -> String {
        format!("{}: {}", self.name, self.describe_for(signals))
    }

    /// The signal classes, wanted outputs and initial state, in words: the
    /// named signals that are not zero (sorted by name), the free speeds
    /// (`w3: free`), and the class of the others unless it is zero.
    #[must_use]
    pub fn describe(&self) -> String {
        let mut sig: Vec<String> = self
            .signals
            .iter()
            .filter(|(n, c)| **c != SignalClass::Zero && !self.is_free(n))
            .map(|(n, c)| format!("{n}: {c}"))
            .collect();
        sig.extend(self.free_speeds.iter().map(|n| format!("{n}: free")));
        if self.default_signal != SignalClass::Zero {
            sig.push(format!("other signals: {}", self.default_signal));
        }
        self.describe_with(sig)
    }

    /// [`SceneSpec::describe`] for a model with signals `signals`: every
    /// signal that is not zero, in the model's order (a free speed as
    /// `w3: free`).
    #[must_use]
    pub fn describe_for(&self, signals: &[String]) -> String {
        let sig = signals
            .iter()
            .filter_map(|n| {
                if self.is_free(n) {
                    return Some(format!("{n}: free"));
                }
                let c = self.class_of(n);
                (c != SignalClass::Zero).then(|| format!("{n}: {c}"))
            })
            .collect();
        self.describe_with(sig)
    }

    fn describe_with(&self, sig: Vec<String>) -> String {
        let sig = if sig.is_empty() {
            "all signals zero".to_string()
        } else {
            sig.join(", ")
        };
        let outs = if self.outputs.is_empty() {
            "all".to_string()
        } else {
            self.outputs.join(", ")
        };
        let init = if self.initially_nonzero.is_empty() {
            "at rest".to_string()
        } else {
            format!("initially nonzero: {}", self.initially_nonzero.join(", "))
        };
        format!("{sig}; outputs: {outs}; {init}")
    }
}

/// The five scenes of the seed paper's numerical examples (physics.md
/// section 5), all outputs wanted:
///
/// 1. `spin_up`: `w3` time-varying, at rest;
/// 2. `axial_rotation`: `w1 = 3` rad/s constant, `u2` initially nonzero;
/// 3. `axial_acceleration`: `dv1 = 25` m/s^2 constant (`v1 = 25 t`), `u2` initially nonzero;
/// 4. `lateral_translation`: `v2 = 10 (1 - cos t)` time-varying, at rest;
/// 5. `axial_translation`: `v1 = 10 (1 - cos t)` time-varying, `u2` initially nonzero.
#[must_use]
pub fn seed_scenes() -> Vec<SceneSpec> {
    vec![
        SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying),
        SceneSpec::at_rest("axial_rotation")
            .signal("w1", SignalClass::Constant(Some(3.0)))
            .initially_nonzero(&["u2"]),
        SceneSpec::at_rest("axial_acceleration")
            .signal("v1", SignalClass::ConstantRate(Some(25.0)))
            .initially_nonzero(&["u2"]),
        SceneSpec::at_rest("lateral_translation").signal("v2", SignalClass::TimeVarying),
        SceneSpec::at_rest("axial_translation")
            .signal("v1", SignalClass::TimeVarying)
            .initially_nonzero(&["u2"]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes() {
        assert!(SignalClass::Zero.is_zero(0));
        assert!(SignalClass::Constant(None).is_zero(1));
        assert!(!SignalClass::Constant(None).is_zero(0));
        assert!(!SignalClass::ConstantRate(None).is_zero(1));
        assert_eq!(
            SignalClass::ConstantRate(Some(2.0)).value_kind(1),
            ValueKind::Known(2.0)
        );
        assert_eq!(
            SignalClass::ConstantRate(Some(2.0)).value_kind(0),
            ValueKind::Varying
        );
        assert_eq!(
            SignalClass::Constant(None).value_kind(0),
            ValueKind::Parameter
        );
        assert!(SceneSpec::full().starts_nonzero("u3"));
        let names: Vec<String> = SIGNAL_NAMES.iter().map(|s| (*s).to_string()).collect();
        let s = SceneSpec::at_rest("x")
            .signal("w3", SignalClass::TimeVarying)
            .signal("v1", SignalClass::Constant(None));
        assert_eq!(s.class_of("w3"), SignalClass::TimeVarying);
        assert_eq!(s.class_of("w1"), SignalClass::Zero);
        assert_eq!(
            s.describe_for(&names),
            "w3: time-varying, v1: constant (run-time parameter); outputs: all; at rest"
        );
        assert_eq!(
            SceneSpec::full().describe(),
            "other signals: time-varying; outputs: all; initially nonzero: *"
        );
        assert!(s.unknown_signals(&names).is_empty());
        let s = s.signal("omega", SignalClass::Zero);
        assert_eq!(s.unknown_signals(&names), ["omega"]);
        assert!(!SceneSpec::full().is_constant_motion());
        assert!(
            SceneSpec::full()
                .other_signals(SignalClass::Constant(None))
                .is_constant_motion()
        );
        assert!(seed_scenes()[1].is_constant_motion());
        assert!(!seed_scenes()[2].is_constant_motion());
    }

    #[test]
    fn free_speeds_are_never_known_and_left_out_inputs_are_zero() {
        let names: Vec<String> = ["w1", "w2", "w3", "v1", "v2", "v3", "T", "F"]
            .iter()
            .map(|s| (*s).to_string())
            .collect();
        let s = SceneSpec::at_rest("hub")
            .signal("w3", SignalClass::Zero)
            .free_speed("w3")
            .input("T", SignalClass::Constant(Some(2.0)))
            .input("F", SignalClass::Zero);
        // Whatever the signal map says, a free speed's value is a state.
        assert_eq!(s.class_of("w3"), SignalClass::TimeVarying);
        assert!(s.is_free("w3") && !s.is_free("w1"));
        assert_eq!(s.inputs, ["T", "F"]);
        assert_eq!(s.zero_inputs(), ["F"]);
        assert_eq!(s.class_of("T"), SignalClass::Constant(Some(2.0)));
        assert!(!s.is_constant_motion());
        assert_eq!(
            s.describe_for(&names),
            "w3: free, T: constant 2.0; outputs: all; at rest"
        );
        assert_eq!(
            s.describe(),
            "T: constant 2.0, w3: free; outputs: all; at rest"
        );
        // Declaring twice keeps one entry.
        let s = s.free_speed("w3").input("T", SignalClass::Zero);
        assert_eq!(s.free_speeds, ["w3"]);
        assert_eq!(s.zero_inputs(), ["T", "F"]);
        // Nothing changes without them.
        assert!(SceneSpec::at_rest("x").inputs.is_empty());
        assert!(SceneSpec::full().free_speeds.is_empty());
    }
}
