//! Modal damping from a scene's `[damping]` table (issue 14, "Dissipation"):
//! free decay at rest against the logarithmic decrement `zeta omega_1`, and
//! a damped field leaving the other fields' equations untouched.

use std::path::Path;

use kanegen_engine::Scene;
use kanegen_engine::run::{Specialize, assemble_with, run_with};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use nalgebra::{DMatrix, DVector};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// A beam at rest (no motion), `modes` and `damping` as given.
fn at_rest(modes: &str, damping: &str) -> String {
    format!(
        "model = \"hdv\"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
{modes}
[initial]
tip_u2 = 0.01
{damping}
[solve]
t_end = 1.0
method = \"exact\"
output_every = 0.1
"
    )
}

fn parse(text: &str) -> Scene {
    Scene::parse(text, "inline.toml", root()).unwrap()
}

/// The first generalized eigenpair `(omega_1, phi_1)` of the undamped
/// field block `(K_ff, M_ff)` (by Cholesky reduction, as in the textbook
/// `K phi = omega^2 M phi`), with `phi_1` M-normalized.
fn first_mode(m: &DMatrix<f64>, k: &DMatrix<f64>) -> (f64, DVector<f64>) {
    let l = m.clone().cholesky().unwrap().l();
    let linv = l.try_inverse().unwrap();
    let a = &linv * k * linv.transpose();
    let eig = a.symmetric_eigen();
    let j = eig.eigenvalues.imin();
    let phi = linv.transpose() * eig.eigenvectors.column(j);
    (eig.eigenvalues[j].sqrt(), phi)
}

/// `ln(x(0) / x(N T_d)) / (N T_d)` from samples one damped period apart:
/// a single damped mode is `A exp(-zeta omega t) cos(omega_d t + phi)`, so
/// samples `T_d = 2 pi / omega_d` apart differ by `exp(-zeta omega T_d)`
/// exactly (the logarithmic decrement over `T_d`), whatever the phase.
fn decay_rate(samples: &[f64], period: f64) -> f64 {
    let n = samples.len() - 1;
    (samples[0] / samples[n]).ln() / (n as f64 * period)
}

/// One bending mode: the initial state is the mode itself. The scene runs
/// through `kanegen simulate`'s own path (`run_with`, exact propagator at
/// output times one damped period apart, 10 periods). Expected `zeta
/// omega_1` with `omega_1 = sqrt(K_11 / M_11)` of the undamped assembly;
/// tolerance 1e-6 relative (the issue's), the propagator is exact to
/// round-off.
#[test]
fn free_decay_of_one_mode_matches_zeta_omega() {
    let zeta: f64 = 0.02;
    let mut scene = parse(&at_rest(
        "axial = 0\nu2 = 1\nu3 = 0",
        &format!("[damping]\nu2 = {zeta}"),
    ));
    let undamped = assemble_with(
        &parse(&at_rest("axial = 0\nu2 = 1\nu3 = 0", "")),
        Specialize::Scene,
    )
    .unwrap();
    let m = undamped.system.mass_matrix()[(0, 0)];
    let k = undamped.system.elastic_stiffness()[(0, 0)];
    let omega = (k / m).sqrt();
    // HDV's bending family is the clamped-free beam's eigenfunctions, so one
    // mode gives the exact first frequency `(beta_1 L)^2 sqrt(EI / (rho
    // L^4))`, `(beta_1 L)^2 = 3.516015` (Blevins, Formulas for natural
    // frequency and mode shape, table 8-1): a check of the reference itself.
    let cantilever = 3.516_015 * (1.4e4f64 / (1.2 * 1e4)).sqrt();
    assert!(
        (omega - cantilever).abs() < 1e-6 * cantilever,
        "{omega} vs {cantilever}"
    );
    let period = 2.0 * std::f64::consts::PI / (omega * (1.0 - zeta * zeta).sqrt());
    scene.solve.output_every = period;
    scene.solve.t_end = 10.0 * period;
    scene.solve.rtol = 1e-13;
    scene.solve.atol = 1e-16;
    let h = run_with(&scene, Specialize::Scene, &|_| {}).unwrap();
    assert!(h.stop.is_none(), "{:?}", h.stop);
    let tip = h.column("tip_u2").unwrap();
    assert_eq!(tip.len(), 11);
    let rate = decay_rate(&tip, period);
    let want = zeta * omega;
    let rel = (rate - want).abs() / want;
    eprintln!(
        "1 mode: omega_1 = {omega:.12} rad/s, zeta omega = {want:.12e}, measured {rate:.12e}, relative {rel:.2e}"
    );
    assert!(
        rel < 1e-6,
        "decay rate {rate} vs zeta omega_1 {want} (relative {rel:e})"
    );
}

/// Three bending modes, started in the first eigenvector of the field's
/// `(K_ff, M_ff)`: modal damping keeps the mode uncoupled, so its
/// coordinate `phi_1^T M q` decays at `zeta omega_1` (tolerance 1e-6
/// relative; exact propagator, 10 damped periods) and the other modes stay
/// unexcited.
#[test]
fn free_decay_of_the_first_of_three_modes_matches_zeta_omega() {
    let zeta: f64 = 0.02;
    let scene = parse(&at_rest(
        "axial = 0\nu2 = 3\nu3 = 0",
        &format!("[damping]\nu2 = {zeta}"),
    ));
    let a = assemble_with(&scene, Specialize::Scene).unwrap();
    let sys = &a.system;
    let n = sys.coordinate_count();
    assert_eq!(n, 3);
    let m = sys.mass_matrix().clone();
    let (omega, phi) = first_mode(&m, sys.elastic_stiffness());
    let period = 2.0 * std::f64::consts::PI / (omega * (1.0 - zeta * zeta).sqrt());
    let mut y0 = DVector::zeros(2 * n);
    y0.rows_mut(0, n).copy_from(&(&phi * 1e-3));
    let times: Vec<f64> = (0..=10).map(|k| k as f64 * period).collect();
    let mut options = SolverOptions::with_method(Method::Exact);
    options.h0 = Some(period);
    let sol = solve(sys, 0.0, &y0, &times, &options).unwrap();
    let modal: Vec<f64> = sol
        .states
        .iter()
        .map(|y| phi.dot(&(&m * y.rows(0, n))))
        .collect();
    let rate = decay_rate(&modal, period);
    let want = zeta * omega;
    let rel = (rate - want).abs() / want;
    eprintln!(
        "3 modes: omega_1 = {omega:.12} rad/s, zeta omega = {want:.12e}, measured {rate:.12e}, relative {rel:.2e}"
    );
    assert!(
        rel < 1e-6,
        "decay rate {rate} vs zeta omega_1 {want} (relative {rel:e})"
    );
    // The rest of the state stays in mode 1: q(t) = (phi^T M q) phi.
    for y in &sol.states {
        let q = y.rows(0, n).into_owned();
        let rest = &q - &phi * phi.dot(&(&m * &q));
        assert!(rest.amax() < 1e-9 * 1e-3, "other modes excited: {rest}");
    }
}

/// Damping `u2` alone on a spinning HDV beam (coupled fields, motion-
/// dependent stiffness): mass, stiffness and forcing are those of the
/// undamped scene exactly, and the velocity matrix differs only in the
/// `u2`-`u2` block, by the damping matrix (compared entry by entry, exactly:
/// the same assembly with one added block).
#[test]
fn damping_one_field_leaves_the_others_equations_untouched() {
    let spin = |damping: &str| {
        format!(
            "model = \"hdv\"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 2
u2 = 3
u3 = 2
[motion]
w3 = {{ kind = \"constant\", value = 2.0 }}
w1 = {{ kind = \"constant\", value = 0.5 }}
[initial]
tip_u2 = 0.01
tip_u3 = 0.01
{damping}
[solve]
t_end = 1.0
output_every = 0.1
"
        )
    };
    let plain = assemble_with(&parse(&spin("")), Specialize::Off).unwrap();
    let damped = assemble_with(&parse(&spin("[damping]\nu2 = 0.05")), Specialize::Off).unwrap();
    let (p, d) = (&plain.system, &damped.system);
    assert_eq!(p.coordinate_layout(), d.coordinate_layout());
    assert_eq!(p.mass_matrix(), d.mass_matrix());
    assert_eq!(p.stiffness_at(0.3), d.stiffness_at(0.3));
    assert_eq!(p.forcing_at(0.3), d.forcing_at(0.3));
    let blk = d
        .coordinate_layout()
        .iter()
        .find(|b| b.field == "u2")
        .unwrap()
        .clone();
    let (gp, gd) = (p.gyroscopic_at(0.3), d.gyroscopic_at(0.3));
    let c = d.damping_matrix();
    assert!(c.amax() > 0.0);
    let inside = |i: usize| (blk.offset..blk.offset + blk.count).contains(&i);
    for i in 0..gp.nrows() {
        for j in 0..gp.ncols() {
            if inside(i) && inside(j) {
                assert_eq!(gd[(i, j)], gp[(i, j)] + c[(i, j)], "({i}, {j})");
            } else {
                assert_eq!(
                    gd[(i, j)],
                    gp[(i, j)],
                    "({i}, {j}) outside the u2 block changed"
                );
                assert_eq!(c[(i, j)], 0.0);
            }
        }
    }
    // The damped block is the field's own modal damping.
    let o = blk.offset;
    let k = blk.count;
    let m_ff = d.mass_matrix().view((o, o), (k, k)).into_owned();
    let k_ff = d.elastic_stiffness().view((o, o), (k, k)).into_owned();
    let want = kanegen_runtime::generic::damping::modal_damping(&m_ff, &k_ff, 0.05).unwrap();
    assert_eq!(c.view((o, o), (k, k)).into_owned(), want);
}

/// The shipped example runs and decays as its comment says: the output
/// holds every 0.05 s, so the peaks are sampled, not exact; the envelope
/// over the last damped period against the first is
/// `exp(-zeta omega_1 (t_last - t_first))` to 1e-2 relative (a sampled
/// peak, within 0.025 s of the true one, is low by at most `1 -
/// cos(omega_d 0.025) = 4.5e-3`, in either window). The exact check is
/// [`free_decay_of_one_mode_matches_zeta_omega`].
#[test]
fn the_shipped_example_decays_at_zeta_omega() {
    let scene = Scene::load(&root().join("examples/scenes/damped-free-decay.toml")).unwrap();
    assert_eq!(scene.damping, [("u2".to_string(), 0.02)]);
    let h = run_with(&scene, Specialize::Scene, &|_| {}).unwrap();
    assert!(h.stop.is_none());
    let tip = h.column("tip_u2").unwrap();
    let omega = 3.516_015 * (1.4e4f64 / (1.2 * 1e4)).sqrt();
    let zeta: f64 = 0.02;
    let period = 2.0 * std::f64::consts::PI / (omega * (1.0 - zeta * zeta).sqrt());
    let peak = |from: f64| {
        h.times
            .iter()
            .zip(&tip)
            .filter(|(t, _)| **t >= from && **t < from + period)
            .fold(0.0f64, |m, (_, v)| m.max(v.abs()))
    };
    let (t0, t1) = (0.0, 16.0 * period);
    let measured = peak(t1) / peak(t0);
    let want = (-zeta * omega * (t1 - t0)).exp();
    assert!(
        (measured - want).abs() < 1e-2 * want,
        "envelope ratio {measured} vs {want}"
    );
}

/// `kanegen frequencies --damping u2=0.02` (the library's `Request`): at
/// rest the u2 field's modes are its own elastic modes, so every one of them
/// has `damping_ratio` 0.02 exactly (to 1e-9: the companion eigensolver's
/// accuracy), while the undamped u3 modes keep 0; the damped frequency is
/// `omega_k sqrt(1 - zeta^2)` against the undamped run's `omega_k`.
#[test]
fn frequencies_report_the_scene_style_modal_damping_ratios() {
    use kanegen_engine::campbell::{Request, compute, damping_ratio};
    let zeta = 0.02;
    let request = |damping: Vec<(String, f64)>| Request {
        model: "hdv".into(),
        modes: vec![0, 3, 2],
        speeds: "0:0:1".into(),
        damping,
        ..Request::default()
    };
    let damped = compute(&request(vec![("u2".into(), zeta)])).unwrap();
    let plain = compute(&request(Vec::new())).unwrap();
    let (a, b) = (&damped.sweeps[1].analyses[0], &plain.sweeps[1].analyses[0]);
    assert_eq!(damped.sweeps[1].label, "HDV");
    let smax = a
        .modes
        .iter()
        .fold(0.0f64, |m, x| m.max(x.eigenvalue.norm()));
    let mut seen = 0;
    for field in ["u2", "u3"] {
        let got: Vec<_> = a
            .modes
            .iter()
            .filter(|m| m.dominant_field() == field)
            .collect();
        let undamped = b.frequencies_of(field);
        assert_eq!(got.len(), undamped.len());
        for (m, w) in got.iter().zip(&undamped) {
            let z = damping_ratio(m, smax);
            let want = if field == "u2" { zeta } else { 0.0 };
            assert!((z - want).abs() <= 1e-9, "{field}: zeta {z}, want {want}");
            let wd = w * (1.0 - want * want).sqrt();
            assert!(
                (m.frequency - wd).abs() <= 1e-9 * wd,
                "{field}: frequency {} vs {wd}",
                m.frequency
            );
            seen += 1;
        }
    }
    assert_eq!(seen, 5);

    // Bad input names the flag and the key.
    let e = compute(&request(vec![("u9".into(), 0.1)])).err().unwrap();
    assert!(e.reason.contains("--damping u9=0.1"), "{}", e.reason);
    let e = compute(&request(vec![("u2".into(), 1.5)])).err().unwrap();
    assert!(e.reason.contains("below 1"), "{}", e.reason);
    let e = compute(&request(vec![("axial".into(), 0.1)]))
        .err()
        .unwrap();
    assert!(e.reason.contains("no modes"), "{}", e.reason);
}
