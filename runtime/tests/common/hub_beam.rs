//! The shipped free-hub model for the runtime's tests, and the same
//! description with its spin prescribed (shared by `free_speeds.rs` and
//! `free_frequencies.rs`).

use kanegen_runtime::ir::DerivedSystem;

pub const HUB_BEAM: &str = include_str!("../../../examples/models/hub-beam.kane");

/// `examples/models/hub-beam.kane`, derived.
pub fn hub_beam() -> DerivedSystem {
    kanegen::derive_source(HUB_BEAM, "hub-beam.kane")
        .unwrap()
        .system
}

/// The same description with `w3` prescribed (no free speed, rigid body
/// or torque): the prescribed-spin HDV model on a hub of radius `R`.
pub fn prescribed_spin() -> DerivedSystem {
    let mut src = String::new();
    let mut skip = false;
    for line in HUB_BEAM.lines() {
        let l = line.trim_start();
        if l.starts_with("rigid hub") {
            skip = true;
        }
        if skip {
            if l.starts_with('}') {
                skip = false;
            }
            continue;
        }
        if l.starts_with("free w3") || l.starts_with("torque T") {
            continue;
        }
        src.push_str(&line.replace("EIyy, J;", "EIyy;"));
        src.push('\n');
    }
    assert!(!src.contains("\nrigid ") && !src.contains("    free ") && !src.contains("\ntorque "));
    kanegen::derive_source(&src, "hub-beam-prescribed.kane")
        .unwrap()
        .system
}
