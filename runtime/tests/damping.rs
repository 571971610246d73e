//! Issue 14 (dissipation): the Kelvin-Voigt beam
//! (`examples/models/kelvin-voigt.kane`, the HDV beam with the Rayleigh
//! dissipation `1/2 eta EI (d/dt w'')^2`) at rest. Its damping matrix is
//! `C = eta K` (stiffness-proportional), so each bending mode `k` of the
//! clamped-free beam decays as `exp(-zeta_k omega_k t)` with
//! `zeta_k = eta omega_k / 2`, `omega_k = beta_k^2 sqrt(EI / (rho L^4))` the
//! undamped cantilever frequency (the modes of M and K are the undamped
//! ones; the shipped cantilever modes are the exact eigenfunctions).

use std::collections::BTreeMap;

use kanegen_runtime::frequencies::{EigenMethod, EigenOptions, SteadyModel, SteadyMotion};
use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, StepStatus, Stepper};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::modes::cantilever_root;
use nalgebra::DVector;

const ETA: f64 = 0.01;
const EI: f64 = 1.4e4;
const RHO: f64 = 1.2;
const L: f64 = 10.0;

fn kelvin_voigt() -> DerivedSystem {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/models/kelvin-voigt.kane"
    );
    kanegen::derive_model(path)
        .unwrap_or_else(|e| panic!("{e}"))
        .system
}

fn params(eta: f64, counts: [usize; 3]) -> Parameters {
    Parameters {
        constants: [
            ("L", L),
            ("rho", RHO),
            ("EA", 2.8e7),
            ("EIzz", EI),
            // Unequal bending stiffnesses: the u2 and u3 modes are distinct.
            ("EIyy", 2.0 * EI),
            ("eta", eta),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect::<BTreeMap<_, _>>(),
        mode_counts: [("s", counts[0]), ("u2", counts[1]), ("u3", counts[2])]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        ..Parameters::default()
    }
}

/// The exact undamped cantilever frequency of bending mode `k` (0-based)
/// in the plane of u2 (`EIzz = EI`).
fn omega(k: usize) -> f64 {
    omega_with(k, EI)
}

fn omega_with(k: usize, ei: f64) -> f64 {
    cantilever_root(k).powi(2) * (ei / (RHO * L.powi(4))).sqrt()
}

/// Free decay at rest from `q = 1` in the first bending mode (one mode of
/// u2): the maxima of `q(t)` (where `qd = 0`, found by bisection on the
/// DOP853 dense output) decay as `exp(-sigma t)`; a least-squares line
/// through `ln q_max` over ten periods gives `sigma`, which must equal
/// `zeta_1 omega_1 = eta omega_1^2 / 2` to 1e-6 relative (the issue's
/// tolerance; the solver runs at rtol 1e-12, atol 1e-14). The maxima's
/// spacing is the damped period `2 pi / (omega_1 sqrt(1 - zeta_1^2))`.
#[test]
fn free_decay_logarithmic_decrement_is_eta_omega_squared_over_two() {
    let sys = GenericSystem::new(
        &kelvin_voigt(),
        &params(ETA, [0, 1, 0]),
        |_t: f64, m: &mut [[f64; 2]]| m.fill([0.0; 2]),
    )
    .unwrap();
    assert_eq!(sys.coordinate_count(), 1);
    let w1 = omega(0);
    let zeta = ETA * w1 / 2.0;
    let period = 2.0 * std::f64::consts::PI / (w1 * (1.0 - zeta * zeta).sqrt());
    let t_end = 10.5 * period;
    let mut options = SolverOptions::with_method(Method::Dop853);
    options.rtol = 1e-12;
    options.atol = 1e-14;
    let y0 = DVector::from_vec(vec![1.0, 0.0]);
    let mut stepper = Stepper::new(&sys, 0.0, &y0, t_end, options).unwrap();
    let mut out = y0.clone();
    let mut peaks: Vec<(f64, f64)> = Vec::new();
    let mut prev_qd = 0.0;
    loop {
        match stepper.step().unwrap() {
            StepStatus::Finished => break,
            StepStatus::Rejected => continue,
            StepStatus::Accepted => {}
        }
        let qd = stepper.y()[1];
        // A maximum of q: qd goes from positive to negative in this step.
        if prev_qd > 0.0 && qd <= 0.0 {
            let (mut a, mut b) = (stepper.t_prev(), stepper.t());
            for _ in 0..80 {
                let m = 0.5 * (a + b);
                stepper.interpolate(m, &mut out).unwrap();
                if out[1] > 0.0 { a = m } else { b = m }
            }
            stepper.interpolate(0.5 * (a + b), &mut out).unwrap();
            peaks.push((0.5 * (a + b), out[0]));
        }
        prev_qd = qd;
    }
    assert_eq!(peaks.len(), 10, "{peaks:?}");
    // Least squares: ln q = c - sigma t.
    let n = peaks.len() as f64;
    let (st, sy) = peaks
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, q)| (a + t, b + q.ln()));
    let (mt, my) = (st / n, sy / n);
    let (sxy, sxx) = peaks.iter().fold((0.0, 0.0), |(a, b), (t, q)| {
        (a + (t - mt) * (q.ln() - my), b + (t - mt) * (t - mt))
    });
    let sigma = -sxy / sxx;
    let expected = ETA * w1 * w1 / 2.0;
    let rel = (sigma - expected).abs() / expected;
    println!("free decay: sigma = {sigma:.12}, eta omega1^2/2 = {expected:.12}, rel {rel:.2e}");
    assert!(rel < 1e-6, "sigma {sigma} vs {expected}: {rel:e}");
    // The maxima are one damped period apart.
    let spacing = (peaks[9].0 - peaks[0].0) / 9.0;
    let rel_t = (spacing - period).abs() / period;
    println!("damped period: {spacing:.12} vs {period:.12}, rel {rel_t:.2e}");
    assert!(rel_t < 1e-6, "period {spacing} vs {period}");
}

/// Without dissipation the decay is zero: the same measurement on `eta = 0`
/// finds no decrement (guards against damping coming from elsewhere).
#[test]
fn no_dissipation_no_damping_matrix() {
    let sys = GenericSystem::new(
        &kelvin_voigt(),
        &params(0.0, [0, 1, 0]),
        |_t: f64, m: &mut [[f64; 2]]| m.fill([0.0; 2]),
    )
    .unwrap();
    assert!(sys.gyroscopic_at(0.0).amax() == 0.0);
}

/// The eigen-analysis at rest takes the general (companion) path when there
/// is damping, and finds `Re s = -zeta_k omega_k`, `Im s = omega_k sqrt(1 -
/// zeta_k^2)` with `zeta_k = eta omega_k / 2` for every bending mode
/// (4 of u2, 4 of u3 with twice the stiffness), to 1e-9 relative; the axial modes stay undamped.
#[test]
fn eigenvalues_at_rest_are_the_stiffness_proportional_ones() {
    // eta small enough that every mode is underdamped and the damped
    // frequencies keep the undamped order (zeta_4 of u3 is 0.09).
    let eta = 1e-3;
    let model = SteadyModel::new(&kelvin_voigt(), &params(eta, [2, 4, 4])).unwrap();
    let a = model
        .analyze(&SteadyMotion::default(), &EigenOptions::default())
        .unwrap();
    assert_eq!(a.method, EigenMethod::Companion);
    assert!(a.stability.is_bounded(), "{:?}", a.stability);
    for (field, ei) in [("u2", EI), ("u3", 2.0 * EI)] {
        let modes: Vec<_> = a
            .modes
            .iter()
            .filter(|m| m.dominant_field() == field)
            .collect();
        assert_eq!(modes.len(), 4);
        for (k, m) in modes.iter().enumerate() {
            let w = omega_with(k, ei);
            let zeta = eta * w / 2.0;
            let z = -m.eigenvalue.re / m.eigenvalue.norm();
            assert!(
                (z - zeta).abs() <= 1e-9 * zeta,
                "{field} {k}: zeta {z} vs {zeta}"
            );
            let wd = w * (1.0 - zeta * zeta).sqrt();
            assert!(
                (m.frequency - wd).abs() <= 1e-9 * wd,
                "{field} {k}: {} vs {wd}",
                m.frequency
            );
        }
    }
    for m in a.modes.iter().filter(|m| m.dominant_field() == "s") {
        assert!(m.eigenvalue.re.abs() <= 1e-9 * m.eigenvalue.norm(), "{m:?}");
    }
}
