//! The seed paper's study: its five scenes, each with CL and HDV (and
//! again with one more mode per field, and with the motion halved where
//! criterion 5 needs it), judged by [`crate::judge`]; HDV also at order 3,
//! for its own linearization error ([`crate::linearization`]).

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use crate::Error;
use crate::judge::{self, Judgement};
use crate::linearization::{self, LinearizationError};
use crate::run::{self as engine, History, StiffnessProbe};
use crate::seeds::{SEEDS, Seed};
use kanegen::scene_file::Scene;

/// Progress of a long study, for a front end to show (a progress bar, a
/// log line). Calls come from worker threads.
pub trait Progress: Sync {
    /// A phase starts: `total` units of work (simulated milliseconds, or
    /// points), named `label`.
    fn start(&self, label: &str, total: u64);
    /// `done` units of the current phase are finished.
    fn set(&self, done: u64);
    /// The current phase is over.
    fn finish(&self);
}

/// A [`Progress`] that shows nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _label: &str, _total: u64) {}
    fn set(&self, _done: u64) {}
    fn finish(&self) {}
}

/// Which run of a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The scene's mode counts.
    Base,
    /// One more mode in every field that has modes.
    PlusOne,
    /// Every motion signal halved.
    HalfMotion,
    /// The scene at [`linearization::ESTIMATE_ORDER`] (HDV only): linear
    /// HDV's own linearization error.
    HigherOrder,
}

/// Everything measured on one scene.
#[derive(Debug)]
pub struct SceneResult {
    /// The seed.
    pub seed: Seed,
    /// The scene (as run, model `hdv`).
    pub scene: Scene,
    /// CL and HDV at the scene's modes.
    pub base: (History, History),
    /// CL and HDV at `mu + 1` (not run with `--quick`).
    pub plus_one: Option<(History, History)>,
    /// CL and HDV with the motion halved, if criterion 5 needed them.
    pub half: Option<(History, History)>,
    /// The stiffness probe.
    pub probe: StiffnessProbe,
    /// The verdict and its numbers.
    pub judgement: Judgement,
    /// Mode convergence of CL and HDV (not checked with `--quick`).
    pub convergence: Option<(judge::Convergence, judge::Convergence)>,
    /// Linear HDV's estimated linearization error, and the order-3 run
    /// behind it.
    pub linearization: (LinearizationError, History),
}

struct Job {
    scene: usize,
    model: &'static str,
    variant: Variant,
    spec: Scene,
}

fn variant_scene(base: &Scene, model: &str, variant: Variant) -> Scene {
    let mut s = base.clone();
    s.model = model.to_string();
    match variant {
        Variant::Base => {}
        Variant::PlusOne => {
            for (_, c) in &mut s.modes.counts {
                if *c > 0 {
                    *c += 1;
                }
            }
        }
        Variant::HalfMotion => {
            for (_, sig) in &mut s.motion {
                *sig = sig.scaled(0.5);
            }
        }
        Variant::HigherOrder => {
            if let Ok(higher) = linearization::higher_order_scene(&s) {
                s = higher;
            } else {
                // Reported by the run itself, with the model's reason.
                s.order = linearization::ESTIMATE_ORDER;
            }
        }
    }
    s
}

/// Quick settings for tests: coarser output grids and looser tolerances
/// (and, in [`measure`], no `mu + 1` runs); the scenes, mode counts and end
/// times are kept, since the verdicts depend on them.
fn quicken(s: &mut Scene) {
    s.solve.rtol = s.solve.rtol.max(1e-6);
    s.solve.atol = s.solve.atol.max(1e-9);
    s.solve.output_every = s.solve.output_every.max(s.solve.t_end / 400.0);
}

/// Run `jobs` on `threads` workers, longest first; progress in simulated
/// seconds.
fn run_jobs(
    jobs: Vec<Job>,
    threads: usize,
    bar: &dyn Progress,
) -> Result<Vec<(usize, &'static str, Variant, History)>, Error> {
    let mut jobs = jobs;
    jobs.sort_by(|a, b| b.spec.solve.t_end.total_cmp(&a.spec.solve.t_end));
    let next = AtomicUsize::new(0);
    let done = AtomicU64::new(0);
    let results = Mutex::new(Vec::new());
    let first_error: Mutex<Option<Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(jobs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(job) = jobs.get(k) else { break };
                    if first_error.lock().expect("lock").is_some() {
                        break;
                    }
                    let seen = AtomicU64::new(0);
                    let report = |t: f64| {
                        let ms = (t * 1000.0) as u64;
                        let before = seen.swap(ms, Ordering::SeqCst);
                        let total = done.fetch_add(ms.saturating_sub(before), Ordering::SeqCst)
                            + ms.saturating_sub(before);
                        bar.set(total);
                    };
                    match engine::run(&job.spec, &report) {
                        Ok(h) => {
                            // A diverged run ends early: count the rest as done.
                            let end = (job.spec.solve.t_end * 1000.0) as u64;
                            let before = seen.load(Ordering::SeqCst);
                            let total = done
                                .fetch_add(end.saturating_sub(before), Ordering::SeqCst)
                                + end.saturating_sub(before);
                            bar.set(total);
                            results.lock().expect("lock").push((
                                job.scene,
                                job.model,
                                job.variant,
                                h,
                            ));
                        }
                        Err(e) => {
                            let mut slot = first_error.lock().expect("lock");
                            if slot.is_none() {
                                *slot = Some(Error::with_detail(
                                    format!(
                                        "scene {} ({}): {}",
                                        job.spec.file, job.model, e.reason
                                    ),
                                    e.detail,
                                ));
                            }
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().expect("lock") {
        return Err(e);
    }
    Ok(results.into_inner().expect("lock"))
}

fn take(
    results: &mut Vec<(usize, &'static str, Variant, History)>,
    scene: usize,
    model: &str,
    variant: Variant,
) -> History {
    let k = results
        .iter()
        .position(|r| r.0 == scene && r.1 == model && r.2 == variant)
        .expect("every job ran");
    results.swap_remove(k).3
}

/// Measure every seed scene: runs, probes, verdicts.
///
/// # Errors
/// A scene or model that cannot be set up.
pub fn measure(
    threads: usize,
    quick: bool,
    progress: &dyn Progress,
) -> Result<Vec<SceneResult>, Error> {
    let mut scenes = Vec::new();
    for seed in SEEDS {
        let mut s = Scene::parse(seed.text, &seed.path(), Path::new("."))?;
        if quick {
            quicken(&mut s);
        }
        scenes.push(s);
    }
    let mut jobs = Vec::new();
    for (k, s) in scenes.iter().enumerate() {
        let variants: &[Variant] = if quick {
            &[Variant::Base]
        } else {
            &[Variant::Base, Variant::PlusOne]
        };
        for &variant in variants {
            for model in ["cl", "hdv"] {
                jobs.push(Job {
                    scene: k,
                    model,
                    variant,
                    spec: variant_scene(s, model, variant),
                });
            }
        }
        jobs.push(Job {
            scene: k,
            model: "hdv",
            variant: Variant::HigherOrder,
            spec: variant_scene(s, "hdv", Variant::HigherOrder),
        });
    }
    let total: u64 = jobs
        .iter()
        .map(|j| (j.spec.solve.t_end * 1000.0) as u64)
        .sum();
    progress.start("runs", total);
    let results = run_jobs(jobs, threads, progress);
    progress.finish();
    let mut results = results?;

    // Criterion 5 needs the half-motion runs; make them only where it applies.
    let mut base = Vec::new();
    let mut half_jobs = Vec::new();
    for (k, s) in scenes.iter().enumerate() {
        let cl = take(&mut results, k, "cl", Variant::Base);
        let hdv = take(&mut results, k, "hdv", Variant::Base);
        if judge::needs_half_motion(&cl, &hdv) {
            for model in ["cl", "hdv"] {
                half_jobs.push(Job {
                    scene: k,
                    model,
                    variant: Variant::HalfMotion,
                    spec: variant_scene(s, model, Variant::HalfMotion),
                });
            }
        }
        base.push((cl, hdv));
    }
    let mut half_results = if half_jobs.is_empty() {
        Vec::new()
    } else {
        let total: u64 = half_jobs
            .iter()
            .map(|j| (j.spec.solve.t_end * 1000.0) as u64)
            .sum();
        progress.start("half motion", total);
        let r = run_jobs(half_jobs, threads, progress);
        progress.finish();
        r?
    };

    let mut out = Vec::new();
    for (k, ((cl, hdv), scene)) in base.into_iter().zip(scenes).enumerate() {
        let plus_one = (!quick).then(|| {
            (
                take(&mut results, k, "cl", Variant::PlusOne),
                take(&mut results, k, "hdv", Variant::PlusOne),
            )
        });
        let half = if half_results.iter().any(|r| r.0 == k) {
            Some((
                take(&mut half_results, k, "cl", Variant::HalfMotion),
                take(&mut half_results, k, "hdv", Variant::HalfMotion),
            ))
        } else {
            None
        };
        let higher = take(&mut results, k, "hdv", Variant::HigherOrder);
        let estimate = linearization::compare(
            &hdv,
            &higher,
            linearization::ESTIMATE_ORDER,
            scene.beam.length,
        );
        let probe = engine::stiffness_probe(&scene, 400)?;
        let judgement = judge::judge(&cl, &hdv, half.as_ref().map(|(a, b)| (a, b)), &probe);
        let convergence = plus_one
            .as_ref()
            .map(|(cl1, hdv1)| (judge::convergence(&cl, cl1), judge::convergence(&hdv, hdv1)));
        out.push(SceneResult {
            seed: SEEDS[k],
            scene,
            base: (cl, hdv),
            plus_one,
            half,
            probe,
            judgement,
            convergence,
            linearization: (estimate, higher),
        });
    }
    Ok(out)
}

/// Write a history's wanted columns to `path`, atomically.
///
/// # Errors
/// The file cannot be created or written.
pub fn write_csv(path: &Path, h: &History, wanted: &[String]) -> Result<(), Error> {
    let mut f = crate::output::AtomicFile::create(path)
        .map_err(|e| Error::new(format!("{}: cannot create: {e}", path.display())))?;
    h.write_csv(&mut f, wanted)
        .and_then(|()| f.commit())
        .map_err(|e| Error::new(format!("{}: cannot write: {e}", path.display())))
}
