//! One gradient-deficient ANCF beam element: cubic Hermite interpolation of
//! the position and Reissner's strain energy density with its exact first and
//! second derivatives.
//!
//! The derivatives are written out by hand (and checked against finite
//! differences in the tests) because they are a few lines of closed-form
//! algebra; an automatic-differentiation crate would add a dependency and a
//! generic number type to every assembly loop for no accuracy gain.

/// The cubic Hermite shape functions on an element of length `le` at the
/// element coordinate `xi` in `[0, 1]`, with their first and second
/// derivatives with respect to the reference arc length `X = le xi`.
///
/// The four functions multiply, in order, the value and slope at the left
/// node and the value and slope at the right node.
#[derive(Clone, Copy, Debug)]
pub struct Hermite {
    /// `S_j(xi)`.
    pub s: [f64; 4],
    /// `dS_j/dX`.
    pub dx: [f64; 4],
    /// `d2S_j/dX2`.
    pub dxx: [f64; 4],
}

impl Hermite {
    /// The shape functions at `xi` on an element of length `le`.
    #[must_use]
    pub fn at(xi: f64, le: f64) -> Hermite {
        let (x2, x3) = (xi * xi, xi * xi * xi);
        Hermite {
            s: [
                1.0 - 3.0 * x2 + 2.0 * x3,
                le * (xi - 2.0 * x2 + x3),
                3.0 * x2 - 2.0 * x3,
                le * (x3 - x2),
            ],
            dx: [
                (6.0 * x2 - 6.0 * xi) / le,
                1.0 - 4.0 * xi + 3.0 * x2,
                (6.0 * xi - 6.0 * x2) / le,
                3.0 * x2 - 2.0 * xi,
            ],
            dxx: [
                (12.0 * xi - 6.0) / (le * le),
                (6.0 * xi - 4.0) / le,
                (6.0 - 12.0 * xi) / (le * le),
                (6.0 * xi - 2.0) / le,
            ],
        }
    }
}

/// The strain energy density at one point and its derivatives with respect
/// to `z = (r_X, r_XX)` (four numbers: the gradient's two components, then
/// the second derivative's two).
#[derive(Clone, Copy, Debug)]
pub struct Density {
    /// `W = EA/2 eps^2 + EI/2 kappa^2`.
    pub energy: f64,
    /// `dW/dz`.
    pub gradient: [f64; 4],
    /// `d2W/dz2`, row-major.
    pub hessian: [[f64; 4]; 4],
    /// The stretch `eps = |r_X| - 1`.
    pub stretch: f64,
    /// The curvature `kappa = (r_X x r_XX) / |r_X|^2`.
    pub curvature: f64,
}

/// Reissner's strain energy density of a shear-rigid planar beam at a point
/// where `r_X = a` and `r_XX = b`.
///
/// `eps = |a| - 1` and `kappa = (a x b)/|a|^2` are exact for any
/// deformation: `kappa` is the rate of the tangent's angle with respect to
/// the reference arc length `X`, with no small-slope assumption.
#[must_use]
pub fn density(a: [f64; 2], b: [f64; 2], ea: f64, ei: f64) -> Density {
    let n2 = a[0] * a[0] + a[1] * a[1];
    let n = n2.sqrt();
    let eps = n - 1.0;
    // d eps / d a and its Hessian (I - a a^T / n2) / n.
    let de = [a[0] / n, a[1] / n];
    let mut d2e = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            let id = if i == j { 1.0 } else { 0.0 };
            d2e[i][j] = (id - a[i] * a[j] / n2) / n;
        }
    }
    // c = a x b, kappa = c / n2.
    let c = a[0] * b[1] - a[1] * b[0];
    let dc_a = [b[1], -b[0]];
    let dc_b = [-a[1], a[0]];
    let k = c / n2;
    let n4 = n2 * n2;
    let dk_a = [
        dc_a[0] / n2 - 2.0 * c * a[0] / n4,
        dc_a[1] / n2 - 2.0 * c * a[1] / n4,
    ];
    let dk_b = [dc_b[0] / n2, dc_b[1] / n2];
    // d2 c / (da_i db_j): dc_a = (b1, -b0).
    let p = [[0.0, 1.0], [-1.0, 0.0]];
    let mut d2k_aa = [[0.0; 2]; 2];
    let mut d2k_ab = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            let id = if i == j { 1.0 } else { 0.0 };
            d2k_aa[i][j] = -2.0 * (dc_a[i] * a[j] + a[i] * dc_a[j]) / n4 - 2.0 * c * id / n4
                + 8.0 * c * a[i] * a[j] / (n4 * n2);
            d2k_ab[i][j] = p[i][j] / n2 - 2.0 * a[i] * dc_b[j] / n4;
        }
    }
    let mut gradient = [0.0; 4];
    let mut hessian = [[0.0; 4]; 4];
    for i in 0..2 {
        gradient[i] = ea * eps * de[i] + ei * k * dk_a[i];
        gradient[2 + i] = ei * k * dk_b[i];
        for j in 0..2 {
            hessian[i][j] = ea * (de[i] * de[j] + eps * d2e[i][j])
                + ei * (dk_a[i] * dk_a[j] + k * d2k_aa[i][j]);
            let ab = ei * (dk_a[i] * dk_b[j] + k * d2k_ab[i][j]);
            hessian[i][2 + j] = ab;
            hessian[2 + j][i] = ab;
            hessian[2 + i][2 + j] = ei * dk_b[i] * dk_b[j];
        }
    }
    Density {
        energy: 0.5 * ea * eps * eps + 0.5 * ei * k * k,
        gradient,
        hessian,
        stretch: eps,
        curvature: k,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-written derivatives against central differences of the
    /// energy (and of the gradient) at a strongly deformed point. Central
    /// differences with step 1e-6 are accurate to about 1e-9 relative here,
    /// so 1e-6 relative is a strict bound that a wrong term fails by orders.
    #[test]
    fn derivatives_match_finite_differences() {
        let (ea, ei) = (2.8e3, 1.4e2);
        let z0 = [0.83, -0.41, 0.37, 1.9];
        let f = |z: [f64; 4]| density([z[0], z[1]], [z[2], z[3]], ea, ei);
        let d0 = f(z0);
        let h = 1e-6;
        for i in 0..4 {
            let (mut zp, mut zm) = (z0, z0);
            zp[i] += h;
            zm[i] -= h;
            let (fp, fm) = (f(zp), f(zm));
            let g = (fp.energy - fm.energy) / (2.0 * h);
            assert!(
                (g - d0.gradient[i]).abs() <= 1e-6 * d0.gradient[i].abs().max(1.0),
                "gradient {i}: {g} vs {}",
                d0.gradient[i]
            );
            for j in 0..4 {
                let hij = (fp.gradient[j] - fm.gradient[j]) / (2.0 * h);
                assert!(
                    (hij - d0.hessian[j][i]).abs() <= 1e-6 * d0.hessian[j][i].abs().max(1.0),
                    "hessian {j},{i}: {hij} vs {}",
                    d0.hessian[j][i]
                );
            }
        }
    }

    /// A circular arc `r = R (sin(X/R), 1 - cos(X/R))` is unstretched with
    /// curvature `1/R` exactly; scaled by `1 + e` it has stretch `e` and,
    /// per reference length, curvature `1/R` still (angle rate in X).
    #[test]
    fn arc_strains_are_exact() {
        let (radius, x, e) = (2.5_f64, 1.3_f64, 0.01_f64);
        let (s, c) = ((x / radius).sin(), (x / radius).cos());
        let a = [(1.0 + e) * c, (1.0 + e) * s];
        let b = [-(1.0 + e) * s / radius, (1.0 + e) * c / radius];
        let d = density(a, b, 1.0, 1.0);
        assert!((d.stretch - e).abs() < 1e-14, "{}", d.stretch);
        assert!(
            (d.curvature - 1.0 / radius).abs() < 1e-14,
            "{}",
            d.curvature
        );
    }

    /// Hermite interpolation reproduces cubics exactly, with derivatives.
    #[test]
    fn hermite_reproduces_a_cubic() {
        let le = 0.7;
        let p = |x: f64| 0.3 - 1.1 * x + 0.8 * x * x - 2.0 * x * x * x;
        let dp = |x: f64| -1.1 + 1.6 * x - 6.0 * x * x;
        let ddp = |x: f64| 1.6 - 12.0 * x;
        let nodal = [p(0.0), dp(0.0), p(le), dp(le)];
        for xi in [0.0, 0.2, 0.55, 1.0] {
            let h = Hermite::at(xi, le);
            let dot = |w: &[f64; 4]| w.iter().zip(&nodal).map(|(a, b)| a * b).sum::<f64>();
            let x = xi * le;
            assert!((dot(&h.s) - p(x)).abs() < 1e-13);
            assert!((dot(&h.dx) - dp(x)).abs() < 1e-12);
            assert!((dot(&h.dxx) - ddp(x)).abs() < 1e-11);
        }
    }
}
