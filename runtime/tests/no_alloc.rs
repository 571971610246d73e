//! No heap allocation in the step loop of a fixed-size system, measured with
//! a counting global allocator. Setup (the stepper's workspace) may allocate.
//!
//! The workspace forbids `unsafe_code`, which a hand-written
//! `#[global_allocator]` needs; `allocation-counter` installs one (a thin
//! wrapper over the system allocator) and counts per thread inside
//! `measure`.

use kanegen_runtime::integrate::{Method, SolverOptions, StepStatus, Stepper};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{Const, SMatrix, SVector};

/// Two modes, omega 1 and 30, time-varying forcing.
struct Sys;

impl FirstOrderSystem for Sys {
    type Dim = Const<4>;
    fn dim(&self) -> Const<4> {
        Const
    }
    fn rhs_inplace(&self, t: f64, y: &SVector<f64, 4>, dy: &mut SVector<f64, 4>) {
        dy[0] = y[2];
        dy[1] = y[3];
        dy[2] = -y[0] + t.sin();
        dy[3] = -900.0 * y[1] - 0.1 * y[3];
    }
    fn jacobian_inplace(&self, _t: f64, jac: &mut SMatrix<f64, 4, 4>) {
        jac.fill(0.0);
        jac[(0, 2)] = 1.0;
        jac[(1, 3)] = 1.0;
        jac[(2, 0)] = -1.0;
        jac[(3, 1)] = -900.0;
        jac[(3, 3)] = -0.1;
    }
    fn spectral_radius_bound(&self, _t: f64) -> Option<f64> {
        Some(30.0)
    }
}

#[test]
fn step_loop_does_not_allocate() {
    let y0 = SVector::<f64, 4>::new(1.0, 0.1, 0.0, 0.0);
    // The counter works: a Vec allocates.
    assert!(
        allocation_counter::measure(|| drop(std::hint::black_box(vec![1.0f64; 8]))).count_total > 0
    );
    for method in [
        Method::Rk4 { step: 0.01 },
        Method::Dopri5,
        Method::Dop853,
        Method::Sdirk4,
        Method::Radau5,
        // Exponentials on workspace preallocated at setup (magnus.rs).
        Method::Magnus4,
    ] {
        let mut s = Stepper::new(&Sys, 0.0, &y0, 5.0, SolverOptions::with_method(method)).unwrap();
        let mut out = y0;
        let mut steps = 0usize;
        let info = allocation_counter::measure(|| {
            while s.step().unwrap() != StepStatus::Finished {
                let tm = 0.5 * (s.t_prev() + s.t());
                s.interpolate(tm, &mut out).unwrap();
                steps += 1;
            }
        });
        let allocs = info.count_total;
        println!("{method:?}: {steps} steps, {allocs} allocations");
        assert_eq!(allocs, 0, "{method:?}");
        assert!(steps > 10);
    }
}
