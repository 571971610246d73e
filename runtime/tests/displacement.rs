//! Displacement at any station x (issue 3 "outputs"): equals the tip outputs
//! at x = L, vanishes at the clamp, and HDV's u1 carries the quadratic
//! shortening -1/2 int_0^x u2'^2 computed here directly from the modes.

use kanegen_runtime::generic::{Parameters, displacement_at};
use kanegen_runtime::modes::{Cantilever, ModeFamily};
use kanegen_runtime::quadrature::CompositeGrid;
use nalgebra::DVector;
use std::collections::BTreeMap;

fn params() -> Parameters {
    Parameters {
        constants: BTreeMap::from([
            ("L".to_string(), 10.0),
            ("rho".to_string(), 1.2),
            ("EA".to_string(), 2.8e7),
            ("EIzz".to_string(), 1.4e4),
            ("EIyy".to_string(), 1.4e4),
        ]),
        mode_counts: BTreeMap::from([
            ("s".to_string(), 1),
            ("u2".to_string(), 2),
            ("u3".to_string(), 0),
        ]),
        ..Parameters::default()
    }
}

#[test]
fn hdv_displacement_along_the_beam() {
    let d = kanegen::derive_model("hdv").unwrap();
    let p = params();
    // q = [s_0, u2_0, u2_1], then qdot.
    let q = [1e-4, 0.05, -0.01];
    let mut y = DVector::zeros(6);
    for (k, v) in q.iter().enumerate() {
        y[k] = *v;
    }
    let at0 = displacement_at(&d.system, &p, &y, 0.0).unwrap();
    for (name, v) in &at0 {
        assert!(v.abs() < 1e-15, "{name} at the clamp = {v}");
    }
    let x = 6.5;
    let u = displacement_at(&d.system, &p, &y, x).unwrap();
    let get = |n: &str| u.iter().find(|(k, _)| k == n).unwrap().1;
    let b = Cantilever;
    let axial = kanegen_runtime::modes::Axial;
    let u2 = q[1] * b.eval(0, x, 10.0, 0) + q[2] * b.eval(1, x, 10.0, 0);
    let grid = CompositeGrid::new(0.0, x, 8, 16).unwrap();
    let short = grid.integrate(|s| {
        let slope = q[1] * b.eval(0, s, 10.0, 1) + q[2] * b.eval(1, s, 10.0, 1);
        0.5 * slope * slope
    });
    let u1 = q[0] * axial.eval(0, x, 10.0, 0) - short;
    // Tolerances: both sides are quadrature-exact to ~1e-14 relative.
    assert!(
        (get("u2") - u2).abs() < 1e-13 * u2.abs(),
        "{} vs {u2}",
        get("u2")
    );
    assert!(
        (get("u1") - u1).abs() < 1e-12 * u1.abs(),
        "{} vs {u1}",
        get("u1")
    );
    assert!(get("u3").abs() < 1e-15);
}
