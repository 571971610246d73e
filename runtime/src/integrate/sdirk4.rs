//! An L-stable, stiffly accurate 5-stage SDIRK method of order 4 with an
//! embedded order-3 solution: Hairer & Wanner, *Solving Ordinary Differential
//! Equations II*, Table IV.6.5 (gamma = 1/4, rational coefficients).
//!
//! The systems here are affine in `y`, `f(t, y) = A(t) y + b(t)`, with the
//! exact Jacobian `A(t)`. A stage `K_i = f(t_i, E_i + h gamma K_i)` (with
//! `E_i` the explicit part) is then solved exactly by one linear solve,
//! `K_i = (I - h gamma A(t_i))^-1 f(t_i, E_i)`: Newton converges in one
//! iteration. For time-invariant systems the factors of `I - h gamma A` are
//! reused over stages and steps while `h` is unchanged (the controller keeps
//! `h` when it would grow by less than 20%). The error estimate is filtered
//! by `(I - h gamma A)^-1` so that stiff components do not spoil it; the
//! embedded weights are those of Hairer's `sdirk4.f` (there `E1..E4` of the
//! stage increments, the same `b-hat`).
//!
//! **Stiff, driven components: why the steps are small (issue 13).** With
//! axial modes the step count grows several-fold (HDV spin-up, Ts = 240 s,
//! 300 s, rtol 1e-8, atol 1e-11: 18,724 steps with no axial mode, 64,523
//! with one, 66,439 with three; `examples/sdirk_steps.rs`), and the step
//! size settles at `h omega_1 ~ 3` for the first axial mode (~760 rad/s),
//! not where the bending dynamics would put it. The error estimate is *not*
//! the cause. The filter is applied with the current factors, as in
//! `sdirk4.f`; the embedded solution is not A-stable (`R-hat(inf) = 10/3`),
//! but filtered its error term on a free stiff oscillation falls like
//! `40 / (3 h |lambda|)`, and, since `(b - b-hat)^T A^-1 c = 0`, it has no `O(h g')` term on a
//! quasi-static response `g(t)`. On the Prothero-Robinson test
//! `y' = i omega (y - g) + g'` (omega = 760, `g = sin 3.8 t`) the filtered
//! estimate is 1.3 to 1.6 times the true local error for every `h omega` from
//! 3 to 100 (more conservative below). What is large is the true error: the axial modes are stiff but
//! driven (centrifugal and bending loads), and an L-stable method tracks
//! such a forced response with an error set by its stage order `q` (Hairer &
//! Wanner IV.15, order reduction), about `h^q g^(q+1) / omega`. SDIRK methods
//! have stage order 1, so the local error on the axial coordinates is
//! `O(h g'' / omega)` instead of `O(h^5)`: 9e-5 against 1.3e-8 for Radau IIA
//! (stage order 3) at `h omega = 12` in that test. Excluding the axial
//! coordinates from the error norm (an experiment) gives the axial-free step
//! count (16,588) and a 6x larger axial velocity error against a DOP853
//! reference: the estimate was honest. The
//! fix is the method, not the controller: [`Method::Radau5`](super::Method)
//! (`radau5.rs`) takes 6,577 / 6,391 / 6,008 steps on the same runs with the
//! same or better accuracy on every coordinate. SDIRK4 stays for comparison
//! and for systems whose stiff components are damped or not driven (there
//! its filtered estimate is small and its steps follow the slow dynamics;
//! `tests/stress.rs`, steady spin with the axial modes at equilibrium).
//! (About 28% of its steps are rejected on the spin-up, with or without axial
//! modes; a predictive (Gustafsson) controller, as in `radau5.rs`, could cut
//! the rejections but not the accepted steps, which the estimate sets.)

use nalgebra::{DefaultAllocator, OMatrix, OVector, allocator::Allocator};

use super::{Kernel, SolveError, SolverOptions, Stats, error_norm, first_guess, hermite};
use crate::linalg::{lu_factor, lu_solve};
use crate::system::FirstOrderSystem;

const GAMMA: f64 = 0.25;
const C: [f64; 5] = [0.25, 0.75, 11.0 / 20.0, 0.5, 1.0];
const A: [[f64; 4]; 5] = [
    [0.0, 0.0, 0.0, 0.0],
    [0.5, 0.0, 0.0, 0.0],
    [17.0 / 50.0, -1.0 / 25.0, 0.0, 0.0],
    [371.0 / 1360.0, -137.0 / 2720.0, 15.0 / 544.0, 0.0],
    [25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0],
];
const B: [f64; 5] = [25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0, 0.25];
const BHAT: [f64; 5] = [59.0 / 48.0, -17.0 / 96.0, 225.0 / 32.0, -85.0 / 12.0, 0.0];

pub(crate) struct Sdirk4<D: nalgebra::Dim>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    rtol: f64,
    atol: f64,
    h_max: f64,
    h: f64,
    t: f64,
    t_prev: f64,
    y: OVector<f64, D>,
    y_prev: OVector<f64, D>,
    f: OVector<f64, D>,
    f_prev: OVector<f64, D>,
    k: [OVector<f64, D>; 5],
    e: OVector<f64, D>,
    err: OVector<f64, D>,
    jac: OMatrix<f64, D, D>,
    lu: OMatrix<f64, D, D>,
    piv: OVector<usize, D>,
    time_invariant: bool,
    /// `f` is affine in `y` ([`FirstOrderSystem::is_affine`]): one solve
    /// per stage is exact. Otherwise each stage is a simplified Newton
    /// iteration with `J(t_n, y_n)`.
    affine: bool,
    newton_tol: f64,
    /// Newton scratch (non-affine systems).
    tmp: OVector<f64, D>,
    /// The `h` the factors in `lu` belong to (time-invariant reuse).
    factored_h: Option<f64>,
    rejected_last: bool,
}

impl<D: nalgebra::Dim> Sdirk4<D>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    pub(crate) fn new<S>(
        sys: &S,
        t0: f64,
        y0: &OVector<f64, D>,
        t_end: f64,
        options: &SolverOptions,
    ) -> Self
    where
        S: FirstOrderSystem<Dim = D>,
    {
        let dim = sys.dim();
        let mut f = y0.clone();
        sys.rhs_inplace(t0, y0, &mut f);
        let h0 = options.h0.unwrap_or_else(|| first_guess(y0, &f, options));
        let span = (t_end - t0).max(f64::MIN_POSITIVE);
        let h_max = options.h_max.unwrap_or(f64::INFINITY).min(span);
        Sdirk4 {
            rtol: options.rtol,
            atol: options.atol,
            h_max,
            h: h0.min(h_max),
            t: t0,
            t_prev: t0,
            y: y0.clone(),
            y_prev: y0.clone(),
            f_prev: f.clone(),
            k: std::array::from_fn(|_| f.clone()),
            e: f.clone(),
            err: f.clone(),
            f,
            jac: OMatrix::<f64, D, D>::zeros_generic(dim, dim),
            lu: OMatrix::<f64, D, D>::zeros_generic(dim, dim),
            piv: OVector::<usize, D>::from_element_generic(dim, nalgebra::U1, 0),
            time_invariant: sys.is_time_invariant(),
            affine: sys.is_affine(),
            newton_tol: (10.0 * f64::EPSILON / options.rtol).max(options.rtol.sqrt().min(0.03)),
            tmp: y0.clone(),
            factored_h: None,
            rejected_last: false,
        }
    }

    /// Factor `I - h gamma J(t, y_n)` into `self.lu`.
    fn factor<S: FirstOrderSystem<Dim = D>>(
        &mut self,
        sys: &S,
        t: f64,
        h: f64,
        stats: &mut Stats,
    ) -> Result<(), SolveError> {
        sys.jacobian_at_inplace(t, &self.y, &mut self.jac);
        stats.jacobian_evals += 1;
        let n = self.y.len();
        let hg = h * GAMMA;
        for j in 0..n {
            for i in 0..n {
                self.lu[(i, j)] = -hg * self.jac[(i, j)];
            }
            self.lu[(j, j)] += 1.0;
        }
        stats.factorizations += 1;
        if lu_factor(&mut self.lu, &mut self.piv) {
            Ok(())
        } else {
            self.factored_h = None;
            Err(SolveError::SingularMatrix { time: t, step: h })
        }
    }
}

impl<D: nalgebra::Dim> Sdirk4<D>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    /// Solve stage `i`, `K = f(ti, E + h gamma K)` (`E` in `self.e`), by
    /// simplified Newton with the factors of `I - h gamma J(t_n, y_n)`,
    /// from the previous stage's `K` (or `f(t_n, y_n)`). Converged when the
    /// predicted remaining error of `h gamma K` is below the Newton
    /// tolerance in the error norm's scale (Hairer-Wanner IV.8, as in
    /// `radau5.rs`); `false` when the iteration diverges or is too slow.
    fn stage_newton<S: FirstOrderSystem<Dim = D>>(
        &mut self,
        sys: &S,
        i: usize,
        ti: f64,
        h: f64,
        stats: &mut Stats,
    ) -> Result<bool, SolveError> {
        const MAXIT: usize = 7;
        let n = self.y.len();
        let hg = h * GAMMA;
        // Copied in place: a step allocates nothing.
        if i == 0 {
            self.k[0].copy_from(&self.f);
        } else {
            let (done, rest) = self.k.split_at_mut(i);
            rest[0].copy_from(&done[i - 1]);
        }
        let mut old: Option<f64> = None;
        for it in 0..MAXIT {
            for r in 0..n {
                self.tmp[r] = self.e[r] + hg * self.k[i][r];
            }
            sys.rhs_inplace(ti, &self.tmp, &mut self.err);
            stats.rhs_evals += 1;
            if self.err.iter().any(|v| !v.is_finite()) {
                return Err(SolveError::NonFinite {
                    time: ti,
                    steps: stats.steps,
                });
            }
            for r in 0..n {
                self.err[r] -= self.k[i][r];
            }
            lu_solve(&self.lu, &self.piv, &mut self.err);
            let mut sum = 0.0;
            for r in 0..n {
                self.k[i][r] += self.err[r];
                let scale = self.atol + self.rtol * self.y[r].abs();
                sum += (hg * self.err[r] / scale).powi(2);
            }
            let dz = if n == 0 { 0.0 } else { (sum / n as f64).sqrt() };
            if dz == 0.0 {
                return Ok(true);
            }
            if let Some(prev) = old {
                let rate = dz / prev;
                if rate >= 1.0 {
                    return Ok(false);
                }
                if rate / (1.0 - rate) * dz < self.newton_tol {
                    return Ok(true);
                }
                if rate.powi((MAXIT - 1 - it) as i32) / (1.0 - rate) * dz > self.newton_tol {
                    return Ok(false);
                }
            }
            old = Some(dz);
        }
        Ok(false)
    }
}

impl<S: FirstOrderSystem> Kernel<S> for Sdirk4<S::Dim>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn step(&mut self, sys: &S, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError> {
        let remaining = t_limit - self.t;
        let mut h = self.h.min(self.h_max);
        let last = h >= remaining * (1.0 - 1e-12);
        if last {
            h = remaining;
        }
        if h <= 16.0 * f64::EPSILON * self.t.abs().max(1.0) || !h.is_finite() {
            return Err(SolveError::StepUnderflow {
                time: self.t,
                step: h,
            });
        }
        let n = self.y.len();
        if !self.affine {
            self.factor(sys, self.t, h, stats)?;
            self.factored_h = None;
        }
        for i in 0..5 {
            let ti = self.t + C[i] * h;
            if !self.affine {
                for r in 0..n {
                    let mut s = 0.0;
                    for j in 0..i {
                        s += A[i][j] * self.k[j][r];
                    }
                    self.e[r] = self.y[r] + h * s;
                }
                if !self.stage_newton(sys, i, ti, h, stats)? {
                    // Diverged or too slow: a smaller step (with a fresh
                    // Jacobian, evaluated at every step's start).
                    self.h = 0.5 * h;
                    self.rejected_last = true;
                    return Ok(false);
                }
                continue;
            }
            for r in 0..n {
                let mut s = 0.0;
                for j in 0..i {
                    s += A[i][j] * self.k[j][r];
                }
                self.e[r] = self.y[r] + h * s;
            }
            if !(self.time_invariant && self.factored_h == Some(h)) {
                self.factor(sys, ti, h, stats)?;
                if self.time_invariant {
                    self.factored_h = Some(h);
                }
            }
            sys.rhs_inplace(ti, &self.e, &mut self.k[i]);
            stats.rhs_evals += 1;
            if self.k[i].iter().any(|v| !v.is_finite()) {
                return Err(SolveError::NonFinite {
                    time: ti,
                    steps: stats.steps,
                });
            }
            lu_solve(&self.lu, &self.piv, &mut self.k[i]);
        }
        // e <- y_new (the last explicit part plus h gamma K_5), err <- estimate.
        for r in 0..n {
            let mut s = 0.0;
            let mut d = 0.0;
            for j in 0..5 {
                s += B[j] * self.k[j][r];
                d += (B[j] - BHAT[j]) * self.k[j][r];
            }
            self.e[r] = self.y[r] + h * s;
            self.err[r] = h * d;
        }
        lu_solve(&self.lu, &self.piv, &mut self.err);
        let norm = error_norm(&self.err, &self.y, &self.e, self.rtol, self.atol);
        if !norm.is_finite() {
            return Err(SolveError::NonFinite {
                time: self.t + h,
                steps: stats.steps,
            });
        }
        let mut fac = (0.9 * norm.max(1e-10).powf(-0.25)).clamp(0.2, 5.0);
        let accepted = norm <= 1.0;
        if accepted {
            self.t_prev = self.t;
            self.y_prev.copy_from(&self.y);
            self.f_prev.copy_from(&self.f);
            self.y.copy_from(&self.e);
            self.t = if last { t_limit } else { self.t + h };
            if self.affine {
                // Stiffly accurate and affine: K_5 = f(t + h, y_new) exactly.
                self.f.copy_from(&self.k[4]);
            } else {
                // Newton left K_5 within its tolerance of f(t + h, y_new).
                sys.rhs_inplace(self.t, &self.y, &mut self.f);
                stats.rhs_evals += 1;
            }
            if self.rejected_last {
                fac = fac.min(1.0);
            }
        } else {
            fac = fac.min(1.0);
        }
        self.rejected_last = !accepted;
        // Keep h (and the factors) when it would grow only a little.
        if !(self.time_invariant && (1.0..1.2).contains(&fac)) {
            self.h = h * fac;
        } else {
            self.h = h;
        }
        Ok(accepted)
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn t_prev(&self) -> f64 {
        self.t_prev
    }

    fn y(&self) -> &OVector<f64, S::Dim> {
        &self.y
    }

    fn interpolate(
        &mut self,
        _sys: &S,
        t: f64,
        out: &mut OVector<f64, S::Dim>,
        _stats: &mut Stats,
    ) -> Result<(), SolveError> {
        hermite(
            self.t_prev,
            &self.y_prev,
            &self.f_prev,
            self.t,
            &self.y,
            &self.f,
            t,
            out,
        );
        Ok(())
    }
}
