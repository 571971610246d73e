//! Composite Gauss-Legendre quadrature: rules, cumulative integrals, convergence.

use kanegen_runtime::modes::{Cantilever, ModeFamily, cantilever_root};
use kanegen_runtime::quadrature::{
    CompositeGrid, GaussRule, QuadratureError, QuadratureOptions, gauss_rule, integrate,
};

#[test]
fn rule_is_exact_for_polynomials() {
    let rule = GaussRule::new(8).unwrap();
    assert!((rule.weights().iter().sum::<f64>() - 2.0).abs() < 1e-14);
    let v = rule.integrate(0.0, 2.0, |x| x.powi(15));
    assert!((v - 2f64.powi(16) / 16.0).abs() < 1e-10);
    assert!(GaussRule::new(0).is_err());
    let a = gauss_rule(12).unwrap();
    let b = gauss_rule(12).unwrap();
    assert!(std::sync::Arc::ptr_eq(&a, &b));
}

#[test]
fn cumulative_matches_antiderivative() {
    let grid = CompositeGrid::new(0.0, 3.0, 40, 16).unwrap();
    let values: Vec<f64> = grid.nodes().iter().map(|x| (2.0 * x).cos()).collect();
    let mut out = vec![0.0; values.len()];
    grid.cumulative(&values, &mut out);
    for (x, c) in grid.nodes().iter().zip(&out) {
        assert!((c - (2.0 * x).sin() / 2.0).abs() < 1e-15, "{x}: {c}");
    }
}

#[test]
fn cantilever_first_moment_closed_form() {
    // int_0^1 xi phi_n dxi = phi_n''(0) / K^4 = (-1)^n 2 / K_n^2 (tip-positive signs).
    let opts = QuadratureOptions::default();
    for n in 0..40 {
        let k = cantilever_root(n);
        let r = integrate(0.0, 1.0, 4 + n, &opts, |x| {
            x * Cantilever.eval(n, x, 1.0, 0)
        })
        .unwrap();
        let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
        let exact = sign * 2.0 / (k * k);
        assert!(
            (r.value - exact).abs() < 1e-14,
            "mode {n}: {} vs {exact}",
            r.value
        );
    }
}

#[test]
fn non_convergence_is_an_error() {
    let opts = QuadratureOptions {
        max_panels: 8,
        ..QuadratureOptions::default()
    };
    // |x - 1/3|^(1/2) has a kink that 8 panels cannot resolve to 1e-13.
    let r = integrate(0.0, 1.0, 1, &opts, |x| (x - 1.0 / 3.0).abs().sqrt());
    assert!(matches!(r, Err(QuadratureError::NotConverged { .. })));
    assert!(CompositeGrid::new(0.0, f64::NAN, 1, 4).is_err());
    assert!(CompositeGrid::new(0.0, 1.0, 0, 4).is_err());
}
