//! Free rigid speeds: a hub driven by a torque (issue 14, the derivation).

use kanegen::audit::{Format, render};
use kanegen::derive_model_order;

fn hub_beam_path() -> String {
    format!("{}/../examples/models/hub-beam.kane", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn scratch() {
    let d = derive_model_order(&hub_beam_path(), 1).unwrap();
    println!("{}", render(&d, Format::Text));
    println!("{:?} {:?}", d.system.free_speeds, d.system.inputs);
}
