//! A small corpus of interesting description inputs, kept as regression
//! tests of the fuzz targets in `fuzz/` (`parse_check`, `derive`): each must
//! be handled without a panic and in bounded time, and the ones that are
//! invalid must be rejected with a diagnostic that names the place.
//!
//! Inputs that still crash are kept `#[ignore]`d with a comment naming the
//! crash; run them with `cargo test -p kanegen --test fuzz_regressions --
//! --ignored`.

use std::time::{Duration, Instant};

use kanegen::models::shipped;

/// Upper bound on the time one input may take (debug build, shared CI
/// machine): generous, but a hang or an exponential blow-up exceeds it.
const BUDGET: Duration = Duration::from_secs(20);

/// What the whole pipeline made of an input.
#[derive(Debug, PartialEq, Eq)]
enum Outcome {
    /// Rejected by `parse_str`.
    Parse(String),
    /// Rejected by `check`.
    Check(String),
    /// Rejected by `derive_source` (derive or linearize).
    Derive(String),
    /// Derived.
    Ok,
}

/// What the fuzz targets do: parse, check, and for a valid description the
/// whole derivation; every diagnostic is rendered.
fn run(src: &str) -> Outcome {
    let start = Instant::now();
    let outcome = match kanegen::parse::parse_str(src, "fuzz.kane") {
        Err(d) => Outcome::Parse(d.to_string()),
        Ok(model) => {
            match kanegen::check::check(&model, &kanegen_runtime::modes::family_max_derivative) {
                Err(d) => Outcome::Check(d.with_source("fuzz.kane", src).to_string()),
                Ok(_) => match kanegen::derive_source(src, "fuzz.kane") {
                    Ok(_) => Outcome::Ok,
                    Err(e) => Outcome::Derive(e.to_string()),
                },
            }
        }
    };
    let took = start.elapsed();
    assert!(
        took < BUDGET,
        "took {took:?} (budget {BUDGET:?}) for:\n{src}"
    );
    outcome
}

fn cl() -> &'static str {
    shipped("cl").expect("shipped cl")
}

fn hdv() -> &'static str {
    shipped("hdv").expect("shipped hdv")
}

/// The rendered text of a rejection (any phase).
fn rejected(o: &Outcome) -> &str {
    match o {
        Outcome::Parse(t) | Outcome::Check(t) | Outcome::Derive(t) => t,
        Outcome::Ok => panic!("expected a rejection"),
    }
}

/// `cl.kane` with its strain energy replaced by `energy`.
fn cl_with_energy(energy: &str) -> String {
    let src = cl();
    let start = src.find("strain_energy =").expect("strain energy");
    let end = src[start..].find(';').expect("`;`") + start;
    format!("{}strain_energy = {energy}{}", &src[..start], &src[end..])
}

#[test]
fn shipped_models_and_fixtures_derive() {
    assert_eq!(run(cl()), Outcome::Ok);
    assert_eq!(run(hdv()), Outcome::Ok);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    for entry in std::fs::read_dir(dir).expect("fixtures") {
        let path = entry.expect("entry").path();
        let src = std::fs::read_to_string(&path).expect("readable");
        assert_eq!(run(&src), Outcome::Ok, "{}", path.display());
    }
}

#[test]
fn empty_and_degenerate_inputs() {
    for src in [
        "",
        " ",
        "\n\n\n",
        "\u{feff}",
        "\0",
        ";",
        "}",
        "{",
        "model",
        "model m",
        "model m;",
        "model m; frame",
        "model m; frame A {",
        "model m; frame A {} body",
        "model m; frame A {} body b on x in 0..L {}",
        "/*",
        "/* unterminated",
        "///",
        "\"",
        "r#\"",
        "'a",
        "'",
        "0..",
        "..",
        "1e",
        "0x",
        "1e999999999",
    ] {
        let o = run(src);
        assert!(!matches!(o, Outcome::Ok), "{src:?} derived");
        assert!(rejected(&o).contains("error"), "{src:?}: {o:?}");
    }
}

#[test]
fn deep_and_long_inputs_are_bounded() {
    // Deep delimiters, long sums, long chains of unary minus and of powers.
    let deep = format!("{}x{}", "(".repeat(20_000), ")".repeat(20_000));
    let long = vec!["x"; 20_000].join(" + ");
    let minus = format!("{}x", "-".repeat(20_000));
    let pows = vec!["x"; 2_000].join("^");
    let calls = format!("{}x{}", "d(".repeat(2_000), ", x)".repeat(2_000));
    for e in [deep, long, minus, pows, calls] {
        let src = cl().replace("density rho;", &format!("density {e};"));
        let o = run(&src);
        assert!(!matches!(o, Outcome::Ok));
    }
    // Many items: each one is cheap.
    let many_lets: String = (0..2_000).map(|k| format!("    let l{k} = x;\n")).collect();
    let src = cl().replace(
        "    density rho;\n",
        &format!("    density rho;\n{many_lets}"),
    );
    assert_eq!(run(&src), Outcome::Ok);
}

#[test]
fn exact_numbers_at_the_edges() {
    // Literals that fit, do not fit, or become huge only when combined:
    // every case is either derived or rejected, never a panic.
    for energy in [
        "9223372036854775807 * EA * d(u1, x)^2",
        "-9223372036854775807 * EA * d(u1, x)^2",
        "0.000000000000000001 * EA * d(u1, x)^2",
        "1e18 * EA * d(u1, x)^2",
        "1e-18 * EA * d(u1, x)^2",
        "1/3 * 1/7 * 1/11 * 1/13 * EA * d(u1, x)^2",
        "0 * EA * d(u1, x)^2",
        "EA * d(u1, x)^0",
        "EA * d(u1, x)^2 / 3",
    ] {
        let _ = run(&cl_with_energy(energy));
    }
}

/// `src` is rejected with a diagnostic containing each of `needles` and a
/// `fuzz.kane:LINE:COL` location.
fn assert_rejected(src: &str, needles: &[&str]) {
    let o = run(src);
    let text = rejected(&o);
    for n in needles {
        assert!(text.contains(n), "expected {n:?} in:\n{text}");
    }
    let located = text
        .lines()
        .any(|l| l.trim_start().starts_with("--> fuzz.kane:") && l.matches(':').count() == 2);
    assert!(located, "no line:column location in:\n{text}");
}

// Error kinds not pinned by the snapshot tests of `parse.rs` and `check.rs`
// (see docs/errors.md).

#[test]
fn bad_mode_index_outside_phi() {
    assert_rejected(
        &cl().replace("density rho;", "density rho * i;"),
        &["unknown symbol `i`", "can only appear as `phi(f, i)`"],
    );
}

#[test]
fn bad_builtin_used_as_value() {
    assert_rejected(
        &cl().replace("density rho;", "density rho * cross;"),
        &["`cross` is a built-in function", "call it with arguments"],
    );
}

#[test]
fn bad_signal_rate_outside_hand_stated() {
    assert_rejected(
        &cl().replace("+ dt_A(u);", "+ dt_A(u) + dw1 * a1;"),
        &["unknown symbol `dw1`", "only be used in hand-stated items"],
    );
}

#[test]
fn bad_mode_count_too_large() {
    assert_rejected(
        &cl().replace("bending(mu2)", "bending(99999999999)"),
        &["mode count too large", "does not fit in 32 bits"],
    );
}

#[test]
fn bad_mode_count_missing_or_malformed() {
    assert_rejected(
        &cl().replace("bending(mu2)", "bending()"),
        &["expected a mode count", "found `)`"],
    );
    assert_rejected(
        &cl().replace("bending(mu2)", "bending(mu2 mu3)"),
        &["expected `)` after the mode count", "found `mu3`"],
    );
}

#[test]
fn bad_expression_nesting() {
    let parens = |n: usize| format!("density {}x{};", "(".repeat(n), ")".repeat(n));
    assert_rejected(
        &cl().replace("density rho;", &parens(70)),
        &["expression nested too deeply", "more than 64 levels"],
    );
    assert_rejected(
        &cl().replace("density rho;", &parens(120)),
        &["delimiters nested too deeply", "more than 100 levels"],
    );
    assert_rejected(
        &cl().replace(
            "density rho;",
            &format!("density {};", vec!["x"; 500].join("+")),
        ),
        &["expression too long", "more than 400 operators"],
    );
}

#[test]
fn bad_redefinitions_across_kinds() {
    assert_rejected(
        &cl().replace("frame A {", "frame A {\n    basis b1, b2, b3;"),
        &["duplicate `basis` item"],
    );
    assert_rejected(
        &cl().replace("model cl", "model cl;\nmodel cl2"),
        &["duplicate `model` item"],
    );
    assert_rejected(
        &cl().replace("constants L, rho,", "constants L, rho, w1,"),
        &["`w1` is defined twice", "already defined as a signal"],
    );
}

#[test]
fn bad_derivation_backstop() {
    // Accepted by `check`, refused by `derive` with a located message.
    let cases: [(String, &[&str]); 6] = [
        (
            cl_with_energy("EA * d(u1, x)^2 / (L + EA)"),
            &["expected a product of constants and numbers to divide by, found a sum"],
        ),
        (
            cl().replace("density rho;", "density rho / 0;"),
            &["division by zero"],
        ),
        (
            cl_with_energy("EA * d(u1, x)^17"),
            &["expected a small non-negative integer exponent (0..=16)"],
        ),
        (
            cl().replace("bending(mu2)", "polynomial(mu2)")
                .replace("d(u2, x, 2)^2", "d(u2, x, 9)^2"),
            &["expected a derivative order 1..=8"],
        ),
        (
            hdv().replace("int(0, x,", "int(L, x,"),
            &["expected the lower limit `0`"],
        ),
        (
            hdv().replace("int(0, x,", "int(0, L,"),
            &["expected the upper limit `x` (the spatial variable)"],
        ),
    ];
    for (src, needles) in &cases {
        assert!(matches!(run(src), Outcome::Derive(_)));
        assert_rejected(src, needles);
    }
}

// ---------------------------------------------------------------------------
// Found by reading the rational arithmetic while fuzzing: exact coefficients
// are `i128`, and products, powers or sums of extreme literals overflowed
// (a panic in debug builds, silently wrong equations in release). Overflow
// is now detected and reported as an error located at the item.

const TOO_LARGE: &str = "too large for exact rational arithmetic";

#[test]
fn coefficient_product_overflow_is_an_error() {
    assert_rejected(
        &cl_with_energy("EA * d(u1, x)^2 * 1e18 * 1e18 * 1e18"),
        &[TOO_LARGE],
    );
}

#[test]
fn coefficient_power_overflow_is_an_error() {
    assert_rejected(&cl_with_energy("1e13^3 * EA * d(u1, x)^2"), &[TOO_LARGE]);
}

#[test]
fn coefficient_sum_overflow_is_an_error() {
    assert_rejected(
        &cl_with_energy(
            "(1/9223372036854775807 + 1/9223372036854775806 + 1/9223372036854775805) * EA * d(u1, x)^2",
        ),
        &[TOO_LARGE],
    );
}
