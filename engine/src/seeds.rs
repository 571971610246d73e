//! The seed paper's scenes (physics.md section 5), shipped in
//! `examples/scenes/` and embedded here so that `kanegen reproduce` runs
//! from anywhere with no arguments.

/// One seed scene.
#[derive(Clone, Copy, Debug)]
pub struct Seed {
    /// File stem, used for output names.
    pub id: &'static str,
    /// The paper's example number and variant.
    pub number: &'static str,
    /// Short description of the motion.
    pub title: &'static str,
    /// The scene file's text.
    pub text: &'static str,
}

impl Seed {
    /// The path of the shipped scene file, relative to the workspace root.
    #[must_use]
    pub fn path(&self) -> String {
        format!("examples/scenes/{}.toml", self.id)
    }
}

/// The five scenes, spin-up in both variants, in the paper's order.
pub const SEEDS: [Seed; 6] = [
    Seed {
        id: "spin-up-ts240",
        number: "1a",
        title: "spin-up about a3, Ts = 240 s (the paper's text)",
        text: include_str!("../../examples/scenes/spin-up-ts240.toml"),
    },
    Seed {
        id: "spin-up-ts15",
        number: "1b",
        title: "spin-up about a3, Ts = 15 s (the literature's standard case)",
        text: include_str!("../../examples/scenes/spin-up-ts15.toml"),
    },
    Seed {
        id: "axial-rotation",
        number: "2",
        title: "rotation about the beam's axis, w1 = 3 rad/s",
        text: include_str!("../../examples/scenes/axial-rotation.toml"),
    },
    Seed {
        id: "axial-acceleration",
        number: "3",
        title: "constant axial acceleration, dv1 = 25 m/s^2",
        text: include_str!("../../examples/scenes/axial-acceleration.toml"),
    },
    Seed {
        id: "lateral-translation",
        number: "4",
        title: "lateral harmonic translation, v2 = 10 (1 - cos t)",
        text: include_str!("../../examples/scenes/lateral-translation.toml"),
    },
    Seed {
        id: "axial-harmonic",
        number: "5",
        title: "axial harmonic translation, v1 = 10 (1 - cos t)",
        text: include_str!("../../examples/scenes/axial-harmonic.toml"),
    },
];
