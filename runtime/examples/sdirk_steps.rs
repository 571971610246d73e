//! SDIRK4 and Radau5 step counts versus axial mode count (project issue 13): the HDV
//! spin-up (`w3` to 6 rad/s in `Ts`), 3 in-plane bending modes, beam at
//! rest, rtol 1e-8, atol 1e-11 (the seed scene `spin-up-ts240`).
//!
//! `cargo run --release -p kanegen-runtime --example sdirk_steps [-- TS T_END [AXIAL..]]`
//! (default Ts = 240 s, 300 s simulated; then the axial mode counts, default
//! 0 1 3).

use std::collections::BTreeMap;
use std::time::Instant;

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::profile::{Motion, Profile};
use kanegen_runtime::system::Outputs;
use nalgebra::DVector;

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("TS T_END"))
        .collect();
    let ts = args.first().copied().unwrap_or(240.0);
    let t_end = args.get(1).copied().unwrap_or(300.0);
    let d = kanegen::derive_model("hdv").unwrap().system;
    let motion = Motion::at_rest().with("w3", Profile::spin_up(6.0, ts));
    println!("HDV spin-up Ts = {ts} s, {t_end} s simulated, u2 = 3, rtol 1e-8, atol 1e-11");
    println!("| method | axial modes | steps | accepted | rejected | final tip_u2 | wall (s) |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let counts: Vec<usize> = if args.len() > 2 {
        args[2..].iter().map(|&a| a as usize).collect()
    } else {
        vec![0, 1, 3]
    };
    for axial in counts {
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
        let sys = GenericSystem::with_motion(&d, &p, &motion).unwrap();
        let y0 = DVector::zeros(2 * sys.coordinate_count());
        for method in [Method::Sdirk4, Method::Radau5] {
            let mut o = SolverOptions::with_method(method);
            o.rtol = 1e-8;
            o.atol = 1e-11;
            o.max_steps = 10_000_000;
            let start = Instant::now();
            let s = solve(&sys, 0.0, &y0, &[t_end], &o).unwrap();
            let wall = start.elapsed().as_secs_f64();
            let tip = sys.evaluate_outputs(s.states.last().unwrap());
            let k = sys
                .output_names()
                .iter()
                .position(|n| *n == "tip_u2")
                .unwrap();
            println!(
                "| {method:?} | {axial} | {} | {} | {} | {:.9e} | {wall:.2} |",
                s.stats.steps, s.stats.accepted, s.stats.rejected, tip[k]
            );
        }
    }
}
