//! Long stress runs of numerical stability (issue 6), with printed tables:
//!
//! ```text
//! cargo run --release -p kanegen-runtime --example stress [-- --quick]
//! ```
//!
//! 1. Convergence of the rotating-beam frequencies with mode count (1-40).
//! 2. High mode counts: mass-matrix orthonormality and exact non-rotating
//!    frequencies at 30-40 modes.
//! 3. The Jacobi integral of a spinning HDV beam in free vibration over
//!    10^4 periods of its first mode, for every integrator.
//! 4. Step counts versus axial mode count (1-5), for every integrator.
//! 5. Near-critical scenes: predicted (eigen-analysis) against observed
//!    (time integration) behaviour.
//! 6. Determinism: repeated solves compared bit for bit.
//!
//! `--quick` shortens the long run to 10^3 periods.

use std::collections::BTreeMap;
use std::time::Instant;

use kanegen_runtime::frequencies::SteadyMotion;
use kanegen_runtime::frequencies::{
    EigenOptions, Frozen, Linearized, SteadyModel, characteristic_frequency, steady_acceleration,
    steady_spin,
};
use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolveError, SolverOptions, StepStatus, Stepper, solve};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::modes::cantilever_root;
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{DMatrix, DVector};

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
    characteristic_frequency(&constants(), "EIzz").expect("constants")
}

fn derived(name: &str) -> DerivedSystem {
    kanegen::derive_model(name).expect("shipped model").system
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

fn frozen(
    system: &DerivedSystem,
    counts: [usize; 3],
    motion: &SteadyMotion,
) -> (GenericSystem<Frozen>, SteadyModel) {
    let p = params(system, counts);
    let sys = GenericSystem::new(system, &p, motion.bind(&system.signals).expect("signals"))
        .expect("assembly");
    let model = SteadyModel::from_system(&sys, p.constants.clone()).expect("model");
    (sys, model)
}

/// First mode of each listed field set for the given tip deflection (bending
/// modes have tip value 2), the other coordinates at the static equilibrium.
fn initial(sys: &GenericSystem<Frozen>, lin: &Linearized, tips: &[(&str, f64)]) -> DVector<f64> {
    let n = sys.coordinate_count();
    let mut y = DVector::zeros(2 * n);
    if let Some(q) = lin.equilibrium() {
        y.rows_mut(0, n).copy_from(&q);
    }
    for (field, tip) in tips {
        if let Some(b) = sys.coordinate_layout().iter().find(|b| b.field == *field) {
            y[b.offset] += tip / 2.0;
        }
    }
    y
}

fn method_name(m: Method) -> String {
    match m {
        Method::Rk4 { step } => format!("rk4 (h = {step:.3e})"),
        Method::Dopri5 => "dopri5".into(),
        Method::Dop853 => "dop853".into(),
        Method::Sdirk4 => "sdirk4".into(),
        Method::Exact => "exact".into(),
        _ => format!("{m:?}"),
    }
}

fn convergence() {
    println!("\n## 1. HDV flapwise dimensionless frequencies vs bending mode count (no hub)\n");
    println!("Published first-mode values: 3.5160 (gamma 0), 7.3604 (6), 13.1702 (12).\n");
    println!("| modes | g=0 mode 1 | g=6 mode 1 | g=12 mode 1 | g=12 mode 2 | g=12 mode 3 |");
    println!("|---:|---:|---:|---:|---:|---:|");
    let hdv = derived("hdv");
    for n in [1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 25, 30, 35, 40] {
        let m = SteadyModel::new(&hdv, &params(&hdv, [0, 0, n])).expect("model");
        let mut opts = EigenOptions::default();
        opts.shapes = false;
        let f = |g: f64| {
            m.analyze(&steady_spin("w3", g * scale()), &opts)
                .expect("analysis")
                .dimensionless(scale())
        };
        let (a, b, c) = (f(0.0), f(6.0), f(12.0));
        let at = |v: &[f64], k: usize| v.get(k).map_or("-".to_string(), |x| format!("{x:.7}"));
        println!(
            "| {n} | {} | {} | {} | {} | {} |",
            at(&a, 0),
            at(&b, 0),
            at(&c, 0),
            at(&c, 1),
            at(&c, 2)
        );
    }
    let cl = derived("cl");
    let m = SteadyModel::new(&cl, &params(&cl, [0, 10, 10])).expect("model");
    let a = m
        .analyze(&steady_spin("w3", 12.0 * scale()), &EigenOptions::default())
        .expect("analysis");
    println!(
        "\nCL (10+10 bending modes) at gamma = 12: flapwise first {:.7} (does not rise), stability {}",
        a.frequencies_of("u3")[0] / scale(),
        a.stability.label()
    );
}

fn high_modes() {
    println!("\n## 2. High mode counts (HDV, u3 only)\n");
    println!(
        "| modes | max abs(M/(rho L) - I) | max rel. error of omega_k vs (beta_k L)^2 at rest | assembly (s) |"
    );
    println!("|---:|---:|---:|---:|");
    let hdv = derived("hdv");
    for n in [30, 35, 40] {
        let t0 = Instant::now();
        let m = SteadyModel::new(&hdv, &params(&hdv, [0, 0, n])).expect("model");
        let wall = t0.elapsed().as_secs_f64();
        let lin = m.linearize(&SteadyMotion::default()).unwrap();
        let defect = (&lin.mass / 12.0 - DMatrix::identity(n, n)).amax();
        let a = m
            .analyze(&SteadyMotion::default(), &EigenOptions::default())
            .expect("analysis");
        let worst = a
            .modes
            .iter()
            .enumerate()
            .map(|(k, mode)| {
                let exact = cantilever_root(k).powi(2);
                (mode.frequency / scale() - exact).abs() / exact
            })
            .fold(0.0, f64::max);
        println!("| {n} | {defect:.1e} | {worst:.1e} | {wall:.2} |");
    }
}

struct Drift {
    drift: f64,
    steps: usize,
    wall: f64,
    error: Option<String>,
}

fn jacobi_run(
    sys: &GenericSystem<Frozen>,
    lin: &Linearized,
    y0: &DVector<f64>,
    t_end: f64,
    opts: SolverOptions,
) -> Drift {
    let t0 = Instant::now();
    let e0 = lin.jacobi_integral(y0);
    let mut st = match Stepper::new(sys, 0.0, y0, t_end, opts) {
        Ok(s) => s,
        Err(e) => {
            return Drift {
                drift: f64::NAN,
                steps: 0,
                wall: 0.0,
                error: Some(e.to_string()),
            };
        }
    };
    let mut worst: f64 = 0.0;
    let mut error = None;
    loop {
        match st.step() {
            Ok(StepStatus::Finished) => break,
            Ok(StepStatus::Accepted) => {
                worst = worst.max((lin.jacobi_integral(st.y()) - e0).abs() / e0.abs());
            }
            Ok(StepStatus::Rejected) => {}
            Err(e) => {
                error = Some(format!("stopped at t = {:.1}: {e}", st.t()));
                break;
            }
        }
    }
    Drift {
        drift: worst,
        steps: st.stats().steps,
        wall: t0.elapsed().as_secs_f64(),
        error,
    }
}

fn jacobi(periods: f64) {
    println!("\n## 3. Jacobi integral over {periods:.0} periods of the first mode\n");
    let motion = steady_spin("w3", 3.0);
    let hdv = derived("hdv");
    let (sys, model) = frozen(&hdv, [0, 3, 3], &motion);
    let lin = model.linearize(&motion).unwrap();
    let (dm, dk, dg) = lin.structure_defects();
    let a = model
        .analyze(&motion, &EigenOptions::default())
        .expect("analysis");
    let w1 = a.modes[0].frequency;
    let period = 2.0 * std::f64::consts::PI / w1;
    let t_end = periods * period;
    let y0 = initial(&sys, &lin, &[("u2", 0.1), ("u3", 0.05)]);
    println!(
        "HDV, w3 = 3 rad/s (gamma = {:.3}), 3 + 3 bending modes, tip_u2(0) = 0.1 m, tip_u3(0) = 0.05 m; \
         first frequency {w1:.4} rad/s (period {period:.4} s), run to t = {t_end:.0} s. \
         E = 1/2 qd'M qd + 1/2 q'K q - F'q; structure defects |M-M'| {dm:.0e}, |K-K'| {dk:.0e}, |G+G'| {dg:.0e} (relative). \
         Drift = max over accepted steps of abs(E - E0)/abs(E0).\n",
        3.0 / scale()
    );
    let limit = 2.785
        / sys
            .spectral_radius_bound(0.0)
            .expect("a bound for the generic system");
    println!("| method | settings | relative drift | steps | wall (s) | note |");
    println!("|---|---|---:|---:|---:|---|");
    let mut runs: Vec<(SolverOptions, String)> = Vec::new();
    let mut exact = SolverOptions::with_method(Method::Exact);
    exact.h0 = Some(period / 20.0);
    runs.push((exact, "h = T/20".into()));
    for (rtol, atol) in [(1e-12, 1e-14), (1e-10, 1e-12)] {
        let mut o = SolverOptions::with_method(Method::Dop853);
        o.rtol = rtol;
        o.atol = atol;
        o.max_steps = 100_000_000;
        runs.push((o, format!("rtol {rtol:.0e}, atol {atol:.0e}")));
    }
    for (rtol, atol) in [(1e-10, 1e-12), (1e-8, 1e-10)] {
        let mut o = SolverOptions::with_method(Method::Dopri5);
        o.rtol = rtol;
        o.atol = atol;
        o.max_steps = 100_000_000;
        runs.push((o, format!("rtol {rtol:.0e}, atol {atol:.0e}")));
    }
    for (rtol, atol) in [(1e-8, 1e-10), (1e-6, 1e-8)] {
        let mut o = SolverOptions::with_method(Method::Sdirk4);
        o.rtol = rtol;
        o.atol = atol;
        o.max_steps = 100_000_000;
        runs.push((o, format!("rtol {rtol:.0e}, atol {atol:.0e}")));
    }
    for per in [50.0, 100.0, 400.0] {
        let step = period / per;
        let mut o = SolverOptions::with_method(Method::Rk4 { step });
        o.max_steps = 50_000_000;
        let note = if step < limit { "" } else { "above limit" };
        runs.push((o, format!("h = T/{per:.0} {note}")));
    }
    for (o, settings) in runs {
        let d = jacobi_run(&sys, &lin, &y0, t_end, o);
        println!(
            "| {} | {settings} | {:.2e} | {} | {:.2} | {} |",
            method_name(o.method),
            d.drift,
            d.steps,
            d.wall,
            d.error.unwrap_or_default()
        );
    }
}

fn stiffness() {
    println!(
        "\n## 4. Step counts vs axial mode count (HDV, w3 = 2 rad/s, 2 chordwise modes, 10 s)\n"
    );
    println!(
        "Axial coordinates start at their centrifugal equilibrium, tip_u2(0) = 0.1 m; rtol 1e-6, atol 1e-8. \
         RK4 runs at 0.95 x its stability limit 2.785 / (spectral-radius bound).\n"
    );
    println!(
        "| axial modes | fastest axial (rad/s) | rk4 steps | dopri5 | dop853 | sdirk4 | exact (h = 0.1 s) |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|");
    let motion = steady_spin("w3", 2.0);
    let hdv = derived("hdv");
    let t_end = 10.0;
    for axial in 0..=5 {
        let (sys, model) = frozen(&hdv, [axial, 2, 0], &motion);
        let lin = model.linearize(&motion).unwrap();
        let y0 = initial(&sys, &lin, &[("u2", 0.1)]);
        let fastest = model
            .analyze(&motion, &EigenOptions::default())
            .map(|a| a.modes.last().map_or(0.0, |m| m.frequency))
            .unwrap_or(f64::NAN);
        let limit = 2.785 / sys.spectral_radius_bound(0.0).expect("bound");
        let mut cells = Vec::new();
        for method in [
            Method::Rk4 { step: 0.95 * limit },
            Method::Dopri5,
            Method::Dop853,
            Method::Sdirk4,
            Method::Exact,
        ] {
            let mut o = SolverOptions::with_method(method);
            o.rtol = 1e-6;
            o.atol = 1e-8;
            o.max_steps = 10_000_000;
            let times: Vec<f64> = if method == Method::Exact {
                (0..=100).map(|k| 0.1 * k as f64).collect()
            } else {
                vec![t_end]
            };
            cells.push(match solve(&sys, 0.0, &y0, &times, &o) {
                Ok(s) => s.stats.steps.to_string(),
                Err(f) => match f.error {
                    SolveError::StiffnessDetected { time, steps } => {
                        format!("stiff at t = {time:.2} ({steps} steps)")
                    }
                    e => format!("failed: {e}"),
                },
            });
        }
        println!("| {axial} | {fastest:.1} | {} |", cells.join(" | "));
    }
}

/// A near-critical scene family: label, model, mode counts, critical value,
/// motion as a function of the parameter.
type Case<'a> = (
    &'a str,
    &'a DerivedSystem,
    [usize; 3],
    f64,
    Box<dyn Fn(f64) -> SteadyMotion>,
);

fn near_critical() {
    println!("\n## 5. Near-critical scenes: predicted vs observed\n");
    println!(
        "Prediction from the eigen-analysis (stability and growth rate sigma = max Re s); observation \
         from DOP853 (rtol 1e-10; SDIRK4 if DOP853 detects stiffness) over 30/sigma or 40 periods, starting from tip 0.1 m in the first mode: \
         measured growth = slope of ln abs(q1) over the second half (divergent), peak abs(tip) (bounded).\n"
    );
    let cl = derived("cl");
    let hdv = derived("hdv");
    let (_, clm) = frozen(&cl, [0, 3, 0], &SteadyMotion::default());
    let w_crit = clm
        .critical_spin_speed("w3", 12.0 * scale())
        .expect("analysis")
        .expect("CL has a critical speed");
    let (_, hdvm) = frozen(&hdv, [0, 4, 0], &SteadyMotion::default());
    let a_crit = hdvm
        .buckling_acceleration("v1", 1000.0)
        .expect("analysis")
        .expect("HDV buckles");
    println!(
        "CL critical spin speed w3 = {w_crit:.6} rad/s (gamma = {:.6}); HDV buckling dv1 = {a_crit:.6} m/s^2 \
         (rho a L^3/EI = {:.6}).\n",
        w_crit / scale(),
        1.2 * a_crit * 1000.0 / 1.4e4
    );
    println!("| scene | p / p_crit | predicted | sigma (1/s) | observed | agrees |");
    println!("|---|---:|---|---:|---|---|");
    let cases: Vec<Case<'_>> = vec![
        (
            "CL spin w3",
            &cl,
            [0, 3, 0],
            w_crit,
            Box::new(|w| steady_spin("w3", w)),
        ),
        (
            "CL spin w3, 2+3+3 modes",
            &cl,
            [2, 3, 3],
            w_crit,
            Box::new(|w| steady_spin("w3", w)),
        ),
        (
            "HDV spin w3 (no critical)",
            &hdv,
            [2, 3, 3],
            w_crit,
            Box::new(|w| steady_spin("w3", w)),
        ),
        (
            "HDV axial accel dv1",
            &hdv,
            [0, 4, 0],
            a_crit,
            Box::new(|a| steady_acceleration("v1", a)),
        ),
        (
            "CL axial accel dv1",
            &cl,
            [0, 4, 0],
            a_crit,
            Box::new(|a| steady_acceleration("v1", a)),
        ),
    ];
    for (label, system, counts, crit, family) in &cases {
        for ratio in [0.98, 0.995, 1.005, 1.02] {
            let motion = family(ratio * crit);
            let (sys, model) = frozen(system, *counts, &motion);
            let a = model
                .analyze(&motion, &EigenOptions::default())
                .expect("analysis");
            let lin = model.linearize(&motion).unwrap();
            let y0 = initial(&sys, &lin, &[("u2", 0.1)]);
            let sigma = a.growth_rate.max(0.0);
            let bounded = a.stability.is_bounded();
            let slow = a
                .modes
                .iter()
                .map(|m| m.frequency)
                .find(|f| *f > 0.0)
                .unwrap_or(1.0);
            let t_end = if bounded {
                40.0 * 2.0 * std::f64::consts::PI / slow
            } else {
                30.0 / sigma
            };
            let times: Vec<f64> = (0..=400).map(|k| t_end * k as f64 / 400.0).collect();
            let q0 = sys
                .coordinate_layout()
                .iter()
                .find(|b| b.field == "u2")
                .map_or(0, |b| b.offset);
            // DOP853 first; if it detects stiffness (the step bound by the
            // fastest mode's stability over a long run), SDIRK4.
            let run = |method: Method| {
                let mut o = SolverOptions::with_method(method);
                o.rtol = 1e-10;
                o.atol = 1e-12;
                o.max_steps = 20_000_000;
                solve(&sys, 0.0, &y0, &times, &o).map_err(Box::new)
            };
            let (result, used) = match run(Method::Dop853) {
                Err(f) if matches!(f.error, SolveError::StiffnessDetected { .. }) => {
                    (run(Method::Sdirk4), "sdirk4")
                }
                r => (r, "dop853"),
            };
            let (observed, agrees) = match result {
                Ok(sol) => {
                    let q: Vec<f64> = sol.states.iter().map(|y| y[q0]).collect();
                    let peak = q.iter().fold(0.0f64, |m, v| m.max(v.abs())) * 2.0;
                    let (k0, k1) = (200, 400);
                    let growth = (q[k1].abs() / q[k0].abs()).ln() / (times[k1] - times[k0]);
                    if bounded {
                        (format!("{used}: bounded, peak tip {peak:.3} m"), peak < 1.0)
                    } else {
                        (
                            format!("{used}: grows, rate {growth:.5} (tip {peak:.1e} m)"),
                            (growth - sigma).abs() < 1e-2 * sigma,
                        )
                    }
                }
                Err(f) => (format!("{used} failed: {}", f.error), false),
            };
            println!(
                "| {label} | {ratio} | {} | {sigma:.5} | {observed} | {} |",
                a.stability.label(),
                if agrees { "yes" } else { "NO" }
            );
        }
    }
}

fn determinism() {
    println!(
        "\n## 6. Determinism (HDV 1+2+2 modes, w3 = 3 rad/s, 0..2 s, 21 outputs, default tolerances)\n"
    );
    println!(
        "| method | two solves bit-identical | two assemblies bit-identical | checksum (FNV-1a of the state bits) |"
    );
    println!("|---|---|---|---|");
    let motion = steady_spin("w3", 3.0);
    let hdv = derived("hdv");
    let times: Vec<f64> = (0..=20).map(|k| 0.1 * k as f64).collect();
    for method in [
        Method::Rk4 { step: 0.002 },
        Method::Dopri5,
        Method::Dop853,
        Method::Sdirk4,
        Method::Exact,
    ] {
        let bits = || {
            let (sys, model) = frozen(&hdv, [1, 2, 2], &motion);
            let lin = model.linearize(&motion).unwrap();
            let y0 = initial(&sys, &lin, &[("u2", 0.1), ("u3", 0.05)]);
            let o = SolverOptions::with_method(method);
            let flat = || -> Result<Vec<u64>, String> {
                solve(&sys, 0.0, &y0, &times, &o)
                    .map(|s| {
                        s.states
                            .iter()
                            .flat_map(|y| y.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
                            .collect()
                    })
                    .map_err(|f| f.error.to_string())
            };
            let (a, b) = (flat(), flat());
            (a == b, a)
        };
        let (same1, a) = bits();
        let (_, b) = bits();
        let checksum = match &a {
            Ok(v) => format!(
                "{:016x}",
                v.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, x| (h ^ x)
                    .wrapping_mul(0x100_0000_01b3))
            ),
            Err(e) => format!("solve failed: {e}"),
        };
        println!(
            "| {} | {same1} | {} | {checksum} |",
            method_name(method),
            a == b
        );
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let t0 = Instant::now();
    println!("# kanegen stress runs (issue 6)");
    convergence();
    high_modes();
    jacobi(if quick { 1e3 } else { 1e4 });
    stiffness();
    near_critical();
    determinism();
    println!("\nTotal wall time {:.1} s.", t0.elapsed().as_secs_f64());
}
