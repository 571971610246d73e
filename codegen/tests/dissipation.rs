//! Issue 14 (dissipation): the `dissipation` item. Bad descriptions give
//! located diagnostics (file:line:col and a caret), pinned by snapshots; a
//! property test throws generated dissipations at the whole pipeline: never
//! a panic, and either damping terms (a constant factor times a rate) or a
//! located rejection.

use kanegen::ir::TermKind;
use proptest::prelude::*;

const KV: &str = include_str!("../../examples/models/kelvin-voigt.kane");

/// The Kelvin-Voigt model with its dissipation item replaced by `item`
/// (a whole item, or nothing).
fn kv_with(item: &str) -> String {
    let start = KV.find("    dissipation =").expect("dissipation item");
    let end = KV[start..].find(';').expect("`;`") + start + 1;
    format!("{}{item}{}", &KV[..start], &KV[end..])
}

/// The rendered rejection of a description (any phase), or a panic if it
/// derives.
fn rejected(src: &str) -> String {
    match kanegen::derive_source(src, "bad.kane") {
        Ok(_) => panic!("expected a rejection of:\n{src}"),
        Err(e) => e.to_string(),
    }
}

/// The line and column of the first occurrence of `needle` (1-based), for
/// checking where a diagnostic points.
fn line_col(src: &str, needle: &str) -> String {
    let at = src.find(needle).expect("needle");
    let line = src[..at].matches('\n').count() + 1;
    let col = at - src[..at].rfind('\n').map_or(0, |n| n + 1) + 1;
    format!("bad.kane:{line}:{col}")
}

#[test]
fn a_strain_energy_is_not_a_dissipation() {
    let src = kv_with("    dissipation = 1/2 * EA * d(s, x)^2;");
    let out = rejected(&src);
    assert!(
        out.contains(&line_col(&src, "1/2 * EA * d(s, x)^2;")),
        "{out}"
    );
    insta::assert_snapshot!(out);
}

#[test]
fn a_dissipation_given_twice() {
    let src = kv_with(
        "    dissipation = 1/2 * eta * EIzz * d(dt_A(u2), x, 2)^2;\n    \
         dissipation = 1/2 * eta * EIyy * d(dt_A(u3), x, 2)^2;",
    );
    let out = rejected(&src);
    assert!(
        out.contains(&line_col(&src, "dissipation = 1/2 * eta * EIyy")),
        "{out}"
    );
    insta::assert_snapshot!(out);
}

#[test]
fn a_vector_dissipation() {
    let src = kv_with("    dissipation = 1/2 * eta * dt_A(u);");
    let out = rejected(&src);
    assert!(out.contains("the dissipation must be a scalar"), "{out}");
    assert!(
        out.contains(&line_col(&src, "1/2 * eta * dt_A(u)")),
        "{out}"
    );
    insta::assert_snapshot!(out);
}

#[test]
fn a_dissipation_linear_in_the_rates() {
    let src = kv_with("    dissipation = eta * EIzz * d(dt_A(u2), x, 2);");
    let out = rejected(&src);
    assert!(out.contains("of degree 1"), "{out}");
    assert!(
        out.contains(&line_col(&src, "eta * EIzz * d(dt_A(u2)")),
        "{out}"
    );
    insta::assert_snapshot!(out);
}

#[test]
fn a_dissipation_with_a_coordinate_or_a_signal() {
    let coord = rejected(&kv_with(
        "    dissipation = 1/2 * eta * u2 * dt_A(u2) + 1/2 * eta * dt_A(u2)^2;",
    ));
    assert!(coord.contains("coordinate (not a rate)"), "{coord}");
    let signal = rejected(&kv_with("    dissipation = 1/2 * eta * w3 * dt_A(u2)^2;"));
    assert!(signal.contains("motion signal"), "{signal}");
    insta::assert_snapshot!(format!("{coord}\n{signal}"));
}

#[test]
fn a_rate_of_a_scalar_is_only_for_the_dissipation() {
    // Elsewhere `dt_A` still takes vectors only (pinned by the check
    // snapshots); in the dissipation it takes the rate of a field.
    let src = kv_with("    dissipation = 1/2 * eta * dot(dt_A(u), dt_A(u));");
    let d = kanegen::derive_source(&src, "kv.kane").unwrap_or_else(|e| panic!("{e}"));
    let damping = d
        .system
        .equations
        .iter()
        .flat_map(|e| &e.terms)
        .filter(|t| t.kind == TermKind::Damping)
        .count();
    // A viscous drag on the displacement rate: damping in every field.
    assert!(damping >= 3, "{damping} damping terms");
}

#[test]
fn the_kelvin_voigt_model_has_damping_proportional_to_the_bending_stiffness() {
    let d = kanegen::derive_source(KV, "kv.kane").unwrap_or_else(|e| panic!("{e}"));
    for eq in &d.system.equations {
        let damping: Vec<_> = eq
            .terms
            .iter()
            .filter(|t| t.kind == TermKind::Damping)
            .collect();
        let stiffness: Vec<_> = eq
            .terms
            .iter()
            .filter(|t| {
                t.kind == TermKind::Stiffness
                    && t.coordinate.as_ref().is_some_and(|c| c.field != "s")
            })
            .collect();
        if eq.field == "s" {
            assert!(damping.is_empty());
            continue;
        }
        assert_eq!(damping.len(), 1, "{}", eq.field);
        assert_eq!(stiffness.len(), 1, "{}", eq.field);
        // Same modes and derivatives; the weight is `eta` times the
        // stiffness's.
        let (dk, sk) = (&damping[0].kernel.integrand, &stiffness[0].kernel.integrand);
        assert_eq!(dk.modes, sk.modes);
        let mut with_eta = sk.weight.terms[0].constants.clone();
        with_eta.push(("eta".to_string(), 1));
        with_eta.sort();
        assert_eq!(dk.weight.terms[0].constants, with_eta);
        assert_eq!(damping[0].motion, stiffness[0].motion);
    }
}

fn rate() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("dt_A(u2)".to_string()),
        Just("d(dt_A(u2), x)".to_string()),
        Just("d(dt_A(u3), x, 2)".to_string()),
        Just("dt_A(s)".to_string()),
        Just("u2".to_string()),
        Just("d(u3, x, 2)".to_string()),
        Just("w3".to_string()),
        Just("eta".to_string()),
        Just("x".to_string()),
        Just("dt_A(u)".to_string()),
        Just("a1".to_string()),
    ]
}

fn expr() -> impl Strategy<Value = String> {
    let leaf = rate();
    leaf.prop_recursive(3, 12, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("({a}) * ({b})")),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("{a} + {b}")),
            inner.clone().prop_map(|a| format!("({a})^2")),
            inner.clone().prop_map(|a| format!("dt_A({a})")),
            inner.prop_map(|a| format!("d({a}, x)")),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    /// Any dissipation: no panic; derived, it gives only damping terms (and
    /// the HDV terms); rejected, the message points into the file.
    #[test]
    fn generated_dissipations_are_damping_or_located_errors(e in expr()) {
        let src = kv_with(&format!("    dissipation = {e};"));
        let hdv = kanegen::derive_source(&kv_with(""), "kv.kane").expect("no dissipation");
        match kanegen::derive_source(&src, "gen.kane") {
            Ok(d) => {
                for (a, b) in d.system.equations.iter().zip(&hdv.system.equations) {
                    let extra: Vec<_> = a.terms.iter().filter(|t| !b.terms.contains(t)).collect();
                    for t in extra {
                        prop_assert_eq!(t.kind, TermKind::Damping, "{}", e);
                    }
                }
            }
            Err(err) => {
                let text = err.to_string();
                prop_assert!(text.contains("gen.kane:"), "unlocated: {}", text);
            }
        }
    }
}
