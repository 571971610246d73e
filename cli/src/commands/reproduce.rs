//! `kanegen reproduce [--out DIR]`: the seed paper's five scenes, each with
//! CL and HDV, judged by [`crate::judge`].

use std::io::IsTerminal;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use crate::CliError;
use crate::atomic::AtomicFile;
use crate::engine::{self, History, StiffnessProbe};
use crate::judge::{self, Judgement};
use crate::plot::{self, Curve, Figure};
use crate::report;
use crate::scene::Scene;
use crate::seeds::{SEEDS, Seed};

/// Which run of a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The scene's mode counts.
    Base,
    /// One more mode in every field that has modes.
    PlusOne,
    /// Every motion signal halved.
    HalfMotion,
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
            for c in [&mut s.modes.axial, &mut s.modes.u2, &mut s.modes.u3] {
                if *c > 0 {
                    *c += 1;
                }
            }
        }
        Variant::HalfMotion => {
            for sig in &mut s.motion {
                *sig = sig.scaled(0.5);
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
    bar: &ProgressBar,
) -> Result<Vec<(usize, &'static str, Variant, History)>, CliError> {
    let mut jobs = jobs;
    jobs.sort_by(|a, b| b.spec.solve.t_end.total_cmp(&a.spec.solve.t_end));
    let next = AtomicUsize::new(0);
    let done = AtomicU64::new(0);
    let results = Mutex::new(Vec::new());
    let first_error: Mutex<Option<CliError>> = Mutex::new(None);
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
                        bar.set_position(total);
                    };
                    match engine::run(&job.spec, &report) {
                        Ok(h) => {
                            // A diverged run ends early: count the rest as done.
                            let end = (job.spec.solve.t_end * 1000.0) as u64;
                            let before = seen.load(Ordering::SeqCst);
                            let total = done
                                .fetch_add(end.saturating_sub(before), Ordering::SeqCst)
                                + end.saturating_sub(before);
                            bar.set_position(total);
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
                                *slot = Some(CliError::new(format!(
                                    "scene {} ({}): {}",
                                    job.spec.file, job.model, e.reason
                                )));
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

fn progress_bar(total_ms: u64, label: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total_ms);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:12} [{bar:40}] {percent:>3}% simulated time, {elapsed} elapsed",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(label.to_string());
    bar
}

/// Measure every seed scene: runs, probes, verdicts.
///
/// # Errors
/// A scene or model that cannot be set up.
pub fn measure(threads: usize, quick: bool) -> Result<Vec<SceneResult>, CliError> {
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
    }
    let total: u64 = jobs
        .iter()
        .map(|j| (j.spec.solve.t_end * 1000.0) as u64)
        .sum();
    let bar = progress_bar(total, "runs");
    let mut results = run_jobs(jobs, threads, &bar)?;
    bar.finish_and_clear();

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
        let bar = progress_bar(total, "half motion");
        let r = run_jobs(half_jobs, threads, &bar)?;
        bar.finish_and_clear();
        r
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
        });
    }
    Ok(out)
}

fn write_csv(path: &Path, h: &History, wanted: &[String]) -> Result<(), CliError> {
    let mut f = AtomicFile::create(path)
        .map_err(|e| CliError::new(format!("{}: cannot create: {e}", path.display())))?;
    engine::write_csv(&mut f, h, wanted)
        .and_then(|()| f.commit())
        .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))
}

fn draw(r: &SceneResult, stem: &Path) -> Result<(), CliError> {
    let (cl, hdv) = &r.base;
    let c = &r.judgement.comparison;
    let y_limit = if cl.diverged_at().is_some() {
        2.5 * c.hdv_peak.0
    } else {
        1.3 * c.hdv_peak.0.max(c.cl_peak.0)
    };
    let note = cl.diverged_at().map(|t| {
        format!(
            "CL diverges: |tip| > L = {} m at t = {t:.2} s",
            r.scene.beam.length
        )
    });
    let active: Vec<(usize, &str)> = [
        (1usize, "tip_u2", r.scene.modes.u2),
        (2, "tip_u3", r.scene.modes.u3),
    ]
    .into_iter()
    .filter(|(_, _, m)| *m > 0)
    .map(|(slot, name, _)| (slot, name))
    .collect();
    let columns: Vec<(Vec<f64>, Vec<f64>)> = active
        .iter()
        .map(|(slot, _)| (hdv.column(*slot), cl.column(*slot)))
        .collect();
    let mut curves = Vec::new();
    for ((slot, name), (h, c)) in active.iter().zip(&columns) {
        curves.push(Curve {
            label: format!("HDV {name}"),
            times: &hdv.times,
            values: h,
            dashed: false,
            colour: slot - 1,
        });
        curves.push(Curve {
            label: format!("CL {name}"),
            times: &cl.times,
            values: c,
            dashed: true,
            colour: slot - 1,
        });
    }
    let fig = Figure {
        title: format!("Scene {}: {}", r.seed.number, r.seed.title),
        curves,
        t_end: r.scene.solve.t_end,
        y_limit,
        note,
    };
    plot::write_png_and_svg(&fig, stem).map_err(CliError::new)
}

/// Run `kanegen reproduce`.
///
/// # Errors
/// A scene or model that cannot be set up, or an output that cannot be
/// written.
pub fn run(out: &Path, jobs: Option<usize>, quick: bool) -> Result<(), CliError> {
    let started = Instant::now();
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::new(format!("{}: cannot create the folder: {e}", out.display())))?;
    let threads = jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get)
    });
    let results = measure(threads, quick)?;
    let measured = started.elapsed();

    let mut files = Vec::new();
    for r in &results {
        for h in [&r.base.0, &r.base.1] {
            let name = format!("{}-{}.csv", r.seed.id, h.model);
            write_csv(&out.join(&name), h, &r.scene.solve.outputs)?;
            files.push(name);
        }
        if !quick {
            draw(r, &out.join(r.seed.id))?;
            files.push(format!("{}.png", r.seed.id));
            files.push(format!("{}.svg", r.seed.id));
        }
    }
    let text = report::render(
        &results,
        &report::RunInfo {
            threads,
            measured,
            quick,
        },
    );
    crate::atomic::write(&out.join("report.md"), text.as_bytes()).map_err(|e| {
        CliError::new(format!(
            "{}: cannot write: {e}",
            out.join("report.md").display()
        ))
    })?;

    println!(
        "kanegen reproduce: {} scenes, CL vs HDV, {:.1} s on {threads} threads",
        results.len(),
        started.elapsed().as_secs_f64()
    );
    for r in &results {
        println!(
            "  scene {:3} {:22} CL: {}",
            r.seed.number,
            r.seed.id,
            r.judgement.verdict.label()
        );
    }
    println!(
        "wrote {} (report.md and {} files)",
        out.display(),
        files.len()
    );
    Ok(())
}
