//! Wall time and step counts of `Method::Magnus4` against SDIRK4 and DOP853
//! on two HDV scenes with 5 modes per field (axial included: the fastest
//! axial mode is ~6800 rad/s):
//!
//! ```text
//! cargo run --release -p kanegen-runtime --example magnus
//! ```
//!
//! 1. The 240 s spin-up (w3 to 6 rad/s, Ts = 240 s), 300 s simulated, beam
//!    at rest, outputs every 0.1 s.
//! 2. Constant axial acceleration, v1 = 25 t, 20 s, tip_u2(0) = 0.1 m,
//!    outputs every 0.02 s.
//!
//! Both at rtol = 1e-8, atol = 1e-11. The deviation column is the largest
//! difference of a coordinate from the Magnus4 run, over all outputs,
//! relative to the largest coordinate magnitude.
//!
//! Measured (release, one shared core of a 2-core machine):
//!
//! | scene | method | wall (s) | accepted | rejected | LU / exp | deviation |
//! |---|---|---|---|---|---|---|
//! | spin-up Ts = 240 s | Magnus4 | 23.4 | 16923 | 30 | 107716 | - |
//! | | Sdirk4 | 5.8 | 41724 | 20232 | 309780 | 2.4e-8 |
//! | | Dop853 | 0.1 | stiffness detected at t = 4.9 s | | | |
//! | axial acceleration | Magnus4 | 0.36 | 12 | 0 | 2070 | - |
//! | | Sdirk4 | 213 | 2072269 | 4831 | 10385500 | 2.5e-9 |
//! | | Dop853 | 2.7 | 164236 | 43475 | - | 2.4e-9 |
//!
//! In the spin-up the time-varying Coriolis/Euler coupling of the stiff
//! axial modes sets Magnus4's step (see `integrate/magnus.rs`), and each of
//! its steps (6 exponentials of a 34x34 matrix) costs ~10 SDIRK4 steps. In
//! the axial acceleration the system is driven by constant `dv1` and the
//! stiff modes cost nothing: most of Magnus4's work is its dense output at
//! the 1001 output times.

use std::collections::BTreeMap;
use std::time::Instant;

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::profile::{BoundMotion, Motion, Profile};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::DVector;

fn hdv(modes: usize, motion: &Motion) -> GenericSystem<BoundMotion> {
    let d = kanegen::derive_model("hdv").expect("shipped model").system;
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
        mode_counts: ["s", "u2", "u3"]
            .iter()
            .map(|f| (f.to_string(), modes))
            .collect(),
        ..Parameters::default()
    };
    GenericSystem::with_motion(&d, &p, motion).expect("assembly")
}

fn scene(label: &str, sys: &GenericSystem<BoundMotion>, y0: &DVector<f64>, times: &[f64]) {
    println!("\n## {label}\n");
    println!(
        "| method | wall (s) | accepted | rejected | rhs evals | jacobian evals | LU / exp | deviation from Magnus4 |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let nq = sys.dim().0 / 2;
    let mut base: Option<Vec<DVector<f64>>> = None;
    for method in [Method::Magnus4, Method::Sdirk4, Method::Dop853] {
        let mut o = SolverOptions::with_method(method);
        o.rtol = 1e-8;
        o.atol = 1e-11;
        o.max_steps = 100_000_000;
        let start = Instant::now();
        let result = solve(sys, 0.0, y0, times, &o);
        let wall = start.elapsed().as_secs_f64();
        match result {
            Ok(sol) => {
                let dev = base.as_ref().map_or("-".to_string(), |b| {
                    let scale = b
                        .iter()
                        .flat_map(|y| y.rows(0, nq).iter().copied().collect::<Vec<_>>())
                        .fold(0.0f64, |m, v| m.max(v.abs()));
                    let d = b
                        .iter()
                        .zip(&sol.states)
                        .map(|(a, c)| (a.rows(0, nq) - c.rows(0, nq)).amax())
                        .fold(0.0f64, f64::max);
                    format!("{:.1e}", d / scale)
                });
                let s = sol.stats;
                println!(
                    "| {method:?} | {wall:.2} | {} | {} | {} | {} | {} | {dev} |",
                    s.accepted, s.rejected, s.rhs_evals, s.jacobian_evals, s.factorizations
                );
                if base.is_none() {
                    base = Some(sol.states);
                }
            }
            Err(f) => println!("| {method:?} | {wall:.2} | failed: {} | | | | | |", f.error),
        }
    }
}

fn main() {
    let spin = Motion::at_rest().with("w3", Profile::spin_up(6.0, 240.0));
    let sys = hdv(5, &spin);
    let y0 = DVector::zeros(sys.dim().0);
    let times: Vec<f64> = (0..=3000).map(|k| 0.1 * k as f64).collect();
    scene(
        "HDV spin-up, Ts = 240 s, 300 s, 5 + 5 + 5 modes, outputs every 0.1 s",
        &sys,
        &y0,
        &times,
    );

    let accel = Motion::at_rest().with("v1", Profile::ramp(25.0));
    let sys = hdv(5, &accel);
    let mut y0 = DVector::zeros(sys.dim().0);
    let u2 = sys
        .coordinate_layout()
        .iter()
        .find(|b| b.field == "u2")
        .expect("u2")
        .offset;
    y0[u2] = 0.05; // bending modes have tip value 2: tip_u2 = 0.1 m
    let times: Vec<f64> = (0..=1000).map(|k| 0.02 * k as f64).collect();
    scene(
        "HDV constant axial acceleration v1 = 25 t, 20 s, 5 + 5 + 5 modes, outputs every 0.02 s",
        &sys,
        &y0,
        &times,
    );
}
