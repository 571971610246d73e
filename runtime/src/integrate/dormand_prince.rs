//! What the two Dormand-Prince kernels ([`super::dopri5`], [`super::dop853`])
//! share: the step-size controller, the initial step, the stiffness test,
//! fault-checked right-hand-side evaluation, and the step-limit logic. All
//! follow Hairer's `dopri5.f` / `dop853.f` (Hairer, Norsett & Wanner, Solving
//! ODEs I, 2nd ed., Sec. II.4-II.6 and the published Fortran codes).
//!
//! **Why not `differential-equations` 0.7.0 any more.** These methods used to
//! wrap that crate. Its step-end values are right, but its dense output is
//! not, for both methods, in code we cannot reach (private fields):
//!
//! * DOP853: `Interpolation::interpolate` evaluates the 7th-order correction
//!   `c4 + s(c5 + s1(c6 + s c7))` with `s` and `s1 = 1 - s` swapped (its
//!   parity rule alternates the wrong way), i.e. it uses `P(1 - s)` for
//!   `P(s)`. Measured on `q'' + q = cos 2t` at rtol = atol = 1e-10: step ends
//!   3e-11, interpolated points 1e-6 (worse than cubic Hermite).
//! * DOPRI5: the tableau stores the dense-output row in `bi[0]` but the
//!   stepper reads `bi[4]` (all zero), so the 5th coefficient vanishes and
//!   the output is the cubic Hermite interpolant (3rd order, not Hairer's
//!   4th). Measured at 1e-10: step ends 2e-10, interpolated points 7e-8.
//!
//! Both are small, fixed, well-documented algorithms, so owning them (with
//! the reference codes' coefficients) is simpler than patching a vendored
//! copy. Stages live in fixed arrays of `OVector`s allocated once, so
//! stepping and interpolation do not allocate for fixed-size states. The
//! three extra DOP853 stages of the dense output are evaluated lazily, on the
//! first interpolation inside an accepted step, so a solve whose output
//! times are sparser than its steps does not pay for them.

use nalgebra::{DefaultAllocator, Dim, OVector, allocator::Allocator};

use super::{SolveError, SolverOptions};
use crate::system::FirstOrderSystem;

/// `out = f(t, y)`; a non-finite rate for a finite state is a fault of the
/// system (a too-large trial step that overflows the state is not: the
/// controller rejects it).
pub(super) fn rhs<S: FirstOrderSystem>(
    sys: &S,
    t: f64,
    y: &OVector<f64, S::Dim>,
    out: &mut OVector<f64, S::Dim>,
    steps: usize,
) -> Result<(), SolveError>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    sys.rhs_inplace(t, y, out);
    if out.iter().any(|v| !v.is_finite()) && y.iter().all(|v| v.is_finite()) {
        return Err(SolveError::NonFinite { time: t, steps });
    }
    Ok(())
}

/// Error weight `atol + rtol max(|a|, |b|)`.
#[inline]
pub(super) fn weight(rtol: f64, atol: f64, a: f64, b: f64) -> f64 {
    atol + rtol * a.abs().max(b.abs())
}

/// Squared Euclidean distance of two vectors.
pub(super) fn dist2<D: Dim>(a: &OVector<f64, D>, b: &OVector<f64, D>) -> f64
where
    DefaultAllocator: Allocator<D>,
{
    a.iter().zip(b.iter()).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Hairer's `hinit`: a first step from the sizes of `y0`, `f0` and a finite
/// difference estimate of the second derivative. One evaluation of `f`
/// (into `f1`, with `y1` as scratch).
#[allow(clippy::too_many_arguments)]
pub(super) fn initial_step<S: FirstOrderSystem>(
    sys: &S,
    t0: f64,
    y0: &OVector<f64, S::Dim>,
    f0: &OVector<f64, S::Dim>,
    order: i32,
    rtol: f64,
    atol: f64,
    h_max: f64,
    y1: &mut OVector<f64, S::Dim>,
    f1: &mut OVector<f64, S::Dim>,
) -> Result<f64, SolveError>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    let (mut dnf, mut dny) = (0.0, 0.0);
    for i in 0..y0.len() {
        let sk = atol + rtol * y0[i].abs();
        dnf += (f0[i] / sk).powi(2);
        dny += (y0[i] / sk).powi(2);
    }
    let mut h = if dnf <= 1e-10 || dny <= 1e-10 {
        1e-6
    } else {
        (dny / dnf).sqrt() * 0.01
    };
    h = h.min(h_max);
    for i in 0..y0.len() {
        y1[i] = y0[i] + h * f0[i];
    }
    rhs(sys, t0 + h, y1, f1, 0)?;
    let mut der2: f64 = 0.0;
    for i in 0..y0.len() {
        let sk = atol + rtol * y0[i].abs();
        der2 += ((f1[i] - f0[i]) / sk).powi(2);
    }
    let der2 = der2.sqrt() / h;
    let der12 = der2.abs().max(dnf.sqrt());
    let h1 = if der12 <= 1e-15 {
        (h * 1e-3).max(1e-6)
    } else {
        (0.01 / der12).powf(1.0 / f64::from(order))
    };
    Ok((100.0 * h).min(h1).min(h_max))
}

/// Hairer's step-size controller (with the Lund stabilization `beta`, which
/// DOPRI5 uses and DOP853 sets to zero).
pub(super) struct Controller {
    expo1: f64,
    beta: f64,
    /// Largest growth factor is `1 / facc2`, largest shrink `1 / facc1`.
    facc1: f64,
    facc2: f64,
    facold: f64,
    rejected: bool,
    h_max: f64,
}

const SAFE: f64 = 0.9;

impl Controller {
    /// `order` is the exponent's denominator (5 for DOPRI5, 8 for DOP853);
    /// the step may shrink by `1/fac1` and grow by `fac2` at most.
    pub(super) fn new(order: f64, beta: f64, fac1: f64, fac2: f64, h_max: f64) -> Self {
        Controller {
            expo1: 1.0 / order - beta * 0.75,
            beta,
            facc1: 1.0 / fac1,
            facc2: 1.0 / fac2,
            facold: 1e-4,
            rejected: false,
            h_max,
        }
    }

    /// After a trial step `h` with scaled error `err`: whether it is
    /// accepted, and the next step. A NaN error rejects with the largest
    /// shrink (`f64::min` ignores the NaN).
    pub(super) fn next(&mut self, h: f64, err: f64) -> (bool, f64) {
        let fac11 = err.powf(self.expo1);
        if err <= 1.0 {
            let fac = fac11 / self.facold.powf(self.beta);
            let fac = (fac / SAFE).min(self.facc1).max(self.facc2);
            self.facold = err.max(1e-4);
            let mut h_new = (h / fac).min(self.h_max);
            if self.rejected {
                h_new = h_new.min(h);
            }
            self.rejected = false;
            (true, h_new)
        } else {
            self.rejected = true;
            (false, h / (fac11 / SAFE).min(self.facc1))
        }
    }
}

/// Hairer's stiffness test, made less eager: every `NSTIFF` accepted steps,
/// estimate `h |lambda|` from two stages at `c = 1`; 15 such estimates above
/// the stability boundary without 6 below in between mean the problem is
/// stiff. Hairer also tests on every step once one test was positive, which
/// flags (and, here, aborts) moderately stiff runs of a few hundred steps
/// that would finish fine; testing only every `NSTIFF` steps reports
/// stiffness after 1500 steps at the earliest, as this runtime always has.
pub(super) struct Stiffness {
    boundary: f64,
    iasti: u32,
    nonsti: u32,
}

/// Accepted steps between stiffness tests.
const NSTIFF: usize = 100;

impl Stiffness {
    pub(super) fn new(boundary: f64) -> Self {
        Stiffness {
            boundary,
            iasti: 0,
            nonsti: 0,
        }
    }

    /// Whether to test after the `accepted`-th step.
    pub(super) fn due(&self, accepted: usize) -> bool {
        accepted.is_multiple_of(NSTIFF)
    }

    /// Record a test with `|f_a - f_b|^2 = stnum`, `|y_a - y_b|^2 = stden`;
    /// `true` once the problem is judged stiff.
    pub(super) fn test(&mut self, h: f64, stnum: f64, stden: f64) -> bool {
        if stden > 0.0 {
            let hlamb = h * (stnum / stden).sqrt();
            if hlamb > self.boundary {
                self.nonsti = 0;
                self.iasti += 1;
                return self.iasti == 15;
            }
        }
        self.nonsti += 1;
        if self.nonsti == 6 {
            self.iasti = 0;
        }
        false
    }
}

/// The trial step from the controller's `h` at time `t`, not past
/// `t_limit`, and the time it would end at (`t_limit` exactly when it lands
/// there). As in Hairer's codes, a step within 1% of the limit is stretched
/// to land on it, so no sliver of a step is left. Errors when `h` has
/// underflowed relative to `t`.
pub(super) fn trial_step(
    t: f64,
    h: f64,
    t_limit: f64,
    steps: usize,
) -> Result<(f64, f64), SolveError> {
    if !h.is_finite() {
        return Err(SolveError::NonFinite { time: t, steps });
    }
    if h <= 0.0 || 0.1 * h <= f64::EPSILON * t.abs() {
        return Err(SolveError::StepUnderflow { time: t, step: h });
    }
    if t + 1.01 * h >= t_limit {
        Ok((t_limit - t, t_limit))
    } else {
        Ok((h, t + h))
    }
}

/// The first step size: the user's `h0` (capped at `h_max`), or Hairer's
/// estimate, which costs one evaluation of `f` (into `f1`, with `y1` as
/// scratch). Returns the step and the number of evaluations to charge to
/// the first step's statistics.
#[allow(clippy::too_many_arguments)]
pub(super) fn first_step<S: FirstOrderSystem>(
    sys: &S,
    t0: f64,
    y0: &OVector<f64, S::Dim>,
    f0: &OVector<f64, S::Dim>,
    order: i32,
    options: &SolverOptions,
    h_max: f64,
    y1: &mut OVector<f64, S::Dim>,
    f1: &mut OVector<f64, S::Dim>,
) -> Result<(f64, usize), SolveError>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    match options.h0 {
        Some(h0) => Ok((h0.min(h_max), 0)),
        None => {
            let h = initial_step(
                sys,
                t0,
                y0,
                f0,
                order,
                options.rtol,
                options.atol,
                h_max,
                y1,
                f1,
            )?;
            Ok((h, 1))
        }
    }
}

/// `h_max` for a solve to `t_end`: the user's, or the whole interval (as in
/// Hairer's codes).
pub(super) fn h_max(option: Option<f64>, t0: f64, t_end: f64) -> f64 {
    option.unwrap_or(if t_end > t0 {
        t_end - t0
    } else {
        f64::INFINITY
    })
}
