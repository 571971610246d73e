//! The prescribed motion as the equations see it: the values and first time
//! derivatives of a system's motion signals at one instant.
//!
//! A system has as many signals as its description declares, named in
//! [`crate::ir::DerivedSystem::signals`] (the shipped models have six,
//! `w1 w2 w3 v1 v2 v3`, the frame's angular velocity and base velocity).
//! A [`MotionSource`] writes them into a caller-provided slice in that
//! order; [`crate::profile::Motion`] is the by-name description that binds to
//! a system's order ([`crate::profile::Motion::bind`]).

use std::fmt;

/// Anything that can say what the prescribed motion is at time `t`.
///
/// Generated kernels and [`crate::generic::GenericSystem`] are generic over
/// this trait, so a user's own motion (a closure, a controller's set point)
/// is called without dynamic dispatch. Closures and functions
/// `Fn(f64, &mut [[f64; 2]])` implement it.
pub trait MotionSource {
    /// Write `values[k] = [signal_k(t), d signal_k / dt (t)]` for the
    /// system's signals `k`, in the order of
    /// [`crate::ir::DerivedSystem::signals`] (a generated kernel's
    /// `SIGNALS`). `values.len()` is the system's signal count.
    ///
    /// Callers pass the slice zeroed, so a source may leave the signals it
    /// does not drive untouched. Implementations should not allocate: this
    /// is called on every right-hand-side evaluation.
    fn fill(&self, t: f64, values: &mut [[f64; 2]]);
}

impl<F> MotionSource for F
where
    F: Fn(f64, &mut [[f64; 2]]),
{
    fn fill(&self, t: f64, values: &mut [[f64; 2]]) {
        self(t, values);
    }
}

/// A signal name that is not one of a system's motion signals.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownSignal {
    /// The name asked for.
    pub signal: String,
    /// The system's signals, in order.
    pub signals: Vec<String>,
}

impl fmt::Display for UnknownSignal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown motion signal `{}` (the model's signals: ",
            self.signal
        )?;
        if self.signals.is_empty() {
            write!(f, "none)")
        } else {
            write!(f, "{})", self.signals.join(", "))
        }
    }
}

impl std::error::Error for UnknownSignal {}

/// Position of the signal `name` in `signals` (a system's
/// [`crate::ir::DerivedSystem::signals`]).
///
/// # Errors
/// [`UnknownSignal`] if `signals` does not contain `name`.
pub fn signal_index(signals: &[String], name: &str) -> Result<usize, UnknownSignal> {
    signals
        .iter()
        .position(|s| s == name)
        .ok_or_else(|| UnknownSignal {
            signal: name.to_string(),
            signals: signals.to_vec(),
        })
}
