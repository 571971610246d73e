//! `kanegen simulate SCENE.toml [-o OUT.csv]`.

use std::path::{Path, PathBuf};

use kanegen_engine::output::AtomicFile;
use kanegen_engine::{CsvSink, RowSink, Scene, Stop, linearization, simulate};

use crate::{CliError, plot};

/// Run one scene and stream its CSV (to `output`, or standard output) row
/// by row as it is computed.
///
/// A run that diverges (a tip displacement beyond the beam length) is not an
/// error: the rows up to the divergence are written and a warning says when.
/// A solver failure is an error: the rows computed so far land in
/// `OUT.incomplete.csv` (marked incomplete by its name), and an existing
/// `OUT.csv` is left untouched, so a failed rerun never destroys a finished
/// result.
///
/// With `linearization_error`, the scene is run again at order 3 once its
/// rows are written, and the estimate goes to standard error (a failure of
/// that second run is an error, but the rows stay).
///
/// # Errors
/// A bad scene, a model that cannot be derived or assembled, a solver
/// failure, or an output that cannot be written.
pub fn run(
    scene_path: &Path,
    output: Option<&Path>,
    linearization_error: bool,
    plot: Option<&Path>,
) -> Result<(), CliError> {
    let scene = Scene::load(scene_path)?;
    let mut kept = Kept::default();
    if linearization_error {
        // Refuse before the run, not after it.
        linearization::higher_order_scene(&scene)?;
    }
    let wanted = &scene.solve.outputs;
    let (summary, incomplete) = match output {
        Some(path) => {
            let file = AtomicFile::create(path)
                .map_err(|e| CliError::new(format!("{}: cannot create: {e}", path.display())))?;
            let cannot =
                |e: std::io::Error| CliError::new(format!("{}: cannot write: {e}", path.display()));
            let mut sink = CsvSink::new(file, wanted);
            let summary = simulate(
                &scene,
                &mut Tee {
                    sink: &mut sink,
                    kept: plot.map(|_| &mut kept),
                },
                &|_| {},
            )?;
            let file = sink.finish().map_err(cannot)?;
            if matches!(summary.stop, Some(Stop::SolverFailed { .. })) {
                let inc = incomplete_path(path);
                file.commit_as(&inc)
                    .map_err(|e| CliError::new(format!("{}: cannot write: {e}", inc.display())))?;
                (summary, Some(inc))
            } else {
                file.commit().map_err(cannot)?;
                (summary, None)
            }
        }
        None => {
            let stdout = std::io::stdout().lock();
            let mut sink = CsvSink::new(stdout, wanted);
            let summary = simulate(
                &scene,
                &mut Tee {
                    sink: &mut sink,
                    kept: plot.map(|_| &mut kept),
                },
                &|_| {},
            )?;
            drop(
                sink.finish()
                    .map_err(|e| CliError::new(format!("standard output: {e}")))?,
            );
            (summary, None)
        }
    };
    if let Some(stem) = plot {
        // The rows are written; a plot is drawn from whatever ran, also up
        // to a divergence or a solver failure.
        draw(&scene, &summary.model, &kept, stem)?;
    }
    if summary.methods.len() > 1 {
        eprintln!(
            "note: method \"auto\" ran {} (Hairer's stiffness test fired)",
            kanegen_engine::run::methods_text(&summary.methods)
        );
    }
    let estimate = || -> Result<(), CliError> {
        if linearization_error {
            let (e, _) = linearization::estimate(&scene, None, &|_| {})?;
            eprintln!("linearization error of order 1: {e}");
        }
        Ok(())
    };
    match &summary.stop {
        None => estimate(),
        Some(Stop::Diverged { time, reason }) => {
            eprintln!(
                "warning: the {} model diverged at t = {time} s ({reason}); the rows stop there",
                summary.model
            );
            if scene.inputs.iter().any(|(_, s)| !s.is_zero()) {
                eprintln!(
                    "cause: a tip displacement beyond the beam length is far outside the model's range: the \
                     applied loads ([inputs]) may be too large for it, or a motion-dependent stiffness made \
                     it unstable; remedy: lower the loads, or check the steady motion with `kanegen frequencies`"
                );
            } else {
                eprintln!(
                    "cause: a motion-dependent stiffness made the linearized system unstable (for CL: a spin \
                     above the first bending frequency, which CL cannot stiffen against); remedy: use the hdv \
                     model, or check the motion with `kanegen frequencies`"
                );
            }
            estimate()
        }
        Some(Stop::SolverFailed { time, message }) => Err(CliError::with_detail(
            match &incomplete {
                Some(p) => format!(
                    "the solver stopped at t = {time} s; the rows computed until then are in {} (incomplete)",
                    p.display()
                ),
                None => {
                    format!("the solver stopped at t = {time} s; the rows above are incomplete")
                }
            },
            vec![message.clone()],
        )),
    }
}

/// The rows of a run, kept for its plot.
#[derive(Default)]
struct Kept {
    names: Vec<String>,
    times: Vec<f64>,
    columns: Vec<Vec<f64>>,
}

/// A sink that forwards every row and keeps a copy when asked.
struct Tee<'a, S: RowSink> {
    sink: &'a mut S,
    kept: Option<&'a mut Kept>,
}

impl<S: RowSink> RowSink for Tee<'_, S> {
    fn begin(&mut self, outputs: &[String]) -> std::io::Result<()> {
        if let Some(k) = self.kept.as_deref_mut() {
            k.names = outputs.to_vec();
            k.columns = vec![Vec::new(); outputs.len()];
        }
        self.sink.begin(outputs)
    }

    fn row(&mut self, t: f64, values: &[f64]) -> std::io::Result<()> {
        if let Some(k) = self.kept.as_deref_mut() {
            k.times.push(t);
            for (c, v) in k.columns.iter_mut().zip(values) {
                c.push(*v);
            }
        }
        self.sink.row(t, values)
    }
}

/// `STEM.png` and `STEM.svg`: one panel per wanted output (the CSV's
/// columns), tip displacements in m, free speeds and angles in the units of
/// the description.
fn draw(scene: &Scene, model: &str, kept: &Kept, stem: &Path) -> Result<(), CliError> {
    let wanted = &scene.solve.outputs;
    let panels: Vec<plot::Panel<'_>> = kept
        .names
        .iter()
        .zip(&kept.columns)
        .filter(|(n, _)| wanted.is_empty() || wanted.contains(n))
        .map(|(n, c)| plot::Panel {
            label: if n.starts_with("tip_") {
                format!("{n} (m)")
            } else {
                n.clone()
            },
            values: c,
        })
        .collect();
    // A description path is shown by its file name.
    let model = Path::new(model)
        .file_name()
        .map_or_else(|| model.to_string(), |n| n.to_string_lossy().into_owned());
    let title = format!("{} ({model})", scene.file);
    plot::write_panels(&title, &kept.times, &panels, stem).map_err(CliError::new)
}

/// `OUT.csv` -> `OUT.incomplete.csv`.
fn incomplete_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(|| "out".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(|| "csv".into(), |e| e.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.incomplete.{ext}"))
}
