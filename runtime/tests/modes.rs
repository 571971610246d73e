//! Mode families: roots, boundary conditions, orthogonality at high mode counts.

use kanegen_runtime::modes::{
    Axial, Cantilever, FAMILY_NAMES, ModeFamily, Polynomial, cantilever_root, family_by_name,
    family_max_derivative,
};
use kanegen_runtime::quadrature::CompositeGrid;

#[test]
fn first_cantilever_roots() {
    let expected = [
        1.875_104_068_7,
        4.694_091_133_0,
        7.854_757_438_2,
        10.995_540_734_9,
        14.137_168_391_0,
    ];
    for (k, e) in expected.iter().enumerate() {
        assert!(
            (cantilever_root(k) - e).abs() < 1e-10,
            "root {k}: {}",
            cantilever_root(k)
        );
        let r = cantilever_root(k);
        assert!((1.0 + r.cos() * r.cosh()).abs() / r.cosh() < 1e-14);
    }
    // Far roots approach (2k+1) pi / 2 and are still solutions.
    for k in [40, 100, 300] {
        let r = cantilever_root(k);
        assert!((r - (2 * k + 1) as f64 * std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((r.cos() + 1.0 / r.cosh()).abs() < 1e-14);
    }
}

#[test]
fn cantilever_boundary_conditions_and_tip() {
    let l = 3.0;
    for k in 0..60 {
        let beta = cantilever_root(k) / l;
        let c = Cantilever;
        assert!(c.eval(k, 0.0, l, 0).abs() < 1e-13, "phi(0) k={k}");
        assert!(c.eval(k, 0.0, l, 1).abs() / beta < 1e-13, "phi'(0) k={k}");
        assert!(
            c.eval(k, l, l, 2).abs() / beta.powi(2) < 1e-12,
            "phi''(L) k={k}"
        );
        assert!(
            c.eval(k, l, l, 3).abs() / beta.powi(3) < 1e-12,
            "phi'''(L) k={k}"
        );
        assert!((c.eval(k, l, l, 0) - 2.0).abs() < 1e-12, "tip k={k}");
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        assert!((c.eval(k, 0.0, l, 2) / beta.powi(2) - 2.0 * sign).abs() < 1e-12);
        // The ODE phi'''' = beta^4 phi at an interior point.
        let x = 0.37 * l;
        let lhs = c.eval(k, x, l, 4) / beta.powi(4);
        assert!((lhs - c.eval(k, x, l, 0)).abs() < 1e-12, "ode k={k}");
    }
}

fn gram(f: &dyn ModeFamily, n: usize, l: f64, d: u8, panels: usize) -> Vec<Vec<f64>> {
    let grid = CompositeGrid::new(0.0, l, panels, 16).unwrap();
    let tables: Vec<Vec<f64>> = (0..n)
        .map(|k| grid.nodes().iter().map(|&x| f.eval(k, x, l, d)).collect())
        .collect();
    (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let prod: Vec<f64> = tables[i]
                        .iter()
                        .zip(&tables[j])
                        .map(|(a, b)| a * b)
                        .collect();
                    grid.integrate_values(&prod)
                })
                .collect()
        })
        .collect()
}

#[test]
fn cantilever_orthonormal_at_40_modes() {
    let l = 2.5;
    let n = 40;
    let m = gram(&Cantilever, n, l, 0, 200);
    let k = gram(&Cantilever, n, l, 2, 200);
    for i in 0..n {
        for j in 0..n {
            let delta = if i == j { 1.0 } else { 0.0 };
            assert!(
                (m[i][j] / l - delta).abs() < 1e-10,
                "mass {i} {j}: {}",
                m[i][j] / l
            );
            let scale = (cantilever_root(i) / l).powi(4) * l;
            let scale_j = (cantilever_root(j) / l).powi(4) * l;
            let rel = (k[i][j] - delta * scale) / scale.max(scale_j);
            assert!(rel.abs() < 1e-10, "stiffness {i} {j}: {rel}");
        }
    }
}

#[test]
fn axial_orthonormal_and_boundary() {
    let l = 10.0;
    let n = 40;
    let m = gram(&Axial, n, l, 0, 100);
    let k = gram(&Axial, n, l, 1, 100);
    for i in 0..n {
        let w = (2 * i + 1) as f64 * std::f64::consts::PI / (2.0 * l);
        assert!(Axial.eval(i, 0.0, l, 0).abs() < 1e-15);
        assert!(Axial.eval(i, l, l, 1).abs() / w < 1e-12);
        for j in 0..n {
            let delta = if i == j { 1.0 } else { 0.0 };
            assert!((m[i][j] / l - delta).abs() < 1e-12);
            assert!((k[i][j] / (l * w * w) - delta).abs() < 1e-10 * (j as f64 + 1.0));
        }
    }
}

#[test]
fn polynomial_family() {
    let p = Polynomial;
    let l = 2.0;
    assert_eq!(p.eval(0, 1.0, l, 0), 0.25);
    assert_eq!(p.eval(1, 1.0, l, 1), 3.0 * 0.25 / 2.0);
    assert_eq!(p.eval(0, 1.0, l, 2), 2.0 / 4.0);
    assert_eq!(p.eval(0, 1.0, l, 3), 0.0);
    for k in 0..10 {
        assert_eq!(p.eval(k, 0.0, l, 0), 0.0);
        assert_eq!(p.eval(k, 0.0, l, 1), 0.0);
        assert_eq!(p.eval(k, l, l, 0), 1.0);
    }
}

#[test]
fn registry() {
    for name in FAMILY_NAMES {
        let f = family_by_name(name).unwrap();
        assert_eq!(f.name(), *name);
        assert!(family_max_derivative(name).unwrap() >= 4);
    }
    assert_eq!(family_by_name("bar").unwrap().name(), "axial");
    assert_eq!(family_by_name("cantilever").unwrap().name(), "bending");
    assert!(family_by_name("nope").is_none());
    assert!(family_max_derivative("nope").is_none());
}
