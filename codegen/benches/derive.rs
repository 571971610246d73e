//! Build-time cost of the derivation: parse, check, derive and linearize a
//! shipped model (what every `build.rs` pays once per model).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn derive(c: &mut Criterion) {
    for model in ["cl", "hdv"] {
        c.bench_function(&format!("derive {model} (3-D, parse to term table)"), |b| {
            b.iter(|| kanegen::derive_model(black_box(model)).map(|d| d.system.equations.len()));
        });
    }
}

criterion_group!(benches, derive);
criterion_main!(benches);
