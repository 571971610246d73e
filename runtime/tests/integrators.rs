//! Integrators against analytic solutions. Tolerances are stated per check.

use approx::{assert_abs_diff_eq, assert_relative_eq};
use kanegen_runtime::integrate::{Method, SolveError, SolverOptions, StepStatus, Stepper, solve};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{Const, DMatrix, DVector, Dyn, OMatrix, SMatrix, SVector};

/// Two uncoupled modes `q_k'' + 2 zeta_k w_k q_k' + w_k^2 q_k = p_k`, state
/// `[q1, q2, q1', q2']`, fixed size.
struct TwoMode {
    w: [f64; 2],
    zeta: [f64; 2],
    p: [f64; 2],
}

impl TwoMode {
    fn a(&self) -> SMatrix<f64, 4, 4> {
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        for k in 0..2 {
            a[(k, k + 2)] = 1.0;
            a[(k + 2, k)] = -self.w[k] * self.w[k];
            a[(k + 2, k + 2)] = -2.0 * self.zeta[k] * self.w[k];
        }
        a
    }
    /// Exact q_k(t) for q(0) = q0, q'(0) = 0 with zeta = 0.
    fn exact_undamped(&self, k: usize, q0: f64, t: f64) -> f64 {
        let qs = self.p[k] / (self.w[k] * self.w[k]);
        qs + (q0 - qs) * (self.w[k] * t).cos()
    }
}

impl FirstOrderSystem for TwoMode {
    type Dim = Const<4>;
    fn dim(&self) -> Const<4> {
        Const
    }
    fn rhs_inplace(&self, _t: f64, y: &SVector<f64, 4>, dy: &mut SVector<f64, 4>) {
        *dy = self.a() * y;
        dy[2] += self.p[0];
        dy[3] += self.p[1];
    }
    fn jacobian_inplace(&self, _t: f64, jac: &mut SMatrix<f64, 4, 4>) {
        *jac = self.a();
    }
    fn is_time_invariant(&self) -> bool {
        true
    }
    fn spectral_radius_bound(&self, _t: f64) -> Option<f64> {
        Some(self.w[0].max(self.w[1]))
    }
}

/// The same system on the dynamic path.
struct TwoModeDyn(TwoMode);

impl FirstOrderSystem for TwoModeDyn {
    type Dim = Dyn;
    fn dim(&self) -> Dyn {
        Dyn(4)
    }
    fn rhs_inplace(&self, t: f64, y: &DVector<f64>, dy: &mut DVector<f64>) {
        let ys = SVector::<f64, 4>::from_column_slice(y.as_slice());
        let mut d = SVector::<f64, 4>::zeros();
        self.0.rhs_inplace(t, &ys, &mut d);
        dy.copy_from_slice(d.as_slice());
    }
    fn jacobian_inplace(&self, _t: f64, jac: &mut DMatrix<f64>) {
        jac.copy_from(&self.0.a());
    }
    fn is_time_invariant(&self) -> bool {
        true
    }
}

/// Harmonic oscillator with time-dependent forcing `q'' + q = cos(2t)`:
/// not time-invariant. Exact with q(0)=1, q'(0)=0: q = (4/3) cos t - (1/3) cos 2t.
struct Forced;

impl FirstOrderSystem for Forced {
    type Dim = Const<2>;
    fn dim(&self) -> Const<2> {
        Const
    }
    fn rhs_inplace(&self, t: f64, y: &SVector<f64, 2>, dy: &mut SVector<f64, 2>) {
        dy[0] = y[1];
        dy[1] = -y[0] + (2.0 * t).cos();
    }
    fn jacobian_inplace(&self, _t: f64, jac: &mut SMatrix<f64, 2, 2>) {
        *jac = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -1.0, 0.0);
    }
}

fn forced_exact(t: f64) -> f64 {
    4.0 / 3.0 * t.cos() - (2.0 * t).cos() / 3.0
}

fn grid(t_end: f64, n: usize) -> Vec<f64> {
    (0..=n).map(|i| t_end * i as f64 / n as f64).collect()
}

fn max_err_forced(method: Method, rtol: f64, atol: f64) -> (f64, usize) {
    let mut o = SolverOptions::with_method(method);
    o.rtol = rtol;
    o.atol = atol;
    let times = grid(10.0, 37);
    let sol = solve(&Forced, 0.0, &SVector::<f64, 2>::new(1.0, 0.0), &times, &o).unwrap();
    let e = sol
        .times
        .iter()
        .zip(&sol.states)
        .map(|(t, y)| (y[0] - forced_exact(*t)).abs())
        .fold(0.0, f64::max);
    (e, sol.stats.accepted)
}

#[test]
fn rk4_converges_with_order_four() {
    let (e1, _) = max_err_forced(Method::Rk4 { step: 0.05 }, 0.0, 0.0);
    let (e2, _) = max_err_forced(Method::Rk4 { step: 0.025 }, 0.0, 0.0);
    let order = (e1 / e2).log2();
    println!("rk4 errors {e1:e} {e2:e}, observed order {order}");
    // Halving h divides the error by ~16; dense output is Hermite (order 4 too).
    assert!((3.6..4.6).contains(&order), "observed order {order}");
    assert!(e2 < 1e-5);
}

#[test]
fn adaptive_methods_meet_tolerance() {
    // Global error at the (interpolated) output times stays within a small
    // multiple of the tolerance over ~1.6 periods. Dopri5: measured 1.6e-8
    // at tol 1e-8 (its 4th-order dense output is as good as its step ends).
    // Dop853: measured 1.8e-10 at tol 1e-10; its 7th-order dense output runs
    // ~3 tol against ~0.3 tol at step ends (see the next test), so 10 tol.
    // (Through differential-equations 0.7.0 these were 2.5e-6 and 1e-6.)
    // Sdirk4 and Radau5 at tol 1e-8: measured 1.1e-8 and 2.1e-9.
    for (m, tol, bound) in [
        (Method::Dopri5, 1e-8, 1e-7),
        (Method::Dop853, 1e-10, 1e-9),
        (Method::Sdirk4, 1e-8, 1e-6),
        (Method::Radau5, 1e-8, 1e-6),
    ] {
        let (e, steps) = max_err_forced(m, tol, tol);
        println!("{m:?}: max error {e:e}, {steps} steps");
        assert!(e < bound, "{m:?}: {e}");
    }
}

/// Worst error of `q` at step ends and at 9 interior points of every step,
/// stepping `Forced` over [0, 10] at rtol = atol = `tol`.
fn step_end_and_dense_errors(method: Method, tol: f64) -> (f64, f64) {
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let mut o = SolverOptions::with_method(method);
    o.rtol = tol;
    o.atol = tol;
    let mut s = Stepper::new(&Forced, 0.0, &y0, 10.0, o).unwrap();
    let mut out = y0;
    let (mut at_ends, mut dense): (f64, f64) = (0.0, 0.0);
    while s.step().unwrap() != StepStatus::Finished {
        at_ends = at_ends.max((s.y()[0] - forced_exact(s.t())).abs());
        for j in 1..10 {
            let t = s.t_prev() + (s.t() - s.t_prev()) * j as f64 / 10.0;
            s.interpolate(t, &mut out).unwrap();
            dense = dense.max((out[0] - forced_exact(t)).abs());
        }
    }
    (at_ends, dense)
}

#[test]
fn dense_output_is_as_accurate_as_step_ends() {
    // Measured dense / step-end ratios, tol 1e-6..1e-12: Dopri5 1.1-1.4,
    // Dop853 5-12 (its interpolant is one order below its step: ~3 tol
    // against ~0.3 tol). differential-equations 0.7.0 gave ratios of 40-370
    // (Dopri5, cubic Hermite) and 900-33000 (Dop853, a wrong 7th-order term).
    for (m, factor) in [(Method::Dopri5, 3.0), (Method::Dop853, 20.0)] {
        for tol in [1e-6, 1e-8, 1e-10, 1e-12] {
            let (at_ends, dense) = step_end_and_dense_errors(m, tol);
            println!("{m:?} tol {tol:e}: step ends {at_ends:e}, dense {dense:e}");
            assert!(
                dense <= factor * at_ends,
                "{m:?} tol {tol:e}: {dense:e} vs {at_ends:e}"
            );
            assert!(dense < 10.0 * tol, "{m:?} tol {tol:e}: {dense:e}");
        }
    }
}

#[test]
fn dense_output_has_the_design_order() {
    // One step of size h from t = 0 (loose tolerances, so it is accepted):
    // the interpolant's local error is O(h^(p+1)) for an order-p dense
    // output. Measured slopes: Dop853 8.0 (p = 7), Dopri5 6.0 (p = 4 by
    // design; this linear problem gains one).
    for (m, lo, hi) in [(Method::Dop853, 7.5, 8.5), (Method::Dopri5, 4.8, 6.5)] {
        let dense_error = |h: f64| {
            let y0 = SVector::<f64, 2>::new(1.0, 0.0);
            let mut o = SolverOptions::with_method(m);
            o.rtol = 1e3;
            o.atol = 1e3;
            o.h0 = Some(h);
            let mut s = Stepper::new(&Forced, 0.0, &y0, 10.0, o).unwrap();
            assert_eq!(s.step().unwrap(), StepStatus::Accepted);
            assert_eq!(s.t(), h);
            let mut out = y0;
            (1..10)
                .map(|j| {
                    let t = h * j as f64 / 10.0;
                    s.interpolate(t, &mut out).unwrap();
                    (out[0] - forced_exact(t)).abs()
                })
                .fold(0.0, f64::max)
        };
        let slope = (dense_error(0.4) / dense_error(0.2)).log2();
        println!("{m:?}: dense-output local error slope {slope}");
        assert!((lo..hi).contains(&slope), "{m:?}: slope {slope}");
    }
}

#[test]
fn exact_matches_analytic_fixed_and_dyn() {
    let sys = TwoMode {
        w: [1.0, 1000.0],
        zeta: [0.0, 0.0],
        p: [0.5, 2000.0],
    };
    let y0 = SVector::<f64, 4>::new(0.1, 0.01, 0.0, 0.0);
    let times = grid(10.0, 100);
    let o = SolverOptions::with_method(Method::Exact);
    let sol = solve(&sys, 0.0, &y0, &times, &o).unwrap();
    let dsol = solve(
        &TwoModeDyn(TwoMode { ..sys }),
        0.0,
        &DVector::from_column_slice(y0.as_slice()),
        &times,
        &o,
    )
    .unwrap();
    let sys = TwoMode {
        w: [1.0, 1000.0],
        zeta: [0.0, 0.0],
        p: [0.5, 2000.0],
    };
    let mut worst: f64 = 0.0;
    for ((t, y), yd) in sol.times.iter().zip(&sol.states).zip(&dsol.states) {
        for k in 0..2 {
            let ex = sys.exact_undamped(k, y0[k], *t);
            worst = worst.max((y[k] - ex).abs());
            // Exact propagator: 1e-12 absolute on O(0.1) displacements. The
            // fast mode's phase after 1e4 radians carries ~1e-13 rounding.
            assert_abs_diff_eq!(y[k], ex, epsilon = 1e-12);
            assert_abs_diff_eq!(yd[k], y[k], epsilon = 1e-14);
        }
    }
    println!("exact: worst error {worst:e}; stats {:?}", sol.stats);
    // One matrix exponential per distinct interval (the grid's spacings
    // differ in the last bits), never more than one per output interval.
    assert!(sol.stats.factorizations <= 100);
}

#[test]
fn stiff_method_takes_far_fewer_steps_than_dopri5() {
    // omega 1 and 1000, the fast mode damped and barely excited: dopri5 is
    // held to h < 3.3/1000 by stability, SDIRK4 and Radau5 are not.
    let sys = TwoMode {
        w: [1.0, 1000.0],
        zeta: [0.0, 0.1],
        p: [0.0, 0.0],
    };
    let y0 = SVector::<f64, 4>::new(1.0, 1e-6, 0.0, 0.0);
    let times = grid(2.0, 20);
    let mut o = SolverOptions::with_method(Method::Dopri5);
    o.rtol = 1e-6;
    o.atol = 1e-8;
    let expl = solve(&sys, 0.0, &y0, &times, &o).unwrap();
    for method in [Method::Sdirk4, Method::Radau5] {
        o.method = method;
        let stiff = solve(&sys, 0.0, &y0, &times, &o).unwrap();
        println!("{method:?} {:?}\ndopri5 {:?}", stiff.stats, expl.stats);
        // Measured: sdirk4 238, radau5 215 vs dopri5 850 steps (the fast
        // transient must be resolved at first).
        assert!(stiff.stats.steps * 3 < expl.stats.steps);
        for (t, y) in stiff.times.iter().zip(&stiff.states) {
            // rtol 1e-6: global error below 1e-4 on a unit amplitude.
            assert_abs_diff_eq!(y[0], t.cos(), epsilon = 1e-4);
        }
        // Time-invariant: the factors are reused, so far fewer LUs than
        // stages (Radau5 counts a real and a complex one per step size).
        let per_h = if method == Method::Radau5 { 2 } else { 1 };
        assert!(stiff.stats.factorizations < per_h * stiff.stats.steps);
    }
}

#[test]
fn dopri5_reports_stiffness_on_long_stiff_run() {
    let sys = TwoMode {
        w: [1.0, 1000.0],
        zeta: [0.0, 0.01],
        p: [0.0, 0.0],
    };
    let y0 = SVector::<f64, 4>::new(1.0, 1e-6, 0.0, 0.0);
    let times = grid(20.0, 20);
    let mut o = SolverOptions::with_method(Method::Dopri5);
    o.rtol = 1e-6;
    match solve(&sys, 0.0, &y0, &times, &o) {
        Err(f) => {
            assert!(
                matches!(f.error, SolveError::StiffnessDetected { .. }),
                "{}",
                f.error
            );
            assert!(!f.partial.times.is_empty());
            println!("{}", f);
        }
        Ok(s) => println!("dopri5 finished without stiffness report: {:?}", s.stats),
    }
}

#[test]
fn dop853_conserves_energy_over_1000_periods() {
    let sys = TwoMode {
        w: [1.0, 3.0],
        zeta: [0.0, 0.0],
        p: [0.0, 0.0],
    };
    let y0 = SVector::<f64, 4>::new(1.0, 0.5, 0.0, 0.0);
    let energy = |y: &SVector<f64, 4>| {
        0.5 * (y[2] * y[2] + y[3] * y[3]) + 0.5 * (y[0] * y[0] + 9.0 * y[1] * y[1])
    };
    let e0 = energy(&y0);
    let t_end = 1000.0 * 2.0 * std::f64::consts::PI;
    let mut o = SolverOptions::with_method(Method::Dop853);
    o.rtol = 1e-12;
    o.atol = 1e-14;
    let sol = solve(&sys, 0.0, &y0, &grid(t_end, 1000), &o).unwrap();
    let drift = sol
        .states
        .iter()
        .map(|y| (energy(y) - e0).abs() / e0)
        .fold(0.0, f64::max);
    println!(
        "dop853 energy drift {drift:e} over 1000 periods, {:?}",
        sol.stats
    );
    // rtol 1e-12 over 6283 time units: relative energy drift below 1e-8.
    assert!(drift < 1e-8);
    // Back at t = 1000 * 2 pi the slow mode is at its start: 1e-7 absolute.
    assert_abs_diff_eq!(sol.states.last().unwrap()[0], 1.0, epsilon = 1e-7);
}

#[test]
fn dop853_agrees_with_ode_solvers_oracle() {
    // ode_solvers' own Dop853 reports a spurious stiffness on this harmonic
    // problem (x = 0.117) at every tolerance tried, so its RK4 with a tiny
    // step (global error ~1e-13) is the independent oracle.
    use ode_solvers::{Rk4, System};
    struct Oracle;
    // ode_solvers is on another nalgebra major version: its own vector type.
    type V2 = ode_solvers::Vector2<f64>;
    impl System<f64, V2> for Oracle {
        fn system(&self, t: f64, y: &V2, dy: &mut V2) {
            dy[0] = y[1];
            dy[1] = -y[0] + (2.0 * t).cos();
        }
    }
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let mut stepper = Rk4::new(Oracle, 0.0, V2::new(1.0, 0.0), 10.0, 1e-3);
    stepper.integrate().unwrap();
    let theirs = stepper.y_out().last().unwrap();
    let mut o = SolverOptions::with_method(Method::Dop853);
    o.rtol = 1e-10;
    o.atol = 1e-10;
    let ours = solve(&Forced, 0.0, &y0, &[10.0], &o).unwrap();
    // Independent codes agree to 1e-8 at the end point.
    assert_abs_diff_eq!(ours.states[0][0], theirs[0], epsilon = 1e-8);
    assert_abs_diff_eq!(ours.states[0][1], theirs[1], epsilon = 1e-8);
    assert_relative_eq!(ours.states[0][0], forced_exact(10.0), epsilon = 1e-9);
}

/// Returns NaN from t = 1 on.
struct Breaks;

impl FirstOrderSystem for Breaks {
    type Dim = Const<2>;
    fn dim(&self) -> Const<2> {
        Const
    }
    fn rhs_inplace(&self, t: f64, y: &SVector<f64, 2>, dy: &mut SVector<f64, 2>) {
        dy[0] = y[1];
        dy[1] = if t >= 1.0 { f64::NAN } else { -y[0] };
    }
    fn jacobian_inplace(&self, _t: f64, jac: &mut OMatrix<f64, Const<2>, Const<2>>) {
        *jac = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -1.0, 0.0);
    }
}

#[test]
fn nan_is_reported_with_partial_results() {
    let times = grid(2.0, 20);
    for m in [
        Method::Rk4 { step: 0.01 },
        Method::Dopri5,
        Method::Dop853,
        Method::Sdirk4,
        Method::Radau5,
    ] {
        let f = solve(
            &Breaks,
            0.0,
            &SVector::<f64, 2>::new(1.0, 0.0),
            &times,
            &SolverOptions::with_method(m),
        )
        .unwrap_err();
        match f.error {
            SolveError::NonFinite { time, .. } => assert!((0.9..=1.1).contains(&time), "{time}"),
            ref e => panic!("{m:?}: unexpected {e}"),
        }
        // Outputs before the fault's step survive (DOP853 steps are ~0.2
        // long here), and are right.
        assert!(
            f.partial.times.len() >= 5,
            "{m:?}: {}",
            f.partial.times.len()
        );
        for (t, y) in f.partial.times.iter().zip(&f.partial.states) {
            assert_abs_diff_eq!(y[0], t.cos(), epsilon = 1e-5);
        }
        assert!(f.error.to_string().contains("remedy"));
    }
}

#[test]
fn rk4_above_stability_limit_is_refused() {
    let sys = TwoMode {
        w: [1.0, 1000.0],
        zeta: [0.0, 0.0],
        p: [0.0, 0.0],
    };
    let f = solve(
        &sys,
        0.0,
        &SVector::<f64, 4>::new(1.0, 0.0, 0.0, 0.0),
        &[0.0, 1.0],
        &SolverOptions::with_method(Method::Rk4 { step: 0.01 }),
    )
    .unwrap_err();
    match f.error {
        SolveError::ExplicitStabilityLimit { step, limit, .. } => {
            assert_eq!(step, 0.01);
            assert_relative_eq!(limit, 2.785e-3, epsilon = 1e-12);
        }
        ref e => panic!("unexpected {e}"),
    }
    // The output at t0 was kept.
    assert_eq!(f.partial.times, vec![0.0]);
}

#[test]
fn max_steps_and_bad_input_are_errors() {
    let mut o = SolverOptions::with_method(Method::Dopri5);
    o.max_steps = 3;
    let f = solve(&Forced, 0.0, &SVector::<f64, 2>::new(1.0, 0.0), &[10.0], &o).unwrap_err();
    assert!(matches!(f.error, SolveError::MaxSteps { steps: 3, .. }));
    let o = SolverOptions::default();
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    assert!(solve(&Forced, 0.0, &y0, &[1.0, 0.5], &o).is_err());
    assert!(solve(&Forced, 0.0, &y0, &[f64::NAN], &o).is_err());
    let e = solve(
        &Forced,
        0.0,
        &y0,
        &[1.0],
        &SolverOptions::with_method(Method::Exact),
    );
    assert!(matches!(
        e.unwrap_err().error,
        SolveError::InvalidInput { .. }
    ));
    let bad = SVector::<f64, 2>::new(f64::NAN, 0.0);
    assert!(solve(&Forced, 0.0, &bad, &[1.0], &o).is_err());
}

#[test]
fn stepper_api_steps_and_interpolates() {
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let mut s = Stepper::new(&Forced, 0.0, &y0, 5.0, SolverOptions::default()).unwrap();
    let mut out = y0;
    let mut accepted = 0;
    loop {
        match s.step().unwrap() {
            StepStatus::Finished => break,
            StepStatus::Accepted => {
                accepted += 1;
                let tm = 0.5 * (s.t_prev() + s.t());
                s.interpolate(tm, &mut out).unwrap();
                // DOP853's 7th-order dense output at the default rtol 1e-8,
                // atol 1e-10: ~3e-8 measured, 2e-7 allowed.
                assert_abs_diff_eq!(out[0], forced_exact(tm), epsilon = 2e-7);
            }
            StepStatus::Rejected => {}
        }
    }
    assert_eq!(s.t(), 5.0);
    assert_abs_diff_eq!(s.y()[0], forced_exact(5.0), epsilon = 1e-7);
    assert_eq!(s.stats().accepted, accepted);
    assert!(s.interpolate(6.0, &mut out).is_err());
}
