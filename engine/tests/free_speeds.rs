//! A free hub through the engine (issue 14, the run time): the shipped
//! `examples/scenes/hub-slew.toml` (a bang-bang torque slew of the hub of
//! `hub-beam.kane`) simulates, and the hub turns by the rigid-body
//! estimate; the exponential methods refuse a free speed in the scene's
//! words; a free speed's initial value reaches the state; the methods for
//! nonlinear systems agree on it.

use kanegen_engine::Scene;
use kanegen_engine::run::{Specialize, run, run_with};
use std::path::Path;

fn slew() -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/hub-slew.toml");
    Scene::load(&path).expect("hub-slew.toml")
}

fn column(h: &kanegen_engine::run::History, name: &str) -> Vec<f64> {
    let k = h.outputs.iter().position(|o| o == name).unwrap();
    let m = h.outputs.len();
    (0..h.times.len()).map(|i| h.values[i * m + k]).collect()
}

#[test]
fn hub_slew_turns_by_the_rigid_body_estimate() {
    let h = run(&slew(), &|_| {}).unwrap();
    assert!(h.stop.is_none(), "{:?}", h.stop);
    let names: Vec<&str> = h.outputs.iter().map(String::as_str).collect();
    assert_eq!(&names[..2], &["w3", "theta3"]);
    let theta = column(&h, "theta3");
    let w3 = column(&h, "w3");
    // After the slew (t >= 4 s) the total angular momentum is zero (the two
    // torque impulses cancel), so the system's mean angle stays put and the
    // hub's angle rings about it. The scene's rigid-body arithmetic: 1 rad
    // (alpha t1^2 with alpha = T0 / J_tot, its comments). Tolerance: the
    // hub's mean angle over 4..6 s within 0.02 rad of 1 (the ringing's
    // amplitude is ~0.04 rad and the beam's mean deflection moves the
    // hub's mean angle off the system's), and the mean w3 within 0.02 rad/s
    // of 0.
    let after: Vec<usize> = (0..h.times.len()).filter(|&i| h.times[i] >= 4.0).collect();
    let mean = |v: &[f64]| after.iter().map(|&i| v[i]).sum::<f64>() / after.len() as f64;
    let (theta_mean, w3_mean) = (mean(&theta), mean(&w3));
    eprintln!("hub slew: mean theta3 over 4..6 s = {theta_mean}, mean w3 = {w3_mean}");
    assert!((theta_mean - 1.0).abs() < 0.02, "{theta_mean}");
    assert!(w3_mean.abs() < 0.02, "{w3_mean}");
    // Peak speed near alpha t1 = 0.5 rad/s is exceeded by the flexible
    // hub (the beam lags), but the angle at t1 = 2 s is the rigid
    // alpha t1^2 / 2 = 0.5 rad within the ringing.
    let k2 = h
        .times
        .iter()
        .position(|t| (*t - 2.0).abs() < 1e-9)
        .unwrap();
    assert!((theta[k2] - 0.5).abs() < 0.05, "{}", theta[k2]);
}

#[test]
fn exponential_methods_refuse_a_free_speed() {
    for method in ["magnus4", "exact"] {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/hub-slew.toml"),
        )
        .unwrap()
        .replace("method = \"auto\"", &format!("method = \"{method}\""));
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes");
        let scene = Scene::parse(&text, "hub-slew.toml", &dir).unwrap();
        let e = run_with(&scene, Specialize::Off, &|_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("free speed w3"), "{e}");
        assert!(e.contains(method), "{e}");
    }
}

#[test]
fn initial_spin_is_kept_without_torque() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes");
    let text = std::fs::read_to_string(dir.join("hub-slew.toml"))
        .unwrap()
        .replace(
            "T = { kind = \"table\", file = \"hub-slew-torque.csv\" }",
            "",
        )
        .replace("w3 = 0.0 ", "w3 = 0.3 ")
        .replace("t_end = 6.0", "t_end = 1.0");
    let scene = Scene::parse(&text, "spin.toml", &dir).unwrap();
    let h = run(&scene, &|_| {}).unwrap();
    let theta = column(&h, "theta3");
    let w3 = column(&h, "w3");
    // Undeformed start with no torque: the centrifugal stretch is the only
    // disturbance, so w3 stays 0.3 to 1e-3 and theta3(1) = 0.3 to 1e-3.
    assert!(w3.iter().all(|w| (w - 0.3).abs() < 1e-3), "{w3:?}");
    assert!((theta.last().unwrap() - 0.3).abs() < 1e-3, "{theta:?}");
}

/// Every method that integrates non-affine systems runs the free hub and
/// agrees with Radau5: the first second of the slew at rtol 1e-9, where the
/// methods' own errors are about 1e-9 of the state's scale (measured over
/// the whole 6 s at rtol 1e-10: SDIRK4 1.3e-10, DOP853 5.1e-12 from
/// Radau5). Tolerance 1e-6 of each output's peak.
#[test]
fn methods_agree_on_the_free_hub() {
    let at = |method: &str| {
        let mut s = slew();
        s.solve.t_end = 1.0;
        s.solve.method = method.into();
        s.solve.rtol = 1e-9;
        s.solve.atol = 1e-11;
        let h = run(&s, &|_| {}).unwrap();
        assert!(h.stop.is_none(), "{method}: {:?}", h.stop);
        h
    };
    let reference = at("radau5");
    for method in ["sdirk4", "dop853", "auto"] {
        let h = at(method);
        for name in ["w3", "theta3", "tip_u2"] {
            let (a, b) = (column(&reference, name), column(&h, name));
            let peak = a.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            let diff = a
                .iter()
                .zip(&b)
                .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()));
            assert!(
                diff <= 1e-6 * peak,
                "{method} {name}: {diff:e} of peak {peak:e}"
            );
        }
    }
}
