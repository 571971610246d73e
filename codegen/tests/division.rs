//! Division by constants (issue 12): quotients of constants are
//! coefficients (negative powers of constants in the weight domain),
//! simplified as such, and evaluate to the same numbers as the equivalent
//! description written without division.

use kanegen::ir::{DerivedSystem, Rational, WeightMonomial, WeightPoly};
use kanegen::sym::{Atom, Expr, Q};
use kanegen_runtime::assemble::{AssembleError, KernelContext};
use kanegen_runtime::frequencies::{Frozen, SteadyModel, steady_spin};
use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::nalgebra::DMatrix;
use std::collections::BTreeMap;

const TAPERED: &str = include_str!("fixtures/tapered.kane");

fn derive(src: &str) -> DerivedSystem {
    kanegen::derive_source(src, "test.kane")
        .unwrap_or_else(|e| panic!("{e}"))
        .system
}

/// The shipped CL model with its density replaced.
fn cl_with_density(density: &str) -> String {
    kanegen::models::shipped("cl")
        .unwrap()
        .replace("density rho;", &format!("density {density};"))
}

/// The first mass term of the first equation family: its (constant)
/// motion coefficient and its kernel's weight. Collection moves a common
/// numeric factor of the weight into the motion coefficient.
fn mass_term(sys: &DerivedSystem) -> (Rational, WeightPoly) {
    let t = sys.equations[0]
        .terms
        .iter()
        .find(|t| t.kind == kanegen::ir::TermKind::Mass)
        .expect("a mass term");
    assert_eq!(t.motion.terms.len(), 1);
    assert!(t.motion.terms[0].factors.is_empty());
    (t.motion.terms[0].coeff, t.kernel.integrand.weight.clone())
}

fn mono(num: i64, den: i64, x_power: u32, constants: &[(&str, i32)]) -> WeightMonomial {
    WeightMonomial {
        coeff: Rational::new(num, den),
        x_power,
        constants: constants
            .iter()
            .map(|(c, p)| ((*c).to_string(), *p))
            .collect(),
    }
}

#[test]
fn cube_over_l_lowers_like_the_square() {
    let a = derive(&cl_with_density("rho * L^3 / L"));
    let b = derive(&cl_with_density("rho * L^2"));
    assert_eq!(a, b);
    let (c, w) = mass_term(&a);
    assert_eq!(c, Rational::ONE);
    assert_eq!(w.terms, vec![mono(1, 1, 0, &[("L", 2), ("rho", 1)])]);
}

#[test]
fn l_over_l_is_one() {
    assert_eq!(
        derive(&cl_with_density("rho * L / L")),
        derive(&cl_with_density("rho"))
    );
    assert_eq!(
        derive(&cl_with_density("rho * (EA * L^2) / (L * EA) / L")),
        derive(&cl_with_density("rho"))
    );
}

#[test]
fn one_over_two_l_is_a_half_times_l_to_the_minus_one() {
    let sys = derive(&cl_with_density("rho / (2 * L)"));
    let (c, w) = mass_term(&sys);
    assert_eq!(c, Rational::new(1, 2));
    assert_eq!(w.terms, vec![mono(1, 1, 0, &[("L", -1), ("rho", 1)])]);
    // The same in the symbolic engine: 1/(2 L) = 1/2 L^-1.
    let two_l = Expr::atom(Atom::Const(0)).scale(Q::int(2));
    let inv = two_l.recip_constant().expect("a product of constants");
    assert_eq!(inv.terms().len(), 1);
    assert_eq!(inv.terms()[0].coeff, Q::new(1, 2));
    assert_eq!(inv.terms()[0].atoms, vec![(Atom::Const(0), -1)]);
    assert!(inv.mul(&two_l).as_number() == Some(Q::ONE));
    // Not invertible: sums, the spatial variable, zero.
    assert!(two_l.add(&Expr::one()).recip_constant().is_none());
    assert!(Expr::atom(Atom::Var(0)).recip_constant().is_none());
    assert!(Expr::zero().recip_constant().is_none());
}

#[test]
fn x_over_l_weight_and_json_round_trip() {
    let sys = derive(TAPERED);
    // rho (1 - x/(2 L)) = 1/2 (2 rho - rho x L^-1)
    let (c, w) = mass_term(&sys);
    assert_eq!(c, Rational::new(1, 2));
    assert_eq!(
        w.terms,
        vec![
            mono(2, 1, 0, &[("rho", 1)]),
            mono(-1, 1, 1, &[("L", -1), ("rho", 1)]),
        ]
    );
    let json = serde_json::to_string(&sys).unwrap();
    assert!(json.contains(r#"["L",-1]"#), "{json}");
    let back: DerivedSystem = serde_json::from_str(&json).unwrap();
    assert_eq!(back, sys);
    // A power written by an older (unsigned) generator still reads.
    let old: WeightMonomial =
        serde_json::from_str(r#"{"coeff":{"num":1,"den":1},"x_power":2,"constants":[["L",3]]}"#)
            .unwrap();
    assert_eq!(old, mono(1, 1, 2, &[("L", 3)]));
}

/// Values of the constants; the fixture's mode counts (2 axial, 4 bending).
fn params(extra: &[(&str, f64)]) -> Parameters {
    let mut constants: BTreeMap<String, f64> =
        [("L", 7.5), ("rho", 1.3), ("EA", 2.1e5), ("EIzz", 3.7e3)]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
    for (k, v) in extra {
        constants.insert((*k).to_string(), *v);
    }
    let mode_counts = [("s".to_string(), 2), ("u2".to_string(), 4)].into();
    Parameters {
        constants,
        mode_counts,
        ..Parameters::default()
    }
}

/// Every signal and rate nonzero, so every term contributes.
fn busy_motion() -> Vec<[f64; 2]> {
    (0..6)
        .map(|k| [0.3 + 0.11 * k as f64, -0.2 + 0.07 * k as f64])
        .collect()
}

fn assert_close(what: &str, a: &DMatrix<f64>, b: &DMatrix<f64>) {
    assert_eq!(a.shape(), b.shape(), "{what}");
    let scale = a.amax().max(b.amax());
    let err = (a - b).amax();
    assert!(
        err <= 1e-12 * scale,
        "{what}: max difference {err:e} relative to {scale:e}"
    );
}

/// `x / (2*L)` evaluates to the same matrices as `x * Linv / 2` with a
/// constant `Linv = 1/L`: mass, gyroscopic, stiffness (elastic and
/// motion-dependent, including the swapped double integrals), forcing, and
/// the natural frequencies of a steady spin; 1e-12 relative.
#[test]
fn x_over_l_evaluates_like_a_reciprocal_constant() {
    let l: f64 = 7.5;
    let with_division = derive(TAPERED);
    let src = TAPERED
        .replace(
            "constants L, rho, EA, EIzz;",
            "constants L, Linv, rho, EA, EIzz;",
        )
        .replace("x / (2 * L)", "x * Linv / 2");
    assert_ne!(src, TAPERED);
    let without = derive(&src);
    let p_div = params(&[]);
    let p_inv = params(&[("Linv", 1.0 / l)]);
    let a = GenericSystem::new(&with_division, &p_div, Frozen(busy_motion())).unwrap();
    let b = GenericSystem::new(&without, &p_inv, Frozen(busy_motion())).unwrap();
    assert_close("mass", a.mass_matrix(), b.mass_matrix());
    assert_close(
        "elastic stiffness",
        a.elastic_stiffness(),
        b.elastic_stiffness(),
    );
    assert_close("stiffness", &a.stiffness_at(0.0), &b.stiffness_at(0.0));
    assert_close("gyroscopic", &a.gyroscopic_at(0.0), &b.gyroscopic_at(0.0));
    let (fa, fb) = (a.forcing_at(0.0), b.forcing_at(0.0));
    assert_close(
        "forcing",
        &DMatrix::from_column_slice(fa.len(), 1, fa.as_slice()),
        &DMatrix::from_column_slice(fb.len(), 1, fb.as_slice()),
    );
    // The taper matters: the uniform beam's mass matrix differs.
    let uniform = derive(&TAPERED.replace("x / (2 * L)", "0"));
    let u = GenericSystem::new(&uniform, &p_div, Frozen(busy_motion())).unwrap();
    assert!((a.mass_matrix() - u.mass_matrix()).amax() > 1e-3 * u.mass_matrix().amax());

    let spin = steady_spin("w3", 1.7);
    let opts = Default::default();
    let fa = SteadyModel::new(&with_division, &p_div)
        .unwrap()
        .analyze(&spin, &opts)
        .unwrap()
        .frequencies();
    let fb = SteadyModel::new(&without, &p_inv)
        .unwrap()
        .analyze(&spin, &opts)
        .unwrap()
        .frequencies();
    assert_eq!(fa.len(), fb.len());
    for (x, y) in fa.iter().zip(&fb) {
        assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{x} vs {y}");
    }
}

/// Weights evaluate `L^-1` as `1 / L`, and refuse a zero divisor.
#[test]
fn negative_powers_evaluate_and_zero_divisors_are_refused() {
    let w = WeightPoly {
        terms: vec![mono(3, 2, 2, &[("EA", 1), ("L", -3)])],
    };
    let value = w.eval(0.5, &|c| if c == "L" { 2.0 } else { 5.0 });
    assert!((value - 1.5 * 0.25 * 5.0 / 8.0).abs() < 1e-15);
    let constants: BTreeMap<String, f64> = [("EA".to_string(), 5.0), ("L".to_string(), 0.0)].into();
    let ctx = KernelContext::with_upper(constants, 1.0).unwrap();
    assert!(matches!(
        ctx.eval_weight(&w, 0.5),
        Err(AssembleError::DivisionByConstant { ref name, .. }) if name == "L"
    ));
}

/// Division by something that is not constant and survives `check` (a
/// sum) is refused by `derive`, located.
#[test]
fn division_by_a_sum_is_located() {
    let src = cl_with_density("rho / (L + EA)");
    let msg = kanegen::derive_source(&src, "sum.kane")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("expected a product of constants and numbers to divide by, found a sum")
            && msg.contains("sum.kane:"),
        "{msg}"
    );
    // A sum that is a product after all is fine.
    assert_eq!(
        derive(&cl_with_density("rho * L / (2 * L - L)")),
        derive(&cl_with_density("rho"))
    );
}

/// Quotients print as fractions: `x/(2 L)` in text, `\frac{x}{2 L}` in LaTeX.
#[test]
fn quotients_print_as_fractions() {
    use kanegen::audit::notation::{Style, expr, weight};
    let d = kanegen::derive_source(TAPERED, "tapered.kane").unwrap();
    let names = &d.kinematics.names;
    // density rho (1 - x/(2 L))
    assert_eq!(
        expr(names, &d.kinematics.density, Style::Text),
        "-rho x/(2 L) + rho"
    );
    let l = Expr::atom(Atom::Const(0));
    let x = Expr::atom(Atom::Var(0));
    let e = x
        .mul(&l.scale(Q::int(2)).recip_constant().unwrap())
        .sub(&l.pow(2).recip_constant().unwrap().scale(Q::int(3)));
    assert_eq!(expr(names, &e, Style::Text), "-3/L^2 + x/(2 L)");
    assert_eq!(
        expr(names, &e, Style::Latex),
        "-\\frac{3}{L^{2}} + \\frac{x}{2 L}"
    );
    let w = WeightPoly {
        terms: vec![mono(-1, 3, 1, &[("EA", 1), ("L", -1)])],
    };
    assert_eq!(weight(names, &w, "x", Style::Text), "-EA x/(3 L)");
    assert_eq!(weight(names, &w, "x", Style::Latex), "-\\frac{EA x}{3 L}");
}
