//! The generated right-hand sides, Jacobians and outputs allocate nothing: a
//! counting global allocator sees no allocation across many evaluations
//! (construction may allocate: kernels with run-time beam properties assemble
//! their matrices there).

use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use kanegen_tests::harness::{self, BEAM};
use kanegen_tests::{cl_params, cl_runtime, hdv};
use nalgebra::{SMatrix, SVector};

// The workspace forbids `unsafe_code`, which a hand-written global allocator
// needs; `allocation-counter` installs one and counts inside `measure`.
fn count<F: FnMut()>(f: F) -> u64 {
    allocation_counter::measure(f).count_total
}

type Motion = kanegen_tests::harness::MotionFn;

#[test]
fn generated_kernels_do_not_allocate() {
    let m: Motion = harness::spin_up;
    let baked = hdv::HdvSpinUp::new(m);
    let full = hdv::HdvFull::new(harness::everything as Motion);
    let params = cl_params::ClSpinUpTip::new(m, 4.0);
    let runtime = cl_runtime::ClFull::new(harness::everything as Motion, &BEAM).expect("kernel");
    let mut out = [0.0; 3];
    // The counter works: a vector allocates.
    assert!(count(|| drop(std::hint::black_box(vec![1.0f64; 8]))) > 0);
    let n = count(|| {
        for k in 0..1000 {
            let t = k as f64 * 1e-2;
            let y = SVector::<f64, 10>::from_element(1e-3 * t);
            let mut dy = y;
            baked.rhs_inplace(t, &y, &mut dy);
            let mut jac = SMatrix::<f64, 10, 10>::zeros();
            baked.jacobian_inplace(t, &mut jac);
            baked.outputs_inplace(&y, &mut out);
            let y = SVector::<f64, 16>::from_element(1e-3 * t);
            let mut dy = y;
            full.rhs_inplace(t, &y, &mut dy);
            let y = SVector::<f64, 8>::from_element(1e-3 * t);
            let mut dy = y;
            params.rhs_inplace(t, &y, &mut dy);
            let y = SVector::<f64, 10>::from_element(1e-3 * t);
            let mut dy = y;
            runtime.rhs_inplace(t, &y, &mut dy);
            runtime.outputs_inplace(&y, &mut out);
            std::hint::black_box((&dy, &out));
        }
    });
    assert_eq!(n, 0, "{n} allocations in 1000 evaluations");
}
