//! The `parse` phase: shipped models and fixtures parse; bad descriptions
//! give pinned diagnostics; no input makes it panic.

use kanegen::ast::{BinOp, Expr, HandMode, HandTarget, ModeCount, Velocity};
use kanegen::models::{SHIPPED, shipped};
use kanegen::parse::{parse_file, parse_str, rational};
use proptest::prelude::*;

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The rendered diagnostics of a description that must not parse.
fn parse_err(source: &str) -> String {
    match parse_str(source, "bad.kane") {
        Ok(_) => panic!("expected a parse error"),
        Err(d) => d.to_string(),
    }
}

const CL: &str = include_str!("../models/cl.kane");

#[test]
fn shipped_models_parse() {
    for name in SHIPPED {
        let src = shipped(name).expect("shipped");
        let model = parse_str(src, name).unwrap_or_else(|d| panic!("{d}"));
        assert_eq!(model.name.text, *name);
        assert_eq!(model.frame.name.text, "A");
        assert_eq!(model.constants.len(), 5);
        assert_eq!(model.body.fields.len(), 3);
        assert!(model.body.density.is_some());
        assert!(model.body.strain_energy.is_some());
    }
    assert!(shipped("nope").is_none());
}

#[test]
fn cl_structure() {
    let m = parse_str(CL, "cl.kane").unwrap();
    assert_eq!(
        m.title.as_deref(),
        Some("Classical linear beam on a moving base")
    );
    let names: Vec<_> = m.frame.basis.iter().map(|n| n.text.as_str()).collect();
    assert_eq!(names, ["a1", "a2", "a3"]);
    assert_eq!(m.frame.angular_velocity.text, "w");
    assert_eq!(m.frame.v_components[2].text, "v3");
    assert_eq!(m.body.var.text, "x");
    assert!(matches!(m.body.lower, Expr::Number { num: 0, den: 1, .. }));
    assert!(matches!(&m.body.upper, Expr::Ident(n) if n.text == "L"));
    let f = &m.body.fields[1];
    assert_eq!(
        (f.name.text.as_str(), f.family.text.as_str()),
        ("u2", "bending")
    );
    assert!(matches!(&f.count, ModeCount::Param(p) if p.text == "mu2"));
    assert!(matches!(m.body.velocity, Some(Velocity::Given(_))));
    // strain_energy = 1/2 * EA * d(u1, x)^2 + ... : the top is a sum, and
    // the first term is ((1/2) * EA) * (d(u1, x)^2).
    let Some(Expr::Binary {
        op: BinOp::Add,
        lhs,
        ..
    }) = &m.body.strain_energy
    else {
        panic!("expected a sum");
    };
    let Expr::Binary {
        op: BinOp::Add,
        lhs: first,
        ..
    } = &**lhs
    else {
        panic!("expected a sum of three terms");
    };
    let Expr::Binary {
        op: BinOp::Mul,
        lhs: coef,
        rhs: pow,
        ..
    } = &**first
    else {
        panic!("expected a product");
    };
    assert!(matches!(&**pow, Expr::Binary { op: BinOp::Pow, .. }));
    assert!(matches!(&**coef, Expr::Binary { op: BinOp::Mul, .. }));
    // Spans carry line and column.
    let start = f.name.span.start();
    assert_eq!((start.line, start.column), (46, 10));
}

#[test]
fn hdv_structure() {
    let m = parse_str(shipped("hdv").unwrap(), "hdv.kane").unwrap();
    assert_eq!(m.body.fields[0].name.text, "s");
    let lets: Vec<&str> = m.body.lets.iter().map(|l| l.name.text.as_str()).collect();
    assert_eq!(lets, ["slope2", "u1", "coupling"]);
    assert_eq!(m.accurate_order(), 3);
    assert!(matches!(m.body.velocity, Some(Velocity::Auto(_))));
}

#[test]
fn fixtures_parse() {
    for name in [
        "hub_offset.kane",
        "tip_mass.kane",
        "planar.kane",
        "hdv_check_pv.kane",
    ] {
        let (model, source) = parse_file(&fixture(name)).unwrap_or_else(|d| panic!("{d}"));
        assert!(!source.is_empty());
        match name {
            "hub_offset.kane" => assert!(model.body.position.is_some()),
            "tip_mass.kane" => assert_eq!(model.body.point_masses.len(), 1),
            "planar.kane" => {
                assert_eq!(model.body.fields.len(), 2);
                assert!(matches!(model.body.fields[1].count, ModeCount::Fixed(4, _)));
            }
            _ => {
                let h = &model.body.hand_stated[0];
                assert_eq!(h.mode, HandMode::Check);
                assert!(matches!(&h.target, HandTarget::PartialVelocity(f) if f.text == "u2"));
            }
        }
    }
}

#[test]
fn numbers_are_exact() {
    assert_eq!(rational("0.5"), Some((1, 2)));
    assert_eq!(rational("1e-3"), Some((1, 1000)));
    assert_eq!(rational("2.50E2"), Some((250, 1)));
    assert_eq!(rational("0.000"), Some((0, 1)));
    assert_eq!(rational("12"), Some((12, 1)));
    assert_eq!(rational("1e30"), None);
    assert_eq!(rational("1e-30"), None);
    assert_eq!(rational("123456789012345678901234567890123"), None);
    let src = CL
        .replace("1/2 * EA", "0.5 * EA")
        .replace("1/2 * EIzz", "1e-3 * EIzz");
    let m = parse_str(&src, "x").unwrap();
    let mut numbers = Vec::new();
    collect_numbers(m.body.strain_energy.as_ref().unwrap(), &mut numbers);
    assert!(numbers.contains(&(1, 2)));
    assert!(numbers.contains(&(1, 1000)));
}

fn collect_numbers(e: &Expr, out: &mut Vec<(i64, i64)>) {
    match e {
        Expr::Number { num, den, .. } => out.push((*num, *den)),
        Expr::Ident(_) => {}
        Expr::Neg { expr, .. } => collect_numbers(expr, out),
        Expr::Binary { lhs, rhs, .. } => {
            collect_numbers(lhs, out);
            collect_numbers(rhs, out);
        }
        Expr::Call { args, .. } => args.iter().for_each(|a| collect_numbers(a, out)),
    }
}

#[test]
fn precedence() {
    // -a^2 is -(a^2); a^2 binds tighter than *; a - b - c is (a - b) - c.
    let src = CL.replace(
        "density rho;",
        "density rho;\n    let t = -EA^2 * rho - L - x;",
    );
    let m = parse_str(&src, "x").unwrap();
    let e = &m.body.lets[0].value;
    let Expr::Binary {
        op: BinOp::Sub,
        lhs,
        ..
    } = e
    else {
        panic!("{e:?}")
    };
    let Expr::Binary {
        op: BinOp::Sub,
        lhs: prod,
        ..
    } = &**lhs
    else {
        panic!("{lhs:?}")
    };
    let Expr::Binary {
        op: BinOp::Mul,
        lhs: neg,
        ..
    } = &**prod
    else {
        panic!("{prod:?}")
    };
    let Expr::Neg { expr, .. } = &**neg else {
        panic!("{neg:?}")
    };
    assert!(matches!(&**expr, Expr::Binary { op: BinOp::Pow, .. }));
}

#[test]
fn doc_comments_and_block_comments_are_accepted() {
    let src = format!(
        "//! header\n/* block */\n{}",
        CL.replace("// Named", "/// Named")
    );
    parse_str(&src, "x").unwrap_or_else(|d| panic!("{d}"));
}

#[test]
fn unreadable_file_names_the_path() {
    let err = parse_file(std::path::Path::new("/nonexistent/beam.kane")).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("/nonexistent/beam.kane"), "{text}");
    insta::assert_snapshot!(text);
}

// ---------------------------------------------------------------------------
// Bad descriptions, one per kind of syntax error.

#[test]
fn bad_unclosed_brace() {
    insta::assert_snapshot!(parse_err(&CL.replace("^2;\n}", "^2;\n")));
}

#[test]
fn bad_unexpected_closing_delimiter() {
    insta::assert_snapshot!(parse_err(
        &CL.replace("position r = x * a1;", "position r = x * a1);")
    ));
}

#[test]
fn bad_character() {
    insta::assert_snapshot!(parse_err(&CL.replace("density rho;", "density ρ²;")));
}

#[test]
fn bad_unterminated_string() {
    insta::assert_snapshot!(parse_err("model cl \"Classical;\nconstants L;\n"));
}

#[test]
fn bad_missing_semicolon() {
    insta::assert_snapshot!(parse_err(&CL.replace("density rho;", "density rho")));
}

#[test]
fn bad_exponent_not_literal() {
    insta::assert_snapshot!(parse_err(&CL.replace("d(u2, x, 2)^2", "d(u2, x, 2)^L")));
}

#[test]
fn bad_exponent_negative() {
    insta::assert_snapshot!(parse_err(&CL.replace("d(u1, x)^2", "d(u1, x)^-1")));
}

#[test]
fn bad_tuple_outside_frame() {
    insta::assert_snapshot!(parse_err(
        &CL.replace("position r = x * a1;", "position r = (x, 0, 0);")
    ));
}

#[test]
fn bad_number_overflow() {
    insta::assert_snapshot!(parse_err(&CL.replace("1/2 * EA", "1e30 * EA")));
}

#[test]
fn bad_number_suffix() {
    insta::assert_snapshot!(parse_err(&CL.replace("1/2 * EA", "1/2u8 * EA")));
}

#[test]
fn bad_negative_mode_count() {
    insta::assert_snapshot!(parse_err(&CL.replace("bending(mu2)", "bending(-2)")));
}

#[test]
fn bad_missing_on() {
    insta::assert_snapshot!(parse_err(&CL.replace("body beam on x", "body beam x")));
}

#[test]
fn bad_unknown_body_item() {
    insta::assert_snapshot!(parse_err(&CL.replace("density rho;", "mass rho;")));
}

#[test]
fn bad_duplicate_items() {
    insta::assert_snapshot!(parse_err(&CL.replace(
        "    position r = x * a1;",
        "    position r = x * a1;\n    density 2 * rho;\n    position r = x * a2;"
    )));
}

#[test]
fn bad_basis_of_two() {
    insta::assert_snapshot!(parse_err(&CL.replace("basis a1, a2, a3;", "basis a1, a2;")));
}

#[test]
fn bad_missing_model_and_frame() {
    let src =
        "// no model line\nconstants L, rho;\nbody beam on x in 0..L {\n    density rho;\n}\n";
    insta::assert_snapshot!(parse_err(src));
}

#[test]
fn bad_empty_input() {
    insta::assert_snapshot!(parse_err(""));
}

#[test]
fn bad_truncated_input() {
    insta::assert_snapshot!(parse_err("model cl;\nconstants L, rho"));
}

#[test]
fn bad_domain() {
    insta::assert_snapshot!(parse_err(&CL.replace("0..L", "0..=L")));
}

#[test]
fn bad_several_at_once() {
    let src = CL
        .replace("density rho;", "density rho")
        .replace("field u2 = bending(mu2);", "field u2 bending(mu2);")
        .replace("position r = x * a1;", "position r = x * * a1;")
        .replace(
            "angular_velocity w = (w1, w2, w3);",
            "angular_velocity w = (w1, w2);",
        );
    let text = parse_err(&src);
    assert_eq!(text.matches("error:").count(), 4, "{text}");
    insta::assert_snapshot!(text);
}

#[test]
fn tabs_keep_carets_aligned() {
    let src = CL.replace("    density rho;", "\tdensity\trho\t+\t* 2;");
    let text = parse_err(&src);
    // The caret line repeats the tabs of the source line.
    assert!(text.contains(" | \t       \t   \t \t^"), "{text}");
    insta::assert_snapshot!(text);
}

// ---------------------------------------------------------------------------
// No input makes the parser (or the checker) panic.

fn families(name: &str) -> Option<u8> {
    match name {
        "axial" | "bending" => Some(4),
        "polynomial" => Some(u8::MAX),
        _ => None,
    }
}

fn no_panic(src: &str) {
    match parse_str(src, "fuzz.kane") {
        Ok(model) => {
            if let Err(d) = kanegen::check::check(&model, &families) {
                let _ = d.with_source("fuzz.kane", src).to_string();
            }
        }
        Err(d) => {
            let _ = d.to_string();
        }
    }
}

const TOKENS: &[&str] = &[
    "model",
    "frame",
    "basis",
    "angular_velocity",
    "base_velocity",
    "constants",
    "body",
    "on",
    "in",
    "density",
    "field",
    "let",
    "displacement",
    "position",
    "velocity",
    "auto",
    "strain_energy",
    "dissipation",
    "dt_A",
    "point_mass",
    "at",
    "check",
    "use",
    "partial_velocity",
    "acceleration",
    "x",
    "L",
    "u2",
    "a1",
    "w",
    "phi",
    "i",
    "d",
    "int",
    "cross",
    "dot",
    "dt_A",
    "0",
    "1",
    "2",
    "0.5",
    "1e-3",
    "99999999999999999999",
    "+",
    "-",
    "*",
    "/",
    "^",
    "=",
    ",",
    ";",
    "..",
    "(",
    ")",
    "{",
    "}",
    "\"t\"",
    "///",
    "\n",
    "\t",
    "ρ",
    "'",
    "#",
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn garbage_never_panics(s in "[ -~\\n\\tρ]{0,200}") {
        no_panic(&s);
    }

    #[test]
    fn token_soup_never_panics(ix in proptest::collection::vec(0..TOKENS.len(), 0..120)) {
        let s: Vec<&str> = ix.iter().map(|&i| TOKENS[i]).collect();
        no_panic(&s.join(" "));
    }

    #[test]
    fn mutated_models_never_panic(
        which in 0..2usize,
        cut in 0..2000usize,
        len in 0..40usize,
        insert in 0..TOKENS.len(),
    ) {
        let src = shipped(SHIPPED[which]).unwrap();
        let chars: Vec<char> = src.chars().collect();
        let a = cut.min(chars.len());
        let b = (a + len).min(chars.len());
        let mutated: String = chars[..a]
            .iter()
            .chain(TOKENS[insert].chars().collect::<Vec<_>>().iter())
            .chain(chars[b..].iter())
            .collect();
        no_panic(&mutated);
    }
}

#[test]
fn deep_nesting_is_an_error_not_a_crash() {
    let deep = format!("{}x{}", "(".repeat(5000), ")".repeat(5000));
    let src = CL.replace("density rho;", &format!("density {deep};"));
    let text = parse_err(&src);
    assert!(text.contains("nested too deeply"), "{text}");
    let long = vec!["x"; 5000].join(" + ");
    let src = CL.replace("density rho;", &format!("density {long};"));
    let text = parse_err(&src);
    assert!(text.contains("expression too long"), "{text}");
    let minus = format!("{}x", "-".repeat(5000));
    no_panic(&CL.replace("density rho;", &format!("density {minus};")));
}
