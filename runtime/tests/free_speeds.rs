//! The generic path on free rigid speeds (issue 14, the run time), on the
//! shipped `examples/models/hub-beam.kane` derived by the generator: the
//! HDV beam clamped at radius `R` on a hub of polar inertia `J`, `w3` free,
//! driven by the input torque `T` (physics.md section 7).
//!
//! State layout (see `kanegen_runtime::generic`): `q = [s, u2, u3, theta3]`,
//! `y = [q, qdot]`, so `w3 = y[n + theta3's index]`.

use kanegen_runtime::generic::{GenericError, GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::modes::family_by_name;
use kanegen_runtime::profile::{BoundMotion, Motion, Profile};
use kanegen_runtime::quadrature::gauss_rule;
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

#[path = "common/hub_beam.rs"]
mod hub_beam;

use hub_beam::{hub_beam, prescribed_spin};

const L: f64 = 10.0;
const RHO: f64 = 1.2;
const R: f64 = 0.5;

fn params(constants: &[(&str, f64)], counts: [usize; 3]) -> Parameters {
    let mut c: BTreeMap<String, f64> = [
        ("L", L),
        ("rho", RHO),
        ("EA", 2.8e7),
        ("EIzz", 1.4e4),
        ("EIyy", 1.4e4),
        ("R", R),
        ("J", 100.0),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    for (k, v) in constants {
        c.insert((*k).to_string(), *v);
    }
    Parameters {
        constants: c,
        mode_counts: [("s", counts[0]), ("u2", counts[1]), ("u3", counts[2])]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        ..Parameters::default()
    }
}

fn build(system: &DerivedSystem, p: &Parameters, motion: &Motion) -> GenericSystem<BoundMotion> {
    GenericSystem::with_motion(system, p, motion).unwrap()
}

fn tight(method: Method, rtol: f64) -> SolverOptions {
    let mut o = SolverOptions::with_method(method);
    o.rtol = rtol;
    o.atol = rtol * 1e-3;
    o
}

/// `int_0^L (R + x)^a phi_k(x) dx` of a shipped family, by a 40-point
/// Gauss rule (exact to rounding for these smooth integrands).
fn moment(family: &str, k: usize, a: i32) -> f64 {
    let f = family_by_name(family).unwrap();
    gauss_rule(40)
        .unwrap()
        .integrate(0.0, L, |x| (R + x).powi(a) * f.eval(k, x, L, 0))
}

/// Put the axial coordinates (the first `count`) at their quasi-static
/// stretch (`sdd = 0`, by Newton on the Jacobian's block) so that the
/// stiff axial modes do not ring from the start (a tight tolerance would
/// resolve their oscillation).
fn settle_axial(sys: &GenericSystem<BoundMotion>, y: &mut DVector<f64>, count: usize) {
    let dim = y.len();
    let n = dim / 2;
    let mut f = DVector::zeros(dim);
    let mut jac = DMatrix::zeros(dim, dim);
    for _ in 0..4 {
        sys.rhs_inplace(0.0, y, &mut f);
        sys.jacobian_at_inplace(0.0, y, &mut jac);
        let a = jac.view((n, 0), (count, count)).into_owned();
        let r = f.rows(n, count).into_owned();
        let ds = a.lu().solve(&r).unwrap();
        for k in 0..count {
            y[k] -= ds[k];
        }
    }
}

fn times(t_end: f64, count: usize) -> Vec<f64> {
    (0..=count)
        .map(|i| t_end * i as f64 / count as f64)
        .collect()
}

#[test]
fn layout_outputs_and_the_hub_row() {
    let d = hub_beam();
    let p = params(&[], [1, 2, 0]);
    let sys = build(&d, &p, &Motion::at_rest());
    assert_eq!(sys.coordinate_count(), 4);
    let free = sys.free_coordinates();
    assert_eq!(free.len(), 1);
    assert_eq!(
        (free[0].speed.as_str(), free[0].angle.as_str()),
        ("w3", "theta3")
    );
    assert_eq!(free[0].index, 3);
    let names = sys.output_names();
    assert_eq!(&names[..2], &["w3", "theta3"]);
    assert!(!sys.is_affine());

    // The hub row of the mass matrix against physics.md section 7 (H_1):
    // M[theta, theta] = J + rho int (R+x)^2, M[theta, u2_j] = rho int
    // (R+x) phi_j, and the configuration-dependent 2 rho int (R+x) phi_s s.
    // Tolerance 1e-12 relative (quadrature of polynomials and modes).
    let m = sys.mass_matrix();
    let a = 3;
    let i0 = 100.0 + RHO * ((R + L).powi(3) - R.powi(3)) / 3.0;
    assert!((m[(a, a)] - i0).abs() < 1e-12 * i0, "{} vs {i0}", m[(a, a)]);
    for j in 0..2 {
        let b = RHO * moment("bending", j, 1);
        assert!(
            (m[(a, 1 + j)] - b).abs() < 1e-12 * i0,
            "{} vs {b}",
            m[(a, 1 + j)]
        );
        // Symmetric: the beam's equations carry (R + x) dw3.
        assert!((m[(1 + j, a)] - b).abs() < 1e-12 * i0);
    }
    let mut y = DVector::zeros(8);
    y[0] = 0.01;
    let mq = sys.mass_matrix_at(&y);
    let s1 = 2.0 * RHO * moment("axial", 0, 1) * 0.01;
    assert!(
        (mq[(a, a)] - m[(a, a)] - s1).abs() < 1e-12 * i0,
        "{} vs {s1}",
        mq[(a, a)] - m[(a, a)]
    );
}

/// `H_1 = (J + rho int (R+x)^2) w3 + rho int (R+x) u2_t + 2 w3 rho int (R+x) s`
/// from the mode functions (physics.md section 7; the order-1 hub equation
/// is exactly `dH_1/dt = T`).
fn h1(y: &DVector<f64>, j: f64, counts: [usize; 3]) -> f64 {
    let n = counts.iter().sum::<usize>() + 1;
    let w3 = y[2 * n - 1];
    let mut h = (j + RHO * ((R + L).powi(3) - R.powi(3)) / 3.0) * w3;
    for k in 0..counts[1] {
        h += RHO * moment("bending", k, 1) * y[n + counts[0] + k];
    }
    for k in 0..counts[0] {
        h += 2.0 * w3 * RHO * moment("axial", k, 1) * y[k];
    }
    h
}

#[test]
fn torque_free_angular_momentum_is_conserved() {
    let d = hub_beam();
    let counts = [1, 2, 0];
    let p = params(&[], counts);
    let sys = build(&d, &p, &Motion::at_rest());
    let n = sys.coordinate_count();
    let mut y0 = DVector::zeros(2 * n);
    y0[1] = 0.05; // u2 mode 1
    y0[2] = -0.01; // u2 mode 2
    y0[2 * n - 1] = 1.0; // w3
    settle_axial(&sys, &mut y0, counts[0]);
    let t = times(100.0, 200);
    // rtol 1e-10 with atol 1e-9: the residual axial ringing (~1e-9, at
    // 760 rad/s) is left to Radau5's damping instead of being resolved
    // (which costs ~3e4 steps per second at atol 1e-14).
    let mut o = tight(Method::Radau5, 1e-10);
    o.atol = 1e-9;
    let sol = solve(&sys, 0.0, &y0, &t, &o).unwrap();
    let h0 = h1(&y0, 100.0, counts);
    let drift = sol
        .states
        .iter()
        .map(|y| ((h1(y, 100.0, counts) - h0) / h0).abs())
        .fold(0.0, f64::max);
    let w_end = sol.states.last().unwrap()[2 * n - 1];
    eprintln!(
        "H_1 relative drift over 100 s (radau5, rtol 1e-10, atol 1e-9): {drift:e}; w3(100) = {w_end}; steps {}",
        sol.stats.steps
    );
    // Tolerance 1e-10: H_1 is an exact invariant of the order-1 equations.
    assert!(drift < 1e-10, "{drift:e}");
    // The beam did exchange momentum with the hub.
    assert!((w_end - 1.0).abs() > 1e-6, "{w_end}");
}

#[test]
fn infinite_hub_inertia_is_the_prescribed_spin() {
    let omega = 2.0;
    let counts = [1, 2, 0];
    let free = build(
        &hub_beam(),
        &params(&[("J", 1e12)], counts),
        &Motion::at_rest(),
    );
    let fixed_d = prescribed_spin();
    let fixed = build(
        &fixed_d,
        &params(&[], counts),
        &Motion::at_rest().with("w3", Profile::constant(omega)),
    );
    let n = free.coordinate_count();
    let ne = fixed.coordinate_count();
    assert_eq!(n, ne + 1);
    let mut y0 = DVector::zeros(2 * n);
    let mut z0 = DVector::zeros(2 * ne);
    for (k, v) in [(1, 0.05), (2, -0.01)] {
        y0[k] = v;
        z0[k] = v;
    }
    y0[2 * n - 1] = omega;
    settle_axial(&free, &mut y0, counts[0]);
    z0[0] = y0[0];
    let t = times(5.0, 500);
    let o = tight(Method::Radau5, 1e-11);
    let a = solve(&free, 0.0, &y0, &t, &o).unwrap();
    let b = solve(&fixed, 0.0, &z0, &t, &o).unwrap();
    let tip = |s: &dyn Fn(&DVector<f64>) -> Vec<f64>, y: &DVector<f64>, names: &[&str]| {
        let k = names.iter().position(|n| *n == "tip_u2").unwrap();
        s(y)[k]
    };
    let (mut err, mut peak) = (0.0_f64, 0.0_f64);
    for (ya, yb) in a.states.iter().zip(&b.states) {
        let ua = tip(&|y| free.evaluate_outputs(y), ya, free.output_names());
        let ub = tip(&|y| fixed.evaluate_outputs(y), yb, fixed.output_names());
        err = err.max((ua - ub).abs());
        peak = peak.max(ub.abs());
    }
    eprintln!(
        "J = 1e12 vs prescribed spin: max |tip_u2 diff| / peak = {:e}",
        err / peak
    );
    // Tolerance 1e-8 relative to the peak: J = 1e12 changes w3 by ~1e-12,
    // the rest is the integrators' tolerance (rtol 1e-11).
    assert!(err < 1e-8 * peak, "{err:e} of {peak:e}");
}

#[test]
fn rigid_beam_spins_up_as_a_rigid_body() {
    let torque = 100.0;
    let j = 10.0;
    let counts = [1, 2, 1];
    let p = params(
        &[("J", j), ("EIzz", 1e12), ("EIyy", 1e12), ("EA", 1e14)],
        counts,
    );
    let sys = build(
        &hub_beam(),
        &p,
        &Motion::at_rest().with("T", Profile::constant(torque)),
    );
    let n = sys.coordinate_count();
    let y0 = DVector::zeros(2 * n);
    let t = times(2.0, 20);
    // atol 1e-6: the elastic coordinates (~1e-7) are not resolved, their
    // stiff transients left to Radau5's damping; w3 and theta3 are.
    let mut o = tight(Method::Radau5, 1e-10);
    o.atol = 1e-6;
    let sol = solve(&sys, 0.0, &y0, &t, &o).unwrap();
    let inertia = j + RHO * ((R + L).powi(3) - R.powi(3)) / 3.0;
    let mut worst = 0.0_f64;
    for (ti, y) in t.iter().zip(&sol.states).skip(1) {
        let expected = torque * ti / inertia;
        worst = worst.max((y[2 * n - 1] - expected).abs() / expected);
        // theta3 = T t^2 / (2 I).
        let theta = torque * ti * ti / (2.0 * inertia);
        assert!((y[n - 1] - theta).abs() < 1e-6 * theta.max(1e-3));
    }
    eprintln!("stiff beam: worst relative error of w3(t) against T t / I: {worst:e}");
    // Tolerance 1e-6 (physics.md section 7, EI -> infinity).
    assert!(worst < 1e-6, "{worst:e}");
}

/// Kinetic energy to degree 2 in the elastic coordinates: `1/2 v^T M_s v`
/// over all rates `v = y[n..]` (elastic rates and `w3`), where `M_s` is the
/// mass matrix at `q` with its speed row replaced by its speed column (the
/// beam's equations keep the degree-1 part `int rho phi_i (s, -u2)` of the
/// couplings, the speed's own equation only their degree-0 part at order
/// 1), plus the centrifugal part `-1/2 q^T K_c(w3) q` of the stiffness
/// corrections with `w3^2` (`T ⊃ 1/2 w3^2 int rho (s^2 + u2^2 - (R+x) int
/// slope^2)`, whose gradient they are). Errors are of degree 3.
fn energy(sys: &GenericSystem<BoundMotion>, y: &DVector<f64>) -> f64 {
    let n = sys.coordinate_count();
    let a = n - 1;
    let mut m = sys.mass_matrix_at(y);
    for j in 0..a {
        m[(a, j)] = m[(j, a)];
    }
    let v = y.rows(n, n);
    let kinetic = 0.5 * v.dot(&(&m * v));
    let w3 = y[n + a];
    let mut kc = DMatrix::zeros(n, n);
    for t in sys.product_terms() {
        if t.free == [(a, 2)] && t.accel.is_none() && t.factors.len() == 1 {
            let f = &t.factors[0];
            if f.derivative != 0 {
                continue;
            }
            let c = t.motion.eval(&[]);
            for i in 0..t.tensor.dims[0] {
                for k in 0..f.count {
                    kc[(t.rows.start + i, f.offset + k)] += c * t.tensor.get([i, k, 0, 0]);
                }
            }
        }
    }
    let q = y.rows(0, n);
    kinetic - 0.5 * w3 * w3 * q.dot(&(&kc * q)) + sys.strain_energy(y)
}

/// `max_t |E(t) - E(0) - int_0^t T w3| ` and the peak energy, for the slew
/// `T = amplitude sin(pi t / 2)` over one period (accelerate, brake).
fn energy_balance(amplitude: f64) -> (f64, f64) {
    let counts = [1, 2, 0];
    let p = params(&[("J", 10.0)], counts);
    let motion = Motion::at_rest().with(
        "T",
        Profile::sine(amplitude, std::f64::consts::FRAC_PI_2, 0.0),
    );
    let sys = build(&hub_beam(), &p, &motion);
    let n = sys.coordinate_count();
    let y0 = DVector::zeros(2 * n);
    let count = 4000;
    let t = times(4.0, count);
    let sol = solve(&sys, 0.0, &y0, &t, &tight(Method::Radau5, 1e-11)).unwrap();
    let k_t = sys.signals().iter().position(|s| s == "T").unwrap();
    let power: Vec<f64> = t
        .iter()
        .zip(&sol.states)
        .map(|(ti, y)| sys.motion_values(*ti)[k_t][0] * y[2 * n - 1])
        .collect();
    // Work by Simpson's rule on the outputs (error ~ h^4, below 1e-12 here).
    let h = t[1] - t[0];
    let mut work = 0.0;
    let mut worst = 0.0_f64;
    let e0 = energy(&sys, &y0);
    for k in (2..=count).step_by(2) {
        work += h / 3.0 * (power[k - 2] + 4.0 * power[k - 1] + power[k]);
        let de = energy(&sys, &sol.states[k]) - e0;
        worst = worst.max((de - work).abs());
    }
    let peak = sol
        .states
        .iter()
        .map(|y| energy(&sys, y))
        .fold(0.0, f64::max);
    (worst, peak)
}

#[test]
fn torque_work_is_the_energy_change() {
    let (e20, p20) = energy_balance(20.0);
    let (e10, p10) = energy_balance(10.0);
    eprintln!(
        "energy: max |dE - W| = {e20:e} of peak {p20:e} (T0 = 20), {e10:e} of {p10:e} (T0 = 10), ratio {}",
        e20 / e10
    );
    // Tolerance 2e-6 of the peak energy at T0 = 20 (strain energy ~5% of
    // it): the order-1 equations balance energy up to terms of fourth
    // degree in the slew's amplitude (w3^2 q^2), and the mismatch scales
    // so (a factor 2^4 = 16 between the amplitudes, accepted 12..20), which
    // says it is the truncation, not the integrator or the energy.
    assert!(e20 < 2e-6 * p20, "{e20:e} of {p20:e}");
    let ratio = e20 / e10;
    assert!((12.0..20.0).contains(&ratio), "{ratio}");
}

#[test]
fn refusals() {
    // Exponential methods need an affine system.
    let sys = build(&hub_beam(), &params(&[], [1, 1, 0]), &Motion::at_rest());
    let n = sys.coordinate_count();
    let mut y0 = DVector::zeros(2 * n);
    y0[2 * n - 1] = 1.0;
    let e = solve(
        &sys,
        0.0,
        &y0,
        &[1.0],
        &SolverOptions::with_method(Method::Magnus4),
    )
    .err()
    .unwrap();
    assert!(
        e.error.to_string().contains("is_affine() == false"),
        "{}",
        e.error
    );
    // A second derivative of a free speed is refused by name.
    let mut d = hub_beam();
    let eq = d.equations.len() - 1;
    let term = d.equations[eq]
        .terms
        .iter_mut()
        .find(|t| {
            t.motion
                .terms
                .iter()
                .any(|m| m.factors.iter().any(|(s, _)| s.signal == 2))
        })
        .unwrap();
    for m in &mut term.motion.terms {
        for (s, _) in &mut m.factors {
            if s.signal == 2 {
                s.derivative = 2;
            }
        }
    }
    let e = GenericSystem::new(
        &d,
        &params(&[], [1, 1, 0]),
        |_t: f64, _v: &mut [[f64; 2]]| {},
    )
    .err()
    .unwrap();
    assert!(matches!(e, GenericError::FreeSpeed { .. }), "{e}");
    assert!(e.to_string().contains("`w3`"), "{e}");
}

#[test]
fn jacobian_matches_finite_differences() {
    let motion = Motion::at_rest().with("T", Profile::constant(3.0));
    let sys = build(&hub_beam(), &params(&[("J", 10.0)], [1, 2, 1]), &motion);
    let dim = 2 * sys.coordinate_count();
    let y: DVector<f64> = DVector::from_fn(dim, |i, _| 0.01 * (i as f64 + 1.0).sin());
    let mut y = y;
    y[dim - 1] = 1.3;
    let mut jac = DMatrix::zeros(dim, dim);
    sys.jacobian_at_inplace(0.0, &y, &mut jac);
    let mut fd = DMatrix::zeros(dim, dim);
    let (mut fp, mut fm) = (DVector::zeros(dim), DVector::zeros(dim));
    for j in 0..dim {
        let h = 1e-6 * y[j].abs().max(1e-3);
        let (mut yp, mut ym) = (y.clone(), y.clone());
        yp[j] += h;
        ym[j] -= h;
        sys.rhs_inplace(0.0, &yp, &mut fp);
        sys.rhs_inplace(0.0, &ym, &mut fm);
        fd.set_column(j, &((&fp - &fm) / (2.0 * h)));
    }
    let err = (&jac - &fd).amax();
    let scale = fd.amax();
    eprintln!("Jacobian vs central differences: max error {err:e} of {scale:e}");
    for i in 0..dim {
        for j in 0..dim {
            let e = (jac[(i, j)] - fd[(i, j)]).abs();
            if e > 1e-6 * scale {
                eprintln!("  ({i}, {j}): {} vs {}", jac[(i, j)], fd[(i, j)]);
            }
        }
    }
    // Tolerance 1e-6 of the largest entry (central differences, h ~ 1e-6 |y|).
    assert!(err < 1e-6 * scale);
}
