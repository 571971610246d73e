//! Kernel speed: one right-hand-side evaluation (ns) and one solve, for the
//! generated kernel specialized to the seed spin-up, the generated
//! unspecialized (`Full`) kernel and the generic runtime path, with 1 to 10
//! modes in every field, both models; plus the spin-up motion alone (part of
//! every evaluation).
//!
//! Before timing, every case is checked with a counting allocator: the
//! right-hand-side loop must not allocate (for all three paths), and a
//! fixed-size solve allocates only its setup (the count is printed and must
//! not grow with the number of steps).
//!
//! Also printed (stderr), per case: the multiply-adds of the generated
//! right-hand side read off its structure (`rhs_multiply_adds`), to turn
//! the measured time into a multiple of one fused multiply-add per cycle.
//!
//! `cargo bench -p kanegen-bench-kernels --bench kernel_speed`
//! (`-- --test` runs each case once: the CI smoke).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use kanegen_bench_kernels::{Motion, generic, rhs_multiply_adds, spin_up};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{DefaultAllocator, Dim, OVector, U1, allocator::Allocator};
use std::hint::black_box;
use std::time::Duration;

/// A fixed, small, deterministic state.
fn state<D: Dim>(d: D) -> OVector<f64, D>
where
    DefaultAllocator: Allocator<D>,
{
    let mut y = OVector::<f64, D>::zeros_generic(d, U1);
    let mut x = 0x2545_f491_u64;
    for v in y.iter_mut() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        *v = 1e-2 * ((x % 2000) as f64 / 1000.0 - 1.0);
    }
    y
}

/// `rhs` at times cycling through the spin-up (0 .. 20 s).
fn rhs_loop<S: FirstOrderSystem>(
    sys: &S,
    y: &OVector<f64, S::Dim>,
    dy: &mut OVector<f64, S::Dim>,
    t: &mut f64,
) where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    *t += 1e-3;
    if *t > 20.0 {
        *t = 0.0;
    }
    sys.rhs_inplace(black_box(*t), black_box(y), dy);
    black_box(&dy);
}

fn options() -> SolverOptions {
    let mut o = SolverOptions::with_method(Method::Dop853);
    o.rtol = 1e-8;
    o.atol = 1e-12;
    o
}

/// The solve benched: spin-up from rest, 0 .. 0.5 s, outputs every 0.02 s.
fn output_times() -> Vec<f64> {
    (0..=25).map(|k| f64::from(k) * 0.02).collect()
}

/// Allocation check, then the criterion benches of one system.
fn bench_system<S: FirstOrderSystem>(
    c: &mut Criterion,
    model: &str,
    n: usize,
    path: &str,
    sys: &S,
    multiply_adds: Option<usize>,
) where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    let y = state(sys.dim());
    let mut dy = y.clone();
    let mut t = 0.0;
    rhs_loop(sys, &y, &mut dy, &mut t);
    let info = allocation_counter::measure(|| {
        for _ in 0..1000 {
            rhs_loop(sys, &y, &mut dy, &mut t);
        }
    });
    assert_eq!(
        info.count_total, 0,
        "{model} n={n} {path}: the rhs loop allocated"
    );
    let y0 = OVector::<f64, S::Dim>::zeros_generic(sys.dim(), U1);
    let times = output_times();
    let o = options();
    let mut steps = 0;
    let solve_allocs = allocation_counter::measure(|| {
        let sol = solve(sys, 0.0, &y0, &times, &o).expect("solve");
        steps = sol.stats.steps;
        drop(black_box(sol));
    })
    .count_total;
    eprintln!(
        "kernel_speed: {model} n={n} {path}: N={} multiply-adds/rhs={} rhs allocations=0 solve: {steps} steps, {solve_allocs} allocations",
        sys.dim().value(),
        multiply_adds.map_or_else(|| "-".into(), |m| m.to_string())
    );
    let id = format!("{path}/N={}", sys.dim().value());
    c.benchmark_group(format!("rhs/{model}")).bench_function(
        BenchmarkId::new(id.clone(), n),
        |b| {
            b.iter(|| rhs_loop(sys, &y, &mut dy, &mut t));
        },
    );
    c.benchmark_group(format!("solve/{model}"))
        .sample_size(10)
        .bench_function(BenchmarkId::new(id, n), |b| {
            b.iter(|| black_box(solve(sys, 0.0, &y0, &times, &o).expect("solve")));
        });
}

macro_rules! case {
    ($c:expr, $model:literal, $n:literal, $module:ident, $full:ident, $spec:ident) => {{
        use kanegen_bench_kernels::$module as k;
        let m: Motion = spin_up;
        let spec = k::$spec::new(m);
        let full = k::$full::new(m);
        let fma = |name: &str, n: usize| Some(rhs_multiply_adds(k::SOURCE, name, n));
        bench_system(
            $c,
            $model,
            $n,
            "specialized",
            &spec,
            fma(stringify!($spec), k::$spec::<Motion>::STATE_DIM / 2),
        );
        bench_system(
            $c,
            $model,
            $n,
            "full",
            &full,
            fma(stringify!($full), k::$full::<Motion>::STATE_DIM / 2),
        );
        let derived = kanegen::derive_model($model).expect("derive").system;
        let g = generic(&derived, $n, m);
        bench_system($c, $model, $n, "generic", &g, None);
    }};
}

fn motion(c: &mut Criterion) {
    let mut t = 0.0f64;
    c.bench_function("motion/spin_up", |b| {
        b.iter(|| {
            t = (t + 1e-3) % 20.0;
            let mut m = [[0.0; 2]; 6];
            spin_up(black_box(t), &mut m);
            black_box(m)
        });
    });
}

fn cl(c: &mut Criterion) {
    case!(c, "cl", 1, cl_1, ClFull, ClSpinUp);
    case!(c, "cl", 2, cl_2, ClFull, ClSpinUp);
    case!(c, "cl", 3, cl_3, ClFull, ClSpinUp);
    case!(c, "cl", 4, cl_4, ClFull, ClSpinUp);
    case!(c, "cl", 5, cl_5, ClFull, ClSpinUp);
    case!(c, "cl", 6, cl_6, ClFull, ClSpinUp);
    case!(c, "cl", 7, cl_7, ClFull, ClSpinUp);
    case!(c, "cl", 8, cl_8, ClFull, ClSpinUp);
    case!(c, "cl", 9, cl_9, ClFull, ClSpinUp);
    case!(c, "cl", 10, cl_10, ClFull, ClSpinUp);
}

fn hdv(c: &mut Criterion) {
    case!(c, "hdv", 1, hdv_1, HdvFull, HdvSpinUp);
    case!(c, "hdv", 2, hdv_2, HdvFull, HdvSpinUp);
    case!(c, "hdv", 3, hdv_3, HdvFull, HdvSpinUp);
    case!(c, "hdv", 4, hdv_4, HdvFull, HdvSpinUp);
    case!(c, "hdv", 5, hdv_5, HdvFull, HdvSpinUp);
    case!(c, "hdv", 6, hdv_6, HdvFull, HdvSpinUp);
    case!(c, "hdv", 7, hdv_7, HdvFull, HdvSpinUp);
    case!(c, "hdv", 8, hdv_8, HdvFull, HdvSpinUp);
    case!(c, "hdv", 9, hdv_9, HdvFull, HdvSpinUp);
    case!(c, "hdv", 10, hdv_10, HdvFull, HdvSpinUp);
}

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_millis(600))
        .sample_size(20)
}

criterion_group! {
    name = benches;
    config = config();
    targets = motion, cl, hdv
}
criterion_main!(benches);
