//! Solving with a banded matrix by LU without pivoting.
//!
//! Hand-written because nalgebra (the workspace's linear algebra) has no
//! banded factorization, and the dense one costs `n^3/3` per Newton
//! iteration where the band costs `n b^2` (b = 7 here): at 32 elements that
//! is the difference between half a minute and a second per run. The
//! Newton matrix of the beam is dominated by its symmetric positive definite
//! mass and stiffness part, for which elimination without pivoting is
//! stable; a pivot that nonetheless comes out tiny makes [`solve`] fall
//! back to nalgebra's dense LU with partial pivoting.

use nalgebra::{DMatrix, DVector};

/// Solve `a x = b`, `a` being zero outside `|i - j| <= half_band`.
/// `None` if the matrix is singular.
#[must_use]
pub fn solve(a: &DMatrix<f64>, half_band: usize, b: &DVector<f64>) -> Option<DVector<f64>> {
    let n = a.nrows();
    let w = half_band;
    let width = 2 * w + 1;
    // Row i, column j stored at band[i * width + (j + w - i)].
    let mut band = vec![0.0; n * width];
    let at = |i: usize, j: usize| i * width + (j + w - i);
    let mut scale = 0.0_f64;
    for i in 0..n {
        for j in i.saturating_sub(w)..(i + w + 1).min(n) {
            band[at(i, j)] = a[(i, j)];
        }
        scale = scale.max(a[(i, i)].abs());
    }
    let mut x = b.clone();
    for k in 0..n {
        let pivot = band[at(k, k)];
        if pivot.abs() <= 1e-13 * scale || !pivot.is_finite() {
            return a.clone().lu().solve(b);
        }
        for i in (k + 1)..(k + w + 1).min(n) {
            let f = band[at(i, k)] / pivot;
            if f == 0.0 {
                continue;
            }
            band[at(i, k)] = f;
            for j in (k + 1)..(k + w + 1).min(n) {
                band[at(i, j)] -= f * band[at(k, j)];
            }
            x[i] -= f * x[k];
        }
    }
    for k in (0..n).rev() {
        let mut s = x[k];
        for j in (k + 1)..(k + w + 1).min(n) {
            s -= band[at(k, j)] * x[j];
        }
        x[k] = s / band[at(k, k)];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against nalgebra's dense LU on a banded, non-symmetric, diagonally
    /// dominant matrix: the two agree to 1e-12 relative (both are backward
    /// stable here; the condition number is about 10).
    #[test]
    fn agrees_with_dense_lu() {
        let (n, w) = (23, 3);
        let a = DMatrix::from_fn(n, n, |i, j| {
            let d = i.abs_diff(j);
            if d > w {
                0.0
            } else if d == 0 {
                10.0 + i as f64 * 0.1
            } else {
                ((i * 7 + j * 3) % 5) as f64 * 0.3 - 0.6
            }
        });
        let b = DVector::from_fn(n, |i, _| (i as f64).sin());
        let ours = solve(&a, w, &b).unwrap();
        let dense = a.clone().lu().solve(&b).unwrap();
        assert!(
            (&ours - &dense).amax() < 1e-12 * dense.amax(),
            "{}",
            (&ours - &dense).amax()
        );
    }

    /// A zero leading pivot falls back to pivoting instead of failing.
    #[test]
    fn zero_pivot_falls_back() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        let b = DVector::from_vec(vec![2.0, 3.0]);
        let x = solve(&a, 1, &b).unwrap();
        assert_eq!((x[0], x[1]), (3.0, 2.0));
    }
}
