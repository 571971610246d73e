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

/// Complex [`lu_factor`]: the matrix is `re + i im`, factored in place in
/// the two real arrays (pivoting on the modulus).
#[cfg_attr(not(feature = "solvers"), allow(dead_code))] // only Radau5 uses complex systems
pub(crate) fn lu_factor_complex<D: Dim>(
    re: &mut OMatrix<f64, D, D>,
    im: &mut OMatrix<f64, D, D>,
    piv: &mut OVector<usize, D>,
) -> bool
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let n = re.nrows();
    for k in 0..n {
        let mut p = k;
        let mut best = re[(k, k)].hypot(im[(k, k)]);
        for i in k + 1..n {
            let v = re[(i, k)].hypot(im[(i, k)]);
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
            re.swap_rows(k, p);
            im.swap_rows(k, p);
        }
        // 1 / d
        let (dr, di) = (re[(k, k)], im[(k, k)]);
        let m = dr * dr + di * di;
        let (ir, ii) = (dr / m, -di / m);
        for i in k + 1..n {
            let (ar, ai) = (re[(i, k)], im[(i, k)]);
            let (lr, li) = (ar * ir - ai * ii, ar * ii + ai * ir);
            re[(i, k)] = lr;
            im[(i, k)] = li;
            if lr != 0.0 || li != 0.0 {
                for j in k + 1..n {
                    let (ur, ui) = (re[(k, j)], im[(k, j)]);
                    re[(i, j)] -= lr * ur - li * ui;
                    im[(i, j)] -= lr * ui + li * ur;
                }
            }
        }
    }
    true
}

/// Solve `(re + i im) x = br + i bi` in place with factors from
/// [`lu_factor_complex`].
#[cfg_attr(not(feature = "solvers"), allow(dead_code))] // only Radau5 uses complex systems
pub(crate) fn lu_solve_complex<D: Dim>(
    re: &OMatrix<f64, D, D>,
    im: &OMatrix<f64, D, D>,
    piv: &OVector<usize, D>,
    br: &mut OVector<f64, D>,
    bi: &mut OVector<f64, D>,
) where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let n = re.nrows();
    for k in 0..n {
        let p = piv[k];
        if p != k {
            br.swap_rows(k, p);
            bi.swap_rows(k, p);
        }
    }
    for i in 0..n {
        let (mut sr, mut si) = (br[i], bi[i]);
        for j in 0..i {
            let (lr, li) = (re[(i, j)], im[(i, j)]);
            sr -= lr * br[j] - li * bi[j];
            si -= lr * bi[j] + li * br[j];
        }
        br[i] = sr;
        bi[i] = si;
    }
    for i in (0..n).rev() {
        let (mut sr, mut si) = (br[i], bi[i]);
        for j in i + 1..n {
            let (ur, ui) = (re[(i, j)], im[(i, j)]);
            sr -= ur * br[j] - ui * bi[j];
            si -= ur * bi[j] + ui * br[j];
        }
        let (dr, di) = (re[(i, i)], im[(i, i)]);
        let m = dr * dr + di * di;
        br[i] = (sr * dr + si * di) / m;
        bi[i] = (si * dr - sr * di) / m;
    }
}
