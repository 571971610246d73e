//! Parameter sweeps for `kanegen validity-map`: the grid of `--vary` values,
//! dotted-key overrides of a scene file, sharding, the per-point CL-vs-HDV
//! measurement and its cheap predictors, and the append-only CSV that makes
//! a sweep resumable.
//!
//! # Overrides
//!
//! A `--vary KEY=START:STOP:COUNT` names a number in the scene file by its
//! dotted path (`motion.w3.final`, `beam.ei_zz`, `solve.t_end`). The scene
//! file is read as a TOML value tree, the key is set there (missing tables
//! are created), and the tree is validated exactly as a scene file is
//! ([`Scene::parse`]), so a value the scene format refuses is refused with
//! the same message.
//!
//! # Grid, points and shards
//!
//! The grid holds `COUNT1 x COUNT2` points (one axis for one `--vary`). A
//! point has grid indices `i` (first key) and `j` (second key), 0-based, and
//! the point number `p = i * COUNT2 + j` (`p = i` in 1-D). `--shard K/N`
//! (`1 <= K <= N`) computes the points with `p mod N == K - 1`: the N shards
//! are disjoint and together cover the grid, whatever the machine.
//!
//! # CSV
//!
//! One row per point, appended (and flushed) as each point finishes, in
//! completion order; the header is written once. Columns ([`header`]):
//! `i[,j]`, the varied keys, the metric (named after it), `cl_diverged`
//! (0/1), `cl_divergence_time` (s, `NaN` if CL did not diverge),
//! `hdv_diverged`, `hdv_peak` and `cl_peak` (peak transverse tip deflection,
//! m; CL's up to its divergence), the predictors (`pred_*`, see
//! [`Predictors`]), `status`, `run_time_s` (wall time of the point) and
//! `grid` (the grid's shape, `10x12`, so that merged shards can tell which
//! points are missing). Numbers are written in Rust's shortest round-trip
//! form; `NaN` and `inf` where undefined or unbounded.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use kanegen_runtime::frequencies::SteadyModel;

use crate::Error;
use crate::judge;
use crate::linearization;
use crate::run::{self as engine, History, Stop};
use kanegen::scene_file::Scene;

/// What is measured at each point (CL against HDV, the reference).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// `max_t |CL - HDV| / max_t |HDV|` of the transverse tip displacement
    /// (dimensionless; CL's history up to its divergence).
    PeakRelativeDifference,
    /// `max_t |CL - HDV|` of the transverse tip displacement, m.
    MaxAbsDifference,
    /// `|f_CL - f_HDV| / f_HDV` of the mean oscillation frequencies (from
    /// zero crossings; `NaN` with fewer than three crossings).
    FrequencyError,
    /// Linear HDV's own linearization error, estimated by running HDV at
    /// order 3 beside it: `max_t |HDV_1 - HDV_3| / max_t |HDV_3|` of the
    /// transverse tip displacement (dimensionless; see
    /// [`crate::linearization`]). It judges linear HDV, not CL: where it
    /// exceeds the tolerance, linear HDV itself is not good enough.
    HdvLinearizationError,
}

impl Metric {
    /// The metric's name, as on the command line and in the CSV header.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Metric::PeakRelativeDifference => "peak-relative-difference",
            Metric::MaxAbsDifference => "max-abs-difference",
            Metric::FrequencyError => "frequency-error",
            Metric::HdvLinearizationError => "hdv-linearization-error",
        }
    }

    /// The model the metric judges, and the reference it is measured
    /// against.
    #[must_use]
    pub fn judged(self) -> (&'static str, &'static str) {
        match self {
            Metric::HdvLinearizationError => ("linear HDV", "HDV at order 3"),
            _ => ("CL", "HDV"),
        }
    }

    /// The metric named `name` (as in a CSV header).
    #[must_use]
    pub fn from_name(name: &str) -> Option<Metric> {
        Metric::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Every metric, in the order the help lists them.
    pub const ALL: [Metric; 4] = [
        Metric::PeakRelativeDifference,
        Metric::MaxAbsDifference,
        Metric::FrequencyError,
        Metric::HdvLinearizationError,
    ];

    /// Unit for labels.
    #[must_use]
    pub fn unit(self) -> &'static str {
        match self {
            Metric::MaxAbsDifference => "m",
            _ => "relative",
        }
    }
}

impl std::str::FromStr for Metric {
    type Err = String;

    fn from_str(s: &str) -> Result<Metric, String> {
        Metric::from_name(s).ok_or_else(|| {
            let names: Vec<&str> = Metric::ALL.iter().map(|m| m.name()).collect();
            format!("unknown metric `{s}`, expected one of {}", names.join(", "))
        })
    }
}

/// Parse a tolerance: a number (`0.05`) or a percentage (`5%`).
///
/// # Errors
/// Not a positive finite number.
pub fn parse_tolerance(s: &str) -> Result<f64, Error> {
    let t = s.trim();
    let (num, scale) = match t.strip_suffix('%') {
        Some(n) => (n.trim(), 0.01),
        None => (t, 1.0),
    };
    match num.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => Err(Error::new(format!(
            "--tolerance {s}: expected a positive number (0.05) or percentage (5%)"
        ))),
    }
}

// ---------------------------------------------------------------------------
// --vary

/// One swept parameter: `KEY=START:STOP:COUNT`.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    /// The dotted scene key.
    pub key: String,
    /// First value.
    pub start: f64,
    /// Last value (inclusive).
    pub stop: f64,
    /// Number of values, at least 1.
    pub count: usize,
}

impl Vary {
    /// Parse `KEY=START:STOP:COUNT` (the key is checked against the scene's
    /// model by [`check_key`], once the scene is read).
    ///
    /// # Errors
    /// A malformed argument, COUNT 0, a non-finite START or STOP, an unknown
    /// key: one line naming the argument.
    pub fn parse(arg: &str) -> Result<Vary, Error> {
        let bad = |why: &str| Error::new(format!("--vary {arg}: {why}"));
        let Some((key, range)) = arg.split_once('=') else {
            return Err(bad("expected KEY=START:STOP:COUNT"));
        };
        let key = key.trim();
        let parts: Vec<&str> = range.split(':').map(str::trim).collect();
        if key.is_empty() || parts.len() != 3 {
            return Err(bad("expected KEY=START:STOP:COUNT"));
        }
        let num = |what: &str, s: &str| -> Result<f64, Error> {
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(v) => Err(bad(&format!("{what} must be a finite number, got {v}"))),
                Err(_) => Err(bad(&format!("{what} must be a number, got `{s}`"))),
            }
        };
        let start = num("START", parts[0])?;
        let stop = num("STOP", parts[1])?;
        let count: usize = parts[2]
            .parse()
            .map_err(|_| bad(&format!("COUNT must be a whole number, got `{}`", parts[2])))?;
        if count == 0 {
            return Err(bad("COUNT must be at least 1, got 0"));
        }
        if count == 1 && start != stop {
            return Err(bad("COUNT 1 needs START = STOP"));
        }
        let v = Vary {
            key: key.to_string(),
            start,
            stop,
            count,
        };
        if is_integer_key(key)
            && let Some(x) = v.values().into_iter().find(|x| x.fract() != 0.0)
        {
            return Err(bad(&format!(
                "`{key}` takes whole numbers, but the grid has {x}"
            )));
        }
        Ok(v)
    }

    /// The `count` evenly spaced values from `start` to `stop` inclusive.
    #[must_use]
    pub fn values(&self) -> Vec<f64> {
        if self.count == 1 {
            return vec![self.start];
        }
        let n = (self.count - 1) as f64;
        (0..self.count)
            .map(|k| {
                if k + 1 == self.count {
                    self.stop
                } else {
                    self.start + (self.stop - self.start) * k as f64 / n
                }
            })
            .collect()
    }
}

/// The numeric keys of the scene format for a model: the beam, its
/// `[modes]` keys, its outputs' `[initial]` values, the solver settings and
/// its signals' profile parameters (`constants.NAME` is open).
#[must_use]
pub fn numeric_keys(system: &kanegen_runtime::ir::DerivedSystem) -> Vec<String> {
    let mut keys: Vec<String> = [
        "beam.length",
        "beam.mass_per_length",
        "beam.ea",
        "beam.ei_zz",
        "beam.ei_yy",
    ]
    .iter()
    .map(|s| (*s).to_string())
    .collect();
    for f in &system.fields {
        keys.push(format!(
            "modes.{}",
            kanegen::scene_file::key_for_field(system, f)
        ));
    }
    for o in &system.outputs {
        keys.push(format!("initial.{}", o.name));
    }
    for k in [
        "solve.t_end",
        "solve.rtol",
        "solve.atol",
        "solve.step",
        "solve.output_every",
    ] {
        keys.push(k.to_string());
    }
    for sig in &system.signals {
        for p in [
            "final",
            "ramp_time",
            "value",
            "rate",
            "amplitude",
            "frequency",
        ] {
            keys.push(format!("motion.{sig}.{p}"));
        }
    }
    keys
}

fn is_integer_key(key: &str) -> bool {
    key.starts_with("modes.")
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur.push(sub.min(prev[j + 1] + 1).min(cur[j] + 1));
        }
        prev = cur;
    }
    prev[b.len()]
}

/// Check that `key` names a number of the scene format.
///
/// # Errors
/// `--vary: unknown scene key `KEY` (did you mean `A`, `B`?)`, with the
/// closest known keys (or, with none close, the keys of its table).
pub fn check_key(key: &str, known: &[String]) -> Result<(), Error> {
    if known.iter().any(|k| k == key) {
        return Ok(());
    }
    if let Some(name) = key.strip_prefix("constants.")
        && !name.is_empty()
        && !name.contains('.')
    {
        return Ok(());
    }
    let mut scored: Vec<(usize, &String)> = known
        .iter()
        .map(|k| (levenshtein(key, k), k))
        .filter(|(d, _)| *d <= 3.max(key.len() / 5))
        .collect();
    scored.sort();
    let best = scored.first().map_or(0, |(d, _)| *d);
    let mut close: Vec<&String> = scored
        .iter()
        .filter(|(d, _)| *d == best)
        .take(3)
        .map(|(_, k)| *k)
        .collect();
    if close.is_empty() {
        // Same table, e.g. `motion.w3.` or `beam.`.
        let table = key.rsplit_once('.').map_or(key, |(t, _)| t);
        close = known
            .iter()
            .filter(|k| k.starts_with(&format!("{table}.")))
            .collect();
    }
    let hint = if close.is_empty() {
        "; a scene key is a dotted path such as `motion.w3.final` or `beam.ei_zz`".to_string()
    } else {
        format!(
            " (did you mean {}?)",
            close
                .iter()
                .map(|k| format!("`{k}`"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    Err(Error::new(format!(
        "--vary: unknown scene key `{key}`{hint}"
    )))
}

// ---------------------------------------------------------------------------
// Scene template

/// A scene file as a TOML value tree, to be instantiated with overrides.
#[derive(Clone, Debug)]
pub struct Template {
    /// The scene as it stands (validated).
    pub scene: Scene,
    table: toml::Table,
    file: String,
    dir: PathBuf,
}

impl Template {
    /// Read a scene file; it must be a valid scene as it stands.
    ///
    /// # Errors
    /// The scene's own error, or a TOML error.
    pub fn load(path: &Path) -> Result<Template, Error> {
        let scene = Scene::load(path)?;
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::new(format!("{}: cannot read: {e}", path.display())))?;
        let table: toml::Table = text
            .parse()
            .map_err(|e| Error::new(format!("{}: {e}", path.display())))?;
        Ok(Template {
            scene,
            table,
            file: path.display().to_string(),
            dir: path.parent().unwrap_or(Path::new(".")).to_path_buf(),
        })
    }

    /// The scene with each `(key, value)` set, validated as a scene file.
    ///
    /// # Errors
    /// A key whose path crosses a non-table value, or a value the scene
    /// format refuses (its message, without the line of the rewritten text).
    pub fn scene_with(&self, overrides: &[(&str, f64)]) -> Result<Scene, Error> {
        let mut table = self.table.clone();
        let mut label = Vec::new();
        for (key, value) in overrides {
            set_key(&mut table, key, *value)
                .map_err(|why| Error::new(format!("--vary {key}: {}: {why}", self.file)))?;
            label.push(format!("{key}={value}"));
        }
        let text = toml::to_string(&table)
            .map_err(|e| Error::new(format!("{}: cannot rewrite: {e}", self.file)))?;
        let shown = format!("{} [{}]", self.file, label.join(", "));
        Scene::parse(&text, &shown, &self.dir).map_err(|mut e| {
            e.position = None;
            Error::new(format!("--vary: {e}"))
        })
    }
}

fn set_key(table: &mut toml::Table, key: &str, value: f64) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().expect("split gives one part");
    let mut t = table;
    let mut walked = String::new();
    for p in path {
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(p);
        let entry = t
            .entry((*p).to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(inner) => inner,
            _ => return Err(format!("`{walked}` is not a table")),
        };
    }
    let v = if is_integer_key(key) {
        toml::Value::Integer(value as i64)
    } else {
        toml::Value::Float(value)
    };
    t.insert((*last).to_string(), v);
    Ok(())
}

// ---------------------------------------------------------------------------
// Grid and shards

/// The sweep's grid: one or two axes.
#[derive(Clone, Debug)]
pub struct Grid {
    /// The axes, first key first.
    pub axes: Vec<Vary>,
    values: Vec<Vec<f64>>,
}

impl Grid {
    /// A grid over one or two axes.
    ///
    /// # Errors
    /// No axis, more than two, or the same key twice.
    pub fn new(axes: Vec<Vary>) -> Result<Grid, Error> {
        if axes.is_empty() || axes.len() > 2 {
            return Err(Error::new(format!(
                "--vary: give one or two keys, got {}",
                axes.len()
            )));
        }
        if axes.len() == 2 && axes[0].key == axes[1].key {
            return Err(Error::new(format!(
                "--vary: `{}` is given twice",
                axes[0].key
            )));
        }
        let values = axes.iter().map(Vary::values).collect();
        Ok(Grid { axes, values })
    }

    /// Whether the grid has no points (never, once built).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.axes.iter().map(|a| a.count).product()
    }

    /// Grid shape, as in the CSV's `grid` column (`10x12`).
    #[must_use]
    pub fn shape(&self) -> Vec<usize> {
        self.axes.iter().map(|a| a.count).collect()
    }

    /// Grid indices of point `p`.
    #[must_use]
    pub fn index(&self, p: usize) -> Vec<usize> {
        match self.axes.len() {
            1 => vec![p],
            _ => vec![p / self.axes[1].count, p % self.axes[1].count],
        }
    }

    /// Point number of grid indices.
    #[must_use]
    pub fn point(&self, index: &[usize]) -> usize {
        match index {
            [i] => *i,
            [i, j] => i * self.axes[1].count + j,
            _ => 0,
        }
    }

    /// The parameter values at grid indices.
    #[must_use]
    pub fn values_at(&self, index: &[usize]) -> Vec<f64> {
        index.iter().zip(&self.values).map(|(k, v)| v[*k]).collect()
    }
}

/// `--shard K/N`: the points with `p mod N == K - 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 1-based shard number.
    pub k: usize,
    /// Number of shards.
    pub n: usize,
}

impl Shard {
    /// Parse `K/N`.
    ///
    /// # Errors
    /// Malformed, N = 0, or K outside 1..=N.
    pub fn parse(s: &str) -> Result<Shard, Error> {
        let parsed = s
            .split_once('/')
            .and_then(|(k, n)| Some((k.trim().parse().ok()?, n.trim().parse().ok()?)));
        let Some((k, n)) = parsed else {
            return Err(Error::new(format!(
                "--shard {s}: expected K/N with whole numbers, e.g. 3/8"
            )));
        };
        if n == 0 || k == 0 || k > n {
            return Err(Error::new(format!(
                "--shard {s}: K must be between 1 and N = {n}"
            )));
        }
        Ok(Shard { k, n })
    }

    /// Whether point `p` belongs to this shard.
    #[must_use]
    pub fn owns(&self, p: usize) -> bool {
        p % self.n == self.k - 1
    }
}

// ---------------------------------------------------------------------------
// Records

/// Cheap predictors of CL's failure at one point, from the assembled
/// systems only (no time integration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Predictors {
    /// `max_t |K_HDV - K_CL|_11 / K_elastic_11` on the first bending mode:
    /// the geometric (motion-induced) stiffness CL lacks, relative to the
    /// elastic one. To first order CL's relative error in a quasi-static
    /// response.
    pub geometric_ratio: f64,
    /// `min_t K_CL,11(t) / K_elastic_11`: below 0, CL's stiffness of the
    /// first bending mode is negative (CL diverges).
    pub cl_stiffness_min: f64,
    /// CL's critical spin speed about the spin axis (rad/s): its stiffness
    /// `K - w^2 M` loses definiteness; `inf` if none up to 4 times the peak
    /// spin, `NaN` without spin.
    pub critical_speed: f64,
    /// Largest `|w|` about the spin axis (the `w` signal with the largest
    /// peak) over the run, rad/s.
    pub peak_spin: f64,
    /// HDV's buckling acceleration along a1 (m/s^2): the axial inertia load
    /// compresses the beam until its effective stiffness loses definiteness;
    /// `inf` if none up to 4 times the peak, `NaN` without a compressive
    /// `dv1`.
    pub buckling_accel: f64,
    /// Largest `dv1` over the run (m/s^2; positive compresses the beam).
    pub peak_accel: f64,
}

impl Default for Predictors {
    fn default() -> Predictors {
        Predictors {
            geometric_ratio: f64::NAN,
            cl_stiffness_min: f64::NAN,
            critical_speed: f64::NAN,
            peak_spin: 0.0,
            buckling_accel: f64::NAN,
            peak_accel: 0.0,
        }
    }
}

/// One measured point: a CSV row.
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    /// Grid indices `i[, j]`.
    pub index: Vec<usize>,
    /// The varied values.
    pub values: Vec<f64>,
    /// The metric.
    pub metric: f64,
    /// Whether CL diverged.
    pub cl_diverged: bool,
    /// When CL diverged, s (`NaN` if not).
    pub cl_divergence_time: f64,
    /// Whether HDV (the reference) diverged.
    pub hdv_diverged: bool,
    /// HDV's peak transverse tip deflection, m.
    pub hdv_peak: f64,
    /// CL's peak transverse tip deflection (up to divergence), m.
    pub cl_peak: f64,
    /// The predictors.
    pub pred: Predictors,
    /// `ok`, or `+`-joined `cl-diverged`, `hdv-diverged`,
    /// `cl-solver-failed`, `hdv-solver-failed`.
    pub status: String,
    /// Wall time of the point (both runs and the predictors), s.
    pub run_time: f64,
    /// The grid's shape.
    pub grid: Vec<usize>,
}

const FIXED_COLUMNS: [&str; 15] = [
    "cl_diverged",
    "cl_divergence_time",
    "hdv_diverged",
    "hdv_peak",
    "cl_peak",
    "pred_geometric_ratio",
    "pred_cl_stiffness_min",
    "pred_critical_speed",
    "pred_peak_spin",
    "pred_buckling_accel",
    "pred_peak_accel",
    "status",
    "run_time_s",
    "grid",
    "",
];

/// The CSV header for `keys` and `metric`.
#[must_use]
pub fn header(keys: &[String], metric: Metric) -> Vec<String> {
    let mut h: Vec<String> = ["i", "j"][..keys.len()]
        .iter()
        .map(|s| (*s).to_string())
        .collect();
    h.extend(keys.iter().cloned());
    h.push(metric.name().to_string());
    h.extend(
        FIXED_COLUMNS
            .iter()
            .filter(|c| !c.is_empty())
            .map(|s| (*s).to_string()),
    );
    h
}

/// The keys and metric of a header line (the inverse of [`header`]).
///
/// # Errors
/// Not a validity-map header.
pub fn parse_header(line: &str) -> Result<(Vec<String>, Metric), String> {
    let cols: Vec<&str> = line.trim_end().split(',').collect();
    let dims = if cols.first() == Some(&"i") && cols.get(1) == Some(&"j") {
        2
    } else if cols.first() == Some(&"i") {
        1
    } else {
        return Err("not a validity-map CSV (its header does not start with `i`)".into());
    };
    let keys: Vec<String> = cols
        .get(dims..2 * dims)
        .ok_or("header too short")?
        .iter()
        .map(|s| (*s).to_string())
        .collect();
    let metric = cols
        .get(2 * dims)
        .and_then(|m| Metric::from_name(m))
        .ok_or("no metric column after the keys")?;
    if header(&keys, metric).join(",") != line.trim_end() {
        return Err(format!(
            "unexpected columns (expected `{}`)",
            header(&keys, metric).join(",")
        ));
    }
    Ok((keys, metric))
}

fn b(x: bool) -> &'static str {
    if x { "1" } else { "0" }
}

impl Record {
    /// The CSV line (with its newline).
    #[must_use]
    pub fn to_line(&self) -> String {
        let mut cells: Vec<String> = self.index.iter().map(ToString::to_string).collect();
        cells.extend(self.values.iter().map(ToString::to_string));
        let p = &self.pred;
        cells.push(self.metric.to_string());
        cells.push(b(self.cl_diverged).into());
        cells.push(self.cl_divergence_time.to_string());
        cells.push(b(self.hdv_diverged).into());
        for v in [
            self.hdv_peak,
            self.cl_peak,
            p.geometric_ratio,
            p.cl_stiffness_min,
            p.critical_speed,
            p.peak_spin,
            p.buckling_accel,
            p.peak_accel,
        ] {
            cells.push(v.to_string());
        }
        cells.push(self.status.clone());
        cells.push(format!("{:.3}", self.run_time));
        cells.push(
            self.grid
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("x"),
        );
        let mut line = cells.join(",");
        line.push('\n');
        line
    }

    /// Parse a data line of a CSV with `dims` grid dimensions.
    ///
    /// # Errors
    /// A wrong number of cells or an unparsable one.
    pub fn parse(line: &str, dims: usize) -> Result<Record, String> {
        let cells: Vec<&str> = line.trim_end().split(',').collect();
        let want = 2 * dims + 1 + FIXED_COLUMNS.len() - 1;
        if cells.len() != want {
            return Err(format!("{} cells, expected {want}", cells.len()));
        }
        let f = |k: usize| -> Result<f64, String> {
            cells[k]
                .parse::<f64>()
                .map_err(|_| format!("cell {} `{}` is not a number", k + 1, cells[k]))
        };
        let u = |k: usize| -> Result<usize, String> {
            cells[k]
                .parse::<usize>()
                .map_err(|_| format!("cell {} `{}` is not a grid index", k + 1, cells[k]))
        };
        let flag = |k: usize| -> Result<bool, String> {
            match cells[k] {
                "0" => Ok(false),
                "1" => Ok(true),
                c => Err(format!("cell {} `{c}` is not 0 or 1", k + 1)),
            }
        };
        let index = (0..dims).map(u).collect::<Result<Vec<_>, _>>()?;
        let values = (dims..2 * dims).map(f).collect::<Result<Vec<_>, _>>()?;
        let o = 2 * dims;
        let grid = cells[o + 14]
            .split('x')
            .map(|s| s.parse::<usize>().map_err(|_| format!("bad grid `{s}`")))
            .collect::<Result<Vec<_>, _>>()?;
        if grid.len() != dims || index.iter().zip(&grid).any(|(i, n)| i >= n) {
            return Err(format!("grid `{}` does not fit the indices", cells[o + 14]));
        }
        Ok(Record {
            index,
            values,
            metric: f(o)?,
            cl_diverged: flag(o + 1)?,
            cl_divergence_time: f(o + 2)?,
            hdv_diverged: flag(o + 3)?,
            hdv_peak: f(o + 4)?,
            cl_peak: f(o + 5)?,
            pred: Predictors {
                geometric_ratio: f(o + 6)?,
                cl_stiffness_min: f(o + 7)?,
                critical_speed: f(o + 8)?,
                peak_spin: f(o + 9)?,
                buckling_accel: f(o + 10)?,
                peak_accel: f(o + 11)?,
            },
            status: cells[o + 12].to_string(),
            run_time: f(o + 13)?,
            grid,
        })
    }

    /// Whether the measurement judges CL (HDV bounded, both solvers ran).
    #[must_use]
    pub fn judgeable(&self) -> bool {
        !self.hdv_diverged && !self.status.contains("solver-failed")
    }

    /// The judged model ([`Metric::judged`]) fails here: the metric exceeds
    /// `tol`, or, for CL, it diverged. `None` where the reference failed or
    /// the metric is undefined.
    #[must_use]
    pub fn measured_fails(&self, metric: Metric, tol: f64) -> Option<bool> {
        if !self.judgeable() {
            return None;
        }
        if self.cl_diverged && metric != Metric::HdvLinearizationError {
            return Some(true);
        }
        (!self.metric.is_nan()).then_some(self.metric > tol)
    }

    /// The predictors say CL diverges: the peak spin reaches CL's critical
    /// speed (or, without spin, CL's first-mode stiffness turns negative).
    #[must_use]
    pub fn predicted_divergence(&self) -> Option<bool> {
        let p = &self.pred;
        if p.peak_spin > 0.0 && !p.critical_speed.is_nan() {
            return Some(p.peak_spin >= p.critical_speed);
        }
        (!p.cl_stiffness_min.is_nan()).then_some(p.cl_stiffness_min < 0.0)
    }

    /// The predictors say HDV buckles (the peak axial acceleration reaches
    /// the buckling acceleration); `None` without a compressive `dv1`.
    #[must_use]
    pub fn predicted_buckling(&self) -> Option<bool> {
        let p = &self.pred;
        (!p.buckling_accel.is_nan()).then_some(p.peak_accel >= p.buckling_accel)
    }

    /// The predicted metric from the geometric stiffness ratio `g`: `g` for
    /// the peak relative difference, `sqrt(1 + g) - 1` for the frequency
    /// error; `None` for the absolute difference (no cheap estimate).
    #[must_use]
    pub fn predicted_error(&self, metric: Metric) -> Option<f64> {
        let g = self.pred.geometric_ratio;
        if g.is_nan() {
            return None;
        }
        match metric {
            Metric::PeakRelativeDifference => Some(g),
            Metric::FrequencyError => Some(((1.0 + g).max(0.0)).sqrt() - 1.0),
            Metric::MaxAbsDifference | Metric::HdvLinearizationError => None,
        }
    }

    /// The predictors say CL fails at tolerance `tol`: predicted divergence,
    /// predicted error above `tol`, or predicted HDV buckling. `None` for a
    /// metric that does not judge CL.
    #[must_use]
    pub fn predicted_fails(&self, metric: Metric, tol: f64) -> Option<bool> {
        if metric.judged().0 != "CL" {
            return None;
        }
        let parts = [
            self.predicted_divergence(),
            self.predicted_error(metric).map(|e| e.abs() > tol),
            self.predicted_buckling(),
        ];
        if parts.iter().all(Option::is_none) {
            return None;
        }
        Some(parts.contains(&Some(true)))
    }
}

// ---------------------------------------------------------------------------
// Measuring one point

/// The peak spin (and the signal that reaches it) and the peak axial
/// acceleration of a scene's motion. The frame declares its angular
/// velocity first and its base velocity second, so the model's signals
/// 0..3 are the spin rates about a1..a3 and signal 3 is the axial speed.
fn peaks(scene: &Scene) -> Result<(String, f64, f64), Error> {
    let system = scene.system()?;
    let motion = engine::motion(scene, &system)?;
    let profile = |k: usize| system.signals.get(k).and_then(|n| motion.get(n));
    let samples = 2000;
    let mut spin = [0.0f64; 3];
    let mut accel = f64::NEG_INFINITY;
    for k in 0..=samples {
        let t = scene.solve.t_end * k as f64 / samples as f64;
        for (a, s) in spin.iter_mut().enumerate() {
            *s = s.max(profile(a).map_or(0.0, |p| p.value(t).abs()));
        }
        accel = accel.max(profile(3).map_or(0.0, |p| p.rate(t)));
    }
    let (axis, peak) = spin
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .expect("three axes");
    let name = system.signals.get(axis).cloned().unwrap_or_default();
    Ok((name, peak, accel))
}

fn predictors(scene: &Scene) -> Result<Predictors, Error> {
    let mut p = Predictors::default();
    let probe = engine::stiffness_probe(scene, 400)?;
    if !probe.times.is_empty() {
        p.geometric_ratio = probe.added_by_hdv.iter().fold(0.0, |m, v| m.max(v.abs()));
        p.cl_stiffness_min = probe.cl_total.iter().copied().fold(f64::INFINITY, f64::min);
    }
    let (axis, peak_spin, peak_accel) = peaks(scene)?;
    let axial_speed = scene.system()?.signals.get(3).cloned().unwrap_or_default();
    p.peak_spin = peak_spin;
    p.peak_accel = peak_accel;
    let steady = |model: &str| -> Result<SteadyModel, Error> {
        let mut s = scene.clone();
        s.model = model.to_string();
        let a = engine::assemble(&s)?;
        let constants: BTreeMap<String, f64> = s.constants().into_iter().collect();
        SteadyModel::from_system(&a.system, constants)
            .map_err(|e| Error::new(format!("{}: eigen-analysis: {e}", scene.file)))
    };
    if peak_spin > 0.0 {
        p.critical_speed = steady("cl")?
            .critical_spin_speed(&axis, 4.0 * peak_spin)
            .map_err(|e| Error::new(format!("{}: critical speed: {e}", scene.file)))?
            .unwrap_or(f64::INFINITY);
    }
    if peak_accel > 0.0 {
        p.buckling_accel = steady("hdv")?
            .buckling_acceleration(&axial_speed, 4.0 * peak_accel)
            .map_err(|e| Error::new(format!("{}: buckling: {e}", scene.file)))?
            .unwrap_or(f64::INFINITY);
    }
    Ok(p)
}

fn stop_status(model: &str, h: &History, out: &mut Vec<String>) {
    match h.stop {
        Some(Stop::Diverged { .. }) => out.push(format!("{model}-diverged")),
        Some(Stop::SolverFailed { .. }) => out.push(format!("{model}-solver-failed")),
        None => {}
    }
}

/// Run CL and HDV on `scene` (its `model` is ignored) and measure; for
/// [`Metric::HdvLinearizationError`] also HDV at order 3.
///
/// # Errors
/// A model that cannot be assembled for these parameters (not numerical
/// trouble, which is recorded in the status).
pub fn measure(
    scene: &Scene,
    metric: Metric,
    index: Vec<usize>,
    values: Vec<f64>,
    grid: Vec<usize>,
) -> Result<Record, Error> {
    let started = Instant::now();
    let with = |m: &str| {
        let mut s = scene.clone();
        s.model = m.to_string();
        s
    };
    let cl = engine::run(&with("cl"), &|_| {})?;
    let hdv = engine::run(&with("hdv"), &|_| {})?;
    let pred = predictors(scene)?;
    let cmp = judge::compare(&cl, &hdv);
    let value = match metric {
        Metric::PeakRelativeDifference => cmp.relative,
        Metric::MaxAbsDifference => cmp.max_diff.0,
        Metric::FrequencyError => match (judge::mean_frequency(&cl), judge::mean_frequency(&hdv)) {
            (Some(c), Some(h)) => ((c - h) / h).abs(),
            _ => f64::NAN,
        },
        Metric::HdvLinearizationError => f64::NAN,
    };
    let mut status = Vec::new();
    stop_status("cl", &cl, &mut status);
    stop_status("hdv", &hdv, &mut status);
    let value = if metric == Metric::HdvLinearizationError {
        let (estimate, higher) = linearization::estimate(&with("hdv"), Some(&hdv), &|_| {})?;
        stop_status("hdv-order3", &higher, &mut status);
        if higher.stop.is_some() {
            f64::NAN
        } else {
            estimate.history
        }
    } else {
        value
    };
    Ok(Record {
        index,
        values,
        metric: value,
        cl_diverged: cl.diverged_at().is_some(),
        cl_divergence_time: cl.diverged_at().unwrap_or(f64::NAN),
        hdv_diverged: hdv.diverged_at().is_some(),
        hdv_peak: cmp.hdv_peak.0,
        cl_peak: cmp.cl_peak.0,
        pred,
        status: if status.is_empty() {
            "ok".into()
        } else {
            status.join("+")
        },
        run_time: started.elapsed().as_secs_f64(),
        grid,
    })
}

// ---------------------------------------------------------------------------
// The CSV file

/// The rows of a validity-map CSV.
#[derive(Clone, Debug)]
pub struct Table {
    /// The header line (without newline).
    pub header: String,
    /// The varied keys.
    pub keys: Vec<String>,
    /// The metric.
    pub metric: Metric,
    /// The rows, in file order.
    pub records: Vec<Record>,
    /// Byte length of the complete lines (a torn last line is after it).
    pub complete_len: u64,
    /// Whether the last line was torn (no newline, or unparsable).
    pub torn: bool,
}

/// Read a validity-map CSV. A last line without its newline, or that does
/// not parse, is reported as torn (an interrupted write) and left out.
///
/// # Errors
/// Unreadable, no header, a bad header, or a bad line before the last.
pub fn read_table(path: &Path) -> Result<Table, Error> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::new(format!("{}: cannot read: {e}", path.display())))?;
    let at = |what: String| Error::new(format!("{}: {what}", path.display()));
    let Some(nl) = text.find('\n') else {
        return Err(at("no header line".into()));
    };
    let header = text[..nl].trim_end_matches('\r').to_string();
    let (keys, metric) = parse_header(&header).map_err(at)?;
    let dims = keys.len();
    let mut records = Vec::new();
    let mut pos = nl + 1;
    let mut torn = false;
    let body = &text[pos..];
    let lines: Vec<&str> = body.split_inclusive('\n').collect();
    for (k, line) in lines.iter().enumerate() {
        let last = k + 1 == lines.len();
        if line.trim().is_empty() {
            pos += line.len();
            continue;
        }
        let complete = line.ends_with('\n');
        match Record::parse(line, dims) {
            Ok(r) if complete => {
                records.push(r);
                pos += line.len();
            }
            Ok(_) => torn = true,
            Err(e) if last => {
                let _ = e;
                torn = true;
            }
            Err(e) => return Err(at(format!("line {}: {e}", k + 2))),
        }
    }
    Ok(Table {
        header,
        keys,
        metric,
        records,
        complete_len: pos as u64,
        torn,
    })
}

/// An append-only CSV: one `write` plus `flush` per row.
#[derive(Debug)]
pub struct Appender {
    file: File,
    path: PathBuf,
}

impl Appender {
    /// Create `path` with `header` (fails if it exists), or, with `resume`,
    /// open it for appending after truncating a torn last line to
    /// `complete_len`.
    ///
    /// # Errors
    /// The file cannot be created or opened.
    pub fn open(path: &Path, header: &str, resume: Option<u64>) -> io::Result<Appender> {
        let file = match resume {
            Some(len) => {
                let f = OpenOptions::new().write(true).open(path)?;
                f.set_len(len)?;
                drop(f);
                OpenOptions::new().append(true).open(path)?
            }
            None => {
                let mut f = OpenOptions::new().write(true).create_new(true).open(path)?;
                f.write_all(format!("{header}\n").as_bytes())?;
                f.flush()?;
                f
            }
        };
        Ok(Appender {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Append one record and flush it to the OS.
    ///
    /// # Errors
    /// The write failed.
    pub fn append(&mut self, r: &Record) -> io::Result<()> {
        self.file.write_all(r.to_line().as_bytes())?;
        self.file.flush()
    }

    /// The file's path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_inclusive_and_even() {
        let v = Vary::parse("motion.w3.final=1:10:10").unwrap();
        assert_eq!(v.values(), (1..=10).map(f64::from).collect::<Vec<_>>());
        let v = Vary::parse("motion.w3.ramp_time=5:300:12").unwrap();
        let x = v.values();
        assert_eq!((x[0], x[11]), (5.0, 300.0));
    }

    #[test]
    fn bad_arguments() {
        for (arg, msg) in [
            ("motion.w3.final=1:2:0", "COUNT must be at least 1"),
            ("motion.w3.final=nan:2:3", "START must be a finite number"),
            ("motion.w3.final=1:inf:3", "STOP must be a finite number"),
            ("motion.w3.final=1:2", "expected KEY=START:STOP:COUNT"),
            ("modes.u2=1:2:3", "takes whole numbers"),
        ] {
            let e = Vary::parse(arg).unwrap_err();
            assert!(e.reason.contains(msg), "{arg}: {}", e.reason);
        }
        assert!(Vary::parse("constants.R=0:1:2").is_ok());
        // Keys are checked against the model's names.
        let hdv = kanegen::scene_file::derived_system("hdv").unwrap();
        let known = numeric_keys(&hdv);
        let e = check_key("motion.w3.finl", &known).unwrap_err();
        assert!(
            e.reason.contains("did you mean `motion.w3.final`"),
            "{}",
            e.reason
        );
        assert!(check_key("modes.axial", &known).is_ok());
        assert!(check_key("initial.tip_u3", &known).is_ok());
        assert!(check_key("constants.R", &known).is_ok());
    }

    #[test]
    fn shards_partition_the_grid() {
        let n = 3;
        let shards: Vec<Shard> = (1..=n).map(|k| Shard { k, n }).collect();
        for p in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.owns(p)).count(), 1);
        }
        assert!(Shard::parse("0/3").is_err());
        assert!(Shard::parse("4/3").is_err());
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { k: 2, n: 3 });
    }

    #[test]
    fn records_round_trip() {
        let r = Record {
            index: vec![1, 2],
            values: vec![2.5, 30.0],
            metric: 0.125,
            cl_diverged: true,
            cl_divergence_time: 9.25,
            hdv_diverged: false,
            hdv_peak: 0.5,
            cl_peak: 10.1,
            pred: Predictors::default(),
            status: "cl-diverged".into(),
            run_time: 0.5,
            grid: vec![3, 4],
        };
        let keys = vec!["a.b".to_string(), "c.d".to_string()];
        let h = header(&keys, Metric::PeakRelativeDifference).join(",");
        assert_eq!(parse_header(&h).unwrap().0, keys);
        let back = Record::parse(&r.to_line(), 2).unwrap();
        assert_eq!(back.index, r.index);
        assert_eq!(back.status, r.status);
        assert!(back.pred.geometric_ratio.is_nan());
        assert_eq!(back.cl_divergence_time, 9.25);
    }
}
