//! Repeatable instruction counts of the generated right-hand side, for
//! `valgrind --tool=callgrind` (which counts instructions, not seconds, so
//! the figure does not depend on what else the machine is doing).
//!
//! `callgrind_rhs KERNEL CALLS` evaluates `rhs_inplace` CALLS times (and
//! `motion` evaluates only the spin-up motion). Run it at two call counts;
//! the difference of the totals divided by the difference of the counts is
//! the cost of one call without setup. See docs/benchmarks.md.
//!
//! `hdv_M_generic` (M = 1, 3, 5, 10) runs the generic path's right-hand
//! side with M modes per field, `hdv_1`/`hdv_1_full` the generated ones.

use kanegen_bench_kernels::{Motion, generic, rhs_multiply_adds, spin_up};
use kanegen_runtime::nalgebra::{DVector, SVector};
use kanegen_runtime::system::FirstOrderSystem;
use std::hint::black_box;

fn run<const N: usize, S>(sys: &S, calls: usize) -> f64
where
    S: FirstOrderSystem<Dim = kanegen_runtime::nalgebra::Const<N>>,
{
    let mut y = SVector::<f64, N>::from_fn(|i, _| 1e-3 * (i as f64 + 1.0));
    let mut dy = SVector::<f64, N>::zeros();
    let mut t = 0.0;
    for _ in 0..calls {
        t += 1e-3;
        sys.rhs_inplace(black_box(t), black_box(&y), &mut dy);
        y[0] += black_box(dy[0]) * 1e-9;
    }
    dy.sum()
}

/// The generic path (HDV, `modes` per field, the same spin-up).
fn run_generic(modes: usize, calls: usize) -> f64 {
    let derived = kanegen::derive_model("hdv").expect("derive").system;
    let m: Motion = spin_up;
    let sys = generic(&derived, modes, m);
    let n = 2 * sys.coordinate_count();
    let (macs, monomials) = sys.rhs_cost();
    eprintln!(
        "hdv generic, {modes} modes: N = {n}, {monomials} motion monomials, multiply-adds per call with all nonzero = {macs}"
    );
    let mut y = DVector::<f64>::from_fn(n, |i, _| 1e-3 * (i as f64 + 1.0));
    let mut dy = DVector::<f64>::zeros(n);
    let mut t = 0.0;
    for _ in 0..calls {
        t += 1e-3;
        sys.rhs_inplace(black_box(t), black_box(&y), &mut dy);
        y[0] += black_box(dy[0]) * 1e-9;
    }
    dy.sum()
}

macro_rules! kernel {
    ($module:ident, $ty:ident, $calls:expr) => {{
        use kanegen_bench_kernels::$module as k;
        let m: Motion = spin_up;
        let sys = k::$ty::new(m);
        const N: usize = k::$ty::<Motion>::STATE_DIM;
        let macs = rhs_multiply_adds(k::SOURCE, stringify!($ty), N / 2);
        eprintln!(
            "{} {}: N = {N}, multiply-adds per call = {macs}",
            stringify!($module),
            stringify!($ty)
        );
        run::<N, _>(&sys, $calls)
    }};
}

fn main() {
    let mut args = std::env::args().skip(1);
    let which = args.next().unwrap_or_else(|| "hdv_5".into());
    let calls: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let r = match which.as_str() {
        "motion" => (0..calls)
            .map(|k| {
                let mut m = [[0.0; 2]; 6];
                spin_up(black_box(k as f64 * 1e-3), &mut m);
                m[2][0]
            })
            .sum(),
        "hdv_1" => kernel!(hdv_1, HdvSpinUp, calls),
        "hdv_1_full" => kernel!(hdv_1, HdvFull, calls),
        "hdv_1_generic" => run_generic(1, calls),
        "hdv_3_generic" => run_generic(3, calls),
        "hdv_5_generic" => run_generic(5, calls),
        "hdv_10_generic" => run_generic(10, calls),
        "hdv_3" => kernel!(hdv_3, HdvSpinUp, calls),
        "hdv_5" => kernel!(hdv_5, HdvSpinUp, calls),
        "hdv_10" => kernel!(hdv_10, HdvSpinUp, calls),
        "hdv_10_full" => kernel!(hdv_10, HdvFull, calls),
        other => {
            eprintln!(
                "unknown kernel {other}: expected motion, hdv_1, hdv_1_full, hdv_3, hdv_5, hdv_10, hdv_10_full, hdv_M_generic (M = 1, 3, 5, 10)"
            );
            std::process::exit(2);
        }
    };
    println!("{r}");
}
