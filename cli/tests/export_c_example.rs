//! `examples/export/simulate.c`, the README's C example, against `kanegen
//! simulate`: `kanegen export c --prefix kg`, compiled by the system C
//! compiler as a user would, run, and compared.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
const SCENE: &str = "examples/scenes/lateral-translation.toml";

fn kanegen(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(args)
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "kanegen {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kanegen-c-example-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let k = header.iter().position(|h| *h == name).unwrap();
    lines
        .map(|l| l.split(',').nth(k).unwrap().parse().unwrap())
        .collect()
}

fn compile_and_run(dir: &Path, extra: &[&str]) -> String {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let exe = dir.join("simulate");
    let status = Command::new(&cc)
        .args([
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-I",
        ])
        .arg(dir)
        .arg(Path::new(ROOT).join("examples/export/simulate.c"))
        .arg(dir.join("kg.c"))
        .args(["-lm", "-o"])
        .arg(&exe)
        .status()
        .unwrap_or_else(|e| panic!("the C compiler `{cc}` cannot be run ({e}); set CC"));
    assert!(
        status.success(),
        "examples/export/simulate.c does not compile"
    );
    let out = Command::new(&exe)
        .args(["20", "0.02"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// RK4 with h = 4e-4 s on modes up to 66 rad/s: a global error of order
/// (h omega)^4 = 5e-10 of the response (7e-11 measured); 1e-8 of the peak
/// leaves room for the platform's libm, and a wrong sign or index in the
/// exported kernel is far above it.
const TOLERANCE: f64 = 1e-8;

fn check(dir: &Path, scene: &str, extra: &[&str]) {
    let got = compile_and_run(dir, extra);
    let reference = dir.join("ref.csv");
    kanegen(&["simulate", scene, "-o", reference.to_str().unwrap()]);
    let want = std::fs::read_to_string(&reference).unwrap();
    let (g, w) = (column(&got, "tip_u2"), column(&want, "tip_u2"));
    assert_eq!(g.len(), w.len());
    let peak = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = g
        .iter()
        .zip(&w)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err <= TOLERANCE * peak,
        "C example vs kanegen simulate: {err:e} of a peak {peak} (allowed {TOLERANCE:e} of it)"
    );
}

#[test]
fn the_c_example_reproduces_simulate_and_takes_a_tuned_constant() {
    let dir = scratch();
    kanegen(&[
        "export",
        "c",
        SCENE,
        "-o",
        dir.to_str().unwrap(),
        "--prefix",
        "kg",
    ]);
    assert!(dir.join("kg.h").is_file() && dir.join("kg.c").is_file());
    check(&dir, SCENE, &[]);

    // The same kernel with EIzz = 2e4 set at run time, against the scene
    // with ei_zz = 2e4.
    let text = std::fs::read_to_string(Path::new(ROOT).join(SCENE)).unwrap();
    let stiffer: String = text
        .lines()
        .map(|l| {
            if l.starts_with("ei_zz") {
                "ei_zz = 2.0e4".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let scene = dir.join("stiffer.toml");
    std::fs::write(&scene, stiffer).unwrap();
    check(&dir, scene.to_str().unwrap(), &["EIzz=2e4"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_prefix_is_refused_by_name() {
    let out = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args([
            "export",
            "c",
            SCENE,
            "-o",
            "/tmp/never-written",
            "--prefix",
            "9lives",
        ])
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("9lives"), "{err}");
    assert!(!Path::new("/tmp/never-written").exists());
}
