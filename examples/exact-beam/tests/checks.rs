//! The exact beam's own checks: frequencies at rest, large-deflection
//! statics against the elastica, mesh and time-step convergence, and
//! agreement with kanegen's linear HDV at small amplitude; and, at large
//! amplitude, kanegen's order 3 and its linearization-error estimate
//! against the beam (issue 15's goals).

use std::path::Path;

use kanegen_engine::{Scene, linearization};
use kanegen_exact_beam::compare::{Request, compare};
use kanegen_exact_beam::{Beam, Model, Motion, Response, Settings, simulate};

/// Clamped-free beam eigenvalues `beta_k L` (physics.md section 1).
const BETA_L: [f64; 3] = [1.8751040687, 4.6940911330, 7.8547574382];

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// `max_t |a - b| / max_t |b|` of two tip histories on the same grid.
fn history_diff(a: &Response, b: &Response) -> f64 {
    assert_eq!(a.times.len(), b.times.len());
    a.tip_u2
        .iter()
        .zip(&b.tip_u2)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / b.peak_u2()
}

/// The first three bending frequencies and the first axial one of the seed
/// beam at rest, against the continuum values `(beta_k L)^2 sqrt(EI/(rho
/// L^4))` and `pi/2 sqrt(EA/rho)/L`. Cubic Hermite elements converge as
/// `h^4` in frequency; at 16 elements the measured errors are 1.3e-7,
/// 5.1e-6 and 4.0e-5 (bending) and 1.4e-11 (axial), so the tolerances
/// 1e-6, 2e-5, 1e-4 and 1e-9 hold with margin yet fail for any wrong mass
/// or stiffness term (those shift frequencies by percents). At 8 elements
/// the third bending error must be at least 8 times larger (order >= 3).
#[test]
fn frequencies_at_rest() {
    let beam = Beam::seed();
    let w0 = (beam.ei / (beam.rho * beam.length.powi(4))).sqrt();
    let (axial, bending) = Model::new(beam, 16).unwrap().frequencies_at_rest().unwrap();
    let (_, bending8) = Model::new(beam, 8).unwrap().frequencies_at_rest().unwrap();
    let axial_exact = std::f64::consts::FRAC_PI_2 * (beam.ea / beam.rho).sqrt() / beam.length;
    println!("axial {} vs {axial_exact}", axial[0]);
    assert!(rel(axial[0], axial_exact) < 1e-9, "axial {}", axial[0]);
    for (k, (tol, bl)) in [1e-6, 2e-5, 1e-4].iter().zip(BETA_L).enumerate() {
        let exact = bl * bl * w0;
        println!(
            "bending {}: {} vs {exact}: rel {:.2e} (8 elements {:.2e})",
            k + 1,
            bending[k],
            rel(bending[k], exact),
            rel(bending8[k], exact)
        );
        assert!(rel(bending[k], exact) < *tol, "bending mode {}", k + 1);
    }
    let exact3 = BETA_L[2] * BETA_L[2] * w0;
    assert!(rel(bending8[2], exact3) > 8.0 * rel(bending[2], exact3));
}

/// The extensible elastica of a cantilever under a dead tip load `P`
/// perpendicular to the undeformed beam, with the same constitutive law as
/// the beam (`N = EA eps`, `M = EI kappa`, kappa = d theta / dX):
/// `EI theta'' = -P (1 + eps) cos theta`, `eps = P sin(theta) / EA`,
/// `theta(0) = 0`, `theta'(L) = 0`, `x' = (1 + eps) cos theta`,
/// `y' = (1 + eps) sin theta`. Solved by shooting on `theta'(0)` (bisection
/// on `[0, 1.01 P L / EI]`: the root moment `P x_tip` is at most `P L (1 +
/// eps)`) with ode_solvers' RK4 at 20000 steps (global error ~1e-15).
/// Returns the tip displacement `(x_tip - L, y_tip) / L`.
fn elastica(beam: &Beam, p: f64) -> (f64, f64) {
    use ode_solvers::{Rk4, System, Vector4};
    struct Ode {
        p: f64,
        ei: f64,
        ea: f64,
    }
    impl System<f64, Vector4<f64>> for Ode {
        fn system(&self, _x: f64, y: &Vector4<f64>, dy: &mut Vector4<f64>) {
            // y = (theta, theta', x, y)
            let eps = self.p * y[0].sin() / self.ea;
            dy[0] = y[1];
            dy[1] = -self.p * (1.0 + eps) * y[0].cos() / self.ei;
            dy[2] = (1.0 + eps) * y[0].cos();
            dy[3] = (1.0 + eps) * y[0].sin();
        }
    }
    let shoot = |k0: f64| -> Vector4<f64> {
        let ode = Ode {
            p,
            ei: beam.ei,
            ea: beam.ea,
        };
        let mut s = Rk4::new(
            ode,
            0.0,
            Vector4::new(0.0, k0, 0.0, 0.0),
            beam.length,
            beam.length / 20000.0,
        );
        s.integrate().unwrap();
        *s.y_out().last().unwrap()
    };
    let (mut lo, mut hi) = (0.0, 1.01 * p * beam.length / beam.ei);
    assert!(shoot(lo)[1] < 0.0 && shoot(hi)[1] > 0.0, "bracket");
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if shoot(mid)[1] < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let y = shoot(0.5 * (lo + hi));
    ((y[2] - beam.length) / beam.length, y[3] / beam.length)
}

/// Large-deflection statics: the tip-loaded cantilever at `P L^2/EI` = 1, 3,
/// 10 (tip rotations up to 1.3 rad) against the elastica above. The
/// elastica's inextensible values (Bisshopp & Drucker 1945: y/L = 0.3017,
/// 0.6033, 0.8106, (L - x)/L = 0.0564, 0.2544, 0.5550) check the shooting
/// to their 4 digits (EA = 2.8e7 stretches by at most 5e-5 here). The beam
/// at 16 elements converges as h^4 (measured: 8 -> 16 -> 32 elements
/// change u2/L at load 10 by 1.5e-3, then 7.4e-5), so 2e-4 of L bounds its
/// error with margin and fails for a wrong strain measure (a
/// small-deflection curvature is off by 5 % of L at load 10).
#[test]
fn statics_match_the_elastica() {
    let beam = Beam::seed();
    let model = Model::new(beam, 16).unwrap();
    let literature = [
        (1.0, 0.3017, 0.0564),
        (3.0, 0.6033, 0.2544),
        (10.0, 0.8106, 0.5550),
    ];
    for (alpha, y_lit, x_lit) in literature {
        let p = alpha * beam.ei / beam.length.powi(2);
        let (ex, ey) = elastica(&beam, p);
        assert!((ey - y_lit).abs() < 1e-4, "elastica y/L {ey} vs {y_lit}");
        assert!((-ex - x_lit).abs() < 1e-4, "elastica x/L {ex} vs {x_lit}");
        let q = model.static_tip_load([0.0, p], 20).unwrap();
        let [u1, u2] = model.tip_displacement(&q);
        let (u1, u2) = (u1 / beam.length, u2 / beam.length);
        println!(
            "P L^2/EI = {alpha}: beam ({u1:.7}, {u2:.7}), elastica ({ex:.7}, {ey:.7}): diff ({:.1e}, {:.1e})",
            u1 - ex,
            u2 - ey
        );
        assert!((u1 - ex).abs() < 2e-4 && (u2 - ey).abs() < 2e-4);
    }
}

/// Mesh convergence in a dynamic run: lateral translation with A = 10 (tip
/// at 12 % of L by t = 2 s), 2 s, step 1e-3 for all meshes (the time error
/// largely cancels in differences between meshes). The observed order of
/// `max_t |tip_u2|` differences between 4, 8 and 16 elements is about 5
/// (measured 5.2); it must exceed 3 (cubic Hermite elements converge as
/// h^4 in displacement; locking or a quadrature too poor would show as a
/// lower order).
#[test]
fn mesh_convergence() {
    let beam = Beam::seed();
    let motion = Motion::Lateral {
        amplitude: 10.0,
        frequency: 1.0,
    };
    let s = Settings::new(1e-3, 0.02);
    let run = |n| simulate(&Model::new(beam, n).unwrap(), &motion, 2.0, &s).unwrap();
    let (r4, r8, r16) = (run(4), run(8), run(16));
    let (d1, d2) = (history_diff(&r4, &r8), history_diff(&r8, &r16));
    let order = (d1 / d2).log2();
    println!("mesh: 4-8 {d1:.2e}, 8-16 {d2:.2e}, observed order {order:.2}");
    assert!(order > 3.0, "observed order {order}");
}

/// Time-step convergence: the same run at 8 elements with steps 4e-3, 2e-3,
/// 1e-3. Generalized-alpha is second order, so the observed order must lie
/// in [1.7, 2.3] (measured 1.9); a first-order slip (a wrong alpha
/// parameter, a lagged term) gives 1.
#[test]
fn step_convergence() {
    let beam = Beam::seed();
    let model = Model::new(beam, 8).unwrap();
    let motion = Motion::Lateral {
        amplitude: 10.0,
        frequency: 1.0,
    };
    let run = |h| simulate(&model, &motion, 2.0, &Settings::new(h, 0.02)).unwrap();
    let (a, b, c) = (run(4e-3), run(2e-3), run(1e-3));
    let (d1, d2) = (history_diff(&a, &b), history_diff(&b, &c));
    let order = (d1 / d2).log2();
    println!("step: 4e-3 vs 2e-3 {d1:.2e}, 2e-3 vs 1e-3 {d2:.2e}, observed order {order:.2}");
    assert!((1.7..=2.3).contains(&order), "observed order {order}");
}

/// The exact beam and kanegen's linear HDV (5 modes per field) at small
/// amplitude. Lateral translation A = 0.1 (tip at 0.15 % of L), 10 s:
/// linearization costs `c (peak/L)^2 ~ 4e-6` (c ~ 1.6), the exact beam's
/// discretization (16 elements, step 5e-4) about 3e-5 of the peak (its
/// convergence checks), HDV's five exact clamped-free modes less; measured
/// 1.3e-5. Spin-up to Ws = 1 rad/s in 15 s (1 % of L), 15 s: linearization
/// `0.35 (0.01)^2 ~ 3.5e-5`; measured 4.1e-5. The tolerance, 1e-4 of the
/// peak in `max_t |error|`, bounds these with margin; a wrong sign or frame
/// term (base acceleration, Coriolis, centrifugal, angular acceleration)
/// is off by order 1 and a missing motion-induced stiffening (CL) by
/// percents at these spin rates.
#[test]
fn agrees_with_linear_hdv_at_small_amplitude() {
    let beam = Beam::seed();
    let model = Model::new(beam, 16).unwrap();
    for (motion, t_end, tol) in [
        (
            Motion::Lateral {
                amplitude: 0.1,
                frequency: 1.0,
            },
            10.0,
            1e-4,
        ),
        (
            Motion::SpinUp {
                final_rate: 1.0,
                ramp_time: 15.0,
            },
            15.0,
            1e-4,
        ),
    ] {
        let exact = simulate(&model, &motion, t_end, &Settings::new(5e-4, 0.02)).unwrap();
        let req = Request {
            model: "hdv",
            beam,
            motion,
            modes: 5,
            order: 1,
            t_end,
            output_every: 0.02,
        };
        let (t, u2) = req.run().unwrap();
        let c = compare(&exact, &t, &u2).unwrap();
        println!("{motion:?}: {c:?}");
        assert!(c.err_max_rel < tol, "{motion:?}: {c:?}");
    }
}

/// Where nonlinearity dominates (lateral translation `v2 = 10 (1 - cos t)`,
/// the tip at 14 % of L, 10 s; 16 elements and step 5e-4, whose own error
/// is about 1e-5 of the peak by the convergence checks above): issue 15's
/// goals, measured against this beam, not against kanegen itself:
/// - order 3's error is at most 10 % of linear HDV's (history and peak);
/// - the a-posteriori estimate (`kanegen_engine::linearization::estimate`,
///   order 3 beside order 1, no exact beam) is within a factor 2 of linear
///   HDV's true error.
///
/// Linear HDV is off by a few percent here (`c (peak/L)^2` with `c` about
/// 3 for the history), three orders above the reference's own error, so
/// the ratios are the models', not the reference's.
#[test]
fn order_3_and_the_estimate_at_large_amplitude() {
    let beam = Beam::seed();
    let model = Model::new(beam, 16).unwrap();
    let motion = Motion::Lateral {
        amplitude: 10.0,
        frequency: 1.0,
    };
    let t_end = 10.0;
    let exact = simulate(&model, &motion, t_end, &Settings::new(5e-4, 0.02)).unwrap();
    let request = |order| Request {
        model: "hdv",
        beam,
        motion,
        modes: 5,
        order,
        t_end,
        output_every: 0.02,
    };
    // One order-1 run and one order-3 run, both through the engine's
    // estimate (the path of `kanegen simulate --linearization-error`).
    let scene = Scene::parse(&request(1).scene_text(), "lateral A = 10", Path::new(".")).unwrap();
    let linear = kanegen_engine::run(&scene, &|_| {}).unwrap();
    let (estimate, higher) = linearization::estimate(&scene, Some(&linear), &|_| {}).unwrap();
    let against_exact = |h: &kanegen_engine::History| {
        assert!(h.stop.is_none(), "{:?}", h.stop);
        compare(&exact, &h.times, &h.column("tip_u2").unwrap()).unwrap()
    };
    let one = against_exact(&linear);
    let three = against_exact(&higher);
    println!("order 1: {one:?}\norder 3: {three:?}\nestimate: {estimate}");
    assert!(one.err_max_rel > 1e-2, "nonlinearity dominates: {one:?}");
    assert!(
        three.err_max_rel <= 0.1 * one.err_max_rel,
        "{three:?} vs {one:?}"
    );
    assert!(
        three.err_peak_rel <= 0.1 * one.err_peak_rel,
        "{three:?} vs {one:?}"
    );
    for (what, est, truth) in [
        ("history", estimate.history, one.err_max_rel),
        ("peak", estimate.peak, one.err_peak_rel),
    ] {
        let ratio = est / truth;
        assert!(
            (0.5..=2.0).contains(&ratio),
            "{what}: estimate {est:.3e}, true error {truth:.3e}, ratio {ratio:.3}"
        );
    }
}

/// Bad input is refused with a message naming it.
#[test]
fn bad_input_is_refused() {
    let beam = Beam::seed();
    let e = Model::new(beam, 0).unwrap_err().to_string();
    assert!(e.contains("at least one element"), "{e}");
    let e = Model::new(Beam { ea: -1.0, ..beam }, 4)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`ea`"), "{e}");
    let m = Model::new(beam, 2).unwrap();
    let e = simulate(&m, &Motion::Rest, 1.0, &Settings::new(3e-3, 0.02))
        .unwrap_err()
        .to_string();
    assert!(e.contains("output_every"), "{e}");
    let bad = Motion::SpinUp {
        final_rate: 6.0,
        ramp_time: 0.0,
    };
    let e = simulate(&m, &bad, 1.0, &Settings::new(1e-3, 0.02))
        .unwrap_err()
        .to_string();
    assert!(e.contains("ramp_time"), "{e}");
}
