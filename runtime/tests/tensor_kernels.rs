//! Kernels over four mode indices (terms with products of coordinates, and
//! the outputs of higher-order models), against closed forms.

use kanegen_runtime::assemble::{KernelContext, kernel_tensor, output_term_tensor};
use kanegen_runtime::ir::{
    CoordRef, Domain, Index, Integrand, Kernel, ModeFactor, OutputTerm, Rational, WeightMonomial,
    WeightPoly,
};
use kanegen_runtime::modes::Polynomial;
use std::collections::BTreeMap;

const L: f64 = 2.0;

fn x_power(p: u32) -> WeightPoly {
    WeightPoly {
        terms: vec![WeightMonomial {
            coeff: Rational::ONE,
            x_power: p,
            constants: vec![],
        }],
    }
}

fn slopes(fields: &[(&str, Index)]) -> Vec<ModeFactor> {
    fields
        .iter()
        .map(|(f, i)| ModeFactor {
            field: (*f).into(),
            index: *i,
            derivative: 1,
        })
        .collect()
}

fn context() -> KernelContext<'static> {
    let constants = BTreeMap::from([("L".to_string(), L)]);
    KernelContext::with_upper(constants, L)
        .unwrap()
        .with_field("a", &Polynomial, 3)
        .with_field("b", &Polynomial, 2)
}

/// `phi_k' = (k + 2) / L (x/L)^(k + 1)` for the polynomial family.
fn slope_coeff(k: usize) -> (f64, f64) {
    ((k + 2) as f64 / L, (k + 1) as f64)
}

#[test]
fn four_index_integral_matches_the_closed_form() {
    // int_0^L x phi_a,i' phi_b,j' phi_a,k' phi_b,l' dx
    //   = prod(c_m) L^2 / (sum e_m + 2), c_m, e_m from `slope_coeff`.
    let kernel = Kernel {
        domain: Domain::Integral,
        integrand: Integrand {
            weight: x_power(1),
            modes: slopes(&[
                ("a", Index::I),
                ("b", Index::J),
                ("a", Index::K),
                ("b", Index::L),
            ]),
            nested: vec![],
        },
    };
    let ctx = context();
    let t = kernel_tensor(&kernel, Some("a"), &["b", "a", "b"], &ctx).unwrap();
    assert_eq!(t.dims, [3, 2, 3, 2]);
    for i in 0..3 {
        for j in 0..2 {
            for k in 0..3 {
                for l in 0..2 {
                    let cs = [i, j, k, l].map(slope_coeff);
                    let c: f64 = cs.iter().map(|c| c.0).product();
                    let e: f64 = cs.iter().map(|c| c.1).sum();
                    let exact = c * L.powi(2) / (e + 2.0);
                    let got = t.get([i, j, k, l]);
                    assert!(
                        (got - exact).abs() <= 1e-13 * exact.abs(),
                        "({i},{j},{k},{l}): {got} vs {exact}"
                    );
                }
            }
        }
    }
}

#[test]
fn nested_four_index_integral_matches_the_closed_form() {
    // int_0^L phi_a,i' phi_a,j' [int_0^x phi_b,k' phi_b,l' ds] dx
    //   = c_i c_j c_k c_l L / (e_k + e_l + 1) * L / (e_i + e_j + e_k + e_l + 2).
    let inner = Integrand {
        weight: x_power(0),
        modes: slopes(&[("b", Index::K), ("b", Index::L)]),
        nested: vec![],
    };
    let kernel = Kernel {
        domain: Domain::Integral,
        integrand: Integrand {
            weight: x_power(0),
            modes: slopes(&[("a", Index::I), ("a", Index::J)]),
            nested: vec![inner],
        },
    };
    let ctx = context();
    let t = kernel_tensor(&kernel, Some("a"), &["a", "b", "b"], &ctx).unwrap();
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..2 {
                for l in 0..2 {
                    let cs = [i, j, k, l].map(slope_coeff);
                    let c: f64 = cs.iter().map(|c| c.0).product();
                    let ekl = cs[2].1 + cs[3].1;
                    let e: f64 = cs.iter().map(|c| c.1).sum();
                    let exact = c * L / (ekl + 1.0) * L / (e + 2.0);
                    let got = t.get([i, j, k, l]);
                    assert!(
                        (got - exact).abs() <= 1e-12 * exact.abs(),
                        "({i},{j},{k},{l}): {got} vs {exact}"
                    );
                }
            }
        }
    }
}

#[test]
fn an_index_without_a_field_is_refused() {
    let kernel = Kernel {
        domain: Domain::Integral,
        integrand: Integrand {
            weight: x_power(0),
            modes: slopes(&[("a", Index::I), ("a", Index::L)]),
            nested: vec![],
        },
    };
    let ctx = context();
    let e = kernel_tensor(&kernel, Some("a"), &["a"], &ctx).unwrap_err();
    assert!(e.to_string().contains("index L"), "{e}");
}

#[test]
fn quartic_output_term_at_the_tip() {
    // -1/8 int_0^L (phi_i' phi_j' phi_k' phi_l') dx over one field at the
    // tip (a foreshortening of degree 4): the same closed form as above with
    // x^0.
    let term = OutputTerm {
        coordinates: vec![
            CoordRef {
                field: "a".into(),
                order: 0,
            };
            4
        ],
        kernel: Kernel {
            domain: Domain::Point {
                at: WeightPoly {
                    terms: vec![WeightMonomial {
                        coeff: Rational::ONE,
                        x_power: 0,
                        constants: vec![("L".into(), 1)],
                    }],
                },
            },
            integrand: Integrand {
                weight: x_power(0),
                modes: vec![],
                nested: vec![Integrand {
                    weight: x_power(0),
                    modes: slopes(&[
                        ("a", Index::I),
                        ("a", Index::J),
                        ("a", Index::K),
                        ("a", Index::L),
                    ]),
                    nested: vec![],
                }],
            },
        },
    };
    let ctx = context();
    let t = output_term_tensor(&term, &ctx).unwrap();
    assert_eq!(t.dims, [3, 3, 3, 3]);
    let cs = [2, 0, 1, 2].map(slope_coeff);
    let c: f64 = cs.iter().map(|c| c.0).product();
    let e: f64 = cs.iter().map(|c| c.1).sum();
    let exact = c * L / (e + 1.0);
    let got = t.get([2, 0, 1, 2]);
    assert!((got - exact).abs() <= 1e-12 * exact, "{got} vs {exact}");
}
