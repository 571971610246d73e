//! Scene -> derived system -> generic (dynamic-size) system -> integration
//! -> output rows. The one place where the engine calls the generator and
//! the runtime's numerical API.
//!
//! Everything here is known by the names of the derived system: fields,
//! signals and outputs. A run streams its rows to a [`RowSink`] as they are
//! computed ([`simulate`]); [`run`] keeps them in a [`History`] for the
//! studies that need the whole record.
//!
//! A run stops early, keeping what it computed, when the beam *diverges*:
//! an output exceeds the beam length (far outside any linear model's
//! validity) or the state stops being finite.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use kanegen::scene_file::{Scene, Signal, linear_field_of};
use kanegen_runtime::generic::{GenericSystem, Parameters};
use kanegen_runtime::integrate::{Method, SolverOptions, StepStatus, Stepper};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::profile::{BoundMotion, Motion, Profile, TableProfile};
use kanegen_runtime::system::{FirstOrderSystem as _, Outputs};
use nalgebra::DVector;

use crate::Error;

/// The most output rows a run may produce: 1e12 rows of a few numbers are
/// tens of terabytes, more than any disk holds. A scene asking for more is
/// refused before anything runs.
pub const MAX_OUTPUT_ROWS: f64 = 1e12;

/// Why a run ended before its end time.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    /// An output exceeded the beam length, or went non-finite.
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

/// What a finished (or stopped) run reports, besides its rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Model name (`cl`, `hdv`, or the description's path).
    pub model: String,
    /// Mode counts used, by field name, in the model's field order.
    pub modes: Vec<(String, usize)>,
    /// Every output of the model, in order: the columns of each row.
    pub outputs: Vec<String>,
    /// The outputs displaced across the beam (carried by fields along a2 or
    /// a3, not along the beam's axis): indices into [`Summary::outputs`].
    pub transverse: Vec<usize>,
    /// Why the run stopped early, if it did.
    pub stop: Option<Stop>,
    /// Work counters.
    pub work: Work,
    /// The integrator asked for (`solve.method`).
    pub method: String,
    /// The methods that ran, each with the time it started at (`auto` may
    /// switch from an explicit to a stiff method).
    pub methods: Vec<(f64, String)>,
    /// Rows produced.
    pub rows: usize,
}

/// Where a run's rows go, as they are computed: every output of the model
/// at one output time.
pub trait RowSink {
    /// The run's columns, before its first row: the outputs of the
    /// assembled system, in order (after specialization, the wanted ones).
    ///
    /// # Errors
    /// The sink cannot start (a header that cannot be written).
    fn begin(&mut self, outputs: &[String]) -> std::io::Result<()> {
        let _ = outputs;
        Ok(())
    }

    /// One row: the output time and the value of every output.
    ///
    /// # Errors
    /// The sink cannot take the row (a full disk): the run stops with this
    /// error; rows already taken stay taken.
    fn row(&mut self, t: f64, values: &[f64]) -> std::io::Result<()>;
}

/// A [`RowSink`] writing CSV (`t` and the wanted outputs, in the model's
/// order) through the runtime's writer, row by row; the header is written
/// when the run says what its columns are.
pub struct CsvSink<W: std::io::Write> {
    out: Option<W>,
    writer: Option<kanegen_runtime::csv::CsvWriter<W>>,
    wanted: Vec<String>,
    columns: Vec<usize>,
    buf: Vec<f64>,
}

impl<W: std::io::Write> CsvSink<W> {
    /// A sink for the `wanted` outputs (by name).
    pub fn new(out: W, wanted: &[String]) -> Self {
        CsvSink {
            out: Some(out),
            writer: None,
            wanted: wanted.to_vec(),
            columns: Vec::new(),
            buf: Vec::with_capacity(wanted.len() + 1),
        }
    }

    /// Flush and return the writer.
    ///
    /// # Errors
    /// The final flush failed, or the run never began.
    pub fn finish(self) -> std::io::Result<W> {
        match (self.writer, self.out) {
            (Some(w), _) => w.finish(),
            (None, Some(out)) => Ok(out),
            (None, None) => Err(std::io::Error::other("CSV sink without output")),
        }
    }
}

impl<W: std::io::Write> RowSink for CsvSink<W> {
    fn begin(&mut self, outputs: &[String]) -> std::io::Result<()> {
        if let Some(w) = self.wanted.iter().find(|w| !outputs.contains(w)) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("unknown output `{w}` (outputs: {})", outputs.join(", ")),
            ));
        }
        self.columns = (0..outputs.len())
            .filter(|k| self.wanted.contains(&outputs[*k]))
            .collect();
        let mut header = vec!["t"];
        header.extend(self.columns.iter().map(|k| outputs[*k].as_str()));
        let out = self
            .out
            .take()
            .ok_or_else(|| std::io::Error::other("CSV sink begun twice"))?;
        self.writer = Some(kanegen_runtime::csv::CsvWriter::new(out, &header)?);
        Ok(())
    }

    fn row(&mut self, t: f64, values: &[f64]) -> std::io::Result<()> {
        let Some(writer) = self.writer.as_mut() else {
            return Err(std::io::Error::other("CSV row before the header"));
        };
        self.buf.clear();
        self.buf.push(t);
        self.buf.extend(self.columns.iter().map(|k| values[*k]));
        writer.row(&self.buf)
    }
}

/// The output histories of one run: every output at each output time.
#[derive(Clone, Debug)]
pub struct History {
    /// Model name (`cl`, `hdv`, or the description's path).
    pub model: String,
    /// Mode counts used, by field name.
    pub modes: Vec<(String, usize)>,
    /// Output names: the columns of [`History::values`].
    pub outputs: Vec<String>,
    /// Indices of the transverse outputs (see [`Summary::transverse`]).
    pub transverse: Vec<usize>,
    /// Output times, s.
    pub times: Vec<f64>,
    /// Row-major: `values[i * outputs.len() + k]` is output `k` at `times[i]`.
    pub values: Vec<f64>,
    /// Why the run stopped early, if it did.
    pub stop: Option<Stop>,
    /// Work counters.
    pub work: Work,
    /// The integrator asked for.
    pub method: String,
    /// The methods that ran, each with the time it started at.
    pub methods: Vec<(f64, String)>,
}

impl History {
    /// The outputs at output time `i`.
    #[must_use]
    pub fn row(&self, i: usize) -> &[f64] {
        let n = self.outputs.len();
        &self.values[i * n..(i + 1) * n]
    }

    /// One output's column, by name (`None` if the model has no such output).
    #[must_use]
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.outputs.iter().position(|o| o == name)?;
        Some(self.column_at(k))
    }

    /// One output's column, by index.
    #[must_use]
    pub fn column_at(&self, k: usize) -> Vec<f64> {
        (0..self.times.len()).map(|i| self.row(i)[k]).collect()
    }

    /// The transverse deflection `|(tip_u2, tip_u3)|` (the Euclidean norm of
    /// the transverse outputs) at each output time.
    #[must_use]
    pub fn transverse_magnitude(&self) -> Vec<f64> {
        (0..self.times.len())
            .map(|i| {
                let r = self.row(i);
                self.transverse
                    .iter()
                    .map(|k| r[*k] * r[*k])
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }

    /// The norm of the transverse difference of two runs at output time `i`
    /// (outputs matched by name; one `other` lacks counts as zero).
    #[must_use]
    pub fn transverse_difference(&self, other: &History, i: usize) -> f64 {
        let (a, b) = (self.row(i), other.row(i));
        self.transverse
            .iter()
            .map(|k| {
                let theirs = if other.outputs.get(*k) == Some(&self.outputs[*k]) {
                    b[*k]
                } else {
                    other
                        .outputs
                        .iter()
                        .position(|o| *o == self.outputs[*k])
                        .map_or(0.0, |j| b[j])
                };
                (a[*k] - theirs).powi(2)
            })
            .sum::<f64>()
            .sqrt()
    }

    /// The time of divergence, if the run diverged.
    #[must_use]
    pub fn diverged_at(&self) -> Option<f64> {
        match &self.stop {
            Some(Stop::Diverged { time, .. }) => Some(*time),
            _ => None,
        }
    }

    /// Write the wanted columns as CSV (`t,tip_u1,tip_u2,tip_u3`, or the
    /// subset `wanted`, in the model's order).
    ///
    /// # Errors
    /// The writer failed.
    pub fn write_csv<W: std::io::Write>(&self, out: W, wanted: &[String]) -> std::io::Result<()> {
        let mut sink = CsvSink::new(out, wanted);
        sink.begin(&self.outputs)?;
        for (i, t) in self.times.iter().enumerate() {
            sink.row(*t, self.row(i))?;
        }
        sink.finish().map(|_| ())
    }
}

/// A [`RowSink`] that keeps every row (for [`run`]).
struct Collect<'a> {
    times: &'a mut Vec<f64>,
    values: &'a mut Vec<f64>,
}

impl RowSink for Collect<'_> {
    fn row(&mut self, t: f64, values: &[f64]) -> std::io::Result<()> {
        self.times.push(t);
        self.values.extend_from_slice(values);
        Ok(())
    }
}

/// The runtime's profile for a scene's signal.
///
/// # Errors
/// A table that the runtime's spline refuses.
pub fn profile(sig: &Signal) -> Result<Profile, String> {
    Ok(match sig {
        // An input has no outside to read it from here: held at zero.
        Signal::Zero | Signal::Input => Profile::Zero,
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

/// The runtime's motion for a scene, by the model's signal names.
///
/// # Errors
/// A table that the runtime's spline refuses, or a signal the model lacks.
pub fn motion(scene: &Scene, system: &DerivedSystem) -> Result<Motion, Error> {
    let mut m = Motion::at_rest();
    for (name, sig) in &scene.motion {
        let p = profile(sig)
            .map_err(|e| Error::new(format!("{}: `motion.{name}`: {e}", scene.file)))?;
        if !system.signals.contains(name) {
            return Err(Error::new(format!(
                "{}: `motion.{name}`: model `{}` has no signal `{name}` (its signals: {})",
                scene.file,
                system.model,
                system.signals.join(", ")
            )));
        }
        m = m.with(name.clone(), p);
    }
    // The applied loads' inputs (`[inputs]`, a torque `T`): signals of time
    // supplied like prescribed motion (issue 14).
    for (name, sig) in &scene.inputs {
        let p = profile(sig)
            .map_err(|e| Error::new(format!("{}: `inputs.{name}`: {e}", scene.file)))?;
        if !system.signals.contains(name) {
            return Err(Error::new(format!(
                "{}: `inputs.{name}`: model `{}` has no input `{name}`",
                scene.file, system.model
            )));
        }
        m = m.with(name.clone(), p);
    }
    Ok(m)
}

/// The number of output rows `0, dt, 2 dt, ..., t_end` (the last one at
/// `t_end` exactly).
#[must_use]
pub fn output_count(t_end: f64, dt: f64) -> f64 {
    let n = (t_end / dt + 1e-9).floor();
    if t_end - n * dt > 1e-9 * dt {
        n + 2.0
    } else {
        n + 1.0
    }
}

/// The output time of row `k` (see [`output_count`]).
fn output_time(k: usize, t_end: f64, dt: f64) -> f64 {
    (k as f64 * dt).min(t_end)
}

/// The output times `0, dt, 2 dt, ...`, ending exactly at `t_end`.
#[must_use]
pub fn output_times(t_end: f64, dt: f64) -> Vec<f64> {
    let n = output_count(t_end, dt) as usize;
    (0..n).map(|k| output_time(k, t_end, dt)).collect()
}

/// Whether a run specializes its system to the scene first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Specialize {
    /// The generator's `specialize` phase, with the same drop list that
    /// `kanegen audit MODEL --scene SCENE.toml` prints: terms whose motion
    /// factor the scene makes zero, fields nothing excites, outputs not
    /// wanted. A system whose surviving motion factors are all constant is
    /// time-invariant (and `auto` propagates it exactly), even if some
    /// signal varies (`v1 = 25 t` drives only `dv1`).
    Scene,
    /// Like [`Specialize::Scene`], but keep every output (the studies compare
    /// the transverse outputs whatever the scene writes).
    SceneAllOutputs,
    /// The whole derived system, as derived.
    Off,
}

/// A scene's system, assembled.
pub struct Assembled {
    /// The derived term table.
    pub derived: Arc<DerivedSystem>,
    /// The numeric system.
    pub system: GenericSystem<BoundMotion>,
    /// Whether every motion signal is constant.
    pub time_invariant: bool,
    /// Mode counts by field name (the kept fields, after specialization).
    pub modes: Vec<(String, usize)>,
    /// The generator's specialization of the scene (`None` for
    /// [`Specialize::Off`]): what was left out and why, the signal classes,
    /// the scene spec; what the exporters emit from.
    pub specialized: Option<kanegen::specialize::Specialized>,
}

impl Assembled {
    /// What specialization left out, and why (empty without it).
    #[must_use]
    pub fn dropped(&self) -> &[kanegen::specialize::Dropped] {
        self.specialized.as_ref().map_or(&[], |sp| &sp.dropped)
    }

    /// The offset in `q` of the first mode of a field, if it has modes.
    #[must_use]
    pub fn first_mode(&self, field: &str) -> Option<usize> {
        self.system
            .coordinate_layout()
            .iter()
            .find(|blk| blk.field == field && blk.count > 0)
            .map(|blk| blk.offset)
    }

    /// The transverse outputs: those carried linearly by a field displaced
    /// along a2 or a3 (indices into the system's outputs).
    #[must_use]
    pub fn transverse_outputs(&self) -> Vec<usize> {
        let names = self.system.output_names();
        (0..names.len())
            .filter(|k| {
                linear_field_of(&self.derived, names[*k]).is_ok_and(|f| {
                    self.derived
                        .fields
                        .iter()
                        .any(|g| g.name == f && matches!(g.direction, Some(1 | 2)))
                })
            })
            .collect()
    }
}

/// Derive (once per model) and assemble the scene's system.
///
/// # Errors
/// The model cannot be derived, lacks a constant, has a field no `[modes]`
/// entry can count, or cannot be assembled.
pub fn assemble(scene: &Scene) -> Result<Assembled, Error> {
    assemble_with(scene, Specialize::SceneAllOutputs)
}

/// [`assemble`], specialized as asked.
///
/// # Errors
/// As [`assemble`], or a scene the specialization refuses.
pub fn assemble_with(scene: &Scene, how: Specialize) -> Result<Assembled, Error> {
    let system = scene
        .system()
        .map_err(|e| Error::new(format!("model `{}`: {e}", scene.model)))?;
    let at = |what: &str| format!("{}: {what}", scene.file);

    let mut constants = BTreeMap::new();
    for (name, value) in scene.constants() {
        if system.constants.contains(&name) {
            constants.insert(name, value);
        }
    }
    if let Some((extra, _)) = scene
        .constants
        .iter()
        .find(|(n, _)| !system.constants.contains(n))
    {
        return Err(Error::new(at(&format!(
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
        return Err(Error::new(at(&format!(
            "model `{}` needs the constant `{missing}`: give it in a [constants] table",
            scene.model
        ))));
    }
    let modes = scene.field_modes(&system).map_err(|e| Error::new(at(&e)))?;
    let damping = scene
        .field_damping(&system)
        .map_err(|e| Error::new(at(&e)))?;
    let motion = motion(scene, &system)?;
    let mut time_invariant = motion.is_time_invariant();
    let (system, modes, specialized) = match how {
        Specialize::Off => (system, modes, None),
        Specialize::Scene | Specialize::SceneAllOutputs => {
            let mut spec = scene.spec(&system);
            if how == Specialize::SceneAllOutputs {
                spec.outputs.clear();
            }
            let sp = kanegen::specialize::specialize(&system, &spec, &modes)
                .map_err(|e| Error::new(at(&e.to_string())))?;
            time_invariant |= sp.is_time_invariant();
            let kept: Vec<(String, usize)> = sp
                .system
                .fields
                .iter()
                .map(|f| f.name.clone())
                .zip(sp.modes.iter().copied())
                .collect();
            (Arc::new(sp.system.clone()), kept, Some(sp))
        }
    };
    // A damped field that specialization left out has nothing to damp.
    let damping_ratios = damping
        .into_iter()
        .filter(|(f, _)| system.fields.iter().any(|g| &g.name == f))
        .collect();
    let params = Parameters {
        constants,
        mode_counts: modes.iter().cloned().collect(),
        time_invariant,
        damping_ratios,
        ..Parameters::default()
    };
    let sys = GenericSystem::with_motion(&system, &params, &motion)
        .map_err(|e| Error::new(at(&format!("model `{}`: {e}", scene.model))))?;
    Ok(Assembled {
        derived: system,
        system: sys,
        time_invariant,
        modes,
        specialized,
    })
}

/// The motion-dependent stiffness of the first bending mode along a run,
/// relative to its elastic stiffness: what HDV adds to CL (the stiffness
/// variation effect) and CL's own total.
#[derive(Clone, Debug, Default)]
pub struct StiffnessProbe {
    /// Sample times, s.
    pub times: Vec<f64>,
    /// `(K_hdv(t) - K_cl(t))_11 / K_elastic_11` of the bending field where
    /// it is largest.
    pub added_by_hdv: Vec<f64>,
    /// `K_cl(t)_11 / K_elastic_11` (1 at rest; below 0 the mode is unstable).
    pub cl_total: Vec<f64>,
    /// The output that field carries (`tip_u2` or `tip_u3`), or the field's
    /// name if it carries none.
    pub direction: String,
}

/// Sample [`StiffnessProbe`] for a scene, with `cl` and `hdv` as the two
/// models, at `samples` times, over the fields the two models share.
///
/// # Errors
/// As [`assemble`].
pub fn stiffness_probe(scene: &Scene, samples: usize) -> Result<StiffnessProbe, Error> {
    let with_model = |m: &str| {
        let mut s = scene.clone();
        s.model = m.to_string();
        assemble(&s)
    };
    let cl = with_model("cl")?;
    let hdv = with_model("hdv")?;
    let mut best = StiffnessProbe::default();
    let mut best_size = -1.0;
    for field in &hdv.derived.fields {
        let (Some(kc), Some(kh)) = (cl.first_mode(&field.name), hdv.first_mode(&field.name)) else {
            continue;
        };
        let el_c = cl.system.elastic_stiffness()[(kc, kc)];
        let el_h = hdv.system.elastic_stiffness()[(kh, kh)];
        let direction = hdv
            .derived
            .outputs
            .iter()
            .find(|o| linear_field_of(&hdv.derived, &o.name).is_ok_and(|f| f == field.name))
            .map_or_else(|| field.name.clone(), |o| o.name.clone());
        let mut p = StiffnessProbe {
            direction,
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

/// The initial state of a scene: each `[initial]` output's field gets its
/// first mode scaled so that the output starts at the given value.
///
/// # Errors
/// An output that no field's first mode moves.
pub fn initial_state(scene: &Scene, a: &Assembled, buf: &mut [f64]) -> Result<DVector<f64>, Error> {
    let at = |what: &str| format!("{}: {what}", scene.file);
    let n = a.system.coordinate_count();
    let names = a.system.output_names().to_vec();
    let mut y0 = DVector::zeros(2 * n);
    for (output, value) in &scene.initial.values {
        if *value == 0.0 {
            continue;
        }
        let key = format!("initial.{output}");
        let field = linear_field_of(&a.derived, output)
            .map_err(|e| Error::new(at(&format!("`{key}`: {e}"))))?;
        let Some(offset) = a.first_mode(&field) else {
            return Err(Error::new(at(&format!(
                "`{key}` needs a {field} mode, and the model has none"
            ))));
        };
        let Some(k) = names.iter().position(|o| o == output) else {
            return Err(Error::new(at(&format!(
                "`{key}`: model `{}` has no output `{output}`",
                scene.model
            ))));
        };
        let mut unit = DVector::zeros(2 * n);
        unit[offset] = 1.0;
        a.system.outputs_inplace(&unit, buf);
        let per_unit = buf[k];
        if per_unit.abs() < 1e-12 {
            return Err(Error::new(at(&format!(
                "`{key}`: the first {field} mode does not move `{output}`"
            ))));
        }
        y0[offset] = value / per_unit;
    }
    // Free speeds and their angles (`[initial] w3`, `theta3`): the angle is
    // a coordinate after the elastic ones, the speed its rate.
    for c in a.system.free_coordinates() {
        y0[n + c.index] = scene.initial.get(&c.speed);
        y0[c.index] = scene.initial.get(&c.angle);
    }
    Ok(y0)
}

/// The integrator a scene asks for. `affine`: the assembled system's
/// `FirstOrderSystem::is_affine`
/// (false for a scene of `order` > 1 whose equations keep products of the
/// coordinates): the exponential methods need the linear form, so they are
/// refused here, in the scene's words (issue 13: never a silent fallback).
fn solver_options(
    scene: &Scene,
    time_invariant: bool,
    affine: bool,
) -> Result<(Method, SolverOptions), Error> {
    let at = |what: &str| format!("{}: {what}", scene.file);
    let s = &scene.solve;
    if !affine && matches!(s.method.as_str(), "magnus4" | "exact") {
        let why = if s.method == "exact" {
            "the exact propagator is the matrix exponential of the linear equations"
        } else {
            "an exponential (Magnus) method integrates y' = A(t) y + b(t) and needs that linear form"
        };
        let free = &scene.initial.free;
        if !free.is_empty() {
            let speeds: Vec<&str> = free.iter().step_by(2).map(|(n, _)| n.as_str()).collect();
            return Err(Error::new(at(&format!(
                "`solve.method`: \"{}\" cannot integrate this scene: {why}, and the free speed {} is a state that multiplies the coordinates and itself (`w3^2 q`, `w3 qdot`, `w3^2` in the equations: they are nonlinear); use method = \"auto\", \"radau5\", \"sdirk4\" or an explicit method (\"dop853\", \"dopri5\", \"rk4\")",
                s.method,
                speeds.join(", ")
            ))));
        }
        return Err(Error::new(at(&format!(
            "`solve.method`: \"{}\" cannot integrate this scene: {why}, and `order = {}` keeps products of the coordinates and their rates in the equations (they are nonlinear); use method = \"auto\", \"radau5\", \"sdirk4\" or an explicit method (\"dop853\", \"dopri5\", \"rk4\"), or `order = 1`",
            s.method,
            scene.order()
        ))));
    }
    let method = match s.method.as_str() {
        "rk4" => Method::Rk4 {
            step: s.step.unwrap_or(1e-3),
        },
        "dopri5" => Method::Dopri5,
        "dop853" => Method::Dop853,
        "sdirk4" => Method::Sdirk4,
        "radau5" => Method::Radau5,
        "magnus4" => Method::Magnus4,
        "auto" => Method::Auto,
        "exact" => {
            if !time_invariant {
                return Err(Error::new(at(
                    "`solve.method`: \"exact\" needs constant motion (every signal zero or constant); use method = \"auto\"",
                )));
            }
            Method::Exact
        }
        other => {
            return Err(Error::new(at(&format!(
                "`solve.method`: unknown method \"{other}\""
            ))));
        }
    };
    let mut options = SolverOptions::with_method(method);
    options.rtol = s.rtol;
    options.atol = s.atol;
    options.max_steps = 50_000_000;
    // (Auto takes the propagator only for an affine system.)
    if matches!(method, Method::Exact) || (method == Method::Auto && time_invariant && affine) {
        // The propagator steps from output time to output time.
        options.h0 = Some(s.output_every);
    } else if let Some(h) = s.step {
        options.h0 = Some(h);
    }
    Ok((method, options))
}

/// The scene-file name of a method (`solve.method`).
#[must_use]
pub fn method_name(m: Method) -> &'static str {
    match m {
        Method::Rk4 { .. } => "rk4",
        Method::Dopri5 => "dopri5",
        Method::Dop853 => "dop853",
        Method::Sdirk4 => "sdirk4",
        Method::Radau5 => "radau5",
        Method::Magnus4 => "magnus4",
        Method::Exact => "exact",
        Method::Auto => "auto",
        _ => "other",
    }
}

/// `dop853, then sdirk4 from t = 23.1 s` for a run's method segments.
#[must_use]
pub fn methods_text(segments: &[(f64, String)]) -> String {
    let mut parts = Vec::new();
    for (k, (t, m)) in segments.iter().enumerate() {
        parts.push(if k == 0 {
            m.clone()
        } else {
            format!("then {m} from t = {t:.4} s")
        });
    }
    parts.join(", ")
}

/// A solver message for a scene-file user: the runtime advises in its Rust
/// API (`Method::Sdirk4`); a scene says `method = "sdirk4"`.
fn scene_advice(message: &str) -> String {
    message
        .replace("Method::Sdirk4", "method = \"sdirk4\" in [solve]")
        .replace("Method::Radau5", "method = \"radau5\" in [solve]")
        .replace("Method::Magnus4", "method = \"magnus4\" in [solve]")
        .replace("Method::Auto", "method = \"auto\" in [solve]")
        .replace("Method::Dop853", "method = \"dop853\" in [solve]")
        .replace("Method::Dopri5", "method = \"dopri5\" in [solve]")
        .replace("Method::Exact", "method = \"exact\" in [solve]")
        .replace("Method::Rk4", "method = \"rk4\" in [solve]")
}

/// Run a scene, streaming every output row to `sink` as it is computed;
/// nothing but the current state is held. `progress(t)` is called now and
/// then with the time reached.
///
/// # Errors
/// The model cannot be derived or assembled for these parameters, the
/// solver settings are invalid, the output count is beyond any disk, or
/// the sink failed. Numerical trouble during the run is not an error: it
/// ends the run, and [`Summary::stop`] says why.
pub fn simulate(
    scene: &Scene,
    sink: &mut dyn RowSink,
    progress: &dyn Fn(f64),
) -> Result<Summary, Error> {
    simulate_with(scene, Specialize::Scene, sink, progress)
}

/// [`simulate`], specialized as asked: the rows hold the outputs of the
/// assembled system ([`Summary::outputs`]).
///
/// # Errors
/// As [`simulate`].
pub fn simulate_with(
    scene: &Scene,
    how: Specialize,
    sink: &mut dyn RowSink,
    progress: &dyn Fn(f64),
) -> Result<Summary, Error> {
    let started = Instant::now();
    let at = |what: &str| format!("{}: {what}", scene.file);
    let s = &scene.solve;
    let count = output_count(s.t_end, s.output_every);
    if count > MAX_OUTPUT_ROWS {
        return Err(Error::new(at(&format!(
            "`solve.output_every` = {} with `solve.t_end` = {} asks for {count:.3e} output rows, more than any disk holds (at most {MAX_OUTPUT_ROWS:.0e}); raise output_every or lower t_end",
            s.output_every, s.t_end
        ))));
    }
    let count = count as usize;
    let assembled = assemble_with(scene, how)?;
    let sys = &assembled.system;
    let names = sys.output_names().to_vec();
    let mut buf = vec![0.0; names.len()];
    let y0 = initial_state(scene, &assembled, &mut buf)?;
    let (_, options) = solver_options(scene, assembled.time_invariant, sys.is_affine())?;
    let free_outputs = 2 * sys.free_coordinates().len();

    let limit = scene.beam.length;
    let mut summary = Summary {
        model: scene.model.clone(),
        modes: assembled.modes.clone(),
        outputs: names.iter().map(ToString::to_string).collect(),
        transverse: assembled.transverse_outputs(),
        stop: None,
        work: Work::default(),
        method: s.method.clone(),
        methods: Vec::new(),
        rows: 0,
    };
    let diverged = |t: f64, out: &[f64]| -> Option<Stop> {
        if out.iter().any(|v| !v.is_finite()) {
            return Some(Stop::Diverged {
                time: t,
                reason: "the tip displacement is no longer finite".into(),
            });
        }
        // The model's outputs only: the free speeds and angles before them
        // are no displacements.
        let (k, v) = out
            .iter()
            .enumerate()
            .skip(free_outputs)
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
        (v.abs() > limit).then(|| Stop::Diverged {
            time: t,
            reason: format!(
                "|{}| = {:.3} m exceeds the beam length {limit} m",
                names[k],
                v.abs()
            ),
        })
    };
    let sink_error = |e: std::io::Error| Error::new(format!("writing the rows: {e}"));

    sink.begin(&summary.outputs).map_err(sink_error)?;
    sys.outputs_inplace(&y0, &mut buf);
    sink.row(0.0, &buf).map_err(sink_error)?;
    summary.rows = 1;
    let mut stepper = Stepper::new(sys, 0.0, &y0, s.t_end, options)
        .map_err(|e| Error::new(at(&format!("solver: {}", scene_advice(&e.to_string())))))?;
    let mut next = 1;
    let mut y = y0.clone();
    let mut last_report = Instant::now();
    'outer: while next < count {
        match stepper.step() {
            Ok(StepStatus::Accepted) => {}
            Ok(StepStatus::Rejected) => continue,
            Ok(StepStatus::Finished) => break,
            Err(e) => {
                summary.stop = Some(Stop::SolverFailed {
                    time: stepper.t(),
                    message: scene_advice(&e.to_string()),
                });
                break;
            }
        }
        let t_now = stepper.t();
        while next < count {
            let t_out = output_time(next, s.t_end, s.output_every);
            if t_out > t_now + 1e-12 * s.t_end {
                break;
            }
            if let Err(e) = stepper.interpolate(t_out.min(t_now), &mut y) {
                summary.stop = Some(Stop::SolverFailed {
                    time: t_out,
                    message: scene_advice(&e.to_string()),
                });
                break 'outer;
            }
            sys.outputs_inplace(&y, &mut buf);
            sink.row(t_out, &buf).map_err(sink_error)?;
            summary.rows += 1;
            next += 1;
            if let Some(stop) = diverged(t_out, &buf) {
                summary.stop = Some(stop);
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
    summary.methods = stepper
        .segments()
        .iter()
        .map(|(t, m)| (*t, method_name(*m).to_string()))
        .collect();
    let st = stepper.stats();
    summary.work = Work {
        steps: st.steps,
        rhs_evals: st.rhs_evals,
        factorizations: st.factorizations,
        wall: started.elapsed(),
    };
    progress(if summary.rows == count {
        s.t_end
    } else {
        output_time(summary.rows.saturating_sub(1), s.t_end, s.output_every)
    });
    Ok(summary)
}

/// Run a scene and keep every row (for the studies that compare whole
/// histories). See [`simulate`].
///
/// # Errors
/// As [`simulate`].
pub fn run(scene: &Scene, progress: &dyn Fn(f64)) -> Result<History, Error> {
    run_with(scene, Specialize::SceneAllOutputs, progress)
}

/// [`run`], specialized as asked.
///
/// # Errors
/// As [`simulate`].
pub fn run_with(scene: &Scene, how: Specialize, progress: &dyn Fn(f64)) -> Result<History, Error> {
    let mut times = Vec::new();
    let mut values = Vec::new();
    let summary = simulate_with(
        scene,
        how,
        &mut Collect {
            times: &mut times,
            values: &mut values,
        },
        progress,
    )?;
    Ok(History {
        model: summary.model,
        modes: summary.modes,
        outputs: summary.outputs,
        transverse: summary.transverse,
        times,
        values,
        stop: summary.stop,
        work: summary.work,
        method: summary.method,
        methods: summary.methods,
    })
}

/// Derive a model (`cl`, `hdv` or a description path) for the audit.
///
/// # Errors
/// The generator's message (file, line, caret) as the reason.
pub fn derivation(model: &str) -> Result<kanegen::Derivation, Error> {
    derivation_order(model, 1)
}

/// [`derivation`] to a given order of the equations (1, 2 or 3).
///
/// # Errors
/// The generator's message, also for an unsupported order or a description
/// not accurate enough for it.
pub fn derivation_order(model: &str, order: u8) -> Result<kanegen::Derivation, Error> {
    kanegen::derive_model_order(model, order)
        .map_err(|e| Error::new(format!("model `{model}`: {e}")))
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
        assert_eq!(output_count(1.05, 0.1), 12.0);
    }

    #[test]
    fn scene_advice_speaks_scene_keys() {
        let m = scene_advice("the problem is stiff; use Method::Radau5");
        assert!(m.contains("method = \"radau5\""), "{m}");
        assert!(!m.contains("Method::"), "{m}");
    }
}
