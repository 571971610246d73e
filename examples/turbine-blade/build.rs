//! build.rs: generate a fixed-size kernel for the blade's spin-up.
use kanegen::Config;
use kanegen::scene::{SceneSpec, SignalClass};

fn main() {
    Config::new()
        .model("blade.kane")
        // one axial stretch mode, four in-plane bending modes, no out-of-plane
        .modes(&[("s", 1), ("u2", 4), ("u3", 0)])
        // only w3 moves; everything else is identically zero
        .scene(SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying))
        // beam properties baked into the kernel as literals (SI units)
        .constants(&[
            ("L", 10.0),
            ("R", 1.0),
            ("rho", 1.2),
            ("EA", 2.8e7),
            ("EIzz", 1.4e4),
            ("EIyy", 1.4e4),
        ])
        .out_name("blade")
        .compile_or_exit();
}
