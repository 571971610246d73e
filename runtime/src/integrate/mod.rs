//! Time integrators for any [`FirstOrderSystem`], fixed-size (`Const<N>`) or
//! dynamic (`Dyn`).
//!
//! | [`Method`] | kind | where it comes from |
//! |---|---|---|
//! | [`Method::Rk4`] | classical RK4, fixed step (the seed paper's method) | here |
//! | [`Method::Dopri5`] | Dormand-Prince 5(4), adaptive, 4th-order dense output | here (after Hairer's `dopri5.f`) |
//! | [`Method::Dop853`] | Dormand-Prince 8(5,3), adaptive, 7th-order dense output | here (after Hairer's `dop853.f`) |
//! | [`Method::Sdirk4`] | L-stable, stiffly accurate SDIRK of order 4 (Hairer-Wanner), adaptive | here |
//! | [`Method::Radau5`] | Radau IIA of order 5, L-stable, stage order 3, adaptive | here (after Hairer's `radau5.f`) |
//! | [`Method::Exact`] | matrix-exponential propagator, time-invariant systems only | here (nalgebra `exp`) |
//! | [`Method::Auto`] | Exact if time-invariant; else DOP853, switching to the stiff method when Hairer's stiffness test fires | here (the idea of DifferentialEquations.jl's `AutoTsit5(Rosenbrock23())`) |
//! | [`Method::Magnus4`] | commutator-free Magnus method of order 4 for `y' = A(t) y + b(t)`, adaptive (step doubling), exact exponentials: stiff modes cost no steps while only the forcing varies, and exact for time-invariant systems; time-varying coupling of stiff modes still costs steps | here (after Blanes-Moan / Alvermann-Fehske CF4; `magnus.rs` says why and measures) |
//!
//! **Why everything is here.** `differential-equations` 0.7.0 was evaluated
//! and, for a while, used for the explicit Dormand-Prince methods. Its step
//! ends are right but its dense output is not (DOP853's 7th-order term is
//! evaluated at `1 - s` instead of `s`; DOPRI5's 4th-order coefficient row is
//! never read, leaving cubic Hermite), in private code, and output times are
//! served by dense output. So both methods are implemented here, following
//! Hairer's reference codes (`dormand_prince.rs` says more). Its implicit
//! methods were never used: their Jacobian is the crate's own heap-backed
//! row-major `Matrix` (a copy per evaluation), and their Newton iteration
//! cannot exploit what our systems guarantee, that `f` is affine in `y` with
//! the exact Jacobian at hand. [`Method::Sdirk4`] does: each stage is one
//! linear solve, `k_i = (I - h gamma J(t_i))^-1 f(t_i, E_i)`, exact for
//! `y' = A(t) y + b(t)`, with the LU factors reused across stages and steps
//! when the system is time-invariant. RK4 is a few lines, and owning it lets
//! it check its stability limit. No stepping or interpolation code allocates
//! for fixed-size states (see `tests/no_alloc.rs`): stages are fixed arrays
//! of vectors allocated at setup. LU factorization is hand-written on
//! nalgebra storage so that no extra trait bounds leak into this API.
//!
//! Integration runs forward in time (`t_end >= t0`).

mod dop853;
mod dopri5;
mod dormand_prince;
mod exact;
mod magnus;
mod radau5;
mod rk4;
mod sdirk4;

use nalgebra::{DefaultAllocator, Dim, OVector, allocator::Allocator};

use crate::system::FirstOrderSystem;

/// [`Method::Auto`] starts with [`Method::Radau5`] when the Jacobian's
/// spectral radius bound times the time span exceeds this: DOP853's
/// stability region (|h lambda| <= ~6) would then need more than ~8,000
/// steps for stability alone, well above what Radau IIA takes on these
/// problems (hundreds to a few thousand steps set by the bending dynamics,
/// `tests/stiff_steps.rs`).
pub const AUTO_STIFF_AT_START: f64 = 5e4;

/// The integration method.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Method {
    /// Classical 4th-order Runge-Kutta with a fixed `step` (the last step is
    /// shortened to land on the end time). Output between steps is by cubic
    /// Hermite interpolation (4th-order accurate, like the method).
    Rk4 {
        /// The step size.
        step: f64,
    },
    /// Adaptive Dormand-Prince 5(4) with dense output.
    Dopri5,
    /// Adaptive Dormand-Prince 8(5,3) (DOP853) with dense output.
    Dop853,
    /// Adaptive, L-stable, stiffly accurate 5-stage SDIRK of order 4 with an
    /// embedded order-3 estimate (Hairer & Wanner, Solving ODEs II, Table
    /// IV.6.5, gamma = 1/4), exploiting linearity in `y`. For stiff systems
    /// (axial modes). Dense output by cubic Hermite interpolation.
    Sdirk4,
    /// Adaptive Radau IIA of order 5 (3 stages, stage order 3, L-stable),
    /// after Hairer's `radau5.f`, exploiting linearity in `y`, with the
    /// collocation polynomial as dense output. For stiff systems whose stiff
    /// components are driven (axial modes under centrifugal load): its step
    /// counts do not grow with the axial mode count, SDIRK4's do.
    Radau5,
    /// The exact propagator `y(t+h) = e^{hA} y(t) + int_0^h e^{sA} b ds`,
    /// through the matrix exponential of the augmented matrix
    /// `[[A, b], [0, 0]]`. Only for systems with
    /// [`FirstOrderSystem::is_time_invariant`]. With [`solve`] it steps from
    /// output time to output time; the propagator is recomputed only when the
    /// interval changes.
    Exact,
    /// The default: never fails where a stiff method would succeed.
    /// [`Method::Exact`] for a time-invariant system (with [`SolverOptions::h0`]
    /// as its step, as for `Exact`); otherwise [`Method::Dop853`] (fastest on
    /// the non-stiff bending dynamics), and when Hairer's stiffness test
    /// fires, [`Method::Radau5`] from the last accepted step on (or from the
    /// start, when the spectral radius bound says the run is stiff
    /// throughout, see [`AUTO_STIFF_AT_START`]): every step
    /// already taken is kept. [`Stepper::segments`] says which methods ran
    /// and from when.
    Auto,
    /// Adaptive 4th-order commutator-free Magnus method (CF4, two Gauss
    /// points: `exp(h (a2 Ã1 + a1 Ã2)) exp(h (a1 Ã1 + a2 Ã2))`) on `y`
    /// augmented with a cubic forcing polynomial, so the forcing `b(t)` is
    /// exact too. Every factor is an exact matrix exponential (Padé 13
    /// scaling and squaring), so the step is set by how fast `A(t)` and
    /// `b(t)` change, not by the fastest frequency: a time-invariant system
    /// is propagated exactly at any step, and stiff modes driven only by the
    /// forcing cost nothing (seed scene 3, axial acceleration with 5 axial
    /// modes: 12 steps against SDIRK4's 2 million). Stiff modes coupled to
    /// slow ones through a time-varying `A(t)` (Coriolis terms in a spin-up)
    /// still cost steps, fewer than with SDIRK4 but at a higher price per
    /// step (6 exponentials). Error control by step doubling (exponentials
    /// counted in [`Stats::factorizations`]); dense output by a CF4 sub-step
    /// from the step start or midpoint, 4th-order. Only for affine systems
    /// ([`FirstOrderSystem::is_affine`]); others are refused with
    /// [`SolveError::InvalidInput`]. On non-stiff problems an explicit
    /// method (DOP853) is usually much cheaper.
    Magnus4,
}

/// Solver settings. Construct with [`Default`] and set fields.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct SolverOptions {
    /// The method.
    pub method: Method,
    /// Relative tolerance (adaptive methods).
    pub rtol: f64,
    /// Absolute tolerance (adaptive methods).
    pub atol: f64,
    /// Most steps (accepted plus rejected) before [`SolveError::MaxSteps`].
    pub max_steps: usize,
    /// Initial step for adaptive methods; `None` picks one. For
    /// [`Method::Exact`] in the step-by-step API, the step size (default:
    /// the whole interval).
    pub h0: Option<f64>,
    /// Largest step for adaptive methods; `None` for no limit.
    pub h_max: Option<f64>,
    /// [`Method::Auto`] starts implicit when the spectral radius bound
    /// times the span exceeds this (default [`AUTO_STIFF_AT_START`];
    /// `f64::INFINITY` always starts explicit and relies on the stiffness
    /// test).
    pub auto_stiff_at_start: f64,
}

impl Default for SolverOptions {
    /// DOP853 with `rtol = 1e-8`, `atol = 1e-10`, `max_steps = 1_000_000`.
    fn default() -> Self {
        SolverOptions {
            method: Method::Dop853,
            rtol: 1e-8,
            atol: 1e-10,
            max_steps: 1_000_000,
            h0: None,
            h_max: None,
            auto_stiff_at_start: AUTO_STIFF_AT_START,
        }
    }
}

impl SolverOptions {
    /// Default options with `method`.
    pub fn with_method(method: Method) -> Self {
        SolverOptions {
            method,
            ..Self::default()
        }
    }
}

/// Work counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Steps attempted (accepted plus rejected).
    pub steps: usize,
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Evaluations of [`FirstOrderSystem::rhs_inplace`].
    pub rhs_evals: usize,
    /// Evaluations of [`FirstOrderSystem::jacobian_inplace`].
    pub jacobian_evals: usize,
    /// LU factorizations (SDIRK) or matrix exponentials (Exact, Magnus4).
    pub factorizations: usize,
}

/// Why a solve stopped early. Every variant names the time reached and says
/// what to try.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// A NaN or infinity appeared in the state or the right-hand side.
    #[error(
        "non-finite value (NaN or inf) at t = {time} after {steps} steps; remedy: check the system's parameters and motion at that time (a profile outside its table, a division by zero), or, for an explicit method, reduce the step / use Method::Radau5"
    )]
    NonFinite {
        /// Time at which the non-finite value appeared.
        time: f64,
        /// Steps taken so far.
        steps: usize,
    },
    /// The step size fell below what double precision can resolve.
    #[error(
        "step size underflow at t = {time} (h = {step:e}); remedy: the solution or the motion may be discontinuous or singular there; loosen rtol/atol, or use Method::Radau5 if the system is stiff"
    )]
    StepUnderflow {
        /// Time reached.
        time: f64,
        /// The step size that was too small.
        step: f64,
    },
    /// An RK4 step above the explicit stability limit `2.785 / rho`, with
    /// `rho` from [`FirstOrderSystem::spectral_radius_bound`].
    #[error(
        "rk4 step {step:e} exceeds the explicit stability limit {limit:e} at t = {time} (2.785 / spectral radius bound); remedy: use a step below the limit, or Method::Radau5 / Method::Exact for stiff systems"
    )]
    ExplicitStabilityLimit {
        /// Time reached.
        time: f64,
        /// The step requested.
        step: f64,
        /// The largest stable step there.
        limit: f64,
    },
    /// The step budget ran out.
    #[error(
        "maximum number of steps ({steps}) reached at t = {time}; remedy: raise SolverOptions::max_steps, loosen tolerances, or use Method::Radau5 if the system is stiff"
    )]
    MaxSteps {
        /// Time reached.
        time: f64,
        /// Steps taken.
        steps: usize,
    },
    /// The explicit method detected stiffness and gave up.
    #[error(
        "the problem is stiff at t = {time} (detected after {steps} steps); remedy: use Method::Radau5 (or Method::Auto, which switches to it), or Method::Exact for a time-invariant system"
    )]
    StiffnessDetected {
        /// Time reached.
        time: f64,
        /// Steps taken.
        steps: usize,
    },
    /// The implicit stage matrix `I - h gamma J` is singular.
    #[error(
        "singular stage matrix at t = {time} (h = {step:e}); remedy: check the Jacobian for NaN or a degenerate mass matrix"
    )]
    SingularMatrix {
        /// Time reached.
        time: f64,
        /// The step size.
        step: f64,
    },
    /// Bad arguments or options; nothing was integrated.
    #[error("invalid input: {reason}")]
    InvalidInput {
        /// What is wrong, and how to fix it.
        reason: String,
    },
    /// An error from the backing solver crate that has no variant here.
    #[error("solver error at t = {time}: {message}")]
    Backend {
        /// Time reached.
        time: f64,
        /// The backend's message.
        message: String,
    },
}

fn invalid(reason: impl Into<String>) -> SolveError {
    SolveError::InvalidInput {
        reason: reason.into(),
    }
}

/// A solution at the requested output times.
pub struct Solution<S: FirstOrderSystem>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    /// Output times (those reached, in order).
    pub times: Vec<f64>,
    /// The states at [`Solution::times`].
    pub states: Vec<OVector<f64, S::Dim>>,
    /// Work counters.
    pub stats: Stats,
}

impl<S: FirstOrderSystem> Solution<S>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn with_capacity(n: usize) -> Self {
        Solution {
            times: Vec::with_capacity(n),
            states: Vec::with_capacity(n),
            stats: Stats::default(),
        }
    }

    /// Write the solution as CSV: a `t` column, then one column per state
    /// component named by `names` (which must have the state's length).
    pub fn write_csv<W: std::io::Write>(&self, out: W, names: &[&str]) -> std::io::Result<()> {
        let mut header = Vec::with_capacity(names.len() + 1);
        header.push("t");
        header.extend_from_slice(names);
        let mut writer = crate::csv::CsvWriter::new(out, &header)?;
        let mut row = Vec::with_capacity(names.len() + 1);
        for (t, y) in self.times.iter().zip(&self.states) {
            row.clear();
            row.push(*t);
            row.extend(y.iter().copied());
            writer.row(&row)?;
        }
        writer.finish().map(|_| ())
    }
}

/// A failed solve: the error, and everything computed before it.
pub struct SolveFailure<S: FirstOrderSystem>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    /// What went wrong.
    pub error: SolveError,
    /// The outputs computed up to the fault, with the work counters.
    pub partial: Solution<S>,
}

// Hand-written impls: derives would demand `S: Debug + Clone + PartialEq` of
// the system, which the solution does not contain.
macro_rules! solution_impls {
    ($ty:ident { $($field:ident),* }) => {
        impl<S: FirstOrderSystem> Clone for $ty<S>
        where
            DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
        {
            fn clone(&self) -> Self {
                $ty { $($field: self.$field.clone()),* }
            }
        }
        impl<S: FirstOrderSystem> PartialEq for $ty<S>
        where
            DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
        {
            fn eq(&self, other: &Self) -> bool {
                true $(&& self.$field == other.$field)*
            }
        }
        impl<S: FirstOrderSystem> std::fmt::Debug for $ty<S>
        where
            DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
        {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct(stringify!($ty))
                    $(.field(stringify!($field), &self.$field))*
                    .finish()
            }
        }
    };
}

solution_impls!(Solution {
    times,
    states,
    stats
});
solution_impls!(SolveFailure { error, partial });

impl<S: FirstOrderSystem> std::fmt::Display for SolveFailure<S>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({} output times computed before the failure)",
            self.error,
            self.partial.times.len()
        )
    }
}

impl<S: FirstOrderSystem> std::error::Error for SolveFailure<S>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.error)
    }
}

/// The outcome of one [`Stepper::step`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepStatus {
    /// The step was accepted: [`Stepper::t`] advanced.
    Accepted,
    /// The step was rejected (error too large) and will be retried smaller.
    Rejected,
    /// The end time had been reached; nothing was done.
    Finished,
}

/// The method-specific part of a stepper.
pub(crate) trait Kernel<S: FirstOrderSystem>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    /// Attempt one step, not past `t_limit`. `Ok(true)` if accepted.
    fn step(&mut self, sys: &S, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError>;
    /// Current time.
    fn t(&self) -> f64;
    /// Start of the last accepted step.
    fn t_prev(&self) -> f64;
    /// Current state.
    fn y(&self) -> &OVector<f64, S::Dim>;
    /// State at `t` in `[t_prev, t]`.
    fn interpolate(
        &mut self,
        sys: &S,
        t: f64,
        out: &mut OVector<f64, S::Dim>,
        stats: &mut Stats,
    ) -> Result<(), SolveError>;
}

/// Step-by-step integration of a system from `t0` to `t_end`.
pub struct Stepper<'a, S: FirstOrderSystem>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    system: &'a S,
    kernel: Box<dyn Kernel<S> + 'a>,
    t_end: f64,
    options: SolverOptions,
    stats: Stats,
    /// `(start time, method)` of each method that ran, in order.
    segments: Vec<(f64, Method)>,
}

impl<S: FirstOrderSystem> std::fmt::Debug for Stepper<'_, S>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stepper")
            .field("t", &self.kernel.t())
            .field("t_end", &self.t_end)
            .field("options", &self.options)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<'a, S: FirstOrderSystem> Stepper<'a, S>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    /// Set up integration of `system` from `(t0, y0)` to `t_end`. Checks the
    /// arguments and options; allocates the method's workspace (the only
    /// allocation for fixed-size systems).
    pub fn new(
        system: &'a S,
        t0: f64,
        y0: &OVector<f64, S::Dim>,
        t_end: f64,
        options: SolverOptions,
    ) -> Result<Self, SolveError> {
        if !t0.is_finite() || !t_end.is_finite() {
            return Err(invalid(format!(
                "t0 = {t0} and t_end = {t_end} must be finite"
            )));
        }
        if t_end < t0 {
            return Err(invalid(format!(
                "t_end = {t_end} is before t0 = {t0}; integration runs forward only"
            )));
        }
        if y0.len() != system.dim().value() {
            return Err(invalid(format!(
                "y0 has {} components but the system has {}",
                y0.len(),
                system.dim().value()
            )));
        }
        if let Some(i) = y0.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!("y0[{i}] is not finite")));
        }
        let adaptive = matches!(
            options.method,
            Method::Dopri5
                | Method::Dop853
                | Method::Sdirk4
                | Method::Radau5
                | Method::Magnus4
                | Method::Auto
        );
        if adaptive {
            let rtol_ok = options.rtol > 0.0 && options.rtol.is_finite();
            let atol_ok = options.atol >= 0.0 && options.atol.is_finite();
            if !(rtol_ok && atol_ok) {
                return Err(invalid(format!(
                    "tolerances must be finite with rtol > 0 and atol >= 0, got rtol = {}, atol = {}",
                    options.rtol, options.atol
                )));
            }
            if let Some(h0) = options.h0
                && !(h0 > 0.0 && h0.is_finite())
            {
                return Err(invalid(format!("h0 = {h0} must be positive and finite")));
            }
            if let Some(h) = options.h_max
                && (h.is_nan() || h <= 0.0)
            {
                return Err(invalid(format!("h_max = {h} must be positive")));
            }
        }
        // Auto: exact for time-invariant systems; implicit from the start
        // when stability alone would cost an explicit method more steps
        // than the stiff one needs (a stiffness the test would find only
        // after thousands of tiny steps); else explicit first.
        let first = match options.method {
            // The propagator needs an affine system; a nonlinear one goes
            // by its spectral radius (at y = 0) like a time-varying one.
            Method::Auto if system.is_time_invariant() && system.is_affine() => Method::Exact,
            Method::Auto => match system.spectral_radius_bound(t0) {
                Some(rho) if rho * (t_end - t0) > options.auto_stiff_at_start => Method::Radau5,
                _ => Method::Dop853,
            },
            m => m,
        };
        let kernel: Box<dyn Kernel<S> + 'a> = match first {
            Method::Auto => unreachable!("resolved above"),
            Method::Rk4 { step } => {
                if !(step > 0.0 && step.is_finite()) {
                    return Err(invalid(format!(
                        "rk4 step = {step} must be positive and finite"
                    )));
                }
                Box::new(rk4::Rk4::new(system, t0, y0, step))
            }
            Method::Dopri5 => Box::new(dopri5::Dopri5::new(system, t0, y0, t_end, &options)?),
            Method::Dop853 => Box::new(dop853::Dop853::new(system, t0, y0, t_end, &options)?),
            Method::Sdirk4 => Box::new(sdirk4::Sdirk4::new(system, t0, y0, t_end, &options)),
            Method::Radau5 => Box::new(radau5::Radau5::new(system, t0, y0, t_end, &options)),
            Method::Magnus4 => {
                if !system.is_affine() {
                    return Err(invalid(
                        "Method::Magnus4 integrates only affine systems y' = A(t) y + b(t) (an exponential method needs the exact linear form), and this system reports is_affine() == false; use Method::Dop853 or Method::Dopri5",
                    ));
                }
                Box::new(magnus::Magnus4::new(system, t0, y0, t_end, &options))
            }
            Method::Exact => {
                if !system.is_time_invariant() {
                    return Err(invalid(
                        "Method::Exact needs a time-invariant system (constant motion); use Method::Radau5 (or Method::Auto)",
                    ));
                }
                if !system.is_affine() {
                    return Err(invalid(
                        "Method::Exact propagates only affine systems y' = A y + b (the matrix exponential needs the exact linear form), and this system reports is_affine() == false (a model of order > 1 or with free speeds); use Method::Radau5 (or Method::Auto)",
                    ));
                }
                if let Some(h0) = options.h0
                    && !(h0 > 0.0 && h0.is_finite())
                {
                    return Err(invalid(format!("h0 = {h0} must be positive and finite")));
                }
                Box::new(exact::Exact::new(system, t0, y0, options.h0))
            }
        };
        let mut stats = Stats::default();
        // The kernels evaluate f(t0, y0) once at setup (RK4, SDIRK4, and the
        // Dormand-Prince init; Exact evaluates f(t0, 0)).
        stats.rhs_evals += 1;
        Ok(Stepper {
            system,
            kernel,
            t_end,
            options,
            stats,
            segments: vec![(t0, first)],
        })
    }

    /// The methods that ran, each with the time it started at: one entry,
    /// unless [`Method::Auto`] switched to the stiff method.
    pub fn segments(&self) -> &[(f64, Method)] {
        &self.segments
    }

    /// The method running now.
    pub fn method(&self) -> Method {
        self.segments.last().map_or(self.options.method, |s| s.1)
    }

    /// Whether the method running now steps between given times (Exact).
    fn steps_to_outputs(&self) -> bool {
        matches!(self.method(), Method::Exact)
    }

    /// Attempt one step toward the end time.
    pub fn step(&mut self) -> Result<StepStatus, SolveError> {
        let limit = self.t_end;
        self.step_limited(limit)
    }

    fn step_limited(&mut self, limit: f64) -> Result<StepStatus, SolveError> {
        if self.kernel.t() >= limit {
            return Ok(StepStatus::Finished);
        }
        if self.stats.steps >= self.options.max_steps {
            return Err(SolveError::MaxSteps {
                time: self.kernel.t(),
                steps: self.stats.steps,
            });
        }
        self.stats.steps += 1;
        let accepted = match self.kernel.step(self.system, limit, &mut self.stats) {
            Err(SolveError::StiffnessDetected { .. })
                if self.options.method == Method::Auto && self.method() != Method::Radau5 =>
            {
                // The explicit kernel stopped at its last accepted step
                // (outputs up to it are served): continue from there with
                // Radau IIA, whose stage order 3 tracks the quasi-static
                // response of the stiff axial modes at steps set by the
                // bending dynamics (see `radau5.rs` for why not SDIRK4).
                let (t, y) = (self.kernel.t(), self.kernel.y().clone());
                let remaining = SolverOptions {
                    method: Method::Radau5,
                    h0: None,
                    ..self.options
                };
                self.kernel = Box::new(radau5::Radau5::new(
                    self.system,
                    t,
                    &y,
                    self.t_end,
                    &remaining,
                ));
                self.stats.rhs_evals += 1;
                self.segments.push((t, Method::Radau5));
                self.kernel.step(self.system, limit, &mut self.stats)?
            }
            other => other?,
        };
        if accepted {
            self.stats.accepted += 1;
            if self.kernel.y().iter().any(|v| !v.is_finite()) {
                return Err(SolveError::NonFinite {
                    time: self.kernel.t(),
                    steps: self.stats.steps,
                });
            }
            Ok(StepStatus::Accepted)
        } else {
            self.stats.rejected += 1;
            Ok(StepStatus::Rejected)
        }
    }

    /// Current time.
    pub fn t(&self) -> f64 {
        self.kernel.t()
    }

    /// Start of the last accepted step (`t0` before the first).
    pub fn t_prev(&self) -> f64 {
        self.kernel.t_prev()
    }

    /// The end time.
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    /// Current state.
    pub fn y(&self) -> &OVector<f64, S::Dim> {
        self.kernel.y()
    }

    /// Work counters so far.
    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// Write the state at `t` in `[t_prev(), t()]` into `out` by the method's
    /// dense output, without disturbing the integration. Allocation-free for
    /// fixed-size systems, except for [`Method::Exact`] (a fresh matrix
    /// exponential).
    pub fn interpolate(
        &mut self,
        t: f64,
        out: &mut OVector<f64, S::Dim>,
    ) -> Result<(), SolveError> {
        let (a, b) = (self.kernel.t_prev(), self.kernel.t());
        if !(t >= a && t <= b) {
            return Err(invalid(format!(
                "interpolation time {t} is outside the last step [{a}, {b}]"
            )));
        }
        if t == b {
            out.copy_from(self.kernel.y());
            return Ok(());
        }
        self.kernel
            .interpolate(self.system, t, out, &mut self.stats)
    }
}

/// Integrate `system` from `(t0, y0)` and return the states at
/// `output_times` (non-decreasing, all `>= t0`; integration ends at the
/// last). Output between steps comes from the method's dense output, so the
/// step sizes do not depend on the output times (except for
/// [`Method::Exact`], which steps between them). Output storage is allocated
/// once from `output_times.len()`.
///
/// On failure, [`SolveFailure::partial`] holds the outputs computed before
/// the fault.
#[allow(clippy::result_large_err)] // failures are rare; `partial` is the point
pub fn solve<S: FirstOrderSystem>(
    system: &S,
    t0: f64,
    y0: &OVector<f64, S::Dim>,
    output_times: &[f64],
    options: &SolverOptions,
) -> Result<Solution<S>, SolveFailure<S>>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    let mut sol = Solution::with_capacity(output_times.len());
    let fail = |error, partial| SolveFailure { error, partial };
    for (i, t) in output_times.iter().enumerate() {
        if !t.is_finite() || *t < t0 || (i > 0 && *t < output_times[i - 1]) {
            return Err(fail(
                invalid(format!(
                    "output_times[{i}] = {t}: output times must be finite, >= t0 = {t0}, and non-decreasing"
                )),
                sol,
            ));
        }
    }
    let Some(&t_end) = output_times.last() else {
        return Ok(sol);
    };
    let mut stepper = match Stepper::new(system, t0, y0, t_end, *options) {
        Ok(s) => s,
        Err(e) => return Err(fail(e, sol)),
    };
    let exact = stepper.steps_to_outputs();
    let mut out = y0.clone();
    let mut idx = 0;
    loop {
        while idx < output_times.len() && output_times[idx] <= stepper.t() {
            let t = output_times[idx];
            if let Err(e) = stepper.interpolate(t, &mut out) {
                sol.stats = stepper.stats();
                return Err(fail(e, sol));
            }
            sol.times.push(t);
            sol.states.push(out.clone());
            idx += 1;
        }
        if idx == output_times.len() {
            break;
        }
        let limit = if exact { output_times[idx] } else { t_end };
        if let Err(e) = stepper.step_limited(limit) {
            sol.stats = stepper.stats();
            return Err(fail(e, sol));
        }
    }
    sol.stats = stepper.stats();
    Ok(sol)
}

/// `out = cubic Hermite interpolant` through `(t0, y0, f0)` and `(t1, y1, f1)`
/// at `t`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn hermite<D: nalgebra::Dim>(
    t0: f64,
    y0: &OVector<f64, D>,
    f0: &OVector<f64, D>,
    t1: f64,
    y1: &OVector<f64, D>,
    f1: &OVector<f64, D>,
    t: f64,
    out: &mut OVector<f64, D>,
) where
    DefaultAllocator: Allocator<D>,
{
    let h = t1 - t0;
    let s = (t - t0) / h;
    let s2 = s * s;
    let s3 = s2 * s;
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = (s3 - 2.0 * s2 + s) * h;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = (s3 - s2) * h;
    for i in 0..out.len() {
        out[i] = h00 * y0[i] + h10 * f0[i] + h01 * y1[i] + h11 * f1[i];
    }
}

/// Hairer's first step guess for the one-step implicit and exponential
/// kernels: 1% of the state's scale over its rate's (the weighted norms of
/// `y0` and `f0 = f(t0, y0)`), `1e-6` when either is negligible.
pub(crate) fn first_guess<D: nalgebra::Dim>(
    y0: &OVector<f64, D>,
    f0: &OVector<f64, D>,
    options: &SolverOptions,
) -> f64
where
    DefaultAllocator: Allocator<D>,
{
    let zero = OVector::<f64, D>::zeros_generic(y0.shape_generic().0, nalgebra::U1);
    let atol = options.atol.max(1e-300);
    let d0 = error_norm(y0, y0, &zero, options.rtol, atol);
    let d1 = error_norm(f0, y0, &zero, options.rtol, atol);
    if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    }
}

/// Weighted RMS norm of `err` with weights `atol + rtol max(|y0|, |y1|)`.
pub(crate) fn error_norm<D: nalgebra::Dim>(
    err: &OVector<f64, D>,
    y0: &OVector<f64, D>,
    y1: &OVector<f64, D>,
    rtol: f64,
    atol: f64,
) -> f64
where
    DefaultAllocator: Allocator<D>,
{
    let n = err.len();
    if n == 0 {
        return 0.0;
    }
    let mut sum = 0.0;
    for i in 0..n {
        let sc = atol + rtol * y0[i].abs().max(y1[i].abs());
        let r = err[i] / sc;
        sum += r * r;
    }
    (sum / n as f64).sqrt()
}
