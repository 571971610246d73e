//! Radau IIA of order 5 (3 stages, stage order 3, L-stable, stiffly
//! accurate): Hairer & Wanner, *Solving Ordinary Differential Equations II*,
//! Section IV.8, after Hairer's `radau5.f` and SciPy's `_ivp/radau.py`
//! (the same algorithm: the transformed simplified Newton iteration, the
//! filtered embedded error estimate, Gustafsson's predictive controller and
//! the collocation polynomial as dense output).
//!
//! **Why it is here.** On the beam models the axial modes (~760-6800 rad/s)
//! are stiff but are *driven*: they follow the slow centrifugal and bending
//! loads quasi-statically. An L-stable method then has to track that forced
//! response `g(t)` accurately at step sizes with `h omega >> 1`, and there
//! the error is set by the stage order `q`, not the classical order: it is
//! about `h^q g^(q+1) / omega` (order reduction, Hairer-Wanner IV.15). SDIRK4
//! has stage order 1, so its (correctly estimated) local error on the axial
//! coordinates is `O(h g'' / omega)`, a million times its non-stiff error at
//! the bending step sizes; its steps are then set by the first axial mode,
//! not by the bending dynamics (`sdirk4.rs` has the figures). Radau IIA has
//! stage order 3: the forced axial response is as accurate as the bending
//! one, and the step count does not depend on how many axial modes there
//! are.
//!
//! **Linear systems.** The stage equations `Z = h (A ⊗ I) F(y + Z)` are solved
//! by simplified Newton with the Jacobian `J` in the eigenbasis of the
//! Butcher matrix: one real `(mu_r / h - J)` and one complex
//! `(mu_c / h - J)` factorization per step size. The systems here are affine,
//! `f = A(t) y + b(t)`, with the exact Jacobian: for time-invariant ones `J`
//! is exact and one Newton iteration solves the stage equations exactly
//! (three `f` evaluations and two solves per step); for time-varying ones
//! `J = A(t_n)` and the iteration converges at the rate at which `A(t)`
//! changes over a step (two or three iterations). The factors are reused
//! while `h` is kept (the controller keeps it when it would grow by less than
//! 20%), and `J` is re-evaluated only when the iteration slowed.
//!
//! **Nonlinear systems** ([`FirstOrderSystem::is_affine`] false: a
//! higher-order model, a free rigid speed). `J` is
//! [`FirstOrderSystem::jacobian_at_inplace`] at the step's start `(t_n,
//! y_n)`, kept over steps as for time-varying systems and re-evaluated when
//! the iteration slowed (more than two iterations at a rate above 1e-3, as
//! `radau5.f` does with its `thet`); the iteration runs to convergence
//! (`rate / (1 - rate) |dW| < newton_tol`) and never stops after one
//! iteration; when it diverges (`rate >= 1`) or would not converge in
//! [`NEWTON_MAXITER`] iterations, the step is retried with a fresh `J`, and
//! if `J` was fresh, with half the step.
//!
//! **Error estimate.** `err = (I - h gamma0 J)^-1 (gamma0 h f(t, y) +
//! sum e_i Z_i)` (order 3, filtered once), filtered a second time after a
//! rejection or on the first step, as in `radau5.f`.

use nalgebra::{DefaultAllocator, OMatrix, OVector, allocator::Allocator};

use super::{Kernel, SolveError, SolverOptions, Stats, error_norm, first_guess};
use crate::linalg::{lu_factor, lu_factor_complex, lu_solve, lu_solve_complex};
use crate::system::FirstOrderSystem;

/// Nodes `(4 -+ sqrt 6) / 10, 1`.
const C: [f64; 3] = [0.1550510257216822, 0.6449489742783178, 1.0];
/// Error-estimate weights `(-13 -+ 7 sqrt 6) / 3, -1/3` (of `Z_i / h`).
const E: [f64; 3] = [-10.048809399827414, 1.382142733160748, -1.0 / 3.0];
/// Eigenvalues of the inverse Butcher matrix: `3 + 3^(2/3) - 3^(1/3)` and
/// `3 + (3^(1/3) - 3^(2/3)) / 2 - i (3^(5/6) + 3^(7/6)) / 2`.
const MU_REAL: f64 = 3.637834252744496;
const MU_RE: f64 = 2.6810828736277523;
const MU_IM: f64 = -3.050430199247411;
/// `A^-1 = T diag(MU_REAL, MU_COMPLEX) T^-1` (real form; `TI = T^-1`).
const T: [[f64; 3]; 3] = [
    [
        0.09443876248897524,
        -0.1412552950209542,
        0.03002919410514742,
    ],
    [0.2502131229653333, 0.20412935229379994, -0.3829421127572619],
    [1.0, 1.0, 0.0],
];
const TI: [[f64; 3]; 3] = [
    [4.178718591551904, 0.32768282076106237, 0.5233764454994495],
    [
        -4.178718591551904,
        -0.32768282076106237,
        0.47662355450055044,
    ],
    [0.5028726349457868, -2.571926949855605, 0.5960392048282249],
];
/// Collocation polynomial: `y(t_n + x h) = y_n + sum_k Q_k x^(k+1)`, with
/// `Q_k = sum_i Z_i P[i][k]`.
const P: [[f64; 3]; 3] = [
    [10.048809399827414, -25.62959144707664, 15.580782047249224],
    [-1.382142733160748, 10.296258113743303, -8.914115380582556],
    [1.0 / 3.0, -8.0 / 3.0, 10.0 / 3.0],
];
const NEWTON_MAXITER: usize = 6;
const MIN_FACTOR: f64 = 0.2;
const MAX_FACTOR: f64 = 10.0;

pub(crate) struct Radau5<D: nalgebra::Dim>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    rtol: f64,
    atol: f64,
    h_max: f64,
    newton_tol: f64,
    h: f64,
    /// The last accepted step and its error norm (predictive controller).
    h_old: Option<f64>,
    err_old: Option<f64>,
    t: f64,
    t_prev: f64,
    y: OVector<f64, D>,
    y_prev: OVector<f64, D>,
    /// `f(t, y)`.
    f: OVector<f64, D>,
    /// Stage increments `Z_i = Y_i - y`, their transforms `W = T^-1 Z`, and
    /// the stage derivatives (then Newton scratch).
    z: [OVector<f64, D>; 3],
    w: [OVector<f64, D>; 3],
    fs: [OVector<f64, D>; 3],
    /// Dense output `Q_k` of the last accepted step (valid when `t > t_prev`).
    q: [OVector<f64, D>; 3],
    tmp: OVector<f64, D>,
    re: OVector<f64, D>,
    im: OVector<f64, D>,
    scale: OVector<f64, D>,
    jac: OMatrix<f64, D, D>,
    lu_real: OMatrix<f64, D, D>,
    piv_real: OVector<usize, D>,
    lu_re: OMatrix<f64, D, D>,
    lu_im: OMatrix<f64, D, D>,
    piv_complex: OVector<usize, D>,
    time_invariant: bool,
    /// `f` is affine in `y` ([`FirstOrderSystem::is_affine`]).
    affine: bool,
    /// `jac` holds `J` (at `jac_t` for time-varying systems).
    jac_valid: bool,
    /// `J` was evaluated at the current `t` (time-varying systems).
    jac_current: bool,
    /// The `h` the factors belong to.
    factored_h: Option<f64>,
    rejected: bool,
    first: bool,
}

impl<D: nalgebra::Dim> Radau5<D>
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
        let zero = OVector::<f64, D>::zeros_generic(dim, nalgebra::U1);
        let h0 = options.h0.unwrap_or_else(|| first_guess(y0, &f, options));
        let span = (t_end - t0).max(f64::MIN_POSITIVE);
        let h_max = options.h_max.unwrap_or(f64::INFINITY).min(span);
        let mat = OMatrix::<f64, D, D>::zeros_generic(dim, dim);
        let piv = OVector::<usize, D>::from_element_generic(dim, nalgebra::U1, 0);
        Radau5 {
            rtol: options.rtol,
            atol: options.atol,
            h_max,
            newton_tol: (10.0 * f64::EPSILON / options.rtol).max(options.rtol.sqrt().min(0.03)),
            h: h0.min(h_max),
            h_old: None,
            err_old: None,
            t: t0,
            t_prev: t0,
            y: y0.clone(),
            y_prev: y0.clone(),
            f,
            z: std::array::from_fn(|_| zero.clone()),
            w: std::array::from_fn(|_| zero.clone()),
            fs: std::array::from_fn(|_| zero.clone()),
            q: std::array::from_fn(|_| zero.clone()),
            tmp: zero.clone(),
            re: zero.clone(),
            im: zero.clone(),
            scale: zero,
            jac: mat.clone(),
            lu_real: mat.clone(),
            piv_real: piv.clone(),
            lu_re: mat.clone(),
            lu_im: mat,
            piv_complex: piv,
            time_invariant: sys.is_time_invariant(),
            affine: sys.is_affine(),
            jac_valid: false,
            jac_current: false,
            factored_h: None,
            rejected: false,
            first: true,
        }
    }

    /// Factor `mu_r / h - J` and `mu_c / h - J`.
    fn factor(&mut self, h: f64, stats: &mut Stats) -> Result<(), SolveError> {
        let n = self.y.len();
        let (mr, cr, ci) = (MU_REAL / h, MU_RE / h, MU_IM / h);
        for j in 0..n {
            for i in 0..n {
                let a = -self.jac[(i, j)];
                self.lu_real[(i, j)] = a;
                self.lu_re[(i, j)] = a;
                self.lu_im[(i, j)] = 0.0;
            }
            self.lu_real[(j, j)] += mr;
            self.lu_re[(j, j)] += cr;
            self.lu_im[(j, j)] = ci;
        }
        stats.factorizations += 2;
        self.factored_h = None;
        if lu_factor(&mut self.lu_real, &mut self.piv_real)
            && lu_factor_complex(&mut self.lu_re, &mut self.lu_im, &mut self.piv_complex)
        {
            self.factored_h = Some(h);
            Ok(())
        } else {
            Err(SolveError::SingularMatrix {
                time: self.t,
                step: h,
            })
        }
    }

    /// Simplified Newton for the stage increments, from the guess in `z`.
    /// `Ok(Some(iterations, rate))` when converged, `Ok(None)` when not.
    fn newton<S: FirstOrderSystem<Dim = D>>(
        &mut self,
        sys: &S,
        h: f64,
        stats: &mut Stats,
    ) -> Result<Option<(usize, f64)>, SolveError> {
        let n = self.y.len();
        for r in 0..n {
            for k in 0..3 {
                self.w[k][r] =
                    TI[k][0] * self.z[0][r] + TI[k][1] * self.z[1][r] + TI[k][2] * self.z[2][r];
            }
        }
        let (mr, cr, ci) = (MU_REAL / h, MU_RE / h, MU_IM / h);
        let mut dw_old: Option<f64> = None;
        let mut rate = 0.0;
        for iter in 0..NEWTON_MAXITER {
            for i in 0..3 {
                let ti = self.t + C[i] * h;
                for r in 0..n {
                    self.tmp[r] = self.y[r] + self.z[i][r];
                }
                sys.rhs_inplace(ti, &self.tmp, &mut self.fs[i]);
                stats.rhs_evals += 1;
                if self.fs[i].iter().any(|v| !v.is_finite()) {
                    return Err(SolveError::NonFinite {
                        time: ti,
                        steps: stats.steps,
                    });
                }
            }
            // Right-hand sides in the eigenbasis; fs[0] takes the real one.
            for r in 0..n {
                let (f0, f1, f2) = (self.fs[0][r], self.fs[1][r], self.fs[2][r]);
                let (w0, w1, w2) = (self.w[0][r], self.w[1][r], self.w[2][r]);
                self.re[r] = TI[1][0] * f0 + TI[1][1] * f1 + TI[1][2] * f2 - (cr * w1 - ci * w2);
                self.im[r] = TI[2][0] * f0 + TI[2][1] * f1 + TI[2][2] * f2 - (ci * w1 + cr * w2);
                self.fs[0][r] = TI[0][0] * f0 + TI[0][1] * f1 + TI[0][2] * f2 - mr * w0;
            }
            lu_solve(&self.lu_real, &self.piv_real, &mut self.fs[0]);
            lu_solve_complex(
                &self.lu_re,
                &self.lu_im,
                &self.piv_complex,
                &mut self.re,
                &mut self.im,
            );
            let mut sum = 0.0;
            for r in 0..n {
                let s = self.scale[r];
                sum += (self.fs[0][r] / s).powi(2)
                    + (self.re[r] / s).powi(2)
                    + (self.im[r] / s).powi(2);
            }
            let dw = if n == 0 {
                0.0
            } else {
                (sum / (3 * n) as f64).sqrt()
            };
            if let Some(old) = dw_old {
                rate = dw / old;
                if rate >= 1.0
                    || rate.powi((NEWTON_MAXITER - iter) as i32) / (1.0 - rate) * dw
                        > self.newton_tol
                {
                    return Ok(None);
                }
            }
            for r in 0..n {
                self.w[0][r] += self.fs[0][r];
                self.w[1][r] += self.re[r];
                self.w[2][r] += self.im[r];
                for i in 0..3 {
                    self.z[i][r] =
                        T[i][0] * self.w[0][r] + T[i][1] * self.w[1][r] + T[i][2] * self.w[2][r];
                }
            }
            // Time-invariant and affine with the exact Jacobian: the first
            // iteration solved the (linear) stage equations exactly.
            if (self.time_invariant && self.affine)
                || dw == 0.0
                || (dw_old.is_some() && rate / (1.0 - rate) * dw < self.newton_tol)
            {
                return Ok(Some((iter + 1, rate)));
            }
            dw_old = Some(dw);
        }
        Ok(None)
    }

    /// `err <- (mu_r / h - J)^-1 (f_at + sum E_i Z_i / h)` in `tmp`.
    fn estimate(&mut self, h: f64, f_at: bool) {
        let n = self.y.len();
        for r in 0..n {
            let ze = (E[0] * self.z[0][r] + E[1] * self.z[1][r] + E[2] * self.z[2][r]) / h;
            let f = if f_at { self.fs[1][r] } else { self.f[r] };
            self.tmp[r] = f + ze;
        }
        lu_solve(&self.lu_real, &self.piv_real, &mut self.tmp);
    }

    /// Gustafsson's predictive step-size factor (before safety and limits).
    fn predict(&self, h: f64, norm: f64) -> f64 {
        let norm = norm.max(1e-10);
        let multiplier = match (self.h_old, self.err_old) {
            (Some(h_old), Some(e_old)) => h / h_old * (e_old / norm).powf(0.25),
            _ => 1.0,
        };
        multiplier.min(1.0) * norm.powf(-0.25)
    }
}

impl<S: FirstOrderSystem> Kernel<S> for Radau5<S::Dim>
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
        if !self.jac_valid {
            sys.jacobian_at_inplace(self.t, &self.y, &mut self.jac);
            stats.jacobian_evals += 1;
            self.jac_valid = true;
            self.jac_current = true;
            self.factored_h = None;
        }
        if self.factored_h != Some(h) {
            self.factor(h, stats)?;
        }
        // Newton's starting guess: the last collocation polynomial extended.
        let extend = self.t > self.t_prev;
        let h_last = self.t - self.t_prev;
        for i in 0..3 {
            let x = (self.t + C[i] * h - self.t_prev) / h_last;
            for r in 0..n {
                self.z[i][r] = if extend {
                    self.y_prev[r] - self.y[r]
                        + x * (self.q[0][r] + x * (self.q[1][r] + x * self.q[2][r]))
                } else {
                    0.0
                };
            }
        }
        for r in 0..n {
            self.scale[r] = self.atol + self.rtol * self.y[r].abs();
        }
        let Some((iterations, rate)) = self.newton(sys, h, stats)? else {
            // Not converged: a fresh Jacobian first, then a smaller step.
            if self.jac_current {
                self.h = 0.5 * h;
            } else {
                self.jac_valid = false;
            }
            self.rejected = true;
            return Ok(false);
        };
        // y_new in `re` (scratch), then the error estimate in `tmp`.
        for r in 0..n {
            self.re[r] = self.y[r] + self.z[2][r];
        }
        self.estimate(h, false);
        let mut norm = error_norm(&self.tmp, &self.y, &self.re, self.rtol, self.atol);
        if norm >= 1.0 && (self.rejected || self.first) {
            // Filter again: f at y + err, whose stiff components the first
            // filter left O(1) (Hairer-Wanner IV.8).
            for r in 0..n {
                self.im[r] = self.y[r] + self.tmp[r];
            }
            sys.rhs_inplace(self.t, &self.im, &mut self.fs[1]);
            stats.rhs_evals += 1;
            self.estimate(h, true);
            norm = error_norm(&self.tmp, &self.y, &self.re, self.rtol, self.atol);
        }
        if !norm.is_finite() {
            return Err(SolveError::NonFinite {
                time: self.t + h,
                steps: stats.steps,
            });
        }
        let safety =
            0.9 * (2 * NEWTON_MAXITER + 1) as f64 / (2 * NEWTON_MAXITER + iterations) as f64;
        if norm > 1.0 {
            self.h = h * (safety * self.predict(h, norm)).max(MIN_FACTOR);
            self.rejected = true;
            return Ok(false);
        }
        // Accepted.
        let recompute_jac = !(self.time_invariant && self.affine) && iterations > 2 && rate > 1e-3;
        let mut factor = (safety * self.predict(h, norm)).min(MAX_FACTOR);
        if self.rejected {
            factor = factor.min(1.0);
        }
        if !recompute_jac && (1.0..1.2).contains(&factor) {
            factor = 1.0;
        }
        self.h_old = Some(h);
        self.err_old = Some(norm);
        self.h = h * factor;
        self.t_prev = self.t;
        self.t = if last { t_limit } else { self.t + h };
        std::mem::swap(&mut self.y_prev, &mut self.y);
        self.y.copy_from(&self.re);
        sys.rhs_inplace(self.t, &self.y, &mut self.f);
        stats.rhs_evals += 1;
        for r in 0..n {
            for k in 0..3 {
                self.q[k][r] =
                    self.z[0][r] * P[0][k] + self.z[1][r] * P[1][k] + self.z[2][r] * P[2][k];
            }
        }
        if recompute_jac {
            self.jac_valid = false;
        }
        self.jac_current = false;
        self.rejected = false;
        self.first = false;
        Ok(true)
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
        let h = self.t - self.t_prev;
        if h <= 0.0 {
            out.copy_from(&self.y);
            return Ok(());
        }
        let x = (t - self.t_prev) / h;
        for r in 0..out.len() {
            out[r] = self.y_prev[r] + x * (self.q[0][r] + x * (self.q[1][r] + x * self.q[2][r]));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The constants against their closed forms: `T TI = I`, and
    /// `T diag(mu_r, [[a, -b], [b, a]]) TI` is the inverse of the Radau IIA
    /// matrix.
    #[test]
    fn constants() {
        let s6 = 6f64.sqrt();
        assert!((C[0] - (4.0 - s6) / 10.0).abs() < 1e-16);
        assert!((C[1] - (4.0 + s6) / 10.0).abs() < 1e-16);
        assert!((E[0] - (-13.0 - 7.0 * s6) / 3.0).abs() < 1e-14);
        assert!((E[1] - (-13.0 + 7.0 * s6) / 3.0).abs() < 1e-14);
        let c3 = 3f64.cbrt();
        assert!((MU_REAL - (3.0 + c3 * c3 - c3)).abs() < 1e-15);
        assert!((MU_RE - (3.0 + 0.5 * (c3 - c3 * c3))).abs() < 1e-15);
        assert!((MU_IM + 0.5 * (3f64.powf(5.0 / 6.0) + 3f64.powf(7.0 / 6.0))).abs() < 1e-15);
        let a = [
            [
                (88.0 - 7.0 * s6) / 360.0,
                (296.0 - 169.0 * s6) / 1800.0,
                (-2.0 + 3.0 * s6) / 225.0,
            ],
            [
                (296.0 + 169.0 * s6) / 1800.0,
                (88.0 + 7.0 * s6) / 360.0,
                (-2.0 - 3.0 * s6) / 225.0,
            ],
            [(16.0 - s6) / 36.0, (16.0 + s6) / 36.0, 1.0 / 9.0],
        ];
        let lam = [
            [MU_REAL, 0.0, 0.0],
            [0.0, MU_RE, -MU_IM],
            [0.0, MU_IM, MU_RE],
        ];
        for i in 0..3 {
            for j in 0..3 {
                let mut id = 0.0;
                for k in 0..3 {
                    id += T[i][k] * TI[k][j];
                }
                assert!((id - f64::from(u8::from(i == j))).abs() < 1e-14, "T TI");
                // (A^-1 A)_ij
                let mut prod = 0.0;
                for k in 0..3 {
                    let mut row = 0.0;
                    for l in 0..3 {
                        for m in 0..3 {
                            row += T[i][l] * lam[l][m] * TI[m][k];
                        }
                    }
                    prod += row * a[k][j];
                }
                assert!((prod - f64::from(u8::from(i == j))).abs() < 1e-13, "A^-1 A");
            }
        }
    }
}
