//! Stiff step counts (project issue 13): on the HDV spin-up the axial modes
//! (~760-6800 rad/s) are stiff but driven quasi-statically by the
//! centrifugal and bending loads. Radau IIA 5 (stage order 3) tracks that
//! forced response as accurately as the bending one, so its step count is
//! set by the bending dynamics and does not grow with the axial mode count.
//! SDIRK4 (stage order 1) does not: its local error on the driven axial
//! coordinates is `O(h g'' / omega)` (order reduction; `sdirk4.rs`), and
//! its steps are set by the first axial mode. The 240 s spin-up figures are
//! `cargo run --release -p kanegen-runtime --example sdirk_steps`.

use std::collections::BTreeMap;

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::profile::{BoundMotion, Motion, Profile};
use kanegen_runtime::system::Outputs;
use nalgebra::DVector;

/// HDV, `axial` axial and 3 in-plane bending modes, spun up to 6 rad/s in
/// 15 s.
fn system(axial: usize) -> GenericSystem<BoundMotion> {
    let d = kanegen::derive_model("hdv").unwrap().system;
    let constants: BTreeMap<String, f64> = [
        ("L", 10.0),
        ("rho", 1.2),
        ("EA", 2.8e7),
        ("EIzz", 1.4e4),
        ("EIyy", 1.4e4),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let mode_counts = [("s", axial), ("u2", 3), ("u3", 0)]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    let p = Parameters {
        constants,
        mode_counts,
        ..Parameters::default()
    };
    let motion = Motion::at_rest().with("w3", Profile::spin_up(6.0, 15.0));
    GenericSystem::with_motion(&d, &p, &motion).unwrap()
}

/// At rest with the first in-plane mode at tip deflection 0.1 m (bending
/// modes have tip value 2); the axial coordinates at their equilibrium,
/// zero (no spin at t = 0).
fn initial(sys: &GenericSystem<BoundMotion>) -> DVector<f64> {
    let mut y = DVector::zeros(2 * sys.coordinate_count());
    let b = sys
        .coordinate_layout()
        .iter()
        .find(|b| b.field == "u2")
        .unwrap();
    y[b.offset] = 0.05;
    y
}

fn options(method: Method, rtol: f64, atol: f64) -> SolverOptions {
    let mut o = SolverOptions::with_method(method);
    o.rtol = rtol;
    o.atol = atol;
    o.max_steps = 10_000_000;
    o
}

fn steps(method: Method, axial: usize) -> usize {
    let sys = system(axial);
    let y0 = initial(&sys);
    solve(&sys, 0.0, &y0, &[30.0], &options(method, 1e-8, 1e-10))
        .unwrap()
        .stats
        .steps
}

/// 30 s of the Ts = 15 s spin-up with the first in-plane mode excited:
/// Radau5's step count with 3 axial modes (fastest ~3800 rad/s) is within
/// 1.5x of the count without axial modes. Measured: Radau5 0 -> 3 axial
/// modes 3872 -> 3599 steps; SDIRK4 4193 -> 26273 (6.3x).
#[test]
fn radau5_step_count_is_flat_in_the_axial_mode_count() {
    let r0 = steps(Method::Radau5, 0);
    let r3 = steps(Method::Radau5, 3);
    let s0 = steps(Method::Sdirk4, 0);
    let s3 = steps(Method::Sdirk4, 3);
    println!("steps, axial 0 -> 3: radau5 {r0} -> {r3}; sdirk4 {s0} -> {s3}");
    assert!((r3 as f64) < 1.5 * r0 as f64, "radau5 {r0} -> {r3}");
    assert!(r3 < s3);
}

/// Accuracy on the stiff system: Radau5 at rtol 1e-8 against DOP853 at
/// rtol 1e-12 on the same system with 1 axial mode (~760 rad/s, which
/// DOP853 resolves) over 3 s, the tip_u2 history every 0.05 s, relative to
/// its peak (0.25 m). The bound is rtol itself: the global error of a
/// tolerance-controlled run over ~2 periods of the first mode is a small
/// multiple of rtol at most; measured 1.2e-9 (SDIRK4: 2.2e-9). DOP853 at
/// 1e-12 is converged to ~1e-11 on these scenes (docs/benchmarks.md,
/// self-consistency against rtol/10), far below the bound.
#[test]
fn radau5_matches_dop853_with_an_axial_mode() {
    let sys = system(1);
    let y0 = initial(&sys);
    let times: Vec<f64> = (1..=60).map(|k| 0.05 * k as f64).collect();
    let k = sys
        .output_names()
        .iter()
        .position(|n| *n == "tip_u2")
        .unwrap();
    let tip = |method: Method, rtol: f64, atol: f64| -> Vec<f64> {
        solve(&sys, 0.0, &y0, &times, &options(method, rtol, atol))
            .unwrap()
            .states
            .iter()
            .map(|y| sys.evaluate_outputs(y)[k])
            .collect()
    };
    let reference = tip(Method::Dop853, 1e-12, 1e-14);
    let peak = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = |h: &[f64]| {
        h.iter()
            .zip(&reference)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
            / peak
    };
    let radau = err(&tip(Method::Radau5, 1e-8, 1e-10));
    let sdirk = err(&tip(Method::Sdirk4, 1e-8, 1e-10));
    println!(
        "tip_u2 error vs dop853 (relative to peak {peak:.3e}): radau5 {radau:.2e}, sdirk4 {sdirk:.2e}"
    );
    assert!(radau < 1e-8, "{radau:e}");
}

/// `Method::Auto` (the default; issue 13): it never fails where a stiff
/// method succeeds, and it says which methods ran. Three cases of the same
/// spin-up: stiff throughout (3 axial modes over 30 s: the spectral radius
/// bound times the span exceeds `AUTO_STIFF_AT_START`, so Radau5 from the
/// start) and not stiff (no axial mode: DOP853 throughout). The switch is
/// `auto_switches_when_the_stiffness_test_fires`. Each agrees with DOP853 at rtol 1e-12 over the first 3 s to
/// 1e-7 of the 0.1 m peak (10 rtol: the runs are tolerance-controlled).
#[test]
fn auto_picks_and_switches_methods() {
    use kanegen_runtime::integrate::{AUTO_STIFF_AT_START, Stepper};
    for (axial, t_end, expect) in [
        (3usize, 30.0, vec![Method::Radau5]),
        (0, 30.0, vec![Method::Dop853]),
    ] {
        let sys = system(axial);
        let y0 = initial(&sys);
        let rho =
            kanegen_runtime::system::FirstOrderSystem::spectral_radius_bound(&sys, 0.0).unwrap();
        let mut stepper =
            Stepper::new(&sys, 0.0, &y0, t_end, options(Method::Auto, 1e-8, 1e-10)).unwrap();
        while stepper.t() < t_end {
            stepper.step().unwrap();
        }
        let ran: Vec<Method> = stepper.segments().iter().map(|s| s.1).collect();
        assert_eq!(
            ran,
            expect,
            "{axial} axial modes: rho T = {:.3e} (threshold {AUTO_STIFF_AT_START:.0e}), segments {:?}",
            rho * t_end,
            stepper.segments()
        );
        let times: Vec<f64> = (0..=300).map(|k| 0.01 * f64::from(k)).collect();
        let a = solve(&sys, 0.0, &y0, &times, &options(Method::Auto, 1e-8, 1e-10)).unwrap();
        let b = solve(
            &sys,
            0.0,
            &y0,
            &times,
            &options(Method::Dop853, 1e-12, 1e-14),
        )
        .unwrap();
        let k = sys
            .output_names()
            .iter()
            .position(|n| *n == "tip_u2")
            .unwrap();
        let mut out_a = vec![0.0; sys.output_names().len()];
        let mut out_b = out_a.clone();
        let mut err: f64 = 0.0;
        for (ya, yb) in a.states.iter().zip(&b.states) {
            sys.outputs_inplace(ya, &mut out_a);
            sys.outputs_inplace(yb, &mut out_b);
            err = err.max((out_a[k] - out_b[k]).abs());
        }
        assert!(err <= 1e-7 * 0.1, "{axial} axial modes: error {err:e}");
    }
}

/// The spin-up from rest with 3 axial modes over 30 s, with the implicit
/// start turned off (`auto_stiff_at_start = inf`), so `auto` starts with
/// DOP853, whose steps the axial modes then limit by stability until
/// Hairer's stiffness test fires; Radau5 takes over from the last accepted
/// step. The result agrees with Radau5 at rtol 1e-12 (DOP853 itself stops
/// on stiffness at t = 23.5 s over this span) to 1e-7 of the peak tip
/// deflection (10 rtol of a tolerance-controlled run).
#[test]
fn auto_switches_when_the_stiffness_test_fires() {
    use kanegen_runtime::integrate::Stepper;
    let sys = system(3);
    let y0 = DVector::zeros(2 * sys.coordinate_count());
    let t_end = 30.0;
    let mut explicit_first = options(Method::Auto, 1e-8, 1e-10);
    explicit_first.auto_stiff_at_start = f64::INFINITY;
    let mut stepper = Stepper::new(&sys, 0.0, &y0, t_end, explicit_first).unwrap();
    while stepper.t() < t_end {
        stepper.step().unwrap();
    }
    let ran: Vec<Method> = stepper.segments().iter().map(|s| s.1).collect();
    assert_eq!(
        ran,
        [Method::Dop853, Method::Radau5],
        "{:?}",
        stepper.segments()
    );
    let switch = stepper.segments()[1].0;
    assert!(switch > 1.0 && switch < t_end, "{switch}");
    let times: Vec<f64> = (0..=300).map(|k| 0.1 * f64::from(k)).collect();
    let a = solve(&sys, 0.0, &y0, &times, &explicit_first).unwrap();
    let b = solve(
        &sys,
        0.0,
        &y0,
        &times,
        &options(Method::Radau5, 1e-12, 1e-14),
    )
    .unwrap();
    let k = sys
        .output_names()
        .iter()
        .position(|n| *n == "tip_u2")
        .unwrap();
    let mut out_a = vec![0.0; sys.output_names().len()];
    let mut out_b = out_a.clone();
    let (mut err, mut peak): (f64, f64) = (0.0, 0.0);
    for (ya, yb) in a.states.iter().zip(&b.states) {
        sys.outputs_inplace(ya, &mut out_a);
        sys.outputs_inplace(yb, &mut out_b);
        err = err.max((out_a[k] - out_b[k]).abs());
        peak = peak.max(out_b[k].abs());
    }
    assert!(err <= 1e-7 * peak, "error {err:e}, peak {peak:e}");
}
