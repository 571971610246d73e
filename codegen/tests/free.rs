//! Issue 14 (free rigid degrees of freedom, the derivation): a hub whose
//! spin `w3` is a generalized speed, driven by an input torque.
//!
//! - the hub equation of `examples/models/hub-beam.kane` at order 1 against
//!   the hand derivation of physics.md section 7 (kernels evaluated with
//!   polynomial modes against closed-form integrals);
//! - its elastic equations against the prescribed-spin model, term by term;
//! - the audit's free equation and coupling (snapshot);
//! - located errors for every bad construct, and a property test throwing
//!   generated free-speed, rigid-body and load items at the pipeline.
//!
//! The numerical Kane check of the free equation (full inertia dyadic,
//! offset mass centre, torque and tip force, orders 1 and 3) is in
//! `kane_numeric.rs`.

use kanegen::audit::{Format, render};
use kanegen::ir::{Domain, EquationFamily, Index, Integrand, SignalRef, Term, TermKind};
use kanegen_runtime::assemble::{KernelContext, kernel_tensor};
use kanegen_runtime::modes::family_by_name;
use proptest::prelude::*;
use std::collections::BTreeMap;

const HUB_BEAM: &str = include_str!("../../examples/models/hub-beam.kane");
const HDV: &str = include_str!("../models/hdv.kane");

fn hub_beam(order: u8) -> kanegen::Derivation {
    kanegen::derive_source_order(HUB_BEAM, "hub-beam.kane", order).unwrap_or_else(|e| panic!("{e}"))
}

/// The prescribed-spin model: hdv.kane on a hub of radius R (w3 a signal).
fn prescribed(order: u8) -> kanegen::Derivation {
    let src = HDV
        .replace("position r = x * a1;", "position r = (R + x) * a1;")
        .replace(
            "constants L, rho, EA, EIzz, EIyy;",
            "constants L, R, rho, EA, EIzz, EIyy;",
        );
    kanegen::derive_source_order(&src, "hdv-hub.kane", order).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn hub_beam_contract() {
    let d = hub_beam(1);
    let s = &d.system;
    assert_eq!(s.constants, ["L", "R", "rho", "EA", "EIzz", "EIyy", "J"]);
    assert_eq!(s.signals, ["w1", "w2", "w3", "v1", "v2", "v3", "T"]);
    assert_eq!(s.inputs, [6]);
    assert_eq!(s.free_speeds.len(), 1);
    assert_eq!(s.free_speeds[0].signal, 2);
    assert_eq!(s.free_speeds[0].angle, "theta3");
    let fams: Vec<&str> = s.equations.iter().map(|e| e.field.as_str()).collect();
    assert_eq!(fams, ["s", "u2", "u3", "w3"]);
    assert_eq!(s.free_equation(0).map(|e| e.field.as_str()), Some("w3"));
    // One row: no kernel of the free equation carries the row index.
    fn has_i(it: &Integrand) -> bool {
        it.modes.iter().any(|m| m.index == Index::I) || it.nested.iter().any(has_i)
    }
    for order in [1, 3] {
        let d = hub_beam(order);
        let w3 = d.system.free_equation(0).unwrap();
        assert!(!w3.terms.is_empty());
        assert!(w3.terms.iter().all(|t| !has_i(&t.kernel.integrand)));
    }
    // The JSON form round-trips, and a model without free speeds has no
    // new keys.
    let json = serde_json::to_string(s).unwrap();
    assert!(json.contains("\"free_speeds\"") && json.contains("\"inputs\""));
    let back: kanegen::ir::DerivedSystem = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, s);
    let hdv = serde_json::to_string(&prescribed(1).system).unwrap();
    assert!(!hdv.contains("free_speeds") && !hdv.contains("inputs"));
}

/// A term's kernel, evaluated with `n` polynomial modes per field.
fn values(d: &kanegen::Derivation, t: &Term, n: usize, consts: &BTreeMap<String, f64>) -> Vec<f64> {
    let poly = family_by_name("polynomial").unwrap();
    let mut ctx = KernelContext::new(&d.system, consts.clone()).unwrap();
    for f in &d.system.fields {
        ctx.add_field(f.name.clone(), poly.as_ref(), n);
    }
    let names: Vec<&str> = t.factors().map(|c| c.field.as_str()).collect();
    let k = kernel_tensor(&t.kernel, None, &names, &ctx).unwrap();
    let cols = if names.is_empty() { 1 } else { n };
    (0..cols).map(|j| k.get([0, j, 0, 0])).collect()
}

/// The motion coefficient of the monomial with exactly these factors.
fn coefficient(t: &Term, factors: &[(u8, u8)]) -> f64 {
    let want: Vec<(SignalRef, u32)> = factors
        .iter()
        .map(|&(signal, derivative)| (SignalRef { signal, derivative }, 1))
        .collect();
    t.motion
        .terms
        .iter()
        .filter(|m| m.factors == want)
        .map(|m| m.coeff.to_f64())
        .sum()
}

/// physics.md section 7, linear part:
/// `(J + rho int_0^L (R + x)^2 dx) dw3 + rho int_0^L (R + x) u2_tt dx = T`,
/// and, from the angular momentum `H = J w3 + int rho [w3 ((R + x + u1)^2 +
/// u2^2) + (R + x + u1) u2_t - u2 u1_t]` to first order in the
/// deformation (u1 = s at first order), the couplings with the stretch
/// `2 dw3 int rho (R + x) s + 2 w3 int rho (R + x) s_t`. With polynomial
/// modes `phi_j = (x/L)^(j+2)`, `int (R + x) phi_j = R L/(j+3) + L^2/(j+4)`.
#[test]
fn the_hub_equation_at_order_1_is_the_hand_derivation() {
    let d = hub_beam(1);
    let (l, r, rho, j) = (2.0, 0.7, 1.3, 5.0);
    let consts: BTreeMap<String, f64> = [
        ("L", l),
        ("R", r),
        ("rho", rho),
        ("EA", 1.0),
        ("EIzz", 1.0),
        ("EIyy", 1.0),
        ("J", j),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let n = 3;
    let eq = d.system.free_equation(0).unwrap();
    let first_moment = |jj: usize| rho * (r * l / (jj + 3) as f64 + l * l / (jj + 4) as f64);
    let (dw3, w3, t_in) = ((2, 1), (2, 0), (6, 0));
    // The rigid-body inertia: the forcing terms in dw3 alone, moved back
    // to the left-hand side.
    let mut inertia = 0.0;
    let mut torque = 0.0;
    for t in eq.terms.iter().filter(|t| t.kind == TermKind::Forcing) {
        let k = values(&d, t, n, &consts)[0];
        inertia -= coefficient(t, &[dw3]) * k;
        torque += coefficient(t, &[t_in]) * k;
    }
    let hand = j + rho * ((r + l).powi(3) - r.powi(3)) / 3.0;
    assert!((inertia - hand).abs() < 1e-12 * hand, "{inertia} vs {hand}");
    assert!(
        (torque - 1.0).abs() < 1e-15,
        "the torque enters as T: {torque}"
    );
    // The elastic inertia coupling: one mass term, qdd_u2, constant motion.
    let mass: Vec<&Term> = eq
        .terms
        .iter()
        .filter(|t| t.kind == TermKind::Mass)
        .collect();
    assert_eq!(mass.len(), 1);
    let c = mass[0].coordinate.as_ref().unwrap();
    assert_eq!((c.field.as_str(), c.order), ("u2", 2));
    assert!(mass[0].motion.is_constant());
    let k = values(&d, mass[0], n, &consts);
    for (jj, kj) in k.iter().enumerate() {
        let h = first_moment(jj);
        assert!((kj - h).abs() < 1e-12 * h, "mode {jj}: {kj} vs {h}");
    }
    // The stretch couplings (states times coordinates).
    let on = |field: &str, order: u8| -> Vec<&Term> {
        eq.terms
            .iter()
            .filter(|t| {
                t.coordinate
                    .as_ref()
                    .is_some_and(|c| c.field == field && c.order == order)
            })
            .collect()
    };
    let sum = |terms: Vec<&Term>, f: (u8, u8)| -> Vec<f64> {
        let mut out = vec![0.0; n];
        for t in terms {
            let c = coefficient(t, &[f]);
            for (o, k) in out.iter_mut().zip(values(&d, t, n, &consts)) {
                *o += c * k;
            }
        }
        out
    };
    for (got, f) in [
        (sum(on("s", 1), w3), "w3 qd_s"),
        (sum(on("s", 0), dw3), "dw3 q_s"),
    ] {
        for (jj, g) in got.iter().enumerate() {
            let h = 2.0 * first_moment(jj);
            assert!((g - h).abs() < 1e-12 * h, "{f}, mode {jj}: {g} vs {h}");
        }
    }
    // Every other term of the planar problem vanishes when only w3, dw3, T
    // and the coordinates are nonzero: only these monomials are in the
    // equation at w1 = w2 = v = dv = dw1 = dw2 = 0.
    let planar = |t: &Term| {
        t.motion.terms.iter().any(|m| {
            m.factors
                .iter()
                .all(|(s, _)| s.signal == 2 || s.signal == 6)
        })
    };
    let kept: Vec<String> = eq
        .terms
        .iter()
        .filter(|t| planar(t))
        .map(|t| {
            format!(
                "{:?} {:?}",
                t.kind,
                t.coordinate.as_ref().map(|c| (&c.field, c.order))
            )
        })
        .collect();
    assert_eq!(
        kept,
        [
            "Mass Some((\"u2\", 2))",
            "Gyroscopic Some((\"s\", 1))",
            "StiffnessCorrection Some((\"s\", 0))",
            "Forcing None",
            "Forcing None",
            "Forcing None",
        ],
        "{kept:#?}"
    );
}

/// The elastic equations are those of the prescribed-spin model, term by
/// term (w3 stays a signal of the motion polynomials): at orders 1 and 3.
#[test]
fn the_elastic_equations_are_those_of_the_prescribed_spin_model() {
    for order in [1, 3] {
        let free = hub_beam(order);
        let given = prescribed(order);
        let elastic: Vec<&EquationFamily> = free.system.equations.iter().take(3).collect();
        let expected: Vec<&EquationFamily> = given.system.equations.iter().collect();
        assert_eq!(elastic, expected, "order {order}");
        assert_eq!(free.system.signals[..6], given.system.signals[..]);
        assert_eq!(free.system.outputs, given.system.outputs);
        assert_eq!(free.system.fields, given.system.fields);
    }
}

/// The part of the audit that free speeds add: the speed's partial
/// velocity, its equation and the coupling of the field equations.
#[test]
fn hub_beam_audit_free_part() {
    let text = render(&hub_beam(1), Format::Text);
    let pv = text
        .lines()
        .skip_while(|l| !l.starts_with("dvP/dw3"))
        .take(2)
        .collect::<Vec<_>>()
        .join("\n");
    let eq = &text[text.find("Equation of the free speed").unwrap()..];
    insta::assert_snapshot!(format!("{pv}\n\n{eq}"));
}

#[test]
fn refused_downstream() {
    let d = hub_beam(1);
    let scene = kanegen::scene::seed_scenes().into_iter().next().unwrap();
    let modes: Vec<(String, usize)> = d
        .system
        .fields
        .iter()
        .map(|f| (f.name.clone(), 2))
        .collect();
    // Specialization accepts free speeds (codegen/tests/emit_free.rs): the
    // free speed's equation is kept.
    let sp = kanegen::specialize::specialize(&d.system, &scene, &modes).expect("specialize");
    assert!(sp.system.equations.iter().any(|e| e.field == "w3"));
    let params = kanegen_runtime::generic::Parameters::default();
    let motion = |_t: f64, _v: &mut [[f64; 2]]| {};
    let e = kanegen_runtime::generic::GenericSystem::new(&d.system, &params, motion)
        .err()
        .unwrap();
    // The generic evaluator runs free speeds (runtime/tests/free_speeds.rs):
    // what fails here is the missing mode counts, not the free speed.
    assert!(
        !e.to_string().contains("free speeds are not supported"),
        "{e}"
    );
}

// ---------------------------------------------------------------------------
// Located errors

fn rejected(src: &str) -> String {
    match kanegen::derive_source(src, "bad.kane") {
        Ok(_) => panic!("expected a rejection of:\n{src}"),
        Err(e) => e.to_string(),
    }
}

/// Where the last occurrence of `needle` starts (the changed text comes
/// after the header's comments that may mention the same words).
fn line_col(src: &str, needle: &str) -> String {
    let at = src.rfind(needle).expect("needle");
    let line = src[..at].matches('\n').count() + 1;
    let col = at - src[..at].rfind('\n').map_or(0, |n| n + 1) + 1;
    format!("bad.kane:{line}:{col}")
}

/// `hub-beam.kane` with `from` replaced by `to`; the error must point at
/// `at` (in the changed text).
fn bad(name: &str, from: &str, to: &str, at: &str) {
    assert!(HUB_BEAM.contains(from), "{from}");
    let src = HUB_BEAM.replacen(from, to, 1);
    let out = rejected(&src);
    assert!(
        out.contains(&line_col(&src, at)),
        "{name}: expected at `{at}`:\n{out}"
    );
    insta::assert_snapshot!(name, out);
}

#[test]
fn bad_free_speeds() {
    bad(
        "free_unknown_component",
        "free w3 angle theta3;",
        "free w4 angle theta3;",
        "w4 angle",
    );
    bad(
        "free_twice",
        "free w3 angle theta3;",
        "free w3 angle theta3;\n    free w3 angle phi3;",
        "w3 angle phi3",
    );
    bad(
        "free_wrong_coordinate_kind",
        "free w3 angle theta3;",
        "free v1 angle theta3;",
        "angle theta3;",
    );
    bad(
        "free_missing_coordinate_kind",
        "free w3 angle theta3;",
        "free w3 theta3;",
        "theta3;",
    );
    bad(
        "free_speed_also_an_input",
        "torque T about a3 on hub;",
        "torque w3 about a3 on hub;",
        "w3 about",
    );
    bad(
        "free_coordinate_used_in_an_expression",
        "density rho;",
        "density rho * theta3;",
        "theta3;\n",
    );
}

#[test]
fn bad_rigid_bodies() {
    bad(
        "rigid_unknown_frame",
        "rigid hub in A {",
        "rigid hub in B {",
        "B {",
    );
    bad(
        "rigid_unknown_axis",
        "inertia J about a3;",
        "inertia J about a4;",
        "a4;",
    );
    bad(
        "rigid_missing_about",
        "inertia J about a3;",
        "inertia J a3;",
        "a3;\n}",
    );
    bad(
        "rigid_dyadic_of_two",
        "inertia J about a3;",
        "inertia = (J, J);",
        "(J, J)",
    );
    bad(
        "rigid_inertia_of_a_field",
        "inertia J about a3;",
        "inertia J * x about a3;",
        "x about",
    );
}

#[test]
fn bad_loads() {
    bad(
        "load_on_a_missing_body",
        "torque T about a3 on hub;",
        "torque T about a3 on hubb;",
        "hubb;",
    );
    bad(
        "load_torque_on_the_beam",
        "torque T about a3 on hub;",
        "torque T about a3 on beam;",
        "beam;",
    );
    bad(
        "load_unknown_axis",
        "torque T about a3 on hub;",
        "torque T about b3 on hub;",
        "b3 on",
    );
    bad(
        "load_input_clashes_with_a_constant",
        "torque T about a3 on hub;",
        "torque J about a3 on hub;",
        "J about a3 on",
    );
    bad(
        "load_input_clashes_with_a_signal",
        "torque T about a3 on hub;",
        "torque v1 about a3 on hub;",
        "v1 about",
    );
    bad(
        "load_force_unknown_axis",
        "    velocity auto;",
        "    velocity auto;\n    force F at L along a5;",
        "a5;",
    );
    bad(
        "load_force_at_the_variable",
        "    velocity auto;",
        "    velocity auto;\n    force F at x along a2;",
        "x along",
    );
    bad(
        "load_input_used_in_an_expression",
        "density rho;",
        "density rho * T;",
        "T;\n",
    );
}

// ---------------------------------------------------------------------------
// Property test

fn speed() -> impl Strategy<Value = String> {
    prop::sample::select(vec!["w1", "w2", "w3", "v1", "v3", "w9", "rho"]).prop_map(String::from)
}

fn word() -> impl Strategy<Value = String> {
    prop::sample::select(vec!["angle", "position"]).prop_map(String::from)
}

fn axis() -> impl Strategy<Value = String> {
    prop::sample::select(vec!["a1", "a2", "a3", "a4"]).prop_map(String::from)
}

fn input() -> impl Strategy<Value = String> {
    prop::sample::select(vec!["T", "T2", "J", "w2", "theta", "hub"]).prop_map(String::from)
}

fn target() -> impl Strategy<Value = String> {
    prop::sample::select(vec!["hub", "beam", "nothing"]).prop_map(String::from)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Never a panic: either a system whose free speeds, inputs and
    /// families agree with what was declared, or a located rejection.
    #[test]
    fn generated_free_items_derive_or_are_located_errors(
        speeds in prop::collection::vec((speed(), word()), 0..3),
        torques in prop::collection::vec((input(), axis(), target()), 0..3),
        force in prop::option::of((input(), axis())),
        dyadic in any::<bool>(),
    ) {
        let mut free = String::new();
        for (n, (s, w)) in speeds.iter().enumerate() {
            free.push_str(&format!("    free {s} {w} theta{n};\n"));
        }
        let mut src = HUB_BEAM.replace("    free w3 angle theta3;\n", &free);
        if dyadic {
            src = src.replace("inertia J about a3;", "inertia = (J, J, J, J, J, J);");
        }
        let mut loads = String::new();
        for (i, a, b) in &torques {
            loads.push_str(&format!("torque {i} about {a} on {b};\n"));
        }
        src = src.replace("torque T about a3 on hub;\n", &loads);
        if let Some((i, a)) = &force {
            src = src.replace("    velocity auto;", &format!("    velocity auto;\n    force {i} at L along {a};"));
        }
        match kanegen::derive_source(&src, "bad.kane") {
            Ok(d) => {
                let s = &d.system;
                prop_assert_eq!(s.free_speeds.len(), speeds.len());
                prop_assert_eq!(s.inputs.len(), torques.len() + usize::from(force.is_some()));
                prop_assert_eq!(s.equations.len(), s.fields.len() + speeds.len());
                for (fs, eq) in s.free_speeds.iter().zip(&s.equations[s.fields.len()..]) {
                    prop_assert_eq!(&s.signals[usize::from(fs.signal)], &eq.field);
                    for t in &eq.terms {
                        if let Domain::Point { at } = &t.kernel.domain
                            && at.terms.is_empty()
                        {
                            prop_assert!(t.kernel.integrand.modes.is_empty());
                        }
                    }
                }
            }
            Err(e) => {
                let out = e.to_string();
                prop_assert!(out.contains("bad.kane:"), "not located: {}", out);
                prop_assert!(out.contains('^'), "no caret: {}", out);
            }
        }
    }
}
