//! `kanegen bench [--out DIR] [--quick]`: work-precision benchmarks of every
//! integrator on every seed scene with both models (see
//! [`kanegen_engine::workprecision`]); writes `workprecision.csv`, `skipped.csv`,
//! `modes.csv`, one diagram per scene (`wp-<scene>.png`, `.svg`),
//! `machine.txt` and `summary.md` into DIR.

use std::path::Path;

use kanegen_engine::seeds::SEEDS;
use kanegen_engine::workprecision;

use crate::CliError;
use crate::wpplot;

/// Run the benchmark and write its outputs into `out`.
///
/// # Errors
/// A seed scene or reference that fails, or an output that cannot be
/// written.
pub fn run(out: &Path, quick: bool) -> Result<(), CliError> {
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::new(format!("{}: cannot create: {e}", out.display())))?;
    let res = workprecision::run(quick)?;
    let write = |name: &str, text: &str| {
        let path = out.join(name);
        kanegen_engine::output::write(&path, text.as_bytes())
            .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))
    };
    write("workprecision.csv", &workprecision::csv(&res))?;
    write("skipped.csv", &workprecision::skipped_csv(&res))?;
    write("modes.csv", &workprecision::modes_csv(&res))?;
    write("machine.txt", &format!("{}\n", res.machine.line()))?;
    let command = format!(
        "kanegen bench --out {}{}",
        out.display(),
        if quick { " --quick" } else { "" }
    );
    write("summary.md", &workprecision::summary(&res, &command))?;
    for seed in SEEDS {
        if res.points.iter().any(|p| p.scene == seed.id) {
            let title = format!(
                "Work-precision, scene {} ({}): {}",
                seed.number, seed.id, seed.title
            );
            wpplot::write(&res, seed.id, &title, out).map_err(CliError::new)?;
        }
    }
    eprintln!(
        "bench: {} points, {} skipped, written to {} in {:.1} s",
        res.points.len(),
        res.skipped.len(),
        out.display(),
        res.wall
    );
    Ok(())
}
