//! The generic right-hand side against the generated kernels, as ratios
//! robust to a busy machine: the three paths are timed in interleaved
//! rounds (the same spin-up times and state as `benches/kernel_speed.rs`),
//! and each path's figure is its fastest round, so that a round slowed by
//! another process does not count.
//!
//! `cargo run --release -p kanegen-bench-kernels --example rhs_ratio [ROUNDS]`
//!
//! Prints, per model and mode count, ns per call of the specialized,
//! unspecialized (`Full`) and generic right-hand sides and the generic's
//! ratio to each.

use kanegen_bench_kernels::{Motion, generic, spin_up};
use kanegen_runtime::system::FirstOrderSystem;
use nalgebra::{DefaultAllocator, Dim, OVector, U1, allocator::Allocator};
use std::hint::black_box;
use std::time::Instant;

/// Calls per round.
const CALLS: usize = 20_000;

/// The state of `benches/kernel_speed.rs`.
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

/// ns per call of one round, times cycling through the spin-up.
fn round<S: FirstOrderSystem>(sys: &S) -> f64
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    let y = state(sys.dim());
    let mut dy = y.clone();
    let mut t = 0.0;
    let start = Instant::now();
    for _ in 0..CALLS {
        t += 1e-3;
        if t > 20.0 {
            t = 0.0;
        }
        sys.rhs_inplace(black_box(t), black_box(&y), &mut dy);
        black_box(&dy);
    }
    start.elapsed().as_secs_f64() * 1e9 / CALLS as f64
}

macro_rules! case {
    ($model:literal, $n:literal, $module:ident, $full:ident, $spec:ident, $rounds:expr) => {{
        use kanegen_bench_kernels::$module as k;
        let m: Motion = spin_up;
        let spec = k::$spec::new(m);
        let full = k::$full::new(m);
        let derived = kanegen::derive_model($model).expect("derive").system;
        let g = generic(&derived, $n, m);
        let mut best = [f64::INFINITY; 3];
        for _ in 0..$rounds {
            best[0] = best[0].min(round(&spec));
            best[1] = best[1].min(round(&full));
            best[2] = best[2].min(round(&g));
        }
        println!(
            "{:<4} {:>2} modes: specialized {:>8.1} ns, full {:>8.1} ns, generic {:>8.1} ns; generic / specialized {:>5.2}, generic / full {:>5.2}",
            $model,
            $n,
            best[0],
            best[1],
            best[2],
            best[2] / best[0],
            best[2] / best[1]
        );
    }};
}

fn main() {
    let rounds: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(30);
    case!("hdv", 1, hdv_1, HdvFull, HdvSpinUp, rounds);
    case!("hdv", 3, hdv_3, HdvFull, HdvSpinUp, rounds);
    case!("hdv", 5, hdv_5, HdvFull, HdvSpinUp, rounds);
    case!("hdv", 10, hdv_10, HdvFull, HdvSpinUp, rounds);
    case!("cl", 1, cl_1, ClFull, ClSpinUp, rounds);
    case!("cl", 3, cl_3, ClFull, ClSpinUp, rounds);
    case!("cl", 5, cl_5, ClFull, ClSpinUp, rounds);
    case!("cl", 10, cl_10, ClFull, ClSpinUp, rounds);
}
