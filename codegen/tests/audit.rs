//! Snapshots of the derived equations: a change here is a change of
//! physics and must be reviewed (`cargo insta review`), never blessed blindly.

use kanegen::audit::{Format, diff, hand_differences, render};

fn derive(name: &str) -> kanegen::Derivation {
    kanegen::derive_model(name).unwrap_or_else(|e| panic!("{e}"))
}

fn fixture(name: &str) -> kanegen::Derivation {
    let path = format!("{}/tests/fixtures/{name}.kane", env!("CARGO_MANIFEST_DIR"));
    let src = std::fs::read_to_string(&path).unwrap();
    kanegen::derive_source(&src, &format!("tests/fixtures/{name}.kane"))
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn cl_audit_markdown() {
    insta::assert_snapshot!(render(&derive("cl"), Format::Markdown));
}

#[test]
fn hdv_audit_text() {
    insta::assert_snapshot!(render(&derive("hdv"), Format::Text));
}

#[test]
fn cl_versus_hdv_is_exactly_the_geometric_stiffness() {
    insta::assert_snapshot!(diff(&derive("cl"), &derive("hdv"), Format::Text));
}

#[test]
fn hub_offset_audit() {
    insta::assert_snapshot!(render(&fixture("hub_offset"), Format::Text));
}

#[test]
fn tip_mass_audit() {
    insta::assert_snapshot!(render(&fixture("tip_mass"), Format::Text));
}

#[test]
fn planar_audit() {
    insta::assert_snapshot!(render(&fixture("planar"), Format::Text));
}

/// New physics (issue 12): a tapered beam written with `x / (2*L)`; the
/// quotients of constants are coefficients (`x/L` prints as a fraction).
#[test]
fn tapered_audit() {
    insta::assert_snapshot!(render(&fixture("tapered"), Format::Text));
}

#[test]
fn tapered_audit_markdown() {
    insta::assert_snapshot!(render(&fixture("tapered"), Format::Markdown));
}

#[test]
fn hand_stated_partial_velocity_agrees() {
    let d = fixture("hdv_check_pv");
    assert!(
        hand_differences(&d).is_empty(),
        "{}",
        render(&d, Format::Text)
    );
}

#[test]
fn a_wrong_hand_derivation_is_reported_term_by_term() {
    // The CL partial velocity stated for the HDV model: it misses the
    // q-dependent axial part, which the audit must show.
    let src = kanegen::models::shipped("hdv").unwrap().replacen(
        "    strain_energy =",
        "    check partial_velocity(u2) = phi(u2, i) * a2;\n    strain_energy =",
        1,
    );
    let d = kanegen::derive_source(&src, "wrong.kane").unwrap();
    assert_eq!(
        hand_differences(&d),
        vec!["partial velocity of `u2`".to_string()]
    );
    let text = render(&d, Format::Text);
    let section = &text[text.find("Hand-stated").unwrap()..];
    insta::assert_snapshot!(section);
}

#[test]
fn json_is_the_term_table() {
    let d = derive("hdv");
    let json = render(&d, Format::Json);
    let back: kanegen::ir::DerivedSystem = serde_json::from_str(&json).unwrap();
    assert_eq!(back, d.system);
}

/// Issue 14 (dissipation): the HDV beam with a Kelvin-Voigt dissipation
/// function on u2 and u3. Its audit is the HDV one plus one damping term per
/// bending field, `eta EI int phi_i'' phi_j'' dx qdot_j`: exactly `eta`
/// times the bending stiffness term (stiffness-proportional damping).
#[test]
fn kelvin_voigt_audit_text() {
    let path = format!(
        "{}/../examples/models/kelvin-voigt.kane",
        env!("CARGO_MANIFEST_DIR")
    );
    let d = kanegen::derive_model(&path).unwrap_or_else(|e| panic!("{e}"));
    insta::assert_snapshot!(render(&d, Format::Text));
}
