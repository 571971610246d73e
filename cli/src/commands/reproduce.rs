//! `kanegen reproduce [--out DIR]`: the seed paper's five scenes, each with
//! CL and HDV, judged ([`kanegen_engine::reproduce`]); this file draws and
//! prints.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use kanegen_engine::report;
use kanegen_engine::reproduce::{self, Progress, SceneResult, measure};

use crate::CliError;
use crate::plot::{self, Curve, Figure};

/// A progress bar on a terminal, nothing otherwise.
pub struct Bar {
    bar: Mutex<ProgressBar>,
    template: &'static str,
}

impl Bar {
    /// Bars in this style (an indicatif template).
    pub fn new(template: &'static str) -> Bar {
        Bar {
            bar: Mutex::new(ProgressBar::hidden()),
            template,
        }
    }
}

impl Progress for Bar {
    fn start(&self, label: &str, total: u64) {
        if !std::io::stderr().is_terminal() {
            return;
        }
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template(self.template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_message(label.to_string());
        if let Ok(mut b) = self.bar.lock() {
            *b = bar;
        }
    }

    fn set(&self, done: u64) {
        if let Ok(b) = self.bar.lock() {
            b.set_position(done);
        }
    }

    fn finish(&self) {
        if let Ok(b) = self.bar.lock() {
            b.finish_and_clear();
        }
    }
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
    // The transverse outputs whose field has modes, one colour each.
    let active: Vec<(usize, &str)> = hdv
        .transverse
        .iter()
        .map(|k| hdv.outputs[*k].as_str())
        .filter(|name| {
            hdv.column(name)
                .is_some_and(|c| c.iter().any(|v| *v != 0.0))
        })
        .enumerate()
        .map(|(colour, name)| (colour + 1, name))
        .collect();
    let columns: Vec<(Vec<f64>, Vec<f64>)> = active
        .iter()
        .map(|(_, name)| {
            (
                hdv.column(name).unwrap_or_default(),
                cl.column(name).unwrap_or_default(),
            )
        })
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
    let bar = Bar::new("{msg:12} [{bar:40}] {percent:>3}% simulated time, {elapsed} elapsed");
    let results = measure(threads, quick, &bar)?;
    let measured = started.elapsed();

    let mut files = Vec::new();
    for r in &results {
        for h in [&r.base.0, &r.base.1] {
            let name = format!("{}-{}.csv", r.seed.id, h.model);
            reproduce::write_csv(&out.join(&name), h, &r.scene.solve.outputs)?;
            files.push(name);
        }
        let (estimate, higher) = &r.linearization;
        let name = format!("{}-hdv-order{}.csv", r.seed.id, estimate.order);
        reproduce::write_csv(&out.join(&name), higher, &r.scene.solve.outputs)?;
        files.push(name);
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
    kanegen_engine::output::write(&out.join("report.md"), text.as_bytes()).map_err(|e| {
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
