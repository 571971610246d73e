//! Scene -> derived system -> generic (dynamic-size) system -> integration
//! -> tip histories. The one place where the CLI calls the generator and the
//! runtime's numerical API.
//!
//! A run stops early, keeping what it computed, when the beam *diverges*:
//! a tip displacement exceeds the beam length (far outside any linear
//! model's validity) or the state stops being finite.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, StepStatus, Stepper};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::profile::{Motion, Profile, TableProfile};
use kanegen_runtime::system::Outputs;
use nalgebra::DVector;

use crate::CliError;
use crate::scene::{OUTPUT_NAMES, Scene, Signal};

/// Why a run ended before its end time.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    /// A tip displacement exceeded the beam length, or went non-finite.
    Diverged {
        /// First output time at which it was seen, s.
        time: f64,
        /// What was seen.
        reason: String,
    },
    /// The integrator gave up (its message names time, cause and remedy).
    SolverFailed {
        /// Time reached, s.
        time: f64,
        /// The integrator's message.
        message: String,
    },
}

/// Work counters of one run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Work {
    /// Steps attempted.
    pub steps: usize,
    /// Right-hand-side evaluations.
    pub rhs_evals: usize,
    /// LU factorizations / matrix exponentials.
    pub factorizations: usize,
    /// Wall-clock time of assembly plus integration.
    pub wall: Duration,
}

/// The tip histories of one run: all three outputs at each output time.
#[derive(Clone, Debug)]
pub struct History {
    /// Model name (`cl`, `hdv`, or the description's path).
    pub model: String,
    /// Mode counts used, `[axial, u2, u3]`.
    pub modes: [usize; 3],
    /// Output times, s.
    pub times: Vec<f64>,
    /// `tip_u1`, `tip_u2`, `tip_u3` per output time, m.
    pub tips: Vec<[f64; 3]>,
    /// Why the run stopped early, if it did.
    pub stop: Option<Stop>,
    /// Work counters.
    pub work: Work,
    /// The integrator used.
    pub method: String,
}

impl History {
    /// One output's column.
    #[must_use]
    pub fn column(&self, k: usize) -> Vec<f64> {
        self.tips.iter().map(|t| t[k]).collect()
    }

    /// The time of divergence, if the run diverged.
    #[must_use]
    pub fn diverged_at(&self) -> Option<f64> {
        match &self.stop {
            Some(Stop::Diverged { time, .. }) => Some(*time),
            _ => None,
        }
    }
}

/// The derived systems, derived once per model and process.
fn derived(model: &str) -> Result<Arc<DerivedSystem>, CliError> {
    static CACHE: OnceLock<Mutex<HashMap<String, Arc<DerivedSystem>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(d) = cache.lock().expect("cache lock").get(model) {
        return Ok(d.clone());
    }
    let d =
        kanegen::derive_model(model).map_err(|e| CliError::new(format!("model `{model}`: {e}")))?;
    let system = Arc::new(d.system);
    cache
        .lock()
        .expect("cache lock")
        .insert(model.to_string(), system.clone());
    Ok(system)
}

/// Which scene mode count (`0` axial, `1` u2, `2` u3) a field takes: by its
/// direction, else by its name (`u1`/`s` axial, `u2`, `u3`).
fn field_slot(name: &str, direction: Option<u8>) -> Option<usize> {
    match name {
        "u2" => return Some(1),
        "u3" => return Some(2),
        "u1" | "s" => return Some(0),
        _ => {}
    }
    direction.map(usize::from).filter(|d| *d < 3)
}

fn profile(sig: &Signal) -> Result<Profile, String> {
    Ok(match sig {
        Signal::Zero => Profile::Zero,
        Signal::Constant { value } => Profile::Constant { value: *value },
        Signal::Ramp { rate } => Profile::ramp(*rate),
        Signal::SpinUp {
            final_value,
            ramp_time,
        } => Profile::SpinUp {
            final_value: *final_value,
            ramp_time: *ramp_time,
        },
        Signal::OneMinusCos {
            amplitude,
            frequency,
        } => Profile::OneMinusCos {
            amplitude: *amplitude,
            frequency: *frequency,
        },
        Signal::Sine {
            amplitude,
            frequency,
        } => Profile::Sine {
            amplitude: *amplitude,
            frequency: *frequency,
            phase: 0.0,
        },
        Signal::Table { points, .. } => {
            let (t, v) = points.iter().copied().unzip();
            Profile::Table(TableProfile::new(t, v).map_err(|e| e.to_string())?)
        }
    })
}

/// The runtime's motion for a scene.
///
/// # Errors
/// A table that the runtime's spline refuses.
pub fn motion(scene: &Scene) -> Result<Motion, CliError> {
    let mut m = Motion::at_rest();
    for (k, sig) in scene.motion.iter().enumerate() {
        m.signals[k] = profile(sig).map_err(|e| {
            CliError::new(format!(
                "{}: `motion.{}`: {e}",
                scene.file,
                crate::scene::SIGNAL_NAMES[k]
            ))
        })?;
    }
    Ok(m)
}

/// The output times `0, dt, 2 dt, ...`, ending exactly at `t_end`.
#[must_use]
pub fn output_times(t_end: f64, dt: f64) -> Vec<f64> {
    let n = (t_end / dt + 1e-9).floor() as usize;
    let mut times: Vec<f64> = (0..=n).map(|k| k as f64 * dt).collect();
    if t_end - times[n] > 1e-9 * dt {
        times.push(t_end);
    }
    times
}

/// A scene's system, assembled.
pub struct Assembled {
    /// The derived term table.
    pub derived: Arc<DerivedSystem>,
    /// The numeric system.
    pub system: GenericSystem<Motion>,
    /// Whether every motion signal is constant.
    pub time_invariant: bool,
}

/// Derive (once per model) and assemble the scene's system.
///
/// # Errors
/// The model cannot be derived, lacks a constant, has a field no `[modes]`
/// entry can count, or cannot be assembled.
pub fn assemble(scene: &Scene) -> Result<Assembled, CliError> {
    let system = derived(&scene.model)?;
    let at = |what: &str| format!("{}: {what}", scene.file);

    // Parameters: constants by the shipped models' names, mode counts by field.
    let mut constants = BTreeMap::new();
    for (name, value) in beam_constants(scene) {
        if system.constants.contains(&name) {
            constants.insert(name, value);
        }
    }
    if let Some((extra, _)) = scene
        .constants
        .iter()
        .find(|(n, _)| !system.constants.contains(n))
    {
        return Err(CliError::new(at(&format!(
            "`constants.{extra}`: model `{}` has no constant `{extra}` (its constants: {})",
            scene.model,
            system.constants.join(", ")
        ))));
    }
    if let Some(missing) = system
        .constants
        .iter()
        .find(|c| !constants.contains_key(*c))
    {
        return Err(CliError::new(at(&format!(
            "model `{}` needs the constant `{missing}`: give it in a [constants] table",
            scene.model
        ))));
    }
    let mode_counts: BTreeMap<String, usize> = field_modes(&system, scene)?.into_iter().collect();
    let motion = motion(scene)?;
    let time_invariant = motion.is_time_invariant();
    let params = Parameters {
        constants,
        mode_counts,
        time_invariant,
        ..Parameters::default()
    };
    let sys = GenericSystem::new(&system, &params, motion)
        .map_err(|e| CliError::new(at(&format!("model `{}`: {e}", scene.model))))?;
    Ok(Assembled {
        derived: system,
        system: sys,
        time_invariant,
    })
}

/// The offset in `q` of the first mode of the field in direction `slot`
/// (`1` = u2, `2` = u3), if it has modes.
fn first_mode(a: &Assembled, slot: usize) -> Option<usize> {
    let name = a
        .derived
        .fields
        .iter()
        .find(|f| field_slot(&f.name, f.direction) == Some(slot))?
        .name
        .clone();
    a.system
        .coordinate_layout()
        .iter()
        .find(|blk| blk.field == name)
        .map(|blk| blk.offset)
}

/// The motion-dependent stiffness of the first bending mode along a run,
/// relative to its elastic stiffness: what HDV adds to CL (the stiffness
/// variation effect) and CL's own total.
#[derive(Clone, Debug, Default)]
pub struct StiffnessProbe {
    /// Sample times, s.
    pub times: Vec<f64>,
    /// `(K_hdv(t) - K_cl(t))_11 / K_elastic_11` of the bending direction
    /// where it is largest.
    pub added_by_hdv: Vec<f64>,
    /// `K_cl(t)_11 / K_elastic_11` (1 at rest; below 0 the mode is unstable).
    pub cl_total: Vec<f64>,
    /// The bending direction sampled (`tip_u2` or `tip_u3`).
    pub direction: &'static str,
}

/// Sample [`StiffnessProbe`] for a scene, with `cl` and `hdv` as the two
/// models, at `samples` times.
///
/// # Errors
/// As [`assemble`].
pub fn stiffness_probe(scene: &Scene, samples: usize) -> Result<StiffnessProbe, CliError> {
    let with_model = |m: &str| {
        let mut s = scene.clone();
        s.model = m.to_string();
        assemble(&s)
    };
    let cl = with_model("cl")?;
    let hdv = with_model("hdv")?;
    let mut best = StiffnessProbe::default();
    let mut best_size = -1.0;
    for (slot, name) in [(1usize, "tip_u2"), (2, "tip_u3")] {
        let (Some(kc), Some(kh)) = (first_mode(&cl, slot), first_mode(&hdv, slot)) else {
            continue;
        };
        let el_c = cl.system.elastic_stiffness()[(kc, kc)];
        let el_h = hdv.system.elastic_stiffness()[(kh, kh)];
        let mut p = StiffnessProbe {
            direction: name,
            ..StiffnessProbe::default()
        };
        for k in 0..samples.max(2) {
            let t = scene.solve.t_end * k as f64 / (samples.max(2) - 1) as f64;
            let c = cl.system.stiffness_at(t)[(kc, kc)];
            let h = hdv.system.stiffness_at(t)[(kh, kh)];
            p.times.push(t);
            p.added_by_hdv.push(h / el_h - c / el_c);
            p.cl_total.push(c / el_c);
        }
        let size = p.added_by_hdv.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if size > best_size {
            best_size = size;
            best = p;
        }
    }
    Ok(best)
}

/// Run a scene. `progress(t)` is called now and then with the time reached.
///
/// # Errors
/// The model cannot be derived or assembled for these parameters, or the
/// solver settings are invalid. Numerical trouble during the run is not an
/// error: it ends the run, and [`History::stop`] says why.
pub fn run(scene: &Scene, progress: &dyn Fn(f64)) -> Result<History, CliError> {
    let started = Instant::now();
    let at = |what: &str| format!("{}: {what}", scene.file);
    let assembled = assemble(scene)?;
    let sys = &assembled.system;
    let time_invariant = assembled.time_invariant;
    let counts = scene.modes.as_array();

    // Output columns: find tip_u1..3 among the system's outputs.
    let names = sys.output_names().to_vec();
    let index: Vec<Option<usize>> = OUTPUT_NAMES
        .iter()
        .map(|o| names.iter().position(|n| n == o))
        .collect();
    let n = sys.coordinate_count();
    let mut buf = vec![0.0; names.len()];
    let tips = |y: &DVector<f64>, buf: &mut Vec<f64>| -> [f64; 3] {
        sys.outputs_inplace(y, buf);
        let mut t = [0.0; 3];
        for k in 0..3 {
            if let Some(i) = index[k] {
                t[k] = buf[i];
            }
        }
        t
    };

    // Initial state: the first mode of u2 (u3) scaled to the tip deflection.
    let mut y0 = DVector::zeros(2 * n);
    for (slot, tip) in [(1usize, scene.initial.tip_u2), (2, scene.initial.tip_u3)] {
        if tip == 0.0 {
            continue;
        }
        let Some(offset) = first_mode(&assembled, slot) else {
            return Err(CliError::new(at(&format!(
                "`initial.tip_u{}` needs a u{} mode, and the model has none",
                slot + 1,
                slot + 1
            ))));
        };
        let mut unit = DVector::zeros(2 * n);
        unit[offset] = 1.0;
        let per_unit = tips(&unit, &mut buf)[slot];
        if per_unit.abs() < 1e-12 {
            return Err(CliError::new(at(&format!(
                "`initial.tip_u{}`: the first u{} mode does not move the tip",
                slot + 1,
                slot + 1
            ))));
        }
        y0[offset] = tip / per_unit;
    }

    // Integrator.
    let s = &scene.solve;
    let method = match s.method.as_str() {
        "rk4" => Method::Rk4 {
            step: s.step.unwrap_or(1e-3),
        },
        "dopri5" => Method::Dopri5,
        "dop853" => Method::Dop853,
        "sdirk4" => Method::Sdirk4,
        "exact" => {
            if !time_invariant {
                return Err(CliError::new(at(
                    "`solve.method`: \"exact\" needs constant motion (every signal zero or constant); use \"sdirk4\"",
                )));
            }
            Method::Exact
        }
        other => {
            return Err(CliError::new(at(&format!(
                "`solve.method`: unknown method \"{other}\""
            ))));
        }
    };
    let mut options = SolverOptions::with_method(method);
    options.rtol = s.rtol;
    options.atol = s.atol;
    options.max_steps = 50_000_000;
    if matches!(method, Method::Exact) {
        options.h0 = Some(s.output_every);
    } else if let Some(h) = s.step {
        options.h0 = Some(h);
    }

    let times = output_times(s.t_end, s.output_every);
    let limit = scene.beam.length;
    let mut history = History {
        model: scene.model.clone(),
        modes: counts,
        times: Vec::with_capacity(times.len()),
        tips: Vec::with_capacity(times.len()),
        stop: None,
        work: Work::default(),
        method: s.method.clone(),
    };
    let diverged = |t: f64, tip: &[f64; 3]| -> Option<Stop> {
        if tip.iter().any(|v| !v.is_finite()) {
            return Some(Stop::Diverged {
                time: t,
                reason: "the tip displacement is no longer finite".into(),
            });
        }
        let (k, v) = tip
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .expect("three outputs");
        (v.abs() > limit).then(|| Stop::Diverged {
            time: t,
            reason: format!(
                "|{}| = {:.3} m exceeds the beam length {limit} m",
                OUTPUT_NAMES[k],
                v.abs()
            ),
        })
    };

    let t0 = times[0];
    let tip0 = tips(&y0, &mut buf);
    history.times.push(t0);
    history.tips.push(tip0);
    let mut stepper = Stepper::new(sys, t0, &y0, s.t_end, options)
        .map_err(|e| CliError::new(at(&format!("solver: {e}"))))?;
    let mut next = 1;
    let mut y = y0.clone();
    let mut last_report = Instant::now();
    'outer: while next < times.len() {
        match stepper.step() {
            Ok(StepStatus::Accepted) => {}
            Ok(StepStatus::Rejected) => continue,
            Ok(StepStatus::Finished) => break,
            Err(e) => {
                history.stop = Some(Stop::SolverFailed {
                    time: stepper.t(),
                    message: e.to_string(),
                });
                break;
            }
        }
        let t_now = stepper.t();
        while next < times.len() && times[next] <= t_now + 1e-12 * s.t_end {
            let t = times[next].min(t_now);
            if let Err(e) = stepper.interpolate(t, &mut y) {
                history.stop = Some(Stop::SolverFailed {
                    time: t,
                    message: e.to_string(),
                });
                break 'outer;
            }
            let tip = tips(&y, &mut buf);
            history.times.push(times[next]);
            history.tips.push(tip);
            next += 1;
            if let Some(stop) = diverged(times[next - 1], &tip) {
                history.stop = Some(stop);
                break 'outer;
            }
        }
        // The state between output times can diverge too (a non-finite
        // state makes the stepper fail on its own).
        if last_report.elapsed() > Duration::from_millis(100) {
            progress(t_now);
            last_report = Instant::now();
        }
    }
    let st = stepper.stats();
    history.work = Work {
        steps: st.steps,
        rhs_evals: st.rhs_evals,
        factorizations: st.factorizations,
        wall: started.elapsed(),
    };
    progress(history.times.last().copied().unwrap_or(0.0));
    Ok(history)
}

/// Derive a model (`cl`, `hdv` or a description path) for the audit.
///
/// # Errors
/// The generator's message (file, line, caret) as the reason.
pub fn derivation(model: &str) -> Result<kanegen::Derivation, CliError> {
    kanegen::derive_model(model).map_err(|e| CliError::new(format!("model `{model}`: {e}")))
}

/// A scene's mode counts paired with the model's field names.
///
/// # Errors
/// A field that no `[modes]` entry can count.
pub fn field_modes(
    system: &DerivedSystem,
    scene: &Scene,
) -> Result<Vec<(String, usize)>, CliError> {
    let counts = scene.modes.as_array();
    system
        .fields
        .iter()
        .map(|f| {
            field_slot(&f.name, f.direction)
                .map(|slot| (f.name.clone(), counts[slot]))
                .ok_or_else(|| {
                    CliError::new(format!(
                        "{}: model `{}`: field `{}` is not along a1, a2 or a3, so [modes] cannot give its count",
                        scene.file, system.model, f.name
                    ))
                })
        })
        .collect()
}

/// What the generator's specialization needs to know about a scene: the
/// class of each signal (zero, constant, constant rate, time-varying), the
/// wanted outputs and the fields that start nonzero.
#[must_use]
pub fn scene_spec(system: &DerivedSystem, scene: &Scene) -> kanegen::scene::SceneSpec {
    use kanegen::scene::{SceneSpec, SignalClass};
    let stem = std::path::Path::new(&scene.file)
        .file_stem()
        .map_or_else(|| "scene".to_string(), |s| s.to_string_lossy().into_owned());
    let mut name: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() || name.starts_with(|c: char| c.is_ascii_digit()) {
        name.insert_str(0, "scene_");
    }
    let mut spec = SceneSpec::at_rest(&name);
    for (k, sig) in scene.motion.iter().enumerate() {
        spec.signals[k] = match sig {
            Signal::Zero => SignalClass::Zero,
            Signal::Constant { value } => SignalClass::Constant(Some(*value)),
            Signal::Ramp { rate } => SignalClass::ConstantRate(Some(*rate)),
            _ => SignalClass::TimeVarying,
        };
    }
    spec.outputs.clone_from(&scene.solve.outputs);
    for (slot, tip) in [(1usize, scene.initial.tip_u2), (2, scene.initial.tip_u3)] {
        if tip != 0.0
            && let Some(f) = system
                .fields
                .iter()
                .find(|f| field_slot(&f.name, f.direction) == Some(slot))
        {
            spec.initially_nonzero.push(f.name.clone());
        }
    }
    spec
}

/// The scene's constants: the beam properties under the shipped models'
/// names (`L`, `rho`, `EA`, `EIzz`, `EIyy`), then its `[constants]` table
/// (which may override them).
#[must_use]
pub fn beam_constants(scene: &Scene) -> Vec<(String, f64)> {
    let b = &scene.beam;
    let mut c: Vec<(String, f64)> = [
        ("L", b.length),
        ("rho", b.mass_per_length),
        ("EA", b.ea),
        ("EIzz", b.ei_zz),
        ("EIyy", b.ei_yy),
    ]
    .into_iter()
    .map(|(n, v)| (n.to_string(), v))
    .collect();
    for (n, v) in &scene.constants {
        c.retain(|(m, _)| m != n);
        c.push((n.clone(), *v));
    }
    c
}

/// Write the wanted columns of a history as CSV (`t,tip_u1,tip_u2,tip_u3`,
/// or the subset `wanted`, in that order).
///
/// # Errors
/// The writer failed.
pub fn write_csv<W: std::io::Write>(
    out: W,
    history: &History,
    wanted: &[String],
) -> std::io::Result<()> {
    let cols: Vec<usize> = OUTPUT_NAMES
        .iter()
        .enumerate()
        .filter(|(_, n)| wanted.iter().any(|w| w == *n))
        .map(|(k, _)| k)
        .collect();
    let mut header = vec!["t"];
    header.extend(cols.iter().map(|k| OUTPUT_NAMES[*k]));
    let mut w = kanegen_runtime::csv::CsvWriter::new(out, &header)?;
    let mut row = Vec::with_capacity(cols.len() + 1);
    for (t, tip) in history.times.iter().zip(&history.tips) {
        row.clear();
        row.push(*t);
        row.extend(cols.iter().map(|k| tip[*k]));
        w.row(&row)?;
    }
    w.finish().map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_times_end_at_t_end() {
        let t = output_times(1.0, 0.1);
        assert_eq!(t.len(), 11);
        assert!((t[10] - 1.0).abs() < 1e-12);
        let t = output_times(1.05, 0.1);
        assert_eq!(*t.last().unwrap(), 1.05);
    }
}
