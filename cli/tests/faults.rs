//! Numerical faults are reported with time, cause and remedy, the rows up to
//! the fault are kept in a file marked incomplete, and a finished result of an
//! earlier run is never overwritten by a failed one (issue 8).

use std::process::Command;

fn scene_with(replacements: &[(&str, &str)]) -> String {
    let mut s = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/scenes/spin-up-ts15.toml"
    ))
    .unwrap();
    for (a, b) in replacements {
        assert!(s.contains(a), "{a}");
        s = s.replace(a, b);
    }
    s
}

#[test]
fn rk4_above_its_stability_limit_keeps_rows_in_an_incomplete_file() {
    let dir = std::env::temp_dir().join(format!("kanegen-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("rk4.toml");
    // The axial mode (~760 rad/s) bounds RK4's step at 2.785/760 = 3.7e-3 s.
    std::fs::write(
        &scene,
        scene_with(&[("method = \"auto\"", "method = \"rk4\"\nstep = 0.01")]),
    )
    .unwrap();
    let out = dir.join("out.csv");
    std::fs::write(&out, "finished result of an earlier run\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args([
            "simulate",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let first = err.lines().next().unwrap();
    assert!(first.contains("the solver stopped at t = 0 s"), "{err}");
    assert!(first.contains("out.incomplete.csv (incomplete)"), "{err}");
    assert!(
        err.contains("exceeds the explicit stability limit"),
        "{err}"
    );
    assert!(err.contains("remedy:"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "finished result of an earlier run\n"
    );
    let partial = std::fs::read_to_string(dir.join("out.incomplete.csv")).unwrap();
    assert!(partial.starts_with("t,tip_u1,tip_u2\n0,"), "{partial}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cl_past_its_critical_speed_is_reported_with_cause_and_remedy() {
    let dir = std::env::temp_dir().join(format!("kanegen-faults-cl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("cl.toml");
    std::fs::write(&scene, scene_with(&[("model = \"hdv\"", "model = \"cl\"")])).unwrap();
    let out = dir.join("cl.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args([
            "simulate",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("diverged at t = "), "{err}");
    assert!(err.contains("remedy: use the hdv model"), "{err}");
    let rows = std::fs::read_to_string(&out).unwrap();
    assert!(
        rows.lines().count() > 100,
        "rows up to the divergence are kept"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
