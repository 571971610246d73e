//! The generic path on terms with products of state variables (a
//! higher-order model's terms, issue 15), on hand-built derived systems:
//! closed forms (Duffing's period by the AGM), a conserved energy, the
//! analytic Jacobian against finite differences, and the refusals of the
//! consumers that need a linear model.

use kanegen_runtime::frequencies::{FrequencyError, SteadyModel};
use kanegen_runtime::generic::{GenericError, GenericSystem, Parameters, term_matrices};
use kanegen_runtime::integrate::{Method, SolveError, SolverOptions, Stepper, solve};
use kanegen_runtime::ir::*;
use kanegen_runtime::modes::ModeFamily;
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::sync::Arc;

fn konst(c: f64) -> WeightPoly {
    // Rationals only: the test values are exact binary fractions.
    let den = 1024;
    WeightPoly {
        terms: vec![WeightMonomial {
            coeff: Rational::new((c * f64::from(den)).round() as i64, i64::from(den)),
            x_power: 0,
            constants: vec![],
        }],
    }
}

fn weight_x(c: i64, x_power: u32) -> WeightPoly {
    WeightPoly {
        terms: vec![WeightMonomial {
            coeff: Rational::new(c, 1),
            x_power,
            constants: vec![],
        }],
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

/// `coeff * signal^power` (value, not rate).
fn signal(coeff: i64, s: u8, power: u32) -> MotionPoly {
    MotionPoly {
        terms: vec![MotionMonomial {
            coeff: Rational::new(coeff, 1),
            factors: vec![(
                SignalRef {
                    signal: s,
                    derivative: 0,
                },
                power,
            )],
        }],
    }
}

fn c(field: &str, order: u8) -> CoordRef {
    CoordRef {
        field: field.into(),
        order,
    }
}

/// A kernel `int_0^1 weight * prod phi` with the mode factors `(field,
/// index, x-derivative)`.
fn kernel(weight: WeightPoly, modes: &[(&str, Index, u8)]) -> Kernel {
    let mut modes: Vec<ModeFactor> = modes
        .iter()
        .map(|(f, i, d)| ModeFactor {
            field: (*f).into(),
            index: *i,
            derivative: *d,
        })
        .collect();
    modes.sort();
    Kernel {
        domain: Domain::Integral,
        integrand: Integrand {
            weight,
            modes,
            nested: vec![],
        },
    }
}

/// A term; `factors` in the table's order (first = `coordinate`).
fn term(kind: TermKind, factors: &[CoordRef], motion: MotionPoly, kernel: Kernel) -> Term {
    Term {
        kind,
        coordinate: factors.first().cloned(),
        products: factors.iter().skip(1).cloned().collect(),
        motion,
        kernel,
    }
}

/// The constant mode `phi = 1`: kernels are then their weights' integrals,
/// and a one-mode system is a scalar equation written with tensors.
struct Unit;
impl ModeFamily for Unit {
    fn name(&self) -> &str {
        "unit"
    }
    fn max_derivative(&self) -> u8 {
        0
    }
    fn eval(&self, _k: usize, _x: f64, _length: f64, derivative: u8) -> f64 {
        if derivative == 0 { 1.0 } else { 0.0 }
    }
}

/// A one-field system `w` of `unit` modes with these terms.
fn scalar_system(terms: Vec<Term>) -> DerivedSystem {
    DerivedSystem {
        model: "scalar".into(),
        constants: vec![],
        signals: vec!["w3".into()],
        fields: vec![FieldInfo {
            name: "w".into(),
            family: "unit".into(),
            count: "mu".into(),
            direction: None,
            max_derivative: 0,
        }],
        domain_upper: konst(1.0),
        equations: vec![EquationFamily {
            field: "w".into(),
            terms,
        }],
        outputs: vec![Output {
            name: "q".into(),
            terms: vec![OutputTerm {
                coordinates: vec![c("w", 0)],
                kernel: kernel(konst(1.0), &[("w", Index::I, 0)]),
            }],
        }],
        order: 3,
        free_speeds: vec![],
        inputs: vec![],
    }
}

fn scalar_params() -> Parameters {
    let mut p = Parameters::default();
    p.mode_counts.insert("w".into(), 1);
    p.families
        .insert("w".into(), Arc::new(Unit) as Arc<dyn ModeFamily>);
    p
}

fn at_rest(_t: f64, _v: &mut [[f64; 2]]) {}

type Rest = fn(f64, &mut [[f64; 2]]);

const IJ: [(&str, Index, u8); 2] = [("w", Index::I, 0), ("w", Index::J, 0)];
const IJKL: [(&str, Index, u8); 4] = [
    ("w", Index::I, 0),
    ("w", Index::J, 0),
    ("w", Index::K, 0),
    ("w", Index::L, 0),
];

/// `m qdd + k q + k3 q^3 = 0`.
fn duffing(m: f64, k: f64, k3: f64) -> GenericSystem<Rest> {
    let sys = scalar_system(vec![
        term(TermKind::Mass, &[c("w", 2)], one(), kernel(konst(m), &IJ)),
        term(
            TermKind::Stiffness,
            &[c("w", 0)],
            one(),
            kernel(konst(k), &IJ),
        ),
        term(
            TermKind::Stiffness,
            &[c("w", 0), c("w", 0), c("w", 0)],
            one(),
            kernel(konst(k3), &IJKL),
        ),
    ]);
    GenericSystem::new(&sys, &scalar_params(), at_rest as Rest).expect("duffing")
}

/// The complete elliptic integral of the first kind, `K(m) = pi / (2
/// AGM(1, sqrt(1 - m)))` (parameter `m = k^2`). The AGM converges
/// quadratically; 4 ulp is the stop, since in floating point `a` and `b`
/// may settle one ulp apart and never meet (a tighter test loops forever).
fn elliptic_k(m: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (1.0 - m).sqrt());
    for _ in 0..64 {
        if (a - b).abs() <= 4.0 * f64::EPSILON * a {
            break;
        }
        (a, b) = (0.5 * (a + b), (a * b).sqrt());
    }
    std::f64::consts::PI / (a + b)
}

/// Times of the upward zero crossings of `y[0]`, located by bisection on
/// the method's dense output to 1e-13.
fn upward_crossings<S: FirstOrderSystem<Dim = nalgebra::Dyn>>(
    sys: &S,
    y0: &DVector<f64>,
    t_end: f64,
    options: SolverOptions,
) -> Vec<f64> {
    let mut stepper = Stepper::new(sys, 0.0, y0, t_end, options).expect("stepper");
    let mut out = y0.clone();
    let mut crossings = Vec::new();
    let mut prev = y0[0];
    loop {
        match stepper.step().expect("step") {
            kanegen_runtime::integrate::StepStatus::Finished => break,
            kanegen_runtime::integrate::StepStatus::Accepted => {}
            _ => continue,
        }
        let now = stepper.y()[0];
        if prev < 0.0 && now >= 0.0 {
            let (mut a, mut b) = (stepper.t_prev(), stepper.t());
            while b - a > 1e-13 {
                let mid = 0.5 * (a + b);
                stepper.interpolate(mid, &mut out).expect("interpolate");
                if out[0] < 0.0 { a = mid } else { b = mid }
            }
            crossings.push(0.5 * (a + b));
        }
        prev = now;
    }
    crossings
}

/// (a) Duffing's period: `q = A cn(omega t, kappa)` with `omega^2 = (k + k3
/// A^2) / m`, `kappa^2 = k3 A^2 / (2 m omega^2)`, period `4 K(kappa^2) /
/// omega` (e.g. Nayfeh & Mook, *Nonlinear Oscillations*, 2.1). With `k3 A^2
/// = 2 k` the frequency is 38 % above the linear one, so the order-1 model
/// (period `2 pi sqrt(m / k)`) fails the tolerance by far. The period is
/// measured over 4 periods (upward zero crossings located on the dense
/// output) at rtol 1e-8: the methods' errors there are 1e-11 (Radau5),
/// 3e-9 (DOP853) and 1e-9 (SDIRK4) of a period (printed), so the tolerance
/// is 1e-6 relative, still 1e5 times below the order-1 model's 38 % error. (8 periods at rtol 1e-10
/// took a minute in debug builds: Radau5's steps grow as `rtol^(-1/4)`.)
#[test]
fn duffing_period_matches_the_elliptic_integral() {
    let (m, k, k3, amp) = (1.5, 2.0, 4.0, 1.0);
    let sys = duffing(m, k, k3);
    assert!(!sys.is_affine());
    let omega = ((k + k3 * amp * amp) / m).sqrt();
    let kappa2 = k3 * amp * amp / (2.0 * m * omega * omega);
    let period = 4.0 * elliptic_k(kappa2) / omega;
    let linear = 2.0 * std::f64::consts::PI * (m / k).sqrt();
    assert!((period - linear).abs() / period > 0.1, "the test must tell");
    let y0 = DVector::from_vec(vec![amp, 0.0]);
    for method in [Method::Radau5, Method::Dop853, Method::Sdirk4] {
        let mut options = SolverOptions::with_method(method);
        options.rtol = 1e-8;
        options.atol = 1e-10;
        let x = upward_crossings(&sys, &y0, 4.9 * period, options);
        assert!(x.len() >= 5, "{method:?}: {} crossings", x.len());
        let measured = (x[4] - x[0]) / 4.0;
        let rel = (measured - period) / period;
        println!("{method:?}: period {measured:.15} closed form {period:.15} rel {rel:.2e}");
        assert!(
            rel.abs() < 1e-6,
            "{method:?}: relative period error {rel:e}"
        );
    }
}

/// `(m + c q^2) qdd + c q qd^2 + k q = 0`, the Lagrange equation of `T =
/// 1/2 (m + c q^2) qd^2`, `U = 1/2 k q^2`.
fn inertia_nonlinear(m: f64, cc: f64, k: f64) -> GenericSystem<Rest> {
    let sys = scalar_system(vec![
        term(TermKind::Mass, &[c("w", 2)], one(), kernel(konst(m), &IJ)),
        term(
            TermKind::Mass,
            &[c("w", 2), c("w", 0), c("w", 0)],
            one(),
            kernel(konst(cc), &IJKL),
        ),
        term(
            TermKind::Damping,
            &[c("w", 1), c("w", 1), c("w", 0)],
            one(),
            kernel(konst(cc), &IJKL),
        ),
        term(
            TermKind::Stiffness,
            &[c("w", 0)],
            one(),
            kernel(konst(k), &IJ),
        ),
    ]);
    GenericSystem::new(&sys, &scalar_params(), at_rest as Rest).expect("inertia")
}

/// (b) The energy `E = 1/2 (m + c q^2) qd^2 + 1/2 k q^2` (the system's own
/// `kinetic_energy + strain_energy`, checked against that formula) is
/// conserved by the exact flow; its drift over 10 periods bounds the
/// integrators' error: 1e-8 relative for Radau5 and DOP853 at rtol 1e-11,
/// 1e-6 for SDIRK4 (order 4, stage order 1) at rtol 1e-9. Without the
/// `c q qd^2` term (or with a constant mass) the energy changes by O(1):
/// checked.
#[test]
fn inertia_nonlinearity_conserves_energy() {
    let (m, cc, k) = (1.0, 2.0, 1.0);
    let sys = inertia_nonlinear(m, cc, k);
    let energy = |y: &DVector<f64>| {
        let (q, qd) = (y[0], y[1]);
        0.5 * (m + cc * q * q) * qd * qd + 0.5 * k * q * q
    };
    let y0 = DVector::from_vec(vec![1.0, 0.5]);
    let probe = DVector::from_vec(vec![0.7, -1.3]);
    let own = sys.kinetic_energy(&probe) + sys.strain_energy(&probe);
    assert!((own - energy(&probe)).abs() < 1e-14 * energy(&probe));
    let e0 = energy(&y0);
    let times: Vec<f64> = (1..=400).map(|i| f64::from(i) * 0.15).collect();
    for (method, rtol, bound) in [
        (Method::Radau5, 1e-11, 1e-8),
        (Method::Dop853, 1e-11, 1e-8),
        (Method::Sdirk4, 1e-9, 1e-6),
    ] {
        let mut options = SolverOptions::with_method(method);
        options.rtol = rtol;
        options.atol = rtol * 1e-2;
        let sol = solve(&sys, 0.0, &y0, &times, &options).expect("solve");
        let drift = sol
            .states
            .iter()
            .map(|y| (energy(y) - e0).abs() / e0)
            .fold(0.0, f64::max);
        println!(
            "{method:?}: max relative energy drift {drift:.2e} ({} steps)",
            sol.stats.steps
        );
        assert!(drift < bound, "{method:?}: drift {drift:e}");
    }
    // Dropping the gyroscopic part breaks conservation: the test can fail.
    let mut broken = scalar_system(vec![]);
    broken.equations[0].terms = vec![
        term(TermKind::Mass, &[c("w", 2)], one(), kernel(konst(m), &IJ)),
        term(
            TermKind::Mass,
            &[c("w", 2), c("w", 0), c("w", 0)],
            one(),
            kernel(konst(cc), &IJKL),
        ),
        term(
            TermKind::Stiffness,
            &[c("w", 0)],
            one(),
            kernel(konst(k), &IJ),
        ),
    ];
    let broken = GenericSystem::new(&broken, &scalar_params(), at_rest as Rest).unwrap();
    let mut options = SolverOptions::with_method(Method::Radau5);
    options.rtol = 1e-10;
    let sol = solve(&broken, 0.0, &y0, &times, &options).unwrap();
    let drift = sol
        .states
        .iter()
        .map(|y| (energy(y) - e0).abs() / e0)
        .fold(0.0, f64::max);
    assert!(drift > 1e-2, "without c q qd^2: drift {drift:e}");
}

/// Two fields of polynomial modes (`a`: 3 modes, `b`: 2) with every kind
/// of product term: configuration-dependent mass (degree 2 and 3), cubic
/// and quadratic stiffness, a motion-dependent stiffness correction, a
/// gyroscopic `w3 qd_j q_k` and a damping-kind `qd_j qd_k q_l`; and an
/// output of degree 3.
fn every_kind() -> DerivedSystem {
    let (a, b) = ("a", "b");
    let (i, j, k, l) = (Index::I, Index::J, Index::K, Index::L);
    let fam_a = vec![
        term(
            TermKind::Mass,
            &[c(a, 2)],
            one(),
            kernel(weight_x(1, 0), &[(a, i, 0), (a, j, 0)]),
        ),
        term(
            TermKind::Mass,
            &[c(b, 2), c(a, 0)],
            one(),
            kernel(weight_x(1, 1), &[(a, i, 1), (b, j, 0), (a, k, 1)]),
        ),
        term(
            TermKind::Mass,
            &[c(a, 2), c(a, 0), c(b, 0)],
            one(),
            kernel(
                weight_x(1, 0),
                &[(a, i, 1), (a, j, 1), (a, k, 1), (b, l, 0)],
            ),
        ),
        term(
            TermKind::Stiffness,
            &[c(a, 0)],
            one(),
            kernel(weight_x(30, 0), &[(a, i, 2), (a, j, 2)]),
        ),
        term(
            TermKind::Stiffness,
            &[c(a, 0), c(b, 0), c(a, 0)],
            one(),
            kernel(
                weight_x(3, 0),
                &[(a, i, 1), (a, j, 1), (b, k, 1), (a, l, 1)],
            ),
        ),
        term(
            TermKind::StiffnessCorrection,
            &[c(b, 0), c(a, 0)],
            signal(-2, 0, 2),
            kernel(weight_x(1, 1), &[(a, i, 0), (b, j, 1), (a, k, 0)]),
        ),
        term(
            TermKind::Gyroscopic,
            &[c(a, 1), c(b, 0)],
            signal(2, 0, 1),
            kernel(weight_x(1, 0), &[(a, i, 0), (a, j, 1), (b, k, 0)]),
        ),
        term(
            TermKind::Forcing,
            &[],
            signal(1, 0, 2),
            kernel(weight_x(1, 1), &[(a, i, 0)]),
        ),
    ];
    let fam_b = vec![
        term(
            TermKind::Mass,
            &[c(b, 2)],
            one(),
            kernel(weight_x(2, 0), &[(b, i, 0), (b, j, 0)]),
        ),
        term(
            TermKind::Mass,
            &[c(a, 2), c(a, 0)],
            one(),
            kernel(weight_x(1, 1), &[(a, j, 0), (b, i, 1), (a, k, 1)]),
        ),
        term(
            TermKind::Stiffness,
            &[c(b, 0)],
            one(),
            kernel(weight_x(20, 0), &[(b, i, 2), (b, j, 2)]),
        ),
        term(
            TermKind::Damping,
            &[c(b, 1), c(a, 1), c(b, 0)],
            one(),
            kernel(
                weight_x(1, 0),
                &[(b, i, 0), (b, j, 0), (a, k, 1), (b, l, 1)],
            ),
        ),
        term(
            TermKind::Stiffness,
            &[c(b, 0), c(b, 0), c(b, 0)],
            one(),
            kernel(
                weight_x(5, 0),
                &[(b, i, 1), (b, j, 1), (b, k, 1), (b, l, 1)],
            ),
        ),
    ];
    DerivedSystem {
        model: "every_kind".into(),
        constants: vec![],
        signals: vec!["w3".into()],
        fields: ["a", "b"]
            .iter()
            .map(|f| FieldInfo {
                name: (*f).into(),
                family: "polynomial".into(),
                count: format!("mu_{f}"),
                direction: None,
                max_derivative: 2,
            })
            .collect(),
        domain_upper: konst(1.0),
        equations: vec![
            EquationFamily {
                field: a.into(),
                terms: fam_a,
            },
            EquationFamily {
                field: b.into(),
                terms: fam_b,
            },
        ],
        outputs: vec![Output {
            name: "tip".into(),
            terms: vec![
                OutputTerm {
                    coordinates: vec![c(a, 0)],
                    kernel: Kernel {
                        domain: Domain::Point { at: konst(1.0) },
                        integrand: Integrand {
                            weight: weight_x(1, 0),
                            modes: vec![ModeFactor {
                                field: a.into(),
                                index: i,
                                derivative: 0,
                            }],
                            nested: vec![],
                        },
                    },
                },
                OutputTerm {
                    coordinates: vec![c(a, 0), c(b, 0), c(a, 0)],
                    kernel: kernel(weight_x(1, 0), &[(a, i, 1), (b, j, 1), (a, k, 1)]),
                },
            ],
        }],
        order: 3,
        free_speeds: vec![],
        inputs: vec![],
    }
}

fn every_params() -> Parameters {
    modes(3, 2)
}

fn modes(a: usize, b: usize) -> Parameters {
    let mut p = Parameters::default();
    p.mode_counts.insert("a".into(), a);
    p.mode_counts.insert("b".into(), b);
    p
}

fn spinning(t: f64, v: &mut [[f64; 2]]) {
    v[0] = [1.5 + 0.3 * t.sin(), 0.3 * t.cos()];
}

type Spin = fn(f64, &mut [[f64; 2]]);

/// (c) The analytic Jacobian against central differences of the
/// right-hand side, at a state where every product term matters. Step
/// `1e-6 (1 + |y_j|)`: truncation `~ h^2 |f'''|` and rounding `~ eps |f| /
/// h` are both below 1e-8 of the Jacobian's scale; tolerance 1e-6 of its
/// largest entry (a wrong sign or a missing factor of the product rule is
/// O(1) of the entry, hence caught).
#[test]
fn jacobian_matches_finite_differences() {
    let sys = GenericSystem::new(&every_kind(), &every_params(), spinning as Spin).unwrap();
    assert_eq!(sys.product_terms().len(), 8);
    assert!(!sys.is_affine());
    let n = sys.coordinate_count();
    assert_eq!(n, 5);
    let y = DVector::from_fn(2 * n, |r, _| 0.3 * ((r as f64) * 1.7 + 0.4).sin());
    let t = 0.8;
    let mut jac = DMatrix::zeros(2 * n, 2 * n);
    sys.jacobian_at_inplace(t, &y, &mut jac);
    let mut fd = DMatrix::zeros(2 * n, 2 * n);
    let (mut fp, mut fm) = (DVector::zeros(2 * n), DVector::zeros(2 * n));
    for j in 0..2 * n {
        let h = 1e-6 * (1.0 + y[j].abs());
        let (mut yp, mut ym) = (y.clone(), y.clone());
        yp[j] += h;
        ym[j] -= h;
        sys.rhs_inplace(t, &yp, &mut fp);
        sys.rhs_inplace(t, &ym, &mut fm);
        fd.set_column(j, &((&fp - &fm) / (2.0 * h)));
    }
    let scale = jac.amax();
    let err = (&jac - &fd).amax();
    println!("Jacobian vs central differences: {err:.2e} of scale {scale:.3}");
    assert!(err < 1e-6 * scale, "Jacobian error {err:e} (scale {scale})");
    // The nonlinear part is not negligible here (else the test is void):
    // the Jacobian at y differs from the one at 0 by far more than that.
    let mut at_zero = DMatrix::zeros(2 * n, 2 * n);
    sys.jacobian_inplace(t, &mut at_zero);
    assert!((&jac - &at_zero).amax() > 1e-2 * scale);
    // And the right-hand side solves the equations: M(q) qdd = rhs, checked
    // by finite differences of the linear-in-qdd structure is implied by
    // the Jacobian; the output of degree 3 is a polynomial in q.
    let out = sys.evaluate_outputs(&y);
    let out2 = sys.evaluate_outputs(&(&y * 2.0));
    // Linear part doubles, cubic part is multiplied by 8.
    let lin = sys.evaluate_outputs(&(&y * 1e-7))[0] / 1e-7;
    let cubic = out[0] - lin;
    assert!(cubic.abs() > 1e-6, "cubic output part {cubic}");
    assert!((out2[0] - (2.0 * lin + 8.0 * cubic)).abs() < 1e-9 * out2[0].abs().max(1.0));
    assert_eq!(sys.output_names(), ["tip"]);
}

/// Radau5 and SDIRK4 integrate the system with every kind of product term
/// and agree with DOP853 (to 1e-5 of the state's scale at rtol 1e-9; they
/// differ by about 4e-7 of it, printed, against O(1) without the product
/// terms): the Newton iterations converge on a
/// nonlinear, time-varying system; Auto runs (and never picks the exact
/// propagator). Two `a` modes and one `b` mode, from a state of size 0.2:
/// the polynomial modes' Hilbert-like mass matrix makes the 3 + 2 system
/// stiff (~1200 rad/s) and its arbitrary, non-conservative product terms
/// drive it into a singularity (`M(q)` or a blow-up) near t = 0.45 from
/// the Jacobian test's initial state, where every method stops alike; this
/// smaller system stays regular over the 2 s. The product terms change the
/// solution by O(1) of its scale (checked against the same system without
/// them), so agreement is not the linear part's.
#[test]
fn implicit_methods_agree_on_a_nonlinear_system() {
    let sys = GenericSystem::new(&every_kind(), &modes(2, 1), spinning as Spin).unwrap();
    let n = sys.coordinate_count();
    let y0 = DVector::from_fn(2 * n, |r, _| 0.2 * ((r as f64) + 1.0).cos());
    let times: Vec<f64> = (1..=20).map(|i| f64::from(i) * 0.1).collect();
    let run = |sys: &GenericSystem<Spin>, method| {
        let mut o = SolverOptions::with_method(method);
        o.rtol = 1e-9;
        o.atol = 1e-11;
        solve(sys, 0.0, &y0, &times, &o).expect("solve")
    };
    let reference = run(&sys, Method::Dop853);
    let scale = reference
        .states
        .iter()
        .map(|y| y.amax())
        .fold(0.0, f64::max);
    let distance = |a: &[DVector<f64>]| {
        a.iter()
            .zip(&reference.states)
            .map(|(a, b)| (a - b).amax())
            .fold(0.0, f64::max)
    };
    let mut linear_only = every_kind();
    for family in &mut linear_only.equations {
        family.terms.retain(|t| t.products.is_empty());
    }
    linear_only.order = 1;
    let linear = GenericSystem::new(&linear_only, &modes(2, 1), spinning as Spin).unwrap();
    assert!(linear.is_affine());
    let without = distance(&run(&linear, Method::Dop853).states);
    println!("without the product terms: {without:.2e} (scale {scale:.3})");
    assert!(without > 0.1 * scale, "the product terms must matter");
    for method in [Method::Radau5, Method::Sdirk4, Method::Auto] {
        let sol = run(&sys, method);
        let err = distance(&sol.states);
        println!(
            "{method:?}: max difference to DOP853 {err:.2e} (scale {scale:.3}), {} steps",
            sol.stats.steps
        );
        assert!(err < 1e-5 * scale, "{method:?}: {err:e}");
    }
    // A constant motion makes it time invariant, yet Auto must not use the
    // exact propagator (which refuses it).
    let still = GenericSystem::new(&every_kind(), &modes(2, 1), at_rest as Rest)
        .unwrap()
        .with_time_invariant(true);
    let mut o = SolverOptions::with_method(Method::Auto);
    o.rtol = 1e-8;
    let sol =
        solve(&still, 0.0, &y0, &times, &o).expect("auto on a time-invariant nonlinear system");
    assert_eq!(sol.states.len(), times.len());
    let exact = solve(
        &still,
        0.0,
        &y0,
        &times,
        &SolverOptions::with_method(Method::Exact),
    );
    let message = exact.err().map(|e| e.error.to_string()).unwrap_or_default();
    assert!(message.contains("affine"), "{message}");
}

/// (e) Consumers of the linear form refuse products, with messages that
/// say so: Magnus (an exponential method), the exact propagator, the
/// eigen-analysis (which could only give the order-1 model's frequencies,
/// its linearization about the undeformed state) and `term_matrices`.
#[test]
fn linear_consumers_refuse_products() {
    let sys = duffing(1.0, 1.0, 1.0);
    let y0 = DVector::from_vec(vec![0.5, 0.0]);
    let Err(err) = Stepper::new(
        &sys,
        0.0,
        &y0,
        1.0,
        SolverOptions::with_method(Method::Magnus4),
    ) else {
        panic!("magnus must refuse")
    };
    let SolveError::InvalidInput { reason } = &err else {
        panic!("{err}")
    };
    assert!(
        reason.contains("Magnus4") && reason.contains("affine"),
        "{reason}"
    );

    let Err(err) = SteadyModel::from_system(&sys, BTreeMap::new()) else {
        panic!("frequencies must refuse")
    };
    assert!(
        matches!(err, FrequencyError::Nonlinear { order: 3, .. }),
        "{err}"
    );
    let message = err.to_string();
    assert!(
        message.contains("order 3") && message.contains("order 1"),
        "{message}"
    );

    let derived = scalar_system(vec![
        term(TermKind::Mass, &[c("w", 2)], one(), kernel(konst(1.0), &IJ)),
        term(
            TermKind::Stiffness,
            &[c("w", 0), c("w", 0), c("w", 0)],
            one(),
            kernel(konst(1.0), &IJKL),
        ),
    ]);
    let Err(err) = term_matrices(&derived, &scalar_params()) else {
        panic!("term_matrices must refuse")
    };
    assert!(
        matches!(err, GenericError::ProductTerm { degree: 3, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("order"), "{err}");
    // An acceleration among the further factors is not a valid term.
    let bad = scalar_system(vec![
        term(TermKind::Mass, &[c("w", 2)], one(), kernel(konst(1.0), &IJ)),
        term(
            TermKind::Mass,
            &[c("w", 0), c("w", 2)],
            one(),
            kernel(konst(1.0), &IJKL[..3]),
        ),
    ]);
    assert!(matches!(
        GenericSystem::new(&bad, &scalar_params(), at_rest as Rest),
        Err(GenericError::InvalidCoordinateOrder { order: 2, .. })
    ));
}
