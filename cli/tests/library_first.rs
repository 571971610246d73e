//! Issue 12 through the binary: `--constant` for descriptions with further
//! constants, and the four defects found by trying it as a new user (each
//! of these tests fails on the code before the fix).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kanegen-lib-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn kanegen(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const TIP_MASS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../codegen/tests/fixtures/tip_mass.kane"
);

#[test]
fn frequencies_of_a_description_with_a_tip_mass_take_constant() {
    let d = dir("constant");
    // Without the constant: the error says how to give it.
    let o = kanegen(
        &[
            "frequencies",
            TIP_MASS,
            "--modes",
            "0,4,0",
            "--speeds",
            "0:2:1",
        ],
        &d,
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("needs the constant `m_tip`") && e.contains("--constant m_tip=VALUE"),
        "{e}"
    );
    // With it: rows for the description. Expected: the clamped beam with a
    // tip mass M = 0.2 rho L (2.4 kg on the default 12 kg beam) has its first
    // bending frequency at lambda^2 sqrt(EI / (rho L^4)), lambda = 1.6163997
    // the first root of 1 + cos l cosh l + (M / rho L) l (cos l sinh l -
    // sin l cosh l) = 0 (Blevins, Formulas for Natural Frequency and Mode
    // Shape, table 8-1, case 4), i.e. 2.82209 rad/s. Four modes give a
    // Rayleigh-Ritz upper bound: within 0.1 %.
    let out = d.join("tip.csv");
    let o = kanegen(
        &[
            "frequencies",
            TIP_MASS,
            "--modes",
            "0,4,0",
            "--speeds",
            "0:2:1",
            "--constant",
            "m_tip=2.4",
            "-o",
            out.to_str().unwrap(),
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(&out).unwrap();
    let first: f64 = csv
        .lines()
        .find(|l| {
            // Columns by position of the header (columns are only ever
            // added at the end): speed, mode, ..., model (6), stable (7).
            let c: Vec<&str> = l.split(',').collect();
            l.starts_with("0,1,") && c.get(7) == Some(&"true") && c.get(6) == Some(&TIP_MASS)
        })
        .unwrap_or_else(|| panic!("no first mode at rest for the description:\n{csv}"))
        .split(',')
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    let scale = (1.4e4f64 / (1.2 * 1e4)).sqrt();
    let expected = 1.616_399_7f64.powi(2) * scale;
    assert!(
        first >= expected * (1.0 - 1e-9),
        "a Ritz bound: {first} vs {expected}"
    );
    assert!(
        (first - expected).abs() <= 1e-3 * expected,
        "{first} vs {expected}"
    );
    // A malformed --constant is refused by the parser, naming it.
    let o = kanegen(
        &[
            "frequencies",
            TIP_MASS,
            "--modes",
            "0,4,0",
            "--constant",
            "m_tip",
        ],
        &d,
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("expected NAME=VALUE"), "{}", stderr(&o));
}

#[test]
fn a_description_that_is_not_text_is_named_with_the_cause() {
    let d = dir("utf8");
    std::fs::write(d.join("x.kane"), [0xff, 0xfe, 0x00, 0x41]).unwrap();
    let o = kanegen(&["audit", "x.kane"], &d);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("x.kane") && e.contains("not UTF-8 text at byte 0"),
        "{e}"
    );
    assert!(!e.contains("unknown model"), "{e}");
    // A name that is neither shipped nor a file keeps "unknown model".
    let o = kanegen(&["audit", "nothere"], &d);
    assert!(
        stderr(&o).contains("unknown model `nothere`"),
        "{}",
        stderr(&o)
    );
}

fn scene(solve: &str) -> String {
    format!(
        r#"model = "hdv"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 3
u2 = 3
u3 = 0
[motion]
w3 = {{ kind = "spin-up", final = 6.0, ramp_time = 15.0 }}
[solve]
{solve}
"#
    )
}

#[test]
fn an_output_count_no_disk_holds_is_refused_up_front() {
    let d = dir("huge");
    std::fs::write(
        d.join("huge.toml"),
        scene("t_end = 1e12\noutput_every = 1e-6"),
    )
    .unwrap();
    let o = kanegen(&["simulate", "huge.toml", "-o", "out.csv"], &d);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.starts_with("error: huge.toml"), "{e}");
    assert!(
        e.contains("solve.t_end") && e.contains("solve.output_every"),
        "{e}"
    );
    assert!(!e.contains("memory allocation"), "{e}");
    assert!(!d.join("out.csv").exists());
}

#[test]
fn stiffness_advice_speaks_the_scene_format() {
    let d = dir("stiff");
    std::fs::write(
        d.join("stiff.toml"),
        scene("t_end = 30.0\nmethod = \"dop853\"\noutput_every = 0.1"),
    )
    .unwrap();
    let o = kanegen(&["simulate", "stiff.toml", "-o", "out.csv"], &d);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("stiff"), "{e}");
    assert!(e.contains("method = \"radau5\""), "{e}");
    assert!(!e.contains("Method::"), "{e}");
    // The rows computed until then are kept, marked incomplete.
    let kept = std::fs::read_to_string(d.join("out.incomplete.csv")).unwrap();
    assert!(kept.starts_with("t,tip_u1,tip_u2,tip_u3\n") && kept.lines().count() > 10);
}

/// Issue 13: the default method never fails on a stiff scene (HDV spin-up
/// with three axial modes at 760-6,800 rad/s, where DOP853 stops at the
/// stiffness test). Which method `auto` runs is tested in the runtime
/// (`runtime/tests/stiff_steps.rs`).
#[test]
fn the_default_method_survives_a_stiff_spin_up() {
    let d = dir("auto");
    std::fs::write(
        d.join("stiff.toml"),
        scene("t_end = 5.0\noutput_every = 0.1"),
    )
    .unwrap();
    let o = kanegen(&["simulate", "stiff.toml", "-o", "out.csv"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(d.join("out.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 51, "every row to t_end");
    assert!(csv.lines().last().unwrap().starts_with("5,"));
}

#[test]
fn auto_with_a_fixed_step_names_both_keys() {
    let d = dir("autostep");
    std::fs::write(
        d.join("s.toml"),
        scene("t_end = 1.0\nstep = 1e-3\noutput_every = 0.1"),
    )
    .unwrap();
    let o = kanegen(&["simulate", "s.toml"], &d);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.starts_with("error: s.toml:"), "{e}");
    assert!(
        e.contains("`solve.step`") && e.contains("`solve.method` \"auto\""),
        "{e}"
    );
}
