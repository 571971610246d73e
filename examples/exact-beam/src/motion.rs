//! The prescribed planar motions of frame A, as kanegen's scenes define
//! them (`runtime/src/profile.rs`: `spin-up` and `one-minus-cos`).
//!
//! The equations are written in A (see [`crate::model`]), so only the
//! angular velocity `w3`, its rate and the base point's acceleration in A
//! components enter; the angle `theta` itself never does.

use std::f64::consts::PI;

use crate::Error;

/// What the equations need from the motion at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BaseState {
    /// `w3`, rad/s.
    pub w3: f64,
    /// `dw3/dt`, rad/s^2.
    pub dw3: f64,
    /// The inertial acceleration of O in A components:
    /// `(dv1 - w3 v2, dv2 + w3 v1)`, with `v` the velocity of O in A
    /// components (kanegen's `v1`, `v2`).
    pub acc: [f64; 2],
}

/// A prescribed planar motion of the clamp frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// A fixed base.
    Rest,
    /// kanegen's `w3 = { kind = "spin-up", final, ramp_time }`:
    /// `w3 = Ws [t/Ts - sin(2 pi t/Ts)/(2 pi)]` for `0 <= t <= Ts`, `Ws`
    /// after; O fixed.
    SpinUp {
        /// `Ws`, rad/s.
        final_rate: f64,
        /// `Ts`, s.
        ramp_time: f64,
    },
    /// kanegen's `v2 = { kind = "one-minus-cos", amplitude, frequency }`:
    /// `v2 = A (1 - cos(f t))` along a2, A not rotating.
    Lateral {
        /// `A`, m/s.
        amplitude: f64,
        /// `f`, rad/s.
        frequency: f64,
    },
}

impl Motion {
    /// Refuse non-finite values and a non-positive ramp time.
    ///
    /// # Errors
    /// [`Error::Input`] naming the parameter.
    pub fn check(&self) -> Result<(), Error> {
        let bad = |name: &str, v: f64| {
            Err(Error::Input(format!(
                "motion parameter `{name}` = {v} is invalid"
            )))
        };
        match *self {
            Motion::Rest => Ok(()),
            Motion::SpinUp {
                final_rate,
                ramp_time,
            } => {
                if !final_rate.is_finite() {
                    bad("final_rate", final_rate)
                } else if !(ramp_time.is_finite() && ramp_time > 0.0) {
                    bad("ramp_time (must be positive)", ramp_time)
                } else {
                    Ok(())
                }
            }
            Motion::Lateral {
                amplitude,
                frequency,
            } => {
                if !amplitude.is_finite() {
                    bad("amplitude", amplitude)
                } else if !frequency.is_finite() {
                    bad("frequency", frequency)
                } else {
                    Ok(())
                }
            }
        }
    }

    /// The motion at time `t >= 0`.
    #[must_use]
    pub fn at(&self, t: f64) -> BaseState {
        match *self {
            Motion::Rest => BaseState::default(),
            Motion::SpinUp {
                final_rate,
                ramp_time,
            } => {
                if t >= ramp_time {
                    BaseState {
                        w3: final_rate,
                        ..BaseState::default()
                    }
                } else {
                    let s = t / ramp_time;
                    BaseState {
                        w3: final_rate * (s - (2.0 * PI * s).sin() / (2.0 * PI)),
                        dw3: final_rate / ramp_time * (1.0 - (2.0 * PI * s).cos()),
                        acc: [0.0, 0.0],
                    }
                }
            }
            Motion::Lateral {
                amplitude,
                frequency,
            } => BaseState {
                acc: [0.0, amplitude * frequency * (frequency * t).sin()],
                ..BaseState::default()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `dw3` is the derivative of `w3`: central differences (step 1e-5,
    /// error ~1e-10) agree to 1e-7 inside the ramp; w3 is continuous at Ts.
    #[test]
    fn spin_up_rate_is_the_derivative() {
        let m = Motion::SpinUp {
            final_rate: 6.0,
            ramp_time: 15.0,
        };
        for t in [0.5, 3.0, 7.5, 11.0, 14.9] {
            let h = 1e-5;
            let fd = (m.at(t + h).w3 - m.at(t - h).w3) / (2.0 * h);
            assert!((fd - m.at(t).dw3).abs() < 1e-7, "t = {t}");
        }
        assert!((m.at(15.0 - 1e-9).w3 - 6.0).abs() < 1e-8);
        assert_eq!(m.at(20.0).w3, 6.0);
    }
}
