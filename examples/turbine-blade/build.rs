//! build.rs: generate a fixed-size kernel for the blade's spin-up.
use kanegen::Config;

fn main() {
    Config::new()
        // model, mode counts, beam properties (baked as literals) and the
        // specialization (only w3 moves) all come from the scene file that
        // `kanegen simulate spin_up.toml` runs; the type is `BladeSpinUp`
        .scene_file("spin_up.toml")
        .out_name("blade")
        .compile_or_exit();
}
