//! Natural frequencies and stability of the shipped models (`cl`, `hdv`)
//! linearized about steady motions, against published values and exact
//! identities.
//!
//! Every test uses the seed paper's beam (physics.md section 5); the
//! dimensionless results do not depend on it.

use std::collections::BTreeMap;

use kanegen_runtime::frequencies::SteadyMotion;
use kanegen_runtime::frequencies::{
    EigenMethod, EigenOptions, Stability, SteadyModel, characteristic_frequency,
    steady_acceleration, steady_spin,
};
use kanegen_runtime::generic::Parameters;
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::modes::cantilever_root;
use nalgebra::Complex;

/// Flapwise (out of the plane of rotation) first-mode dimensionless
/// frequencies `omega sqrt(rho L^4/EI)` of a uniform cantilever with no hub
/// spinning at `gamma = w sqrt(rho L^4/EI) = 0, 1, ..., 12`. Source: Hodges &
/// Rutkowski, AIAA J. 19 (1981) 1459 (finite elements of variable order),
/// and Wright, Smith, Thresher & Wang, J. Appl. Mech. 49 (1982) 197
/// (Frobenius series), as quoted in the issue; 5 significant digits.
const HODGES_RUTKOWSKI: [f64; 13] = [
    3.5160, 3.6816, 4.1373, 4.7973, 5.5850, 6.4495, 7.3604, 8.2996, 9.2568, 10.2257, 11.2023,
    12.1843, 13.1702,
];

/// Greenhill's heavy column: a uniform cantilever under its own distributed
/// axial load `q` (compressive, toward the clamp) buckles at
/// `q L^3 / EI = (9/4) j^2 = 7.8373`, `j = 1.86635` the first zero of the
/// Bessel function `J_{-1/3}` (Timoshenko & Gere, Theory of Elastic
/// Stability, 2nd ed., section 2.10: 7.837).
const GREENHILL: f64 = 7.8373;

/// The seed paper's beam.
fn constants() -> BTreeMap<String, f64> {
    [
        ("L", 10.0),
        ("rho", 1.2),
        ("EA", 2.8e7),
        ("EIzz", 1.4e4),
        ("EIyy", 1.4e4),
        ("R", 0.0),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

fn derived(name: &str) -> DerivedSystem {
    kanegen::derive_model(name).unwrap().system
}

/// The shipped model `name` with a rigid hub of radius `R`: the beam's root
/// sits at `R a1` from the rotation axis (the same transformation as
/// `kanegen frequencies --hub-ratio`).
fn hub_model(name: &str) -> DerivedSystem {
    let src = kanegen::models::shipped(name).unwrap();
    assert_eq!(src.matches("position r = x * a1;").count(), 1);
    let src = src
        .replace("position r = x * a1;", "position r = (R + x) * a1;")
        .replace(
            "constants L, rho, EA, EIzz, EIyy;",
            "constants L, rho, EA, EIzz, EIyy, R;",
        );
    kanegen::derive_source(&src, "<hub model>").unwrap().system
}

fn build(
    system: &DerivedSystem,
    counts: [usize; 3],
    constants: BTreeMap<String, f64>,
) -> SteadyModel {
    let mut mode_counts = BTreeMap::new();
    for (f, c) in system.fields.iter().zip(counts) {
        mode_counts.insert(f.name.clone(), c);
    }
    let constants = constants
        .into_iter()
        .filter(|(k, _)| system.constants.contains(k))
        .collect();
    let params = Parameters {
        constants,
        mode_counts,
        ..Parameters::default()
    };
    SteadyModel::new(system, &params).unwrap()
}

fn model(name: &str, counts: [usize; 3]) -> SteadyModel {
    build(&derived(name), counts, constants())
}

/// `sqrt(EI / (rho L^4))` of the test beam.
fn scale() -> f64 {
    characteristic_frequency(&constants(), "EIyy").unwrap()
}

fn spin3(gamma: f64) -> SteadyMotion {
    steady_spin("w3", gamma * scale())
}

fn first(m: &SteadyModel, motion: &SteadyMotion) -> f64 {
    m.analyze(motion, &EigenOptions::default()).unwrap().modes[0].frequency / scale()
}

/// Tolerance 1e-4 relative (the issue's): HDV with 10 bending modes. The
/// measured errors are below 2e-5, and come from the table's 5 digits and
/// from the Ritz upper bound (see `convergence_with_mode_count`).
#[test]
fn hdv_flapwise_matches_hodges_rutkowski() {
    let m = model("hdv", [0, 0, 10]);
    println!("gamma  HDV (10 modes)  published  rel. error");
    for (g, &published) in HODGES_RUTKOWSKI.iter().enumerate() {
        let a = m
            .analyze(&spin3(g as f64), &EigenOptions::default())
            .unwrap();
        assert_eq!(a.method, EigenMethod::Symmetric);
        assert_eq!(a.stability, Stability::Stable);
        assert_eq!(a.modes[0].dominant_field(), "u3");
        let w = a.modes[0].frequency / scale();
        let rel = (w - published) / published;
        println!("{g:5}  {w:14.6}  {published:9.4}  {rel:+.2e}");
        assert!(rel.abs() < 1e-4, "gamma = {g}: {w} vs {published}");
    }
}

/// CL: the flapwise frequency does not rise at all (exactly the non-rotating
/// 3.5160), and the chordwise effective stiffness `K - w3^2 M` loses
/// definiteness at `gamma = (beta_1 L)^2 = 3.51602`, beyond which CL is
/// divergent. HDV stays stable over the whole range.
#[test]
fn cl_fails_flapwise_and_chordwise() {
    let beta2 = cantilever_root(0).powi(2);
    let flap = model("cl", [0, 0, 10]);
    for g in [0.0, 3.0, 6.0, 12.0] {
        let w = first(&flap, &spin3(g));
        assert!((w - beta2).abs() < 1e-9 * beta2, "CL flapwise at {g}: {w}");
    }
    let chord = model("cl", [0, 10, 0]);
    for g in [0.0, 1.0, 3.0, 3.5] {
        let a = chord.analyze(&spin3(g), &EigenOptions::default()).unwrap();
        assert_eq!(a.stability, Stability::Stable, "gamma {g}");
        // K - w^2 M with the eigenfunctions: omega^2 = beta^4 - gamma^2.
        let w = a.modes[0].frequency / scale();
        assert!((w * w - (beta2 * beta2 - g * g)).abs() < 1e-8 * beta2 * beta2);
    }
    for g in [3.6, 6.0, 12.0] {
        let a = chord.analyze(&spin3(g), &EigenOptions::default()).unwrap();
        assert_eq!(a.stability, Stability::Divergence, "gamma {g}");
        assert!(a.min_stiffness_eigenvalue < 0.0);
        let sigma = a.growth_rate / scale();
        assert!((sigma * sigma - (g * g - beta2 * beta2)).abs() < 1e-8 * g * g);
    }
    let crit = chord
        .critical_spin_speed("w3", 12.0 * scale())
        .unwrap()
        .unwrap()
        / scale();
    println!("CL critical gamma = {crit:.12} (beta_1^2 = {beta2:.12})");
    assert!((crit - beta2).abs() < 1e-10 * beta2);
    // The full CL model (axial and both bending fields, gyroscopic coupling
    // between axial and chordwise) diverges at the same speed.
    let full = model("cl", [2, 4, 4]);
    let crit_full = full
        .critical_spin_speed("w3", 12.0 * scale())
        .unwrap()
        .unwrap()
        / scale();
    assert!((crit_full - beta2).abs() < 1e-8 * beta2, "{crit_full}");
    let above = full
        .analyze(&spin3(1.01 * beta2), &EigenOptions::default())
        .unwrap();
    assert_eq!(above.method, EigenMethod::Companion);
    assert_eq!(above.stability, Stability::Divergence);
    let below = full
        .analyze(&spin3(0.99 * beta2), &EigenOptions::default())
        .unwrap();
    assert_eq!(below.stability, Stability::Stable);

    // HDV: stiffening, no critical speed.
    let hdv = model("hdv", [2, 6, 6]);
    assert_eq!(hdv.critical_spin_speed("w3", 12.0 * scale()).unwrap(), None);
    assert_eq!(
        hdv.analyze(&spin3(12.0), &EigenOptions::default())
            .unwrap()
            .stability,
        Stability::Stable
    );
}

/// Without axial modes, HDV's chordwise matrices are the flapwise ones minus
/// `w3^2 M`: `omega_chord^2 = omega_flap^2 - gamma^2` mode by mode (the
/// classical inextensible in-plane result).
#[test]
fn hdv_chordwise_is_flapwise_minus_gamma_squared() {
    let m = model("hdv", [0, 8, 8]);
    for g in [0.0, 2.0, 5.0, 10.0] {
        let a = m.analyze(&spin3(g), &EigenOptions::default()).unwrap();
        let flap: Vec<f64> = a.frequencies_of("u3").iter().map(|w| w / scale()).collect();
        let chord: Vec<f64> = a.frequencies_of("u2").iter().map(|w| w / scale()).collect();
        assert_eq!(flap.len(), 8);
        assert_eq!(chord.len(), 8);
        for (f, c) in flap.iter().zip(&chord) {
            assert!(
                (c * c - (f * f - g * g)).abs() < 1e-9 * f * f,
                "gamma {g}: {c} vs {f}"
            );
        }
    }
}

/// The companion (gyroscopic) solver agrees with the symmetric one on the
/// fields the gyroscopic terms do not couple, and its mode shapes satisfy
/// the quadratic eigenproblem.
#[test]
fn companion_solver_is_accurate() {
    let coupled = model("hdv", [3, 5, 5]);
    let plain = model("hdv", [0, 0, 5]);
    let motion = spin3(6.0);
    let a = coupled.analyze(&motion, &EigenOptions::default()).unwrap();
    assert_eq!(a.method, EigenMethod::Companion);
    assert_eq!(a.stability, Stability::Stable);
    assert_eq!(a.modes.len(), 13);
    let b = plain.analyze(&motion, &EigenOptions::default()).unwrap();
    let fa = a.frequencies_of("u3");
    let fb = b.frequencies_of("u3");
    assert_eq!(fa.len(), 5);
    for (x, y) in fa.iter().zip(&fb) {
        assert!((x - y).abs() < 1e-10 * y, "{x} vs {y}");
    }
    // Residual of (M s^2 + G s + K) v, relative to |M s^2 v| + |K v|.
    let lin = coupled.linearize(&motion).unwrap();
    let c = |m: &nalgebra::DMatrix<f64>| m.map(|x| Complex::new(x, 0.0));
    let (mm, gg, kk) = (c(&lin.mass), c(&lin.gyroscopic), c(&lin.stiffness));
    for mode in &a.modes {
        let s = mode.eigenvalue;
        let v = &mode.shape;
        let r = (&mm * v) * (s * s) + (&gg * v) * s + &kk * v;
        let size = ((&mm * v) * (s * s)).norm() + (&kk * v).norm();
        assert!(
            r.norm() < 1e-11 * size,
            "residual {:e} for s = {s}",
            r.norm() / size
        );
        assert!(a.growth_rate.abs() < 1e-9 * a.modes.last().unwrap().frequency);
    }
    // Symmetric solver: mass-normalized real shapes.
    let lin = plain.linearize(&motion).unwrap();
    for mode in &b.modes {
        let v = mode.shape.map(|z| z.re);
        assert!(mode.shape.iter().all(|z| z.im == 0.0));
        assert!((v.dot(&(&lin.mass * &v)) - 1.0).abs() < 1e-12);
        let w2 = mode.frequency * mode.frequency;
        assert!(((&lin.stiffness * &v) - (&lin.mass * &v) * w2).norm() < 1e-9 * w2);
    }
}

/// Tolerance 1e-3 relative (the issue's) on Greenhill's 7.837; measured
/// about 1e-5 with 10 modes. A positive `dv1` compresses the beam (the
/// clamp pushes it along its axis): the HDV term is
/// `-dv1 int rho (L - x) phi_i' phi_j'`. CL ignores the axial load and never
/// buckles.
#[test]
fn hdv_buckles_under_axial_acceleration() {
    let c = constants();
    let load = |a: f64| c["rho"] * a * c["L"].powi(3) / c["EIzz"];
    let unit = c["EIzz"] / (c["rho"] * c["L"].powi(3));
    for counts in [[0, 10, 0], [0, 0, 10], [2, 6, 6]] {
        let m = model("hdv", counts);
        let a = m.buckling_acceleration("v1", 20.0 * unit).unwrap().unwrap();
        let rel = (load(a) - GREENHILL) / GREENHILL;
        println!(
            "HDV {counts:?}: buckling at rho a L^3/EI = {:.6} (rel. {rel:+.1e})",
            load(a)
        );
        assert!(rel.abs() < 1e-3, "{counts:?}: {}", load(a));
        // The first frequency goes to zero there.
        let near = m
            .analyze(
                &steady_acceleration("v1", 0.9999 * a),
                &EigenOptions::default(),
            )
            .unwrap();
        assert_eq!(near.stability, Stability::Stable);
        assert!(
            near.modes[0].frequency / scale() < 0.05,
            "{}",
            near.modes[0].frequency
        );
        let beyond = m
            .analyze(
                &steady_acceleration("v1", 1.01 * a),
                &EigenOptions::default(),
            )
            .unwrap();
        assert_eq!(beyond.stability, Stability::Divergence);
        // Pulling (negative dv1: tension) stiffens.
        assert!(first(&m, &steady_acceleration("v1", -a)) > cantilever_root(0).powi(2));
        assert_eq!(m.buckling_acceleration("v1", -20.0 * unit).unwrap(), None);
    }
    let cl = model("cl", [2, 6, 6]);
    assert_eq!(cl.buckling_acceleration("v1", 100.0 * unit).unwrap(), None);
}

/// Convergence of the HDV flapwise frequencies with the number of bending
/// modes: the Ritz values decrease monotonically (upper bounds) and settle,
/// algebraically (the geometric stiffness's exact mode is not a finite
/// combination of non-rotating eigenfunctions): at gamma = 12 the 10-mode
/// value is 3e-5 above the 16-mode one, 1.4e-5 above the converged one. (30-40 modes: `tests/stress.rs`; a longer table:
/// `cargo run --release --example stress`.)
#[test]
fn convergence_with_mode_count() {
    let mut prev = [f64::INFINITY; 3];
    let mut table = Vec::new();
    for n in [1, 2, 3, 4, 6, 8, 10, 12, 16] {
        let m = model("hdv", [0, 0, n]);
        let w: Vec<f64> = [0.0, 6.0, 12.0]
            .iter()
            .map(|&g| first(&m, &spin3(g)))
            .collect();
        println!("{n:3} modes: {:.8} {:.8} {:.8}", w[0], w[1], w[2]);
        for k in 0..3 {
            assert!(w[k] <= prev[k] * (1.0 + 1e-13), "not monotone at {n}");
            prev[k] = w[k];
        }
        table.push(w);
    }
    let last = table.last().unwrap();
    assert!((table[6][2] - last[2]).abs() < 3e-5 * last[2]);
    let steps: Vec<f64> = table.windows(2).map(|w| w[0][2] - w[1][2]).collect();
    assert!(steps.windows(2).all(|d| d[1] < d[0]), "{steps:?}");
    assert!(
        (table[0][0] - last[0]).abs() < 1e-12 * last[0],
        "gamma = 0 is exact with 1 mode"
    );
    // The published gamma = 12 value is the converged one to its 5 digits.
    assert!((last[2] - 13.1702).abs() < 6e-5 * 13.1702, "{}", last[2]);
}

/// A hub of radius R adds `w^2 R int rho (L - x) phi' phi'` to HDV's
/// stiffness, i.e. exactly `w^2 R` times the stiffness that a unit axial
/// *deceleration* adds (`-dv1 int rho (L-x) phi'phi'` with `dv1 = -1`); CL's
/// stiffness does not see the hub. Frequencies rise with the hub.
#[test]
fn hub_model_adds_the_hub_stiffening() {
    let r = 5.0;
    let mut c = constants();
    c.insert("R".into(), r);
    let w = 4.0 * scale();
    for name in ["hdv", "cl"] {
        let hub = build(&hub_model(name), [0, 4, 4], c.clone());
        let plain = model(name, [0, 4, 4]);
        let k_hub = hub.linearize(&steady_spin("w3", w)).unwrap().stiffness;
        let mut expect = plain.linearize(&steady_spin("w3", w)).unwrap().stiffness;
        if name == "hdv" {
            let kg = plain
                .linearize(&steady_acceleration("v1", -1.0))
                .unwrap()
                .stiffness
                - plain.linearize(&SteadyMotion::default()).unwrap().stiffness;
            expect += kg * (w * w * r);
        }
        let err = (&k_hub - &expect).amax() / expect.amax();
        assert!(err < 1e-12, "{name}: {err:e}");
    }
    let hub = build(&hub_model("hdv"), [0, 0, 8], c);
    let plain = model("hdv", [0, 0, 8]);
    for g in [2.0, 6.0, 12.0] {
        assert!(first(&hub, &spin3(g)) > first(&plain, &spin3(g)) * 1.01);
    }
}

/// Other axes: spin about the beam's own axis (w1) and about a2. About a2
/// the roles of u2 and u3 swap; about a1 both bending directions soften by
/// `w1^2` in both models (no axial load), and CL and HDV agree.
#[test]
fn other_spin_axes() {
    let hdv = model("hdv", [0, 6, 6]);
    let a2 = hdv
        .analyze(&steady_spin("w2", 5.0 * scale()), &EigenOptions::default())
        .unwrap();
    let a3 = hdv.analyze(&spin3(5.0), &EigenOptions::default()).unwrap();
    for (x, y) in a2.frequencies_of("u2").iter().zip(a3.frequencies_of("u3")) {
        assert!((x - y).abs() < 1e-10 * y);
    }
    let cl = model("cl", [0, 6, 6]);
    let m = steady_spin("w1", 2.0 * scale());
    let h = hdv.analyze(&m, &EigenOptions::default()).unwrap();
    let c = cl.analyze(&m, &EigenOptions::default()).unwrap();
    assert_eq!(h.method, EigenMethod::Companion);
    for (x, y) in h.frequencies().iter().zip(c.frequencies()) {
        assert!((x - y).abs() < 1e-10 * y.max(1.0), "{x} vs {y}");
    }
}

/// Steady motions are by signal name: an unknown name is an error, not a
/// silently ignored signal; value and rate of a signal compose.
#[test]
fn steady_motions_by_signal_name() {
    let m = model("cl", [0, 3, 0]);
    assert_eq!(m.signals(), ["w1", "w2", "w3", "v1", "v2", "v3"]);
    for e in [
        m.analyze(&steady_spin("w4", 1.0), &EigenOptions::default())
            .unwrap_err(),
        m.linearize(&steady_acceleration("a1", 1.0)).unwrap_err(),
        m.critical_spin_speed("omega3", 1.0).unwrap_err(),
        m.buckling_acceleration("dv1", 1.0).unwrap_err(),
    ] {
        assert!(
            e.to_string()
                .contains("(the model's signals: w1, w2, w3, v1, v2, v3)"),
            "{e}"
        );
    }
    let both = SteadyMotion::spin("w3", 2.0).with_rate("v1", -1.0);
    assert_eq!(both.get("w3"), [2.0, 0.0]);
    assert_eq!(both.get("v1"), [0.0, -1.0]);
    assert_eq!(both.get("w1"), [0.0, 0.0]);
    let frozen = both.bind(m.signals()).unwrap();
    assert_eq!(frozen.0[2], [2.0, 0.0]);
    assert_eq!(frozen.0[3], [0.0, -1.0]);
}
