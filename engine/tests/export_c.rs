//! `kanegen export c` (issue 16): the emitted C, compiled by the system C
//! compiler into a small harness (it reads constants, times, states and
//! inputs from stdin and prints the rhs, Jacobian and outputs with `%.17g`;
//! no FFI), against the Rust `GenericSystem` of the same scene.
//!
//! Tolerance: `1e-12` relative to the largest entry of each compared vector
//! (rhs, Jacobian, outputs). Both sides sum the same kernels in a different
//! order (the C scales unit-body matrices by monomials in the constants and
//! factors the mass matrix by its own LU; the Rust assembles at the scene's
//! constants and solves by Cholesky), so they differ by rounding amplified by
//! the mass matrix's condition number (order 1 for the orthonormal
//! families): about `1e-14`. A wrong term, sign, coefficient, profile or
//! state offset is off by order 1.

use kanegen_engine::Scene;
use kanegen_engine::export::c::{c_files, write_files};
use kanegen_engine::run::{Specialize, assemble_with};
use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::nalgebra::{DMatrix, DVector};
use kanegen_runtime::profile::Profile;
use kanegen_runtime::system::FirstOrderSystem;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const TOL: f64 = 1e-12;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("export_c_{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn cc() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".into())
}

/// Export the scene into a scratch folder, compile the harness, return it.
fn build(scene: &Scene, name: &str) -> PathBuf {
    let dir = scratch(name);
    let files = c_files(scene, "kg").expect("export c");
    write_files(&files, &dir).expect("write");
    std::fs::write(dir.join("harness.c"), HARNESS).unwrap();
    let exe = dir.join("harness");
    let out = Command::new(cc())
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1"])
        .arg("-o")
        .arg(&exe)
        .arg(dir.join("harness.c"))
        .arg(dir.join("kg.c"))
        .arg("-lm")
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "the C compiler `{}` could not be run ({e}); the exported C test needs a C99 compiler (install gcc, or set CC)",
                cc()
            )
        });
    assert!(
        out.status.success(),
        "{} rejected the exported C of {name}:\n{}",
        cc(),
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Reads the constants, then records `t x[N] u[P]`; prints `dx`, the
/// Jacobian and `y`, one number a line.
const HARNESS: &str = r#"#include "kg.h"
#include <stdio.h>

int main(void)
{
    kg_model m;
    double c[KG_N_CONSTANTS + 1], x[KG_N_STATES], u[2 * KG_N_INPUTS + 2], dx[KG_N_STATES];
    double jac[KG_N_STATES * KG_N_STATES], y[KG_N_OUTPUTS + 1], t;
    int i, rc;
    for (i = 0; i < KG_N_CONSTANTS; ++i) {
        if (scanf("%lf", &c[i]) != 1) {
            return 3;
        }
    }
    rc = kg_init(&m, c);
    printf("%d\n", rc);
    if (rc != 0) {
        return 0;
    }
    while (scanf("%lf", &t) == 1) {
        for (i = 0; i < KG_N_STATES; ++i) {
            if (scanf("%lf", &x[i]) != 1) {
                return 3;
            }
        }
        for (i = 0; i < KG_N_INPUTS; ++i) {
            if (scanf("%lf", &u[i]) != 1) {
                return 3;
            }
        }
        kg_rhs(&m, t, x, u, dx);
        kg_jacobian(&m, t, u, jac);
        kg_outputs(&m, t, x, u, y);
        for (i = 0; i < KG_N_STATES; ++i) {
            printf("%.17g\n", dx[i]);
        }
        for (i = 0; i < KG_N_STATES * KG_N_STATES; ++i) {
            printf("%.17g\n", jac[i]);
        }
        for (i = 0; i < KG_N_OUTPUTS; ++i) {
            printf("%.17g\n", y[i]);
        }
    }
    return 0;
}
"#;

/// A small deterministic generator (xorshift), uniform in [-1, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

fn close(what: &str, c: &[f64], r: &[f64]) {
    assert_eq!(c.len(), r.len(), "{what}: length");
    let scale = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = c
        .iter()
        .zip(r)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    // Shown with `--nocapture`: the measured agreement, for notes.
    eprintln!(
        "{what}: C vs Rust, max relative difference {:.1e}",
        err / scale
    );
    assert!(
        err <= TOL * scale,
        "{what}: C and Rust differ by {err:e} (relative {:e}, tolerance {TOL:e})\nC:    {c:?}\nRust: {r:?}",
        err / scale
    );
}

/// Compare the C of `scene` (assembled with `constants`, or the scene's)
/// against the Rust system of `reference` (the same scene with those
/// constants), at random states and times in `[0, t_max]`.
fn compare(scene: &Scene, reference: &Scene, constants: Option<&[f64]>, name: &str, t_max: f64) {
    compare_with_inputs(scene, reference, constants, name, t_max, &[]);
}

/// [`compare`] with input signals: the C reads each named signal's value and
/// rate from `u`; the Rust reference gets them as constant-rate ramps
/// `value(t) = v + r (t - t_k)`, evaluated at `t_k` (same value and rate).
fn compare_with_inputs(
    scene: &Scene,
    reference: &Scene,
    constants: Option<&[f64]>,
    name: &str,
    t_max: f64,
    inputs: &[&str],
) {
    let exe = build(scene, name);
    let a = assemble_with(reference, Specialize::Scene).expect("assemble");
    let sys = &a.system;
    let ns = 2 * sys.coordinate_count();
    let values: Vec<f64> = match constants {
        Some(c) => c.to_vec(),
        None => a
            .derived
            .constants
            .iter()
            .map(|n| scene.constant(n).unwrap())
            .collect(),
    };
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut input = values
        .iter()
        .map(|v| format!("{v:e}"))
        .collect::<Vec<_>>()
        .join(" ");
    input.push('\n');
    let mut records = Vec::new();
    for k in 0..12 {
        // t = 0, inside the profiles' ramps, and past them.
        let t = if k == 0 {
            0.0
        } else {
            t_max * (0.5 + 0.5 * rng.next())
        };
        let x: Vec<f64> = (0..ns).map(|_| 0.1 * rng.next()).collect();
        let u: Vec<f64> = (0..2 * inputs.len()).map(|_| 2.0 * rng.next()).collect();
        input.push_str(&format!("{t:e}"));
        for v in x.iter().chain(&u) {
            input.push_str(&format!(" {v:e}"));
        }
        input.push('\n');
        records.push((t, x, u));
    }
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("run the harness");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{name}: harness failed");
    let nums: Vec<f64> = String::from_utf8(out.stdout)
        .unwrap()
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(nums[0], 0.0, "{name}: init returned {}", nums[0]);
    let no = sys.evaluate_outputs(&DVector::zeros(ns)).len();
    let per = ns + ns * ns + no;
    assert_eq!(nums.len(), 1 + per * records.len(), "{name}: output count");
    for (k, (t, x, u)) in records.iter().enumerate() {
        let base = 1 + k * per;
        let held;
        let sys = if inputs.is_empty() {
            sys
        } else {
            // The scene's motion with each input replaced by a ramp through
            // (t, value) with the input's rate: same value and rate at t.
            let mut motion = kanegen_engine::run::motion(reference, &a.derived).unwrap();
            for (i, n) in inputs.iter().enumerate() {
                let (v, rate) = (u[2 * i], u[2 * i + 1]);
                motion = motion.with(
                    n.to_string(),
                    Profile::Ramp {
                        rate,
                        initial: v - rate * t,
                    },
                );
            }
            let params = Parameters {
                constants: a
                    .derived
                    .constants
                    .iter()
                    .map(|n| (n.clone(), reference.constant(n).unwrap()))
                    .collect(),
                mode_counts: a.modes.iter().cloned().collect(),
                ..Parameters::default()
            };
            held = GenericSystem::with_motion(&a.derived, &params, &motion).unwrap();
            &held
        };
        let y = DVector::from_column_slice(x);
        let mut dy = DVector::zeros(ns);
        sys.rhs_inplace(*t, &y, &mut dy);
        close(
            &format!("{name}: rhs at t = {t}"),
            &nums[base..base + ns],
            dy.as_slice(),
        );
        let mut jac = DMatrix::zeros(ns, ns);
        sys.jacobian_inplace(*t, &mut jac);
        let jac_rows: Vec<f64> = (0..ns)
            .flat_map(|i| (0..ns).map(move |j| (i, j)))
            .map(|(i, j)| jac[(i, j)])
            .collect();
        close(
            &format!("{name}: Jacobian at t = {t}"),
            &nums[base + ns..base + ns + ns * ns],
            &jac_rows,
        );
        close(
            &format!("{name}: outputs"),
            &nums[base + ns + ns * ns..base + per],
            &sys.evaluate_outputs(&y),
        );
    }
}

fn load(rel: &str) -> Scene {
    Scene::load(&repo().join(rel)).expect("scene")
}

fn parse(text: &str, name: &str) -> Scene {
    Scene::parse(text, name, &repo().join("examples/scenes")).expect("scene")
}

const HDV_SPIN: &str = r#"
model = "hdv"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 2
u2 = 3
u3 = 2
[motion]
w1 = { kind = "constant", value = 3.0 }
[initial]
tip_u2 = 0.1
[solve]
t_end = 1.0
method = "auto"
output_every = 0.1
outputs = ["tip_u1", "tip_u2", "tip_u3"]
"#;

#[test]
fn lateral_translation_matches_rust() {
    let s = load("examples/scenes/lateral-translation.toml");
    compare(&s, &s, None, "lateral", 20.0);
}

#[test]
fn spin_up_with_axial_mode_matches_rust() {
    let s = load("examples/scenes/spin-up-ts15.toml");
    // Times on both sides of the end of the ramp (15 s).
    compare(&s, &s, None, "spin_up", 30.0);
}

#[test]
fn constant_spin_hdv_matches_rust() {
    let s = parse(HDV_SPIN, "hdv-spin.toml");
    compare(&s, &s, None, "hdv_spin", 1.0);
    let files = c_files(&s, "kg").unwrap();
    assert!(files.header.contains("#define KG_TIME_INVARIANT 1"));
    // The initial state: tip_u2 = 0.1 through the first u2 mode (tip value 2).
    assert!(files.source.contains("const double kg_x0[]"));
}

#[test]
fn table_profile_matches_rust() {
    let text = r#"
model = "hdv"
[beam]
length = 8.0
mass_per_length = 2.0
ea = 1.0e7
ei_zz = 2.0e4
ei_yy = 2.0e4
[modes]
axial = 1
u2 = 2
u3 = 0
[motion]
w3 = { kind = "table", file = "w3.csv" }
[initial]
tip_u2 = 0.05
[solve]
t_end = 6.0
method = "auto"
output_every = 0.1
outputs = ["tip_u2"]
"#;
    let dir = scratch("table_scene");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("w3.csv"),
        "time,w3\n0,0\n1,0.5\n2.5,2\n4,2.2\n6,2\n8,2\n",
    )
    .unwrap();
    let s = Scene::parse(text, "table.toml", &dir).expect("scene");
    // Times past the table's end too (held value, zero rate).
    compare(&s, &s, None, "table", 9.0);
}

#[test]
fn input_signal_is_read_from_u() {
    // w3 from outside (value and rate in u), on the spin-up scene.
    let mut s = load("examples/scenes/spin-up-ts15.toml");
    s.motion.retain(|(n, _)| n != "w3");
    s.motion.push(("w3".into(), kanegen_engine::Signal::Input));
    let files = c_files(&s, "kg").unwrap();
    assert!(
        files.header.contains("#define KG_N_INPUTS 2"),
        "{}",
        files.header
    );
    assert!(
        files.source.contains("\"w3\",\n    \"dw3\""),
        "{}",
        files.source
    );
    compare_with_inputs(&s, &s, None, "input", 30.0, &["w3"]);
}

#[test]
fn constants_are_tunable() {
    let s = load("examples/scenes/spin-up-ts15.toml");
    let files = c_files(&s, "kg").unwrap();
    assert!(files.tunable);
    assert!(files.header.contains("#define KG_CONSTANTS_TUNABLE 1"));
    // Other beam properties, given to kg_init; the reference assembles
    // them in Rust.
    let mut other = s.clone();
    other.beam.length = 7.5;
    other.beam.mass_per_length = 3.1;
    other.beam.ea = 4.0e7;
    other.beam.ei_zz = 9.0e3;
    other.beam.ei_yy = 2.0e4;
    let a = assemble_with(&other, Specialize::Scene).unwrap();
    let values: Vec<f64> = a
        .derived
        .constants
        .iter()
        .map(|n| other.constant(n).unwrap())
        .collect();
    assert_ne!(values[0], 10.0);
    compare(&s, &other, Some(&values), "tuned", 30.0);
}

#[test]
fn snapshot_of_a_small_scene() {
    let text = r#"
model = "hdv"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 1
u2 = 1
u3 = 0
[motion]
w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }
[solve]
t_end = 1.0
method = "auto"
output_every = 0.1
outputs = ["tip_u2"]
"#;
    let s = parse(text, "small.toml");
    let files = c_files(&s, "small").unwrap();
    insta::assert_snapshot!("small_h", files.header);
    insta::assert_snapshot!("small_c", files.source);
}

#[test]
fn bad_prefix_is_an_error() {
    let s = load("examples/scenes/lateral-translation.toml");
    for (prefix, needle) in [
        ("", "empty"),
        ("1abc", "must start with a letter"),
        ("a-b", "contains `-`"),
        ("__x", "reserved"),
    ] {
        let e = c_files(&s, prefix).unwrap_err().to_string();
        assert!(e.contains(needle), "prefix {prefix:?}: {e}");
    }
}

#[test]
fn unwritable_dir_is_an_error_and_leaves_nothing() {
    let s = load("examples/scenes/lateral-translation.toml");
    let files = c_files(&s, "kg").unwrap();
    let base = scratch("unwritable");
    std::fs::create_dir_all(&base).unwrap();
    // A folder below a regular file cannot be created.
    let file = base.join("plain");
    std::fs::write(&file, "x").unwrap();
    let e = write_files(&files, &file.join("out"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot create the folder"), "{e}");
    // An existing path that is a file is not a folder either.
    let e = write_files(&files, &file).unwrap_err().to_string();
    assert!(e.contains("plain"), "{e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    let listing: Vec<_> = std::fs::read_dir(&base).unwrap().collect();
    assert_eq!(listing.len(), 1, "left behind: {listing:?}");
}

/// Modal damping (`[damping]`) reaches the C: at the scene's constants and,
/// tunable, at other beam properties given to `kg_init` (the damping
/// matrix follows `2 zeta sqrt(c_K c_M) N_C`; the reference is the Rust
/// system assembled at those properties, damping computed there from its
/// own `M_ff` and `K_ff`). Same tolerance as the other comparisons.
#[test]
fn modal_damping_matches_rust_and_follows_the_constants() {
    let text = HDV_SPIN.replace(
        "[solve]",
        "[damping]\naxial = 0.01\nu2 = 0.02\nu3 = 0.05\n[solve]",
    );
    let s = parse(&text, "hdv-damped.toml");
    let files = c_files(&s, "kg").unwrap();
    assert!(files.tunable, "{}", files.header);
    assert!(
        files.source.contains("modal damping of `u2`"),
        "{}",
        files.source
    );
    assert!(files.source.contains("sqrt("), "{}", files.source);
    compare(&s, &s, None, "hdv_damped", 1.0);

    let mut other = s.clone();
    other.beam.length = 7.5;
    other.beam.mass_per_length = 3.1;
    other.beam.ea = 4.0e7;
    other.beam.ei_zz = 9.0e3;
    other.beam.ei_yy = 2.0e4;
    let a = assemble_with(&other, Specialize::Scene).unwrap();
    assert!(a.system.damping_matrix().amax() > 0.0);
    let values: Vec<f64> = a
        .derived
        .constants
        .iter()
        .map(|n| other.constant(n).unwrap())
        .collect();
    compare(&s, &other, Some(&values), "hdv_damped_tuned", 1.0);
}

/// Issue 14 (dissipation): the Kelvin-Voigt beam's damping terms
/// (`eta EI int phi'' phi'' dx qd`, constant, separated into `eta` and
/// `EIzz` like the stiffness) reach the C kernels: the compiled C matches the
/// Rust system of the same scene, and the response decays.
#[test]
fn kelvin_voigt_damping_matches_rust() {
    let text = r#"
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
axial = 2
u2 = 3
u3 = 2
[motion]
w1 = { kind = "constant", value = 3.0 }
[initial]
tip_u2 = 0.1
[solve]
t_end = 4.0
method = "auto"
output_every = 0.1
outputs = ["tip_u1", "tip_u2", "tip_u3"]
"#;
    let s = parse(text, "kelvin-voigt.toml");
    compare(&s, &s, None, "kelvin_voigt", 4.0);
    let files = c_files(&s, "kg").unwrap();
    assert!(files.source.contains("eta"), "eta is a constant of the C");
    // `eta` is separated from the kernels: the same C given eta = 0.05 at
    // kg_init matches the Rust system assembled with eta = 0.05.
    if files.tunable {
        let mut other = s.clone();
        other.constants.retain(|(n, _)| n != "eta");
        other.constants.push(("eta".into(), 0.05));
        let a = assemble_with(&other, Specialize::Scene).unwrap();
        let values: Vec<f64> = a
            .derived
            .constants
            .iter()
            .map(|n| other.constant(n).unwrap())
            .collect();
        compare(&s, &other, Some(&values), "kelvin_voigt_tuned", 4.0);
    } else {
        panic!("the Kelvin-Voigt C should have tunable constants");
    }
}
