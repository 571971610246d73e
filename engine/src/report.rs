//! `report.md` of `kanegen reproduce`.

use std::fmt::Write;
use std::time::Duration;

use crate::judge::{self, AxialLoad, Convergence};
use crate::reproduce::SceneResult;
use crate::run::{History, Stop};
use kanegen::scene_file::Signal;

/// How the measurement was made.
#[derive(Clone, Copy, Debug)]
pub struct RunInfo {
    /// Worker threads.
    pub threads: usize,
    /// Wall time of all runs.
    pub measured: Duration,
    /// Whether `--quick` settings were used.
    pub quick: bool,
}

fn motion_text(motion: &[(String, Signal)]) -> String {
    let parts: Vec<String> = motion
        .iter()
        .map(|(n, s)| (s, n))
        .filter(|(s, _)| !s.is_zero())
        .map(|(s, n)| match s {
            Signal::Zero => unreachable!(),
            Signal::Constant { value } => format!("{n} = {value}"),
            Signal::Ramp { rate } => format!("{n} = {rate} t"),
            Signal::SpinUp {
                final_value,
                ramp_time,
            } => format!("{n} = spin-up to {final_value} over Ts = {ramp_time} s"),
            Signal::OneMinusCos {
                amplitude,
                frequency,
            } => format!("{n} = {amplitude} (1 - cos {frequency} t)"),
            Signal::Sine {
                amplitude,
                frequency,
            } => format!("{n} = {amplitude} sin {frequency} t"),
            Signal::Table { file, .. } => format!("{n} = table {}", file.display()),
            Signal::Input => format!("{n} = input (held at zero)"),
        })
        .collect();
    if parts.is_empty() {
        "at rest".into()
    } else {
        parts.join(", ")
    }
}

fn fmt_m(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() >= 0.01 && x.abs() < 1000.0 {
        format!("{x:.4}")
    } else {
        format!("{x:.3e}")
    }
}

fn stop_text(h: &History) -> String {
    match &h.stop {
        None => "no".into(),
        Some(Stop::Diverged { time, .. }) => format!("yes, at t = {time:.2} s"),
        Some(Stop::SolverFailed { time, .. }) => format!("solver stopped at t = {time:.2} s"),
    }
}

fn conv_text(c: &Convergence) -> String {
    format!(
        "({}) vs ({}): {} {:.2} % -> {}",
        counts(&c.modes.0),
        counts(&c.modes.1),
        c.how,
        100.0 * c.measure,
        if c.converged {
            "converged"
        } else {
            "NOT converged"
        }
    )
}

/// Mode counts as `s=1, u2=3` (the fields specialization kept, in the
/// model's order).
fn counts(modes: &[(String, usize)]) -> String {
    modes
        .iter()
        .map(|(f, c)| format!("{f}={c}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn work_row(out: &mut String, label: &str, h: &History) {
    let _ = writeln!(
        out,
        "| {label} | {} | ({}) | {} | {} | {} | {:.0} |",
        h.model,
        counts(&h.modes),
        crate::run::methods_text(&h.methods),
        h.work.steps,
        h.work.rhs_evals,
        h.work.wall.as_secs_f64() * 1000.0
    );
}

/// Render the report.
#[must_use]
pub fn render(results: &[SceneResult], info: &RunInfo) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "# Reliability of classical linear modeling: kanegen reproduce\n"
    );
    let _ = writeln!(
        o,
        "The seed paper's five scenes (Yoo 1995; physics.md section 5), spin-up with both Ts = 240 s and Ts = 15 s, \
         each run with the classical linear model (CL) and the hybrid deformation variable model (HDV, the reference), \
         both derived by kanegen from their descriptions and integrated by the generic runtime path.\n"
    );
    let _ = writeln!(
        o,
        "Produced by `kanegen reproduce` (kanegen {}){}, {:.1} s of runs on {} threads.\n",
        env!("CARGO_PKG_VERSION"),
        if info.quick {
            " with --quick settings (looser tolerances, coarser output)"
        } else {
            ""
        },
        info.measured.as_secs_f64(),
        info.threads
    );
    if let Some(r) = results.first() {
        let b = r.scene.beam;
        let _ = writeln!(
            o,
            "Beam: L = {} m, rho = {} kg/m, EA = {:e} N, EIzz = {:e} N m^2, EIyy = {:e} N m^2.\n",
            b.length, b.mass_per_length, b.ea, b.ei_zz, b.ei_yy
        );
    }

    let _ = writeln!(o, "## Summary\n");
    let _ = writeln!(
        o,
        "| scene | motion | HDV peak (m) | CL peak (m) | max \\|CL - HDV\\| (m) | relative to HDV peak | CL diverged | verdict on CL |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|");
    for r in results {
        let c = &r.judgement.comparison;
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {:.1} % | {} | **{}** |",
            r.seed.number,
            motion_text(&r.scene.motion),
            fmt_m(c.hdv_peak.0),
            fmt_m(c.cl_peak.0),
            fmt_m(c.max_diff.0),
            100.0 * c.relative,
            stop_text(&r.base.0),
            r.judgement.verdict.label()
        );
    }
    let _ = writeln!(
        o,
        "\nPeaks and differences are of the transverse tip displacement, the norm of (tip_u2, tip_u3); \
         CL's peak and the difference are taken up to CL's divergence, if any.\n"
    );

    let _ = writeln!(o, "## How the verdict is computed\n");
    let _ = writeln!(o, "{}\n", judge::CRITERIA);
    let _ = writeln!(
        o,
        "A run stops, keeping its data, when a tip displacement exceeds the beam length L or stops being finite \
         (\"diverged\"): far outside any linear model's validity.\n"
    );

    for r in results {
        let j = &r.judgement;
        let c = &j.comparison;
        let _ = writeln!(o, "## Scene {}: {}\n", r.seed.number, r.seed.title);
        let _ = writeln!(
            o,
            "- Scene file: `{}`; motion: {}; initial tip deflection: u2 = {} m, u3 = {} m; t_end = {} s.",
            r.seed.path(),
            motion_text(&r.scene.motion),
            r.scene.initial.get("tip_u2"),
            r.scene.initial.get("tip_u3"),
            r.scene.solve.t_end
        );
        let _ = writeln!(
            o,
            "- Peak transverse tip deflection: HDV {} m at t = {:.2} s; CL {} m at t = {:.2} s.",
            fmt_m(c.hdv_peak.0),
            c.hdv_peak.1,
            fmt_m(c.cl_peak.0),
            c.cl_peak.1
        );
        let _ = writeln!(
            o,
            "- Largest CL - HDV difference: {} m at t = {:.2} s, {:.2} % of the HDV peak (compared up to t = {:.2} s).",
            fmt_m(c.max_diff.0),
            c.max_diff.1,
            100.0 * c.relative,
            c.until
        );
        let _ = writeln!(o, "- CL diverged: {}.", stop_text(&r.base.0));
        if let Some(Stop::Diverged { reason, .. }) = &r.base.0.stop {
            let _ = writeln!(o, "  ({reason})");
        }
        let freq = |f: Option<f64>| f.map_or("n/a".to_string(), |v| format!("{v:.3} rad/s"));
        let _ = writeln!(
            o,
            "- Mean oscillation frequency (zero crossings): CL {}, HDV {}.",
            freq(j.frequencies.0),
            freq(j.frequencies.1)
        );
        if let Some(e) = j.half_motion_error {
            let _ = writeln!(
                o,
                "- With the motion halved: CL - HDV difference {:.2} % of the HDV peak (full motion: {:.2} %).",
                100.0 * e,
                100.0 * c.relative
            );
        }
        let l = &j.load;
        let _ = writeln!(
            o,
            "- Stiffness variation effect (HDV minus CL, first {} bending mode, fraction of its elastic stiffness): \
             mean {:+.3e}, range {:+.3e} to {:+.3e} -> axial load: {}. CL's own stiffness of that mode: lowest {:+.3} \
             (at t = {:.2} s){}.",
            r.probe.direction.trim_start_matches("tip_"),
            l.mean,
            l.range.0,
            l.range.1,
            match l.load {
                AxialLoad::None => "none",
                AxialLoad::Persistent => "persistent",
                AxialLoad::Alternating => "alternating",
            },
            l.cl_min.0,
            l.cl_min.1,
            l.cl_negative_at
                .map_or(String::new(), |t| format!(", negative from t = {t:.2} s"))
        );
        match &r.convergence {
            Some((c, h)) => {
                let _ = writeln!(
                    o,
                    "- Mode convergence: CL {}; HDV {}.",
                    conv_text(c),
                    conv_text(h)
                );
            }
            None => {
                let _ = writeln!(o, "- Mode convergence: not checked (--quick).");
            }
        }
        let _ = writeln!(
            o,
            "- Linearization error of linear HDV (estimated by order {} beside it): {}.",
            r.linearization.0.order, r.linearization.0
        );
        let _ = writeln!(
            o,
            "- **Verdict on CL: {}** (criterion {}): {}.\n",
            j.verdict.label(),
            j.criterion,
            j.reason
        );
        let _ = writeln!(
            o,
            "| run | model | modes (fields kept by specialization) | methods that ran | steps | rhs evaluations | wall (ms) |"
        );
        let _ = writeln!(o, "|---|---|---|---|---|---|---|");
        work_row(&mut o, "mu", &r.base.0);
        work_row(&mut o, "mu", &r.base.1);
        if let Some((a, b)) = &r.plus_one {
            work_row(&mut o, "mu + 1", a);
            work_row(&mut o, "mu + 1", b);
        }
        if let Some((a, b)) = &r.half {
            work_row(&mut o, "half motion", a);
            work_row(&mut o, "half motion", b);
        }
        work_row(
            &mut o,
            &format!("order {}", r.linearization.0.order),
            &r.linearization.1,
        );
        let _ = writeln!(
            o,
            "\nFiles: `{id}-cl.csv`, `{id}-hdv.csv`, `{id}-hdv-order{order}.csv`{plots}.\n",
            id = r.seed.id,
            order = r.linearization.0.order,
            plots = if info.quick {
                String::new()
            } else {
                format!(", `{id}.png`, `{id}.svg`", id = r.seed.id)
            }
        );
    }
    o
}
