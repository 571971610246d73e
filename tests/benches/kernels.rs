//! Right-hand-side evaluation: generated fixed-size kernels versus the
//! generic (dynamic-size) path, for several mode counts and scenes, and
//! specialized versus unspecialized kernels on each seed scene, and the
//! cost of order 3 (products of coordinates) at 5 modes per field: `rhs`
//! and `jacobian_at_inplace` of the order-1 and order-3 kernels and of the
//! order-3 generic path.
//!
//! `cargo bench -p kanegen-tests --bench kernels`
//! (`-- order` for the order-3 group only)

use criterion::{Criterion, criterion_group, criterion_main};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::system::FirstOrderSystem;
use kanegen_tests::harness::{self, Rng, generic, modes3};
use kanegen_tests::{
    cl, cl_bench_4_6_6, cl_bench_8_10_10, hdv, hdv_bench_4_6_6, hdv_bench_8_10_10,
    hdv1_bench_5_5_5, hdv3_bench_5_5_5,
};
use nalgebra::{Dim, OMatrix, OVector, U1};
use std::hint::black_box;
use std::time::Duration;

type Motion = kanegen_tests::harness::MotionFn;

fn derived(model: &str) -> DerivedSystem {
    kanegen::derive_model(model).expect("derive").system
}

/// Time `rhs_inplace` of any system at a fixed random state, cycling `t`.
fn bench_rhs<S: FirstOrderSystem>(c: &mut Criterion, group: &str, id: &str, sys: &S)
where
    nalgebra::DefaultAllocator:
        nalgebra::allocator::Allocator<S::Dim> + nalgebra::allocator::Allocator<S::Dim, S::Dim>,
{
    let mut rng = Rng(42);
    let mut y: OVector<f64, S::Dim> = OVector::zeros_generic(sys.dim(), U1);
    for v in y.iter_mut() {
        *v = 0.01 * rng.uniform();
    }
    let mut dy = y.clone();
    let mut t = 0.0;
    c.benchmark_group(group).bench_function(id, |b| {
        b.iter(|| {
            t += 1e-3;
            sys.rhs_inplace(black_box(t), black_box(&y), &mut dy);
            black_box(&dy);
        });
    });
}

/// Time `jacobian_at_inplace` of any system at the state of [`bench_rhs`].
fn bench_jacobian<S: FirstOrderSystem>(c: &mut Criterion, group: &str, id: &str, sys: &S)
where
    nalgebra::DefaultAllocator:
        nalgebra::allocator::Allocator<S::Dim> + nalgebra::allocator::Allocator<S::Dim, S::Dim>,
{
    let mut rng = Rng(42);
    let mut y: OVector<f64, S::Dim> = OVector::zeros_generic(sys.dim(), U1);
    for v in y.iter_mut() {
        *v = 0.01 * rng.uniform();
    }
    let mut jac: OMatrix<f64, S::Dim, S::Dim> = OMatrix::zeros_generic(sys.dim(), sys.dim());
    let mut t = 0.0;
    c.benchmark_group(group).bench_function(id, |b| {
        b.iter(|| {
            t += 1e-3;
            sys.jacobian_at_inplace(black_box(t), black_box(&y), &mut jac);
            black_box(&jac);
        });
    });
}

/// Order 1 versus order 3 of `hdv` at modes (5, 5, 5), every signal moving
/// (no field dropped, N = 30): the generated kernels' `rhs` and
/// `jacobian_at_inplace` (the order-1 one is the constant Jacobian plus
/// the motion-dependent part), and the order-3 generic path's.
fn order_three(c: &mut Criterion) {
    let e: Motion = everything;
    let k1 = hdv1_bench_5_5_5::HdvFull::new(e);
    let k3 = hdv3_bench_5_5_5::HdvFull::new(e);
    let sys3 = kanegen::derive_model_order("hdv", 3)
        .expect("derive")
        .system;
    let g3 = generic(&sys3, &modes3(&sys3, [5, 5, 5]), e);
    bench_rhs(c, "order_rhs", "generated/order1/hdv/5-5-5/N=30", &k1);
    bench_rhs(c, "order_rhs", "generated/order3/hdv/5-5-5/N=30", &k3);
    bench_rhs(c, "order_rhs", "generic/order3/hdv/5-5-5/N=30", &g3);
    bench_jacobian(c, "order_jacobian", "generated/order1/hdv/5-5-5/N=30", &k1);
    bench_jacobian(c, "order_jacobian", "generated/order3/hdv/5-5-5/N=30", &k3);
    bench_jacobian(c, "order_jacobian", "generic/order3/hdv/5-5-5/N=30", &g3);
}

macro_rules! generated_vs_generic {
    ($c:expr, $group:expr, $model:literal, $mu:expr, $motion:expr, $kernel:expr) => {{
        let sys = derived($model);
        let mu = $mu;
        let k = $kernel;
        let label = format!(
            "{}/{}-{}-{}/N={}",
            $model,
            mu[0],
            mu[1],
            mu[2],
            FirstOrderSystem::dim(&k).value()
        );
        bench_rhs($c, $group, &format!("generated/{label}"), &k);
        let g = generic(&sys, &modes3(&sys, mu), $motion as Motion);
        let n = g.coordinate_count();
        bench_rhs(
            $c,
            $group,
            &format!(
                "generic/{}/{}-{}-{}/N={}",
                $model,
                mu[0],
                mu[1],
                mu[2],
                2 * n
            ),
            &g,
        );
        // The generic path on the same pruned system the kernel was generated
        // from (same state size), for a like-for-like comparison.
        let scene = if $group == "rhs_spin_up" {
            kanegen::scene::seed_scenes().remove(0)
        } else {
            kanegen::scene::SceneSpec::full()
        };
        let named: Vec<(String, usize)> = modes3(&sys, mu)
            .into_iter()
            .map(|(f, c)| (f.to_string(), c))
            .collect();
        let pruned = kanegen::specialize::specialize(&sys, &scene, &named).expect("specialize");
        let pm: Vec<(&str, usize)> = pruned
            .system
            .fields
            .iter()
            .map(|f| f.name.as_str())
            .zip(pruned.modes.iter().copied())
            .collect();
        let gp = generic(&pruned.system, &pm, $motion as Motion);
        if gp.coordinate_count() != n {
            bench_rhs($c, $group, &format!("generic_pruned/{label}"), &gp);
        }
    }};
}

/// Every signal moving, cheaply (no trigonometry), so that the benches of the
/// unspecialized kernels time the kernels rather than the motion.
fn everything(t: f64, m: &mut [[f64; 2]]) {
    for (k, v) in m.iter_mut().enumerate() {
        let (a, b) = (0.5 + 0.3 * k as f64, 0.1 + 0.05 * k as f64);
        *v = [a + b * t, b];
    }
}

fn generated_versus_generic(c: &mut Criterion) {
    use harness::spin_up;
    let e: Motion = everything;
    let s: Motion = spin_up;
    generated_vs_generic!(c, "rhs_full", "cl", [2, 3, 3], e, cl::ClFull::new(e));
    generated_vs_generic!(
        c,
        "rhs_full",
        "cl",
        [4, 6, 6],
        e,
        cl_bench_4_6_6::ClFull::new(e)
    );
    generated_vs_generic!(
        c,
        "rhs_full",
        "cl",
        [8, 10, 10],
        e,
        cl_bench_8_10_10::ClFull::new(e)
    );
    generated_vs_generic!(c, "rhs_full", "hdv", [2, 3, 3], e, hdv::HdvFull::new(e));
    generated_vs_generic!(
        c,
        "rhs_full",
        "hdv",
        [4, 6, 6],
        e,
        hdv_bench_4_6_6::HdvFull::new(e)
    );
    generated_vs_generic!(
        c,
        "rhs_full",
        "hdv",
        [8, 10, 10],
        e,
        hdv_bench_8_10_10::HdvFull::new(e)
    );
    generated_vs_generic!(c, "rhs_spin_up", "cl", [2, 3, 3], s, cl::ClSpinUp::new(s));
    generated_vs_generic!(
        c,
        "rhs_spin_up",
        "cl",
        [4, 6, 6],
        s,
        cl_bench_4_6_6::ClSpinUp::new(s)
    );
    generated_vs_generic!(
        c,
        "rhs_spin_up",
        "cl",
        [8, 10, 10],
        s,
        cl_bench_8_10_10::ClSpinUp::new(s)
    );
    generated_vs_generic!(
        c,
        "rhs_spin_up",
        "hdv",
        [2, 3, 3],
        s,
        hdv::HdvSpinUp::new(s)
    );
    generated_vs_generic!(
        c,
        "rhs_spin_up",
        "hdv",
        [4, 6, 6],
        s,
        hdv_bench_4_6_6::HdvSpinUp::new(s)
    );
    generated_vs_generic!(
        c,
        "rhs_spin_up",
        "hdv",
        [8, 10, 10],
        s,
        hdv_bench_8_10_10::HdvSpinUp::new(s)
    );
}

macro_rules! specialized_vs_full {
    ($c:expr, $model:ident, $full:ident, $spec:ident, $motion:ident) => {{
        let m: Motion = harness::$motion;
        let s = $model::$spec::new(m);
        let f = $model::$full::new(m);
        let group = format!("seed_{}", stringify!($motion));
        bench_rhs(
            $c,
            &group,
            &format!(
                "{}/specialized/N={}",
                stringify!($model),
                FirstOrderSystem::dim(&s).value()
            ),
            &s,
        );
        bench_rhs(
            $c,
            &group,
            &format!(
                "{}/full/N={}",
                stringify!($model),
                FirstOrderSystem::dim(&f).value()
            ),
            &f,
        );
    }};
}

fn specialized_versus_full(c: &mut Criterion) {
    specialized_vs_full!(c, cl, ClFull, ClSpinUp, spin_up);
    specialized_vs_full!(c, cl, ClFull, ClAxialRotation, axial_rotation);
    specialized_vs_full!(c, cl, ClFull, ClAxialAcceleration, axial_acceleration);
    specialized_vs_full!(c, cl, ClFull, ClLateralTranslation, lateral_translation);
    specialized_vs_full!(c, cl, ClFull, ClAxialTranslation, axial_translation);
    specialized_vs_full!(c, hdv, HdvFull, HdvSpinUp, spin_up);
    specialized_vs_full!(c, hdv, HdvFull, HdvAxialRotation, axial_rotation);
    specialized_vs_full!(c, hdv, HdvFull, HdvAxialAcceleration, axial_acceleration);
    specialized_vs_full!(c, hdv, HdvFull, HdvLateralTranslation, lateral_translation);
    specialized_vs_full!(c, hdv, HdvFull, HdvAxialTranslation, axial_translation);
}

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(800))
        .sample_size(30)
}

criterion_group! {
    name = benches;
    config = config();
    targets = generated_versus_generic, specialized_versus_full, order_three
}
criterion_main!(benches);
