//! A turbine blade on a hub, spun up to 6 rad/s in 15 s (the seed paper's
//! spin-up profile), integrated with the kernel that `build.rs` generated.
//! Prints the tip's in-plane deflection once a second and its peak.

use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::nalgebra::SVector;
use kanegen_runtime::profile::{BoundMotion, Motion, Profile};
use kanegen_runtime::system::Outputs;

mod kernels {
    kanegen_runtime::include_kernels!("blade");
}
use kernels::BladeSpinUp;

fn main() {
    // The spin-up about a3, by signal name; the other signals are zero.
    let motion = Motion::at_rest().with("w3", Profile::spin_up(6.0, 15.0));
    let blade = match BladeSpinUp::from_motion(&motion) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let y0 = SVector::<f64, { BladeSpinUp::<BoundMotion>::STATE_DIM }>::zeros();
    let times: Vec<f64> = (0..=300).map(|k| 0.1 * f64::from(k)).collect();
    // The axial mode is stiff (~760 rad/s): use the L-stable SDIRK method.
    let options = SolverOptions::with_method(Method::Sdirk4);
    let solution = match solve(&blade, 0.0, &y0, &times, &options) {
        Ok(s) => s,
        Err(failure) => {
            eprintln!("error: {}", failure.error);
            std::process::exit(1);
        }
    };
    let names = blade.output_names();
    let tip = names.iter().position(|n| *n == "tip_u2").unwrap_or(1);
    let mut out = vec![0.0; names.len()];
    let mut peak: f64 = 0.0;
    println!("t (s)  tip_u2 (m)");
    for (t, y) in solution.times.iter().zip(&solution.states) {
        blade.outputs_inplace(y, &mut out);
        peak = peak.max(out[tip].abs());
        if (t.fract()).abs() < 1e-9 {
            println!("{t:5.1}  {:+.6}", out[tip]);
        }
    }
    println!(
        "peak |tip_u2| = {peak:.4} m ({} steps)",
        solution.stats.steps
    );
}
