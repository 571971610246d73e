//! `Method::Magnus4`, the commutator-free Magnus integrator for
//! `y' = A(t) y + b(t)`: order, exactness on time-invariant systems, the HDV
//! spin-up against a tight SDIRK4 reference with and without axial modes,
//! dense output, and refusal of non-affine systems. Tolerances and their
//! sources are stated per check.

use std::collections::BTreeMap;

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolveError, SolverOptions, StepStatus, Stepper, solve};
use kanegen_runtime::profile::{Motion, Profile};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{Const, DVector, SMatrix, SVector};

/// `y' = -a(t) y + b(t)` with the manufactured solution
/// `y(t) = 2 + cos 3t + 0.1 t`, `a(t) = 1 + 0.5 sin 2t`, `b = y' + a y`.
/// The augmented generators `[[-a, b], [0, 0]]` at different times do not
/// commute, so the order of CF4's factors matters.
struct Scalar;

fn scalar_exact(t: f64) -> f64 {
    2.0 + (3.0 * t).cos() + 0.1 * t
}

fn scalar_a(t: f64) -> f64 {
    1.0 + 0.5 * (2.0 * t).sin()
}

impl FirstOrderSystem for Scalar {
    type Dim = Const<1>;
    fn dim(&self) -> Const<1> {
        Const
    }
    fn rhs_inplace(&self, t: f64, y: &SVector<f64, 1>, dy: &mut SVector<f64, 1>) {
        let dyex = -3.0 * (3.0 * t).sin() + 0.1;
        let b = dyex + scalar_a(t) * scalar_exact(t);
        dy[0] = -scalar_a(t) * y[0] + b;
    }
    fn jacobian_inplace(&self, t: f64, jac: &mut SMatrix<f64, 1, 1>) {
        jac[(0, 0)] = -scalar_a(t);
    }
}

/// A forced Mathieu oscillator `q'' + 0.1 q' + (4 + 2 cos 3t) q = sin t`.
struct Mathieu;

impl FirstOrderSystem for Mathieu {
    type Dim = Const<2>;
    fn dim(&self) -> Const<2> {
        Const
    }
    fn rhs_inplace(&self, t: f64, y: &SVector<f64, 2>, dy: &mut SVector<f64, 2>) {
        dy[0] = y[1];
        dy[1] = -(4.0 + 2.0 * (3.0 * t).cos()) * y[0] - 0.1 * y[1] + t.sin();
    }
    fn jacobian_inplace(&self, t: f64, jac: &mut SMatrix<f64, 2, 2>) {
        *jac = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -(4.0 + 2.0 * (3.0 * t).cos()), -0.1);
    }
}

/// Fixed steps: `h0 = h_max = h` and tolerances so loose that no step is
/// rejected or grown. (Each step is two CF4 half steps, so the CF4 step is
/// `h / 2`.)
fn fixed(h: f64) -> SolverOptions {
    let mut o = SolverOptions::with_method(Method::Magnus4);
    o.rtol = 1e6;
    o.atol = 1e6;
    o.h0 = Some(h);
    o.h_max = Some(h);
    o
}

/// Halving the step divides the error by 2^4 = 16 (order 4), on the scalar
/// manufactured solution (closed form) and on the Mathieu oscillator (against
/// DOP853 at rtol = atol = 1e-13, whose global error, ~1e-12, is far below
/// the errors compared). Observed orders must lie in [3.7, 4.3]; a method
/// with the factors in the wrong order is 2nd order and fails.
#[test]
fn magnus4_converges_with_order_four() {
    let t_end = 4.0;
    let scalar = |h: f64| {
        let y0 = SVector::<f64, 1>::new(scalar_exact(0.0));
        let sol = solve(&Scalar, 0.0, &y0, &[t_end], &fixed(h)).unwrap();
        assert_eq!(sol.stats.rejected, 0);
        (sol.states[0][0] - scalar_exact(t_end)).abs()
    };
    let mut tight = SolverOptions::with_method(Method::Dop853);
    tight.rtol = 1e-13;
    tight.atol = 1e-13;
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let reference = solve(&Mathieu, 0.0, &y0, &[t_end], &tight).unwrap().states[0];
    let mathieu = |h: f64| {
        let sol = solve(&Mathieu, 0.0, &y0, &[t_end], &fixed(h)).unwrap();
        assert_eq!(sol.stats.rejected, 0);
        (sol.states[0] - reference).amax()
    };
    for (name, f) in [
        ("scalar", &scalar as &dyn Fn(f64) -> f64),
        ("mathieu", &mathieu),
    ] {
        let e: Vec<f64> = [0.4, 0.2, 0.1].iter().map(|h| f(*h)).collect();
        let orders = [(e[0] / e[1]).log2(), (e[1] / e[2]).log2()];
        println!("{name}: errors {e:?}, observed orders {orders:?}");
        for p in orders {
            assert!((3.7..4.3).contains(&p), "{name}: order {p}");
        }
        assert!(e[2] < 1e-6, "{name}: {e:?}");
    }
}

/// Adaptive: the global error follows the tolerance (closed form, scalar).
/// At rtol = atol = 1e-6, 1e-8, 1e-10 the error at t = 10 stays below
/// 20 tol (the usual margin for local-error control over a few dozen
/// steps) and the step count grows like tol^(-1/5) (between 1.3x and 4x per
/// factor 100).
#[test]
fn magnus4_meets_tolerance() {
    let y0 = SVector::<f64, 1>::new(scalar_exact(0.0));
    let mut last_steps = 0;
    for tol in [1e-6, 1e-8, 1e-10] {
        let mut o = SolverOptions::with_method(Method::Magnus4);
        o.rtol = tol;
        o.atol = tol;
        let sol = solve(&Scalar, 0.0, &y0, &[10.0], &o).unwrap();
        let err = (sol.states[0][0] - scalar_exact(10.0)).abs();
        let steps = sol.stats.accepted;
        println!("tol {tol:e}: error {err:e}, {steps} steps, {:?}", sol.stats);
        assert!(err < 20.0 * tol, "tol {tol}: {err}");
        if last_steps > 0 {
            let r = steps as f64 / last_steps as f64;
            assert!((1.3..4.0).contains(&r), "step ratio {r}");
        }
        last_steps = steps;
    }
}

/// A time-invariant, damped, forced 3-mode system with one stiff mode
/// (omega = 1, 30, 6800 rad/s): CF4 is then the exact propagator, so
/// Magnus4 (dense output at every 0.1 s) matches `Method::Exact` to 1e-10
/// absolute (states of order 1; both are exact up to rounding in the
/// exponential, ~1e-13 relative per step times the phase `omega t`), in a
/// handful of steps.
#[test]
fn magnus4_matches_exact_on_time_invariant_system() {
    struct Lti;
    const W: [f64; 3] = [1.0, 30.0, 6800.0];
    impl Lti {
        fn a() -> SMatrix<f64, 6, 6> {
            let mut a = SMatrix::<f64, 6, 6>::zeros();
            for k in 0..3 {
                a[(k, k + 3)] = 1.0;
                a[(k + 3, k)] = -W[k] * W[k];
                a[(k + 3, k + 3)] = -0.02 * W[k];
            }
            a[(3, 1)] = 0.5; // couple mode 2 into mode 1
            a
        }
    }
    impl FirstOrderSystem for Lti {
        type Dim = Const<6>;
        fn dim(&self) -> Const<6> {
            Const
        }
        fn rhs_inplace(&self, _t: f64, y: &SVector<f64, 6>, dy: &mut SVector<f64, 6>) {
            *dy = Lti::a() * y;
            dy[3] += 1.0;
            dy[5] += 1000.0;
        }
        fn jacobian_inplace(&self, _t: f64, jac: &mut SMatrix<f64, 6, 6>) {
            *jac = Lti::a();
        }
        fn is_time_invariant(&self) -> bool {
            true
        }
    }
    let y0 = SVector::<f64, 6>::from_column_slice(&[1.0, 0.1, 1e-4, 0.0, 0.0, 0.5]);
    let times: Vec<f64> = (0..=100).map(|k| 0.1 * k as f64).collect();
    let exact = solve(
        &Lti,
        0.0,
        &y0,
        &times,
        &SolverOptions::with_method(Method::Exact),
    )
    .unwrap();
    let magnus = solve(
        &Lti,
        0.0,
        &y0,
        &times,
        &SolverOptions::with_method(Method::Magnus4),
    )
    .unwrap();
    let worst = exact
        .states
        .iter()
        .zip(&magnus.states)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    println!("worst difference {worst:e}, {:?}", magnus.stats);
    assert!(worst < 1e-10, "{worst}");
    assert!(magnus.stats.accepted < 20, "{:?}", magnus.stats);
}

/// Off-step dense output on the Mathieu oscillator at rtol = atol = 1e-9:
/// 2000 output times (about 5 per step) against DOP853 at 1e-13. The error
/// at the off-step times is within 2x the worst step-end error (measured
/// via `Stepper`), and below 1e-7: a CF4 sub-step of at most half a step,
/// so of the method's order, not a 3rd-order Hermite cubic.
#[test]
fn magnus4_dense_output_is_as_accurate_as_step_ends() {
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let mut o = SolverOptions::with_method(Method::Magnus4);
    o.rtol = 1e-9;
    o.atol = 1e-9;
    let mut tight = SolverOptions::with_method(Method::Dop853);
    tight.rtol = 1e-13;
    tight.atol = 1e-13;
    let t_end = 20.0;
    // Step ends.
    let mut st = Stepper::new(&Mathieu, 0.0, &y0, t_end, o).unwrap();
    let mut ends = vec![];
    let mut end_states = vec![];
    loop {
        match st.step().unwrap() {
            StepStatus::Finished => break,
            StepStatus::Accepted => {
                ends.push(st.t());
                end_states.push(*st.y());
            }
            StepStatus::Rejected => {}
        }
    }
    let reference = solve(&Mathieu, 0.0, &y0, &ends, &tight).unwrap();
    let end_err = reference
        .states
        .iter()
        .zip(&end_states)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    // Off-step times (irrational spacing).
    let times: Vec<f64> = (1..=2000)
        .map(|k| k as f64 * (t_end / 2000.0) * 0.999)
        .collect();
    let sol = solve(&Mathieu, 0.0, &y0, &times, &o).unwrap();
    let reference = solve(&Mathieu, 0.0, &y0, &times, &tight).unwrap();
    let dense_err = reference
        .states
        .iter()
        .zip(&sol.states)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    println!(
        "{} steps; step-end error {end_err:e}, dense error {dense_err:e}",
        ends.len()
    );
    assert!(ends.len() < 1000, "{}", ends.len());
    assert!(
        dense_err < 2.0 * end_err.max(1e-12),
        "{dense_err} vs {end_err}"
    );
    assert!(dense_err < 1e-7, "{dense_err}");
}

/// The same linear oscillator, but declaring itself non-affine: refused
/// before any step, with the method and the reason in the message.
#[test]
fn magnus4_refuses_non_affine_systems() {
    struct Nonlinear;
    impl FirstOrderSystem for Nonlinear {
        type Dim = Const<2>;
        fn dim(&self) -> Const<2> {
            Const
        }
        fn rhs_inplace(&self, _t: f64, y: &SVector<f64, 2>, dy: &mut SVector<f64, 2>) {
            dy[0] = y[1];
            dy[1] = -y[0].sin();
        }
        fn jacobian_inplace(&self, _t: f64, jac: &mut SMatrix<f64, 2, 2>) {
            *jac = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -1.0, 0.0);
        }
        fn is_affine(&self) -> bool {
            false
        }
    }
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let o = SolverOptions::with_method(Method::Magnus4);
    let err = Stepper::new(&Nonlinear, 0.0, &y0, 1.0, o).unwrap_err();
    let SolveError::InvalidInput { reason } = &err else {
        panic!("{err:?}");
    };
    assert!(
        reason.contains("Magnus4") && reason.contains("affine"),
        "{reason}"
    );
    let failure = solve(&Nonlinear, 0.0, &y0, &[0.5, 1.0], &o).unwrap_err();
    assert!(matches!(failure.error, SolveError::InvalidInput { .. }));
    assert!(failure.partial.times.is_empty());
    // Explicit methods still take it.
    assert!(solve(&Nonlinear, 0.0, &y0, &[1.0], &SolverOptions::default()).is_ok());
}

fn hdv(axial: usize) -> GenericSystem<kanegen_runtime::profile::BoundMotion> {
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
    let p = Parameters {
        constants,
        mode_counts: BTreeMap::from([
            ("s".to_string(), axial),
            ("u2".to_string(), 3),
            ("u3".to_string(), 0),
        ]),
        ..Parameters::default()
    };
    let motion = Motion::at_rest().with("w3", Profile::spin_up(6.0, 15.0));
    GenericSystem::with_motion(&d, &p, &motion).unwrap()
}

/// The HDV spin-up (w3 to 6 rad/s in 15 s) over [0, 30] s with 3 axial and 3
/// chordwise modes, at rest initially, outputs every 0.5 s. Magnus4 at rtol
/// 1e-8 (atol 1e-10) against Radau5 at rtol 1e-10 (atol 1e-12; Radau5
/// agrees with DOP853 at rtol 1e-12 to 1.2e-9 of the peak on the same
/// spin-up, `stiff_steps.rs`; the figures below were first measured
/// against SDIRK4 at 1e-10, which agrees with DOP853 to 2e-12). Differences relative to the largest magnitude of each kind:
///
/// - chordwise (u2) coordinates below 1e-7, rates below 2e-7 (measured
///   9.4e-10 and 6.8e-8): the requested accuracy.
/// - axial (s) coordinates below 1e-5, axial rates below 1e-2 (measured
///   9.4e-7 and 4.2e-3). The axial rates are a small (6e-5 m/s) undamped
///   vibration at up to 3800 rad/s; each step leaves a local error of order
///   atol in it, which nothing damps, and thousands of steps add up. SDIRK4
///   at the same rtol is ~10x closer there (its numerical damping removes
///   the vibration it excites).
///
/// Step counts, 0 against 3 axial modes: the forcing costs no steps (with
/// `A` frozen and the real `b(t)`: 75 and 72 steps), but the time-varying
/// coupling of the stiff axial modes to the chordwise ones (Coriolis `w3`,
/// Euler `dw3` terms in `A(t)`) does: measured 1079 and 4337 accepted steps
/// (SDIRK4 at the same tolerance: 3627 and 20035). Each CF4 factor freezes
/// that coupling, so a stiff undamped mode's equilibrium moves in jumps, a
/// first-order error in the stiff limit. Asserted: the growth stays below
/// 5x (13x for CF4 with the plain `[[A, b], [0, 0]]` augmentation).
#[test]
fn magnus4_hdv_spin_up_against_radau5_and_axial_step_counts() {
    let times: Vec<f64> = (0..=60).map(|k| 0.5 * k as f64).collect();
    let mut steps = vec![];
    for axial in [0, 3] {
        let sys = hdv(axial);
        let y0 = DVector::zeros(sys.dim().0);
        let mut o = SolverOptions::with_method(Method::Magnus4);
        o.rtol = 1e-8;
        o.atol = 1e-10;
        let sol = solve(&sys, 0.0, &y0, &times, &o).unwrap();
        steps.push(sol.stats.accepted);
        println!("{axial} axial modes: {:?}", sol.stats);
        if axial == 3 {
            let mut r = SolverOptions::with_method(Method::Radau5);
            r.rtol = 1e-10;
            r.atol = 1e-12;
            let reference = solve(&sys, 0.0, &y0, &times, &r).unwrap();
            println!("reference: {:?}", reference.stats);
            let nq = sys.dim().0 / 2;
            for block in sys.coordinate_layout() {
                let (tol_q, tol_v) = if block.field == "s" {
                    (1e-5, 1e-2)
                } else {
                    (1e-7, 2e-7)
                };
                for (offset, tol, what) in [(0, tol_q, "coordinates"), (nq, tol_v, "rates")] {
                    let range = offset + block.offset..offset + block.offset + block.count;
                    let scale = reference
                        .states
                        .iter()
                        .flat_map(|y| range.clone().map(move |i| y[i].abs()))
                        .fold(0.0f64, f64::max);
                    let diff = reference
                        .states
                        .iter()
                        .zip(&sol.states)
                        .flat_map(|(a, b)| range.clone().map(move |i| (a[i] - b[i]).abs()))
                        .fold(0.0f64, f64::max);
                    let rel = diff / scale;
                    println!(
                        "{} {what}: scale {scale:.3e}, relative difference {rel:.2e}",
                        block.field
                    );
                    assert!(rel < tol, "{} {what}: {rel:e}", block.field);
                }
            }
        }
    }
    println!("accepted steps, 0 vs 3 axial modes: {steps:?}");
    assert!(steps[1] < 5 * steps[0], "{steps:?}");
}
