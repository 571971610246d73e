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
//! when the blocks are so small that per-block overhead would dominate;
//! systems of at most [`SMALL_N`] coordinates use dense operators with
//! fixed-size loops instead. A monomial of a signal at rest is skipped by a
//! bit test, before any arithmetic (most monomials, for most motions). All
//! coefficients live in one array, in evaluation order.
//!
//! Extension point: a monomial is "a scalar from the motion times a linear
//! operator on the state". State-dependent terms (products of state
//! variables) would add, per monomial, an operator on `y ⊗ y` applied the
//! same way (the grouping by monomial and the block structure carry over),
//! a Jacobian contribution from the product rule at the current state, and
//! a state-dependent term in the spectral-radius bound, which today sees
//! only the linear operators.

use super::CoordinateBlock;
use crate::ir::SignalRef;
use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};
use std::collections::BTreeMap;
use std::ops::Range;

/// What applying one more block costs, in multiply-adds: slicing, loop
/// setup and the partial last vector of a short column. It decides
/// between a dense bounding box and separate field blocks, which only
/// differ for small blocks (1 or 2 modes per field).
const BLOCK_OVERHEAD: usize = 8;

/// A dense block of an `n x 2n` operator: rows `rows` of `qdd`, columns
/// `cols` of `y`, stored column-major at `data` of [`Structured::data`]
/// (ranges rather than offsets and counts: slicing is then two compares).
#[derive(Clone, Debug)]
struct Block {
    rows: Range<usize>,
    cols: Range<usize>,
    data: Range<usize>,
}

/// A run of a forcing vector: `qdd[rows] += s * data[data]`.
#[derive(Clone, Debug)]
struct Piece {
    rows: Range<usize>,
    data: Range<usize>,
}

/// Which blocks and pieces make up one operator and its forcing.
#[derive(Clone, Debug, Default)]
struct Span {
    blocks: Range<usize>,
    pieces: Range<usize>,
}

/// A half-open index range as a pair (compared and merged by value).
type Span2 = (usize, usize);

/// Half-open index ranges of the field blocks of `q`.
fn ranges(layout: &[CoordinateBlock]) -> Vec<(usize, usize)> {
    layout
        .iter()
        .map(|b| (b.offset, b.offset + b.count))
        .collect()
}

/// The `(row range, column range)` blocks that cover the nonzeros of `a`
/// (`n x 2n`): its structurally nonzero field blocks, merged where
/// contiguous, or its nonzero bounding box if that is cheaper once
/// [`BLOCK_OVERHEAD`] is counted. Zero means exactly zero: the mass solve
/// keeps the exact zeros of uncoupled fields (its factors have the mass
/// matrix's block structure), and a numerically tiny entry is kept, so the
/// blocks represent `a` exactly.
fn block_cover(a: &DMatrix<f64>, layout: &[CoordinateBlock]) -> Vec<(Range<usize>, Range<usize>)> {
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
    let mut stripes: Vec<(Span2, Vec<Span2>)> = Vec::new();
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
        return Vec::new();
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
    if (r1 - r0) * (c1 - c0) <= area + BLOCK_OVERHEAD * (count - 1) {
        return vec![(r0..r1, c0..c1)];
    }
    stripes
        .iter()
        .flat_map(|((ra, rb), runs)| runs.iter().map(move |(ca, cb)| (*ra..*rb, *ca..*cb)))
        .collect()
}

/// The nonzero field-block runs of a length-`n` vector.
fn piece_cover(c: &DVector<f64>, layout: &[CoordinateBlock]) -> Vec<Range<usize>> {
    let mut runs: Vec<Range<usize>> = Vec::new();
    for (s, e) in ranges(layout) {
        if c.rows(s, e - s).iter().all(|v| *v == 0.0) {
            continue;
        }
        match runs.last_mut() {
            Some(last) if last.end == s => last.end = e,
            _ => runs.push(s..e),
        }
    }
    runs
}

/// Signal factors (with multiplicity) a monomial evaluates without a loop.
const SHORT_DEGREE: usize = 4;

/// Where `values[signal][derivative]` sits in the flattened padded motion
/// values `ext = [1, 1, w_0, dw_0, w_1, ..]` (entry 0 is the constant `1`).
pub(super) fn padded_index(signal: usize, derivative: usize) -> usize {
    2 * (signal + 1) + derivative
}

/// One distinct motion monomial and what it multiplies.
///
/// Its value is a product of [`SHORT_DEGREE`] entries of the padded motion
/// values (see [`padded_index`]), the factors repeated by their power and
/// padded with the constant entry 0: the shipped models' monomials (degree
/// at most 2) cost three multiplications, no branch, no `powi`. Higher
/// degrees continue in `long`.
#[derive(Clone, Debug)]
struct Monomial {
    short: [usize; SHORT_DEGREE],
    /// `(padded index, power)` beyond the first [`SHORT_DEGREE`] factors.
    long: Box<[(usize, i32)]>,
    span: Span,
}

impl Monomial {
    /// The monomial, and its mask: bit `i` set if it has the factor
    /// `ext[i]`, `i < 64` (it is zero if any of those is: the common case,
    /// skipped without touching its coefficients).
    fn new(factors: &[(SignalRef, u32)], span: Span) -> (Self, u64) {
        let mut short = [0; SHORT_DEGREE];
        let mut used = 0;
        let mut long = Vec::new();
        let mut mask = 0u64;
        for (s, p) in factors {
            let index = padded_index(usize::from(s.signal), usize::from(s.derivative));
            if index < 64 {
                mask |= 1 << index;
            }
            let mut p = *p;
            while p > 0 && used < SHORT_DEGREE {
                short[used] = index;
                used += 1;
                p -= 1;
            }
            if p > 0 {
                long.push((index, i32::try_from(p).unwrap_or(i32::MAX)));
            }
        }
        let monomial = Monomial {
            short,
            long: long.into_boxed_slice(),
            span,
        };
        (monomial, mask)
    }

    /// The monomial's value for the padded motion values `ext` (indices
    /// validated against the signal count at construction).
    #[inline(always)]
    fn scalar(&self, ext: &[f64]) -> f64 {
        let [i, j, k, l] = self.short;
        let mut s = (ext[i] * ext[j]) * (ext[k] * ext[l]);
        for &(index, power) in &self.long {
            s *= ext[index].powi(power);
        }
        s
    }
}

/// Bit `i` set if `ext[i] != 0`, for `i < 64` (higher bits clear: the
/// monomials' masks never test them, see [`Monomial::new`]).
#[inline]
fn nonzero_mask(ext: &[f64]) -> u64 {
    let mut mask = 0;
    for (i, v) in ext.iter().take(64).enumerate() {
        mask |= u64::from(*v != 0.0) << i;
    }
    mask
}

/// Up to this many coordinates, the right-hand side applies every operator
/// densely with fixed-size loops (one code path per size): for such small
/// systems the per-block bookkeeping costs more than the zeros it skips.
const SMALL_N: usize = 4;

/// `acc += s * (K q + G qd + c)` for one small dense operator; `parts`
/// says which of `K`, `G`, `c` are nonzero (bits 0, 1, 2).
#[inline(always)]
fn small_apply<const N: usize>(
    acc: &mut [f64; N],
    s: f64,
    parts: u8,
    (k, g, c): (&[[f64; N]; N], &[[f64; N]; N], &[f64; N]),
    q: &[f64; N],
    qd: &[f64; N],
) {
    for (bit, a, x) in [(1, k, q), (2, g, qd)] {
        if parts & bit != 0 {
            for j in 0..N {
                let sx = s * x[j];
                for i in 0..N {
                    acc[i] += a[j][i] * sx;
                }
            }
        }
    }
    if parts & 4 != 0 {
        for i in 0..N {
            acc[i] += s * c[i];
        }
    }
}

/// Rows a block product accumulates in registers at a time.
const ROW_CHUNK: usize = 8;

/// `o += s * A x` for the column-major `A` (`o.len()` rows, `x.len()`
/// columns, `a.len() == rows * cols`; a forcing piece is one column with
/// `x = [1]`). Up to [`ROW_CHUNK`] rows at a time, each chunk a fixed-size
/// loop over the columns that keeps its partial sums in registers (the
/// dynamic-length iterator form spends most of a small block's time on
/// loop setup and remainders). Each entry still sums its products in
/// column order.
#[inline]
fn block_gemv(a: &[f64], s: f64, x: &[f64], o: &mut [f64]) {
    let rows = o.len();
    match rows {
        0 => {}
        1 => rows_gemv::<1>(a, rows, s, x, o),
        2 => rows_gemv::<2>(a, rows, s, x, o),
        3 => rows_gemv::<3>(a, rows, s, x, o),
        4 => rows_gemv::<4>(a, rows, s, x, o),
        5 => rows_gemv::<5>(a, rows, s, x, o),
        6 => rows_gemv::<6>(a, rows, s, x, o),
        7 => rows_gemv::<7>(a, rows, s, x, o),
        8 => rows_gemv::<8>(a, rows, s, x, o),
        _ => {
            let mut i0 = 0;
            while i0 < rows {
                let (a, o) = (&a[i0..], &mut o[i0..]);
                match rows - i0 {
                    1 => rows_gemv::<1>(a, rows, s, x, o),
                    2 => rows_gemv::<2>(a, rows, s, x, o),
                    3 => rows_gemv::<3>(a, rows, s, x, o),
                    4 => rows_gemv::<4>(a, rows, s, x, o),
                    5 => rows_gemv::<5>(a, rows, s, x, o),
                    6 => rows_gemv::<6>(a, rows, s, x, o),
                    7 => rows_gemv::<7>(a, rows, s, x, o),
                    _ => rows_gemv::<ROW_CHUNK>(a, rows, s, x, o),
                }
                i0 += ROW_CHUNK;
            }
        }
    }
}

/// `o[..R] += s * A[..R, :] x` with `a` starting at the chunk's first row
/// and columns `stride` apart.
#[inline(always)]
fn rows_gemv<const R: usize>(a: &[f64], stride: usize, s: f64, x: &[f64], o: &mut [f64]) {
    let Some(o) = o.first_chunk_mut::<R>() else {
        return;
    };
    let mut acc = *o;
    let mut start = 0;
    for &xj in x {
        // Each column's chunk starts `stride` after the previous one; the
        // last ends the block's data.
        let Some(column) = a.get(start..start + R) else {
            break;
        };
        let sx = s * xj;
        for i in 0..R {
            acc[i] += column[i] * sx;
        }
        start += stride;
    }
    *o = acc;
}

/// The assembled right-hand side (see the module documentation).
#[derive(Clone, Debug)]
pub(super) struct Structured {
    /// Every block's and piece's coefficients, in evaluation order.
    data: Box<[f64]>,
    blocks: Box<[Block]>,
    pieces: Box<[Piece]>,
    constant: Span,
    monomials: Box<[Monomial]>,
    /// Each monomial's mask ([`Monomial::new`]), scanned first.
    masks: Box<[u64]>,
    /// Systems of at most [`SMALL_N`] coordinates: every operator dense,
    /// its `K` and `G` halves (`n x n` each, column-major) in `small_a`
    /// and its forcing in `small_c`, constant part first; which of the
    /// three are nonzero in `small_parts` (bits 0, 1, 2). Empty otherwise.
    small_a: Box<[f64]>,
    small_c: Box<[f64]>,
    small_parts: Box<[u8]>,
    /// Frobenius Gram matrices of the `K` and `G` halves of the operators
    /// `[A_0, A_1, ..]`: `||A_K(t)||_F^2 = s^T gram_k s` with `s = [1, s_1,
    /// ..]`, so that the spectral-radius bound costs scalar work per call.
    gram_k: DMatrix<f64>,
    gram_g: DMatrix<f64>,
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
        let mut data = Vec::new();
        let mut blocks = Vec::new();
        let mut pieces = Vec::new();
        // The dense operators and forcings, for the Gram matrices and the
        // small-system form.
        let mut dense = Vec::new();
        let mut forcings = Vec::new();
        let mut pack = |raw: Raw| -> Option<(Span, DMatrix<f64>, DVector<f64>)> {
            // One solve for [K | G | F].
            let mut b = DMatrix::zeros(n, 2 * n + 1);
            b.columns_mut(0, 2 * n).copy_from(&raw.kg);
            b.column_mut(2 * n).copy_from(&raw.f);
            solve(&mut b);
            let a = -b.columns(0, 2 * n);
            let c = b.column(2 * n).into_owned();
            let block_ranges = block_cover(&a, layout);
            let piece_ranges = piece_cover(&c, layout);
            if block_ranges.is_empty() && piece_ranges.is_empty() {
                return None;
            }
            let span = Span {
                blocks: blocks.len()..blocks.len() + block_ranges.len(),
                pieces: pieces.len()..pieces.len() + piece_ranges.len(),
            };
            for (r, c) in block_ranges {
                let start = data.len();
                data.extend(a.view((r.start, c.start), (r.len(), c.len())).iter());
                blocks.push(Block {
                    rows: r,
                    cols: c,
                    data: start..data.len(),
                });
            }
            for r in piece_ranges {
                let start = data.len();
                data.extend(c.rows(r.start, r.len()).iter());
                pieces.push(Piece {
                    rows: r,
                    data: start..data.len(),
                });
            }
            Some((span, a, c))
        };
        let constant = match pack(self.constant) {
            Some((span, a, c)) => {
                dense.push(a);
                forcings.push(c);
                span
            }
            None => {
                // Keep the first row (Gram) and operator (small form) for
                // the constant part.
                dense.push(DMatrix::zeros(n, 2 * n));
                forcings.push(DVector::zeros(n));
                Span::default()
            }
        };
        let mut monomials = Vec::new();
        let mut masks = Vec::new();
        for (factors, raw) in self.monomials {
            // None: the monomial cancelled out across terms.
            if let Some((span, a, c)) = pack(raw) {
                dense.push(a);
                forcings.push(c);
                let (monomial, mask) = Monomial::new(&factors, span);
                monomials.push(monomial);
                masks.push(mask);
            }
        }
        let (mut small_a, mut small_c, mut small_parts) = (Vec::new(), Vec::new(), Vec::new());
        if n <= SMALL_N {
            for (a, c) in dense.iter().zip(&forcings) {
                let nonzero = |v: &[f64]| u8::from(v.iter().any(|x| *x != 0.0));
                let (k, g) = a.as_slice().split_at(n * n);
                small_parts.push(nonzero(k) | nonzero(g) << 1 | nonzero(c.as_slice()) << 2);
                small_a.extend(a.iter());
                small_c.extend(c.iter());
            }
        }
        let gram = |cols: usize| {
            DMatrix::from_fn(dense.len(), dense.len(), |i, j| {
                dense[i].columns(cols, n).dot(&dense[j].columns(cols, n))
            })
        };
        let (gram_k, gram_g) = (gram(0), gram(n));
        Structured {
            data: data.into_boxed_slice(),
            blocks: blocks.into_boxed_slice(),
            pieces: pieces.into_boxed_slice(),
            constant,
            monomials: monomials.into_boxed_slice(),
            masks: masks.into_boxed_slice(),
            small_a: small_a.into_boxed_slice(),
            small_c: small_c.into_boxed_slice(),
            small_parts: small_parts.into_boxed_slice(),
            gram_k,
            gram_g,
        }
    }
}

impl Structured {
    /// `out += s * (c + A y)` for one operator and forcing.
    #[inline]
    fn apply(&self, span: &Span, s: f64, y: &[f64], out: &mut [f64]) {
        for p in &self.pieces[span.pieces.clone()] {
            block_gemv(
                &self.data[p.data.clone()],
                s,
                &[1.0],
                &mut out[p.rows.clone()],
            );
        }
        for b in &self.blocks[span.blocks.clone()] {
            block_gemv(
                &self.data[b.data.clone()],
                s,
                &y[b.cols.clone()],
                &mut out[b.rows.clone()],
            );
        }
    }

    /// `dest += s * A` for one operator (`dest` is `n x 2n`).
    fn add_operator(&self, span: &Span, s: f64, dest: &mut DMatrixViewMut<'_, f64>) {
        for b in &self.blocks[span.blocks.clone()] {
            let a = &self.data[b.data.clone()];
            let (rows, cols) = (b.rows.len(), b.cols.len());
            dest.view_mut((b.rows.start, b.cols.start), (rows, cols))
                .zip_apply(&DMatrixView::from_slice(a, rows, cols), |d, v| {
                    *d += s * v;
                });
        }
    }

    /// Number of distinct motion monomials.
    pub(super) fn monomial_count(&self) -> usize {
        self.monomials.len()
    }

    /// `out = c_0 + A_0 y + sum_m s_m (c_m + A_m y)` for the flattened
    /// padded motion values `ext`; `out` has length `n`, `y` length `2n`.
    #[inline]
    pub(super) fn qdd(&self, ext: &[f64], y: &[f64], out: &mut [f64]) {
        if !self.small_parts.is_empty() {
            match out.len() {
                1 => return self.qdd_small::<1>(ext, y, out),
                2 => return self.qdd_small::<2>(ext, y, out),
                3 => return self.qdd_small::<3>(ext, y, out),
                4 => return self.qdd_small::<4>(ext, y, out),
                _ => {}
            }
        }
        out.fill(0.0);
        self.apply(&self.constant, 1.0, y, out);
        let nonzero = nonzero_mask(ext);
        for (m, &mask) in self.masks.iter().enumerate() {
            if mask & !nonzero != 0 {
                continue;
            }
            let Some(m) = self.monomials.get(m) else {
                continue;
            };
            let s = m.scalar(ext);
            if s != 0.0 {
                self.apply(&m.span, s, y, out);
            }
        }
    }

    /// [`Structured::qdd`] for `n == N <= SMALL_N`: dense operators,
    /// fixed-size loops (fully unrolled), partial sums in registers.
    #[inline(always)]
    fn qdd_small<const N: usize>(&self, ext: &[f64], y: &[f64], out: &mut [f64]) {
        let halves = self.small_a.as_chunks::<N>().0.as_chunks::<N>().0;
        let forcings = self.small_c.as_chunks::<N>().0;
        let (Some(q), Some(qd), Some(out)) = (
            y.first_chunk::<N>(),
            y.get(N..).and_then(<[f64]>::first_chunk::<N>),
            out.first_chunk_mut::<N>(),
        ) else {
            return;
        };
        let (Some(k0), Some(g0), Some(c0)) = (halves.first(), halves.get(1), forcings.first())
        else {
            return;
        };
        let mut acc = [0.0; N];
        let parts0 = self.small_parts.first().copied().unwrap_or(0);
        small_apply(&mut acc, 1.0, parts0, (k0, g0, c0), q, qd);
        let nonzero = nonzero_mask(ext);
        for (m, &mask) in self.masks.iter().enumerate() {
            if mask & !nonzero != 0 {
                continue;
            }
            let (Some(monomial), Some(k), Some(g), Some(c), Some(&parts)) = (
                self.monomials.get(m),
                halves.get(2 * m + 2),
                halves.get(2 * m + 3),
                forcings.get(m + 1),
                self.small_parts.get(m + 1),
            ) else {
                continue;
            };
            let s = monomial.scalar(ext);
            if s != 0.0 {
                small_apply(&mut acc, s, parts, (k, g, c), q, qd);
            }
        }
        *out = acc;
    }

    /// `dest = A_0 + sum_m s_m A_m` (`dest` is `n x 2n`).
    pub(super) fn operator(&self, ext: &[f64], dest: &mut DMatrixViewMut<'_, f64>) {
        dest.fill(0.0);
        self.add_operator(&self.constant, 1.0, dest);
        for m in &self.monomials {
            let s = m.scalar(ext);
            if s != 0.0 {
                self.add_operator(&m.span, s, dest);
            }
        }
    }

    /// `s = [1, s_1, ..]`: the monomials' values (`s` has length
    /// `1 + monomial_count()`).
    pub(super) fn monomial_values(&self, ext: &[f64], s: &mut [f64]) {
        s[0] = 1.0;
        for (si, m) in s[1..].iter_mut().zip(self.monomials.iter()) {
            *si = m.scalar(ext);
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
        let blocks: usize = self.blocks.iter().map(|b| b.data.len()).sum();
        blocks + self.pieces.iter().map(|p| p.data.len()).sum::<usize>()
    }
}
