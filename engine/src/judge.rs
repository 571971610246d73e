//! The verdict on classical linear (CL) modeling for one scene, computed
//! from the measured CL and HDV histories by fixed criteria ([`CRITERIA`]),
//! never looked up per scene.
//!
//! HDV is the reference ("accurate" in the seed paper). The transverse tip
//! displacement is the vector `(tip_u2, tip_u3)`; differences and peaks are
//! its Euclidean norm.

use crate::run::{History, StiffnessProbe, Stop};

/// CL's error relative to the HDV peak at or below which CL is reliable.
pub const RELIABLE: f64 = 0.05;
/// CL's error relative to the HDV peak above which the difference is
/// qualitative: CL fails. At 1, CL's prediction is off by more than the
/// response itself (predicting no motion at all would do as well).
pub const QUALITATIVE: f64 = 1.0;
/// Relative difference of the mean oscillation frequencies above which the
/// error accumulates (phase drift): CL fails.
pub const FREQUENCY: f64 = 0.02;
/// With the motion halved, the error must fall at least to this fraction of
/// the full-motion error for "error grows with the acceleration".
pub const SCALING: f64 = 0.75;
/// Mode-count convergence: the `mu` and `mu + 1` histories agree to this
/// fraction of the peak (both bounded), or their divergence times to this
/// fraction (both diverged).
pub const CONVERGENCE: f64 = 0.02;
/// A motion-dependent stiffness change smaller than this fraction of the
/// elastic stiffness counts as no axial load.
pub const NO_LOAD: f64 = 1e-9;

/// The added stiffness keeps one sign (a persistent axial load) when its
/// excursions of the other sign stay below this fraction of its largest
/// magnitude.
pub const ONE_SIGN: f64 = 0.1;

/// The criteria, as stated in report.md.
pub const CRITERIA: &str = "\
Criteria (applied in this order to every scene alike; HDV is the reference):

1. HDV itself diverged or its solver failed: **inconclusive**.
2. CL diverged (a tip displacement beyond the beam length L, or non-finite) while HDV stayed bounded: **fails**.
3. Let e = max_t |CL - HDV| / max_t |HDV| (transverse tip displacement, Euclidean norm of (tip_u2, tip_u3)). If e <= 5 %: **reliable**.
4. If e > 100 % (a qualitative difference: CL is off by more than the response itself), or the mean oscillation frequencies of CL and HDV (from zero crossings) differ by more than 2 % (the error accumulates as phase drift): **fails**.
5. Otherwise the scene is run again with every motion signal halved; if the error e falls to at most 75 % of its full-motion value: **error grows with the acceleration**; if not: **fails**.

Mode convergence: each model is also run with one more mode in every field that has modes (mu + 1); the two runs agree if max |x_mu - x_mu+1| <= 2 % of the peak (or, both diverged, their divergence times agree to 2 %).

The reason quotes the stiffness variation effect, measured on the derived systems: HDV's motion-dependent stiffness of the first bending mode minus CL's, relative to the elastic stiffness, sampled along the run. Its extremes tell whether the motion loads the beam axially (any value beyond 1e-9), and persistently (of one sign: excursions of the other sign below 10 % of the largest magnitude) or alternately.";

/// The three verdicts of the paper, plus one for runs that cannot be judged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// CL agrees with HDV.
    Reliable,
    /// CL's error is bounded and grows with the motion's size.
    ErrorGrows,
    /// CL diverges or differs qualitatively.
    Fails,
    /// The reference itself failed.
    Inconclusive,
}

impl Verdict {
    /// The label used in the report.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Reliable => "reliable",
            Verdict::ErrorGrows => "error grows with the acceleration",
            Verdict::Fails => "fails",
            Verdict::Inconclusive => "inconclusive",
        }
    }
}

/// The transverse tip displacement norm at each output time.
fn transverse(h: &History) -> Vec<f64> {
    h.transverse_magnitude()
}

/// `(max value, its time)` of a series.
fn peak(times: &[f64], v: &[f64]) -> (f64, f64) {
    v.iter().zip(times).fold((0.0, 0.0), |acc, (x, t)| {
        if x.abs() > acc.0 { (x.abs(), *t) } else { acc }
    })
}

/// CL against HDV on one scene.
#[derive(Clone, Debug, Default)]
pub struct Comparison {
    /// HDV's peak transverse tip displacement and its time.
    pub hdv_peak: (f64, f64),
    /// CL's peak (up to its divergence) and its time.
    pub cl_peak: (f64, f64),
    /// Largest |CL - HDV| and its time.
    pub max_diff: (f64, f64),
    /// `max_diff / hdv_peak`.
    pub relative: f64,
    /// The time up to which both were compared.
    pub until: f64,
}

/// Compare two histories on their common output times.
#[must_use]
pub fn compare(cl: &History, hdv: &History) -> Comparison {
    let n = cl.times.len().min(hdv.times.len());
    let times = &hdv.times[..n];
    let h = transverse(hdv);
    let c = transverse(cl);
    let diff: Vec<f64> = (0..n).map(|k| hdv.transverse_difference(cl, k)).collect();
    let hdv_peak = peak(&hdv.times, &h);
    let max_diff = peak(times, &diff);
    Comparison {
        hdv_peak,
        cl_peak: peak(&cl.times, &c),
        max_diff,
        relative: if hdv_peak.0 > 0.0 {
            max_diff.0 / hdv_peak.0
        } else if max_diff.0 > 0.0 {
            f64::INFINITY
        } else {
            0.0
        },
        until: times.last().copied().unwrap_or(0.0),
    }
}

/// Mean angular frequency of the dominant transverse component from its
/// zero crossings (about its mean), rad/s; `None` with fewer than three.
#[must_use]
pub fn mean_frequency(h: &History) -> Option<f64> {
    let size = |k: usize| h.column_at(k).iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let k = h
        .transverse
        .iter()
        .copied()
        .fold(None, |best: Option<(usize, f64)>, k| {
            let s = size(k);
            match best {
                Some((_, b)) if b >= s => best,
                _ => Some((k, s)),
            }
        })?
        .0;
    let v: Vec<f64> = h.column_at(k);
    let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut crossings = Vec::new();
    for i in 1..v.len() {
        let (a, b) = (v[i - 1] - mean, v[i] - mean);
        if a == 0.0 || a.signum() != b.signum() && b != 0.0 {
            let (t0, t1) = (h.times[i - 1], h.times[i]);
            crossings.push(if a == b {
                t0
            } else {
                t0 + (t1 - t0) * a / (a - b)
            });
        }
    }
    if crossings.len() < 3 {
        return None;
    }
    let span = crossings[crossings.len() - 1] - crossings[0];
    (span > 0.0).then(|| std::f64::consts::PI * (crossings.len() - 1) as f64 / span)
}

/// Mode counts by field name.
pub type ModeCounts = Vec<(String, usize)>;

/// The mode-count check of one model.
#[derive(Clone, Debug)]
pub struct Convergence {
    /// Mode counts `mu` and `mu + 1`, by field.
    pub modes: (ModeCounts, ModeCounts),
    /// What was measured (relative difference, or relative difference of the
    /// divergence times).
    pub measure: f64,
    /// Whether it meets [`CONVERGENCE`].
    pub converged: bool,
    /// How it was measured, for the report.
    pub how: &'static str,
}

/// Compare a run with its `mu + 1` counterpart.
#[must_use]
pub fn convergence(mu: &History, mu1: &History) -> Convergence {
    let modes = (mu.modes.clone(), mu1.modes.clone());
    match (mu.diverged_at(), mu1.diverged_at()) {
        (Some(a), Some(b)) => {
            let m = (a - b).abs() / b.max(f64::MIN_POSITIVE);
            Convergence {
                modes,
                measure: m,
                converged: m <= CONVERGENCE,
                how: "divergence time",
            }
        }
        (None, None) => {
            let n = mu.times.len().min(mu1.times.len());
            let p = peak(&mu1.times, &transverse(mu1)).0;
            let d = (0..n)
                .map(|k| mu.transverse_difference(mu1, k))
                .fold(0.0, f64::max);
            let m = if p > 0.0 { d / p } else { d };
            Convergence {
                modes,
                measure: m,
                converged: m <= CONVERGENCE,
                how: "max difference / peak",
            }
        }
        _ => Convergence {
            modes,
            measure: f64::INFINITY,
            converged: false,
            how: "one diverged, the other not",
        },
    }
}

/// What the stiffness probe says about the axial load.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxialLoad {
    /// No motion-dependent stiffness difference between the models.
    None,
    /// Of one sign on average: a persistent axial load.
    Persistent,
    /// Changing sign, averaging out: an alternating axial load.
    Alternating,
}

/// Summary of a [`StiffnessProbe`].
#[derive(Clone, Copy, Debug)]
pub struct LoadSummary {
    /// Classification.
    pub load: AxialLoad,
    /// Mean of HDV's added stiffness (fraction of the elastic stiffness).
    pub mean: f64,
    /// Smallest and largest added stiffness.
    pub range: (f64, f64),
    /// Smallest CL total stiffness of the first bending mode (fraction of
    /// elastic), and its time.
    pub cl_min: (f64, f64),
    /// First time CL's stiffness of that mode is negative.
    pub cl_negative_at: Option<f64>,
}

/// Classify the axial load from the stiffness probe.
#[must_use]
pub fn axial_load(p: &StiffnessProbe) -> LoadSummary {
    let n = p.added_by_hdv.len().max(1) as f64;
    let mean = p.added_by_hdv.iter().sum::<f64>() / n;
    let lo = p.added_by_hdv.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = p
        .added_by_hdv
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let pos = hi.max(0.0);
    let neg = (-lo).max(0.0);
    let size = pos.max(neg);
    let load = if size.is_nan() || size <= NO_LOAD {
        AxialLoad::None
    } else if pos.min(neg) <= ONE_SIGN * size {
        AxialLoad::Persistent
    } else {
        AxialLoad::Alternating
    };
    let cl_min = p
        .cl_total
        .iter()
        .zip(&p.times)
        .fold((f64::INFINITY, 0.0), |acc, (v, t)| {
            if *v < acc.0 { (*v, *t) } else { acc }
        });
    let cl_negative_at = p
        .cl_total
        .iter()
        .zip(&p.times)
        .find(|(v, _)| **v < 0.0)
        .map(|(_, t)| *t);
    LoadSummary {
        load,
        mean,
        range: (
            if lo.is_finite() { lo } else { 0.0 },
            if hi.is_finite() { hi } else { 0.0 },
        ),
        cl_min,
        cl_negative_at,
    }
}

/// Everything decided about one scene.
#[derive(Clone, Debug)]
pub struct Judgement {
    /// The verdict.
    pub verdict: Verdict,
    /// Why, in the paper's terms, with the numbers.
    pub reason: String,
    /// Which criterion (1-5) decided.
    pub criterion: u8,
    /// CL vs HDV.
    pub comparison: Comparison,
    /// Mean frequencies (CL, HDV), rad/s.
    pub frequencies: (Option<f64>, Option<f64>),
    /// The error with the motion halved, if that run was needed.
    pub half_motion_error: Option<f64>,
    /// The axial load.
    pub load: LoadSummary,
}

fn load_phrase(l: &LoadSummary) -> String {
    match l.load {
        AxialLoad::None => "the motion does not load the beam axially: HDV adds no motion-dependent stiffness to CL's equations (the stiffness variation effect is absent)".to_string(),
        AxialLoad::Persistent => format!(
            "the motion loads the beam axially and persistently: HDV's motion-induced {} of the first bending mode (mean {:+.1} %, range {:+.1} % to {:+.1} % of the elastic stiffness) is missing from CL (the stiffness variation effect)",
            if l.mean > 0.0 { "stiffening" } else { "softening" },
            100.0 * l.mean,
            100.0 * l.range.0,
            100.0 * l.range.1
        ),
        AxialLoad::Alternating => format!(
            "the motion loads the beam axially, but alternately: HDV's motion-induced stiffness of the first bending mode changes sign ({:+.1} % to {:+.1} % of the elastic stiffness, mean {:+.2} %), so CL's missing stiffness variation averages out",
            100.0 * l.range.0,
            100.0 * l.range.1,
            100.0 * l.mean
        ),
    }
}

/// Judge a scene. `half` is the `(cl, hdv)` pair with the motion halved,
/// needed only when criterion 5 applies (see [`needs_half_motion`]).
#[must_use]
pub fn judge(
    cl: &History,
    hdv: &History,
    half: Option<(&History, &History)>,
    probe: &StiffnessProbe,
) -> Judgement {
    let comparison = compare(cl, hdv);
    let load = axial_load(probe);
    let frequencies = (mean_frequency(cl), mean_frequency(hdv));
    let mut j = Judgement {
        verdict: Verdict::Inconclusive,
        reason: String::new(),
        criterion: 1,
        comparison: comparison.clone(),
        frequencies,
        half_motion_error: None,
        load,
    };
    let phrase = load_phrase(&load);
    if let Some(stop) = &hdv.stop {
        j.reason = match stop {
            Stop::Diverged { time, reason } => {
                format!("the HDV reference diverged at t = {time} s ({reason})")
            }
            Stop::SolverFailed { time, message } => {
                format!("the HDV reference's solver stopped at t = {time} s: {message}")
            }
        };
        return j;
    }
    j.criterion = 2;
    match &cl.stop {
        Some(Stop::Diverged { time, reason }) => {
            j.verdict = Verdict::Fails;
            let negative = match load.cl_negative_at {
                Some(t) => format!(
                    "; CL's own stiffness of that mode turns negative at t = {t:.1} s (lowest {:+.0} % of elastic)",
                    100.0 * load.cl_min.0
                ),
                None => String::new(),
            };
            j.reason = format!(
                "CL diverged at t = {time:.2} s ({reason}) while HDV stays within {:.3} m: {phrase}{negative}",
                comparison.hdv_peak.0
            );
            return j;
        }
        Some(Stop::SolverFailed { time, message }) => {
            j.reason = format!("CL's solver stopped at t = {time} s: {message}");
            return j;
        }
        None => {}
    }
    let e = comparison.relative;
    j.criterion = 3;
    if e <= RELIABLE {
        j.verdict = Verdict::Reliable;
        j.reason = format!(
            "CL stays within {:.2} % of the HDV peak ({:.3} m): {phrase}",
            100.0 * e,
            comparison.hdv_peak.0
        );
        return j;
    }
    j.criterion = 4;
    let drift = match frequencies {
        (Some(c), Some(h)) => Some((c - h) / h),
        _ => None,
    };
    if e > QUALITATIVE || drift.is_some_and(|d| d.abs() > FREQUENCY) {
        j.verdict = Verdict::Fails;
        let freq = match (frequencies, drift) {
            ((Some(c), Some(h)), Some(d)) => format!(
                "; CL oscillates at {c:.3} rad/s, HDV at {h:.3} rad/s ({:+.1} %), so the error accumulates as phase drift",
                100.0 * d
            ),
            _ => String::new(),
        };
        j.reason = format!(
            "a clear qualitative difference: CL is off by up to {:.0} % of the HDV peak ({:.3} m at t = {:.2} s){freq}; {phrase}",
            100.0 * e,
            comparison.max_diff.0,
            comparison.max_diff.1
        );
        return j;
    }
    j.criterion = 5;
    let Some((cl_half, hdv_half)) = half else {
        j.reason = "criterion 5 needs the half-motion runs, which were not made".to_string();
        return j;
    };
    let e_half = compare(cl_half, hdv_half).relative;
    j.half_motion_error = Some(e_half);
    if e_half <= SCALING * e {
        j.verdict = Verdict::ErrorGrows;
        j.reason = format!(
            "CL differs somewhat, by up to {:.1} % of the HDV peak, at the same mean frequency (no divergence, no drift), and the error grows with the motion's size: {:.1} % with the motion halved; {phrase}",
            100.0 * e,
            100.0 * e_half
        );
    } else {
        j.verdict = Verdict::Fails;
        j.reason = format!(
            "CL is off by {:.1} % of the HDV peak and halving the motion does not reduce it ({:.1} %); {phrase}",
            100.0 * e,
            100.0 * e_half
        );
    }
    j
}

/// Whether [`judge`] will need the half-motion runs (criterion 5).
#[must_use]
pub fn needs_half_motion(cl: &History, hdv: &History) -> bool {
    if hdv.stop.is_some() || cl.stop.is_some() {
        return false;
    }
    let e = compare(cl, hdv).relative;
    if e <= RELIABLE || e > QUALITATIVE {
        return false;
    }
    match (mean_frequency(cl), mean_frequency(hdv)) {
        (Some(c), Some(h)) => ((c - h) / h).abs() <= FREQUENCY,
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::Work;

    fn hist(f: impl Fn(f64) -> f64) -> History {
        let times: Vec<f64> = (0..=2000).map(|k| k as f64 * 0.01).collect();
        History {
            model: "x".into(),
            modes: vec![("s".into(), 0), ("u2".into(), 1), ("u3".into(), 0)],
            outputs: vec!["tip_u1".into(), "tip_u2".into(), "tip_u3".into()],
            transverse: vec![1, 2],
            values: times.iter().flat_map(|t| [0.0, f(*t), 0.0]).collect(),
            times,
            stop: None,
            work: Work::default(),
            method: "rk4".into(),
            methods: vec![(0.0, "rk4".into())],
        }
    }

    #[test]
    fn frequency_from_zero_crossings() {
        let h = hist(|t| (3.0 * t).cos());
        assert!((mean_frequency(&h).unwrap() - 3.0).abs() < 1e-3);
    }

    #[test]
    fn identical_runs_are_reliable() {
        let h = hist(|t| 0.1 * (3.8 * t).cos());
        let probe = StiffnessProbe::default();
        assert_eq!(judge(&h, &h, None, &probe).verdict, Verdict::Reliable);
    }

    #[test]
    fn a_frequency_shift_fails() {
        let cl = hist(|t| 0.1 * (3.8 * t).cos());
        let hdv = hist(|t| 0.1 * (3.3 * t).cos());
        let j = judge(&cl, &hdv, None, &StiffnessProbe::default());
        assert_eq!(j.verdict, Verdict::Fails);
        assert_eq!(j.criterion, 4);
    }
}
