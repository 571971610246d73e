//! `kanegen frequencies --dimensionless`: the `frequency` column is in the
//! units of `speed` (here gamma); at rest the first bending mode of a
//! cantilever is (1.8751040687)^2 = 3.5160153 (Euler-Bernoulli, exact to the
//! digits shown); tolerance 1e-6 relative.

use std::process::Command;

#[test]
fn dimensionless_frequency_column_at_rest_is_the_cantilever_value() {
    let dir = std::env::temp_dir().join(format!("kanegen-freq-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("f.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args([
            "frequencies",
            "hdv",
            "--modes",
            "0,4,0",
            "--spin",
            "w3",
            "--speeds",
            "0:2:1",
            "--dimensionless",
            "-o",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("speed,mode,frequency,"));
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!((row[0], row[1]), ("0", "1"));
    let f: f64 = row[2].parse().unwrap();
    let exact = 1.875_104_068_7_f64.powi(2);
    assert!((f - exact).abs() < 1e-6 * exact, "{f} vs {exact}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A free hub (`examples/models/hub-beam.kane`, `w3` free): each speed is
/// linearized about the steady torque-free spin; one rigid-body row per
/// speed with frequency 0 and field `w3`, first; the elastic rows finite
/// and positive, stable.
#[test]
fn a_free_hub_writes_its_rigid_mode_at_frequency_zero() {
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/models/hub-beam.kane"
    );
    let o = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args([
            "frequencies",
            model,
            "--modes",
            "1,3,3",
            "--spin",
            "w3",
            "--speeds",
            "0:4:2",
            "--constant",
            "R=0.5",
            "--constant",
            "J=10",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = String::from_utf8(o.stdout).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "speed,mode,frequency,dimensionless,growth_rate,field,model,stable,damping_ratio"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 3 speeds x (1 rigid + 7 elastic) modes.
    assert_eq!(rows.len(), 3 * 8);
    for speed in ["0", "2", "4"] {
        let at: Vec<&Vec<&str>> = rows.iter().filter(|r| r[0] == speed).collect();
        assert_eq!(at.len(), 8);
        let rigid: Vec<&&Vec<&str>> = at.iter().filter(|r| r[5] == "w3").collect();
        assert_eq!(rigid.len(), 1, "speed {speed}");
        assert_eq!(rigid[0][1], "1");
        assert_eq!((rigid[0][2], rigid[0][3]), ("0", "0"));
        for r in at.iter().filter(|r| r[5] != "w3") {
            let f: f64 = r[2].parse().unwrap();
            assert!(f.is_finite() && f > 0.0, "{r:?}");
            assert!(["s", "u2", "u3"].contains(&r[5]), "{r:?}");
            assert_eq!(r[7], "true", "{r:?}");
        }
    }
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("free speed w3"), "{err}");
}
