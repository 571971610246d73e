//! Frequencies about the steady torque-free spin of a free hub (issue 14,
//! "Frequencies"): `FreeSteadyModel` on the shipped
//! `examples/models/hub-beam.kane` (order 1), physics.md section 7.
//!
//! - at rest, `R = 0`, `J -> 0`: the in-plane frequencies tend to the
//!   pinned-free beam's `omega sqrt(rho L^4/EI) = 15.418, 49.965, 104.248`;
//! - `J -> infinity`: the clamped-free frequencies of the prescribed-spin
//!   model (the same description without the free speed, the rigid hub and
//!   the torque), computed by the independent `SteadyModel`;
//! - the steady state: the hub equation holds (torque-free), the stretch's
//!   equilibrium is nonzero, one rigid mode (frequency 0, field `w3`).

use std::collections::BTreeMap;

use kanegen_runtime::frequencies::{
    EigenOptions, FreeSteadyModel, SteadyModel, SteadyMotion, characteristic_frequency,
};
use kanegen_runtime::generic::Parameters;

#[path = "common/hub_beam.rs"]
mod hub_beam;

use hub_beam::{hub_beam, prescribed_spin};

const L: f64 = 10.0;
const RHO: f64 = 1.2;
const EI: f64 = 1.4e4;

fn params(r: f64, j: f64, counts: [usize; 3]) -> Parameters {
    let c: BTreeMap<String, f64> = [
        ("L", L),
        ("rho", RHO),
        ("EA", 2.8e7),
        ("EIzz", EI),
        ("EIyy", EI),
        ("R", r),
        ("J", j),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    Parameters {
        constants: c,
        mode_counts: [("s", counts[0]), ("u2", counts[1]), ("u3", counts[2])]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        ..Parameters::default()
    }
}

fn scale() -> f64 {
    let c: BTreeMap<String, f64> = [("L", L), ("rho", RHO), ("EI", EI)]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    characteristic_frequency(&c, "EI").unwrap()
}

/// At rest, `R = 0`, `J = 1e-9` (the mass matrix stays positive definite):
/// the pinned-free beam. Exact roots `beta L = 3.926602, 7.068583,
/// 10.210176` give `15.418206, 49.964862, 104.247696`; with 8 `u2` modes
/// the Ritz values are `15.4182072, 49.965036, 104.25102` (measured:
/// `1e-7`, `3.5e-6`, `3.2e-5` relative above the exact ones; against the
/// 5-digit figures of physics.md `1.3e-5`, `7e-7`, `2.9e-5`). Tolerances
/// `1e-5`, `1e-5`, `1e-4` relative to the exact roots.
#[test]
fn at_rest_a_light_hub_gives_the_pinned_free_beam() {
    let sys = hub_beam();
    let w = scale();
    let m = FreeSteadyModel::new(&sys, &params(0.0, 1e-9, [1, 8, 0])).unwrap();
    let a = m
        .analyze(&SteadyMotion::spin("w3", 0.0), &EigenOptions::default())
        .unwrap();
    let f: Vec<f64> = a.frequencies_of("u2").iter().map(|x| x / w).collect();
    let exact = [3.926_602_312_f64, 7.068_582_745, 10.210_176_124].map(|b| b * b);
    for (k, (got, want)) in f.iter().zip(exact).enumerate() {
        let tol = [1e-5, 1e-5, 1e-4][k];
        assert!(
            ((got - want) / want).abs() < tol,
            "mode {k}: {got} vs {want}"
        );
    }
    // One rigid mode, first, frequency 0, field w3.
    assert_eq!(a.modes[0].dominant_field(), "w3");
    assert_eq!(a.modes[0].frequency, 0.0);
    assert_eq!(
        a.modes
            .iter()
            .filter(|m| m.dominant_field() == "w3")
            .count(),
        1
    );
    assert!(a.stability.is_bounded(), "{:?}", a.stability);
}

/// `J = 1e12`: the prescribed-spin model's frequencies (its own solver,
/// `SteadyModel`) at several speeds, to `1e-9` relative (measured
/// `2.3e-10`: the hub's finite inertia, `beam inertia / J` ~ `4e-10`).
/// The steady state: the stretch's equilibrium `s*` is nonzero, the hub
/// equation holds exactly (torque-free), Newton converges in 2 steps.
#[test]
fn a_heavy_hub_gives_the_prescribed_spin_frequencies() {
    let sys = hub_beam();
    let pres = prescribed_spin();
    let p = params(0.5, 1e12, [2, 4, 4]);
    let free = FreeSteadyModel::new(&sys, &p).unwrap();
    let fixed = SteadyModel::new(&pres, &p).unwrap();
    let opts = EigenOptions::default();
    for om in [0.0, 2.0, 4.0, 8.0] {
        let motion = SteadyMotion::spin("w3", om);
        let st = free.steady_state(&motion).unwrap();
        assert!(st.free_residual <= 1e-14 * st.scale, "{st:?}");
        assert!(st.elastic_residual <= 1e-14 * st.scale, "{st:?}");
        assert!(st.iterations <= 3, "{st:?}");
        // w3 in the state, the stretch stretched by the centrifugal load.
        let idx = free.free_coordinates()[0].index;
        let n = free.system().coordinate_count();
        assert_eq!(st.state[n + idx], om);
        if om > 0.0 {
            assert!(st.state[0] > 0.0, "{st:?}");
        }
        let a = free.analyze(&motion, &opts).unwrap();
        let b = fixed.analyze(&motion, &opts).unwrap();
        assert_eq!(a.modes[0].dominant_field(), "w3");
        let fa: Vec<f64> = a.modes[1..].iter().map(|m| m.frequency).collect();
        let fb = b.frequencies();
        assert_eq!(fa.len(), fb.len());
        for (k, (x, y)) in fa.iter().zip(&fb).enumerate() {
            assert!(
                ((x - y) / y).abs() < 1e-9,
                "speed {om}, mode {k}: {x} vs {y}"
            );
        }
        // At rest u2 and u3 are degenerate pairs (either field may win).
        if om > 0.0 {
            for (ma, mb) in a.modes[1..].iter().zip(&b.modes) {
                assert_eq!(ma.dominant_field(), mb.dominant_field());
            }
        }
    }
}

/// A moderate hub spinning: the hub's perturbation couples with the
/// in-plane bending, raising its frequencies above the clamped ones
/// (toward the pinned-free), the out-of-plane ones untouched.
#[test]
fn a_finite_hub_raises_the_in_plane_frequencies_only() {
    let sys = hub_beam();
    let pres = prescribed_spin();
    let opts = EigenOptions::default();
    let free = FreeSteadyModel::new(&sys, &params(0.5, 10.0, [2, 4, 4])).unwrap();
    let fixed = SteadyModel::new(&pres, &params(0.5, 10.0, [2, 4, 4])).unwrap();
    for om in [0.0, 3.0] {
        let motion = SteadyMotion::spin("w3", om);
        let a = free.analyze(&motion, &opts).unwrap();
        let b = fixed.analyze(&motion, &opts).unwrap();
        let (a2, b2) = (a.frequencies_of("u2"), b.frequencies_of("u2"));
        assert!(a2[0] > 1.01 * b2[0], "{a2:?} {b2:?}");
        let (a3, b3) = (a.frequencies_of("u3"), b.frequencies_of("u3"));
        for (x, y) in a3.iter().zip(&b3) {
            assert!(((x - y) / y).abs() < 1e-9, "{x} vs {y}");
        }
        assert!(a.stability.is_bounded());
    }
}
