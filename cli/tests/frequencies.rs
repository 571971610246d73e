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
