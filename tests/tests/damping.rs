//! A `build.rs` kernel with modal damping (a scene's `[damping]`, here
//! `SceneSpec::damping("u2", 0.02)`) against the runtime's generic system
//! assembled with the same damping ratio, which is what `kanegen simulate`
//! runs: the right-hand sides agree at random states to round-off, and the
//! damping is really there (the undamped generic system differs).

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::system::FirstOrderSystem;
use kanegen_tests::harness::{self, BEAM, MotionFn, Rng};
use kanegen_tests::hdv_damped::HdvDamped;
use nalgebra::{DVector, SVector};

/// The beam at rest: every signal and rate zero.
fn at_rest(_t: f64, m: &mut [[f64; 2]]) {
    for v in m {
        *v = [0.0; 2];
    }
}

fn generic(zeta: f64) -> GenericSystem<MotionFn> {
    let system = kanegen::derive_model("hdv").unwrap().system;
    let mut params = Parameters {
        constants: BEAM.iter().map(|(k, v)| ((*k).to_string(), *v)).collect(),
        mode_counts: harness::modes3(&system, [0, 3, 0])
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        ..Parameters::default()
    };
    if zeta != 0.0 {
        params.damping_ratios.insert("u2".into(), zeta);
    }
    GenericSystem::new(&system, &params, at_rest as MotionFn).unwrap()
}

/// Round-off of two assemblies of the same 6-state system (the kernel's
/// `M^-1` is computed at compile time, the generic one by LU at run time).
const TOL: f64 = 1e-12;

#[test]
fn the_damped_kernel_matches_the_damped_generic_system() {
    let kernel = HdvDamped::new(at_rest as MotionFn);
    let (damped, undamped) = (generic(0.02), generic(0.0));
    let mut rng = Rng(7);
    let mut worst = 0.0f64;
    let mut effect = 0.0f64;
    for _ in 0..20 {
        let y = SVector::<f64, 6>::from_fn(|_, _| rng.uniform() - 0.5);
        let mut dk = SVector::<f64, 6>::zeros();
        kernel.rhs_inplace(0.0, &y, &mut dk);
        let yd = DVector::from_column_slice(y.as_slice());
        let mut dg = DVector::zeros(6);
        damped.rhs_inplace(0.0, &yd, &mut dg);
        let mut du = DVector::zeros(6);
        undamped.rhs_inplace(0.0, &yd, &mut du);
        worst = worst.max(harness::rel(dk.as_slice(), dg.as_slice(), 1e-300));
        effect = effect.max(harness::rel(du.as_slice(), dg.as_slice(), 1e-300));
    }
    eprintln!("damped kernel vs generic: {worst:.1e}; damping changes the rhs by {effect:.1e}");
    assert!(worst <= TOL, "kernel and generic differ by {worst:e}");
    assert!(effect > 1e-3, "the damping does not show ({effect:e})");
}
