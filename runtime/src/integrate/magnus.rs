//! A 4th-order commutator-free Magnus integrator for affine systems
//! `y' = A(t) y + b(t)`, with exact small-matrix exponentials.
//!
//! **The method.** One step is the commutator-free Magnus method CF4
//! (Blanes & Moan 2006; Alvermann & Fehske 2011, "CF4:2") with the two
//! Gauss-Legendre points `t + c_{1,2} h`, `c_{1,2} = 1/2 -+ sqrt(3)/6`:
//!
//! ```text
//! z(t + h) = exp(h (a2 Ã1 + a1 Ã2)) exp(h (a1 Ã1 + a2 Ã2)) z(t),
//! a1 = 1/4 + sqrt(3)/6, a2 = 1/4 - sqrt(3)/6,
//! ```
//!
//! the right factor applied first: it weights the earlier Gauss point more
//! (the reverse order is 2nd order only: measured 2.0 against 4.0 with
//! `tests/magnus.rs`'s order test). The generator is augmented so that the
//! forcing is exact too: not just `[[A, b], [0, 0]]` on `[y; 1]`, but a
//! cubic forcing polynomial in the step (see [`Cf4`]), which keeps the
//! quasi-static response of stiff modes accurate. For a time-invariant
//! system the step is the exact propagator, for any `h`.
//!
//! **What stiffness costs.** The local error is `O(h^5)` with constants set
//! by how fast `A(t)` and `b(t)` change, so stiff modes (the axial ones,
//! 760-6800 rad/s, `|h A| ~ 1e3`) cost nothing as long as their part of
//! `A` is constant and only the forcing varies: HDV spin-up with `A` frozen,
//! 75 steps without axial modes and 72 with 3. When `A(t)` itself couples a
//! stiff mode to the slow ones through time-varying terms (Coriolis `w3`,
//! Euler `dw3` coupling of axial and chordwise fields), each CF4 factor
//! freezes that coupling, the stiff mode's equilibrium moves in jumps and
//! the stiff error is first order: the real HDV spin-up takes 1079 steps
//! without and 4339 with 3 axial modes (SDIRK4: 3627 and 20035). A method
//! free of this would treat the time-varying part of `A` like the forcing
//! (exponential Rosenbrock or collocation methods on a frozen `A`). With 5
//! modes per field (`examples/magnus.rs`): the 240 s spin-up takes 16923
//! steps against SDIRK4's 41724 (+20232 rejected) but 4x its wall time;
//! the constant axial acceleration (constant `A`, `b`) takes 12 steps
//! against SDIRK4's 2.07 million and DOP853's 164236.
//!
//! **Error control: step doubling.** Each step of size `h` is taken as two
//! CF4 steps of `h/2` (the solution kept) and once as one CF4 step of `h`;
//! `(y_{h/2,h/2} - y_h) / 15` (Richardson: `2^4 - 1`) estimates the local
//! error of the kept solution, controlled in the weighted RMS norm of the
//! other adaptive methods with `fac = 0.9 err^{-1/5}` in `[0.2, 5]` (no
//! growth right after a rejection), `h0` and `h_max` honoured. Why not an
//! embedded estimate: every formula built on the same two Gauss samples
//! (the 2nd-order `exp(h (Ã1 + Ã2) / 2)`, or the 4th-order Magnus method
//! with its commutator) shares CF4's quadrature error and is blind to it
//! (for a scalar or commuting `A(t)` the two 4th-order formulas are
//! identical), and the exponential midpoint rule `exp(h Ã(t + h/2))` is
//! only 2nd order, so its `O(h^3)` estimate would control a 2nd-order error
//! and force far smaller steps. Step doubling samples distinct times and
//! estimates the true 4th-order error, for 6 exponentials per step; for the
//! same accepted error an embedded pair would need about 5.2 per unit of
//! the doubled step's length (its steps `16^{1/5}` times shorter), so the
//! robustness costs about 15%. No local extrapolation: the Richardson
//! combination is not exact for time-invariant systems in floating point,
//! and for large `|h Ã|` it lacks the exponentials' stability.
//!
//! **Dense output.** At an output time `t` inside the last step, one CF4
//! step from the nearer stored point before it (the step start, or the
//! step's midpoint kept from the doubled step) to `t`: of length at most
//! `h/2`, so its error is at most that of a half step, the method's order
//! and the step-end accuracy (measured equal in `tests/magnus.rs`), and
//! exact for time-invariant systems. It costs four samples of `b`, two of
//! `A` and two exponentials per output time (a Hermite cubic would be
//! free but only 3rd order, and wrong for a stiff mode within the step).
//!
//! **Matrix exponentials.** nalgebra's `exp` is the right algorithm (Al-Mohy
//! & Higham 2009 scaling and squaring with Padé approximants, scipy's
//! `expm`) and accurate here (to 1.4e-13 on an oscillator at
//! `|h omega| = 3400`, like ours), but it allocates every temporary and its
//! products call `matrixmultiply`, which allocates packing buffers. [`Expm`]
//! is the same algorithm restricted to Padé degree 13 on preallocated
//! storage: the scaling `s` from `d_p = |A^p|_1^{1/p}` (`p = 4, 6` exact,
//! upper bounds for `p = 8, 10`) rather than `|A|_1` (Higham 2005), plus
//! the `ell` correction for non-normal matrices. The distinction matters
//! here: in first-order form `A = [[0, I], [-K, -G]]`, `|A|_1 ~ omega^2`
//! while the spectral radius is `omega`; Higham 2005 would square ~12 more
//! times for the axial modes (`omega^2 ~ 5e7`), losing digits, while
//! `d_4 = d_6 = omega` for an undamped oscillator. The unit tests below
//! check it against the closed-form exponential of an oscillator at
//! `omega = 6800` rad/s, `h` up to 0.5 s, and against nalgebra.
//!
//! The augmented matrices are `DMatrix` (size `n + 4` does not fit the
//! `Const<N>` state types without spreading `DimAdd` bounds); all of them
//! are allocated once at setup, so stepping and dense output do not
//! allocate (`tests/no_alloc.rs`).

use nalgebra::{DMatrix, DVector, DefaultAllocator, OMatrix, OVector, allocator::Allocator};

use super::{Kernel, SolveError, SolverOptions, Stats, error_norm, first_guess};
use crate::linalg::{lu_factor, lu_solve};
use crate::system::FirstOrderSystem;

const SQRT3_6: f64 = 0.288_675_134_594_812_9; // sqrt(3) / 6
const C1: f64 = 0.5 - SQRT3_6;
const C2: f64 = 0.5 + SQRT3_6;
const A1: f64 = 0.25 + SQRT3_6;
const A2: f64 = 0.25 - SQRT3_6;

/// Degree of the forcing polynomial, and the extra rows of the augmentation.
const DEG: usize = 3;
const W: usize = DEG + 1;
/// Interpolation nodes of the forcing, in units of the step: the ends and
/// the Gauss points (sampled anyway for `A`).
const NODES: [f64; W] = [0.0, C1, C2, 1.0];

/// Scratch for one CF4 step (separate from the kernel's states so both can
/// be borrowed).
///
/// The generator is augmented with the forcing polynomial: over a step
/// `[t, t + h]`, `b(t + tau) ~ p(tau) = sum_k m_k (tau/h)^k` (the cubic
/// through `b` at `t`, the Gauss points and `t + h`), and
/// `z = [y; w]`, `w_k = (tau/h)^k`, obeys `z' = [[A(t + tau), M], [0, N]] z`
/// with `N_{k,k-1} = k / h`, `w(0) = e_0`. The `w` block is time-invariant,
/// so CF4 propagates it exactly, and for a time-invariant `A` the step is
/// the exact solution with forcing `p` (exponential integration with exact
/// `phi` functions). This is what keeps stiff components accurate: with `b`
/// frozen at Gauss-point combinations inside each factor (the plain
/// augmentation `[[A, b], [0, 0]]`) a stiff mode's quasi-static response
/// `-A^-1 b` comes out as `b` at `t + 5h/6` instead of `t + h`, a
/// first-order error that made the HDV spin-up with 3 axial modes take 13x
/// the steps of the run without them. With `p` through `b(t + h)` that
/// error is the interpolation error, `O(h^4)` times `|A^-1|`.
struct Cf4<D: nalgebra::Dim>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    jac: OMatrix<f64, D, D>,
    zero: OVector<f64, D>,
    /// `b` at the nodes.
    b: [OVector<f64, D>; W],
    /// Inverse Vandermonde matrix of the nodes: `m_k = sum_j vinv[k][j] b_j`.
    vinv: [[f64; W]; W],
    /// `A` at the two Gauss points (`n x n`).
    a1: DMatrix<f64>,
    a2: DMatrix<f64>,
    /// The `(n + W)`-square exponent, its exponential, the augmented states.
    m: DMatrix<f64>,
    e: DMatrix<f64>,
    z: DVector<f64>,
    tmp: DVector<f64>,
    expm: Expm,
}

impl<D: nalgebra::Dim> Cf4<D>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    fn new(dim: D) -> Self {
        let n = dim.value();
        let zero = OVector::<f64, D>::zeros_generic(dim, nalgebra::U1);
        let vander = nalgebra::SMatrix::<f64, W, W>::from_fn(|i, k| NODES[i].powi(k as i32));
        let inv = vander.try_inverse().expect("distinct nodes");
        let vinv = std::array::from_fn(|k| std::array::from_fn(|j| inv[(k, j)]));
        Cf4 {
            jac: OMatrix::<f64, D, D>::zeros_generic(dim, dim),
            b: std::array::from_fn(|_| zero.clone()),
            zero,
            vinv,
            a1: DMatrix::zeros(n, n),
            a2: DMatrix::zeros(n, n),
            m: DMatrix::zeros(n + W, n + W),
            e: DMatrix::zeros(n + W, n + W),
            z: DVector::zeros(n + W),
            tmp: DVector::zeros(n + W),
            expm: Expm::new(n + W),
        }
    }

    /// `b(t)` into `self.b[node]`, and if `jac_into` is given `A(t)` into it.
    fn sample<S: FirstOrderSystem<Dim = D>>(
        &mut self,
        sys: &S,
        t: f64,
        node: usize,
        jac: Option<bool>,
        stats: &mut Stats,
    ) -> Result<(), SolveError> {
        sys.rhs_inplace(t, &self.zero, &mut self.b[node]);
        stats.rhs_evals += 1;
        let mut finite = self.b[node].iter().all(|v| v.is_finite());
        if let Some(second) = jac {
            sys.jacobian_inplace(t, &mut self.jac);
            stats.jacobian_evals += 1;
            let a = if second { &mut self.a2 } else { &mut self.a1 };
            let n = self.zero.len();
            for j in 0..n {
                for i in 0..n {
                    a[(i, j)] = self.jac[(i, j)];
                }
            }
            finite &= a.iter().all(|v| v.is_finite());
        }
        if finite {
            Ok(())
        } else {
            Err(SolveError::NonFinite {
                time: t,
                steps: stats.steps,
            })
        }
    }

    /// `m = [[h (wa A1 + wb A2), (h/2) M], [0, (h/2) N]]` for one factor.
    fn exponent(&mut self, h: f64, wa: f64, wb: f64) {
        let n = self.zero.len();
        self.m.fill(0.0);
        for j in 0..n {
            for i in 0..n {
                self.m[(i, j)] = h * (wa * self.a1[(i, j)] + wb * self.a2[(i, j)]);
            }
        }
        for k in 0..W {
            for i in 0..n {
                let mut c = 0.0;
                for j in 0..W {
                    c += self.vinv[k][j] * self.b[j][i];
                }
                self.m[(i, n + k)] = 0.5 * h * c;
            }
        }
        for k in 1..W {
            self.m[(n + k, n + k - 1)] = 0.5 * k as f64;
        }
    }

    /// One CF4 step of `h` from `(t, y_in)` to `y_out`.
    fn step<S: FirstOrderSystem<Dim = D>>(
        &mut self,
        sys: &S,
        t: f64,
        h: f64,
        y_in: &OVector<f64, D>,
        y_out: &mut OVector<f64, D>,
        stats: &mut Stats,
    ) -> Result<(), SolveError> {
        self.sample(sys, t, 0, None, stats)?;
        self.sample(sys, t + C1 * h, 1, Some(false), stats)?;
        self.sample(sys, t + C2 * h, 2, Some(true), stats)?;
        self.sample(sys, t + h, 3, None, stats)?;
        let n = y_in.len();
        self.z.fill(0.0);
        for i in 0..n {
            self.z[i] = y_in[i];
        }
        self.z[n] = 1.0;
        // The right factor first: it weights the earlier Gauss point more.
        self.exponent(h, A1, A2);
        self.expm.exp(&self.m, &mut self.e);
        matvec(&self.e, &self.z, &mut self.tmp);
        self.exponent(h, A2, A1);
        self.expm.exp(&self.m, &mut self.e);
        matvec(&self.e, &self.tmp, &mut self.z);
        stats.factorizations += 2;
        for i in 0..n {
            y_out[i] = self.z[i];
        }
        Ok(())
    }
}

pub(crate) struct Magnus4<D: nalgebra::Dim>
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
    /// The last accepted step's start and midpoint (dense output).
    y_prev: OVector<f64, D>,
    y_mid: OVector<f64, D>,
    t_mid: f64,
    /// The attempt: midpoint and end by two half steps, end by one step.
    try_mid: OVector<f64, D>,
    try_end: OVector<f64, D>,
    y_full: OVector<f64, D>,
    err: OVector<f64, D>,
    cf4: Cf4<D>,
    rejected_last: bool,
}

impl<D: nalgebra::Dim> Magnus4<D>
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
        Magnus4 {
            rtol: options.rtol,
            atol: options.atol,
            h_max,
            h: h0.min(h_max),
            t: t0,
            t_prev: t0,
            y: y0.clone(),
            y_prev: y0.clone(),
            y_mid: y0.clone(),
            t_mid: t0,
            try_mid: y0.clone(),
            try_end: y0.clone(),
            y_full: y0.clone(),
            err: f,
            cf4: Cf4::new(dim),
            rejected_last: false,
        }
    }
}

impl<S: FirstOrderSystem> Kernel<S> for Magnus4<S::Dim>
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
        let t_mid = self.t + 0.5 * h;
        self.cf4
            .step(sys, self.t, h, &self.y, &mut self.y_full, stats)?;
        self.cf4
            .step(sys, self.t, 0.5 * h, &self.y, &mut self.try_mid, stats)?;
        self.cf4
            .step(sys, t_mid, 0.5 * h, &self.try_mid, &mut self.try_end, stats)?;
        for i in 0..self.y.len() {
            self.err[i] = (self.try_end[i] - self.y_full[i]) / 15.0;
        }
        let norm = error_norm(&self.err, &self.y, &self.try_end, self.rtol, self.atol);
        if !norm.is_finite() {
            return Err(SolveError::NonFinite {
                time: self.t + h,
                steps: stats.steps,
            });
        }
        let mut fac = (0.9 * norm.max(1e-10).powf(-0.2)).clamp(0.2, 5.0);
        let accepted = norm <= 1.0;
        if accepted {
            self.t_prev = self.t;
            // Buffer swaps: y_prev <- y(t), y <- y(t + h), y_mid <- y(t + h/2).
            std::mem::swap(&mut self.y_prev, &mut self.y);
            std::mem::swap(&mut self.y, &mut self.try_end);
            std::mem::swap(&mut self.y_mid, &mut self.try_mid);
            self.t_mid = t_mid;
            self.t = if last { t_limit } else { self.t + h };
            if self.rejected_last {
                fac = fac.min(1.0);
            }
        } else {
            fac = fac.min(1.0);
        }
        self.rejected_last = !accepted;
        self.h = h * fac;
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
        sys: &S,
        t: f64,
        out: &mut OVector<f64, S::Dim>,
        stats: &mut Stats,
    ) -> Result<(), SolveError> {
        // Before the first step t == t_prev and `Stepper` answers itself.
        let (base, start) = if t >= self.t_mid {
            (&self.y_mid, self.t_mid)
        } else {
            (&self.y_prev, self.t_prev)
        };
        if t == start {
            out.copy_from(base);
            return Ok(());
        }
        self.cf4.step(sys, start, t - start, base, out, stats)
    }
}

/// `out = a x` (no aliasing).
fn matvec(a: &DMatrix<f64>, x: &DVector<f64>, out: &mut DVector<f64>) {
    out.fill(0.0);
    let n = a.nrows();
    for (j, col) in a.as_slice().chunks_exact(n).enumerate() {
        let xj = x[j];
        if xj != 0.0 {
            for (o, c) in out.iter_mut().zip(col) {
                *o += c * xj;
            }
        }
    }
}

/// `c = a b` for square column-major matrices, allocation-free (nalgebra's
/// `gemm` hands matrices above 5x5 to `matrixmultiply`, which allocates).
/// Column-by-column axpy, which the compiler vectorizes.
fn matmul(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &mut DMatrix<f64>) {
    let n = a.nrows();
    let a = a.as_slice();
    for (cj, bj) in c
        .as_mut_slice()
        .chunks_exact_mut(n)
        .zip(b.as_slice().chunks_exact(n))
    {
        cj.fill(0.0);
        for (ak, &bkj) in a.chunks_exact(n).zip(bj) {
            if bkj != 0.0 {
                for (c, a) in cj.iter_mut().zip(ak) {
                    *c += a * bkj;
                }
            }
        }
    }
}

/// Column-sum (1-) norm.
fn one_norm(a: &DMatrix<f64>) -> f64 {
    let n = a.nrows();
    a.as_slice()
        .chunks_exact(n)
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Padé 13 numerator coefficients `b_0..b_13` (Higham 2005).
const PADE13: [f64; 14] = [
    64_764_752_532_480_000.0,
    32_382_376_266_240_000.0,
    7_771_770_303_897_600.0,
    1_187_353_796_428_800.0,
    129_060_195_264_000.0,
    10_559_470_521_600.0,
    670_442_572_800.0,
    33_522_128_640.0,
    1_323_241_920.0,
    40_840_800.0,
    960_960.0,
    16_380.0,
    182.0,
    1.0,
];

/// Scaling-and-squaring matrix exponential with the `[13/13]` Padé
/// approximant (Al-Mohy & Higham, SIAM J. Matrix Anal. Appl. 31 (2009),
/// Algorithm 5.1, degree 13 only) on preallocated `n x n` storage. The
/// lower degrees of the full algorithm only save work for small `|A|`, which
/// exponential integration steps rarely have.
pub(crate) struct Expm {
    a: DMatrix<f64>,
    a2: DMatrix<f64>,
    a4: DMatrix<f64>,
    a6: DMatrix<f64>,
    u: DMatrix<f64>,
    v: DMatrix<f64>,
    t1: DMatrix<f64>,
    col: DVector<f64>,
    w: DVector<f64>,
    piv: DVector<usize>,
}

impl Expm {
    pub(crate) fn new(n: usize) -> Self {
        let z = DMatrix::zeros(n, n);
        Expm {
            a: z.clone(),
            a2: z.clone(),
            a4: z.clone(),
            a6: z.clone(),
            u: z.clone(),
            v: z.clone(),
            t1: z,
            col: DVector::zeros(n),
            w: DVector::zeros(n),
            piv: DVector::from_element(n, 0),
        }
    }

    /// `out = exp(m)`. `m` must be finite.
    pub(crate) fn exp(&mut self, m: &DMatrix<f64>, out: &mut DMatrix<f64>) {
        let n = m.nrows();
        let norm = one_norm(m);
        if norm == 0.0 {
            out.fill_with_identity();
            return;
        }
        self.a.copy_from(m);
        matmul(&self.a, &self.a, &mut self.a2);
        matmul(&self.a2, &self.a2, &mut self.a4);
        matmul(&self.a4, &self.a2, &mut self.a6);
        let n4 = one_norm(&self.a4);
        let n6 = one_norm(&self.a6);
        let d4 = n4.powf(0.25);
        let d6 = n6.powf(1.0 / 6.0);
        // Upper bounds: |A^8| <= |A^4|^2, |A^10| <= |A^4| |A^6|.
        let d8 = d4;
        let d10 = (n4 * n6).powf(0.1);
        let eta = d6.max(d8).min(d8.max(d10));
        const THETA13: f64 = 4.25;
        let mut s = if eta > THETA13 {
            (eta / THETA13).log2().ceil() as i32
        } else {
            0
        };
        s += self.ell(0.5f64.powi(s), norm);
        let s = s.max(0);
        if s > 0 {
            let f = 0.5f64.powi(s);
            self.a.scale_mut(f);
            self.a2.scale_mut(f * f);
            self.a4.scale_mut(f.powi(4));
            self.a6.scale_mut(f.powi(6));
        }
        let b = &PADE13;
        // u = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I]
        for k in 0..n * n {
            self.t1[k] = b[13] * self.a6[k] + b[11] * self.a4[k] + b[9] * self.a2[k];
        }
        matmul(&self.a6, &self.t1, &mut self.v);
        for k in 0..n * n {
            self.v[k] += b[7] * self.a6[k] + b[5] * self.a4[k] + b[3] * self.a2[k];
        }
        for i in 0..n {
            self.v[(i, i)] += b[1];
        }
        matmul(&self.a, &self.v, &mut self.u);
        // v = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I
        for k in 0..n * n {
            self.t1[k] = b[12] * self.a6[k] + b[10] * self.a4[k] + b[8] * self.a2[k];
        }
        matmul(&self.a6, &self.t1, &mut self.v);
        for k in 0..n * n {
            self.v[k] += b[6] * self.a6[k] + b[4] * self.a4[k] + b[2] * self.a2[k];
        }
        for i in 0..n {
            self.v[(i, i)] += b[0];
        }
        // Solve (V - U) X = (V + U), X into `out`.
        for k in 0..n * n {
            self.t1[k] = self.v[k] - self.u[k];
            out[k] = self.v[k] + self.u[k];
        }
        // V - U is well conditioned for the scaled A (Higham 2005, sec. 2);
        // a zero pivot cannot occur for finite input.
        let ok = lu_factor(&mut self.t1, &mut self.piv);
        debug_assert!(ok, "Pade denominator singular");
        for j in 0..n {
            self.col.copy_from(&out.column(j));
            lu_solve(&self.t1, &self.piv, &mut self.col);
            out.set_column(j, &self.col);
        }
        for _ in 0..s {
            matmul(out, out, &mut self.t1);
            std::mem::swap(out, &mut self.t1);
        }
        // `out` may now be the old `t1` buffer; both are n x n, so the
        // workspace stays complete either way.
    }

    /// Al-Mohy & Higham's `ell(A / 2^s, 13)`: extra squarings needed when
    /// `| |A|^27 |_1` shows a truncation error above unit roundoff (strongly
    /// non-normal `A`). `f = 2^-s`, `norm = |A|_1` unscaled.
    fn ell(&mut self, f: f64, norm: f64) -> i32 {
        const M: i32 = 13;
        let n = self.a.nrows();
        // w = (|f A|^T)^27 1: its largest entry is | |f A|^27 |_1.
        self.w.fill(1.0);
        for _ in 0..2 * M + 1 {
            for j in 0..n {
                let mut s = 0.0;
                for i in 0..n {
                    s += (f * self.a[(i, j)]).abs() * self.w[i];
                }
                self.col[j] = s;
            }
            self.w.copy_from(&self.col);
        }
        let power_norm = self.w.max();
        if power_norm == 0.0 || !power_norm.is_finite() {
            return 0;
        }
        // |c_{2m+1}|^-1 = (2m)!/(m!)^2 * (2m+1)! for m = 13.
        let c_recip = 10_400_600.0 * 1.088_886_945_041_835_2e28;
        let alpha = power_norm / (f * norm) / c_recip;
        let u = f64::EPSILON / 2.0;
        let v = ((alpha / u).log2() / (2 * M) as f64).ceil();
        if v > 0.0 { v as i32 } else { 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn expm(m: &DMatrix<f64>) -> DMatrix<f64> {
        let mut e = DMatrix::zeros(m.nrows(), m.nrows());
        Expm::new(m.nrows()).exp(m, &mut e);
        e
    }

    /// Against the closed form `exp(h [[0, 1], [-w^2, 0]])` =
    /// `[[cos, sin/w], [-w sin, cos]]` at `w = 6800` rad/s (the HDV's axial
    /// mode) and `h` up to 0.5 s (`|h w| = 3400`, `|h A|_1 = 2.3e7`): each
    /// entry to 1e-11 of its scale (1, 1/w, w). Higham 2005 scaling on
    /// `|A|_1` would square ~12 times more here (22 against 10 at h = 0.5).
    #[test]
    fn oscillator_closed_form_at_large_norm() {
        let w = 6800.0;
        for h in [1e-4, 1e-2, 0.1, 0.5] {
            let m = DMatrix::from_row_slice(2, 2, &[0.0, h, -w * w * h, 0.0]);
            let e = expm(&m);
            let (c, s) = ((w * h).cos(), (w * h).sin());
            let err = [
                (e[(0, 0)] - c).abs(),
                (e[(0, 1)] - s / w).abs() * w,
                (e[(1, 0)] + w * s).abs() / w,
                (e[(1, 1)] - c).abs(),
            ];
            let worst = err.iter().fold(0.0f64, |a, b| a.max(*b));
            let na = m.exp();
            let na_err = (na[(0, 0)] - c).abs().max((na[(1, 0)] + w * s).abs() / w);
            println!("h = {h}: ours {worst:e}, nalgebra {na_err:e}");
            assert!(worst < 1e-11, "h = {h}: {err:?}");
        }
    }

    /// Against nalgebra's `exp` (the same Al-Mohy-Higham algorithm with all
    /// Padé degrees) on 9x9 matrices of norms 1e-3 to 1e3: relative 1e-12
    /// in the 1-norm for the normal-ish ones.
    #[test]
    fn matches_nalgebra_exp() {
        let n = 9;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let base = DMatrix::from_fn(n, n, |_, _| rnd());
        // A skew-symmetric part makes large norms oscillatory, not huge.
        let skew = &base - base.transpose();
        for scale in [1e-3, 0.1, 1.0, 10.0, 1e3] {
            let m = &skew * scale + DMatrix::from_fn(n, n, |_, _| 0.1 * rnd());
            let ours = expm(&m);
            let theirs = m.exp();
            let rel = (&ours - &theirs).abs().row_sum().max() / theirs.abs().row_sum().max();
            assert!(rel < 1e-12, "scale {scale}: {rel:e}");
        }
        let z = DMatrix::<f64>::zeros(3, 3);
        assert_eq!(expm(&z), DMatrix::identity(3, 3));
    }
}
