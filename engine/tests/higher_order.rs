//! A scene of `order = 3` through the engine (issue 15: higher-order terms
//! evaluated on the generic path): it simulates with the default method,
//! the implicit ones and the explicit ones; it agrees with `order = 1`
//! where the deflection is tiny and departs from it by the size of the
//! neglected terms where it is large; and the consumers that need linear
//! equations (the exponential methods, the exact propagator, the C/FMU and
//! state-space exports) refuse it with a message naming the order (issue
//! 13: never a silent fallback, never a silent linearization).

use kanegen_engine::export::c::c_files;
use kanegen_engine::export::state_space::state_space;
use kanegen_engine::{Scene, run};
use std::path::Path;

const LENGTH: f64 = 10.0;

/// Seed scene 4 (lateral translation `v2 = A (1 - cos t)`, hdv), one cycle
/// of the motion, three bending modes (the product terms cost `n^4` per
/// term: a few modes keep the debug build quick).
fn lateral(order: u8, amplitude: f64, method: &str, t_end: f64) -> Scene {
    let text = lateral_text(order, amplitude, method, t_end);
    Scene::parse(&text, "lateral-order.toml", Path::new(".")).expect("scene")
}

fn lateral_text(order: u8, amplitude: f64, method: &str, t_end: f64) -> String {
    let step = if method == "rk4" { "step = 1e-3\n" } else { "" };
    format!(
        r#"model = "hdv"
order = {order}
[beam]
length = {LENGTH}
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 0
u2 = 3
u3 = 0
[motion]
v2 = {{ kind = "one-minus-cos", amplitude = {amplitude}, frequency = 1.0 }}
[solve]
t_end = {t_end}
method = "{method}"
rtol = 1e-10
atol = 1e-13
{step}output_every = 0.05
outputs = ["tip_u2"]
"#
    )
}

fn tip(scene: &Scene) -> Vec<f64> {
    let h = run(scene, &|_| {}).expect("run");
    assert!(h.stop.is_none(), "{}: {:?}", scene.file, h.stop);
    h.column("tip_u2").expect("tip_u2").to_vec()
}

fn peak(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

/// The terms order 3 adds are of relative size `(w/L)^2` (a cubic term
/// against a linear one, `w` the deflection: foreshortening and curvature,
/// docs/higher-order.md), so `c = (|w3 - w1| / peak) / (peak/L)^2` is an
/// amplitude-independent number of order 1. Checked:
///
/// (a) at `A = 0.01` (peak ~1.5 mm, `(peak/L)^2 ~ 2e-8`) the two orders
///     agree to `10 (peak/L)^2` of the peak (the integration error at rtol
///     1e-10 is ~1e-9 of it, below that bound);
/// (b) at `A = 10` (peak ~1.5 m, the shipped scene) they differ by `c`
///     between 0.1 and 10, and `c` is the same at both amplitudes to 10 %
///     (the departure scales as the square of the deflection, the
///     signature of the cubic terms; a wrong or missing term would not).
#[test]
fn order_three_departs_from_order_one_by_the_square_of_the_deflection() {
    let t_end = 2.0 * std::f64::consts::PI;
    let mut c = Vec::new();
    for amplitude in [0.01, 10.0] {
        let w1 = tip(&lateral(1, amplitude, "dop853", t_end));
        let w3 = tip(&lateral(3, amplitude, "dop853", t_end));
        let p = peak(&w1);
        let rel = max_difference(&w1, &w3) / p;
        let size = (p / LENGTH).powi(2);
        println!(
            "A = {amplitude}: peak {p:.4e} m, |w3 - w1| / peak {rel:.3e}, (peak/L)^2 {size:.3e}, c {:.3}",
            rel / size
        );
        c.push(rel / size);
        if amplitude < 1.0 {
            assert!(rel < 10.0 * size, "(a): {rel:e} vs (peak/L)^2 {size:e}");
        } else {
            assert!(
                (0.1..10.0).contains(&(rel / size)),
                "(b): c = {}",
                rel / size
            );
        }
    }
    assert!(
        (c[0] / c[1] - 1.0).abs() < 0.1,
        "the departure must scale as (peak/L)^2: c = {c:?}"
    );
}

/// The default method (auto), the implicit methods (Newton on the
/// nonlinear equations with the analytic Jacobian) and the explicit ones
/// (which need only the right-hand side) integrate the order-3 scene and
/// agree with DOP853 to 1e-6 of the peak (rtol 1e-10; rk4 at a fixed 1 ms
/// step, whose error on the ~60 rad/s third mode is ~1e-9 of the peak).
#[test]
fn every_non_exponential_method_runs_order_three() {
    let reference = tip(&lateral(3, 10.0, "dop853", 2.0));
    let p = peak(&reference);
    for method in ["auto", "radau5", "sdirk4", "dopri5", "rk4"] {
        let w = tip(&lateral(3, 10.0, method, 2.0));
        let d = max_difference(&w, &reference);
        println!("{method}: {d:.2e} of peak {p:.3}");
        assert!(d < 1e-6 * p, "{method}: {d:e}");
    }
}

/// Magnus4 and the exact propagator need the linear form: they refuse a
/// scene of order 3 naming the method, the order and the reason, before
/// any step (no fallback to another method).
#[test]
fn exponential_methods_refuse_order_three() {
    let message = |scene: &Scene| {
        run(scene, &|_| {})
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let m = message(&lateral(3, 10.0, "magnus4", 1.0));
    println!("{m}");
    assert!(
        m.contains("\"magnus4\"") && m.contains("order = 3") && m.contains("nonlinear"),
        "{m}"
    );
    // `exact` needs constant motion: the beam released from a deflection.
    let released = |order: u8| {
        let mut text = lateral_text(order, 0.0, "exact", 1.0);
        let motion = text.find("[motion]").expect("motion");
        let solve = text.find("[solve]").expect("solve");
        text.replace_range(motion..solve, "[initial]\ntip_u2 = 0.5\n");
        Scene::parse(&text, "released.toml", Path::new(".")).expect("scene")
    };
    let still = released(3);
    let m = message(&still);
    println!("{m}");
    assert!(
        m.contains("\"exact\"") && m.contains("order = 3") && m.contains("nonlinear"),
        "{m}"
    );
    // At order 1 both run (the refusal is the order's, not the scene's).
    assert!(run(&released(1), &|_| {}).is_ok());
    assert!(run(&lateral(1, 10.0, "magnus4", 1.0), &|_| {}).is_ok());
}

/// The exports bake matrices (C kernel, FMU, `A, B, C, D`): an order-3
/// scene is refused with the order in the message, not exported as its
/// linearization.
#[test]
fn exports_refuse_order_three() {
    let scene = lateral(3, 10.0, "auto", 1.0);
    let Err(err) = c_files(&scene, "beam") else {
        panic!("export c must refuse an order-3 scene")
    };
    let m = err.to_string();
    println!("{m}");
    assert!(m.contains("export c") && m.contains("order = 3"), "{m}");
    let Err(err) = state_space(&scene, Some(1.0)) else {
        panic!("export state-space must refuse an order-3 scene")
    };
    let m = err.to_string();
    println!("{m}");
    assert!(m.contains("state-space") && m.contains("order = 3"), "{m}");
    // The same scene at order 1 exports.
    let linear = lateral(1, 10.0, "auto", 1.0);
    assert!(c_files(&linear, "beam").is_ok());
    assert!(state_space(&linear, Some(1.0)).is_ok());
}
