//! Work-precision benchmarks (`kanegen bench`): error of the tip deflection
//! history against a reference solution versus the wall time of the solve,
//! for every integrator over a sweep of tolerances (step sizes for RK4), on
//! every seed scene with both models; and the mode-count dimension (error
//! against the converged mode count versus cost).
//!
//! Definitions (also written into every `summary.md`):
//!
//! - **Error**: the transverse tip deflection history (`tip_u2`, and
//!   `tip_u3` where the scene has `u3` modes) at the scene's output times;
//!   `max_t max_k |tip_k(t) - ref_k(t)| / max_t max_k |ref_k(t)|`.
//! - **Reference**: the same model and mode counts, DOP853 at
//!   `rtol = 1e-12` (SDIRK4 at `1e-11` where DOP853 detects stiffness);
//!   checked by tightening to `rtol / 10`: the difference is
//!   reported as the reference's self-consistency (errors below it are
//!   not resolved).
//! - **Tolerances**: `atol = rtol * 1e-3 * max_t |y(t)|_inf` (the state's
//!   scale, from a pilot run), so `rtol` alone sets the accuracy.
//! - **Time**: the wall time of `kanegen_runtime::integrate::solve` on the
//!   generic (dynamic-size) system, which is what the `kanegen` command
//!   runs; assembly and output evaluation are not timed. One warm-up run,
//!   then the median (and minimum) of 3 to 11 repeats.
//! - **Diverging CL runs** (the CL spin-ups, physics.md section 6): the
//!   window ends at the last output time before the transverse tip
//!   deflection first exceeds the beam length `L` (the divergence criterion
//!   of `kanegen simulate`), far outside any linear model's validity; the
//!   cut is reported.

use std::path::Path;
use std::time::{Duration, Instant};

use kanegen_runtime::generic::GenericSystem;
use kanegen_runtime::integrate::{Method, SolveError, SolverOptions, solve};
use kanegen_runtime::system::Outputs;
use nalgebra::DVector;

use crate::Error;
use crate::run as engine;
use crate::seeds::{SEEDS, Seed};
use kanegen::scene_file::Scene;

/// The machine and build a result was measured on.
#[derive(Clone, Debug)]
pub struct Machine {
    /// CPU model name (`/proc/cpuinfo`).
    pub cpu: String,
    /// Logical cores available to the process.
    pub cores: usize,
    /// Nominal clock from `/proc/cpuinfo` (`cpu MHz` of the first core), MHz.
    pub mhz: Option<f64>,
    /// Build profile of this binary.
    pub profile: &'static str,
}

impl Machine {
    /// Read `/proc/cpuinfo` (unknown fields stay `unknown`).
    #[must_use]
    pub fn detect() -> Machine {
        let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |key: &str| {
            info.lines()
                .find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        };
        Machine {
            cpu: field("model name").unwrap_or_else(|| "unknown CPU".into()),
            cores: std::thread::available_parallelism().map_or(1, usize::from),
            mhz: field("cpu MHz").and_then(|v| v.parse().ok()),
            profile: if cfg!(debug_assertions) {
                "debug (unoptimized; figures not representative)"
            } else {
                "release"
            },
        }
    }

    /// One line: CPU, cores, clock, profile.
    #[must_use]
    pub fn line(&self) -> String {
        let mhz = self
            .mhz
            .map_or_else(String::new, |m| format!(", {m:.0} MHz"));
        format!(
            "{}, {} logical cores{mhz}; build profile: {}",
            self.cpu, self.cores, self.profile
        )
    }
}

/// One integrator setting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setting {
    /// The method.
    pub method: Method,
    /// `rtol` (adaptive methods), else NaN.
    pub rtol: f64,
    /// RK4 step (or Exact's output step), else NaN.
    pub step: f64,
}

impl Setting {
    /// Short method name as in scene files.
    #[must_use]
    pub fn name(&self) -> &'static str {
        method_name(self.method)
    }
}

pub use crate::run::method_name;

/// A timed point of the work-precision diagram.
#[derive(Clone, Debug)]
pub struct Point {
    /// Seed id.
    pub scene: &'static str,
    /// `cl` or `hdv`.
    pub model: &'static str,
    /// The setting.
    pub setting: Setting,
    /// Error relative to the peak (see the module doc).
    pub error: f64,
    /// Median wall time of the solve, s.
    pub time_median: f64,
    /// Fastest repeat, s.
    pub time_min: f64,
    /// Timed repeats (after one warm-up run).
    pub repeats: usize,
    /// Steps attempted.
    pub steps: usize,
    /// Right-hand-side evaluations.
    pub rhs_evals: usize,
}

/// A setting that could not produce a point, and why.
#[derive(Clone, Debug)]
pub struct Skipped {
    /// Seed id.
    pub scene: &'static str,
    /// Model.
    pub model: &'static str,
    /// The setting.
    pub setting: Setting,
    /// Why (the solver's message, shortened).
    pub reason: String,
}

/// The reference solution of one case.
#[derive(Clone, Debug)]
pub struct Reference {
    /// Seed id.
    pub scene: &'static str,
    /// Model.
    pub model: &'static str,
    /// Mode counts `[axial, u2, u3]`.
    pub modes: Vec<usize>,
    /// End of the compared window, s.
    pub t_end: f64,
    /// Why the window is shorter than the scene's, if it is.
    pub cut: Option<String>,
    /// The reference's method (`dop853`, or `radau5` where DOP853 detects
    /// stiffness).
    pub method: &'static str,
    /// `rtol` of the reference.
    pub rtol: f64,
    /// The reference's difference to the run at `rtol / 10` (relative to
    /// the peak); `None` if that run failed.
    pub self_consistency: Option<f64>,
    /// Peak transverse tip deflection, m.
    pub peak: f64,
    /// Solve time of the reference (one run), s.
    pub time: f64,
}

/// One row of the mode-count study.
#[derive(Clone, Debug)]
pub struct ModeRow {
    /// Seed id.
    pub scene: &'static str,
    /// Model.
    pub model: &'static str,
    /// Mode counts `[axial, u2, u3]`.
    pub modes: Vec<usize>,
    /// Error against the converged mode count (same definition as above).
    pub error: f64,
    /// Median solve time, s (DOP853 at `rtol = 1e-9`).
    pub time_median: f64,
    /// Fastest repeat, s.
    pub time_min: f64,
    /// Repeats.
    pub repeats: usize,
    /// Steps.
    pub steps: usize,
    /// Right-hand-side evaluations.
    pub rhs_evals: usize,
}

/// Everything `kanegen bench` measured.
#[derive(Clone, Debug)]
pub struct Results {
    /// The machine.
    pub machine: Machine,
    /// Whether this was the `--quick` smoke run.
    pub quick: bool,
    /// The work-precision points.
    pub points: Vec<Point>,
    /// The settings that failed.
    pub skipped: Vec<Skipped>,
    /// The references.
    pub references: Vec<Reference>,
    /// The mode-count study.
    pub modes: Vec<ModeRow>,
    /// Cases that could not be run: scene, model, reason.
    pub failed: Vec<(&'static str, &'static str, String)>,
    /// The mode counts taken as converged, per bending field.
    pub converged_modes: usize,
    /// Total wall time of the benchmark, s.
    pub wall: f64,
}

/// A scene ready to solve: system, initial state, output times.
struct Prepared {
    system: GenericSystem<kanegen_runtime::profile::BoundMotion>,
    y0: DVector<f64>,
    times: Vec<f64>,
    /// Indices of `tip_u2` / `tip_u3` among the system's outputs.
    tips: Vec<usize>,
    time_invariant: bool,
    output_every: f64,
}

fn prepare(scene: &Scene, t_end: f64) -> Result<Prepared, Error> {
    let a = engine::assemble(scene)?;
    let names = a.system.output_names().to_vec();
    // The transverse outputs whose field has modes.
    let tips: Vec<usize> = a
        .transverse_outputs()
        .into_iter()
        .filter(|k| {
            kanegen::scene_file::linear_field_of(&a.derived, names[*k])
                .is_ok_and(|f| a.first_mode(&f).is_some())
        })
        .collect();
    if tips.is_empty() {
        return Err(Error::new(format!(
            "{}: no transverse tip output to compare",
            scene.file
        )));
    }
    let mut buf = vec![0.0; names.len()];
    let y0 = engine::initial_state(scene, &a, &mut buf)?;
    Ok(Prepared {
        system: a.system,
        y0,
        times: engine::output_times(t_end, scene.solve.output_every),
        tips,
        time_invariant: a.time_invariant,
        output_every: scene.solve.output_every,
    })
}

/// One solve's result: transverse tips (flattened per output time), the
/// peak state magnitude, work counters, time.
struct Run {
    tips: Vec<f64>,
    y_peak: f64,
    steps: usize,
    rhs_evals: usize,
    wall: Duration,
}

fn solve_once(p: &Prepared, options: &SolverOptions) -> Result<Run, SolveError> {
    let start = Instant::now();
    let result = solve(&p.system, 0.0, &p.y0, &p.times, options);
    let wall = start.elapsed();
    let sol = result.map_err(|f| f.error)?;
    let mut buf = vec![0.0; p.system.output_names().len()];
    let mut tips = Vec::with_capacity(sol.states.len() * p.tips.len());
    let mut y_peak = 0.0f64;
    for y in &sol.states {
        p.system.outputs_inplace(y, &mut buf);
        tips.extend(p.tips.iter().map(|&i| buf[i]));
        y_peak = y_peak.max(y.amax());
    }
    Ok(Run {
        tips,
        y_peak,
        steps: sol.stats.steps,
        rhs_evals: sol.stats.rhs_evals,
        wall,
    })
}

/// DOP853 at `rtol`, or SDIRK4 at `max(rtol, 1e-11)` where DOP853 gives up
/// (stiffness detected: the axial modes of the spin-ups). Returns the run
/// and the method used.
fn solve_robust(p: &Prepared, rtol: f64, scale: f64) -> Result<(Run, Method), SolveError> {
    match solve_once(p, &options(Method::Dop853, rtol, scale)) {
        Ok(r) => Ok((r, Method::Dop853)),
        Err(SolveError::StiffnessDetected { .. }) => {
            solve_once(p, &options(Method::Radau5, rtol.max(1e-11), scale))
                .map(|r| (r, Method::Radau5))
        }
        Err(e) => Err(e),
    }
}

/// Repeats for a solve that took `first` once.
fn repeats_for(first: Duration, quick: bool) -> usize {
    let s = first.as_secs_f64();
    if quick {
        3
    } else if s < 0.02 {
        11
    } else if s < 0.2 {
        7
    } else if s < 1.0 {
        5
    } else {
        3
    }
}

/// Solve once (warm-up, and the result), then time `repeats` more runs.
/// Returns the run, median and minimum time, repeats.
fn timed(
    p: &Prepared,
    options: &SolverOptions,
    quick: bool,
) -> Result<(Run, f64, f64, usize), SolveError> {
    let run = solve_once(p, options)?;
    let n = repeats_for(run.wall, quick);
    let mut times: Vec<f64> = (0..n)
        .map(|_| {
            let start = Instant::now();
            let r = solve(&p.system, 0.0, &p.y0, &p.times, options);
            let el = start.elapsed().as_secs_f64();
            drop(std::hint::black_box(r));
            el
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 {
        times[n / 2]
    } else {
        0.5 * (times[n / 2 - 1] + times[n / 2])
    };
    Ok((run, median, times[0], n))
}

/// `max |a - b| / max |b|`; infinite if the lengths differ.
fn rel_error(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() || b.is_empty() {
        return f64::INFINITY;
    }
    let peak = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let d = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    if peak > 0.0 { d / peak } else { d }
}

fn options(method: Method, rtol: f64, atol_scale: f64) -> SolverOptions {
    let mut o = SolverOptions::with_method(method);
    o.rtol = rtol;
    o.atol = rtol * atol_scale;
    o.max_steps = 20_000_000;
    o
}

fn short(e: &SolveError) -> String {
    let s = e.to_string();
    match s.split_once("; remedy") {
        Some((head, _)) => head.to_string(),
        None => s,
    }
}

/// Progress lines go to standard error.
fn note(msg: &str) {
    eprintln!("bench: {msg}");
}

/// What one case (scene, model) is run with.
struct Plan {
    auto: Vec<f64>,
    radau5: Vec<f64>,
    dopri5: Vec<f64>,
    dop853: Vec<f64>,
    sdirk4: Vec<f64>,
    rk4_halvings: usize,
    rk4_max_steps: f64,
    mode_counts: Vec<usize>,
    converged: usize,
}

impl Plan {
    fn new(quick: bool) -> Plan {
        let pow = |lo: i32, hi: i32| (lo..=hi).map(|k| 10f64.powi(-k)).collect::<Vec<_>>();
        if quick {
            Plan {
                auto: pow(5, 8),
                radau5: pow(4, 5),
                dopri5: pow(4, 6),
                dop853: pow(5, 8),
                sdirk4: pow(4, 5),
                rk4_halvings: 2,
                rk4_max_steps: 1e5,
                mode_counts: vec![1, 2],
                converged: 3,
            }
        } else {
            Plan {
                auto: pow(4, 11),
                radau5: pow(3, 10),
                dopri5: pow(3, 10),
                dop853: pow(4, 11),
                sdirk4: pow(3, 8),
                rk4_halvings: 10,
                rk4_max_steps: 4e5,
                mode_counts: vec![1, 2, 3, 4, 6, 8],
                converged: 10,
            }
        }
    }
}

/// The scene of a seed with a model (and optionally other bending mode
/// counts: every bending field that has modes gets `bending`).
fn seed_scene(seed: &Seed, model: &str, bending: Option<usize>) -> Result<Scene, Error> {
    let mut s = Scene::parse(seed.text, &seed.path(), Path::new("."))?;
    s.model = model.to_string();
    if let Some(n) = bending {
        let system = s.system()?;
        for f in system.fields.iter().filter(|f| f.family == "bending") {
            let key = kanegen::scene_file::key_for_field(&system, f);
            if s.modes.get(&key).is_some_and(|c| c > 0) {
                s.modes.set(&key, n);
            }
        }
    }
    Ok(s)
}

/// The compared window: the scene's end, or (for a diverging run) the last
/// output time before the transverse tip exceeds `L` (as `simulate`).
/// Also returns the peak state magnitude (the atol scale).
fn window(scene: &Scene, quick: bool) -> Result<(f64, Option<String>, f64), Error> {
    let t_full = if quick {
        scene.solve.t_end.min(2.0)
    } else {
        scene.solve.t_end
    };
    let p = prepare(scene, t_full)?;
    let limit = scene.beam.length;
    let k = p.tips.len();
    let (tips, y_peak, failed_at) = match solve_robust(&p, 1e-10, 1e-12 / 1e-10) {
        Ok((run, _)) => (run.tips, run.y_peak, None),
        // A run that blows up fails with a non-finite state: cut there.
        Err(SolveError::NonFinite { time, .. }) => {
            let i = p.times.iter().position(|t| *t >= time).unwrap_or(0);
            let mut q = prepare(scene, p.times[i.saturating_sub(2).max(1)])?;
            q.times.truncate(i.saturating_sub(1).max(2));
            let (run, _) = solve_robust(&q, 1e-10, 1e-2)
                .map_err(|e| Error::new(format!("pilot run failed: {e}")))?;
            (run.tips, run.y_peak, Some(i))
        }
        Err(e) => return Err(Error::new(format!("pilot run failed: {e}"))),
    };
    let first_over = tips
        .chunks(k)
        .position(|c| c.iter().any(|v| !v.is_finite() || v.abs() > limit))
        .or(failed_at);
    Ok(match first_over {
        Some(i) if i >= 2 => {
            let t = p.times[i - 1];
            (
                t,
                Some(format!(
                    "window cut to t = {t} s: the transverse tip exceeds L = {limit} m at t = {} s (the model diverges)",
                    p.times[i.min(p.times.len() - 1)]
                )),
                y_peak,
            )
        }
        Some(_) => {
            return Err(Error::new(format!(
                "{}: the {} run leaves L at once",
                scene.file, scene.model
            )));
        }
        None => (t_full, None, y_peak),
    })
}

/// Tips, method, rtol, self-consistency and solve time of a reference.
type RefRun = (Vec<f64>, Method, f64, Option<f64>, f64);

/// A reference: DOP853 at `rtol` (Radau5 where DOP853 detects stiffness),
/// checked at `rtol / 10`. Returns the tips, the method and rtol used, the
/// self-consistency and the median time.
fn reference(p: &Prepared, scale: f64, quick: bool) -> Result<RefRun, Error> {
    let rtol = if quick { 1e-11 } else { 1e-12 };
    let (_, method) = solve_robust(p, rtol, scale)
        .map_err(|e| Error::new(format!("reference run failed: {e}")))?;
    let rtol = if method == Method::Dop853 {
        rtol
    } else {
        rtol.max(1e-11)
    };
    let run = solve_once(p, &options(method, rtol, scale))
        .map_err(|e| Error::new(format!("reference run failed: {e}")))?;
    let median = run.wall.as_secs_f64();
    let check = solve_once(p, &options(method, rtol / 10.0, scale))
        .ok()
        .map(|c| rel_error(&run.tips, &c.tips));
    Ok((run.tips, method, rtol, check, median))
}

/// Run the whole benchmark (or the `--quick` smoke case). A case whose
/// reference cannot be computed is reported in [`Results::failed`] and
/// skipped.
///
/// # Errors
/// A seed scene that cannot be parsed.
pub fn run(quick: bool) -> Result<Results, Error> {
    let started = Instant::now();
    let plan = Plan::new(quick);
    let machine = Machine::detect();
    note(&machine.line());
    let mut res = Results {
        machine,
        quick,
        points: Vec::new(),
        skipped: Vec::new(),
        references: Vec::new(),
        modes: Vec::new(),
        failed: Vec::new(),
        converged_modes: plan.converged,
        wall: 0.0,
    };
    let cases: Vec<(&Seed, &'static str)> = if quick {
        vec![(&SEEDS[4], "hdv")]
    } else {
        SEEDS.iter().flat_map(|s| [(s, "cl"), (s, "hdv")]).collect()
    };
    for (seed, model) in cases {
        let case_start = Instant::now();
        if let Err(e) = run_case(&mut res, &plan, seed, model, quick) {
            note(&format!("{} {model}: skipped: {}", seed.id, e.reason));
            res.failed
                .push((seed.id, model, e.reason.replace('\n', " ")));
        }
        note(&format!(
            "{} {model}: done in {:.1} s",
            seed.id,
            case_start.elapsed().as_secs_f64()
        ));
    }
    res.wall = started.elapsed().as_secs_f64();
    Ok(res)
}

fn run_case(
    res: &mut Results,
    plan: &Plan,
    seed: &'static Seed,
    model: &'static str,
    quick: bool,
) -> Result<(), Error> {
    let mut scene = seed_scene(seed, model, None)?;
    if quick && let Some(c) = scene.modes.get("u2") {
        scene.modes.set("u2", c.min(2));
    }
    let (t_end, cut, _) = window(&scene, quick)?;
    let p = prepare(&scene, t_end)?;
    // The state's scale within the window (a diverging run's full-length
    // peak would make atol meaningless).
    let (pilot, _) =
        solve_robust(&p, 1e-10, 1e-2).map_err(|e| Error::new(format!("pilot run failed: {e}")))?;
    let scale = 1e-3 * pilot.y_peak.max(1e-12);
    let (ref_tips, ref_method, rtol, consistency, ref_time) = reference(&p, scale, quick)?;
    let peak = ref_tips.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    res.references.push(Reference {
        scene: seed.id,
        model,
        modes: counts_of(&scene.modes),
        t_end,
        cut,
        method: method_name(ref_method),
        rtol,
        self_consistency: consistency,
        peak,
        time: ref_time,
    });
    note(&format!(
        "{} {model}: window {t_end} s, reference {} rtol {rtol:e}, self-consistency {}",
        seed.id,
        method_name(ref_method),
        consistency.map_or_else(|| "n/a".into(), |c| format!("{c:.1e}"))
    ));

    let mut push = |setting: Setting, o: SolverOptions| -> Option<f64> {
        match timed(&p, &o, quick) {
            Ok((run, median, min, n)) => {
                let error = rel_error(&run.tips, &ref_tips);
                res.points.push(Point {
                    scene: seed.id,
                    model,
                    setting,
                    error,
                    time_median: median,
                    time_min: min,
                    repeats: n,
                    steps: run.steps,
                    rhs_evals: run.rhs_evals,
                });
                Some(error)
            }
            Err(e) => {
                res.skipped.push(Skipped {
                    scene: seed.id,
                    model,
                    setting,
                    reason: short(&e),
                });
                None
            }
        }
    };
    for (method, tols) in [
        (Method::Auto, &plan.auto),
        (Method::Dopri5, &plan.dopri5),
        (Method::Dop853, &plan.dop853),
        (Method::Sdirk4, &plan.sdirk4),
        (Method::Radau5, &plan.radau5),
    ] {
        let t0 = Instant::now();
        for &rtol in tols {
            let setting = Setting {
                method,
                rtol,
                step: f64::NAN,
            };
            push(setting, options(method, rtol, scale));
        }
        note(&format!(
            "  {}: {:.1} s",
            method_name(method),
            t0.elapsed().as_secs_f64()
        ));
    }
    // RK4: halve the step from the output interval until the error reaches
    // the reference's level or the step count its cap. Steps above the
    // stability limit fail at once (reported as unstable).
    let t0 = Instant::now();
    let mut h = p.output_every;
    for _ in 0..=plan.rk4_halvings {
        if t_end / h > plan.rk4_max_steps {
            break;
        }
        let method = Method::Rk4 { step: h };
        let setting = Setting {
            method,
            rtol: f64::NAN,
            step: h,
        };
        if push(setting, options(method, 1e-6, scale)).is_some_and(|e| e < 1e-11) {
            break;
        }
        h /= 2.0;
    }
    note(&format!("  rk4: {:.1} s", t0.elapsed().as_secs_f64()));
    if p.time_invariant {
        let mut o = options(Method::Exact, 1e-6, scale);
        o.h0 = Some(p.output_every);
        let setting = Setting {
            method: Method::Exact,
            rtol: f64::NAN,
            step: p.output_every,
        };
        push(setting, o);
    }

    // Mode counts: every bending field with modes gets n, against n =
    // converged; DOP853 at rtol = 1e-10 (SDIRK4 where DOP853 detects
    // stiffness).
    let t0 = Instant::now();
    let ref_scene = seed_scene(seed, model, Some(plan.converged))?;
    let pr = prepare(&ref_scene, t_end)?;
    let mode_rtol = if quick { 1e-8 } else { 1e-9 };
    let (conv, _) = solve_robust(&pr, mode_rtol / 100.0, scale)
        .map_err(|e| Error::new(format!("converged-mode reference failed: {}", short(&e))))?;
    for &n in &plan.mode_counts {
        let s = seed_scene(seed, model, Some(n))?;
        let pn = prepare(&s, t_end)?;
        let mut r = timed(&pn, &options(Method::Dop853, mode_rtol, scale), quick);
        if r.is_err() {
            r = timed(&pn, &options(Method::Radau5, mode_rtol, scale), quick);
        }
        if let Ok((run, median, min, reps)) = r {
            res.modes.push(ModeRow {
                scene: seed.id,
                model,
                modes: counts_of(&s.modes),
                error: rel_error(&run.tips, &conv.tips),
                time_median: median,
                time_min: min,
                repeats: reps,
                steps: run.steps,
                rhs_evals: run.rhs_evals,
            });
        }
    }
    note(&format!("  modes: {:.1} s", t0.elapsed().as_secs_f64()));
    Ok(())
}

fn fmt_opt(v: f64) -> String {
    if v.is_nan() {
        String::new()
    } else {
        format!("{v:e}")
    }
}

/// The work-precision CSV (`scene,model,method,tolerance,step,error,
/// time_median_s,time_min_s,repeats,steps,rhs_evals`).
#[must_use]
pub fn csv(res: &Results) -> String {
    let mut s = String::from(
        "scene,model,method,tolerance,step,error,time_median_s,time_min_s,repeats,steps,rhs_evals\n",
    );
    for p in &res.points {
        s.push_str(&format!(
            "{},{},{},{},{},{:e},{:e},{:e},{},{},{}\n",
            p.scene,
            p.model,
            p.setting.name(),
            fmt_opt(p.setting.rtol),
            fmt_opt(p.setting.step),
            p.error,
            p.time_median,
            p.time_min,
            p.repeats,
            p.steps,
            p.rhs_evals
        ));
    }
    s
}

/// The skipped settings as CSV (`scene,model,method,tolerance,step,reason`).
#[must_use]
pub fn skipped_csv(res: &Results) -> String {
    let mut s = String::from("scene,model,method,tolerance,step,reason\n");
    for k in &res.skipped {
        s.push_str(&format!(
            "{},{},{},{},{},\"{}\"\n",
            k.scene,
            k.model,
            k.setting.name(),
            fmt_opt(k.setting.rtol),
            fmt_opt(k.setting.step),
            k.reason.replace('"', "'")
        ));
    }
    s
}

/// The mode-count study as CSV.
#[must_use]
pub fn modes_csv(res: &Results) -> String {
    let mut s = String::from(
        "scene,model,axial,u2,u3,error_vs_converged,time_median_s,time_min_s,repeats,steps,rhs_evals\n",
    );
    for r in &res.modes {
        s.push_str(&format!(
            "{},{},{},{:e},{:e},{:e},{},{},{}\n",
            r.scene,
            r.model,
            join_counts(&r.modes),
            r.error,
            r.time_median,
            r.time_min,
            r.repeats,
            r.steps,
            r.rhs_evals
        ));
    }
    s
}

/// The fastest point of a case with `error <= target`.
#[must_use]
pub fn fastest<'a>(res: &'a Results, scene: &str, model: &str, target: f64) -> Option<&'a Point> {
    res.points
        .iter()
        .filter(|p| p.scene == scene && p.model == model && p.error <= target)
        .min_by(|a, b| a.time_median.total_cmp(&b.time_median))
}

fn setting_label(s: &Setting) -> String {
    match s.method {
        Method::Rk4 { step } => format!("rk4 h={step:.3e}"),
        Method::Exact => format!("exact (dt={})", s.step),
        m => format!("{} rtol={:.0e}", method_name(m), s.rtol),
    }
}

fn ms(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.1} µs", s * 1e6)
    } else if s < 1.0 {
        format!("{:.2} ms", s * 1e3)
    } else {
        format!("{s:.2} s")
    }
}

/// The summary (markdown).
#[must_use]
pub fn summary(res: &Results, command: &str) -> String {
    let mut s = String::new();
    s.push_str("# kanegen bench: work-precision summary\n\n");
    s.push_str(&format!("- Machine: {}\n", res.machine.line()));
    s.push_str(&format!("- Command: `{command}`\n"));
    s.push_str(&format!(
        "- Wall time of the whole benchmark: {:.1} s{}\n\n",
        res.wall,
        if res.quick {
            " (`--quick` smoke run: one tiny case; not a measurement)"
        } else {
            ""
        }
    ));
    s.push_str(
        "Error = max over output times of the transverse tip deflection's \
         deviation from the reference, relative to its peak. Reference = same \
         model and modes, DOP853 at the tightest tolerance (rtol below), \
         self-consistency = its difference to rtol/10. Time = median wall time \
         of `integrate::solve` on the generic system (what `kanegen` runs), \
         assembly excluded. `atol = rtol * 1e-3 * max|y|`. Diverging CL runs \
         are compared on a window that ends before the tip leaves L (as `kanegen simulate`).\n\n",
    );
    s.push_str("## References\n\n| scene | model | modes (a,u2,u3) | window (s) | reference | self-consistency | peak tip (m) | ref time (1 run) |\n|---|---|---|---|---|---|---|---|\n");
    for r in &res.references {
        s.push_str(&format!(
            "| {} | {} | {} | {}{} | {} rtol={:.0e} | {} | {:.3e} | {} |\n",
            r.scene,
            r.model,
            join_counts(&r.modes),
            r.t_end,
            if r.cut.is_some() { " (cut)" } else { "" },
            r.method,
            r.rtol,
            r.self_consistency
                .map_or_else(|| "n/a".into(), |c| format!("{c:.1e}")),
            r.peak,
            ms(r.time)
        ));
    }
    for r in res.references.iter().filter(|r| r.cut.is_some()) {
        s.push_str(&format!(
            "\n- {} {}: {}",
            r.scene,
            r.model,
            r.cut.as_deref().unwrap_or_default()
        ));
    }
    s.push_str("\n\n## Fastest method per target error\n\n| scene | model | error <= 1e-6 | time | error <= 1e-9 | time |\n|---|---|---|---|---|---|\n");
    for r in &res.references {
        let cell = |t: f64| match fastest(res, r.scene, r.model, t) {
            Some(p) => (
                format!("{} ({:.1e})", setting_label(&p.setting), p.error),
                ms(p.time_median),
            ),
            None => ("not reached".into(), "-".into()),
        };
        let (a, ta) = cell(1e-6);
        let (b, tb) = cell(1e-9);
        s.push_str(&format!(
            "| {} | {} | {a} | {ta} | {b} | {tb} |\n",
            r.scene, r.model
        ));
    }
    s.push_str(&format!(
        "\n## Mode counts: error against the converged count ({} per bending field) versus cost\n\n\
         DOP853 at rtol = 1e-9 (Radau5 where DOP853 detects stiffness; time error far below the modal error); the \
         bending fields with modes get n modes, the axial count is the scene's. \
         Pick the smallest n whose error you accept, then the fastest method \
         at that target from the table above.\n\n\
         | scene | model | modes (a,u2,u3) | error vs converged | time | rhs evals |\n|---|---|---|---|---|---|\n",
        res.converged_modes
    ));
    for m in &res.modes {
        s.push_str(&format!(
            "| {} | {} | {} | {:.2e} | {} | {} |\n",
            m.scene,
            m.model,
            join_counts(&m.modes),
            m.error,
            ms(m.time_median),
            m.rhs_evals
        ));
    }
    for (scene, model, reason) in &res.failed {
        s.push_str(&format!("\n- Case {scene} {model} not run: {reason}\n"));
    }
    if !res.skipped.is_empty() {
        s.push_str("\n## Skipped settings (hopeless or failed; not in the CSV)\n\n| scene | model | setting | reason |\n|---|---|---|---|\n");
        for k in &res.skipped {
            s.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                k.scene,
                k.model,
                setting_label(&k.setting),
                k.reason.replace('|', "/")
            ));
        }
    }
    s.push_str("\nFiles: `workprecision.csv` (all points), `skipped.csv`, `modes.csv`, `wp-<scene>.png/.svg` (log error against log time, one line per method; CL left, HDV right).\n");
    s
}

/// Mode counts in the model's field order, for the tables.
fn counts_of(modes: &kanegen::scene_file::Modes) -> Vec<usize> {
    modes.counts.iter().map(|(_, c)| *c).collect()
}

fn join_counts(c: &[usize]) -> String {
    c.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_error_is_relative_to_the_peak() {
        assert_eq!(rel_error(&[1.0, 2.0], &[1.0, 4.0]), 0.5);
        assert!(rel_error(&[1.0], &[1.0, 2.0]).is_infinite());
    }

    #[test]
    fn machine_line_names_the_profile() {
        assert!(Machine::detect().line().contains("build profile"));
    }
}
