//! The polynomial part of the generic path: terms with products of state
//! variables (a higher-order model's geometric and inertial nonlinearities;
//! later, free rigid speeds).
//!
//! A term of degree `d >= 2` (see [`crate::ir::Term::factors`]) is kept as
//! its kernel tensor `T[i, j, k, l]` and a list of *state factors*, each a
//! block of the coordinate vector with a time derivative. The equations are
//!
//! ```text
//! M(y) qdd = F - G qd - K q - r(t, y),
//! M(y) = M0 + sum_{mass terms} m(t) T[i, j, k, l] p_k p_l,
//! r_i  = sum_{other terms} m(t) T[i, j, k, l] x_j p_k p_l,
//! ```
//!
//! where the linear part (`M0`, `K`, `G`, `F`) is the structured form of the
//! `structured` module, untouched: it yields `b = M0^-1 (F - G qd - K q)`,
//! and this module turns `b` into `qdd`. Without mass products (the common
//! case) that is `qdd = b - M0^-1 r`, one product with a matrix
//! precomputed at construction; with them it is the solve
//! `M(y) qdd = M0 b - r` (LU with partial pivoting of an `n x n` matrix,
//! in preallocated scratch).
//!
//! A factor is `(block, derivative)` and nothing in the evaluation assumes
//! that a block is a field's modes.
//!
//! # Free rigid speeds
//!
//! A free speed `w` is the rate of its angle `theta`, a coordinate of its
//! own (after the elastic ones, see [`crate::generic`]). The motion
//! monomials that mention it are lowered here into scalar state factors of
//! a term, beside its coordinate factors ([`ProductTerm::free`]): `w^p` is
//! `y[n + a]^p` (`a` the angle's index in `q`), and a term whose monomial
//! has `dw` ([`ProductTerm::accel`]) multiplies the acceleration
//! `qdd[a]`, i.e. contributes to column `a` of `M(y)`:
//! `M[rows, a] += m(t) w^p T[i, j, k, l] x_j p_k p_l` (its coordinate
//! factors are then of derivative 0 or 1). A constant `c dw` of a
//! coordinate-free term is part of `M0` instead (assembled by the caller).

use crate::assemble::KernelTensor;
use crate::ir::{MotionPoly, TermKind};
use crate::linalg::{lu_factor, lu_solve};
use nalgebra::{DMatrix, DVector};
use std::ops::Range;

/// One factor of a product term: coordinates `offset..offset + count` of
/// `q`, differentiated `derivative` times in time (0: `q`, 1: `qdot`, 2:
/// `qddot`, allowed only as a mass term's first factor).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateFactor {
    /// Offset of the block in `q`.
    pub offset: usize,
    /// Size of the block (a field's mode count; 1 for a single speed).
    pub count: usize,
    /// Time derivative.
    pub derivative: u8,
}

/// A term with products of state variables, assembled.
#[derive(Clone, Debug)]
pub struct ProductTerm {
    /// Equation family index in `DerivedSystem::equations`.
    pub equation: usize,
    /// Term index in that family.
    pub term: usize,
    /// Kind of the term (what its first factor is).
    pub kind: TermKind,
    /// The equation rows (in `q` numbering) the term contributes to.
    pub rows: Range<usize>,
    /// The factors for indices `J`, `K`, `L`, in the table's order.
    pub factors: Vec<StateFactor>,
    /// The motion factor.
    pub motion: MotionPoly,
    /// `T[i, j, k, l]`, extents `[rows, factor counts.., 1..]`.
    pub tensor: KernelTensor,
    /// Free-speed value factors `(a, p)`: the term is multiplied by
    /// `y[n + a]^p`, the rate of angle coordinate `a` (see the module docs).
    pub free: Vec<(usize, u32)>,
    /// A free-speed acceleration factor: the term multiplies `qdd[a]` (a
    /// mass term in column `a`).
    pub accel: Option<usize>,
}

impl ProductTerm {
    /// Whether the term multiplies accelerations (a configuration-dependent
    /// mass matrix).
    #[must_use]
    pub fn is_mass(&self) -> bool {
        self.accel.is_some() || self.factors.first().is_some_and(|f| f.derivative == 2)
    }

    /// `prod y[n + a]^p` over the free-speed value factors.
    fn free_scalar(&self, n: usize, y: &[f64]) -> f64 {
        self.free
            .iter()
            .fold(1.0, |acc, &(a, p)| acc * y[n + a].powi(p as i32))
    }

    /// `d/d y[n + a]` of [`Self::free_scalar`] for its factor `f`.
    fn free_partial(&self, f: usize, n: usize, y: &[f64]) -> f64 {
        self.free.iter().enumerate().fold(1.0, |acc, (g, &(a, p))| {
            if g == f {
                acc * f64::from(p) * y[n + a].powi(p as i32 - 1)
            } else {
                acc * y[n + a].powi(p as i32)
            }
        })
    }

    /// `sum_{jkl} T[i, j, k, l] v0_j v1_k v2_l` for row `i`.
    fn row_value(&self, i: usize, v: [&[f64]; 3]) -> f64 {
        let [_, nj, nk, nl] = self.tensor.dims;
        let data = &self.tensor.data;
        let mut sum = 0.0;
        for j in 0..nj {
            let base_j = (i * nj + j) * nk;
            let mut sj = 0.0;
            for k in 0..nk {
                let base = (base_j + k) * nl;
                let mut sk = 0.0;
                for l in 0..nl {
                    sk += data[base + l] * v[2][l];
                }
                sj += sk * v[1][k];
            }
            sum += sj * v[0][j];
        }
        sum
    }

    /// The vector of factor `p` for state `y` (length `2n`) and
    /// accelerations `a` (length `n`).
    fn vector<'v>(&self, p: usize, n: usize, y: &'v [f64], a: &'v [f64]) -> &'v [f64] {
        const ONE: &[f64] = &[1.0];
        match self.factors.get(p) {
            None => ONE,
            Some(f) => match f.derivative {
                0 => &y[f.offset..f.offset + f.count],
                1 => &y[n + f.offset..n + f.offset + f.count],
                _ => &a[f.offset..f.offset + f.count],
            },
        }
    }

    /// `out[rows] += s * sum_{jkl} T[i, j, k, l] v0_j v1_k v2_l`.
    fn contract(&self, s: f64, v: [&[f64]; 3], out: &mut [f64]) {
        for i in 0..self.tensor.dims[0] {
            out[self.rows.start + i] += s * self.row_value(i, v);
        }
    }

    /// `dest[rows, col + index_p] += s * d/d(factor p) of the contraction`:
    /// the other factors' vectors from `v`.
    fn partial(&self, s: f64, v: [&[f64]; 3], p: usize, col: usize, dest: &mut DMatrix<f64>) {
        let [ni, nj, nk, nl] = self.tensor.dims;
        let data = &self.tensor.data;
        let one = |q: usize, idx: usize| if q == p { 1.0 } else { v[q][idx] };
        for i in 0..ni {
            let row = self.rows.start + i;
            for j in 0..nj {
                let vj = one(0, j);
                for k in 0..nk {
                    let vjk = vj * one(1, k);
                    let base = ((i * nj + j) * nk + k) * nl;
                    for l in 0..nl {
                        let idx = [j, k, l][p];
                        dest[(row, col + idx)] += s * data[base + l] * vjk * one(2, l);
                    }
                }
            }
        }
    }
}

/// The polynomial part of one system (see the module documentation).
pub(crate) struct Poly {
    n: usize,
    terms: Vec<ProductTerm>,
    /// Each term's motion factor when it is a pure number.
    constant: Vec<Option<f64>>,
    /// Whether any term is a mass term.
    has_mass: bool,
    /// Whether any motion factor depends on the signals.
    pub(crate) needs_motion: bool,
    /// `M0` (for `M0 b` when there are mass products) and `M0^-1`.
    mass: DMatrix<f64>,
    mass_inv: DMatrix<f64>,
}

/// Evaluation buffers, allocated once per system.
pub(crate) struct PolyScratch {
    /// `r`, then the right-hand side of the mass solve.
    r: DVector<f64>,
    /// `M(y)`, factored in place.
    m: DMatrix<f64>,
    piv: DVector<usize>,
    /// The Jacobian's `dr/dy + d(M a)/dy` (`n x 2n`) and a product.
    dr: DMatrix<f64>,
    tmp: DMatrix<f64>,
    /// Accelerations (the Jacobian's `a`) and a column.
    a: DVector<f64>,
    col: DVector<f64>,
    /// The caller's buffers for the Jacobian: the linear part's operator
    /// (`n x 2n`) and its `b`.
    pub(crate) lower: DMatrix<f64>,
    pub(crate) b: DVector<f64>,
}

impl PolyScratch {
    pub(crate) fn new(n: usize) -> Self {
        PolyScratch {
            r: DVector::zeros(n),
            m: DMatrix::zeros(n, n),
            piv: DVector::from_element(n, 0),
            dr: DMatrix::zeros(n, 2 * n),
            tmp: DMatrix::zeros(n, 2 * n),
            a: DVector::zeros(n),
            col: DVector::zeros(n),
            lower: DMatrix::zeros(n, 2 * n),
            b: DVector::zeros(n),
        }
    }
}

impl Poly {
    /// `None` when there is no product term (the system is linear).
    pub(crate) fn new(
        n: usize,
        terms: Vec<ProductTerm>,
        mass: &DMatrix<f64>,
        mass_inv: DMatrix<f64>,
    ) -> Option<Poly> {
        if terms.is_empty() {
            return None;
        }
        let constant: Vec<Option<f64>> = terms
            .iter()
            .map(|t| t.motion.is_constant().then(|| t.motion.eval(&[])))
            .collect();
        Some(Poly {
            n,
            has_mass: terms.iter().any(ProductTerm::is_mass),
            needs_motion: constant.iter().any(Option::is_none),
            constant,
            terms,
            mass: mass.clone(),
            mass_inv,
        })
    }

    /// `M(q)` for state `y` (allocates; mass terms have constant motion
    /// factors, checked at construction).
    pub(crate) fn mass_matrix_at(&self, y: &[f64]) -> DMatrix<f64> {
        let mut s = PolyScratch::new(self.n);
        self.mass_at(&[], y, &mut s);
        s.m
    }

    /// `sum_d q . f_d(q) / (d + 1)` over the elastic product terms (kind
    /// [`TermKind::Stiffness`], constant factor, every factor a coordinate):
    /// their part of the strain energy when, as Kane's method gives them,
    /// the forces `f_d` (homogeneous of degree `d`) are the gradient of a
    /// strain energy (Euler: `q . grad U = (d + 1) U`).
    pub(crate) fn strain_energy(&self, y: &[f64]) -> f64 {
        let n = self.n;
        let mut total = 0.0;
        let mut f = vec![0.0; n];
        for (t, term) in self.terms.iter().enumerate() {
            let Some(c) = self.constant[t] else { continue };
            if term.kind != TermKind::Stiffness
                || term.factors.iter().any(|f| f.derivative != 0)
                || !term.free.is_empty()
                || term.accel.is_some()
            {
                continue;
            }
            f.fill(0.0);
            let v = [
                term.vector(0, n, y, &[]),
                term.vector(1, n, y, &[]),
                term.vector(2, n, y, &[]),
            ];
            term.contract(c, v, &mut f);
            let d = term.factors.len() as f64;
            let work: f64 = term.rows.clone().map(|i| y[i] * f[i]).sum();
            total += work / (d + 1.0);
        }
        total
    }

    pub(crate) fn terms(&self) -> &[ProductTerm] {
        &self.terms
    }

    /// Whether some motion factor varies in time.
    pub(crate) fn is_time_varying(&self) -> bool {
        self.needs_motion
    }

    fn factor(&self, t: usize, values: &[[f64; 2]]) -> f64 {
        self.constant[t].unwrap_or_else(|| self.terms[t].motion.eval(values))
    }

    /// `M(y)` into `s.m` (mass products only; `y` of length `2n`).
    fn mass_at(&self, values: &[[f64; 2]], y: &[f64], s: &mut PolyScratch) {
        s.m.copy_from(&self.mass);
        for (t, term) in self.terms.iter().enumerate() {
            if !term.is_mass() {
                continue;
            }
            let f = self.factor(t, values) * term.free_scalar(self.n, y);
            if f == 0.0 {
                continue;
            }
            if let Some(a) = term.accel {
                // Column `a` of M: the coordinate factors' contraction.
                let v = [
                    term.vector(0, self.n, y, &[]),
                    term.vector(1, self.n, y, &[]),
                    term.vector(2, self.n, y, &[]),
                ];
                for i in 0..term.tensor.dims[0] {
                    s.m[(term.rows.start + i, a)] += f * term.row_value(i, v);
                }
                continue;
            }
            let v = [
                &[][..],
                term.vector(1, self.n, y, &[]),
                term.vector(2, self.n, y, &[]),
            ];
            let col = term.factors[0].offset;
            term.partial(f, v, 0, col, &mut s.m);
        }
    }

    /// Turn `qdd` (holding `b = M0^-1 (F - G qd - K q)` on entry) into the
    /// accelerations of the full equations. `values`: the motion values;
    /// NaN when `M(y)` is singular.
    pub(crate) fn accelerations(
        &self,
        values: &[[f64; 2]],
        y: &[f64],
        qdd: &mut [f64],
        s: &mut PolyScratch,
    ) {
        let n = self.n;
        s.r.fill(0.0);
        for (t, term) in self.terms.iter().enumerate() {
            if term.is_mass() {
                continue;
            }
            let f = self.factor(t, values) * term.free_scalar(n, y);
            if f == 0.0 {
                continue;
            }
            let v = [
                term.vector(0, n, y, &[]),
                term.vector(1, n, y, &[]),
                term.vector(2, n, y, &[]),
            ];
            term.contract(f, v, s.r.as_mut_slice());
        }
        if !self.has_mass {
            // qdd = b - M0^-1 r.
            for (j, rj) in s.r.iter().enumerate() {
                if *rj != 0.0 {
                    for (i, q) in qdd.iter_mut().enumerate() {
                        *q -= self.mass_inv[(i, j)] * rj;
                    }
                }
            }
            return;
        }
        // M(y) qdd = M0 b - r.
        for i in 0..n {
            s.col[i] = -s.r[i];
        }
        for j in 0..n {
            let bj = qdd[j];
            if bj != 0.0 {
                for i in 0..n {
                    s.col[i] += self.mass[(i, j)] * bj;
                }
            }
        }
        self.mass_at(values, y, s);
        if !lu_factor(&mut s.m, &mut s.piv) {
            qdd.fill(f64::NAN);
            return;
        }
        lu_solve(&s.m, &s.piv, &mut s.col);
        qdd.copy_from_slice(s.col.as_slice());
    }

    /// The lower half of the Jacobian, `d qdd / dy` (`n x 2n`), holding the
    /// linear part's `d b / dy = -M0^-1 [K | G]` on entry; `b` is the linear
    /// part's `b` at `y`. From `M(y) a = M0 b - r(y)`:
    /// `da/dy = M(y)^-1 (M0 db/dy - dr/dy - d(M(y) a)/dy|_a)`, which without
    /// mass products is `db/dy - M0^-1 dr/dy`.
    pub(crate) fn jacobian(
        &self,
        values: &[[f64; 2]],
        y: &[f64],
        b: &[f64],
        lower: &mut DMatrix<f64>,
        s: &mut PolyScratch,
    ) {
        let n = self.n;
        let mut a = std::mem::take(&mut s.a);
        a.as_mut_slice().copy_from_slice(b);
        // Leaves the factors of M(y) in `s.m` when there are mass terms.
        self.accelerations(values, y, a.as_mut_slice(), s);
        s.dr.fill(0.0);
        for (t, term) in self.terms.iter().enumerate() {
            let f = self.factor(t, values);
            if f == 0.0 {
                continue;
            }
            let v = [
                term.vector(0, n, y, a.as_slice()),
                term.vector(1, n, y, a.as_slice()),
                term.vector(2, n, y, a.as_slice()),
            ];
            // The acceleration of a free speed's mass term, held fixed
            // like `a` of a mass term's first factor.
            let acc = term.accel.map_or(1.0, |k| a[k]);
            let scale = f * term.free_scalar(n, y) * acc;
            // A mass term's first factor is `a`, held fixed here.
            let first = usize::from(term.accel.is_none() && term.is_mass());
            for (p, factor) in term.factors.iter().enumerate().skip(first) {
                let col = factor.offset + if factor.derivative == 1 { n } else { 0 };
                term.partial(scale, v, p, col, &mut s.dr);
            }
            // The free speeds' value factors `w^p`: columns `n + angle`.
            for (g, &(k, _)) in term.free.iter().enumerate() {
                let c = f * term.free_partial(g, n, y) * acc;
                if c == 0.0 {
                    continue;
                }
                for i in 0..term.tensor.dims[0] {
                    s.dr[(term.rows.start + i, n + k)] += c * term.row_value(i, v);
                }
            }
        }
        s.a = a;
        if !self.has_mass {
            s.tmp.gemm(1.0, &self.mass_inv, &s.dr, 0.0);
            *lower -= &s.tmp;
            return;
        }
        s.tmp.gemm(1.0, &self.mass, lower, 0.0);
        s.tmp -= &s.dr;
        if s.a.iter().any(|v| !v.is_finite()) {
            lower.fill(f64::NAN);
            return;
        }
        for j in 0..2 * n {
            s.col.copy_from(&s.tmp.column(j));
            lu_solve(&s.m, &s.piv, &mut s.col);
            lower.column_mut(j).copy_from(&s.col);
        }
    }
}
