//! Natural frequencies versus spin speed (a Campbell diagram), stability,
//! and the classical linear model's critical speed: the study behind
//! `kanegen frequencies`.
//!
//! For each speed the model is linearized about the steady motion (spin at
//! that constant rate about the chosen axis, plus an optional constant
//! axial base acceleration) and the gyroscopic quadratic eigenproblem
//! `M s^2 + G s + K_eff = 0` is solved
//! ([`kanegen_runtime::frequencies`]).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use kanegen_runtime::frequencies::{
    Analysis, EigenOptions, FreeSteadyModel, SteadyModel, SteadyMotion, characteristic_frequency,
    steady_spin,
};
use kanegen_runtime::generic::Parameters;
use kanegen_runtime::ir::DerivedSystem;

use crate::Error;

/// What to compute: the library form of `kanegen frequencies`' arguments.
#[derive(Debug, Clone)]
pub struct Request {
    /// `cl`, `hdv`, `both` (CL and HDV), or the path of a description file.
    /// The CSV holds this model's rows (both models' for `both`); CL and HDV
    /// are always computed (the diagram shows them side by side).
    pub model: String,
    /// Mode counts per field, in the description's field order.
    pub modes: Vec<usize>,
    /// The spin axis signal: `w1` (the beam's own axis), `w2` or `w3`.
    pub spin: String,
    /// Spin speeds `START:END:STEP` (END included).
    pub speeds: String,
    /// Speeds, accelerations and frequencies in dimensionless units
    /// (`gamma = w sqrt(rho L^4/EI)`, `rho a L^3 / EI`).
    pub dimensionless: bool,
    /// Hub radius over beam length, `R/L`.
    pub hub_ratio: Option<f64>,
    /// A constant axial base acceleration `dv1`, m/s^2.
    pub axial_acceleration: Option<f64>,
    /// Beam length L, m.
    pub length: f64,
    /// Mass per unit length rho, kg/m.
    pub mass_per_length: f64,
    /// Axial stiffness EA, N.
    pub ea: f64,
    /// Bending stiffness EI (both EIzz and EIyy), N m^2.
    pub ei: f64,
    /// Further constants of a description (`--constant NAME=VALUE`), or
    /// overrides of the beam's.
    pub constants: Vec<(String, f64)>,
    /// Modal damping ratios per field (`--damping FIELD=ZETA`), keyed and
    /// meant as a scene's `[damping]` table: `C = 2 zeta sqrt(K) sqrt(M)` in
    /// the field's own elastic modes at rest.
    pub damping: Vec<(String, f64)>,
}

impl Default for Request {
    fn default() -> Self {
        Request {
            model: "both".into(),
            modes: vec![0, 10, 10],
            spin: "w3".into(),
            speeds: "0:12:1".into(),
            dimensionless: false,
            hub_ratio: None,
            axial_acceleration: None,
            length: 10.0,
            mass_per_length: 1.2,
            ea: 2.8e7,
            ei: 1.4e4,
            constants: Vec::new(),
            damping: Vec::new(),
        }
    }
}

/// The CSV header (a contract: columns are only ever added at the end).
///
/// `damping_ratio` is `zeta = -Re(s) / |s|` of the mode's eigenvalue `s`:
/// 0 for an undamped mode (and for a rigid-body mode, `s = 0`), positive for
/// a damped one (whose `frequency` is then the damped `|Im s| = omega
/// sqrt(1 - zeta^2)`), negative for a growing one. Real parts below the
/// eigen-solver's round-off (`1e-9 max|s|`, the tolerance of the stability
/// verdict) count as 0.
pub const HEADER: &str =
    "speed,mode,frequency,dimensionless,growth_rate,field,model,stable,damping_ratio";

/// The damping ratio `-Re(s)/|s|` of `mode` (see [`HEADER`]); `smax` is
/// the largest `|s|` of its analysis, which sets the round-off level.
#[must_use]
pub fn damping_ratio(mode: &kanegen_runtime::frequencies::Mode, smax: f64) -> f64 {
    let s = mode.eigenvalue;
    let norm = s.norm();
    if norm == 0.0 || s.re.abs() <= 1e-9 * smax || !norm.is_finite() {
        0.0
    } else {
        -s.re / norm
    }
}

/// One model's sweep.
pub struct Sweep {
    /// `CL`, `HDV` or the description's name.
    pub label: String,
    /// One analysis per speed.
    pub analyses: Vec<Analysis>,
    /// The critical speed, rad/s, if any below the searched limit.
    pub critical: Option<f64>,
    /// The analysis just above the critical speed.
    pub beyond: Option<Analysis>,
    /// The model's free speeds (`w3` of `hub-beam.kane`), empty for a
    /// prescribed-motion model: then each analysis is about the steady
    /// torque-free spin, its rigid modes first (frequency 0, `field` the
    /// speed's name), and no critical speed is searched.
    pub free_speeds: Vec<String>,
}

/// The analyzer of one model: prescribed motion, or free speeds.
enum Analyzer {
    Prescribed(SteadyModel),
    Free(Box<FreeSteadyModel>),
}

impl Analyzer {
    fn analyze(
        &self,
        motion: &SteadyMotion,
        opts: &EigenOptions,
    ) -> Result<Analysis, kanegen_runtime::frequencies::FrequencyError> {
        match self {
            Analyzer::Prescribed(m) => m.analyze(motion, opts),
            Analyzer::Free(m) => m.analyze(motion, opts),
        }
    }
}

/// Parse `START:END:STEP` (END included, to a relative tolerance of 1e-9 of
/// STEP).
pub fn parse_speeds(text: &str) -> Result<Vec<f64>, Error> {
    let bad = || {
        Error::new(format!(
            "`--speeds {text}`: expected START:END:STEP with finite numbers, STEP > 0 and END >= START (e.g. 0:12:1)"
        ))
    };
    let parts: Vec<f64> = text
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let [start, end, step] = parts[..] else {
        return Err(bad());
    };
    if !(start.is_finite() && end.is_finite() && step.is_finite() && step > 0.0 && end >= start) {
        return Err(bad());
    }
    let count = ((end - start) / step + 1e-9).floor() as usize;
    if count > 100_000 {
        return Err(Error::new(format!(
            "`--speeds {text}`: {count} speeds is too many"
        )));
    }
    Ok((0..=count).map(|k| start + k as f64 * step).collect())
}

fn spin_axis(text: &str) -> Result<usize, Error> {
    match text {
        "w1" | "1" | "a1" => Ok(0),
        "w2" | "2" | "a2" => Ok(1),
        "w3" | "3" | "a3" => Ok(2),
        _ => Err(Error::new(format!(
            "`--spin {text}`: expected w1, w2 or w3"
        ))),
    }
}

/// The description text of `model` (shipped name or path).
fn source_of(model: &str) -> Result<(String, String), Error> {
    if let Some(src) = kanegen::models::shipped(model) {
        return Ok((src.to_string(), format!("<shipped model `{model}`>")));
    }
    std::fs::read_to_string(model)
        .map(|s| (s, model.to_string()))
        .map_err(|e| Error::new(format!("model `{model}`: cannot read: {e}")))
}

/// The description with a hub: `position r = x * a1;` becomes
/// `position r = (R + x) * a1;` and the constant `R` is declared.
///
/// # Errors
/// The description does not contain that line exactly once, has no
/// `constants ...;` line, or already has a constant `R`.
pub fn with_hub(source: &str, file: &str) -> Result<String, Error> {
    const LINE: &str = "position r = x * a1;";
    if source.matches(LINE).count() != 1 {
        return Err(Error::new(format!(
            "{file}: `--hub-ratio` needs the line `{LINE}` exactly once in the description"
        )));
    }
    let mut out = String::with_capacity(source.len() + 16);
    let mut declared = false;
    for line in source.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if !declared && trimmed.starts_with("constants ") {
            let Some(semi) = line.find(';') else {
                return Err(Error::new(format!(
                    "{file}: the `constants` declaration must end on its line for `--hub-ratio`"
                )));
            };
            let names = &line[line.find("constants").unwrap_or(0) + 9..semi];
            if names.split(',').any(|n| n.trim() == "R") {
                return Err(Error::new(format!(
                    "{file}: the description already has a constant `R`; `--hub-ratio` cannot add one"
                )));
            }
            out.push_str(&line[..semi]);
            out.push_str(", R");
            out.push_str(&line[semi..]);
            declared = true;
        } else {
            out.push_str(line);
        }
    }
    if !declared {
        return Err(Error::new(format!(
            "{file}: no `constants ...;` line to add the hub radius `R` to"
        )));
    }
    Ok(out.replace(LINE, "position r = (R + x) * a1;"))
}

fn derive(model: &str, hub: bool) -> Result<DerivedSystem, Error> {
    if !hub {
        return kanegen::derive_model(model)
            .map(|d| d.system)
            .map_err(|e| Error::new(format!("model `{model}`: {e}")));
    }
    let (src, file) = source_of(model)?;
    let src = with_hub(&src, &file)?;
    kanegen::derive_source(&src, &file)
        .map(|d| d.system)
        .map_err(|e| Error::new(format!("model `{model}` with a hub: {e}")))
}

fn build(system: &DerivedSystem, args: &Request, model: &str) -> Result<Analyzer, Error> {
    if args.modes.len() != system.fields.len() {
        let names: Vec<&str> = system.fields.iter().map(|f| f.name.as_str()).collect();
        return Err(Error::new(format!(
            "`--modes`: model `{model}` has {} fields ({}), so give {} counts, got {}",
            names.len(),
            names.join(", "),
            names.len(),
            args.modes.len()
        )));
    }
    let mut all = BTreeMap::new();
    for (k, v) in [
        ("L", args.length),
        ("rho", args.mass_per_length),
        ("EA", args.ea),
        ("EIzz", args.ei),
        ("EIyy", args.ei),
        ("R", args.hub_ratio.unwrap_or(0.0) * args.length),
    ] {
        all.insert(k.to_string(), v);
    }
    for (k, v) in &args.constants {
        all.insert(k.clone(), *v);
    }
    let mut constants = BTreeMap::new();
    for c in &system.constants {
        let v = all.get(c).ok_or_else(|| {
            Error::new(format!(
                "model `{model}` needs the constant `{c}`, which `kanegen frequencies` does not set (it sets L, rho, EA, EIzz, EIyy, R): give it with `--constant {c}=VALUE`"
            ))
        })?;
        constants.insert(c.clone(), *v);
    }
    let mode_counts = system
        .fields
        .iter()
        .zip(&args.modes)
        .map(|(f, n)| (f.name.clone(), *n))
        .collect();
    let mut damping_ratios = BTreeMap::new();
    for (key, zeta) in &args.damping {
        let Some(field) = kanegen::scene_file::field_for_key(system, key) else {
            let names: Vec<&str> = system.fields.iter().map(|f| f.name.as_str()).collect();
            return Err(Error::new(format!(
                "`--damping {key}={zeta}`: model `{model}` has no field `{key}` (its fields: {})",
                names.join(", ")
            )));
        };
        if !(zeta.is_finite() && (0.0..1.0).contains(zeta)) {
            return Err(Error::new(format!(
                "`--damping {key}={zeta}`: a damping ratio must be at least 0 and below 1 (a scene's [damping] takes the same)"
            )));
        }
        let count = system
            .fields
            .iter()
            .zip(&args.modes)
            .find(|(f, _)| f.name == field.name)
            .map_or(0, |(_, n)| *n);
        if count == 0 {
            return Err(Error::new(format!(
                "`--damping {key}={zeta}`: field `{}` has no modes (`--modes`), nothing to damp",
                field.name
            )));
        }
        if damping_ratios.insert(field.name.clone(), *zeta).is_some() {
            return Err(Error::new(format!(
                "`--damping {key}={zeta}`: field `{}` is damped twice",
                field.name
            )));
        }
    }
    let params = Parameters {
        constants,
        mode_counts,
        damping_ratios,
        ..Parameters::default()
    };
    let analyzer = if system.free_speeds.is_empty() {
        SteadyModel::new(system, &params).map(Analyzer::Prescribed)
    } else {
        FreeSteadyModel::new(system, &params).map(|m| Analyzer::Free(Box::new(m)))
    };
    analyzer.map_err(|e| Error::new(format!("model `{model}`: {e}")))
}

/// Validate the numeric arguments.
fn check(args: &Request) -> Result<(), Error> {
    for (name, v) in [
        ("--length", args.length),
        ("--mass-per-length", args.mass_per_length),
        ("--ea", args.ea),
        ("--ei", args.ei),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::new(format!(
                "`{name} {v}`: must be positive and finite"
            )));
        }
    }
    if let Some(r) = args.hub_ratio
        && !(r.is_finite() && r >= 0.0)
    {
        return Err(Error::new(format!(
            "`--hub-ratio {r}`: must be a non-negative number"
        )));
    }
    if let Some(a) = args.axial_acceleration
        && !a.is_finite()
    {
        return Err(Error::new(format!(
            "`--axial-acceleration {a}`: must be finite"
        )));
    }
    if args.modes.iter().all(|&n| n == 0) {
        return Err(Error::new("`--modes`: at least one count must be positive"));
    }
    Ok(())
}

/// Everything computed, before anything is written.
pub struct Computed {
    /// The speeds, in the request's units.
    pub speeds: Vec<f64>,
    /// The characteristic frequency `sqrt(EI / (rho L^4))`, rad/s.
    pub scale: f64,
    /// CL, HDV and (for a description file) the description.
    pub sweeps: Vec<Sweep>,
    /// Indices into `sweeps` of the models whose rows go to the CSV.
    pub csv: Vec<usize>,
    /// The spin axis, 0..3.
    pub axis: usize,
}

/// Compute every sweep, before anything is written.
///
/// # Errors
/// Bad arguments, a model that cannot be derived or assembled, or an
/// eigen-analysis that fails.
pub fn compute(args: &Request) -> Result<Computed, Error> {
    check(args)?;
    let axis = spin_axis(&args.spin)?;
    let speeds = parse_speeds(&args.speeds)?;
    let mut consts = BTreeMap::new();
    consts.insert("L".to_string(), args.length);
    consts.insert("rho".to_string(), args.mass_per_length);
    consts.insert("EI".to_string(), args.ei);
    let scale = characteristic_frequency(&consts, "EI")
        .ok_or_else(|| Error::new("the beam properties give no characteristic frequency"))?;
    let unit = if args.dimensionless { scale } else { 1.0 };
    let accel = args.axial_acceleration.map(|a| {
        if args.dimensionless {
            a * args.ei / (args.mass_per_length * args.length.powi(3))
        } else {
            a
        }
    });
    // The shipped frame's names: spin about `w1`..`w3`, axial speed `v1`.
    let spin = ["w1", "w2", "w3"][axis];
    let motion = |w: f64| -> SteadyMotion {
        let m = steady_spin(spin, w);
        match accel {
            Some(a) => m.with_rate("v1", a),
            None => m,
        }
    };
    let hub = args.hub_ratio.is_some_and(|r| r > 0.0);
    let mut names: Vec<String> = vec!["cl".into(), "hdv".into()];
    let csv: Vec<usize> = match args.model.as_str() {
        "cl" => vec![0],
        "hdv" => vec![1],
        "both" => vec![0, 1],
        other => {
            names.push(other.to_string());
            vec![2]
        }
    };
    let top = speeds.last().copied().unwrap_or(0.0).max(0.0) * unit;
    let mut opts = EigenOptions::default();
    opts.shapes = false;
    let mut sweeps = Vec::new();
    for name in &names {
        let system = derive(name, hub)?;
        let model = build(&system, args, name)?;
        let analyses = speeds
            .iter()
            .map(|&s| model.analyze(&motion(s * unit), &opts))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| Error::new(format!("model `{name}`: {e}")))?;
        let free_speeds: Vec<String> = system
            .free_speeds
            .iter()
            .map(|f| system.signals[usize::from(f.signal)].clone())
            .collect();
        // The critical speed: where K_eff stops being positive definite,
        // searched up to the top speed (at least 4 x the first frequency).
        // Not searched for a model with free speeds.
        let critical = match &model {
            Analyzer::Prescribed(m) => {
                let limit = top.max(4.0 * analyses[0].modes[0].frequency.max(scale));
                m.critical_parameter(motion, limit, 512)
                    .map_err(|e| Error::new(format!("model `{name}`: {e}")))?
            }
            Analyzer::Free(_) => None,
        };
        let beyond = match critical {
            Some(c) => Some(
                model
                    .analyze(&motion(1.01 * c), &opts)
                    .map_err(|e| Error::new(format!("model `{name}`: {e}")))?,
            ),
            None => None,
        };
        let label = match name.as_str() {
            "cl" => "CL".to_string(),
            "hdv" => "HDV".to_string(),
            other => other.to_string(),
        };
        sweeps.push(Sweep {
            label,
            analyses,
            critical,
            beyond,
            free_speeds,
        });
    }
    Ok(Computed {
        speeds,
        scale,
        sweeps,
        csv,
        axis,
    })
}

/// A float for the CSV: the shortest text that reads back to the same
/// value (deterministic), in exponent form only for very small or large
/// magnitudes.
fn num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-4..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn model_name(args: &Request, index: usize) -> String {
    match index {
        0 => "cl".into(),
        1 => "hdv".into(),
        _ => args.model.clone(),
    }
}

/// Write the CSV (header [`HEADER`]).
///
/// # Errors
/// The writer failed.
pub fn write_csv(w: &mut dyn Write, c: &Computed, args: &Request) -> std::io::Result<()> {
    writeln!(w, "{HEADER}")?;
    for &m in &c.csv {
        let sweep = &c.sweeps[m];
        let name = model_name(args, m);
        for (speed, a) in c.speeds.iter().zip(&sweep.analyses) {
            let stable = a.stability.is_bounded();
            let smax = a
                .modes
                .iter()
                .map(|m| m.eigenvalue.norm())
                .fold(0.0, f64::max);
            for (k, mode) in a.modes.iter().enumerate() {
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{}",
                    num(*speed),
                    k + 1,
                    // In the units of `speed`: rad/s, or dimensionless.
                    num(if args.dimensionless {
                        mode.frequency / c.scale
                    } else {
                        mode.frequency
                    }),
                    num(mode.frequency / c.scale),
                    num(mode.growth_rate),
                    mode.dominant_field(),
                    name,
                    stable,
                    num(damping_ratio(mode, smax))
                )?;
            }
        }
    }
    Ok(())
}

/// The summary printed after a run: critical speeds and unstable ranges,
/// and where the diagram went.
#[must_use]
pub fn summary(c: &Computed, args: &Request, stem: Option<&Path>) -> String {
    let axis = ["w1", "w2", "w3"][c.axis];
    let mut s = String::new();
    let unit = |v: f64| {
        if args.dimensionless {
            format!("gamma = {v}")
        } else {
            format!("{v} rad/s")
        }
    };
    for sweep in &c.sweeps {
        let at_rest_unstable = sweep
            .analyses
            .first()
            .is_some_and(|a| !a.stability.is_bounded());
        if !sweep.free_speeds.is_empty() {
            let _ = writeln!(
                s,
                "{}: free speed{} {}: linearized about the steady torque-free spin at each speed (elastic equilibrium under the centrifugal load); the rigid-body mode is written first with frequency 0 (field `{}`); no critical speed searched.",
                sweep.label,
                if sweep.free_speeds.len() == 1 {
                    ""
                } else {
                    "s"
                },
                sweep.free_speeds.join(", "),
                sweep.free_speeds.join("`, `"),
            );
        }
        match (&sweep.critical, &sweep.beyond) {
            _ if !sweep.free_speeds.is_empty() => {}
            (Some(w), Some(b)) => {
                let _ = writeln!(
                    s,
                    "{} critical spin speed ({axis}): {w:.6} rad/s (gamma = {:.6}): the effective stiffness loses definiteness there; just above it the motion is {} ({} negative stiffness eigenvalue{}).",
                    sweep.label,
                    w / c.scale,
                    b.stability.label(),
                    b.negative_stiffness_count,
                    if b.negative_stiffness_count == 1 {
                        ""
                    } else {
                        "s"
                    }
                );
            }
            _ if at_rest_unstable => {
                let _ = writeln!(
                    s,
                    "{}: already {} at the first speed (the effective stiffness is not positive definite there: the axial acceleration buckles the beam?).",
                    sweep.label,
                    sweep.analyses[0].stability.label()
                );
            }
            _ => {
                let top = c.speeds.last().copied().unwrap_or(0.0);
                let _ = writeln!(
                    s,
                    "{}: no critical spin speed ({axis}) up to {} (the effective stiffness stays positive definite).",
                    sweep.label,
                    unit(top)
                );
            }
        }
        let unstable: Vec<f64> = c
            .speeds
            .iter()
            .zip(&sweep.analyses)
            .filter(|(_, a)| !a.stability.is_bounded())
            .map(|(s, _)| *s)
            .collect();
        if let (Some(first), Some(last)) = (unstable.first(), unstable.last()) {
            let _ = writeln!(
                s,
                "{}: unstable at {} of {} speeds (from {} to {}).",
                sweep.label,
                unstable.len(),
                c.speeds.len(),
                unit(*first),
                unit(*last)
            );
        }
    }
    if let Some(stem) = stem {
        let _ = writeln!(
            s,
            "Campbell diagram: {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(model: &str) -> Request {
        Request {
            model: model.into(),
            modes: vec![0, 4, 4],
            speeds: "0:8:2".into(),
            dimensionless: true,
            ..Request::default()
        }
    }

    #[test]
    fn speeds_parse_inclusively() {
        assert_eq!(parse_speeds("0:12:1").unwrap().len(), 13);
        assert_eq!(parse_speeds("0:1:0.1").unwrap().len(), 11);
        assert!(parse_speeds("0:1").is_err());
        assert!(parse_speeds("1:0:1").is_err());
        assert!(parse_speeds("0:1:0").is_err());
    }

    #[test]
    fn hub_transformation() {
        let src = kanegen::models::shipped("hdv").unwrap();
        let hub = with_hub(src, "hdv").unwrap();
        assert!(hub.contains("position r = (R + x) * a1;"));
        assert!(hub.contains("constants L, rho, EA, EIzz, EIyy, R;"));
        assert!(with_hub(&hub, "again").is_err());
    }

    #[test]
    fn csv_is_deterministic_and_cl_has_its_critical_speed() {
        let a = args("both");
        let c1 = compute(&a).unwrap();
        let c2 = compute(&a).unwrap();
        let mut b1 = Vec::new();
        let mut b2 = Vec::new();
        write_csv(&mut b1, &c1, &a).unwrap();
        write_csv(&mut b2, &c2, &a).unwrap();
        assert_eq!(b1, b2);
        let text = String::from_utf8(b1).unwrap();
        assert!(text.starts_with("speed,mode,frequency,"));
        // 5 speeds x 8 modes x 2 models + header.
        assert_eq!(text.lines().count(), 1 + 5 * 8 * 2);
        let cl = c1.sweeps[0].critical.unwrap() / c1.scale;
        assert!((cl - 3.516_015).abs() < 1e-5, "{cl}");
        assert!(c1.sweeps[1].critical.is_none());
        assert!(text.contains(",cl,false"));
    }
}
