//! Export a scene's specialized system to other tools: plain C
//! ([`c`]), an FMI 2.0 FMU built from that C ([`fmu`]), and state-space
//! matrices ([`state_space`]).
//!
//! Every exporter starts from the same place as `kanegen simulate`: the
//! scene's system, specialized to the scene (fields nothing excites, terms
//! the scene's motion zeroes and outputs it does not want are left out).

pub mod c;
pub mod fmu;
pub mod state_space;

use kanegen::scene_file::{Scene, Signal};
use kanegen_runtime::generic::CoordinateBlock;

/// The names of the state `x = [q; qdot]` of a system with this coordinate
/// layout ([`kanegen::emit_c::state_names`], the one naming every exporter
/// uses).
#[must_use]
pub fn state_names(layout: &[CoordinateBlock]) -> Vec<String> {
    kanegen::emit_c::state_names(layout.iter().map(|b| (b.field.as_str(), b.count)))
}

/// The scene's inputs: its signals of kind `"input"`, as positions in the
/// model's signal list `signals` (the order of `DerivedSystem::signals`)
/// with their names, in that order.
#[must_use]
pub fn input_signals(scene: &Scene, signals: &[String]) -> Vec<(usize, String)> {
    signals
        .iter()
        .enumerate()
        .filter(|(_, name)| matches!(scene.signal(name), Signal::Input))
        .map(|(k, name)| (k, name.clone()))
        .collect()
}

/// The names of the input vector `u` for these input signals (positions in
/// the model's signal list `signals`, as [`input_signals`] gives them):
/// [`kanegen::emit_c::input_names`].
#[must_use]
pub fn input_names(signals: &[String], inputs: &[(usize, String)]) -> Vec<String> {
    let positions: Vec<usize> = inputs.iter().map(|(k, _)| *k).collect();
    kanegen::emit_c::input_names(signals, &positions)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_names_list_q_then_rates() {
        let layout = [
            CoordinateBlock {
                field: "s".into(),
                offset: 0,
                count: 1,
            },
            CoordinateBlock {
                field: "u2".into(),
                offset: 1,
                count: 2,
            },
        ];
        assert_eq!(
            state_names(&layout),
            [
                "s[0]",
                "u2[0]",
                "u2[1]",
                "der(s[0])",
                "der(u2[0])",
                "der(u2[1])"
            ]
        );
        assert_eq!(
            input_names(&["w1", "w2", "w3"].map(String::from), &[(2, "w3".into())]),
            ["w3".to_string(), "dw3".to_string()]
        );
    }
}
