//! Kernels of free speeds (issue 14): `hub-beam` with one bending mode,
//! planar (s and u3 without modes), and the specialization of its scenes.

use kanegen::Config;
use kanegen::scene::{SceneSpec, SignalClass};

const HUB_BEAM: &str = include_str!("../../examples/models/hub-beam.kane");

const CONSTANTS: [(&str, f64); 7] = [
    ("L", 10.0),
    ("rho", 1.2),
    ("EA", 2.8e7),
    ("EIzz", 1.4e4),
    ("EIyy", 1.4e4),
    ("R", 0.5),
    ("J", 10.0),
];

fn config(scene: SceneSpec) -> Config {
    let mut c = Config::new();
    c.source(HUB_BEAM, "hub-beam.kane")
        .modes(&[("s", 0), ("u2", 1), ("u3", 0)])
        .scene(scene)
        .constants(&CONSTANTS)
        .header_version(false);
    c
}

fn slew() -> SceneSpec {
    SceneSpec::at_rest("slew")
        .free_speed("w3")
        .input("T", SignalClass::TimeVarying)
}

#[test]
fn planar_one_mode_kernel() {
    let g = config(slew()).generate().expect("generate");
    let k = &g.kernels[0];
    assert_eq!(k.state_dim, 4);
    assert_eq!(k.fields, [("u2".to_string(), 1), ("theta3".to_string(), 1)]);
    assert_eq!(k.outputs[..2], ["w3", "theta3"]);
    assert!(!k.time_invariant);
    assert_eq!(k.varying, ["T"]);
    let code = &g.files[0].1;
    // The tables: from `pub const MASS` to the constructor.
    let from = code.find("pub const MASS").expect("MASS");
    let to = code.find("/// A kernel driven by").expect("new");
    insta::assert_snapshot!(&code[from..to]);
}

#[test]
fn zero_torque_drops_the_torque_terms_but_keeps_the_hub() {
    let coast = SceneSpec::at_rest("coast")
        .free_speed("w3")
        .input("T", SignalClass::Zero);
    let (g, s) = (
        config(coast).generate().expect("coast"),
        config(slew()).generate().expect("slew"),
    );
    let (c, s_spec) = (&g.specialized[0], &s.specialized[0]);
    // w3 and theta3 stay states, the hub equation stays.
    assert_eq!(c.system.free_speeds.len(), 1);
    assert!(c.system.equations.iter().any(|e| e.field == "w3"));
    assert_eq!(g.kernels[0].state_dim, 4);
    // The torque's terms are dropped, with the reason.
    let t = 6u8; // w1 w2 w3 v1 v2 v3 T
    let has_t = |sp: &kanegen::specialize::Specialized| {
        sp.system.equations.iter().any(|e| {
            e.terms.iter().any(|term| {
                term.motion
                    .terms
                    .iter()
                    .any(|m| m.factors.iter().any(|(f, _)| f.signal == t))
            })
        })
    };
    assert!(has_t(s_spec));
    assert!(!has_t(c));
    assert!(
        c.dropped.iter().any(|d| d.why.contains("T is zero")),
        "{:#?}",
        c.dropped
    );
    assert!(g.kernels[0].varying.is_empty());
    // A free speed is never zero: the w3 terms survive in an at-rest scene
    // that does not declare it free either.
    let undeclared = config(SceneSpec::at_rest("bare")).generate().expect("bare");
    assert_eq!(undeclared.kernels[0].state_dim, 4);
    assert!(
        undeclared.specialized[0]
            .system
            .equations
            .iter()
            .any(|e| e.field == "w3")
    );
}

#[test]
fn free_outputs_can_be_wanted() {
    let g = config(slew().outputs(&["tip_u2", "w3", "theta3"]))
        .generate()
        .expect("generate");
    assert_eq!(g.kernels[0].outputs, ["w3", "theta3", "tip_u2"]);
}
