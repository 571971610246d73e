//! Prescribed motion profiles: the time histories of a system's motion
//! signals, each with its exact first derivative, and [`Motion`], a set of
//! profiles by signal name that binds to a system's signal order.
//!
//! The equations need both a signal and its rate (`dw3`, `dv1`, ...), so every
//! [`Profile`] evaluates its derivative in closed form; nothing here
//! differentiates numerically. Tabulated signals ([`TableProfile`]) are
//! interpolated by a C2 cubic spline whose derivative is the spline's own.

use std::f64::consts::PI;
use std::path::Path;

use std::collections::BTreeMap;

use crate::motion::{MotionSource, UnknownSignal, signal_index};

/// Fewest rows a [`TableProfile`] accepts: a not-a-knot cubic spline needs
/// four points (with fewer, the end conditions determine nothing).
pub const MIN_TABLE_ROWS: usize = 4;

/// One scalar signal of time with an exact first derivative.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Profile {
    /// Identically zero.
    #[default]
    Zero,
    /// A constant `value`.
    Constant {
        /// The signal's value.
        value: f64,
    },
    /// `initial + rate t`: a constant rate (for a velocity signal, a constant
    /// acceleration).
    Ramp {
        /// The constant derivative.
        rate: f64,
        /// The value at `t = 0` (usually 0).
        initial: f64,
    },
    /// The seed paper's spin-up (its eq. 27):
    /// `W [t/Ts - sin(2 pi t/Ts)/(2 pi)]` for `0 <= t <= Ts`, `W` after, 0
    /// before. Value and rate are continuous at `t = 0` and `t = Ts`. A
    /// non-positive or non-finite `ramp_time` is treated as an immediate step
    /// to `final_value` at `t = 0`.
    SpinUp {
        /// `W`, the value reached at `t = Ts` and held after.
        final_value: f64,
        /// `Ts`, the duration of the spin-up.
        ramp_time: f64,
    },
    /// `A (1 - cos(f t))`.
    OneMinusCos {
        /// `A`.
        amplitude: f64,
        /// `f`, in rad per unit time.
        frequency: f64,
    },
    /// `A sin(f t + phase)`.
    Sine {
        /// `A`.
        amplitude: f64,
        /// `f`, in rad per unit time.
        frequency: f64,
        /// The phase, in rad.
        phase: f64,
    },
    /// A tabulated signal, interpolated by a cubic spline.
    Table(TableProfile),
}

impl Profile {
    /// `Constant { value }`.
    #[must_use]
    pub fn constant(value: f64) -> Self {
        Profile::Constant { value }
    }

    /// `Ramp` with `initial = 0`.
    #[must_use]
    pub fn ramp(rate: f64) -> Self {
        Profile::Ramp { rate, initial: 0.0 }
    }

    /// `SpinUp { final_value, ramp_time }`: the seed paper's spin-up to
    /// `final_value` in `ramp_time`.
    #[must_use]
    pub fn spin_up(final_value: f64, ramp_time: f64) -> Self {
        Profile::SpinUp {
            final_value,
            ramp_time,
        }
    }

    /// `OneMinusCos { amplitude, frequency }`: `A (1 - cos(f t))`.
    #[must_use]
    pub fn one_minus_cos(amplitude: f64, frequency: f64) -> Self {
        Profile::OneMinusCos {
            amplitude,
            frequency,
        }
    }

    /// `Sine { amplitude, frequency, phase }`: `A sin(f t + phase)`.
    #[must_use]
    pub fn sine(amplitude: f64, frequency: f64, phase: f64) -> Self {
        Profile::Sine {
            amplitude,
            frequency,
            phase,
        }
    }

    /// The signal at `t`.
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Profile::Zero => 0.0,
            Profile::Constant { value } => *value,
            Profile::Ramp { rate, initial } => initial + rate * t,
            Profile::SpinUp {
                final_value,
                ramp_time,
            } => {
                if t < 0.0 {
                    0.0
                } else if !(*ramp_time > 0.0 && ramp_time.is_finite()) || t >= *ramp_time {
                    *final_value
                } else {
                    let s = t / ramp_time;
                    final_value * (s - (2.0 * PI * s).sin() / (2.0 * PI))
                }
            }
            Profile::OneMinusCos {
                amplitude,
                frequency,
            } => amplitude * (1.0 - (frequency * t).cos()),
            Profile::Sine {
                amplitude,
                frequency,
                phase,
            } => amplitude * (frequency * t + phase).sin(),
            Profile::Table(table) => table.value(t),
        }
    }

    /// The exact first derivative of the signal at `t`.
    pub fn rate(&self, t: f64) -> f64 {
        match self {
            Profile::Zero | Profile::Constant { .. } => 0.0,
            Profile::Ramp { rate, .. } => *rate,
            Profile::SpinUp {
                final_value,
                ramp_time,
            } => {
                if t < 0.0 || !(*ramp_time > 0.0 && ramp_time.is_finite()) || t >= *ramp_time {
                    0.0
                } else {
                    final_value / ramp_time * (1.0 - (2.0 * PI * t / ramp_time).cos())
                }
            }
            Profile::OneMinusCos {
                amplitude,
                frequency,
            } => amplitude * frequency * (frequency * t).sin(),
            Profile::Sine {
                amplitude,
                frequency,
                phase,
            } => amplitude * frequency * (frequency * t + phase).cos(),
            Profile::Table(table) => table.rate(t),
        }
    }

    /// Whether the signal is identically zero (so terms it multiplies drop).
    pub fn is_zero(&self) -> bool {
        match self {
            Profile::Zero => true,
            Profile::Constant { value } => *value == 0.0,
            Profile::Ramp { rate, initial } => *rate == 0.0 && *initial == 0.0,
            Profile::SpinUp { final_value, .. } => *final_value == 0.0,
            Profile::OneMinusCos {
                amplitude,
                frequency,
            } => *amplitude == 0.0 || *frequency == 0.0,
            Profile::Sine {
                amplitude,
                frequency,
                phase,
            } => *amplitude == 0.0 || (*frequency == 0.0 && phase.sin() == 0.0),
            Profile::Table(table) => table.values.iter().all(|v| *v == 0.0),
        }
    }

    /// Whether the signal is constant in time (its rate is identically zero).
    pub fn is_constant(&self) -> bool {
        match self {
            Profile::Zero | Profile::Constant { .. } => true,
            Profile::Ramp { rate, .. } => *rate == 0.0,
            Profile::SpinUp { final_value, .. } => *final_value == 0.0,
            Profile::OneMinusCos { .. } | Profile::Sine { .. } => self.is_zero_rate_trig(),
            Profile::Table(table) => table.values.windows(2).all(|w| w[0] == w[1]),
        }
    }

    fn is_zero_rate_trig(&self) -> bool {
        match self {
            Profile::OneMinusCos {
                amplitude,
                frequency,
            }
            | Profile::Sine {
                amplitude,
                frequency,
                ..
            } => *amplitude == 0.0 || *frequency == 0.0,
            _ => false,
        }
    }

    /// Check that the profile is defined on `[t0, t1]`: always true except for
    /// a table, which must span the interval.
    pub fn covers(&self, t0: f64, t1: f64) -> Result<(), TableError> {
        match self {
            Profile::Table(table) => table.covers(t0, t1),
            _ => Ok(()),
        }
    }
}

/// Errors reading or using a tabulated profile.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TableError {
    /// The table file could not be read.
    #[error("cannot read motion table {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A cell is not a number.
    #[error("motion table line {line}, column {column}: cannot parse {cell:?} as a number")]
    Unparseable {
        /// 1-based line number in the text.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The offending cell.
        cell: String,
    },
    /// A row does not have exactly two cells.
    #[error("motion table line {line}: expected 2 columns (time,value), found {found}")]
    ColumnCount {
        /// 1-based line number.
        line: usize,
        /// Number of cells found.
        found: usize,
    },
    /// A cell is NaN or infinite.
    #[error("motion table line {line}: non-finite number (NaN or inf)")]
    NonFinite {
        /// 1-based line number.
        line: usize,
    },
    /// Times do not strictly increase.
    #[error(
        "motion table line {line}: time {time} does not exceed the previous time {previous}; times must strictly increase"
    )]
    NonMonotonic {
        /// 1-based line number.
        line: usize,
        /// The time on that line.
        time: f64,
        /// The previous row's time.
        previous: f64,
    },
    /// Too few data rows for a cubic spline.
    #[error("motion table has {found} data rows; at least {min} are needed for a cubic spline")]
    TooFewRows {
        /// Rows found.
        found: usize,
        /// The limit, [`MIN_TABLE_ROWS`].
        min: usize,
    },
    /// A requested time span is not inside the table.
    #[error(
        "motion table spans [{start}, {end}] but the span [{t0}, {t1}] was requested; extend the table"
    )]
    NotCovered {
        /// Requested start.
        t0: f64,
        /// Requested end.
        t1: f64,
        /// The table's first time.
        start: f64,
        /// The table's last time.
        end: f64,
    },
}

/// A tabulated signal interpolated by a not-a-knot C2 cubic spline, with the
/// spline's exact derivative as the rate.
///
/// Outside the table's time span the signal holds the nearest end value with
/// zero rate; use [`TableProfile::covers`] to reject such spans up front.
///
/// The spline is written here by hand (about 60 lines): the crates on
/// crates.io that interpolate either do not give the derivative of the same
/// spline, use natural end conditions only, or pull in a large dependency for
/// one tridiagonal solve.
#[derive(Clone, Debug, PartialEq)]
pub struct TableProfile {
    times: Vec<f64>,
    values: Vec<f64>,
    /// Spline slopes at the knots.
    slopes: Vec<f64>,
}

impl TableProfile {
    /// Build from knots. Times must strictly increase, all entries must be
    /// finite, and there must be at least [`MIN_TABLE_ROWS`] of them. Errors
    /// name the (1-based) row as the line.
    pub fn new(times: Vec<f64>, values: Vec<f64>) -> Result<Self, TableError> {
        if times.len() != values.len() {
            return Err(TableError::ColumnCount {
                line: times.len().min(values.len()) + 1,
                found: 1,
            });
        }
        let lines: Vec<usize> = (1..=times.len()).collect();
        Self::from_rows(times, values, &lines)
    }

    fn from_rows(times: Vec<f64>, values: Vec<f64>, lines: &[usize]) -> Result<Self, TableError> {
        for (i, (t, v)) in times.iter().zip(&values).enumerate() {
            if !t.is_finite() || !v.is_finite() {
                return Err(TableError::NonFinite { line: lines[i] });
            }
            if i > 0 && *t <= times[i - 1] {
                return Err(TableError::NonMonotonic {
                    line: lines[i],
                    time: *t,
                    previous: times[i - 1],
                });
            }
        }
        if times.len() < MIN_TABLE_ROWS {
            return Err(TableError::TooFewRows {
                found: times.len(),
                min: MIN_TABLE_ROWS,
            });
        }
        let slopes = not_a_knot_slopes(&times, &values);
        Ok(TableProfile {
            times,
            values,
            slopes,
        })
    }

    /// Parse CSV text: two columns `time,value`, an optional header row (a
    /// first row whose cells are not numbers), blank lines and `#` comments
    /// ignored.
    pub fn from_csv_str(text: &str) -> Result<Self, TableError> {
        let mut times = Vec::new();
        let mut values = Vec::new();
        let mut lines = Vec::new();
        let mut first = true;
        for (idx, raw) in text.lines().enumerate() {
            let line = idx + 1;
            let trimmed = raw.trim();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                continue;
            }
            let cells: Vec<&str> = trimmed.split(',').map(str::trim).collect();
            let was_first = first;
            first = false;
            let parsed: Vec<Result<f64, _>> = cells.iter().map(|c| c.parse::<f64>()).collect();
            if was_first && parsed.iter().all(Result::is_err) {
                continue; // header row
            }
            if cells.len() != 2 {
                return Err(TableError::ColumnCount {
                    line,
                    found: cells.len(),
                });
            }
            let mut row = [0.0; 2];
            for (k, p) in parsed.into_iter().enumerate() {
                row[k] = p.map_err(|_| TableError::Unparseable {
                    line,
                    column: k + 1,
                    cell: cells[k].to_string(),
                })?;
            }
            times.push(row[0]);
            values.push(row[1]);
            lines.push(line);
        }
        Self::from_rows(times, values, &lines)
    }

    /// Read and parse a CSV file (see [`TableProfile::from_csv_str`]).
    pub fn from_csv_file(path: impl AsRef<Path>) -> Result<Self, TableError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| TableError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_csv_str(&text)
    }

    /// The knot times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The knot values.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// `Ok` if `[t0, t1]` lies within the table's time span.
    pub fn covers(&self, t0: f64, t1: f64) -> Result<(), TableError> {
        let start = self.times[0];
        let end = self.times[self.times.len() - 1];
        let (lo, hi) = if t0 <= t1 { (t0, t1) } else { (t1, t0) };
        if lo >= start && hi <= end {
            Ok(())
        } else {
            Err(TableError::NotCovered { t0, t1, start, end })
        }
    }

    /// The spline's slopes at the knots (what, with the knots, defines each
    /// cubic Hermite piece; exporters rebuild the same spline from them).
    #[must_use]
    pub fn slopes(&self) -> &[f64] {
        &self.slopes
    }

    /// Interval index `i` with `times[i] <= t < times[i+1]`, or `None` outside.
    fn locate(&self, t: f64) -> Option<usize> {
        let n = self.times.len();
        if !(t >= self.times[0] && t <= self.times[n - 1]) {
            return None;
        }
        let i = self.times.partition_point(|x| *x <= t);
        Some(i.saturating_sub(1).min(n - 2))
    }

    /// The spline's value at `t` (the end value outside the table).
    pub fn value(&self, t: f64) -> f64 {
        match self.locate(t) {
            Some(i) => self.hermite(i, t).0,
            None if t < self.times[0] => self.values[0],
            None => self.values[self.values.len() - 1],
        }
    }

    /// The spline's exact derivative at `t` (0 outside the table).
    pub fn rate(&self, t: f64) -> f64 {
        match self.locate(t) {
            Some(i) => self.hermite(i, t).1,
            None => 0.0,
        }
    }

    /// Value and derivative of the cubic Hermite piece on interval `i`.
    fn hermite(&self, i: usize, t: f64) -> (f64, f64) {
        let h = self.times[i + 1] - self.times[i];
        let s = (t - self.times[i]) / h;
        let (y0, y1) = (self.values[i], self.values[i + 1]);
        let (m0, m1) = (self.slopes[i] * h, self.slopes[i + 1] * h);
        let s2 = s * s;
        let s3 = s2 * s;
        let value = (2.0 * s3 - 3.0 * s2 + 1.0) * y0
            + (s3 - 2.0 * s2 + s) * m0
            + (-2.0 * s3 + 3.0 * s2) * y1
            + (s3 - s2) * m1;
        let dvalue = ((6.0 * s2 - 6.0 * s) * y0
            + (3.0 * s2 - 4.0 * s + 1.0) * m0
            + (-6.0 * s2 + 6.0 * s) * y1
            + (3.0 * s2 - 2.0 * s) * m1)
            / h;
        (value, dvalue)
    }
}

/// Knot slopes of the not-a-knot cubic spline through `(x, y)` (`n >= 4`):
/// continuity of the first derivative at interior knots, plus a continuous
/// third derivative at the second and second-to-last knots. The tridiagonal
/// system (the formulation of de Boor, also SciPy's `CubicSpline`) is solved
/// by the Thomas algorithm; after the first elimination its pivots are
/// positive sums of interval lengths, so no pivoting is needed.
fn not_a_knot_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let dx: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let sl: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / dx[i]).collect();
    // Row i: sub[i] s[i-1] + diag[i] s[i] + sup[i] s[i+1] = rhs[i].
    let mut sub = vec![0.0; n];
    let mut diag = vec![0.0; n];
    let mut sup = vec![0.0; n];
    let mut rhs = vec![0.0; n];
    let d0 = dx[0] + dx[1];
    diag[0] = dx[1];
    sup[0] = d0;
    rhs[0] = ((dx[0] + 2.0 * d0) * dx[1] * sl[0] + dx[0] * dx[0] * sl[1]) / d0;
    for i in 1..n - 1 {
        sub[i] = dx[i];
        diag[i] = 2.0 * (dx[i - 1] + dx[i]);
        sup[i] = dx[i - 1];
        rhs[i] = 3.0 * (dx[i] * sl[i - 1] + dx[i - 1] * sl[i]);
    }
    let dn = dx[n - 2] + dx[n - 3];
    sub[n - 1] = dn;
    diag[n - 1] = dx[n - 3];
    rhs[n - 1] =
        (dx[n - 2] * dx[n - 2] * sl[n - 3] + (2.0 * dn + dx[n - 2]) * dx[n - 3] * sl[n - 2]) / dn;
    // Thomas algorithm.
    for i in 1..n {
        let w = sub[i] / diag[i - 1];
        diag[i] -= w * sup[i - 1];
        rhs[i] -= w * rhs[i - 1];
    }
    let mut s = vec![0.0; n];
    s[n - 1] = rhs[n - 1] / diag[n - 1];
    for i in (0..n - 1).rev() {
        s[i] = (rhs[i] - sup[i] * s[i + 1]) / diag[i];
    }
    s
}

/// A prescribed motion: a [`Profile`] per signal, by signal name. A signal
/// not named is identically zero.
///
/// The names are those of the model's description
/// ([`crate::ir::DerivedSystem::signals`]; `w1 w2 w3 v1 v2 v3` for the
/// shipped models). A motion is checked against a system when it is bound
/// to it ([`Motion::bind`]), which also fixes the order the system reads.
///
/// ```
/// use kanegen_runtime::profile::{Motion, Profile};
/// let m = Motion::at_rest().with("w3", Profile::spin_up(6.0, 15.0));
/// assert_eq!(m.names().collect::<Vec<_>>(), ["w3"]);
/// let signals: Vec<String> = ["w1", "w2", "w3"].map(String::from).to_vec();
/// assert!(m.bind(&signals).is_ok());
/// assert!(Motion::at_rest().with("v9", Profile::constant(1.0)).bind(&signals).is_err());
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Motion {
    signals: BTreeMap<String, Profile>,
}

impl Motion {
    /// Every signal zero (the base at rest).
    #[must_use]
    pub fn at_rest() -> Self {
        Self::default()
    }

    /// The same motion with signal `name` following `profile` (replacing
    /// any profile it had).
    #[must_use]
    pub fn with(mut self, name: impl Into<String>, profile: Profile) -> Self {
        self.set(name, profile);
        self
    }

    /// Let signal `name` follow `profile`; returns the profile it had, if any.
    pub fn set(&mut self, name: impl Into<String>, profile: Profile) -> Option<Profile> {
        self.signals.insert(name.into(), profile)
    }

    /// The profile of signal `name`, if the motion names it (a signal not
    /// named is zero).
    #[must_use]
    pub fn get(&self, name: &str) -> Option<&Profile> {
        self.signals.get(name)
    }

    /// The names of the signals this motion gives a profile, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> + '_ {
        self.signals.keys().map(String::as_str)
    }

    /// The named signals and their profiles, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Profile)> + '_ {
        self.signals.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// Whether every signal is constant, so that systems driven by this motion
    /// are time-invariant.
    #[must_use]
    pub fn is_time_invariant(&self) -> bool {
        self.signals.values().all(Profile::is_constant)
    }

    /// Check that every tabulated signal spans `[t0, t1]`.
    ///
    /// # Errors
    /// The first table that does not ([`TableError::NotCovered`]).
    pub fn covers(&self, t0: f64, t1: f64) -> Result<(), TableError> {
        self.signals.values().try_for_each(|p| p.covers(t0, t1))
    }

    /// Bind to a system whose signals are `signals` (its
    /// [`crate::ir::DerivedSystem::signals`], or a generated kernel's
    /// `SIGNALS`): the profiles in that order, zero for the signals this
    /// motion does not name.
    ///
    /// # Errors
    /// [`UnknownSignal`] if this motion names a signal the system lacks.
    pub fn bind<S: AsRef<str>>(&self, signals: &[S]) -> Result<BoundMotion, UnknownSignal> {
        let names: Vec<String> = signals.iter().map(|s| s.as_ref().to_string()).collect();
        for name in self.signals.keys() {
            signal_index(&names, name)?;
        }
        let profiles = names
            .iter()
            .map(|n| self.signals.get(n).cloned().unwrap_or_default())
            .collect();
        Ok(BoundMotion {
            signals: names,
            profiles,
        })
    }
}

/// A [`Motion`] bound to one system's signal order ([`Motion::bind`]): a
/// [`MotionSource`] whose `fill` evaluates the profiles without allocating.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoundMotion {
    signals: Vec<String>,
    profiles: Vec<Profile>,
}

impl BoundMotion {
    /// The system's signal names, in the order `fill` writes them.
    #[must_use]
    pub fn signals(&self) -> &[String] {
        &self.signals
    }

    /// The profiles, in the order of [`BoundMotion::signals`].
    #[must_use]
    pub fn profiles(&self) -> &[Profile] {
        &self.profiles
    }

    /// The profile of signal `name`, if the system has that signal.
    #[must_use]
    pub fn profile(&self, name: &str) -> Option<&Profile> {
        let k = self.signals.iter().position(|s| s == name)?;
        self.profiles.get(k)
    }

    /// Whether every signal is constant.
    #[must_use]
    pub fn is_time_invariant(&self) -> bool {
        self.profiles.iter().all(Profile::is_constant)
    }

    /// Check that every tabulated signal spans `[t0, t1]`.
    ///
    /// # Errors
    /// The first table that does not ([`TableError::NotCovered`]).
    pub fn covers(&self, t0: f64, t1: f64) -> Result<(), TableError> {
        self.profiles.iter().try_for_each(|p| p.covers(t0, t1))
    }
}

impl MotionSource for BoundMotion {
    /// `values[k] = [value, rate]` of the `k`-th profile (entries beyond
    /// the profiles are left as they are).
    fn fill(&self, t: f64, values: &mut [[f64; 2]]) {
        for (slot, profile) in values.iter_mut().zip(&self.profiles) {
            *slot = [profile.value(t), profile.rate(t)];
        }
    }
}
