//! The bad-scene inventory: every kind of mistake the issue names gets a
//! one-line error naming the file, line, column, key and what was expected,
//! and a nonzero exit status.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The issue's example scene, shortened.
const GOOD: &str = r#"model = "hdv"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 0
u2 = 2
u3 = 0
[motion]
w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }
[initial]
tip_u2 = 0.1
[solve]
t_end = 0.5
method = "dop853"
rtol = 1e-8
atol = 1e-10
output_every = 0.1
"#;

/// A fresh folder per call (the tests run in parallel).
fn dir() -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "kanegen-bad-scenes-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `kanegen simulate bad.toml` on `text`; the first stderr line.
fn first_error_line(text: &str) -> String {
    first_error_line_in(&dir(), text)
}

fn first_error_line_in(d: &std::path::Path, text: &str) -> String {
    std::fs::write(d.join("bad.toml"), text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(["simulate", "bad.toml"])
        .current_dir(d)
        .output()
        .unwrap();
    assert!(!out.status.success(), "accepted:\n{text}");
    assert!(out.stdout.is_empty(), "wrote output for a bad scene");
    String::from_utf8(out.stderr)
        .unwrap()
        .lines()
        .next()
        .unwrap_or_default()
        .to_string()
}

fn edit(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "{from}");
    GOOD.replacen(from, to, 1)
}

#[test]
fn the_good_scene_runs() {
    let d = dir();
    std::fs::write(d.join("good.toml"), GOOD).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(["simulate", "good.toml"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("t,tip_u1,tip_u2,tip_u3\n"));
    assert_eq!(text.lines().count(), 1 + 6);
}

#[test]
fn inventory() {
    let cases: Vec<(String, &str)> = vec![
        // unknown keys, at every level
        (
            edit("ea = 2.8e7", "eaa = 2.8e7"),
            "error: bad.toml:5:1: `beam.eaa`: unknown key `eaa`, expected one of `length`, `mass_per_length`, `ea`, `ei_zz`, `ei_yy`",
        ),
        (
            edit("[initial]", "[initials]"),
            "error: bad.toml:14:2: `initials`: unknown key `initials`, expected one of `model`, `order`, `beam`, `modes`, `motion`, `inputs`, `initial`, `solve`, `constants`, `damping`",
        ),
        (
            edit("final = 6.0", "final = 6.0, extra = 1"),
            "error: bad.toml:13:39: `motion.w3.extra`: unknown key `extra`, expected one of `kind`, `final`, `ramp_time`, `value`, `rate`, `amplitude`, `frequency`, `file`",
        ),
        (
            edit("w3 = {", "w4 = {"),
            "error: bad.toml:13:1: `motion.w4`: unknown key `w4`, expected one of `w1`, `w2`, `w3`, `v1`, `v2`, `v3`",
        ),
        // missing values
        (
            edit("ei_yy = 1.4e4\n", ""),
            "error: bad.toml:2:1: `beam.ei_yy`: missing required key (table [beam] at line 2)",
        ),
        (
            edit("model = \"hdv\"\n", ""),
            "error: bad.toml: `model`: missing required key (at the top level of the file)",
        ),
        (
            edit("output_every = 0.1\n", ""),
            "error: bad.toml:16:1: `solve.output_every`: missing required key (table [solve] at line 16)",
        ),
        (
            edit("final = 6.0, ", ""),
            "error: bad.toml:13:6: `motion.w3`: missing required key `final` for kind \"spin-up\" (it takes final, ramp_time)",
        ),
        // non-positive or non-finite numbers
        (
            edit("length = 10.0", "length = -1"),
            "error: bad.toml:3:10: `beam.length`: expected a positive length in m, got -1",
        ),
        (
            edit("mass_per_length = 1.2", "mass_per_length = 0"),
            "error: bad.toml:4:19: `beam.mass_per_length`: expected a positive mass per length in kg/m, got 0",
        ),
        (
            edit("ei_zz = 1.4e4", "ei_zz = -1.4e4"),
            "error: bad.toml:6:9: `beam.ei_zz`: expected a positive bending stiffness in N m^2, got -14000",
        ),
        (
            edit("ea = 2.8e7", "ea = nan"),
            "error: bad.toml:5:6: `beam.ea`: expected a finite number, got NaN",
        ),
        (
            edit("tip_u2 = 0.1", "tip_u2 = inf"),
            "error: bad.toml:15:10: `initial.tip_u2`: expected a finite number, got inf",
        ),
        // wrong types
        (
            edit("u2 = 2", "u2 = -1"),
            "error: bad.toml:10:6: `modes.u2`: invalid value: integer `-1`, expected a whole number >= 0",
        ),
        (
            edit("t_end = 0.5", "t_end = \"long\""),
            "error: bad.toml:17:9: `solve.t_end`: invalid type: string \"long\", expected a number",
        ),
        // a mode count of zero where an initial condition or output needs it
        (
            edit("u2 = 2", "u2 = 0\naxial = 1").replacen("axial = 0\n", "", 1),
            "error: bad.toml:15:10: `initial.tip_u2`: needs at least one u2 mode, but modes.u2 = 0 (line 9)",
        ),
        (
            edit(
                "output_every = 0.1",
                "output_every = 0.1\noutputs = [\"tip_u3\"]",
            ),
            "error: bad.toml:22:12: `solve.outputs`: output \"tip_u3\" needs at least a u3 mode, but the [modes] give none",
        ),
        (
            edit(
                "output_every = 0.1",
                "output_every = 0.1\noutputs = [\"tip\"]",
            ),
            "error: bad.toml:22:12: `solve.outputs`: unknown output \"tip\", expected one of \"tip_u1\", \"tip_u2\", \"tip_u3\"",
        ),
        // unknown profile kind, wrong parameters
        (
            edit("spin-up", "spinup"),
            "error: bad.toml:13:15: `motion.w3.kind`: unknown profile kind \"spinup\", expected one of \"zero\", \"constant\", \"ramp\", \"spin-up\", \"one-minus-cos\", \"sine\", \"table\", \"input\"",
        ),
        (
            edit("final = 6.0", "value = 6.0"),
            "error: bad.toml:13:34: `motion.w3.value`: not a parameter of kind \"spin-up\" (it takes final, ramp_time)",
        ),
        // unreadable or bad table
        (
            edit(
                "w3 = { kind = \"spin-up\", final = 6.0, ramp_time = 15.0 }",
                "v2 = { kind = \"table\", file = \"missing.csv\" }",
            ),
            "error: bad.toml:13:31: `motion.v2.file`: missing.csv: cannot read the table: No such file or directory (os error 2)",
        ),
        // solver settings
        (
            edit("dop853", "euler"),
            "error: bad.toml:18:10: `solve.method`: unknown method \"euler\", expected one of \"auto\", \"rk4\", \"dopri5\", \"dop853\", \"sdirk4\", \"radau5\", \"magnus4\", \"exact\"",
        ),
        (
            edit("dop853", "rk4"),
            "error: bad.toml:18:10: `solve.method`: method \"rk4\" needs a fixed step: add `step = ...` (s) to [solve]",
        ),
        // the model
        (
            edit("model = \"hdv\"", "model = \"nope.kane\""),
            "error: bad.toml:1:9: `model`: expected \"cl\", \"hdv\" or the path of a description file; no file nope.kane",
        ),
        // modal damping ratios ([damping], keyed like [modes])
        (
            edit("[solve]", "[damping]\nu4 = 0.01\n[solve]"),
            "error: bad.toml:17:1: `damping.u4`: unknown key `u4`, expected one of `axial`, `u2`, `u3`",
        ),
        (
            edit("[solve]", "[damping]\nu2 = -0.01\n[solve]"),
            "error: bad.toml:17:6: `damping.u2`: expected a damping ratio (a fraction of critical damping) >= 0 and < 1, got -0.01; 0.02 is 2 %, and overdamped ratios (>= 1) are not accepted",
        ),
        (
            edit("[solve]", "[damping]\nu2 = 1.5\n[solve]"),
            "error: bad.toml:17:6: `damping.u2`: expected a damping ratio (a fraction of critical damping) >= 0 and < 1, got 1.5; 0.02 is 2 %, and overdamped ratios (>= 1) are not accepted",
        ),
        (
            edit("[solve]", "[damping]\nu2 = nan\n[solve]"),
            "error: bad.toml:17:6: `damping.u2`: expected a finite number, got NaN",
        ),
        (
            edit("[solve]", "[damping]\nu3 = 0.01\n[solve]"),
            "error: bad.toml:17:6: `damping.u3`: damps the field `u3`, but modes.u3 = 0 (line 11): give it modes or remove the ratio",
        ),
        (
            edit("[solve]", "[damping]\nu2 = \"2 %\"\n[solve]"),
            "error: bad.toml:17:6: `damping.u2`: invalid type: string \"2 %\", expected a number",
        ),
        // not TOML at all
        (
            edit("length = 10.0", "length = 10.0 m"),
            "error: bad.toml:3:10: string values must be quoted, expected literal string",
        ),
    ];
    let mut failures = Vec::new();
    for (text, expected) in &cases {
        let got = first_error_line(text);
        if got != *expected {
            failures.push(format!("expected: {expected}\n     got: {got}"));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn a_short_table_is_refused() {
    let d = dir();
    std::fs::write(d.join("short.csv"), "t,v\n0,0\n0.1,1\n0.2,0\n0.3,1\n").unwrap();
    let text = edit(
        "w3 = { kind = \"spin-up\", final = 6.0, ramp_time = 15.0 }",
        "v2 = { kind = \"table\", file = \"short.csv\" }",
    );
    assert_eq!(
        first_error_line_in(&d, &text),
        "error: bad.toml:13:31: `motion.v2.file`: short.csv: motion table spans [0, 0.3] but the span [0, 0.5] was requested; extend the table (the scene runs from 0 to t_end = 0.5 s)"
    );
}

#[test]
fn a_bad_table_names_its_line() {
    let d = dir();
    std::fs::write(d.join("rough.csv"), "t,v\n0,0\n1,2\n1,3\n2,1\n3,0\n").unwrap();
    let text = edit(
        "w3 = { kind = \"spin-up\", final = 6.0, ramp_time = 15.0 }",
        "v2 = { kind = \"table\", file = \"rough.csv\" }",
    );
    assert_eq!(
        first_error_line_in(&d, &text),
        "error: bad.toml:13:31: `motion.v2.file`: rough.csv: motion table line 4: time 1 does not exceed the previous time 1; times must strictly increase"
    );
}

/// A scene of the hub-beam model (issue 14: `w3` free with angle `theta3`,
/// the input torque `T`), the model named by its absolute path.
fn hub_scene() -> String {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/models/hub-beam.kane");
    format!(
        r#"model = "{}"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[constants]
R = 0.5
J = 10.0
[modes]
axial = 0
u2 = 2
u3 = 0
[inputs]
T = {{ kind = "constant", value = 63.2 }}
[initial]
w3 = 3.0
[solve]
t_end = 0.5
output_every = 0.1
"#,
        model.display()
    )
}

#[test]
fn free_speeds_and_inputs_inventory() {
    let hub = hub_scene();
    let edit = |from: &str, to: &str| {
        assert!(hub.contains(from), "{from}");
        hub.replacen(from, to, 1)
    };
    let cases: Vec<(String, &str)> = vec![
        (
            edit(
                "[inputs]",
                "[motion]\nw3 = { kind = \"constant\", value = 3.0 }\n[inputs]",
            ),
            "error: bad.toml:16:1: `motion.w3`: w3 is a free speed of model `hub_beam` (its value is a state): set its initial value in [initial] instead",
        ),
        (
            edit(
                "[inputs]",
                "[motion]\nT = { kind = \"constant\", value = 3.0 }\n[inputs]",
            ),
            "error: bad.toml:16:1: `motion.T`: T is an input (an applied load) of model `hub_beam`: give its profile in [inputs] instead",
        ),
        (
            edit("T = {", "Q = {"),
            "error: bad.toml:16:1: `inputs.Q`: unknown key `Q`, expected one of `T` (the inputs of model `hub_beam`)",
        ),
        (
            edit("w3 = 3.0", "omega = 3.0"),
            "error: bad.toml:18:1: `initial.omega`: unknown key `omega`, expected one of `tip_u1`, `tip_u2`, `tip_u3`, `w3`, `theta3`",
        ),
        (
            edit(
                "output_every = 0.1",
                "output_every = 0.1\noutputs = [\"w4\"]",
            ),
            "error: bad.toml:22:12: `solve.outputs`: unknown output \"w4\", expected one of \"w3\", \"theta3\", \"tip_u1\", \"tip_u2\", \"tip_u3\"",
        ),
        (
            edit("value = 63.2", "rate = 63.2"),
            "error: bad.toml:16:33: `inputs.T.rate`: not a parameter of kind \"constant\" (it takes value)",
        ),
    ];
    let mut failures = Vec::new();
    for (text, expected) in &cases {
        let got = first_error_line(text);
        if got != *expected {
            failures.push(format!("expected: {expected}\n     got: {got}"));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}
