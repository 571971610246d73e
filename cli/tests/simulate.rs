//! `kanegen simulate`: CSV round trip, atomic replacement, divergence, help.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kanegen-simulate-{name}-{}", std::process::id()));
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

const BEAM: &str = r#"[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
"#;

/// Seed scene 4 (lateral translation), shortened.
fn lateral(model: &str) -> String {
    format!(
        r#"model = "{model}"
{BEAM}[modes]
axial = 0
u2 = 2
u3 = 0
[motion]
v2 = {{ kind = "one-minus-cos", amplitude = 10.0, frequency = 1.0 }}
[solve]
t_end = 2.0
method = "dop853"
rtol = 1e-10
atol = 1e-12
output_every = 0.1
outputs = ["tip_u2"]
"#
    )
}

fn parse_csv(text: &str) -> (String, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| l.split(',').map(|c| c.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

#[test]
fn csv_round_trip() {
    let d = dir("round-trip");
    std::fs::write(d.join("hdv.toml"), lateral("hdv")).unwrap();
    std::fs::write(d.join("cl.toml"), lateral("cl")).unwrap();
    let out = kanegen(&["simulate", "hdv.toml", "-o", "hdv.csv"], &d);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.stdout.is_empty());
    let file = std::fs::read_to_string(d.join("hdv.csv")).unwrap();
    let (header, rows) = parse_csv(&file);
    assert_eq!(header, "t,tip_u2");
    assert_eq!(rows.len(), 21);
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 2);
        assert!((r[0] - 0.1 * k as f64).abs() < 1e-12, "time {}", r[0]);
        assert!(r[1].is_finite());
    }
    assert_eq!(rows[0][1], 0.0, "starts at rest");
    assert!(rows[20][1].abs() > 1e-3, "the lateral motion moves the tip");
    // Standard output gives the same bytes: the output is deterministic.
    let again = kanegen(&["simulate", "hdv.toml"], &d);
    assert_eq!(String::from_utf8(again.stdout).unwrap(), file);
    // Lateral translation loads the beam not at all axially: CL = HDV.
    let cl = kanegen(&["simulate", "cl.toml"], &d);
    let (_, cl_rows) = parse_csv(&String::from_utf8(cl.stdout).unwrap());
    for (a, b) in cl_rows.iter().zip(&rows) {
        assert!(
            (a[1] - b[1]).abs() <= 1e-9 * b[1].abs().max(1e-3),
            "{a:?} vs {b:?}"
        );
    }
}

#[test]
fn all_columns_by_default() {
    let d = dir("columns");
    let text = lateral("hdv").replace("outputs = [\"tip_u2\"]\n", "");
    std::fs::write(d.join("s.toml"), text).unwrap();
    let out = kanegen(&["simulate", "s.toml"], &d);
    assert!(out.status.success());
    let (header, rows) = parse_csv(&String::from_utf8(out.stdout).unwrap());
    assert_eq!(header, "t,tip_u1,tip_u2,tip_u3");
    assert!(rows.iter().all(|r| r.len() == 4 && r[3] == 0.0));
}

#[test]
fn an_existing_output_is_replaced_only_when_complete() {
    let d = dir("atomic");
    std::fs::write(d.join("out.csv"), "old\n").unwrap();
    std::fs::write(
        d.join("bad.toml"),
        lateral("hdv").replace("t_end = 2.0", "t_end = -2.0"),
    )
    .unwrap();
    let out = kanegen(&["simulate", "bad.toml", "-o", "out.csv"], &d);
    assert!(!out.status.success());
    assert_eq!(std::fs::read_to_string(d.join("out.csv")).unwrap(), "old\n");
    std::fs::write(d.join("good.toml"), lateral("hdv")).unwrap();
    let out = kanegen(&["simulate", "good.toml", "-o", "out.csv"], &d);
    assert!(out.status.success());
    assert!(
        std::fs::read_to_string(d.join("out.csv"))
            .unwrap()
            .starts_with("t,tip_u2\n")
    );
    let leftovers: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn a_diverging_run_stops_and_keeps_its_rows() {
    let d = dir("diverge");
    // A fast spin-up far past the first bending frequency (3.8 rad/s): CL
    // loses its bending stiffness and diverges.
    let text = format!(
        r#"model = "cl"
{BEAM}[modes]
axial = 0
u2 = 2
u3 = 0
[motion]
w3 = {{ kind = "spin-up", final = 6.0, ramp_time = 2.0 }}
[solve]
t_end = 60.0
method = "dop853"
rtol = 1e-8
atol = 1e-10
output_every = 0.05
"#
    );
    std::fs::write(d.join("s.toml"), text).unwrap();
    let out = kanegen(&["simulate", "s.toml", "-o", "cl.csv"], &d);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.starts_with("warning: the cl model diverged at t = "),
        "{err}"
    );
    let (_, rows) = parse_csv(&std::fs::read_to_string(d.join("cl.csv")).unwrap());
    let last = rows.last().unwrap();
    assert!(last[0] < 60.0, "stopped early");
    assert!(
        last[2].abs() > 10.0,
        "the last row shows the divergence: {last:?}"
    );
    assert!(rows[..rows.len() - 1].iter().all(|r| r[2].abs() <= 10.0));
}

#[test]
fn help_on_every_command() {
    let d = dir("help");
    for cmd in ["simulate", "reproduce", "audit", "generate"] {
        let out = kanegen(&[cmd, "--help"], &d);
        assert!(out.status.success(), "{cmd} --help");
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(text.contains("Usage: kanegen"), "{cmd}: {text}");
    }
    let out = kanegen(&["--help"], &d);
    assert!(out.status.success());
}

#[test]
fn a_missing_scene_file_is_a_one_line_error() {
    let d = dir("missing");
    let out = kanegen(&["simulate", "nope.toml"], &d);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.starts_with("error: nope.toml: cannot read the scene file: "),
        "{err}"
    );
}

#[test]
fn a_table_signal_matches_its_closed_form() {
    let d = dir("table");
    // v2 = 10 (1 - cos t) tabulated finely: the spline reproduces the closed
    // form closely, so the two runs agree.
    let mut csv = String::from("time,v2\n");
    for k in 0..=400 {
        let t = k as f64 * 0.01;
        csv.push_str(&format!("{t},{}\n", 10.0 * (1.0 - t.cos())));
    }
    std::fs::write(d.join("v2.csv"), csv).unwrap();
    let closed = lateral("hdv");
    let table = closed.replace(
        "v2 = { kind = \"one-minus-cos\", amplitude = 10.0, frequency = 1.0 }",
        "v2 = { kind = \"table\", file = \"v2.csv\" }",
    );
    std::fs::write(d.join("closed.toml"), closed).unwrap();
    std::fs::write(d.join("table.toml"), table).unwrap();
    let a = kanegen(&["simulate", "closed.toml"], &d);
    let b = kanegen(&["simulate", "table.toml"], &d);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let (_, ra) = parse_csv(&String::from_utf8(a.stdout).unwrap());
    let (_, rb) = parse_csv(&String::from_utf8(b.stdout).unwrap());
    let peak = ra.iter().map(|r| r[1].abs()).fold(0.0, f64::max);
    for (x, y) in ra.iter().zip(&rb) {
        assert!((x[1] - y[1]).abs() < 1e-4 * peak, "{x:?} vs {y:?}");
    }
}

/// The percentages of `linearization error of order 1: X % of the peak over
/// the history, Y % on the peak itself (...; peak P m ...)`.
fn estimate_line(stderr: &str) -> (f64, f64, f64) {
    let line = stderr
        .lines()
        .find(|l| l.starts_with("linearization error of order 1: "))
        .unwrap_or_else(|| panic!("no estimate line in:\n{stderr}"));
    let number_before = |marker: &str| -> f64 {
        let end = line
            .find(marker)
            .unwrap_or_else(|| panic!("{marker} in {line}"));
        let start = line[..end].rfind(' ').unwrap() + 1;
        line[start..end].parse().unwrap()
    };
    (
        number_before(" % of the peak over"),
        number_before(" % on the peak"),
        number_before(" m = "),
    )
}

/// `--linearization-error` leaves the rows as they are and reports linear
/// HDV's estimated error. The estimate is the effect of the cubic terms, so
/// it must scale as `(peak/L)^2`: halving the motion (the response is
/// linear in it to first order) divides it by about 4. Tolerance 15 %: the
/// next order, `(peak/L)^4`, and the phase drift's own nonlinearity in time
/// make the scaling inexact at 14 % of L.
#[test]
fn linearization_error_estimate() {
    let d = dir("linearization");
    let plain = lateral("hdv");
    let half = plain.replace("amplitude = 10.0", "amplitude = 5.0");
    std::fs::write(d.join("a.toml"), &plain).unwrap();
    std::fs::write(d.join("half.toml"), &half).unwrap();
    let without = kanegen(&["simulate", "a.toml", "-o", "plain.csv"], &d);
    assert!(without.status.success());
    let with = kanegen(
        &[
            "simulate",
            "a.toml",
            "-o",
            "est.csv",
            "--linearization-error",
        ],
        &d,
    );
    let stderr = String::from_utf8_lossy(&with.stderr);
    assert!(with.status.success(), "{stderr}");
    assert_eq!(
        std::fs::read(d.join("plain.csv")).unwrap(),
        std::fs::read(d.join("est.csv")).unwrap(),
        "the rows do not depend on the flag"
    );
    let (history, peak_err, peak) = estimate_line(&stderr);
    let h = kanegen(
        &[
            "simulate",
            "half.toml",
            "-o",
            "half.csv",
            "--linearization-error",
        ],
        &d,
    );
    let (history_half, _, peak_half) = estimate_line(&String::from_utf8_lossy(&h.stderr));
    assert!(
        history > 0.0 && peak_err >= 0.0 && history < 100.0,
        "{stderr}"
    );
    let scaling = (history / history_half) / (peak / peak_half).powi(2);
    assert!(
        (0.85..=1.15).contains(&scaling),
        "{history} % vs {history_half} % at peaks {peak} and {peak_half} m: {scaling}"
    );
}

/// A model that is not accurate to order 3 (`cl`), or a scene already at
/// order 3, is refused before anything runs, and no output file appears.
#[test]
fn linearization_error_refusals() {
    let d = dir("linearization-refused");
    std::fs::write(d.join("cl.toml"), lateral("cl")).unwrap();
    std::fs::write(d.join("o3.toml"), format!("order = 3\n{}", lateral("hdv"))).unwrap();
    for (scene, expected) in [
        ("cl.toml", "needs model `cl` at order 3"),
        ("o3.toml", "the scene asks for `order = 3`"),
    ] {
        let o = kanegen(
            &["simulate", scene, "-o", "out.csv", "--linearization-error"],
            &d,
        );
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{stderr}");
        assert!(
            stderr.starts_with("error: ") && stderr.contains(expected),
            "{stderr}"
        );
        assert!(
            !d.join("out.csv").exists(),
            "{scene}: no output before the refusal"
        );
    }
}

/// `--plot STEM` writes STEM.png and STEM.svg, one panel per wanted output,
/// and leaves the rows as they are.
#[test]
fn plot_has_one_panel_per_output() {
    let d = dir("plot");
    let scene = lateral("hdv").replace(
        "outputs = [\"tip_u2\"]",
        "outputs = [\"tip_u1\", \"tip_u2\"]",
    );
    std::fs::write(d.join("a.toml"), &scene).unwrap();
    let o = kanegen(&["simulate", "a.toml", "-o", "a.csv", "--plot", "fig"], &d);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = std::fs::read(d.join("fig.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let svg = std::fs::read_to_string(d.join("fig.svg")).unwrap();
    assert!(svg.contains("tip_u1 (m)") && svg.contains("tip_u2 (m)"));
    assert!(svg.contains("time t (s)"));
    let plain = kanegen(&["simulate", "a.toml", "-o", "b.csv"], &d);
    assert!(plain.status.success());
    assert_eq!(
        std::fs::read(d.join("a.csv")).unwrap(),
        std::fs::read(d.join("b.csv")).unwrap()
    );
}

/// A free-hub run that diverges (a torque far too large for a linearized
/// beam: the tip passes L within 0.03 s) keeps its rows and names the
/// loads as a possible cause.
#[test]
fn a_diverging_free_hub_run_keeps_its_rows() {
    let d = dir("hub-diverge");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/models/hub-beam.kane");
    let text = format!(
        r#"model = {:?}
{BEAM}[constants]
R = 0.5
J = 10.0
[modes]
axial = 1
u2 = 2
u3 = 0
[inputs]
T = {{ kind = "constant", value = 1.0e5 }}
[solve]
t_end = 5.0
rtol = 1e-8
atol = 1e-10
output_every = 0.01
outputs = ["w3", "theta3", "tip_u2"]
"#,
        model.display().to_string()
    );
    std::fs::write(d.join("s.toml"), text).unwrap();
    let out = kanegen(&["simulate", "s.toml", "-o", "o.csv"], &d);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("diverged at t = ") && err.contains("[inputs]"),
        "{err}"
    );
    let (header, rows) = parse_csv(&std::fs::read_to_string(d.join("o.csv")).unwrap());
    assert_eq!(header, "t,w3,theta3,tip_u2");
    assert!(rows.len() >= 2, "the rows before the divergence are kept");
    let last = rows.last().unwrap();
    assert!(last[3].abs() > 10.0 && last[0] < 5.0, "{last:?}");
}
