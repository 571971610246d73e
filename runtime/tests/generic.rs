//! The generic (dynamic-size) path on hand-built derived systems, and the
//! kernel assembly it rests on.

use kanegen_runtime::assemble::{AssembleError, KernelContext, kernel_matrix};
use kanegen_runtime::generic::{GenericError, GenericSystem, Parameters};
use kanegen_runtime::ir::*;
use kanegen_runtime::modes::{Cantilever, ModeFamily, cantilever_root};
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use std::collections::BTreeMap;

fn mono(coeff: Rational, x_power: u32, constants: &[(&str, i32)]) -> WeightMonomial {
    WeightMonomial {
        coeff,
        x_power,
        constants: constants
            .iter()
            .map(|(c, p)| ((*c).to_owned(), *p))
            .collect(),
    }
}

fn poly(terms: Vec<WeightMonomial>) -> WeightPoly {
    WeightPoly { terms }
}

fn modes(list: &[(&str, Index, u8)]) -> Vec<ModeFactor> {
    list.iter()
        .map(|(f, i, d)| ModeFactor {
            field: (*f).to_owned(),
            index: *i,
            derivative: *d,
        })
        .collect()
}

fn integral(weight: WeightPoly, m: &[(&str, Index, u8)]) -> Kernel {
    Kernel {
        domain: Domain::Integral,
        integrand: Integrand {
            weight,
            modes: modes(m),
            nested: vec![],
        },
    }
}

fn one() -> MotionPoly {
    MotionPoly {
        terms: vec![MotionMonomial {
            coeff: Rational::ONE,
            factors: vec![],
        }],
    }
}

fn signal_poly(coeff: Rational, factors: &[(u8, u8, u32)]) -> MotionPoly {
    MotionPoly {
        terms: vec![MotionMonomial {
            coeff,
            factors: factors
                .iter()
                .map(|(s, d, p)| {
                    (
                        SignalRef {
                            signal: *s,
                            derivative: *d,
                        },
                        *p,
                    )
                })
                .collect(),
        }],
    }
}

fn coord(field: &str, order: u8) -> Option<CoordRef> {
    Some(CoordRef {
        field: field.into(),
        order,
    })
}

const I: Index = Index::I;
const J: Index = Index::J;

/// One in-plane bending field `u2` (plus an axial field `s` that tests may
/// switch off), spinning about a3: mass, elastic stiffness, centrifugal
/// softening `-w3^2 M`, an (artificial) gyroscopic term `w1 M`, and the
/// forcing `-dw3 int rho x phi_i`.
fn beam() -> DerivedSystem {
    let rho = || poly(vec![mono(Rational::ONE, 0, &[("rho", 1)])]);
    let u2_terms = vec![
        Term {
            kind: TermKind::Mass,
            coordinate: coord("u2", 2),
            products: Vec::new(),
            motion: one(),
            kernel: integral(rho(), &[("u2", I, 0), ("u2", J, 0)]),
        },
        Term {
            kind: TermKind::Gyroscopic,
            coordinate: coord("u2", 1),
            products: Vec::new(),
            motion: signal_poly(Rational::ONE, &[(0, 0, 1)]),
            kernel: integral(rho(), &[("u2", I, 0), ("u2", J, 0)]),
        },
        Term {
            kind: TermKind::Stiffness,
            coordinate: coord("u2", 0),
            products: Vec::new(),
            motion: one(),
            kernel: integral(
                poly(vec![mono(Rational::ONE, 0, &[("EI", 1)])]),
                &[("u2", I, 2), ("u2", J, 2)],
            ),
        },
        Term {
            kind: TermKind::StiffnessCorrection,
            coordinate: coord("u2", 0),
            products: Vec::new(),
            motion: signal_poly(Rational::new(-1, 1), &[(2, 0, 2)]),
            kernel: integral(rho(), &[("u2", I, 0), ("u2", J, 0)]),
        },
        Term {
            kind: TermKind::StiffnessCorrection,
            coordinate: coord("s", 0),
            products: Vec::new(),
            motion: signal_poly(Rational::ONE, &[(2, 1, 1)]),
            kernel: integral(rho(), &[("u2", I, 0), ("s", J, 0)]),
        },
        Term {
            kind: TermKind::Forcing,
            coordinate: None,
            products: Vec::new(),
            motion: signal_poly(Rational::new(-1, 1), &[(2, 1, 1)]),
            kernel: integral(
                poly(vec![mono(Rational::ONE, 1, &[("rho", 1)])]),
                &[("u2", I, 0)],
            ),
        },
    ];
    let s_terms = vec![
        Term {
            kind: TermKind::Mass,
            coordinate: coord("s", 2),
            products: Vec::new(),
            motion: one(),
            kernel: integral(rho(), &[("s", I, 0), ("s", J, 0)]),
        },
        Term {
            kind: TermKind::Stiffness,
            coordinate: coord("s", 0),
            products: Vec::new(),
            motion: one(),
            kernel: integral(
                poly(vec![mono(Rational::ONE, 0, &[("EA", 1)])]),
                &[("s", I, 1), ("s", J, 1)],
            ),
        },
    ];
    let tip = |field: &str| Output {
        name: format!("tip_{field}"),
        terms: vec![OutputTerm {
            coordinates: vec![coord(field, 0).unwrap()],
            kernel: Kernel {
                domain: Domain::Point {
                    at: poly(vec![mono(Rational::ONE, 0, &[("L", 1)])]),
                },
                integrand: Integrand {
                    weight: poly(vec![mono(Rational::ONE, 0, &[])]),
                    modes: modes(&[(field, I, 0)]),
                    nested: vec![],
                },
            },
        }],
    };
    let mut shortening = tip("s");
    shortening.name = "tip_u1".into();
    shortening.terms.push(OutputTerm {
        coordinates: vec![coord("u2", 0).unwrap(), coord("u2", 0).unwrap()],
        kernel: integral(
            poly(vec![mono(Rational::new(-1, 2), 0, &[])]),
            &[("u2", I, 1), ("u2", J, 1)],
        ),
    });
    DerivedSystem {
        model: "test".into(),
        constants: vec!["L".into(), "rho".into(), "EI".into(), "EA".into()],
        signals: ["w1", "w2", "w3", "v1", "v2", "v3"]
            .map(String::from)
            .to_vec(),
        fields: vec![
            FieldInfo {
                name: "s".into(),
                family: "axial".into(),
                count: "mu1".into(),
                direction: Some(0),
                max_derivative: 1,
            },
            FieldInfo {
                name: "u2".into(),
                family: "bending".into(),
                count: "mu2".into(),
                direction: Some(1),
                max_derivative: 2,
            },
        ],
        domain_upper: poly(vec![mono(Rational::ONE, 0, &[("L", 1)])]),
        equations: vec![
            EquationFamily {
                field: "s".into(),
                terms: s_terms,
            },
            EquationFamily {
                field: "u2".into(),
                terms: u2_terms,
            },
        ],
        outputs: vec![shortening, tip("u2")],
        order: 1,
        free_speeds: Vec::new(),
        inputs: Vec::new(),
    }
}

fn params(mu1: usize, mu2: usize) -> Parameters {
    Parameters {
        constants: [("L", 10.0), ("rho", 1.2), ("EI", 1.4e4), ("EA", 2.8e7)]
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .collect(),
        mode_counts: [("mu1".to_owned(), mu1), ("u2".to_owned(), mu2)]
            .into_iter()
            .collect(),
        ..Parameters::default()
    }
}

fn spin(w1: f64, w3: f64, dw3: f64) -> impl Fn(f64, &mut [[f64; 2]]) {
    move |_t: f64, m: &mut [[f64; 2]]| {
        m[0] = [w1, 0.0];
        m[2] = [w3, dw3];
    }
}

fn frequencies(m: &DMatrix<f64>, k: &DMatrix<f64>) -> Vec<f64> {
    let l = m.clone().cholesky().unwrap().l();
    let li = l.clone().try_inverse().unwrap();
    let a = &li * k * li.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let mut w: Vec<f64> = SymmetricEigen::new(a)
        .eigenvalues
        .iter()
        .map(|l| l.sqrt())
        .collect();
    w.sort_by(f64::total_cmp);
    w
}

#[test]
fn first_bending_frequency_at_rest() {
    let sys = GenericSystem::new(&beam(), &params(0, 12), spin(0.0, 0.0, 0.0)).unwrap();
    assert_eq!(sys.coordinate_layout().len(), 1);
    assert_eq!(sys.coordinate_layout()[0].field, "u2");
    assert_eq!(sys.coordinate_count(), 12);
    assert_eq!(sys.dim().0, 24);
    let w = frequencies(sys.mass_matrix(), &sys.stiffness_at(0.0));
    let (ei, rho, l) = (1.4e4_f64, 1.2_f64, 10.0_f64);
    for k in 0..12 {
        let exact = cantilever_root(k).powi(2) * (ei / (rho * l.powi(4))).sqrt();
        assert!(
            (w[k] - exact).abs() / exact < 1e-10,
            "mode {k}: {} vs {exact}",
            w[k]
        );
    }
    assert!((w[0] - 3.80).abs() < 0.01);
    // Orthonormal modes: M = rho L I.
    let m = sys.mass_matrix();
    assert!((m - DMatrix::identity(12, 12) * (rho * l)).amax() < 1e-11);
}

#[test]
fn centrifugal_softening_and_rhs_consistency() {
    let (w1, w3, dw3) = (0.3, 2.0, 0.5);
    let sys = GenericSystem::new(&beam(), &params(2, 6), spin(w1, w3, dw3)).unwrap();
    assert!(!sys.is_time_invariant());
    let n = sys.coordinate_count();
    assert_eq!(n, 8);
    let layout = sys.coordinate_layout();
    assert_eq!((layout[0].field.as_str(), layout[0].offset), ("s", 0));
    assert_eq!((layout[1].field.as_str(), layout[1].offset), ("u2", 2));
    // Softening: K(t) - K_elastic = -w3^2 M on the bending block.
    let k = sys.stiffness_at(0.0);
    let kel = sys.elastic_stiffness();
    let m = sys.mass_matrix();
    let diff = (&k - kel).view((2, 2), (6, 6)).into_owned() + m.view((2, 2), (6, 6)) * (w3 * w3);
    assert!(diff.amax() < 1e-9);
    // Forcing: -dw3 rho int x phi_i = -dw3 rho (-1)^i 2 L^2 / K_i^2.
    let f = sys.forcing_at(0.0);
    for i in 0..6 {
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        let exact = -dw3 * 1.2 * sign * 2.0 * 100.0 / cantilever_root(i).powi(2);
        assert!(
            (f[2 + i] - exact).abs() < 1e-12 * exact.abs().max(1.0),
            "{i}"
        );
    }
    assert!(f[0] == 0.0 && f[1] == 0.0);
    // rhs = J y + [0; M^-1 F], and the second half is M^-1 (F - G qd - K q).
    let y = DVector::from_fn(2 * n, |r, _| ((r * 7 + 3) % 11) as f64 * 1e-3 - 4e-3);
    let mut dy = DVector::zeros(2 * n);
    sys.rhs_inplace(1.5, &y, &mut dy);
    let mut jac = DMatrix::zeros(2 * n, 2 * n);
    sys.jacobian_inplace(1.5, &mut jac);
    let minv_f = m.clone().lu().solve(&f).unwrap();
    let mut expect = &jac * &y;
    expect.rows_mut(n, n).add_assign_from(&minv_f);
    assert!((&dy - &expect).amax() < 1e-9 * expect.amax());
    let g = sys.gyroscopic_at(1.5);
    let r = &f - &g * y.rows(n, n) - &k * y.rows(0, n);
    let qdd = m.clone().lu().solve(&r).unwrap();
    assert!((dy.rows(n, n) - &qdd).amax() < 1e-9 * qdd.amax());
    assert_eq!(dy.rows(0, n), y.rows(n, n));
    assert!(sys.spectral_radius_bound(0.0).unwrap() > 760.0);
    // Bad input: NaN, no panic.
    let mut short = DVector::zeros(3);
    sys.rhs_inplace(0.0, &DVector::zeros(3), &mut short);
    assert!(short.iter().all(|v| v.is_nan()));
}

trait AddAssignFrom {
    fn add_assign_from(&mut self, other: &DVector<f64>);
}
impl<S: nalgebra::StorageMut<f64, nalgebra::Dyn, nalgebra::U1>> AddAssignFrom
    for nalgebra::Matrix<f64, nalgebra::Dyn, nalgebra::U1, S>
{
    fn add_assign_from(&mut self, other: &DVector<f64>) {
        for (a, b) in self.iter_mut().zip(other.iter()) {
            *a += b;
        }
    }
}

#[test]
fn outputs_energies_and_time_invariance() {
    let sys = GenericSystem::new(&beam(), &params(2, 4), spin(0.0, 1.0, 0.0))
        .unwrap()
        .with_time_invariant(true);
    assert!(sys.is_time_invariant());
    assert_eq!(sys.output_names(), &["tip_u1", "tip_u2"]);
    let n = sys.coordinate_count();
    let mut y = DVector::zeros(2 * n);
    y[2] = 0.05; // first bending mode: tip 2 * 0.05
    y[0] = 0.001; // first axial mode: tip sqrt(2) * 0.001
    y[n + 3] = 0.2;
    let out = sys.evaluate_outputs(&y);
    assert!((out[1] - 0.1).abs() < 1e-14);
    // Shortening -1/2 int phi_0'^2 q^2 by direct quadrature.
    let grid = kanegen_runtime::quadrature::CompositeGrid::new(0.0, 10.0, 64, 16).unwrap();
    let i11 = grid.integrate(|x| Cantilever.eval(0, x, 10.0, 1).powi(2));
    let expect = std::f64::consts::SQRT_2 * 0.001 - 0.5 * i11 * 0.05 * 0.05;
    assert!((out[0] - expect).abs() < 1e-14, "{} vs {expect}", out[0]);
    // Energies.
    let ke = sys.kinetic_energy(&y);
    assert!((ke - 0.5 * 1.2 * 10.0 * 0.04).abs() < 1e-12);
    let se = sys.strain_energy(&y);
    let k0 = 1.4e4 * (cantilever_root(0) / 10.0).powi(4) * 10.0;
    let ks = 2.8e7 * (std::f64::consts::PI / 20.0).powi(2) * 10.0;
    let expect = 0.5 * (k0 * 0.05 * 0.05 + ks * 1e-6);
    assert!((se - expect).abs() < 1e-10 * expect);
    assert!(sys.kinetic_energy(&DVector::zeros(1)).is_nan());
}

#[test]
fn term_matrices_cover_kept_terms() {
    let tms = kanegen_runtime::generic::term_matrices(&beam(), &params(0, 3)).unwrap();
    // s family dropped, u2's coupling to s dropped: 5 of 8 terms kept.
    assert_eq!(tms.len(), 5);
    assert!(tms.iter().all(|t| t.equation == 1));
    assert_eq!(tms.last().unwrap().matrix.shape(), (3, 1));
}

#[test]
fn construction_errors() {
    let mut p = params(1, 2);
    p.constants.remove("EI");
    assert!(matches!(
        GenericSystem::new(&beam(), &p, spin(0.0, 0.0, 0.0)),
        Err(GenericError::Assemble {
            source: AssembleError::UnknownConstant { .. },
            ..
        })
    ));
    let mut p = params(1, 2);
    p.constants.remove("L");
    assert!(matches!(
        GenericSystem::new(&beam(), &p, spin(0.0, 0.0, 0.0)),
        Err(GenericError::Domain(_))
    ));
    let mut p = params(1, 2);
    p.mode_counts.remove("u2");
    assert!(matches!(
        GenericSystem::new(&beam(), &p, spin(0.0, 0.0, 0.0)),
        Err(GenericError::MissingModeCount { .. })
    ));
    let mut sys = beam();
    sys.fields[1].family = "nope".into();
    assert!(matches!(
        GenericSystem::new(&sys, &params(1, 2), spin(0.0, 0.0, 0.0)),
        Err(GenericError::UnknownFamily { .. })
    ));
    let mut sys = beam();
    sys.equations[1].terms[0].motion = signal_poly(Rational::ONE, &[(2, 0, 1)]);
    assert!(matches!(
        GenericSystem::new(&sys, &params(1, 2), spin(0.0, 0.0, 0.0)),
        Err(GenericError::NonConstantMass { .. })
    ));
    let mut sys = beam();
    sys.equations[1].terms[1].motion = signal_poly(Rational::ONE, &[(7, 0, 1)]);
    assert!(matches!(
        GenericSystem::new(&sys, &params(1, 2), spin(0.0, 0.0, 0.0)),
        Err(GenericError::InvalidSignal { .. })
    ));
    let mut sys = beam();
    // Mass of zero: singular.
    sys.equations[1].terms[0].kernel.integrand.weight = poly(vec![]);
    assert!(matches!(
        GenericSystem::new(&sys, &params(0, 2), spin(0.0, 0.0, 0.0)),
        Err(GenericError::SingularMass { .. })
    ));
}

/// A user family with a limited derivative order.
struct Limited;
impl ModeFamily for Limited {
    fn name(&self) -> &str {
        "limited"
    }
    fn max_derivative(&self) -> u8 {
        1
    }
    fn eval(&self, k: usize, x: f64, length: f64, derivative: u8) -> f64 {
        Cantilever.eval(k, x, length, derivative)
    }
}

fn ctx_with<'a>(family: &'a dyn ModeFamily, count: usize, l: f64) -> KernelContext<'a> {
    let constants: BTreeMap<String, f64> = [("L".to_owned(), l), ("rho".to_owned(), 1.0)]
        .into_iter()
        .collect();
    KernelContext::with_upper(constants, l)
        .unwrap()
        .with_field("u2", family, count)
}

#[test]
fn nested_kernel_matches_swapped_order() {
    // int_0^L x [int_0^x phi_i' phi_j' ds] dx = int_0^L (L^2 - s^2)/2 phi_i' phi_j' ds
    let l = 10.0;
    let ctx = ctx_with(&Cantilever, 10, l);
    let nested = Kernel {
        domain: Domain::Integral,
        integrand: Integrand {
            weight: poly(vec![mono(Rational::ONE, 1, &[])]),
            modes: vec![],
            nested: vec![Integrand {
                weight: poly(vec![mono(Rational::ONE, 0, &[])]),
                modes: modes(&[("u2", I, 1), ("u2", J, 1)]),
                nested: vec![],
            }],
        },
    };
    let swapped = integral(
        poly(vec![
            mono(Rational::new(1, 2), 0, &[("L", 2)]),
            mono(Rational::new(-1, 2), 2, &[]),
        ]),
        &[("u2", I, 1), ("u2", J, 1)],
    );
    let a = kernel_matrix(&nested, "u2", Some("u2"), &ctx).unwrap();
    let b = kernel_matrix(&swapped, "u2", Some("u2"), &ctx).unwrap();
    assert!(
        (&a - &b).amax() < 1e-11 * b.amax(),
        "{}",
        (&a - &b).amax() / b.amax()
    );
    // Point at L of int_0^x phi_i' phi_j' = the full integral.
    let point = Kernel {
        domain: Domain::Point {
            at: poly(vec![mono(Rational::ONE, 0, &[("L", 1)])]),
        },
        integrand: Integrand {
            weight: poly(vec![mono(Rational::ONE, 0, &[])]),
            modes: vec![],
            nested: vec![Integrand {
                weight: poly(vec![mono(Rational::ONE, 0, &[])]),
                modes: modes(&[("u2", I, 1), ("u2", J, 1)]),
                nested: vec![],
            }],
        },
    };
    let full = integral(
        poly(vec![mono(Rational::ONE, 0, &[])]),
        &[("u2", I, 1), ("u2", J, 1)],
    );
    let c = kernel_matrix(&point, "u2", Some("u2"), &ctx).unwrap();
    let d = kernel_matrix(&full, "u2", Some("u2"), &ctx).unwrap();
    assert!((&c - &d).amax() < 1e-12 * d.amax());
}

#[test]
fn kernel_errors() {
    let ctx = ctx_with(&Limited, 3, 1.0);
    let stiff = integral(
        poly(vec![mono(Rational::ONE, 0, &[])]),
        &[("u2", I, 2), ("u2", J, 2)],
    );
    assert!(matches!(
        kernel_matrix(&stiff, "u2", Some("u2"), &ctx),
        Err(AssembleError::DerivativeTooHigh { .. })
    ));
    let k = integral(
        poly(vec![mono(Rational::ONE, 0, &[("EI", 1)])]),
        &[("u2", I, 0)],
    );
    assert!(matches!(
        kernel_matrix(&k, "u2", None, &ctx),
        Err(AssembleError::UnknownConstant { .. })
    ));
    let k = integral(poly(vec![mono(Rational::ONE, 0, &[])]), &[("u2", J, 0)]);
    assert!(matches!(
        kernel_matrix(&k, "u2", None, &ctx),
        Err(AssembleError::IndexMismatch { .. })
    ));
    assert!(matches!(
        kernel_matrix(&k, "u3", Some("u2"), &ctx),
        Err(AssembleError::UnknownField { .. })
    ));
    assert!(KernelContext::with_upper(BTreeMap::new(), -1.0).is_err());
}

#[test]
fn forty_mode_stiffness_is_diagonal() {
    let l = 2.0;
    let ctx = ctx_with(&Cantilever, 40, l);
    let k = integral(
        poly(vec![mono(Rational::ONE, 0, &[])]),
        &[("u2", I, 2), ("u2", J, 2)],
    );
    let m = kernel_matrix(&k, "u2", Some("u2"), &ctx).unwrap();
    for i in 0..40 {
        let exact = (cantilever_root(i) / l).powi(4) * l;
        for j in 0..40 {
            let e = if i == j { exact } else { 0.0 };
            assert!((m[(i, j)] - e).abs() < 1e-10 * m.amax());
        }
        assert!((m[(i, i)] - exact).abs() < 1e-10 * exact);
    }
}

/// A motion by signal name binds to the system's signals: the same
/// right-hand side as the equivalent closure, and an unknown name is an
/// error naming the model's signals.
#[test]
fn motion_by_name() {
    use kanegen_runtime::profile::{Motion, Profile};
    let motion = Motion::at_rest()
        .with("w1", Profile::constant(0.3))
        .with("w3", Profile::ramp(0.5));
    let by_name = GenericSystem::with_motion(&beam(), &params(2, 6), &motion).unwrap();
    assert_eq!(by_name.signals(), ["w1", "w2", "w3", "v1", "v2", "v3"]);
    assert!(!by_name.is_time_invariant());
    let closure = GenericSystem::new(&beam(), &params(2, 6), |t: f64, m: &mut [[f64; 2]]| {
        m[0] = [0.3, 0.0];
        m[2] = [0.5 * t, 0.5];
    })
    .unwrap();
    let y = DVector::from_fn(16, |i, _| 1e-3 * (i as f64 + 1.0).sin());
    let (mut a, mut b) = (DVector::zeros(16), DVector::zeros(16));
    for t in [0.0, 0.7, 3.0] {
        by_name.rhs_inplace(t, &y, &mut a);
        closure.rhs_inplace(t, &y, &mut b);
        assert_eq!(a, b, "t = {t}");
        assert_eq!(by_name.motion_values(t)[2], [0.5 * t, 0.5]);
    }
    let steady = Motion::at_rest().with("w3", Profile::constant(2.0));
    let sys = GenericSystem::with_motion(&beam(), &params(2, 6), &steady).unwrap();
    assert!(sys.is_time_invariant());
    let unknown = Motion::at_rest().with("omega", Profile::constant(1.0));
    match GenericSystem::with_motion(&beam(), &params(2, 6), &unknown) {
        Err(GenericError::UnknownSignal(e)) => assert_eq!(
            e.to_string(),
            "unknown motion signal `omega` (the model's signals: w1, w2, w3, v1, v2, v3)"
        ),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("an unknown signal was accepted"),
    }
}
