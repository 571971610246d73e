//! Issue 14 (dissipation) through the engine: `kanegen frequencies`'
//! `damping_ratio` column and the state-space export of the Kelvin-Voigt
//! beam (`examples/models/kelvin-voigt.kane`), whose damping matrix is
//! `eta K`: at rest, bending mode `k` has `zeta_k = eta omega_k / 2` and the
//! damped frequency `omega_k sqrt(1 - zeta_k^2)`, `omega_k = beta_k^2
//! sqrt(EI / (rho L^4))` (the exact cantilever value; the shipped modes are
//! the exact eigenfunctions).

use std::path::Path;

use kanegen_engine::Scene;
use kanegen_engine::campbell::{self, HEADER, Request};
use kanegen_engine::export::state_space::state_space;
use kanegen_engine::run::{Specialize, run_with};
use kanegen_runtime::modes::cantilever_root;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

const EI: f64 = 1.4e4;

fn omega(k: usize, ei: f64) -> f64 {
    cantilever_root(k).powi(2) * (ei / (1.2 * 10.0f64.powi(4))).sqrt()
}

#[test]
fn frequencies_csv_reports_the_stiffness_proportional_damping_ratios() {
    let eta = 1e-3;
    let model = root().join("examples/models/kelvin-voigt.kane");
    let request = Request {
        model: model.to_string_lossy().into_owned(),
        modes: vec![0, 3, 3],
        spin: "w3".into(),
        speeds: "0:0:1".into(),
        ei: EI,
        // Distinct planes (EIyy = 2 EI) so that no two modes coincide.
        constants: vec![("eta".into(), eta), ("EIyy".into(), 2.0 * EI)],
        ..Request::default()
    };
    let computed = campbell::compute(&request).unwrap();
    let mut csv = Vec::new();
    campbell::write_csv(&mut csv, &computed, &request).unwrap();
    let csv = String::from_utf8(csv).unwrap();
    let mut lines = csv.lines();
    // The contract: the old columns, then `damping_ratio` at the end.
    assert_eq!(
        lines.next().unwrap(),
        "speed,mode,frequency,dimensionless,growth_rate,field,model,stable,damping_ratio"
    );
    assert!(HEADER.ends_with(",stable,damping_ratio"));
    let mut seen = [0usize; 2];
    for line in lines {
        let c: Vec<&str> = line.split(',').collect();
        assert_eq!(c.len(), 9, "{line}");
        let (field, f, zeta): (&str, f64, f64) =
            (c[5], c[2].parse().unwrap(), c[8].parse().unwrap());
        let (slot, ei) = match field {
            "u2" => (0, EI),
            "u3" => (1, 2.0 * EI),
            other => panic!("unexpected field {other}"),
        };
        let w = omega(seen[slot], ei);
        seen[slot] += 1;
        let expected = eta * w / 2.0;
        assert!(
            (zeta - expected).abs() <= 1e-9 * expected,
            "{line}: zeta {zeta} vs {expected}"
        );
        let wd = w * (1.0 - expected * expected).sqrt();
        assert!((f - wd).abs() <= 1e-9 * wd, "{line}: {f} vs {wd}");
        assert_eq!(c[7], "true", "{line}");
    }
    assert_eq!(seen, [3, 3]);
}

#[test]
fn undamped_models_report_zero_damping_ratios() {
    let request = Request {
        model: "hdv".into(),
        modes: vec![0, 2, 2],
        speeds: "0:2:1".into(),
        ..Request::default()
    };
    let computed = campbell::compute(&request).unwrap();
    let mut csv = Vec::new();
    campbell::write_csv(&mut csv, &computed, &request).unwrap();
    let csv = String::from_utf8(csv).unwrap();
    for line in csv.lines().skip(1) {
        assert!(line.ends_with(",0"), "{line}");
    }
}

const DAMPED: &str = r#"
model = "../models/kelvin-voigt.kane"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[constants]
eta = 0.01
[modes]
axial = 0
u2 = 3
u3 = 0
[initial]
tip_u2 = 0.1
[solve]
t_end = 5.0
method = "dop853"
rtol = 1e-11
atol = 1e-13
output_every = 0.05
outputs = ["tip_u2"]
"#;

fn damped_scene() -> Scene {
    Scene::parse(DAMPED, "damped.toml", &root().join("examples/scenes")).unwrap()
}

/// The state-space `A` of the damped beam at rest has the poles
/// `-zeta_k omega_k +- i omega_k sqrt(1 - zeta_k^2)` (1e-9 relative), and
/// `expm(A t) x0` is `kanegen simulate`'s decaying response (1e-8 of the
/// peak, the integration's tolerance).
#[test]
fn state_space_of_the_damped_beam() {
    let scene = damped_scene();
    let ss = state_space(&scene, None).unwrap();
    assert_eq!(ss.a.nrows(), 6);
    let mut poles: Vec<_> =
        ss.a.complex_eigenvalues()
            .iter()
            .copied()
            .filter(|p| p.im > 0.0)
            .collect();
    poles.sort_by(|a, b| a.im.total_cmp(&b.im));
    assert_eq!(poles.len(), 3);
    for (k, p) in poles.iter().enumerate() {
        let w = omega(k, EI);
        let zeta = 0.01 * w / 2.0;
        let expected = nalgebra::Complex::new(-zeta * w, w * (1.0 - zeta * zeta).sqrt());
        let rel = (p - expected).norm() / w;
        assert!(rel < 1e-9, "pole {k}: {p} vs {expected}: {rel:e}");
    }
    let run = run_with(&scene, Specialize::Scene, &|_| {}).unwrap();
    assert!(run.stop.is_none());
    let col = run.outputs.iter().position(|o| o == "tip_u2").unwrap();
    let k = ss.outputs.iter().position(|o| o == "tip_u2").unwrap();
    let (mut err, mut peak, mut last) = (0.0f64, 0.0f64, 0.0f64);
    for (i, t) in run.times.iter().enumerate() {
        let x = (&ss.a * *t).exp() * &ss.x0;
        let y = (&ss.c * x + &ss.y_offset)[k];
        let v = run.row(i)[col];
        peak = peak.max(v.abs());
        err = err.max((y - v).abs());
        last = v.abs();
    }
    eprintln!(
        "damped expm(A t) x0 vs simulate: {:.3e} of the peak {peak}",
        err / peak
    );
    assert!(err / peak < 1e-8, "{:e}", err / peak);
    // It decays: exp(-eta omega_1^2 / 2 * 5 s) = 0.70 of the first mode.
    assert!(last < 0.9 * peak, "{last} vs {peak}");
}
