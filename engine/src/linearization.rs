//! An a-posteriori estimate of a linear model's own linearization error
//! (issue 15): run the scene again at order 3 and compare.
//!
//! Linear HDV keeps the motion-induced stiffness but drops every term of
//! degree 2 and more in the deformation, so its error grows like
//! `c (peak/L)^2`. The order-3 model of the same description keeps the
//! leading geometric and inertial nonlinearity of bending (foreshortening
//! inertia, curvature; `docs/higher-order.md`), whose own error is of the
//! next order, `(peak/L)^4`. Wherever nonlinearity rather than mode
//! truncation dominates, the difference between the two is therefore linear
//! HDV's error to within that next order, and a user who never runs a
//! geometrically exact model still sees where linear HDV stops being good
//! enough. Where mode truncation dominates, both models share the same
//! truncation and the estimate says so by being small: it measures the
//! linearization only, not the discretization.
//!
//! Why run order 3 rather than evaluate the neglected terms along the
//! order-1 solution: the neglected cubic terms shift the frequency, so their
//! effect accumulates as a phase drift (the lateral scene's history error is
//! five times its peak error, `docs/exact-beam.md`), which a residual
//! evaluated on the linear path does not integrate; the second run costs one
//! more simulation of the same size.

use std::fmt;

use crate::Error;
use crate::judge;
use crate::run::{self as engine, History};
use kanegen::scene_file::Scene;

/// The order whose difference from order 1 estimates order 1's error.
pub const ESTIMATE_ORDER: u8 = 3;

/// Linear HDV's estimated linearization error on one scene, relative to the
/// higher-order run's peak transverse tip deflection (the norm of `tip_u2`
/// and `tip_u3`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearizationError {
    /// The order run beside order 1.
    pub order: u8,
    /// `max_t |order 1 - order K| / max_t |order K|` of the transverse tip
    /// displacement, over the common output times: the error of the whole
    /// history (phase drift included).
    pub history: f64,
    /// `|peak(order 1) - peak(order K)| / peak(order K)`: the error of the
    /// peak deflection alone.
    pub peak: f64,
    /// Order K's peak transverse tip deflection, m.
    pub reference_peak: f64,
    /// The peak over the beam length, the parameter the error scales with.
    pub peak_over_length: f64,
    /// Up to which time the two runs were compared (an early stop of
    /// either ends the comparison), s.
    pub until: f64,
}

impl fmt::Display for LinearizationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:.3} % of the peak over the history, {:.3} % on the peak itself (order {} beside order 1; peak {:.4} m = {:.2} % of L, compared up to t = {:.2} s)",
            100.0 * self.history,
            100.0 * self.peak,
            self.order,
            self.reference_peak,
            100.0 * self.peak_over_length,
            self.until
        )
    }
}

/// Methods that need the linear form `y' = A(t) y + b(t)`.
const AFFINE_ONLY: [&str; 2] = ["exact", "magnus4"];

/// The scene at [`ESTIMATE_ORDER`], for the run beside it: the same scene,
/// with `method = "auto"` where the scene's method needs a linear system
/// (`exact`, `magnus4`).
///
/// # Errors
/// The scene is not at order 1 (there is no linearization to estimate), or
/// its model is not accurate to order 3.
pub fn higher_order_scene(scene: &Scene) -> Result<Scene, Error> {
    if scene.order != 1 {
        return Err(Error::new(format!(
            "{}: the linearization-error estimate compares order {ESTIMATE_ORDER} with order 1, but the scene asks for `order = {}`: remove the key to estimate the linear model's error",
            scene.file, scene.order
        )));
    }
    let mut s = scene.clone();
    s.order = ESTIMATE_ORDER;
    // The propagators of the linear form cannot run a model with products
    // of the coordinates; the default method can, and is as accurate at the
    // scene's tolerances.
    if AFFINE_ONLY.contains(&s.solve.method.as_str()) {
        s.solve.method = "auto".into();
        s.solve.step = None;
    }
    // Derive now (cached for the run): a model that is not accurate to the
    // order is refused before anything runs.
    s.system().map_err(|e| {
        Error::new(format!(
            "{}: the linearization-error estimate needs model `{}` at order {ESTIMATE_ORDER}: {e}",
            scene.file, scene.model
        ))
    })?;
    Ok(s)
}

/// Compare an order-1 history with the higher-order one of the same scene.
/// `length` is the beam length, m.
#[must_use]
pub fn compare(linear: &History, higher: &History, order: u8, length: f64) -> LinearizationError {
    let c = judge::compare(linear, higher);
    let (reference, lin) = (c.hdv_peak.0, c.cl_peak.0);
    LinearizationError {
        order,
        history: c.relative,
        peak: if reference > 0.0 {
            (lin - reference).abs() / reference
        } else if lin > 0.0 {
            f64::INFINITY
        } else {
            0.0
        },
        reference_peak: reference,
        peak_over_length: reference / length,
        until: c.until,
    }
}

/// Run `scene` (order 1) and again at [`ESTIMATE_ORDER`], and compare. A
/// finished order-1 run can be passed as `linear` to save its rerun.
///
/// # Errors
/// The scene is not at order 1, its model is not accurate to order 3 (a
/// description without `accurate_to order 3;`, e.g. `cl`), or a run
/// cannot be set up.
pub fn estimate(
    scene: &Scene,
    linear: Option<&History>,
    progress: &dyn Fn(f64),
) -> Result<(LinearizationError, History), Error> {
    let higher_scene = higher_order_scene(scene)?;
    let owned;
    let linear = match linear {
        Some(h) => h,
        None => {
            owned = engine::run(scene, progress)?;
            &owned
        }
    };
    let higher = engine::run(&higher_scene, progress).map_err(|e| {
        Error::with_detail(
            format!(
                "the linearization-error estimate runs the scene at order {ESTIMATE_ORDER}: {}",
                e.reason
            ),
            e.detail,
        )
    })?;
    Ok((
        compare(linear, &higher, ESTIMATE_ORDER, scene.beam.length),
        higher,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::Work;

    fn history(u2: &[f64]) -> History {
        History {
            model: "hdv".into(),
            modes: vec![("u2".into(), 1)],
            outputs: vec!["tip_u1".into(), "tip_u2".into()],
            transverse: vec![1],
            times: (0..u2.len()).map(|i| i as f64).collect(),
            values: u2.iter().flat_map(|v| [0.0, *v]).collect(),
            stop: None,
            work: Work::default(),
            method: "auto".into(),
            methods: Vec::new(),
        }
    }

    /// The measures on hand-made histories: the largest difference is 0.3
    /// at a peak of 2.0 (15 %), the peaks 1.9 and 2.0 differ by 5 %.
    #[test]
    fn measures() {
        let linear = history(&[0.0, 1.0, -1.9, 0.5]);
        let higher = history(&[0.0, 1.2, -2.0, 0.2]);
        let e = compare(&linear, &higher, 3, 10.0);
        assert!((e.history - 0.15).abs() < 1e-15, "{e:?}");
        assert!((e.peak - 0.05).abs() < 1e-15, "{e:?}");
        assert!((e.peak_over_length - 0.2).abs() < 1e-15);
        assert_eq!((e.order, e.until), (3, 3.0));
        let same = compare(&higher, &higher, 3, 10.0);
        assert_eq!((same.history, same.peak), (0.0, 0.0));
    }
}
