//! Fast stress tests of numerical stability (issue 6). The long versions,
//! with printed figures, are `cargo run --release -p kanegen-runtime
//! --example stress`.
//!
//! - High mode counts (30-40): the orthonormality of the mode functions and
//!   the diagonality of their integrals to 1e-10 are tested in
//!   `tests/modes.rs`; here the assembled mass matrix and the frequencies.
//! - The Jacobi integral of a spinning beam in free vibration.
//! - Step counts versus axial mode count (stiffness).
//! - Near-critical scenes: the eigen-analysis predicts bounded or divergent,
//!   and the run agrees.
//! - Determinism: bit-identical repeated solves.

use std::collections::BTreeMap;

use kanegen_runtime::frequencies::SteadyMotion;
use kanegen_runtime::frequencies::{
    EigenOptions, Frozen, Linearized, Stability, SteadyModel, characteristic_frequency,
    steady_acceleration, steady_spin,
};
use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, StepStatus, Stepper, solve};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::modes::cantilever_root;
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::DVector;

fn constants() -> BTreeMap<String, f64> {
    [
        ("L", 10.0),
        ("rho", 1.2),
        ("EA", 2.8e7),
        ("EIzz", 1.4e4),
        ("EIyy", 1.4e4),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

fn scale() -> f64 {
    characteristic_frequency(&constants(), "EIzz").unwrap()
}

fn params(system: &DerivedSystem, counts: [usize; 3]) -> Parameters {
    let mut mode_counts = BTreeMap::new();
    for (f, c) in system.fields.iter().zip(counts) {
        mode_counts.insert(f.name.clone(), c);
    }
    Parameters {
        constants: constants(),
        mode_counts,
        time_invariant: true,
        ..Parameters::default()
    }
}

/// The model frozen at `motion`, as an integrable system and as matrices.
fn frozen(
    name: &str,
    counts: [usize; 3],
    motion: &SteadyMotion,
) -> (GenericSystem<Frozen>, SteadyModel) {
    let d = kanegen::derive_model(name).unwrap().system;
    let p = params(&d, counts);
    let sys = GenericSystem::new(&d, &p, motion.bind(&d.signals).unwrap()).unwrap();
    let model = SteadyModel::from_system(&sys, p.constants.clone()).unwrap();
    (sys, model)
}

/// The state with the first mode of field `field` set for tip deflection
/// `tip` (bending modes have tip value 2), at rest.
fn initial(sys: &GenericSystem<Frozen>, tips: &[(&str, f64)]) -> DVector<f64> {
    let mut y = DVector::zeros(2 * sys.coordinate_count());
    for (field, tip) in tips {
        let b = sys
            .coordinate_layout()
            .iter()
            .find(|b| b.field == *field)
            .unwrap();
        y[b.offset] = tip / 2.0;
    }
    y
}

/// Relative drift of the Jacobi integral, sampled at every accepted step.
fn jacobi_drift(
    sys: &GenericSystem<Frozen>,
    lin: &Linearized,
    y0: &DVector<f64>,
    t_end: f64,
    opts: SolverOptions,
) -> (f64, usize) {
    let e0 = lin.jacobi_integral(y0);
    let mut st = Stepper::new(sys, 0.0, y0, t_end, opts).unwrap();
    let mut worst: f64 = 0.0;
    loop {
        match st.step().unwrap() {
            StepStatus::Finished => break,
            StepStatus::Accepted => {
                worst = worst.max((lin.jacobi_integral(st.y()) - e0).abs() / e0.abs());
            }
            StepStatus::Rejected => {}
        }
    }
    (worst, st.stats().steps)
}

/// HDV with 30 and 40 bending modes: the assembled mass matrix is `rho L I`
/// to 1e-10, the non-rotating frequencies are exactly `(beta_k L)^2` for all
/// 40 modes (so the stiffness integrals are diagonal to that accuracy), and
/// the rotating ones still decrease (Ritz upper bounds) from 30 to 40 modes
/// and agree to 1e-5 relative (algebraic convergence; the table is in the
/// example).
#[test]
fn high_mode_counts() {
    let d = kanegen::derive_model("hdv").unwrap().system;
    let m40 = SteadyModel::new(&d, &params(&d, [0, 0, 40])).unwrap();
    let m30 = SteadyModel::new(&d, &params(&d, [0, 0, 30])).unwrap();
    let lin = m40.linearize(&SteadyMotion::default()).unwrap();
    let rho_l = 12.0;
    let defect = (&lin.mass / rho_l - nalgebra::DMatrix::identity(40, 40)).amax();
    assert!(defect < 1e-10, "mass defect {defect:e}");
    let a = m40
        .analyze(&SteadyMotion::default(), &EigenOptions::default())
        .unwrap();
    let mut worst: f64 = 0.0;
    for (k, mode) in a.modes.iter().enumerate() {
        let exact = cantilever_root(k).powi(2);
        worst = worst.max((mode.frequency / scale() - exact).abs() / exact);
    }
    assert!(worst < 1e-10, "non-rotating frequencies: {worst:e}");
    let spin = steady_spin("w3", 12.0 * scale());
    let f30 = m30
        .analyze(&spin, &EigenOptions::default())
        .unwrap()
        .frequencies();
    let f40 = m40
        .analyze(&spin, &EigenOptions::default())
        .unwrap()
        .frequencies();
    for k in 0..3 {
        assert!(f40[k] <= f30[k] * (1.0 + 1e-14));
        assert!(
            (f30[k] - f40[k]) / f40[k] < 1e-5,
            "mode {k}: {} {}",
            f30[k],
            f40[k]
        );
    }
}

/// A spinning HDV beam (w3 = 3 rad/s, 3+3 bending modes) in free vibration
/// for 50 periods of its first mode: the Jacobi integral stays within
/// 1e-10 (Exact) and 1e-8 (DOP853 at rtol 1e-12); RK4 with 50 steps per
/// period drifts measurably (its numerical damping of the higher modes).
/// 10^4 periods: the example.
#[test]
fn jacobi_integral_is_conserved() {
    let motion = steady_spin("w3", 3.0);
    let (sys, model) = frozen("hdv", [0, 3, 3], &motion);
    let lin = model.linearize(&motion).unwrap();
    let (dm, dk, dg) = lin.structure_defects();
    assert!(
        dm < 1e-14 && dk < 1e-14 && dg < 1e-14,
        "{dm:e} {dk:e} {dg:e}"
    );
    let a = model.analyze(&motion, &EigenOptions::default()).unwrap();
    let period = 2.0 * std::f64::consts::PI / a.modes[0].frequency;
    let t_end = 50.0 * period;
    let y0 = initial(&sys, &[("u2", 0.1), ("u3", 0.05)]);
    let mut exact = SolverOptions::with_method(Method::Exact);
    exact.h0 = Some(period / 20.0);
    let (d_exact, _) = jacobi_drift(&sys, &lin, &y0, t_end, exact);
    let mut dop = SolverOptions::with_method(Method::Dop853);
    dop.rtol = 1e-12;
    dop.atol = 1e-14;
    let (d_dop, _) = jacobi_drift(&sys, &lin, &y0, t_end, dop);
    // 50 steps per period of the first mode: inside RK4's stability limit
    // (2.785 over the spectral-radius bound) for the third bending mode.
    let limit = 2.785 / sys.spectral_radius_bound(0.0).unwrap();
    let step = period / 50.0;
    assert!(step < limit, "{step} {limit}");
    let rk4 = SolverOptions::with_method(Method::Rk4 { step });
    let (d_rk4, _) = jacobi_drift(&sys, &lin, &y0, t_end, rk4);
    println!(
        "Jacobi drift over 50 periods: exact {d_exact:.1e}, dop853 {d_dop:.1e}, rk4 {d_rk4:.1e}"
    );
    assert!(d_exact < 1e-10);
    assert!(d_dop < 1e-8);
    assert!(d_rk4 < 1e-2 && d_rk4 > 100.0 * d_dop);
}

/// With axial modes kept, explicit step counts grow with the fastest axial
/// frequency (`(2k-1) pi/2 sqrt(EA/rho)/L`); SDIRK4's stay nearly constant.
/// The axial coordinates start at their static (centrifugal) equilibrium:
/// an axial oscillation that is actually excited must be resolved by any
/// accurate method, stiff or not; stiffness is about the ones that are not.
#[test]
fn stiff_method_step_count_is_independent_of_axial_modes() {
    let motion = steady_spin("w3", 2.0);
    let run = |axial: usize, method: Method| -> Result<usize, String> {
        let (sys, model) = frozen("hdv", [axial, 2, 0], &motion);
        let y0 = at_equilibrium(&sys, &model, &motion, &[("u2", 0.1)]);
        let mut o = SolverOptions::with_method(method);
        o.rtol = 1e-6;
        o.atol = 1e-8;
        solve(&sys, 0.0, &y0, &[2.0], &o)
            .map(|s| s.stats.steps)
            .map_err(|e| e.error.to_string())
    };
    let s1 = run(1, Method::Sdirk4).unwrap();
    let s4 = run(4, Method::Sdirk4).unwrap();
    let d1 = run(1, Method::Dopri5).unwrap();
    let d2 = run(2, Method::Dopri5).unwrap();
    let d4 = run(4, Method::Dopri5);
    println!("steps, axial 1 -> 4: sdirk4 {s1} -> {s4}; dopri5 {d1} -> {d2} (2 modes) -> {d4:?}");
    assert!((s4 as f64) < 1.5 * s1 as f64);
    // Dopri5's stability limit scales with 1 / (2k-1) pi/2 sqrt(EA/rho)/L.
    assert!((d2 as f64) > 2.0 * d1 as f64);
    match d4 {
        Ok(d4) => assert!((d4 as f64) > 4.0 * d1 as f64),
        Err(e) => assert!(e.contains("stiff"), "{e}"),
    }
}

/// Like [`initial`], with the remaining coordinates at the static
/// equilibrium `K_eff q = F` of the steady motion (axial stretch under
/// centrifugal load).
fn at_equilibrium(
    sys: &GenericSystem<Frozen>,
    model: &SteadyModel,
    motion: &SteadyMotion,
    tips: &[(&str, f64)],
) -> DVector<f64> {
    let mut y = initial(sys, tips);
    let q = model.linearize(motion).unwrap().equilibrium().unwrap();
    for k in 0..q.len() {
        y[k] += q[k];
    }
    y
}

/// Run `sys` from `y0` and return the first-mode coordinate's history.
fn history(
    sys: &GenericSystem<Frozen>,
    y0: &DVector<f64>,
    t_end: f64,
    n: usize,
) -> (Vec<f64>, Vec<f64>) {
    let times: Vec<f64> = (0..=n).map(|k| t_end * k as f64 / n as f64).collect();
    let sol = solve(
        sys,
        0.0,
        y0,
        &times,
        &SolverOptions::with_method(Method::Exact),
    )
    .unwrap();
    (times, sol.states.iter().map(|y| y[0]).collect())
}

/// The prediction and the run, for one near-critical scene.
fn check_prediction(
    name: &str,
    counts: [usize; 3],
    motion: &SteadyMotion,
    field: &str,
) -> Stability {
    let (sys, model) = frozen(name, counts, motion);
    let a = model.analyze(motion, &EigenOptions::default()).unwrap();
    let y0 = initial(&sys, &[(field, 0.1)]);
    if a.stability.is_bounded() {
        // Bounded: the amplitude stays of the order of the initial one.
        let t_end = 40.0 * 2.0 * std::f64::consts::PI / a.modes[0].frequency;
        let (_, q) = history(&sys, &y0, t_end, 400);
        let peak = q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(
            peak < 0.06,
            "{name} {motion:?}: predicted bounded, peak q = {peak}"
        );
    } else {
        // Divergent: the run grows at the predicted rate.
        let sigma = a.growth_rate;
        let t_end = 12.0 / sigma;
        let (t, q) = history(&sys, &y0, t_end, 100);
        let k = t.len() - 1;
        let k0 = k / 2;
        let measured = (q[k].abs() / q[k0].abs()).ln() / (t[k] - t[k0]);
        assert!(
            q[k].abs() > 1e3 * 0.05,
            "{name}: predicted divergent, final q = {}",
            q[k]
        );
        assert!(
            (measured - sigma).abs() < 1e-3 * sigma,
            "{name}: growth {measured} vs predicted {sigma}"
        );
    }
    let _ = sys.dim();
    a.stability
}

#[test]
fn near_critical_predictions_hold() {
    let (_, cl) = frozen("cl", [0, 3, 0], &SteadyMotion::default());
    let crit = cl
        .critical_spin_speed("w3", 12.0 * scale())
        .unwrap()
        .unwrap();
    assert!((crit / scale() - cantilever_root(0).powi(2)).abs() < 1e-9);
    assert_eq!(
        check_prediction("cl", [0, 3, 0], &steady_spin("w3", 0.98 * crit), "u2"),
        Stability::Stable
    );
    assert_eq!(
        check_prediction("cl", [0, 3, 0], &steady_spin("w3", 1.02 * crit), "u2"),
        Stability::Divergence
    );

    let (_, hdv) = frozen("hdv", [0, 4, 0], &SteadyMotion::default());
    let a_cr = hdv.buckling_acceleration("v1", 1000.0).unwrap().unwrap();
    assert_eq!(
        check_prediction(
            "hdv",
            [0, 4, 0],
            &steady_acceleration("v1", 0.98 * a_cr),
            "u2"
        ),
        Stability::Stable
    );
    assert_eq!(
        check_prediction(
            "hdv",
            [0, 4, 0],
            &steady_acceleration("v1", 1.02 * a_cr),
            "u2"
        ),
        Stability::Divergence
    );
}

/// The same scene solved twice, and with a freshly assembled system, gives
/// bit-identical states with every method.
#[test]
fn repeated_solves_are_bit_identical() {
    let motion = steady_spin("w3", 3.0);
    let times: Vec<f64> = (0..=20).map(|k| 0.1 * k as f64).collect();
    for method in [
        Method::Rk4 { step: 0.002 },
        Method::Dopri5,
        Method::Dop853,
        Method::Sdirk4,
        Method::Exact,
    ] {
        let bits = || {
            let (sys, model) = frozen("hdv", [1, 2, 2], &motion);
            let y0 = at_equilibrium(&sys, &model, &motion, &[("u2", 0.1), ("u3", 0.05)]);
            let o = SolverOptions::with_method(method);
            let a = solve(&sys, 0.0, &y0, &times, &o).unwrap();
            let b = solve(&sys, 0.0, &y0, &times, &o).unwrap();
            let flat =
                |s: &kanegen_runtime::integrate::Solution<GenericSystem<Frozen>>| -> Vec<u64> {
                    s.states
                        .iter()
                        .flat_map(|y| y.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
                        .collect()
                };
            assert_eq!(flat(&a), flat(&b), "{method:?}: two solves differ");
            flat(&a)
        };
        assert_eq!(bits(), bits(), "{method:?}: two assemblies differ");
    }
}
