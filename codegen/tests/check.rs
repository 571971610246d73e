//! The `check` phase: shipped models and fixtures check; bad descriptions
//! give pinned diagnostics, all problems at once.

use kanegen::check::{Ty, check, check_file, check_str};
use kanegen::models::{SHIPPED, shipped};
use kanegen::parse::parse_str;

/// The family table of the tests.
fn families(name: &str) -> Option<u8> {
    match name {
        "axial" | "bending" => Some(4),
        "polynomial" => Some(u8::MAX),
        _ => None,
    }
}

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

const CL: &str = include_str!("../models/cl.kane");
/// The two-term (order-1) HDV description as it was shipped before the
/// shipped one was made accurate to order 3: the error-message tests below
/// mutate its text, and their snapshots pin line and column numbers.
const HDV: &str = include_str!("fixtures/hdv_linear.kane");
/// The shipped HDV description.
const HDV_SHIPPED: &str = include_str!("../models/hdv.kane");

/// The rendered diagnostics of a description that parses but must not check.
fn check_err(source: &str) -> String {
    let model = parse_str(source, "bad.kane").unwrap_or_else(|d| panic!("must parse:\n{d}"));
    match check(&model, &families) {
        Ok(_) => panic!("expected check errors"),
        Err(d) => d.with_source("bad.kane", source).to_string(),
    }
}

#[test]
fn shipped_models_check() {
    for name in SHIPPED {
        let src = shipped(name).unwrap();
        let (_, report) = check_str(src, name, &families).unwrap_or_else(|d| panic!("{d}"));
        assert_eq!(report.item_type("displacement"), Some(Ty::Vector));
        assert_eq!(report.item_type("strain_energy"), Some(Ty::Scalar));
        assert_eq!(report.item_type("density"), Some(Ty::Scalar));
    }
}

#[test]
fn cl_report() {
    let (_, r) = check_str(CL, "cl.kane", &families).unwrap();
    assert!(r.lets.is_empty());
    assert_eq!(r.item_type("velocity"), Some(Ty::Vector));
    assert_eq!(r.derivative_orders["u1"], 1);
    assert_eq!(r.derivative_orders["u2"], 2);
    assert_eq!(r.derivative_orders["u3"], 2);
}

#[test]
fn hdv_report() {
    let (_, r) = check_str(HDV, "hdv.kane", &families).unwrap();
    assert_eq!(r.lets, vec![("u1".to_string(), Ty::Scalar)]);
    let (m, r3) = check_str(HDV_SHIPPED, "hdv.kane", &families).unwrap();
    assert_eq!(
        r3.lets,
        vec![
            ("slope2".to_string(), Ty::Scalar),
            ("u1".to_string(), Ty::Scalar),
            ("coupling".to_string(), Ty::Scalar)
        ]
    );
    assert_eq!(m.accurate_order(), 3, "the shipped hdv declares order 3");
    assert_eq!(r3.derivative_orders["u2"], 2);
    assert_eq!(
        r.item_type("velocity"),
        None,
        "velocity auto has no expression"
    );
    assert_eq!(r.derivative_orders["s"], 1);
    assert_eq!(r.derivative_orders["u2"], 2);
}

#[test]
fn fixtures_check() {
    for name in [
        "hub_offset.kane",
        "tip_mass.kane",
        "planar.kane",
        "hdv_check_pv.kane",
        "tapered.kane",
    ] {
        let (_, r) = check_file(&fixture(name), &families).unwrap_or_else(|d| panic!("{d}"));
        if name == "hdv_check_pv.kane" {
            assert_eq!(r.item_type("check partial_velocity(u2)"), Some(Ty::Vector));
        }
        if name == "tip_mass.kane" {
            assert_eq!(r.item_type("point_mass"), Some(Ty::Scalar));
        }
    }
}

#[test]
fn vector_lets_and_any_order() {
    // A vector let-binding, used before it is defined.
    let src = CL.replace(
        "displacement u = u1 * a1 + u2 * a2 + u3 * a3;",
        "displacement u = u1 * a1 + ut;\n    let ut = u2 * a2 + u3 * a3;",
    );
    let (_, r) = check_str(&src, "x", &families).unwrap_or_else(|d| panic!("{d}"));
    assert_eq!(r.let_type("ut"), Some(Ty::Vector));
}

#[test]
fn derivative_order_through_lets_is_traced() {
    // d(u1, x, 2) with u1 = s - 1/2 int(0, x, u2'^2 + ...): needs s'' and u2''.
    let src = HDV.replace("1/2 * EA * d(s, x)^2", "1/2 * EA * d(u1, x, 2)^2");
    let (_, r) = check_str(&src, "x", &families).unwrap_or_else(|d| panic!("{d}"));
    assert_eq!(r.derivative_orders["s"], 2);
    assert_eq!(r.derivative_orders["u2"], 2);
    // A constant-limit integral does not depend on x.
    let src = HDV.replace(
        "1/2 * EA * d(s, x)^2",
        "1/2 * EA * d(int(0, L, d(u2, x, 4)) * s, x)^2",
    );
    let (_, r) = check_str(&src, "x", &families).unwrap_or_else(|d| panic!("{d}"));
    assert_eq!(r.derivative_orders["u2"], 4);
}

#[test]
fn polynomial_family_has_no_limit() {
    let src = CL
        .replace("axial(mu1)", "polynomial(mu1)")
        .replace("d(u1, x)^2", "d(u1, x, 9)^2");
    check_str(&src, "x", &families).unwrap_or_else(|d| panic!("{d}"));
}

#[test]
fn check_diagnostics_carry_no_source_until_attached() {
    let src = CL.replace("EIzz * d(u2", "EIz * d(u2");
    let model = parse_str(&src, "x").unwrap();
    let d = check(&model, &families).unwrap_err();
    assert_eq!(d.len(), 1);
    insta::assert_snapshot!(d.to_string());
}

// ---------------------------------------------------------------------------
// Bad descriptions, one per kind of problem.

#[test]
fn bad_unknown_symbol() {
    insta::assert_snapshot!(check_err(&CL.replace("EIzz * d(u2", "EIz * d(u2")));
}

#[test]
fn bad_defined_twice() {
    insta::assert_snapshot!(check_err(
        &CL.replace("constants L, rho,", "constants L, rho, L,")
            .replace("density rho;", "density rho;\n    let a2 = x;")
    ));
}

#[test]
fn bad_builtin_name_defined() {
    insta::assert_snapshot!(check_err(
        &CL.replace("density rho;", "density rho;\n    let d = x;")
    ));
}

#[test]
fn bad_field_never_expanded() {
    insta::assert_snapshot!(check_err(&CL.replace("    field u1 = axial(mu1);\n", "")));
}

#[test]
fn bad_derivative_order_direct() {
    insta::assert_snapshot!(check_err(&CL.replace("d(u2, x, 2)^2", "d(u2, x, 5)^2")));
}

#[test]
fn bad_derivative_order_through_let() {
    insta::assert_snapshot!(check_err(
        &HDV.replace("1/2 * EA * d(s, x)^2", "1/2 * EA * d(u1, x, 5)^2")
    ));
}

#[test]
fn bad_derivative_order_nested() {
    insta::assert_snapshot!(check_err(
        &CL.replace("d(u2, x, 2)^2", "d(d(d(u2, x, 2), x), x, 2)^2")
    ));
}

#[test]
fn bad_scalar_where_vector() {
    insta::assert_snapshot!(check_err(
        &CL.replace("cross(w, r + u)", "cross(w1, r + u)").replace(
            "displacement u = u1 * a1 + u2 * a2 + u3 * a3;",
            "displacement u = u1 + u2;"
        )
    ));
}

#[test]
fn bad_item_types() {
    insta::assert_snapshot!(check_err(
        &CL.replace(
            "velocity = vO + cross(w, r + u) + dt_A(u);",
            "velocity = dot(vO, a1);"
        )
        .replace("density rho;", "density rho * a1;")
        .replace("position r = x * a1;", "position r = x;")
        .replace("1/2 * EA * d(u1, x)^2", "1/2 * EA * d(u1, x) * a1")
    ));
}

#[test]
fn bad_add_scalar_and_vector() {
    insta::assert_snapshot!(check_err(
        &CL.replace("vO + cross(w, r + u)", "v1 + cross(w, r + u)")
    ));
}

#[test]
fn bad_vector_times_vector() {
    insta::assert_snapshot!(check_err(&CL.replace("cross(w, r + u)", "w * (r + u)")));
}

#[test]
fn bad_vector_ops() {
    insta::assert_snapshot!(check_err(
        &CL.replace("dt_A(u)", "dt_A(u2) + u / a1 + dot(u, 2) * a1 + (u^2) * a1")
    ));
}

/// Division by a constant is a coefficient (issue 12); by the spatial
/// variable, a field, a signal or a let-binding of one, a located error.
#[test]
fn bad_division_by_non_constant() {
    insta::assert_snapshot!(check_err(
        &CL.replace("density rho;", "density rho / x;")
            .replace("1/2 * EA * d(u1, x)^2", "EA * d(u1, x)^2 / (2 * u2)")
            .replace("1/2 * EIzz", "EIzz / (2 * L * w3^2)")
            .replace("position r = x * a1;", "position r = x * a1 / d(u3, x);")
    ));
}

#[test]
fn bad_division_by_let_of_field_names_the_field() {
    let msg = check_err(&HDV.replace("1/2 * EA", "EA / (2 * u1)"));
    assert!(
        msg.contains("cannot divide by `2 * u1`: it is not constant")
            && msg.contains("`u1` is a let-binding and `s` is a field"),
        "{msg}"
    );
}

#[test]
fn division_by_constants_checks() {
    let src = CL
        .replace("density rho;", "density rho * (1 - x / (2 * L));")
        .replace(
            "1/2 * EA * d(u1, x)^2",
            "EA / L^2 * L * d(u1, x)^2 / (2 / L)",
        )
        .replace("position r = x * a1;", "position r = x * a1 / 1;");
    check_str(&src, "ok.kane", &families).unwrap_or_else(|d| panic!("{d}"));
}

#[test]
fn bad_arity() {
    insta::assert_snapshot!(check_err(
        &CL.replace("cross(w, r + u)", "cross(w)")
            .replace("d(u1, x)^2", "d(u1)^2")
            .replace("dt_A(u)", "dt_A(u, w)")
    ));
}

#[test]
fn bad_d_arguments() {
    insta::assert_snapshot!(check_err(
        &CL.replace("d(u1, x)^2", "d(u1, t)^2")
            .replace("d(u2, x, 2)^2", "d(u2, x, 0)^2")
    ));
}

#[test]
fn bad_unknown_function() {
    insta::assert_snapshot!(check_err(
        &CL.replace("cross(w, r + u)", "crosss(w, r + u)")
            .replace("dt_A(u)", "L(u)")
    ));
}

#[test]
fn bad_mode_count_zero() {
    insta::assert_snapshot!(check_err(&CL.replace("bending(mu3)", "bending(0)")));
}

#[test]
fn bad_mode_count_used_as_value() {
    insta::assert_snapshot!(check_err(&CL.replace("density rho;", "density rho * mu2;")));
}

#[test]
fn bad_lower_domain_end() {
    insta::assert_snapshot!(check_err(&CL.replace("0..L", "1..L")));
}

#[test]
fn bad_unknown_family() {
    insta::assert_snapshot!(check_err(&CL.replace("bending(mu2)", "bendng(mu2)")));
}

#[test]
fn bad_missing_items() {
    let src = CL
        .replace("    density rho;\n", "")
        .replace("    position r = x * a1;\n", "")
        .replace("cross(w, r + u)", "cross(w, x * a1 + u)");
    let start = src.find("    // Strain energy").unwrap();
    let end = src[start..].find("}").unwrap() + start;
    let src = format!("{}{}", &src[..start], &src[end..]);
    insta::assert_snapshot!(check_err(&src));
}

#[test]
fn bad_limits() {
    insta::assert_snapshot!(check_err(
        &HDV.replace("int(0, x, d(u2, x)^2", "int(0, u2, d(u2, x)^2")
            .replace(
                "density rho;",
                "density rho + w1;\n    point_mass rho at at(u2, L);"
            )
            .replace("0..L", "0..L + x")
    ));
}

#[test]
fn bad_phi_outside_hand_stated() {
    insta::assert_snapshot!(check_err(
        &CL.replace("EA * d(u1, x)^2", "EA * d(phi(u1, i), x)^2")
    ));
}

#[test]
fn bad_hand_stated_partial_velocity_of_let() {
    let src = HDV.replace(
        "    velocity auto;",
        "    velocity auto;\n    check partial_velocity(u1) = phi(u1, i) * a1;\n    \
         use partial_velocity(u4) = phi(u2, j) * a2;\n    check acceleration = dw1 * a1 + dt_A(w);",
    );
    insta::assert_snapshot!(check_err(&src));
}

#[test]
fn bad_cycle() {
    insta::assert_snapshot!(check_err(
        &HDV.replace("let u1 = s - 1/2", "let u1 = e - 1/2")
            .replace("velocity auto;", "velocity auto;\n    let e = s + u1;")
    ));
}

#[test]
fn bad_many_at_once() {
    let src = HDV
        .replace("constants L, rho,", "constants L, rho, rho,")
        .replace("bending(mu3)", "bending(0)")
        .replace("d(u3, x)^2", "d(u3, x, 5)^2")
        .replace("1/2 * EIzz", "1/2 * EIz")
        .replace("position r = x * a1;", "position r = x;")
        .replace("velocity auto;", "velocity = w * u;");
    let text = check_err(&src);
    assert!(text.matches("error:").count() >= 6, "{text}");
    insta::assert_snapshot!(text);
}
