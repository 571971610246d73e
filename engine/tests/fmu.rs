//! The FMU exporter against a hand-written kernel (tests/fixtures/fmu/kg.c, a
//! damped two-mass oscillator with a time-varying stiffness, one input signal
//! and one constant): the zip's layout and XML, the wrapper driven through
//! the fmi2 functions by a C master (tests/fixtures/fmu/driver.c, compiled
//! with `-Wall -Wextra -Werror` from the FMU's own `sources/`) against an
//! independent Rust integration of the same equations, misuse of the fmi2
//! API, and the exporter's bad-input paths. Needs a C compiler (`cc` or
//! `$CC`), as the exporter does.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use kanegen_engine::export::c::CFiles;
use kanegen_engine::export::fmu::{FmuInfo, FmuOptions, build};

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/fmu");

fn fixture_files() -> CFiles {
    let read = |n: &str| std::fs::read_to_string(Path::new(FIXTURE).join(n)).expect("fixture");
    CFiles {
        header_name: "kg.h".into(),
        header: read("kg.h"),
        source_name: "kg.c".into(),
        source: read("kg.c"),
        // The fixture defines KG_CONSTANTS_TUNABLE 1 (the XML reads it from
        // the compiled kernel, not from this flag).
        tunable: true,
    }
}

fn info() -> FmuInfo {
    FmuInfo {
        model_identifier: "fixture".into(),
        generated_from: "scene tests/fixtures/fmu (hand-written kernel), model fixture".into(),
        stop_time: 2.5,
        step_size: 0.5,
        atol_scale: 1e-2,
    }
}

fn strict() -> FmuOptions {
    FmuOptions {
        extra_cflags: vec!["-Wall".into(), "-Wextra".into(), "-Werror".into()],
        ..FmuOptions::from_env()
    }
}

fn unzip(path: &Path) -> Vec<(String, Vec<u8>)> {
    let f = std::fs::File::open(path).expect("fmu");
    let mut z = zip::ZipArchive::new(f).expect("a zip archive");
    (0..z.len())
        .map(|i| {
            let mut e = z.by_index(i).expect("entry");
            let mut b = Vec::new();
            e.read_to_end(&mut b).expect("read entry");
            (e.name().expect("a name").to_string(), b)
        })
        .collect()
}

/// The fixture's equations in Rust (an independent transcription of
/// kg.c's comment), for `k`, inputs `u`.
fn rhs(k: f64, u: [f64; 2], t: f64, x: &[f64; 4]) -> [f64; 4] {
    let k1 = k * (1.0 + 0.5 * (2.0 * t).sin());
    let (q1, q2, v1, v2) = (x[0], x[1], x[2], x[3]);
    [
        v1,
        v2,
        -(k1 + 3.0) * q1 + 3.0 * q2 - 0.2 * v1 + u[0],
        (3.0 * q1 - 43.0 * q2 - 0.2 * v2 + 0.5 * u[1]) / 2.0,
    ]
}

/// Classical RK4 from `t0` to `t1` in steps of at most `h`.
fn rk4(x: &mut [f64; 4], t0: f64, t1: f64, h: f64) {
    let n = ((t1 - t0) / h).ceil().max(1.0) as usize;
    let h = (t1 - t0) / n as f64;
    let f = |t: f64, x: &[f64; 4]| rhs(5.0, [0.5, -0.3], t, x);
    for i in 0..n {
        let t = t0 + i as f64 * h;
        let add = |a: &[f64; 4], b: &[f64; 4], s: f64| std::array::from_fn(|j| a[j] + s * b[j]);
        let k1 = f(t, x);
        let k2 = f(t + h / 2.0, &add(x, &k1, h / 2.0));
        let k3 = f(t + h / 2.0, &add(x, &k2, h / 2.0));
        let k4 = f(t + h, &add(x, &k3, h));
        for j in 0..4 {
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
}

/// `point t y0 y1 x0 x1 x2 x3` lines of the driver.
fn points(stdout: &str) -> Vec<[f64; 7]> {
    stdout
        .lines()
        .filter_map(|l| l.strip_prefix("point "))
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|s| s.parse().expect("number")).collect();
            v.try_into().expect("7 numbers")
        })
        .collect()
}

/// The driver's results against RK4 at the same times; the largest
/// difference over outputs and states.
fn max_error(pts: &[[f64; 7]]) -> f64 {
    let mut x = [0.1, -0.05, 0.0, 0.2];
    let mut t = 0.0;
    let mut worst: f64 = 0.0;
    for p in pts {
        rk4(&mut x, t, p[0], 1e-4);
        t = p[0];
        let y = [x[0] + x[1], x[2] + 0.1 * 0.5];
        let want = [y[0], y[1], x[0], x[1], x[2], x[3]];
        for j in 0..6 {
            worst = worst.max((p[j + 1] - want[j]).abs());
        }
    }
    worst
}

fn cc() -> String {
    std::env::var("CC")
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "cc".into())
}

/// Build the fixture FMU, check the archive, compile the driver against its
/// `sources/` and return the folder (kept while the TempDir lives).
fn built() -> (tempfile::TempDir, PathBuf, Vec<(String, Vec<u8>)>) {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("fixture.fmu");
    build(&fixture_files(), &info(), &out, &strict()).expect("the fixture FMU builds");
    let entries = unzip(&out);
    let src = dir.path().join("src");
    std::fs::create_dir(&src).expect("mkdir");
    for (n, b) in &entries {
        if let Some(s) = n.strip_prefix("sources/") {
            std::fs::write(src.join(s), b).expect("write source");
        }
    }
    std::fs::copy(Path::new(FIXTURE).join("driver.c"), src.join("driver.c")).expect("driver");
    let words: Vec<String> = cc().split_whitespace().map(String::from).collect();
    let status = Command::new(&words[0])
        .args(&words[1..])
        .args([
            "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "driver.c", "fmu.c", "kg.c", "-o",
            "driver", "-lm",
        ])
        .current_dir(&src)
        .status()
        .expect("the C compiler runs");
    assert!(status.success(), "the driver compiles against sources/");
    let driver = src.join("driver");
    (dir, driver, entries)
}

fn run(driver: &Path, mode: &str) -> String {
    let out = Command::new(driver)
        .arg(mode)
        .output()
        .expect("driver runs");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "driver {mode} failed:\n{text}");
    text
}

#[test]
fn the_archive_has_the_fmi_layout_and_a_consistent_description() {
    let (_dir, _driver, entries) = built();
    let names: Vec<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
    let bin = kanegen_engine::export::fmu::binary_path("fixture").expect("platform");
    for want in [
        "modelDescription.xml",
        bin.to_str().expect("utf-8"),
        "sources/fmu.c",
        "sources/kg.c",
        "sources/kg.h",
        "sources/kg_fmu_config.h",
        "sources/fmi2Functions.h",
        "sources/fmi2FunctionTypes.h",
        "sources/fmi2TypesPlatform.h",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    let get = |n: &str| {
        String::from_utf8(entries.iter().find(|(m, _)| m == n).expect(n).1.clone()).expect("text")
    };
    let xml = get("modelDescription.xml");
    let config = get("sources/kg_fmu_config.h");
    let guid = xml
        .split("guid=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .expect("a guid");
    assert!(
        config.contains(&format!("#define KG_FMU_GUID \"{guid}\"")),
        "the binary's GUID is the XML's"
    );
    assert!(xml.contains("<!-- @generated by kanegen"));
    assert!(config.starts_with("/* @generated by kanegen"));
    for var in [
        r#"name="q1" valueReference="0" description="state" causality="local" variability="continuous" initial="exact"><Real start="0.1"/>"#,
        r#"name="der(q1)" valueReference="2" description="state" causality="local" variability="continuous" initial="exact"><Real start="0.0" derivative="1"/>"#,
        r#"name="der(der(q2))" valueReference="7" description="state derivative" causality="local" variability="continuous" initial="calculated"><Real derivative="4"/>"#,
        r#"name="tip" valueReference="8" description="output" causality="output""#,
        r#"name="k" valueReference="10" description="model constant" causality="parameter" variability="fixed" initial="exact"><Real start="4.0"/>"#,
        r#"name="dw3" valueReference="12" description="input signal" causality="input" variability="continuous"><Real start="0.0"/>"#,
    ] {
        assert!(xml.contains(var), "{var} missing from\n{xml}");
    }
    assert!(xml.contains("<ModelExchange modelIdentifier=\"fixture\""));
    assert!(xml.contains("<CoSimulation modelIdentifier=\"fixture\""));
    // Indices: states 1-4 (der(q1), der(q2) are the derivatives of q1, q2),
    // der(der(q1)), der(der(q2)) 5-6, outputs 7-8.
    let structure = xml.split("<ModelStructure>").nth(1).expect("structure");
    let idx = |tag: &str| -> Vec<usize> {
        let block = structure
            .split(&format!("<{tag}>"))
            .nth(1)
            .and_then(|s| s.split(&format!("</{tag}>")).next())
            .expect(tag);
        block
            .split("index=\"")
            .skip(1)
            .map(|s| s.split('"').next().expect("idx").parse().expect("int"))
            .collect()
    };
    assert_eq!(idx("Outputs"), vec![7, 8]);
    assert_eq!(idx("Derivatives"), vec![3, 4, 5, 6]);
    assert_eq!(idx("InitialUnknowns"), vec![5, 6, 7, 8]);
}

/// Co-simulation with communication steps from 1e-7 s to 1.3 s. Reference:
/// RK4 at h <= 1e-4 in Rust (error ~ (h omega)^4 t < 1e-12, omega < 5);
/// tolerance 1e-8 against values ~0.1 (the FMU integrates to rtol 1e-10,
/// atol 1e-12).
#[test]
fn co_simulation_matches_an_independent_integration_for_any_step_size() {
    let (_dir, driver, _) = built();
    let pts = points(&run(&driver, "cs"));
    assert_eq!(pts.len(), 9, "every communication point is printed");
    assert!((pts[8][0] - 2.5).abs() < 1e-12);
    let err = max_error(&pts);
    eprintln!("co-simulation vs RK4: max |error| = {err:.3e}");
    assert!(err < 1e-8, "co-simulation error {err:.3e}");
}

/// Model exchange driven by the driver's RK4 (h = 1e-4) against the same
/// RK4 in Rust: the derivatives the FMU gives are the model's, so the two
/// agree to rounding (tolerance 1e-11 on values ~0.1).
#[test]
fn model_exchange_gives_the_model_derivatives() {
    let (_dir, driver, _) = built();
    let pts = points(&run(&driver, "me"));
    assert_eq!(pts.len(), 6);
    let err = max_error(&pts);
    eprintln!("model exchange vs RK4: max |error| = {err:.3e}");
    assert!(err < 1e-11, "model-exchange error {err:.3e}");
}

/// Misuse of the fmi2 API returns fmi2Error with a logged message, never a
/// crash (the driver prints `FAIL NAME` for a wrong status).
#[test]
fn misuse_is_an_error_with_a_message() {
    let (_dir, driver, _) = built();
    let text = run(&driver, "bad");
    assert!(text.contains("\ndone"), "the driver finished:\n{text}");
    assert!(!text.contains("FAIL"), "{text}");
    // Every refused call logged why, except the ones that have no callbacks
    // to log through (a NULL component or NULL callbacks).
    for line in text.lines().filter(|l| l.starts_with("ok ")) {
        let silent = line.ends_with("(nothing logged)");
        let may_be_silent = [
            "ok null-component",
            "ok zero-step",
            "ok step-after",
            "ok reset",
        ]
        .iter()
        .any(|p| line.starts_with(p));
        assert!(!silent || may_be_silent, "{line}");
    }
    assert!(text.contains("GUID \"{wrong}\" does not match"));
}

#[test]
fn an_unwritable_output_leaves_nothing_behind() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("no-such-folder").join("x.fmu");
    let err = build(&fixture_files(), &info(), &out, &strict()).expect_err("cannot write");
    let msg = err.to_string();
    assert!(msg.contains("cannot write the FMU"), "{msg}");
    assert!(msg.contains("x.fmu"), "{msg}");
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 0);
}

#[test]
fn a_missing_compiler_is_named_with_the_variable_cc() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("x.fmu");
    let options = FmuOptions {
        cc: Some("/nonexistent/cc".into()),
        extra_cflags: Vec::new(),
    };
    let err = build(&fixture_files(), &info(), &out, &options).expect_err("no compiler");
    let msg = format!("{err}\n{}", err.detail.join("\n"));
    assert!(msg.contains("/nonexistent/cc"), "{msg}");
    assert!(msg.contains("CC"), "{msg}");
    assert!(msg.contains("not found"), "{msg}");
    assert_eq!(
        std::fs::read_dir(dir.path()).expect("ls").count(),
        0,
        "nothing half-written is left"
    );
}

#[test]
fn a_compiler_failure_shows_its_messages() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("x.fmu");
    let mut files = fixture_files();
    files.source.push_str("\nthis is not C;\n");
    let err = build(&files, &info(), &out, &strict()).expect_err("bad C");
    let msg = format!("{err}\n{}", err.detail.join("\n"));
    assert!(msg.contains("failed on the kernel kg.c"), "{msg}");
    assert!(
        msg.contains("error"),
        "the compiler's stderr is shown: {msg}"
    );
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 0);
}
