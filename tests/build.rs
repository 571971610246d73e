//! Generates the kernels the integration tests check, exactly as a user's
//! build script would: both shipped models, the five seed scenes of the
//! paper plus the unspecialized one, with baked beam properties; and a few
//! variants with run-time beam properties or run-time constant signals; and
//! kernels of `hdv` derived to order 3 (products of coordinates).

use kanegen::Config;
use kanegen::scene::{SceneSpec, SignalClass, seed_scenes};

/// The beam of the seed paper's Fig. 2 (physics.md section 5).
const BEAM: [(&str, f64); 5] = [
    ("L", 10.0),
    ("rho", 1.2),
    ("EA", 2.8e7),
    ("EIzz", 1.4e4),
    ("EIyy", 1.4e4),
];

fn scenes() -> Vec<SceneSpec> {
    let mut s = vec![SceneSpec::full()];
    s.extend(seed_scenes());
    s
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    for model in ["cl", "hdv"] {
        // Baked beam properties, modes (2, 3, 3).
        Config::new()
            .model(model)
            .modes3(2, 3, 3)
            .scenes(scenes())
            .constants(&BEAM)
            .out_name(&format!("{model}_kernels"))
            .compile_or_exit();
        // Run-time beam properties, and run-time constant signals.
        Config::new()
            .model(model)
            .modes3(1, 2, 2)
            .scene(SceneSpec::full())
            .scene(
                SceneSpec::at_rest("axial_rotation")
                    .signal("w1", SignalClass::Constant(None))
                    .initially_nonzero(&["u2"]),
            )
            .runtime_constants()
            .out_name(&format!("{model}_runtime"))
            .compile_or_exit();
        // Larger mode counts, for the benches.
        for (mu1, mu2, mu3) in [(4, 6, 6), (8, 10, 10)] {
            Config::new()
                .model(model)
                .modes3(mu1, mu2, mu3)
                .scene(SceneSpec::full())
                .scene(SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying))
                .constants(&BEAM)
                .out_name(&format!("{model}_bench_{mu1}_{mu2}_{mu3}"))
                .compile_or_exit();
        }
        Config::new()
            .model(model)
            .modes3(2, 2, 2)
            .scene(
                SceneSpec::at_rest("axial_rotation")
                    .signal("w1", SignalClass::Constant(None))
                    .initially_nonzero(&["u2"]),
            )
            .scene(
                SceneSpec::at_rest("axial_acceleration")
                    .signal("v1", SignalClass::ConstantRate(None))
                    .initially_nonzero(&["u2"]),
            )
            .scene(
                SceneSpec::at_rest("spin_up_tip")
                    .signal("w3", SignalClass::TimeVarying)
                    .signal("v1", SignalClass::Constant(None))
                    .outputs(&["tip_u2"]),
            )
            .constants(&BEAM)
            .out_name(&format!("{model}_params"))
            .compile_or_exit();
    }
    // Modal damping (a scene's [damping]) in a baked kernel, modes (0, 3, 0).
    Config::new()
        .model("hdv")
        .modes3(0, 3, 0)
        .scene(
            SceneSpec::at_rest("damped")
                .initially_nonzero(&["u2"])
                .damping("u2", 0.02),
        )
        .constants(&BEAM)
        .out_name("hdv_damped")
        .compile_or_exit();
    // Order 3 (products of coordinates, docs/higher-order.md), modes
    // (2, 3, 0): under lateral translation `s` is excited only through the
    // u2 products (at order 1 it is dropped); spin-up forces both fields.
    Config::new()
        .model("hdv")
        .order(3)
        .modes3(2, 3, 0)
        .scene(SceneSpec::at_rest("lateral_translation").signal("v2", SignalClass::TimeVarying))
        .scene(SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying))
        .constants(&BEAM)
        .out_name("hdv3_kernels")
        .compile_or_exit();
    // Free speeds (issue 14): hub-beam's free hub spin w3 driven by the
    // input torque T, modes (s, u2, u3) = (1, 2, 0). `slew`: T varies, the
    // frame's other motion is zero; `coast`: T is zero, w3 is still a state
    // (its equation and every w3 term are kept); `full`: everything varies.
    Config::new()
        .model(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/models/hub-beam.kane"
        ))
        .modes(&[("s", 1), ("u2", 2), ("u3", 0)])
        .scene(
            SceneSpec::at_rest("slew")
                .free_speed("w3")
                .input("T", SignalClass::TimeVarying),
        )
        .scene(
            SceneSpec::at_rest("coast")
                .free_speed("w3")
                .input("T", SignalClass::Zero),
        )
        .scene(SceneSpec::full())
        .constants(&[
            ("L", 10.0),
            ("rho", 1.2),
            ("EA", 2.8e7),
            ("EIzz", 1.4e4),
            ("EIyy", 1.4e4),
            ("R", 0.5),
            ("J", 10.0),
        ])
        .out_name("hub_kernels")
        .compile_or_exit();
    // Orders 1 and 3 at 5 modes per field, every signal moving (all three
    // fields kept), for the benches.
    for order in [1, 3] {
        Config::new()
            .model("hdv")
            .order(order)
            .modes3(5, 5, 5)
            .scene(SceneSpec::full())
            .constants(&BEAM)
            .out_name(&format!("hdv{order}_bench_5_5_5"))
            .compile_or_exit();
    }
}
