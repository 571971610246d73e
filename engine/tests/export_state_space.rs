//! `kanegen export state-space` against the engine's own answers: the poles
//! of `A` against the gyroscopic eigen-analysis of `kanegen frequencies`
//! (`kanegen_engine::campbell`), the free response `expm(A t) x0` against
//! `kanegen simulate`'s integration (`kanegen_engine::run`), and the scenes
//! the format cannot carry.

use std::path::Path;

use kanegen_engine::campbell::{self, Request};
use kanegen_engine::export::state_space::{StateSpace, state_space, state_space_json};
use kanegen_engine::run::{Specialize, assemble_with, run_with};
use kanegen_engine::{History, Scene};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{DMatrix, DVector};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

fn load(name: &str) -> Scene {
    Scene::load(&root().join("examples/scenes").join(name)).unwrap()
}

fn parse(text: &str) -> Scene {
    Scene::parse(text, "inline.toml", root()).unwrap()
}

/// The contract's reference scene: HDV spinning at a constant w1 = 3 rad/s.
const SCENE: &str = "spin-axial-constant.toml";

const BEAM: &str = "model = \"hdv\"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
";

/// The largest deviation of the linear outputs of `ss` (from the states
/// `x(t_i)`) from the run's, over the peak |output| of the run.
fn relative_output_error(ss: &StateSpace, run: &History, states: &[DVector<f64>]) -> (f64, f64) {
    let linear: Vec<usize> = (0..ss.outputs.len())
        .filter(|k| !ss.linearized_outputs.contains(&ss.outputs[*k]))
        .collect();
    assert!(!linear.is_empty());
    let (mut err, mut peak) = (0.0f64, 0.0f64);
    for (i, x) in states.iter().enumerate() {
        let y = &ss.c * x + &ss.y_offset;
        for &k in &linear {
            let col = run
                .outputs
                .iter()
                .position(|o| *o == ss.outputs[k])
                .unwrap();
            let v = run.row(i)[col];
            peak = peak.max(v.abs());
            err = err.max((y[k] - v).abs());
        }
    }
    (err / peak, peak)
}

/// `expm([[A, f], [0, 0]] t) [x0; 1]`: the exact affine response.
fn affine_response(ss: &StateSpace, times: &[f64]) -> Vec<DVector<f64>> {
    let n = ss.a.nrows();
    let mut aug = DMatrix::zeros(n + 1, n + 1);
    aug.view_mut((0, 0), (n, n)).copy_from(&ss.a);
    aug.view_mut((0, n), (n, 1)).copy_from(&ss.f);
    let mut z0 = DVector::zeros(n + 1);
    z0.rows_mut(0, n).copy_from(&ss.x0);
    z0[n] = 1.0;
    times
        .iter()
        .map(|t| ((&aug * *t).exp() * &z0).rows(0, n).into_owned())
        .collect()
}

#[test]
fn poles_are_the_frequencies_of_kanegen_frequencies() {
    let scene = load(SCENE);
    let ss = state_space(&scene, None).unwrap();
    let request = Request {
        model: "hdv".into(),
        modes: vec![1, 2, 2],
        spin: "w1".into(),
        speeds: "3:3:1".into(),
        length: 10.0,
        mass_per_length: 1.2,
        ea: 2.8e7,
        ei: 1.4e4,
        ..Request::default()
    };
    let computed = campbell::compute(&request).unwrap();
    let modes = &computed.sweeps[1].analyses[0].modes;
    assert_eq!(computed.sweeps[1].label, "HDV");
    let poles = ss.a.complex_eigenvalues();
    let upper: Vec<_> = poles.iter().filter(|p| p.im > 0.0).collect();
    assert_eq!(upper.len(), ss.a.nrows() / 2, "{poles}");
    // Each pole of A (Im > 0) is one of the eigenvalues of the gyroscopic
    // problem, to 1e-9 relative; a mode the export does not have belongs
    // to a field the scene's specialization dropped (here the axial field,
    // which nothing excites or couples at w1 alone).
    let mut matched = vec![false; modes.len()];
    let mut worst = 0.0f64;
    for p in &upper {
        let (k, rel) = modes
            .iter()
            .enumerate()
            .map(|(k, m)| (k, (m.eigenvalue - **p).norm() / m.eigenvalue.norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(!matched[k], "two poles matched mode {k}");
        matched[k] = true;
        worst = worst.max(rel);
    }
    eprintln!("poles vs kanegen frequencies: worst relative difference {worst:.3e}");
    assert!(worst < 1e-9, "worst relative pole error {worst:e}");
    for (k, m) in modes.iter().enumerate() {
        if !matched[k] {
            let field = m.dominant_field();
            assert!(
                !ss.states
                    .iter()
                    .any(|s| s.starts_with(&format!("{field}["))),
                "mode {k} ({} rad/s, field {field}) has no pole",
                m.frequency
            );
        }
    }
}

#[test]
fn free_response_is_kanegen_simulate() {
    let mut scene = load(SCENE);
    scene.solve.output_every = 0.05;
    let ss = state_space(&scene, None).unwrap();
    assert!(ss.f.iter().all(|v| *v == 0.0), "no forcing at w1 alone");
    assert_eq!(ss.linearized_outputs, ["tip_u1"]);
    let run = run_with(&scene, Specialize::Scene, &|_| {}).unwrap();
    assert!(run.stop.is_none());
    let states: Vec<_> = run
        .times
        .iter()
        .map(|t| (&ss.a * *t).exp() * &ss.x0)
        .collect();
    let (rel, peak) = relative_output_error(&ss, &run, &states);
    eprintln!("expm(A t) x0 vs kanegen simulate: {rel:.3e} of the peak {peak}");
    assert!(rel < 1e-9, "{rel:e}");
    // x0 is the scene's: tip_u2 starts at 0.1.
    let k = ss.outputs.iter().position(|o| o == "tip_u2").unwrap();
    assert!(((&ss.c * &ss.x0)[k] - 0.1).abs() < 1e-15);
}

#[test]
fn json_has_the_documented_fields_and_shapes() {
    let scene = load(SCENE);
    let v: serde_json::Value =
        serde_json::from_str(&state_space_json(&scene, None).unwrap()).unwrap();
    let n = v["states"].as_array().unwrap().len();
    assert_eq!(n, 8);
    assert_eq!(v["states"][0], "u2[0]");
    assert_eq!(v["states"][4], "der(u2[0])");
    assert_eq!(v["A"].as_array().unwrap().len(), n);
    assert!(
        v["A"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r.as_array().unwrap().len() == n)
    );
    assert_eq!(v["B"], serde_json::json!([]));
    assert_eq!(v["D"], serde_json::json!([]));
    assert_eq!(v["inputs"], serde_json::json!([]));
    assert_eq!(v["C"].as_array().unwrap().len(), 3);
    assert_eq!(v["x0"].as_array().unwrap().len(), n);
    assert_eq!(v["at"], serde_json::Value::Null);
    assert_eq!(v["model"], "hdv");
    assert!(v["generator"].as_str().unwrap().starts_with("kanegen "));
    assert!(
        v["generated"]
            .as_str()
            .unwrap()
            .starts_with("@generated by kanegen")
    );
    assert_eq!(v["linearized_outputs"], serde_json::json!(["tip_u1"]));
}

#[test]
fn time_varying_scene_needs_at_and_freezes_there() {
    let scene = load("spin-up-ts15.toml");
    let err = state_space(&scene, None).unwrap_err().to_string();
    assert!(err.contains("`w3` varies in time (spin-up)"), "{err}");
    assert!(err.contains("--at TIME"), "{err}");
    assert!(err.contains("spin-up-ts15.toml"), "{err}");

    // Inside the ramp: A x is the system's right-hand side at that time
    // minus its forcing (the runtime's structured path, not the matrices
    // the export sums), at random-ish states.
    let t = 7.5;
    let ss = state_space(&scene, Some(t)).unwrap();
    assert_eq!(ss.at, Some(t));
    let asm = assemble_with(&scene, Specialize::Scene).unwrap();
    let n2 = ss.a.nrows();
    let zero = DVector::zeros(n2);
    let mut base = DVector::zeros(n2);
    asm.system.rhs_inplace(t, &zero, &mut base);
    assert!((&base - &ss.f).norm() <= 1e-12 * base.norm().max(1.0), "f");
    let mut worst = 0.0f64;
    for seed in 0..4u32 {
        let x = DVector::from_fn(n2, |i, _| ((i as f64 + 1.0) * (seed as f64 + 1.7)).sin());
        let mut dx = DVector::zeros(n2);
        asm.system.rhs_inplace(t, &x, &mut dx);
        let ax = &ss.a * &x + &ss.f;
        worst = worst.max((&ax - &dx).norm() / dx.norm());
    }
    assert!(worst < 1e-12, "{worst:e}");

    // After the ramp (T = 15 s) the motion is a constant w3 = 6: the frozen
    // system is the constant-spin scene's.
    let frozen = state_space(&scene, Some(20.0)).unwrap();
    let mut constant = scene.clone();
    constant.motion = vec![("w3".into(), kanegen_engine::Signal::Constant { value: 6.0 })];
    let steady = state_space(&constant, None).unwrap();
    let rel = (&frozen.a - &steady.a).norm() / steady.a.norm();
    assert!(rel < 1e-12, "{rel:e}");

    let err = state_space(&scene, Some(f64::NAN)).unwrap_err().to_string();
    assert!(err.contains("--at"), "{err}");
}

#[test]
fn an_input_that_multiplies_the_state_is_refused() {
    let scene = parse(&format!(
        "{BEAM}[modes]\naxial = 0\nu2 = 2\nu3 = 0\n[motion]\nw3 = {{ kind = \"input\" }}\n[initial]\ntip_u2 = 0.1\n[solve]\nt_end = 1.0\noutput_every = 0.1\n"
    ));
    let err = state_space(&scene, None).unwrap_err().to_string();
    assert!(err.contains("the input `"), "{err}");
    assert!(err.contains("w3"), "{err}");
    assert!(
        err.contains("multiplies the state in the term `u2 equations:"),
        "{err}"
    );
    assert!(err.contains("inline.toml"), "{err}");
}

#[test]
fn a_lateral_input_is_a_column_of_b() {
    // v2 enters HDV's u2 equations only as the forcing -dv2 int rho u2_i
    // (with no spin): a column of B for dv2, a zero column for v2.
    let text = |motion: &str| {
        format!(
            "{BEAM}[modes]\naxial = 0\nu2 = 3\nu3 = 0\n[motion]\n{motion}\n[initial]\ntip_u2 = 0.1\n[solve]\nt_end = 1.0\noutput_every = 0.1\n"
        )
    };
    let ss = state_space(&parse(&text("v2 = { kind = \"input\" }")), None).unwrap();
    assert_eq!(ss.inputs, ["v2", "dv2"]);
    assert_eq!(ss.b.shape(), (6, 2));
    assert_eq!(ss.d.shape(), (3, 2));
    assert!(ss.b.column(0).iter().all(|v| *v == 0.0));
    assert!(ss.b.column(1).norm() > 0.0);
    assert!(ss.f.iter().all(|v| *v == 0.0));
    // The same scene with dv2 = 2 prescribed (v2 = 2 t) has forcing 2 B_dv2.
    let driven = state_space(&parse(&text("v2 = { kind = \"ramp\", rate = 2.0 }")), None).unwrap();
    let rel = (&driven.f - ss.b.column(1) * 2.0).norm() / driven.f.norm();
    assert!(rel < 1e-14, "{rel:e}");
    assert!((&driven.a - &ss.a).norm() <= 1e-14 * ss.a.norm());
    let v: serde_json::Value = serde_json::from_str(&ss.to_json().unwrap()).unwrap();
    assert_eq!(v["B"].as_array().unwrap().len(), 6);
    assert_eq!(
        v["D"],
        serde_json::json!([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    );
}

#[test]
fn constant_forcing_is_carried_in_f() {
    // A constant spin w3 = 2 loads the axial field centrifugally: the
    // system is affine, x' = A x + f, and its exact response
    // expm([[A, f], [0, 0]] t) [x0; 1] is kanegen simulate's.
    let scene = parse(&format!(
        "{BEAM}[modes]\naxial = 1\nu2 = 2\nu3 = 0\n[motion]\nw3 = {{ kind = \"constant\", value = 2.0 }}\n[initial]\ntip_u2 = 0.1\n[solve]\nt_end = 2.0\noutput_every = 0.05\n"
    ));
    let ss = state_space(&scene, None).unwrap();
    assert!(ss.f.norm() > 0.0, "centrifugal forcing");
    let run = run_with(&scene, Specialize::Scene, &|_| {}).unwrap();
    let states = affine_response(&ss, &run.times);
    let (rel, peak) = relative_output_error(&ss, &run, &states);
    eprintln!("affine response vs kanegen simulate: {rel:.3e} of the peak {peak}");
    assert!(rel < 1e-9, "{rel:e}");
    // Leaving f out would be visibly wrong (the test can fail).
    let homogeneous: Vec<_> = run
        .times
        .iter()
        .map(|t| (&ss.a * *t).exp() * &ss.x0)
        .collect();
    let (without, _) = relative_output_error(&ss, &run, &homogeneous);
    assert!(without > 1e-6, "{without:e}");
}

/// Modal damping reaches `A`: a beam at rest with one bending mode and
/// `[damping] u2 = zeta` has the poles `-zeta omega +- i omega sqrt(1 -
/// zeta^2)` with `omega = 3.516015 sqrt(EI / (rho L^4))` (the clamped-free
/// beam's first frequency, Blevins table 8-1; HDV's bending family is its
/// eigenfunctions), at the scene's and at other beam properties (the
/// damping follows them). Tolerance 1e-6 relative (the 7 digits of the
/// tabulated `(beta L)^2`).
#[test]
fn modal_damping_gives_the_damped_poles() {
    let zeta: f64 = 0.03;
    for (length, rho, ei) in [(10.0f64, 1.2f64, 1.4e4f64), (6.0, 2.5, 3.0e4)] {
        let text = format!(
            "model = \"hdv\"
[beam]
length = {length}
mass_per_length = {rho}
ea = 2.8e7
ei_zz = {ei}
ei_yy = {ei}
[modes]
axial = 0
u2 = 1
u3 = 0
[initial]
tip_u2 = 0.01
[damping]
u2 = {zeta}
[solve]
t_end = 1.0
output_every = 0.1
"
        );
        let ss = state_space(&parse(&text), None).unwrap();
        assert_eq!(ss.a.shape(), (2, 2));
        let omega = 3.516_015 * (ei / (rho * length.powi(4))).sqrt();
        let poles = ss.a.complex_eigenvalues();
        for p in poles.iter() {
            let (re, im) = (p.re, p.im.abs());
            assert!(
                (re + zeta * omega).abs() < 1e-6 * zeta * omega,
                "L = {length}: real part {re} vs {}",
                -zeta * omega
            );
            let wd = omega * (1.0 - zeta * zeta).sqrt();
            assert!((im - wd).abs() < 1e-6 * wd, "L = {length}: {im} vs {wd}");
        }
    }
}
