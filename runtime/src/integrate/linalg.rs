//! In-place LU factorization with partial pivoting on nalgebra storage.
//!
//! Hand-written (30 lines) rather than nalgebra's `LU`, whose
//! `DimMin` bounds would spread to every integrator signature; this works on
//! any `OMatrix<f64, D, D>` with no allocation.

use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, allocator::Allocator};

/// Factor `a` in place (`L` unit lower, `U` upper, row swaps in `piv`).
/// `false` if a pivot is zero or not finite (singular).
pub(crate) fn lu_factor<D: Dim>(a: &mut OMatrix<f64, D, D>, piv: &mut OVector<usize, D>) -> bool
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let n = a.nrows();
    for k in 0..n {
        let mut p = k;
        let mut best = a[(k, k)].abs();
        for i in k + 1..n {
            let v = a[(i, k)].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        piv[k] = p;
        if !(best > 0.0 && best.is_finite()) {
            return false;
        }
        if p != k {
            a.swap_rows(k, p);
        }
        let d = a[(k, k)];
        for i in k + 1..n {
            let l = a[(i, k)] / d;
            a[(i, k)] = l;
            if l != 0.0 {
                for j in k + 1..n {
                    let u = a[(k, j)];
                    a[(i, j)] -= l * u;
                }
            }
        }
    }
    true
}

/// Solve `A x = b` in place (`b` becomes `x`) with factors from [`lu_factor`].
pub(crate) fn lu_solve<D: Dim>(
    lu: &OMatrix<f64, D, D>,
    piv: &OVector<usize, D>,
    b: &mut OVector<f64, D>,
) where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let n = lu.nrows();
    for k in 0..n {
        let p = piv[k];
        if p != k {
            b.swap_rows(k, p);
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for j in 0..i {
            s -= lu[(i, j)] * b[j];
        }
        b[i] = s;
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for j in i + 1..n {
            s -= lu[(i, j)] * b[j];
        }
        b[i] = s / lu[(i, i)];
    }
}
