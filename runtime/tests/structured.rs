//! The generic path's structured right-hand side (operators per motion
//! monomial, premultiplied by `M^-1` at construction) against the plain
//! formulation `M qdd = F(t) - K(t) q - G(t) qdot` rebuilt from the public
//! physical matrices, on HDV with every signal varying.

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::profile::{BoundMotion, Motion, Profile};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{DMatrix, DVector};

fn hdv(modes: usize) -> GenericSystem<BoundMotion> {
    let system = kanegen::derive_model("hdv").unwrap().system;
    let params = Parameters {
        constants: [
            ("L", 10.0),
            ("rho", 1.2),
            ("EA", 2.8e7),
            ("EIzz", 1.4e4),
            ("EIyy", 1.4e4),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect(),
        mode_counts: system
            .fields
            .iter()
            .map(|f| (f.name.clone(), modes))
            .collect(),
        ..Parameters::default()
    };
    // All six signals vary, with distinct frequencies and phases, so that
    // every motion monomial of the term table is nonzero.
    let motion = Motion::at_rest()
        .with("w1", Profile::sine(0.7, 1.3, 0.2))
        .with("w2", Profile::sine(0.5, 0.9, 1.1))
        .with("w3", Profile::sine(3.0, 0.4, 0.5))
        .with("v1", Profile::sine(1.5, 2.1, 0.3))
        .with("v2", Profile::sine(0.8, 1.7, 2.0))
        .with("v3", Profile::sine(1.1, 0.6, 0.9));
    GenericSystem::with_motion(&system, &params, &motion).unwrap()
}

/// A deterministic state of small, mixed-sign entries.
fn state(len: usize) -> DVector<f64> {
    DVector::from_fn(len, |i, _| {
        1e-2 * ((i as f64 * 0.37 + 0.1).sin() + 0.3 * (i as f64 * 1.9).cos())
    })
}

/// 3 modes per field (the block form), and 1 (n = 3: the small dense form).
#[test]
fn structured_rhs_matches_the_plain_formulation() {
    for modes in [3, 1] {
        check_against_plain(modes);
    }
}

fn check_against_plain(modes: usize) {
    let sys = hdv(modes);
    let n = sys.coordinate_count();
    assert_eq!(n, 3 * modes);
    assert!(!sys.is_time_invariant());
    let m = sys.mass_matrix().clone();
    let lu = m.clone().lu();
    let y = state(2 * n);
    let (q, qd) = (y.rows(0, n), y.rows(n, n));
    let mut dy = DVector::zeros(2 * n);
    let mut jac = DMatrix::zeros(2 * n, 2 * n);
    for t in [0.0, 0.37, 1.2, 2.9, 7.5] {
        let values = sys.motion_values(t);
        assert!(values.iter().all(|v| v[0] != 0.0 && v[1] != 0.0), "t = {t}");
        let (k, g, f) = (sys.stiffness_at(t), sys.gyroscopic_at(t), sys.forcing_at(t));
        let residual = &f - &k * q - &g * qd;
        let qdd = lu.solve(&residual).unwrap();
        sys.rhs_inplace(t, &y, &mut dy);
        assert_eq!(dy.rows(0, n), qd);
        // Relative per field block (the axial block's accelerations are
        // orders of magnitude above the bending ones).
        for block in sys.coordinate_layout() {
            let exact = qdd.rows(block.offset, block.count);
            let got = dy.rows(n + block.offset, block.count);
            let err = (got - exact).amax();
            assert!(
                err <= 1e-12 * exact.amax(),
                "{modes} modes, t = {t}, field {}: rhs error {err:e} of {:e}",
                block.field,
                exact.amax()
            );
        }
        // The Jacobian from the same operators: [[0, I], [-M^-1 K, -M^-1 G]].
        sys.jacobian_inplace(t, &mut jac);
        let a = lu.solve(&k).unwrap();
        let b = lu.solve(&g).unwrap();
        assert_eq!(jac.view((0, 0), (n, n)), DMatrix::zeros(n, n));
        assert_eq!(jac.view((0, n), (n, n)), DMatrix::identity(n, n));
        let ja = (jac.view((n, 0), (n, n)) + &a).amax();
        let jb = (jac.view((n, n), (n, n)) + &b).amax();
        assert!(ja <= 1e-12 * a.amax(), "t = {t}: jacobian K part {ja:e}");
        assert!(
            jb <= 1e-12 * b.amax().max(1e-300),
            "t = {t}: jacobian G part {jb:e}"
        );
        // The spectral-radius bound: the plain formula's value (Frobenius
        // norms of M^-1 K, M^-1 G), up to rounding, and never below it.
        let (na, nb) = (a.norm(), b.norm());
        let plain = (0.5 * (nb + (nb * nb + 4.0 * na).sqrt())).max(1.0);
        let bound = sys.spectral_radius_bound(t).unwrap();
        assert!(
            bound >= plain * (1.0 - 1e-12) && bound <= plain * (1.0 + 1e-9),
            "t = {t}: bound {bound} plain {plain}"
        );
    }
}

/// Uncoupled field blocks cost nothing: at 10 modes the structured form
/// applies far fewer multiply-adds than dense `n x 2n` operators would.
#[test]
fn structured_rhs_skips_uncoupled_blocks() {
    let sys = hdv(10);
    let n = sys.coordinate_count();
    let (multiply_adds, monomials) = sys.rhs_cost();
    let dense = (1 + monomials) * n * 2 * n;
    println!("hdv 10 modes: {monomials} monomials, {multiply_adds} multiply-adds (dense {dense})");
    assert!(multiply_adds * 2 < dense, "{multiply_adds} vs {dense}");
}
