//! Support for the kernels that `kanegen` generates at build time.
//!
//! - [`include_kernels!`](crate::include_kernels) includes a generated file
//!   from `OUT_DIR`;
//! - `const fn` helpers that turn the literal matrices of a generated file
//!   into the pre-multiplied first-order form at compile time (so `M^-1 K`
//!   costs nothing at run time and the generated file keeps the physical,
//!   auditable integrals as its literals);
//! - [`block`] and [`add_block`], used by kernels whose beam properties are
//!   run-time parameters to place numerically assembled kernels.
//!
//! The `const fn`s work on nalgebra's column-major [`ArrayStorage`] directly:
//! nalgebra's own operations are not `const`.

use nalgebra::{ArrayStorage, SMatrix, SVector};

/// Why a kernel with run-time beam properties could not be constructed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KernelError {
    /// Kernel assembly failed (missing constants, quadrature, ...).
    #[error(transparent)]
    Generic(#[from] crate::generic::GenericError),
    /// The assembled mass matrix cannot be inverted.
    #[error("the mass matrix of the kept coordinates is singular")]
    SingularMass,
    /// A motion names a signal the kernel's model does not have.
    #[error(transparent)]
    UnknownSignal(#[from] crate::motion::UnknownSignal),
}

/// Include the kernels generated under `name` (the `out_name` of the build
/// script's `kanegen::Config`): expands to
/// `include!(concat!(env!("OUT_DIR"), "/", name, ".rs"))`.
///
/// ```ignore
/// mod kernels {
///     kanegen_runtime::include_kernels!("hdv_spin_up");
/// }
/// ```
#[macro_export]
macro_rules! include_kernels {
    ($name:literal) => {
        include!(concat!(env!("OUT_DIR"), "/", $name, ".rs"));
    };
}

/// An `R x C` matrix from its rows (`rows[r][c]`), in a `const` context.
#[must_use]
pub const fn rows<const R: usize, const C: usize>(rows: [[f64; C]; R]) -> SMatrix<f64, R, C> {
    let mut cols = [[0.0; R]; C];
    let mut r = 0;
    while r < R {
        let mut c = 0;
        while c < C {
            cols[c][r] = rows[r][c];
            c += 1;
        }
        r += 1;
    }
    SMatrix::from_array_storage(ArrayStorage(cols))
}

/// A vector from its entries, in a `const` context.
#[must_use]
pub const fn vector<const R: usize>(v: [f64; R]) -> SVector<f64, R> {
    SVector::from_array_storage(ArrayStorage([v]))
}

/// The `R x C` zero matrix, in a `const` context.
#[must_use]
pub const fn zeros<const R: usize, const C: usize>() -> SMatrix<f64, R, C> {
    SMatrix::from_array_storage(ArrayStorage([[0.0; R]; C]))
}

/// The inverse of `m` by Gauss-Jordan elimination with partial pivoting,
/// in a `const` context (a singular mass matrix is a compile-time error).
///
/// # Panics
/// If `m` is singular to working precision.
#[must_use]
pub const fn inverse<const R: usize>(m: &SMatrix<f64, R, R>) -> SMatrix<f64, R, R> {
    // a[c][r]: column-major working copy; inv starts as the identity.
    let mut a = m.data.0;
    let mut inv = [[0.0; R]; R];
    let mut k = 0;
    while k < R {
        inv[k][k] = 1.0;
        k += 1;
    }
    let mut scale = 0.0;
    let mut c = 0;
    while c < R {
        let mut r = 0;
        while r < R {
            if a[c][r].abs() > scale {
                scale = a[c][r].abs();
            }
            r += 1;
        }
        c += 1;
    }
    let mut k = 0;
    while k < R {
        // Pivot: largest entry of column k at or below row k.
        let mut p = k;
        let mut r = k + 1;
        while r < R {
            if a[k][r].abs() > a[k][p].abs() {
                p = r;
            }
            r += 1;
        }
        assert!(
            a[k][p].abs() > scale * 1e-14,
            "kanegen: singular mass matrix"
        );
        if p != k {
            let mut c = 0;
            while c < R {
                let t = a[c][k];
                a[c][k] = a[c][p];
                a[c][p] = t;
                let t = inv[c][k];
                inv[c][k] = inv[c][p];
                inv[c][p] = t;
                c += 1;
            }
        }
        let d = a[k][k];
        let mut c = 0;
        while c < R {
            a[c][k] /= d;
            inv[c][k] /= d;
            c += 1;
        }
        let mut r = 0;
        while r < R {
            if r != k {
                let f = a[k][r];
                if f != 0.0 {
                    let mut c = 0;
                    while c < R {
                        a[c][r] -= f * a[c][k];
                        inv[c][r] -= f * inv[c][k];
                        c += 1;
                    }
                }
            }
            r += 1;
        }
        k += 1;
    }
    SMatrix::from_array_storage(ArrayStorage(inv))
}

/// `minv * x` for a matrix `x`, in a `const` context.
#[must_use]
pub const fn mul<const R: usize, const C: usize>(
    minv: &SMatrix<f64, R, R>,
    x: &SMatrix<f64, R, C>,
) -> SMatrix<f64, R, C> {
    let a = &minv.data.0;
    let b = &x.data.0;
    let mut out = [[0.0; R]; C];
    let mut c = 0;
    while c < C {
        let mut r = 0;
        while r < R {
            let mut s = 0.0;
            let mut k = 0;
            while k < R {
                s += a[k][r] * b[c][k];
                k += 1;
            }
            out[c][r] = s;
            r += 1;
        }
        c += 1;
    }
    SMatrix::from_array_storage(ArrayStorage(out))
}

/// The lower block rows of the first-order system matrix, `-M^-1 [K G]`
/// (`C = 2 R`), from `M^-1` and the optional stiffness `K` and
/// velocity-coupling `G` parts, in a `const` context.
///
/// # Panics
/// If `C != 2 R` (a generator bug, caught at compile time).
#[must_use]
pub const fn first_order_rows<const R: usize, const C: usize>(
    minv: &SMatrix<f64, R, R>,
    k: Option<&SMatrix<f64, R, R>>,
    g: Option<&SMatrix<f64, R, R>>,
) -> SMatrix<f64, R, C> {
    assert!(C == 2 * R, "kanegen: first-order rows must be R x 2R");
    let mut out = [[0.0; R]; C];
    let mut half = 0;
    while half < 2 {
        let part = if half == 0 { k } else { g };
        if let Some(p) = part {
            let prod = mul(minv, p);
            let mut c = 0;
            while c < R {
                let mut r = 0;
                while r < R {
                    out[half * R + c][r] = -prod.data.0[c][r];
                    r += 1;
                }
                c += 1;
            }
        }
        half += 1;
    }
    SMatrix::from_array_storage(ArrayStorage(out))
}

/// `M^-1 f`, in a `const` context.
#[must_use]
pub const fn premultiplied<const R: usize>(
    minv: &SMatrix<f64, R, R>,
    f: &SVector<f64, R>,
) -> SVector<f64, R> {
    mul(minv, f)
}

/// The whole first-order system matrix `[[0, I], [a]]` (`C = 2 R`) from its
/// lower block rows `a`, in a `const` context.
///
/// # Panics
/// If `C != 2 R`.
#[must_use]
pub const fn first_order_system<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
) -> SMatrix<f64, C, C> {
    assert!(C == 2 * R, "kanegen: first-order rows must be R x 2R");
    let mut out = [[0.0; C]; C];
    let mut k = 0;
    while k < R {
        out[R + k][k] = 1.0;
        k += 1;
    }
    let mut c = 0;
    while c < C {
        let mut r = 0;
        while r < R {
            out[c][R + r] = a.data.0[c][r];
            r += 1;
        }
        c += 1;
    }
    SMatrix::from_array_storage(ArrayStorage(out))
}

/// The first-order offset `[0; b]` (`C = 2 R`) from `b = M^-1 F`, in a
/// `const` context.
///
/// # Panics
/// If `C != 2 R`.
#[must_use]
pub const fn first_order_offset<const R: usize, const C: usize>(
    b: &SVector<f64, R>,
) -> SVector<f64, C> {
    assert!(
        C == 2 * R,
        "kanegen: first-order offset must have 2R entries"
    );
    let mut out = [0.0; C];
    let mut r = 0;
    while r < R {
        out[R + r] = b.data.0[0][r];
        r += 1;
    }
    SVector::from_array_storage(ArrayStorage([out]))
}

/// A fixed-size copy of a dynamically sized kernel matrix (rows `0..R`,
/// columns `0..C`), for kernels assembled at construction.
///
/// # Panics
/// If `m` is smaller than `R x C`.
#[must_use]
pub fn block<const R: usize, const C: usize>(m: &nalgebra::DMatrix<f64>) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|r, c| m[(r, c)])
}

/// `out[row.., col..] += coeff * m`, for kernels assembled at construction.
///
/// # Panics
/// If the block does not fit.
pub fn add_block<const R: usize, const C: usize>(
    out: &mut SMatrix<f64, R, C>,
    row: usize,
    col: usize,
    coeff: f64,
    m: &nalgebra::DMatrix<f64>,
) {
    for c in 0..m.ncols() {
        for r in 0..m.nrows() {
            out[(row + r, col + c)] += coeff * m[(r, c)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const M: SMatrix<f64, 2, 2> = rows([[2.0, 1.0], [1.0, 3.0]]);
    const MINV: SMatrix<f64, 2, 2> = inverse(&M);
    const K: SMatrix<f64, 2, 2> = rows([[4.0, 0.0], [0.0, 5.0]]);
    const A: SMatrix<f64, 2, 4> = first_order_rows(&MINV, Some(&K), None);
    const F: SVector<f64, 2> = vector([1.0, -1.0]);
    const B: SVector<f64, 2> = premultiplied(&MINV, &F);
    const SYS: SMatrix<f64, 4, 4> = first_order_system(&A);
    const OFF: SVector<f64, 4> = first_order_offset(&B);

    #[test]
    fn const_helpers_match_nalgebra() {
        let minv = M.try_inverse().unwrap();
        assert!((MINV - minv).norm() < 1e-15);
        let a = -(minv * K);
        assert!((A.fixed_view::<2, 2>(0, 0) - a).norm() < 1e-14);
        assert_eq!(A.fixed_view::<2, 2>(0, 2), SMatrix::<f64, 2, 2>::zeros());
        assert!((B - minv * F).norm() < 1e-15);
        assert_eq!(SYS[(0, 2)], 1.0);
        assert_eq!(SYS[(2, 0)], A[(0, 0)]);
        assert_eq!(OFF[3], B[1]);
        let p = rows([[0.0, 1.0], [1.0, 0.0]]);
        assert_eq!(inverse(&p), p);
    }
}
