//! The structured right-hand side of the generic path.
//!
//! The term table is `sum_k m_k(t) (matrix_k)` with `m_k` a polynomial in
//! the motion signals. Expanding every polynomial into monomials and
//! collecting the matrices by monomial gives
//!
//! ```text
//! qdd = c_0 + A_0 y + sum_m s_m(t) (c_m + A_m y),
//! A = -M^-1 [K | G],  c = M^-1 F,  y = [q; qdot]
//! ```
//!
//! with one `n x 2n` operator and one forcing vector per distinct monomial
//! `s_m = prod signal^power` (its rational coefficient is folded into the
//! matrices), and the constant part `A_0`, `c_0`. All of that is assembled
//! once: a right-hand side evaluates each monomial's scalar from the motion
//! values and applies a few dense blocks, with no mass solve, no assembly
//! and no allocation. The generated kernels do the same with fixed sizes.
//!
//! Each operator keeps only its structurally nonzero field blocks (fields
//! that a monomial does not couple cost nothing), or one dense bounding box
//! when the blocks are so small that per-block overhead would dominate.
//!
//! Extension point: a monomial is "a scalar from the motion times a linear
//! operator on the state". State-dependent terms (products of state
//! variables) would add, per monomial, an operator on `y ⊗ y` applied the
//! same way, and a Jacobian contribution from the product rule; the
//! grouping, the block structure and the spectral bound's Gram matrices
//! below are per operator and carry over.

use super::CoordinateBlock;
use crate::ir::SignalRef;
use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};
use std::collections::BTreeMap;

/// What applying one more block costs, in multiply-adds: slicing, loop
/// setup and the partial last vector of a short column. Measured with the
/// kernel_speed bench (HDV, 1 to 10 modes): between 4 and 16 the choice of
/// layout, hence the timing, does not change.
const BLOCK_OVERHEAD: usize = 8;

/// A dense block of an `n x 2n` operator: rows `row..row + rows` of `qdd`,
/// columns `col..col + cols` of `y`, stored column-major.
#[derive(Clone, Debug)]
struct Block {
    row: usize,
    rows: usize,
    col: usize,
    cols: usize,
    data: Box<[f64]>,
}

impl Block {
    /// `out += s * B y`, column by column (contiguous axpys vectorize; the
    /// scale is applied to the `cols` entries of `y`, not to the product).
    #[inline]
    fn gemv(&self, s: f64, y: &[f64], out: &mut [f64]) {
        let x = &y[self.col..self.col + self.cols];
        let o = &mut out[self.row..self.row + self.rows];
        for (column, &xj) in self.data.chunks_exact(self.rows).zip(x) {
            let a = s * xj;
            for (oi, &bij) in o.iter_mut().zip(column) {
                *oi += bij * a;
            }
        }
    }

    fn view(&self) -> DMatrixView<'_, f64> {
        DMatrixView::from_slice(&self.data, self.rows, self.cols)
    }
}

/// An `n x 2n` operator as its nonzero dense blocks.
#[derive(Clone, Debug, Default)]
pub(super) struct BlockMatrix {
    blocks: Vec<Block>,
}

/// Half-open index ranges of the field blocks of `q` (and of `[q; qdot]`).
fn ranges(layout: &[CoordinateBlock]) -> Vec<(usize, usize)> {
    layout
        .iter()
        .map(|b| (b.offset, b.offset + b.count))
        .collect()
}

fn block_of(a: &DMatrix<f64>, row: usize, rows: usize, col: usize, cols: usize) -> Block {
    let data = a.view((row, col), (rows, cols)).iter().copied().collect();
    Block {
        row,
        rows,
        col,
        cols,
        data,
    }
}

impl BlockMatrix {
    /// The structurally nonzero field blocks of `a` (`n x 2n`), merged
    /// where contiguous, or `a`'s nonzero bounding box if cheaper once
    /// [`BLOCK_OVERHEAD`] is counted. Zero means exactly zero: the mass
    /// solve keeps the exact zeros of uncoupled fields (its factors have
    /// the mass matrix's block structure), and a numerically tiny entry is
    /// kept, so the operator is `a` exactly.
    fn from_dense(a: &DMatrix<f64>, layout: &[CoordinateBlock]) -> Self {
        let n = a.nrows();
        let rows = ranges(layout);
        let cols: Vec<(usize, usize)> = rows
            .iter()
            .copied()
            .chain(rows.iter().map(|&(s, e)| (s + n, e + n)))
            .collect();
        let nonzero = |(r0, r1): (usize, usize), (c0, c1): (usize, usize)| {
            a.view((r0, c0), (r1 - r0, c1 - c0))
                .iter()
                .any(|v| *v != 0.0)
        };
        // Per row block, runs of consecutive nonzero column blocks (column
        // blocks are contiguous, the `qdot` ones following the `q` ones);
        // consecutive row blocks with the same runs share their blocks.
        let mut stripes: Vec<((usize, usize), Vec<(usize, usize)>)> = Vec::new();
        for &r in &rows {
            let mut runs: Vec<(usize, usize)> = Vec::new();
            for &c in &cols {
                if !nonzero(r, c) {
                    continue;
                }
                match runs.last_mut() {
                    Some(last) if last.1 == c.0 => last.1 = c.1,
                    _ => runs.push(c),
                }
            }
            if runs.is_empty() {
                continue;
            }
            match stripes.last_mut() {
                Some((rr, prev)) if rr.1 == r.0 && *prev == runs => rr.1 = r.1,
                _ => stripes.push((r, runs)),
            }
        }
        if stripes.is_empty() {
            return Self::default();
        }
        let mut count = 0;
        let mut area = 0;
        let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
        for ((ra, rb), runs) in &stripes {
            (r0, r1) = (r0.min(*ra), r1.max(*rb));
            for (ca, cb) in runs {
                (c0, c1) = (c0.min(*ca), c1.max(*cb));
                count += 1;
                area += (rb - ra) * (cb - ca);
            }
        }
        let blocks = if (r1 - r0) * (c1 - c0) <= area + BLOCK_OVERHEAD * (count - 1) {
            vec![block_of(a, r0, r1 - r0, c0, c1 - c0)]
        } else {
            stripes
                .iter()
                .flat_map(|((ra, rb), runs)| {
                    runs.iter()
                        .map(move |(ca, cb)| block_of(a, *ra, rb - ra, *ca, cb - ca))
                })
                .collect()
        };
        BlockMatrix { blocks }
    }

    fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// `out += s * A y` (`out` is `qdd`, length `n`; `y` length `2n`).
    #[inline]
    pub(super) fn gemv(&self, s: f64, y: &[f64], out: &mut [f64]) {
        for b in &self.blocks {
            b.gemv(s, y, out);
        }
    }

    /// `dest += s * A` (`dest` is `n x 2n`).
    pub(super) fn add_to(&self, s: f64, dest: &mut DMatrixViewMut<'_, f64>) {
        for b in &self.blocks {
            dest.view_mut((b.row, b.col), (b.rows, b.cols))
                .zip_apply(&b.view(), |d, v| *d += s * v);
        }
    }

    /// Multiply-adds per application (for tests and diagnostics).
    fn multiply_adds(&self) -> usize {
        self.blocks.iter().map(|b| b.rows * b.cols).sum()
    }
}

/// A length-`n` vector as its nonzero field-block runs.
#[derive(Clone, Debug, Default)]
pub(super) struct BlockVector {
    pieces: Vec<(usize, Box<[f64]>)>,
}

impl BlockVector {
    fn from_dense(c: &DVector<f64>, layout: &[CoordinateBlock]) -> Self {
        let mut runs: Vec<(usize, usize)> = Vec::new();
        for (s, e) in ranges(layout) {
            if c.rows(s, e - s).iter().all(|v| *v == 0.0) {
                continue;
            }
            match runs.last_mut() {
                Some(last) if last.1 == s => last.1 = e,
                _ => runs.push((s, e)),
            }
        }
        let pieces = runs
            .into_iter()
            .map(|(s, e)| (s, c.rows(s, e - s).iter().copied().collect()))
            .collect();
        BlockVector { pieces }
    }

    fn is_empty(&self) -> bool {
        self.pieces.is_empty()
    }

    /// `out += s * c`.
    #[inline]
    pub(super) fn axpy(&self, s: f64, out: &mut [f64]) {
        for (offset, v) in &self.pieces {
            for (o, &c) in out[*offset..*offset + v.len()].iter_mut().zip(v.iter()) {
                *o += s * c;
            }
        }
    }
}

/// One distinct motion monomial and what it multiplies.
#[derive(Clone, Debug)]
pub(super) struct Monomial {
    /// `(signal, derivative, power)`: the monomial is the product of
    /// `values[signal][derivative]^power` (its coefficient is in `a`, `c`).
    factors: Box<[(usize, usize, i32)]>,
    pub(super) a: BlockMatrix,
    pub(super) c: BlockVector,
}

impl Monomial {
    /// The monomial's value for motion values `values[signal][derivative]`
    /// (validated against the signal count at construction).
    #[inline]
    pub(super) fn scalar(&self, values: &[[f64; 2]]) -> f64 {
        let mut s = 1.0;
        for &(signal, derivative, power) in &self.factors {
            let v = values[signal][derivative];
            s *= if power == 1 { v } else { v.powi(power) };
        }
        s
    }
}

/// The assembled right-hand side (see the module documentation).
#[derive(Clone, Debug)]
pub(super) struct Structured {
    pub(super) a0: BlockMatrix,
    pub(super) c0: BlockVector,
    pub(super) monomials: Vec<Monomial>,
    /// Frobenius Gram matrices of the `K` and `G` halves of the operators
    /// `[A_0, A_1, ..]`: `||A_K(t)||_F^2 = s^T gram_k s` with `s = [1, s_1,
    /// ..]`, so that the spectral-radius bound costs scalar work per call.
    pub(super) gram_k: DMatrix<f64>,
    pub(super) gram_g: DMatrix<f64>,
}

/// What a term's matrix multiplies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Slot {
    /// `q` (stiffness-like).
    Q,
    /// `qdot` (gyroscopic, damping).
    Qd,
    /// Nothing (forcing, an `n_row x 1` matrix).
    Forcing,
}

/// The raw `[K | G]` (`n x 2n`) and `F` of one monomial, as assembled.
struct Raw {
    kg: DMatrix<f64>,
    f: DVector<f64>,
}

/// Collects the term table by monomial (raw, before the mass solve).
pub(super) struct Builder {
    n: usize,
    constant: Raw,
    monomials: BTreeMap<Vec<(SignalRef, u32)>, Raw>,
}

impl Builder {
    pub(super) fn new(n: usize) -> Self {
        Builder {
            n,
            constant: Raw {
                kg: DMatrix::zeros(n, 2 * n),
                f: DVector::zeros(n),
            },
            monomials: BTreeMap::new(),
        }
    }

    /// Add `coeff * matrix` at `(row, col)` of the `slot` half for the
    /// monomial with `factors` (empty: the constant part).
    pub(super) fn add(
        &mut self,
        factors: &[(SignalRef, u32)],
        coeff: f64,
        slot: Slot,
        row: usize,
        col: usize,
        matrix: &DMatrix<f64>,
    ) {
        let n = self.n;
        let raw = if factors.is_empty() {
            &mut self.constant
        } else {
            self.monomials
                .entry(factors.to_vec())
                .or_insert_with(|| Raw {
                    kg: DMatrix::zeros(n, 2 * n),
                    f: DVector::zeros(n),
                })
        };
        let (rows, cols) = matrix.shape();
        match slot {
            Slot::Forcing => raw
                .f
                .rows_mut(row, rows)
                .axpy(coeff, &matrix.column(0), 1.0),
            Slot::Q | Slot::Qd => {
                let col = if slot == Slot::Q { col } else { n + col };
                raw.kg
                    .view_mut((row, col), (rows, cols))
                    .zip_apply(matrix, |d, v| *d += coeff * v);
            }
        }
    }

    /// Premultiply by `-M^-1` (operators) and `M^-1` (forcing) with
    /// `solve` (in place, `M^-1 b`), and keep the nonzero blocks.
    pub(super) fn finish(
        self,
        layout: &[CoordinateBlock],
        solve: impl Fn(&mut DMatrix<f64>),
    ) -> Structured {
        let n = self.n;
        let premultiply = |raw: Raw| {
            // One solve for [K | G | F].
            let mut b = DMatrix::zeros(n, 2 * n + 1);
            b.columns_mut(0, 2 * n).copy_from(&raw.kg);
            b.column_mut(2 * n).copy_from(&raw.f);
            solve(&mut b);
            let a = -b.columns(0, 2 * n);
            let c = b.column(2 * n).into_owned();
            let blocks = BlockMatrix::from_dense(&a, layout);
            (a, blocks, BlockVector::from_dense(&c, layout))
        };
        // The dense operators, for the Gram matrices.
        let mut dense = Vec::new();
        let (a0_dense, a0, c0) = premultiply(self.constant);
        dense.push(a0_dense);
        let mut monomials = Vec::new();
        for (factors, raw) in self.monomials {
            let (a_dense, a, c) = premultiply(raw);
            if a.is_empty() && c.is_empty() {
                // The monomial cancelled out across terms.
                continue;
            }
            dense.push(a_dense);
            let factors = factors
                .iter()
                .map(|(s, p)| {
                    (
                        usize::from(s.signal),
                        usize::from(s.derivative),
                        i32::try_from(*p).unwrap_or(i32::MAX),
                    )
                })
                .collect();
            monomials.push(Monomial { factors, a, c });
        }
        let gram = |cols: usize| {
            DMatrix::from_fn(dense.len(), dense.len(), |i, j| {
                dense[i].columns(cols, n).dot(&dense[j].columns(cols, n))
            })
        };
        let (gram_k, gram_g) = (gram(0), gram(n));
        Structured {
            a0,
            c0,
            monomials,
            gram_k,
            gram_g,
        }
    }
}

impl Structured {
    /// `out = c_0 + A_0 y + sum_m s_m (c_m + A_m y)` for motion values
    /// `values`; `out` has length `n`, `y` length `2n`.
    #[inline]
    pub(super) fn qdd(&self, values: &[[f64; 2]], y: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        self.c0.axpy(1.0, out);
        self.a0.gemv(1.0, y, out);
        for m in &self.monomials {
            let s = m.scalar(values);
            // Monomials of signals at rest (most of them, for most motions)
            // cost one product.
            if s == 0.0 {
                continue;
            }
            m.c.axpy(s, out);
            m.a.gemv(s, y, out);
        }
    }

    /// `dest = A_0 + sum_m s_m A_m` (`dest` is `n x 2n`).
    pub(super) fn operator(&self, values: &[[f64; 2]], dest: &mut DMatrixViewMut<'_, f64>) {
        dest.fill(0.0);
        self.a0.add_to(1.0, dest);
        for m in &self.monomials {
            let s = m.scalar(values);
            if s != 0.0 {
                m.a.add_to(s, dest);
            }
        }
    }

    /// Upper bounds on `||M^-1 K(t)||_F` and `||M^-1 G(t)||_F` from the
    /// monomial values `s = [1, s_1, ..]`: the Gram form `sqrt(s^T G s)`
    /// (exact but for rounding, which is bounded and added), capped by the
    /// triangle inequality `sum |s_i| ||A_i||`.
    pub(super) fn norm_bounds(&self, s: &[f64]) -> (f64, f64) {
        let bound = |gram: &DMatrix<f64>| {
            let m = s.len();
            let mut quad = 0.0;
            let mut triangle = 0.0;
            for i in 0..m {
                if s[i] == 0.0 {
                    continue;
                }
                triangle += s[i].abs() * gram[(i, i)].sqrt();
                let mut row = 0.0;
                for j in 0..m {
                    row += gram[(i, j)] * s[j];
                }
                quad += s[i] * row;
            }
            // Rounding of the m^2-term sum, each term bounded by
            // |s_i| |s_j| ||A_i|| ||A_j|| (Cauchy-Schwarz).
            let slack = ((m * m + 4) as f64) * f64::EPSILON * triangle * triangle;
            (quad.max(0.0) + slack).sqrt().min(triangle)
        };
        (bound(&self.gram_k), bound(&self.gram_g))
    }

    /// Multiply-adds of a right-hand side with every monomial nonzero.
    pub(super) fn multiply_adds(&self) -> usize {
        self.a0.multiply_adds()
            + self
                .monomials
                .iter()
                .map(|m| m.a.multiply_adds())
                .sum::<usize>()
    }
}
