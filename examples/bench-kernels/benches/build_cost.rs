//! Build-time cost per model: derivation (parse to term table), and
//! derivation plus generation of the five seed scenes and the unspecialized
//! kernel with modes (2, 3, 3), as a `build.rs` does it
//! (`Config::generate`, which writes nothing).
//!
//! `cargo bench -p kanegen-bench-kernels --bench build_cost`

use criterion::{Criterion, criterion_group, criterion_main};
use kanegen::Config;
use kanegen::scene::{SceneSpec, seed_scenes};
use kanegen_bench_kernels::BEAM;
use std::hint::black_box;
use std::time::Duration;

fn build_cost(c: &mut Criterion) {
    let mut g = c.benchmark_group("build");
    g.sample_size(10);
    for model in ["cl", "hdv"] {
        g.bench_function(format!("derive/{model}"), |b| {
            b.iter(|| kanegen::derive_model(black_box(model)).map(|d| d.system.equations.len()));
        });
        g.bench_function(
            format!("derive+generate 5 seeds + full (2,3,3)/{model}"),
            |b| {
                b.iter(|| {
                    let mut scenes = vec![SceneSpec::full()];
                    scenes.extend(seed_scenes());
                    Config::new()
                        .model(black_box(model))
                        .modes3(2, 3, 3)
                        .scenes(scenes)
                        .constants(&BEAM)
                        .out_name("bench")
                        .generate()
                        .map(|g| g.files[0].1.len())
                        .expect("generate")
                });
            },
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(2));
    targets = build_cost
}
criterion_main!(benches);
