//! Modal damping: a field's damping matrix from a damping ratio in the
//! field's own elastic modes.
//!
//! For a field with mass block `M` and elastic stiffness block `K` (the
//! constant stiffness terms, not the motion-dependent corrections), the
//! modes are the generalized eigenvectors `K phi_k = omega_k^2 M phi_k`,
//! normalized to `Phi^T M Phi = I`. Modal damping with ratio `zeta` is
//!
//! ```text
//! C = M Phi diag(2 zeta omega_k) Phi^T M,
//! ```
//!
//! so that `Phi^T C Phi = diag(2 zeta omega_k)`: each mode, alone, decays as
//! `exp(-zeta omega_k t)`. With `M = L L^T` (Cholesky) and `A = L^-1 K L^-T`
//! (symmetric, eigenvalues `omega_k^2`), `Phi = L^-T V` for the orthonormal
//! eigenvectors `V` of `A`, hence `C = 2 zeta L sqrt(A) L^T`: the issue's
//! `C = 2 zeta sqrt(K) sqrt(M)` written symmetrically. It is computed that
//! way (nalgebra's Cholesky and symmetric eigensolver) rather than by a
//! general generalized eigensolver, which would lose the symmetry.

use nalgebra::DMatrix;

/// Relative asymmetry above which a block is refused: the quadrature gives
/// symmetric kernels to about `1e-13` relative, a description's own
/// asymmetry is far larger.
const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// The modal damping matrix `C = 2 zeta L sqrt(L^-1 K L^-T) L^T` of one
/// field (see the module documentation): `mass` and `stiffness` are the
/// field's diagonal blocks of the mass matrix and of the elastic stiffness.
///
/// # Errors
/// A message saying what is wrong: blocks of different or non-square
/// shapes, a non-finite or negative ratio, a block that is not symmetric, a
/// mass block that is not positive definite, or an elastic stiffness with a
/// negative eigenvalue (no real frequency to damp).
pub fn modal_damping(
    mass: &DMatrix<f64>,
    stiffness: &DMatrix<f64>,
    zeta: f64,
) -> Result<DMatrix<f64>, String> {
    let n = mass.nrows();
    if mass.shape() != (n, n) || stiffness.shape() != (n, n) {
        return Err(format!(
            "the mass block is {:?} and the stiffness block {:?}; both must be square and alike",
            mass.shape(),
            stiffness.shape()
        ));
    }
    if !(zeta.is_finite() && zeta >= 0.0) {
        return Err(format!(
            "the damping ratio {zeta} is not a finite number >= 0"
        ));
    }
    if n == 0 || zeta == 0.0 {
        return Ok(DMatrix::zeros(n, n));
    }
    let symmetric = |a: &DMatrix<f64>, what: &str| -> Result<DMatrix<f64>, String> {
        let scale = a.amax();
        if !scale.is_finite() {
            return Err(format!("the {what} block has a non-finite entry"));
        }
        let asym = (a - a.transpose()).amax();
        if asym > SYMMETRY_TOLERANCE * scale {
            return Err(format!(
                "the {what} block is not symmetric (asymmetry {asym:e} of {scale:e}), so it has no modes to damp"
            ));
        }
        Ok((a + a.transpose()) * 0.5)
    };
    let m = symmetric(mass, "mass")?;
    let k = symmetric(stiffness, "elastic stiffness")?;
    let Some(chol) = m.cholesky() else {
        return Err("the mass block is not positive definite".into());
    };
    let l = chol.l();
    // A = L^-1 K L^-T: solve L X = K, then L Y = X^T (X^T = K L^-T as K is
    // symmetric), so Y = L^-1 K L^-T.
    let x = l
        .solve_lower_triangular(&k)
        .ok_or("the mass block's Cholesky factor is singular")?;
    let a = l
        .solve_lower_triangular(&x.transpose())
        .ok_or("the mass block's Cholesky factor is singular")?;
    let a = (&a + a.transpose()) * 0.5;
    let eig = a.symmetric_eigen();
    let largest = eig.eigenvalues.amax();
    let mut roots = eig.eigenvalues.clone();
    for (j, lambda) in eig.eigenvalues.iter().enumerate() {
        // Round-off may put a zero frequency slightly below zero.
        if *lambda < -1e-12 * largest {
            return Err(format!(
                "the elastic stiffness has a negative eigenvalue (omega^2 = {lambda:e}), so it has no real frequency to damp"
            ));
        }
        roots[j] = lambda.max(0.0).sqrt();
    }
    let v = &eig.eigenvectors;
    let sqrt_a = v * DMatrix::from_diagonal(&roots) * v.transpose();
    let c = &l * sqrt_a * l.transpose() * (2.0 * zeta);
    Ok((&c + c.transpose()) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defining property: in the M-normalized modes, `C` is
    /// `diag(2 zeta omega_k)` (tolerance 1e-12 relative: a few Cholesky and
    /// eigen round-offs on a well-conditioned 3x3 problem).
    #[test]
    fn modal_coordinates_diagonalize_the_damping() {
        let m = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, 0.1, 0.3, 1.5, 0.2, 0.1, 0.2, 1.0]);
        let k =
            DMatrix::from_row_slice(3, 3, &[40.0, -5.0, 1.0, -5.0, 300.0, 7.0, 1.0, 7.0, 2000.0]);
        let zeta = 0.03;
        let c = modal_damping(&m, &k, zeta).unwrap();
        // Generalized eigenvectors from the same reduction, independently
        // normalized: Phi = L^-T V.
        let l = m.clone().cholesky().unwrap().l();
        let linv = l.clone().try_inverse().unwrap();
        let a = &linv * &k * linv.transpose();
        let eig = a.symmetric_eigen();
        let phi = linv.transpose() * &eig.eigenvectors;
        let modal = phi.transpose() * &c * &phi;
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j {
                    2.0 * zeta * eig.eigenvalues[i].sqrt()
                } else {
                    0.0
                };
                assert!(
                    (modal[(i, j)] - want).abs() < 1e-12 * modal.amax(),
                    "({i}, {j}): {} vs {want}",
                    modal[(i, j)]
                );
            }
        }
    }

    #[test]
    fn one_mode_is_two_zeta_sqrt_k_m() {
        let m = DMatrix::from_element(1, 1, 3.0);
        let k = DMatrix::from_element(1, 1, 12.0);
        let c = modal_damping(&m, &k, 0.1).unwrap();
        assert!((c[(0, 0)] - 2.0 * 0.1 * (12.0f64 * 3.0).sqrt()).abs() < 1e-14);
    }

    #[test]
    fn bad_blocks_are_refused() {
        let m = DMatrix::from_element(1, 1, 1.0);
        assert!(modal_damping(&m, &DMatrix::from_element(1, 1, -1.0), 0.1).is_err());
        assert!(modal_damping(&DMatrix::from_element(1, 1, -1.0), &m, 0.1).is_err());
        assert!(modal_damping(&m, &m, f64::NAN).is_err());
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(modal_damping(&DMatrix::identity(2, 2), &asym, 0.1).is_err());
    }
}
