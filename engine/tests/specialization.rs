//! Run-time specialization (issue 13): every seed scene, run with the
//! generator's `specialize` phase and without it, gives the same wanted
//! outputs. Tolerance: the runs integrate different state vectors (the
//! dropped fields are absent from the specialized one), so adaptive step
//! sequences differ; both are converged to the scenes' rtol 1e-10, and we
//! ask 1e-7 of the peak. The exactly propagated scenes agree to 1e-9.

use kanegen_engine::Scene;
use kanegen_engine::run::{Specialize, assemble_with, run_with};
use kanegen_engine::seeds::SEEDS;
use std::path::Path;

#[test]
fn specialized_runs_keep_the_wanted_outputs() {
    for seed in SEEDS {
        for model in ["cl", "hdv"] {
            let mut scene = Scene::parse(seed.text, &seed.path(), Path::new(".")).unwrap();
            scene.model = model.to_string();
            // A short window keeps the test quick (and CL bounded).
            scene.solve.t_end = scene.solve.t_end.min(3.0);
            scene.solve.output_every = 0.05;
            let spec = run_with(&scene, Specialize::Scene, &|_| {}).unwrap();
            let full = run_with(&scene, Specialize::Off, &|_| {}).unwrap();
            assert_eq!(spec.times, full.times, "{} {model}", seed.id);
            assert_eq!(spec.outputs, scene.solve.outputs, "{} {model}", seed.id);
            for name in &scene.solve.outputs {
                let a = spec.column(name).unwrap();
                let b = full.column(name).unwrap();
                let peak = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
                let err = a
                    .iter()
                    .zip(&b)
                    .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
                assert!(
                    err <= 1e-7 * peak,
                    "{} {model} {name}: max difference {err:e}, peak {peak:e}",
                    seed.id
                );
            }
        }
    }
}

/// What specialization buys: fewer coordinates where the scene does not
/// excite a field, and a time-invariant system for the constant axial
/// acceleration (`v1 = 25 t` enters only through `dv1`), which `auto`
/// then propagates exactly.
#[test]
fn specialization_drops_and_finds_time_invariance() {
    let seed = SEEDS
        .iter()
        .find(|s| s.id.contains("acceleration"))
        .unwrap();
    let scene = Scene::parse(seed.text, &seed.path(), Path::new(".")).unwrap();
    let full = assemble_with(&scene, Specialize::Off).unwrap();
    let spec = assemble_with(&scene, Specialize::Scene).unwrap();
    assert!(!full.time_invariant);
    assert!(spec.time_invariant, "dropped: {:?}", spec.dropped());
    assert!(!spec.dropped().is_empty());
    let lateral = SEEDS.iter().find(|s| s.id.contains("lateral")).unwrap();
    let mut scene = Scene::parse(lateral.text, &lateral.path(), Path::new(".")).unwrap();
    // Lateral motion does not load the beam axially: its axial modes drop.
    scene.modes.set("axial", 2);
    let full = assemble_with(&scene, Specialize::Off).unwrap();
    let spec = assemble_with(&scene, Specialize::Scene).unwrap();
    assert!(
        spec.system.coordinate_count() < full.system.coordinate_count(),
        "{} vs {}",
        spec.system.coordinate_count(),
        full.system.coordinate_count()
    );
}
