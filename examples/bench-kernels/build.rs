//! Generates, for both shipped models and `n = 1..=10` modes in every field,
//! the unspecialized kernel (`Full`) and the kernel specialized to the seed
//! spin-up (`SpinUp`: `w3` time-varying, at rest), with the seed paper's
//! beam baked in: exactly what a user's `build.rs` does.

use kanegen::Config;
use kanegen::scene::{SceneSpec, SignalClass};

/// The beam of the seed paper's Fig. 2.
const BEAM: [(&str, f64); 5] = [
    ("L", 10.0),
    ("rho", 1.2),
    ("EA", 2.8e7),
    ("EIzz", 1.4e4),
    ("EIyy", 1.4e4),
];

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    for model in ["cl", "hdv"] {
        for n in 1..=10 {
            Config::new()
                .model(model)
                .modes3(n, n, n)
                .scene(SceneSpec::full())
                .scene(SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying))
                .constants(&BEAM)
                .out_name(&format!("{model}_{n}"))
                .compile_or_exit();
        }
    }
}
