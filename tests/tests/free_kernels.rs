//! `build.rs` kernels of `hub-beam` (free hub spin `w3`, input torque `T`;
//! issue 14), modes (s, u2, u3) = (1, 2, 0), against the runtime's generic
//! path built from the same derived system, constants and mode counts
//! (`GenericSystem`, whose free-speed lowering is independent of the
//! emitter: `runtime/src/generic.rs`, `generic/poly.rs`):
//!
//! - the right-hand side and the outputs at random states and times;
//! - the analytic `jacobian_at_inplace` against central differences of the
//!   kernel's own right-hand side;
//! - a short Radau5 integration through the kernel and the generic path.

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use kanegen_tests::harness::{BEAM, MotionFn, Rng, jacobian_error, output_error, rel, state_map};
use kanegen_tests::hub::{HubBeamCoast, HubBeamFull, HubBeamSlew};
use nalgebra::{DVector, OVector, U1};
use std::sync::OnceLock;

fn derived() -> &'static DerivedSystem {
    static SYS: OnceLock<DerivedSystem> = OnceLock::new();
    SYS.get_or_init(|| {
        kanegen::derive_model(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/models/hub-beam.kane"
        ))
        .expect("derive hub-beam")
        .system
    })
}

/// The torque only (signal 6 of w1 w2 w3 v1 v2 v3 T).
fn torque(t: f64, m: &mut [[f64; 2]]) {
    m[6] = [100.0 * (1.3 * t).sin() + 40.0, 130.0 * (1.3 * t).cos()];
}

/// Nothing moves, no torque.
fn nothing(_t: f64, _m: &mut [[f64; 2]]) {}

/// Every prescribed signal and the torque vary (w3's slot is never read).
fn everything(t: f64, m: &mut [[f64; 2]]) {
    for (k, v) in m.iter_mut().enumerate() {
        let (a, b, c) = (0.5 + 0.3 * k as f64, 0.7 + 0.2 * k as f64, 0.1 * k as f64);
        *v = [a * (b * t + c).sin(), a * b * (b * t + c).cos()];
    }
    m[6] = [100.0 * (1.3 * t).sin(), 130.0 * (1.3 * t).cos()];
}

fn reference(motion: MotionFn) -> GenericSystem<MotionFn> {
    let mut constants: Vec<(String, f64)> =
        BEAM.iter().map(|(k, v)| ((*k).to_string(), *v)).collect();
    constants.push(("R".into(), 0.5));
    constants.push(("J".into(), 10.0));
    let params = Parameters {
        constants: constants.into_iter().collect(),
        mode_counts: [("s", 1), ("u2", 2), ("u3", 0)]
            .iter()
            .map(|(k, v)| ((*k).to_string(), *v))
            .collect(),
        ..Parameters::default()
    };
    GenericSystem::new(derived(), &params, motion).expect("generic system")
}

fn generic_layout(g: &GenericSystem<MotionFn>) -> Vec<(&str, usize, usize)> {
    let mut full: Vec<(&str, usize, usize)> = g
        .coordinate_layout()
        .iter()
        .map(|b| (b.field.as_str(), b.offset, b.count))
        .collect();
    full.extend(
        g.free_coordinates()
            .iter()
            .map(|c| (c.angle.as_str(), c.index, 1)),
    );
    full
}

/// Same lowering, different evaluation (sparse merged tables and a
/// fixed-size LU vs dense matrices and a dynamic LU): round-off, relative
/// to the largest entry of the generic right-hand side.
const RHS_TOL: f64 = 1e-12;

/// Central differences with `h = 1e-6 max(1, |y_j|)`: truncation and
/// round-off near 1e-10 of the largest Jacobian entry (the axial mode's
/// stiffness row dominates); 1e-7 leaves three orders of margin.
const JAC_TOL: f64 = 1e-7;

fn check<K>(label: &str, kernel: &K, coords: &[(&'static str, usize, usize)], motion: MotionFn)
where
    K: FirstOrderSystem + Outputs<OutDim = <K as FirstOrderSystem>::Dim>,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim>
        + nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim, <K as FirstOrderSystem>::Dim>,
{
    assert!(
        !kernel.is_affine(),
        "{label}: a free-speed kernel is not affine"
    );
    let g = reference(motion);
    let map = state_map(coords, &generic_layout(&g));
    let (nn, ng) = (map.len(), 2 * g.coordinate_count());
    let mut rng = Rng(0x5eed_0014 ^ label.len() as u64);
    let (mut w_rhs, mut w_out, mut w_jac) = (0.0f64, 0.0f64, 0.0f64);
    for sample in 0..12 {
        let t = 10.0 * (rng.uniform() + 1.0);
        let aq = [0.01, 0.1, 0.5][sample % 3];
        let mut y: OVector<f64, K::Dim> = OVector::zeros_generic(kernel.dim(), U1);
        let n = nn / 2;
        for (i, v) in y.iter_mut().enumerate() {
            // Angles and speeds of order 1, coordinates of amplitude aq.
            let free = coords.iter().any(|c| c.0 == "theta3" && (i % n) == c.1);
            *v = if free {
                2.0
            } else if i < n {
                aq
            } else {
                2.0 * aq
            } * rng.uniform();
        }
        let mut yg = DVector::zeros(ng);
        for (i, &j) in map.iter().enumerate() {
            yg[j] = y[i];
        }
        let mut dy = y.clone();
        kernel.rhs_inplace(t, &y, &mut dy);
        let mut dg = DVector::zeros(ng);
        g.rhs_inplace(t, &yg, &mut dg);
        let b: Vec<f64> = map.iter().map(|&j| dg[j]).collect();
        w_rhs = w_rhs.max(rel(dy.as_slice(), &b, 1e-300));
        w_out = w_out.max(output_error(kernel, &y, &g, &yg));
        w_jac = w_jac.max(jacobian_error(kernel, t, &y));
    }
    eprintln!(
        "{label}: rhs {w_rhs:.1e}, outputs {w_out:.1e}, jacobian vs central differences {w_jac:.1e}"
    );
    assert!(w_rhs <= RHS_TOL, "{label}: rhs differs by {w_rhs:e}");
    assert!(w_out <= RHS_TOL, "{label}: outputs differ by {w_out:e}");
    assert!(w_jac <= JAC_TOL, "{label}: jacobian differs by {w_jac:e}");
}

#[test]
fn layout_and_outputs() {
    let c: Vec<&str> = HubBeamSlew::<MotionFn>::COORDINATES
        .iter()
        .map(|c| c.0)
        .collect();
    assert_eq!(c, ["s", "u2", "theta3"]);
    assert_eq!(HubBeamSlew::<MotionFn>::STATE_DIM, 8);
    assert_eq!(HubBeamSlew::<MotionFn>::FREE_SPEEDS, [("w3", "theta3", 3)]);
    let o = HubBeamSlew::<MotionFn>::OUTPUT_NAMES;
    assert_eq!(&o[..2], ["w3", "theta3"]);
    // With a zero torque, w3 is still a state.
    assert_eq!(HubBeamCoast::<MotionFn>::STATE_DIM, 8);
    assert_eq!(HubBeamCoast::<MotionFn>::FREE_SPEEDS, [("w3", "theta3", 3)]);
}

#[test]
fn slew_matches_the_generic_path() {
    let m: MotionFn = torque;
    check(
        "slew",
        &HubBeamSlew::new(m),
        &HubBeamSlew::<MotionFn>::COORDINATES,
        m,
    );
}

#[test]
fn coast_matches_the_generic_path() {
    let m: MotionFn = nothing;
    check(
        "coast",
        &HubBeamCoast::new(m),
        &HubBeamCoast::<MotionFn>::COORDINATES,
        m,
    );
}

#[test]
fn full_matches_the_generic_path() {
    let m: MotionFn = everything;
    check(
        "full",
        &HubBeamFull::new(m),
        &HubBeamFull::<MotionFn>::COORDINATES,
        m,
    );
}

/// Both integrations converged (`rtol = 1e-10`, `atol = 1e-12`); they differ
/// by their step sequences: 1e-8 of the largest state entry.
const INTEGRATION_TOL: f64 = 1e-8;

#[test]
fn radau5_through_kernel_and_generic_path_agree() {
    let m: MotionFn = torque;
    let kernel = HubBeamSlew::new(m);
    let g = reference(m);
    let coords = HubBeamSlew::<MotionFn>::COORDINATES;
    let map = state_map(&coords, &generic_layout(&g));
    let ng = 2 * g.coordinate_count();
    let mut y0 = vec![0.0; HubBeamSlew::<MotionFn>::STATE_DIM];
    y0[1] = 0.05; // a bent start
    y0[4 + 3] = 0.3; // the hub spinning at 0.3 rad/s
    let yk = nalgebra::SVector::<f64, 8>::from_column_slice(&y0);
    let mut yg = DVector::zeros(ng);
    for (i, &j) in map.iter().enumerate() {
        yg[j] = y0[i];
    }
    let mut options = SolverOptions::with_method(Method::Radau5);
    options.rtol = 1e-10;
    options.atol = 1e-12;
    let t_end = 1.0;
    let times: Vec<f64> = (1..=20).map(|k| t_end * f64::from(k) / 20.0).collect();
    let a = solve(&kernel, 0.0, &yk, &times, &options).expect("kernel integrates");
    let b = solve(&g, 0.0, &yg, &times, &options).expect("generic integrates");
    let scale = b
        .states
        .iter()
        .flat_map(|s| s.iter())
        .fold(1e-300, |m: f64, v| m.max(v.abs()));
    let mut worst = 0.0f64;
    for (sa, sb) in a.states.iter().zip(&b.states) {
        for (i, &j) in map.iter().enumerate() {
            worst = worst.max((sa[i] - sb[j]).abs() / scale);
        }
    }
    eprintln!(
        "slew: Radau5 kernel vs generic over [0, {t_end}]: {worst:.1e} of {scale:.2e} \
         ({} and {} steps)",
        a.stats.accepted, b.stats.accepted
    );
    assert_eq!(a.states.len(), times.len());
    assert!(worst <= INTEGRATION_TOL, "trajectories differ by {worst:e}");
}
