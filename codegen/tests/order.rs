//! Derivation to order K (issue 15): degree structure, agreement of the
//! order-K table with the lower orders, hand-derivable cubic kernels of the
//! planar beam, the potential structure of the cubic stiffness, located
//! errors of `accurate_to` and of unsupported orders, and audit snapshots of
//! the order-3 planar equations.

use kanegen::audit::{Format, render};
use kanegen::ir::{DerivedSystem, Term, TermKind};
use kanegen_runtime::assemble::{KernelContext, kernel_tensor};
use kanegen_runtime::modes::Polynomial;
use std::collections::BTreeMap;
use std::fmt::Write as _;

const PLANAR3: &str = include_str!("fixtures/planar3.kane");

fn derive(src: &str, order: u8) -> DerivedSystem {
    kanegen::derive_source_order(src, "planar3.kane", order)
        .unwrap_or_else(|e| panic!("{e}"))
        .system
}

/// `field: kind degree d: n, ...` per equation family.
fn sizes(sys: &DerivedSystem) -> String {
    let mut out = String::new();
    for eq in &sys.equations {
        let mut c: BTreeMap<(TermKind, usize), usize> = BTreeMap::new();
        for t in &eq.terms {
            *c.entry((t.kind, t.degree())).or_default() += 1;
        }
        let _ = write!(out, "{} ({} terms):", eq.field, eq.terms.len());
        for ((k, d), n) in c {
            let _ = write!(out, " {} d{d}: {n};", k.label());
        }
        out.push('\n');
    }
    for o in &sys.outputs {
        let degrees: Vec<usize> = o.terms.iter().map(|t| t.coordinates.len()).collect();
        let _ = writeln!(out, "{}: degrees {degrees:?}", o.name);
    }
    out
}

fn up_to(sys: &DerivedSystem, degree: usize) -> Vec<Vec<Term>> {
    sys.equations
        .iter()
        .map(|e| {
            e.terms
                .iter()
                .filter(|t| t.degree() <= degree)
                .cloned()
                .collect()
        })
        .collect()
}

/// Every order keeps exactly the lower orders' terms and adds only terms of
/// its own degree: the degree-<=1 part of the order-3 table is the order-1
/// table, term by term, and likewise for order 2.
#[test]
fn each_order_extends_the_lower_ones_by_its_own_degree_only() {
    for src in [PLANAR3, kanegen::models::shipped("hdv").unwrap()] {
        let s1 = derive(src, 1);
        let s2 = derive(src, 2);
        let s3 = derive(src, 3);
        assert_eq!((s1.order, s2.order, s3.order), (1, 2, 3));
        for (sys, k) in [(&s1, 1), (&s2, 2), (&s3, 3)] {
            let max = sys
                .equations
                .iter()
                .flat_map(|e| &e.terms)
                .map(Term::degree)
                .max()
                .unwrap();
            assert_eq!(max, k, "order {k} has terms of degree {k} and none above");
        }
        let e1: Vec<Vec<Term>> = s1.equations.iter().map(|e| e.terms.clone()).collect();
        let e2: Vec<Vec<Term>> = s2.equations.iter().map(|e| e.terms.clone()).collect();
        assert_eq!(up_to(&s3, 1), e1);
        assert_eq!(up_to(&s2, 1), e1);
        assert_eq!(up_to(&s3, 2), e2);
        // Canonical factor order: highest time derivative first.
        for t in s3.equations.iter().flat_map(|e| &e.terms) {
            let orders: Vec<u8> = t.factors().map(|c| c.order).collect();
            assert!(orders.windows(2).all(|w| w[0] >= w[1]), "{orders:?}");
        }
    }
}

/// The order-1 JSON of the shipped models is what it was (no `order`, no
/// `products`), and the order-3 one says its order.
#[test]
fn order_one_serializes_as_before() {
    let hdv = kanegen::models::shipped("hdv").unwrap();
    let j1 = serde_json::to_value(derive(hdv, 1)).unwrap();
    assert!(j1.get("order").is_none(), "order 1 is omitted");
    assert!(!j1.to_string().contains("\"products\""));
    let j3 = serde_json::to_value(derive(hdv, 3)).unwrap();
    assert_eq!(j3["order"], 3);
    assert!(j3.to_string().contains("\"products\""));
}

/// The sizes of the shipped HDV table at order 3 (terms per kind and
/// degree), pinned so that a change of the derivation is seen.
#[test]
fn hdv_order_3_table_sizes() {
    let sys = derive(kanegen::models::shipped("hdv").unwrap(), 3);
    insta::assert_snapshot!(sizes(&sys));
}

/// Sum of the kernels of the terms of `kind` and `degree` in the equation of
/// `u2`, for one polynomial mode `phi = (x/L)^2` and constant motion factor
/// (the coefficient of `q^3` or `q^2 qdd`).
fn one_mode_coefficient(
    sys: &DerivedSystem,
    kind: TermKind,
    degree: usize,
    c: &[(&str, f64)],
) -> f64 {
    let constants: BTreeMap<String, f64> = c.iter().map(|(n, v)| ((*n).to_string(), *v)).collect();
    let ctx = KernelContext::new(sys, constants)
        .unwrap()
        .with_field("s", &Polynomial, 1)
        .with_field("u2", &Polynomial, 1);
    let eq = sys.equations.iter().find(|e| e.field == "u2").unwrap();
    let mut sum = 0.0;
    for t in eq
        .terms
        .iter()
        .filter(|t| t.kind == kind && t.degree() == degree)
    {
        assert!(
            t.motion.is_constant(),
            "a {kind:?} term of degree {degree} is motion-free"
        );
        let names: Vec<&str> = t.factors().map(|c| c.field.as_str()).collect();
        if names.iter().any(|n| *n != "u2") {
            continue;
        }
        let k = kernel_tensor(&t.kernel, Some("u2"), &names, &ctx).unwrap();
        sum += t.motion.eval(&[[0.0; 2]; 6]) * k.get([0, 0, 0, 0]);
    }
    sum
}

/// The cubic bending stiffness of the planar beam, by hand: with
/// `U4 = 1/2 EI int u''^2 u'^2` and `u = phi q`, `dU4/dq = 2 EI q^3 int
/// phi''^2 phi'^2 dx`; for `phi = (x/L)^2`, `phi' = 2x/L^2`, `phi'' =
/// 2/L^2`, the integral is `16/(3 L^5)`, so the coefficient is
/// `32 EI / (3 L^5)`: 1 for `EI = 3, L = 2`. Tolerance 1e-12 (a polynomial
/// integrand of degree 2, integrated exactly by the quadrature).
#[test]
fn cubic_stiffness_of_the_planar_beam_is_the_hand_integral() {
    let sys = derive(PLANAR3, 3);
    let c = [("L", 2.0), ("rho", 1.0), ("EA", 5.0), ("EIzz", 3.0)];
    let k3 = one_mode_coefficient(&sys, TermKind::Stiffness, 3, &c);
    assert!((k3 - 1.0).abs() < 1e-12, "cubic stiffness {k3}, expected 1");
}

/// The foreshortening inertia of the planar beam, by hand: the axial partial
/// velocity of degree 1, `-int_0^x phi_i' u'`, times the axial acceleration
/// of degree 2, `-int_0^x (u' u'' dot + u'_dot^2)`, gives
/// `rho int_0^L [int_0^x phi'^2]^2 dx q^2 qdd` (plus a `q qd^2` term); for
/// `phi = (x/L)^2`, `int_0^x phi'^2 = 4 x^3 / (3 L^4)` and the coefficient
/// is `16 rho / (63 L)`: 8/63 for `rho = 1, L = 2`.
#[test]
fn cubic_foreshortening_inertia_of_the_planar_beam_is_the_hand_integral() {
    let sys = derive(PLANAR3, 3);
    let c = [("L", 2.0), ("rho", 1.0), ("EA", 5.0), ("EIzz", 3.0)];
    let m3 = one_mode_coefficient(&sys, TermKind::Mass, 3, &c);
    assert!(
        (m3 - 8.0 / 63.0).abs() < 1e-12,
        "cubic mass {m3}, expected 8/63"
    );
}

/// The motion-free cubic stiffness comes from a potential (`U4`), so the
/// Jacobian of `f_i(q) = sum kernel[i,j,k,l] q_j q_k q_l` is symmetric. With
/// three polynomial modes at a random `q`; the Jacobian by the 4-point
/// stencil (exact for a cubic). Tolerance 1e-10 relative to its largest
/// entry; a wrong index assignment of a non-symmetric kernel breaks it.
#[test]
fn cubic_stiffness_is_a_gradient() {
    let sys = derive(PLANAR3, 3);
    let constants: BTreeMap<String, f64> = [("L", 2.0), ("rho", 1.0), ("EA", 5.0), ("EIzz", 3.0)]
        .iter()
        .map(|(n, v)| ((*n).to_string(), *v))
        .collect();
    let n = 3;
    let ctx = KernelContext::new(&sys, constants)
        .unwrap()
        .with_field("s", &Polynomial, 2)
        .with_field("u2", &Polynomial, n);
    let eq = sys.equations.iter().find(|e| e.field == "u2").unwrap();
    let tensors: Vec<_> = eq
        .terms
        .iter()
        .filter(|t| t.kind == TermKind::Stiffness && t.degree() == 3)
        .map(|t| {
            let names: Vec<&str> = t.factors().map(|c| c.field.as_str()).collect();
            assert_eq!(names, ["u2"; 3]);
            (
                t.motion.eval(&[[0.0; 2]; 6]),
                kernel_tensor(&t.kernel, Some("u2"), &names, &ctx).unwrap(),
            )
        })
        .collect();
    assert!(!tensors.is_empty());
    let f = |q: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|i| {
                let mut s = 0.0;
                for (c, k) in &tensors {
                    for j in 0..n {
                        for kk in 0..n {
                            for l in 0..n {
                                s += c * k.get([i, j, kk, l]) * q[j] * q[kk] * q[l];
                            }
                        }
                    }
                }
                s
            })
            .collect()
    };
    let q = [0.3, -0.7, 0.45];
    let h = 0.1;
    let mut jac = vec![vec![0.0; n]; n];
    for m in 0..n {
        let at = |d: f64| {
            let mut p = q;
            p[m] += d;
            f(&p)
        };
        let (p1, m1, p2, m2) = (at(h), at(-h), at(2.0 * h), at(-2.0 * h));
        for i in 0..n {
            jac[i][m] = (8.0 * (p1[i] - m1[i]) - (p2[i] - m2[i])) / (12.0 * h);
        }
    }
    let big = jac.iter().flatten().fold(0.0_f64, |a, b| a.max(b.abs()));
    assert!(big > 0.0);
    for i in 0..n {
        for m in 0..n {
            assert!(
                (jac[i][m] - jac[m][i]).abs() < 1e-10 * big,
                "J[{i}][{m}] = {} vs J[{m}][{i}] = {}",
                jac[i][m],
                jac[m][i]
            );
        }
    }
}

#[test]
fn an_unsupported_order_lists_the_supported_ones() {
    for k in [0, 4, 9] {
        let e = kanegen::derive_source_order(PLANAR3, "planar3.kane", k).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("unsupported order {k}: the supported orders are 1, 2, 3")
        );
    }
    let e = kanegen::derive_model_order("hdv", 4).unwrap_err();
    assert!(
        e.to_string().contains("supported orders are 1, 2, 3"),
        "{e}"
    );
}

#[test]
fn a_higher_order_than_declared_is_a_located_error() {
    let two = PLANAR3.replace("accurate_to order 3;", "accurate_to order 2;");
    let e = kanegen::derive_source_order(&two, "planar2.kane", 3).unwrap_err();
    insta::assert_snapshot!(e.to_string());
    // No declaration: order 1; the error points at the model name.
    let none = PLANAR3.replace("accurate_to order 3;", "");
    let e = kanegen::derive_source_order(&none, "planar1.kane", 2).unwrap_err();
    insta::assert_snapshot!(e.to_string());
    // The shipped CL declares nothing: order 1 only.
    let e = kanegen::derive_model_order("cl", 3).unwrap_err();
    assert!(e.to_string().contains("accurate to order 1 only"), "{e}");
    // Asking for the declared order or less is fine.
    assert!(kanegen::derive_source_order(&two, "planar2.kane", 2).is_ok());
    assert!(kanegen::derive_source_order(&none, "planar1.kane", 1).is_ok());
}

#[test]
fn bad_accuracy_declarations_are_located() {
    let cases = [
        ("accurate_to order 4;", "bad_order"),
        ("accurate_to order x;", "not_integer"),
        ("accurate_to 3;", "missing_order"),
        ("accurate_to order 3;\naccurate_to order 2;", "duplicate"),
    ];
    for (line, name) in cases {
        let src = PLANAR3.replace("accurate_to order 3;", line);
        let e = kanegen::derive_source_order(&src, "bad.kane", 1).unwrap_err();
        insta::assert_snapshot!(name, e.to_string());
    }
}

/// The order-3 equations of the planar beam, as the audit shows them: terms
/// with products read `kernel * qdd_u2,j q_u2,k q_u2,l`, grouped by kind and
/// degree.
#[test]
fn planar_order_3_audit_text() {
    let d = kanegen::derive_source_order(PLANAR3, "planar3.kane", 3).unwrap();
    let text = render(&d, Format::Text);
    let eqs = &text[text.find("Equations of motion").unwrap()..];
    insta::assert_snapshot!(eqs);
}

#[test]
fn planar_order_3_audit_markdown_is_grouped_by_degree() {
    let d = kanegen::derive_source_order(PLANAR3, "planar3.kane", 3).unwrap();
    let md = render(&d, Format::Markdown);
    assert!(md.contains("Order 3: every term of total degree at most 3"));
    assert!(md.contains("**mass** (degree 3):"), "{md}");
    assert!(md.contains("**stiffness** (degree 3):"));
    let json = render(&d, Format::Json);
    let back: DerivedSystem = serde_json::from_str(&json).unwrap();
    assert_eq!(back, d.system);
}
