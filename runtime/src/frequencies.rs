//! Natural frequencies, mode shapes and stability of a derived system
//! linearized about a *steady* rigid-body motion (Campbell diagrams,
//! critical spin speeds, buckling loads).
//!
//! # What is solved
//!
//! Freeze the motion signals and their rates at one [`SteadyMotion`] (a spin
//! at a constant rate, a constant base acceleration, or both). The equations
//! of a [`DerivedSystem`] then have constant coefficients,
//!
//! ```text
//! M qdd + G qd + K_eff q = F,      K_eff = K + K_c(motion),
//! ```
//!
//! and the free motion about the static equilibrium `K_eff q* = F` is
//! `q = v e^{s t}` with the quadratic eigenproblem
//! `(M s^2 + G s + K_eff) v = 0`. [`SteadyModel::analyze`] solves it:
//!
//! - with `G = 0` and `K_eff` symmetric (no spin, or fields that no
//!   gyroscopic term couples), as the symmetric generalized problem
//!   `K_eff v = lambda M v` (Cholesky `M = L L^T`, symmetric eigenproblem of
//!   `L^-1 K_eff L^-T`), which is accurate to machine precision relative to
//!   each eigenvalue's own size: `s = +-i sqrt(lambda)`, or `+-sqrt(-lambda)`
//!   for a negative `lambda` (static divergence);
//! - otherwise as the first-order companion eigenproblem of
//!   `[[0, c I], [-K~/c, -G~]]` (`K~ = L^-1 K_eff L^-T`, `G~ = L^-1 G L^-T`,
//!   `c = sqrt(|K~|)` balances the two blocks) by the real Schur form, with
//!   each mode shape found by inverse iteration on the complex matrix
//!   `s^2 I + s G~ + K~`.
//!
//! A mode's *frequency* is `|Im s|` (rad/s), its *growth rate* `Re s`. The
//! [`Stability`] verdict combines the eigenvalues with the definiteness of
//! (the symmetric part of) `K_eff`: a negative effective stiffness is the
//! classical linear model's failure under spin about an axis normal to the
//! beam above its first bending frequency, and the buckling of a beam
//! compressed by its own inertia under base acceleration.
//!
//! # Critical parameters
//!
//! [`SteadyModel::critical_parameter`] finds the smallest parameter value
//! `p` of a family of steady motions at which `K_eff(p)` loses positive
//! definiteness (the smallest eigenvalue of `L^-1 K_eff L^-T` crosses zero),
//! by a scan and bisection; [`SteadyModel::critical_spin_speed`] and
//! [`SteadyModel::buckling_acceleration`] are the two families of interest.
//! For a gyroscopic system, a loss of definiteness with an *odd* number of
//! negative stiffness eigenvalues is always unstable (Kelvin-Tait-Chetaev);
//! an even number can be gyroscopically stabilized, which [`Stability`]
//! reports.
//!
//! Dimensionless frequencies `omega sqrt(rho L^4 / EI)` use
//! [`characteristic_frequency`].

use std::collections::BTreeMap;

use nalgebra::{Cholesky, Complex, DMatrix, DVector, Dyn, SymmetricEigen};

use crate::generic::{CoordinateBlock, GenericError, GenericSystem, Parameters, TermMatrix};
use crate::ir::DerivedSystem;
use crate::motion::{MotionSource, UnknownSignal, signal_index};

/// Why an eigen-analysis could not be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FrequencyError {
    /// The system could not be assembled.
    #[error("assembly: {0}")]
    Assemble(#[from] GenericError),
    /// The mass matrix is not symmetric positive definite.
    #[error(
        "the mass matrix is not symmetric positive definite (asymmetry {asymmetry:e} relative); the eigen-analysis needs M = L L^T"
    )]
    MassNotDefinite {
        /// `max |M - M^T| / max |M|`.
        asymmetry: f64,
    },
    /// The system has no coordinates (every mode count is zero).
    #[error("the system has no coordinates (all mode counts are zero)")]
    NoCoordinates,
    /// An eigenvalue iteration did not converge, or produced non-finite values.
    #[error("the {what} eigenvalue iteration did not converge (non-finite or ill-posed matrices?)")]
    NotConverged {
        /// Which problem (`symmetric`, `companion`).
        what: &'static str,
    },
    /// A bad argument.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A steady motion names a signal the system does not have.
    #[error(transparent)]
    UnknownSignal(#[from] UnknownSignal),
    /// The system has terms with products of state variables (a model of
    /// `order` > 1): its small vibrations are about a deformed equilibrium
    /// this analysis does not compute, and about the undeformed state they
    /// are the order-1 model's.
    #[error(
        "the model has order {order} (term {term} of equation family {equation} has degree {degree} in the state): frequencies are an analysis of the linearized model; analyze it at order 1 (its linearization about the undeformed state is the order-1 model)"
    )]
    Nonlinear {
        /// The model's order (the highest degree kept).
        order: usize,
        /// Equation family of the first product term.
        equation: usize,
        /// Its index.
        term: usize,
        /// Its degree.
        degree: usize,
    },
    /// A free speed's equation does not hold at the steady state: the
    /// motion is not a torque-free steady spin (an input or a prescribed
    /// signal drives the free speed).
    #[error(
        "the free speeds' accelerations at the steady state are {residual:e} (scale {scale:e}): the motion is not a torque-free steady spin, so there is no steady state to linearize about"
    )]
    NotSteady {
        /// `max |dw/dt|` at the steady state.
        residual: f64,
        /// The reference acceleration ([`SteadyState::scale`]).
        scale: f64,
    },
}

/// A steady motion: frozen values and rates of named signals, every signal
/// not named zero. A spin about the frame axis of the angular-velocity
/// component `w3` is the *value* of signal `w3`
/// ([`SteadyMotion::spin`]); a constant base acceleration along `a1` is the
/// *rate* of the base-velocity signal `v1` ([`SteadyMotion::acceleration`]).
/// Names are checked against the system when it is analyzed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SteadyMotion {
    values: BTreeMap<String, [f64; 2]>,
}

impl SteadyMotion {
    /// Every signal and rate zero.
    #[must_use]
    pub fn at_rest() -> Self {
        Self::default()
    }

    /// A steady spin: signal `signal` (an angular-velocity component) held
    /// at `rate` rad/s, everything else zero.
    #[must_use]
    pub fn spin(signal: &str, rate: f64) -> Self {
        Self::default().with_value(signal, rate)
    }

    /// A constant base acceleration: the rate of signal `signal` (a
    /// base-velocity component) is `accel`; the velocity itself is frozen
    /// at zero, which is exact as long as no angular velocity multiplies it.
    #[must_use]
    pub fn acceleration(signal: &str, accel: f64) -> Self {
        Self::default().with_rate(signal, accel)
    }

    /// The same motion with signal `signal` frozen at `value` (its rate kept).
    #[must_use]
    pub fn with_value(mut self, signal: &str, value: f64) -> Self {
        self.values.entry(signal.to_string()).or_default()[0] = value;
        self
    }

    /// The same motion with the rate of signal `signal` frozen at `rate`
    /// (its value kept).
    #[must_use]
    pub fn with_rate(mut self, signal: &str, rate: f64) -> Self {
        self.values.entry(signal.to_string()).or_default()[1] = rate;
        self
    }

    /// `[value, rate]` of signal `signal` (zero if not named).
    #[must_use]
    pub fn get(&self, signal: &str) -> [f64; 2] {
        self.values.get(signal).copied().unwrap_or_default()
    }

    /// The named signals with their `[value, rate]`, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, [f64; 2])> + '_ {
        self.values.iter().map(|(k, v)| (k.as_str(), *v))
    }

    /// The values in the order of `signals` (a system's
    /// [`DerivedSystem::signals`]), as a frozen motion source.
    ///
    /// # Errors
    /// [`UnknownSignal`] if this motion names a signal not in `signals`.
    pub fn bind<S: AsRef<str>>(&self, signals: &[S]) -> Result<Frozen, UnknownSignal> {
        let names: Vec<String> = signals.iter().map(|s| s.as_ref().to_string()).collect();
        let mut values = vec![[0.0; 2]; names.len()];
        for (name, v) in &self.values {
            values[signal_index(&names, name)?] = *v;
        }
        Ok(Frozen(values))
    }
}

/// A motion source that returns the same values at every time: a frozen
/// steady motion in a system's signal order ([`SteadyMotion::bind`]), for
/// building a [`GenericSystem`] whose coefficients are those of
/// [`SteadyModel::linearize`]. Signals beyond the vector are zero.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frozen(pub Vec<[f64; 2]>);

impl MotionSource for Frozen {
    fn fill(&self, _t: f64, values: &mut [[f64; 2]]) {
        for (k, slot) in values.iter_mut().enumerate() {
            *slot = self.0.get(k).copied().unwrap_or_default();
        }
    }
}

/// [`SteadyMotion::spin`]: signal `signal` held at `rate`.
#[must_use]
pub fn steady_spin(signal: &str, rate: f64) -> SteadyMotion {
    SteadyMotion::spin(signal, rate)
}

/// [`SteadyMotion::acceleration`]: the rate of signal `signal` held at `accel`.
#[must_use]
pub fn steady_acceleration(signal: &str, accel: f64) -> SteadyMotion {
    SteadyMotion::acceleration(signal, accel)
}

/// `sqrt(EI / (rho L^4))` (rad/s) from the constants `L`, `rho` and the
/// bending stiffness named `ei`: divide a frequency by it to get the
/// dimensionless `omega sqrt(rho L^4 / EI)`, and multiply a dimensionless
/// spin rate `gamma` by it to get rad/s. `None` if a constant is missing or
/// the result is not positive and finite.
#[must_use]
pub fn characteristic_frequency(constants: &BTreeMap<String, f64>, ei: &str) -> Option<f64> {
    let l = *constants.get("L")?;
    let rho = *constants.get("rho")?;
    let ei = *constants.get(ei)?;
    let w = (ei / (rho * l.powi(4))).sqrt();
    (w.is_finite() && w > 0.0).then_some(w)
}

/// The constant-coefficient matrices of a system frozen at one motion state:
/// `M qdd + G qd + K q = F`.
#[derive(Clone, Debug, PartialEq)]
pub struct Linearized {
    /// Mass matrix `M` (constant).
    pub mass: DMatrix<f64>,
    /// Velocity matrix `G` (gyroscopic plus damping).
    pub gyroscopic: DMatrix<f64>,
    /// Effective stiffness `K_eff` (elastic plus motion-dependent).
    pub stiffness: DMatrix<f64>,
    /// Forcing `F`.
    pub forcing: DVector<f64>,
    /// Where each field's coordinates sit in `q`.
    pub layout: Vec<CoordinateBlock>,
}

impl Linearized {
    /// The matrices of `sys` at time `t` (its motion evaluated there).
    #[must_use]
    pub fn from_system<M: MotionSource>(sys: &GenericSystem<M>, t: f64) -> Linearized {
        Linearized {
            mass: sys.mass_matrix().clone(),
            gyroscopic: sys.gyroscopic_at(t),
            stiffness: sys.stiffness_at(t),
            forcing: sys.forcing_at(t),
            layout: sys.coordinate_layout().to_vec(),
        }
    }

    /// Number of coordinates.
    #[must_use]
    pub fn coordinate_count(&self) -> usize {
        self.mass.nrows()
    }

    /// The Jacobi integral of the frozen system for the state `y = [q; qd]`:
    /// `E = 1/2 qd^T M qd + 1/2 q^T K_s q - F^T q`, with `K_s` the symmetric
    /// part of `K_eff`. It is exactly conserved by `M qdd + G qd + K q = F`
    /// when `M` and `K` are symmetric and `G` is skew (then
    /// `dE/dt = -qd^T G qd = 0`): the energy in the moving frame, kinetic
    /// energy relative to it plus strain and centrifugal/geometric potential.
    /// NaN for a state of the wrong length.
    #[must_use]
    pub fn jacobi_integral(&self, y: &DVector<f64>) -> f64 {
        let n = self.coordinate_count();
        if y.len() != 2 * n {
            return f64::NAN;
        }
        let q = y.rows(0, n);
        let qd = y.rows(n, n);
        let ks = symmetric_part(&self.stiffness);
        0.5 * qd.dot(&(&self.mass * qd)) + 0.5 * q.dot(&(&ks * q)) - self.forcing.dot(&q)
    }

    /// Relative defects of the structure the Jacobi integral relies on:
    /// `(|M - M^T|, |K - K^T|, |G + G^T|)`, each as max-norm over
    /// `max(|M|, |K|, |G|)` of its own matrix (0 for a zero matrix).
    #[must_use]
    pub fn structure_defects(&self) -> (f64, f64, f64) {
        let rel = |d: f64, m: &DMatrix<f64>| {
            let s = m.amax();
            if s > 0.0 { d / s } else { 0.0 }
        };
        (
            rel((&self.mass - self.mass.transpose()).amax(), &self.mass),
            rel(
                (&self.stiffness - self.stiffness.transpose()).amax(),
                &self.stiffness,
            ),
            rel(
                (&self.gyroscopic + self.gyroscopic.transpose()).amax(),
                &self.gyroscopic,
            ),
        )
    }

    /// The static equilibrium `q* = K_eff^-1 F` (`None` if `K_eff` is singular).
    #[must_use]
    pub fn equilibrium(&self) -> Option<DVector<f64>> {
        self.stiffness.clone().lu().solve(&self.forcing)
    }
}

fn symmetric_part(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Tolerances of the eigen-analysis.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct EigenOptions {
    /// An eigenvalue counts as growing if `Re s > growth_tolerance * max|s|`
    /// (the companion solution's real parts are round-off of that size).
    pub growth_tolerance: f64,
    /// A stiffness eigenvalue `lambda` (of `L^-1 K_s L^-T`, rad^2/s^2) counts
    /// as negative if `lambda < -stiffness_tolerance * max|lambda|`, as zero
    /// if `|lambda|` is below that.
    pub stiffness_tolerance: f64,
    /// Treat `G` as zero if `max|G~| <= gyroscopic_tolerance * sqrt(max|K~|)`
    /// (and `K_eff` is symmetric to the same relative tolerance): then the
    /// symmetric solver is used.
    pub gyroscopic_tolerance: f64,
    /// Keep the mode shapes (eigenvectors) in [`Mode::shape`]; without, only
    /// their per-field fractions are kept (less memory for long sweeps).
    pub shapes: bool,
}

impl Default for EigenOptions {
    /// `1e-9`, `1e-12`, `1e-14`, shapes on.
    fn default() -> Self {
        EigenOptions {
            growth_tolerance: 1e-9,
            stiffness_tolerance: 1e-12,
            gyroscopic_tolerance: 1e-14,
            shapes: true,
        }
    }
}

/// Which eigen-solver [`SteadyModel::analyze`] used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EigenMethod {
    /// Symmetric generalized problem `K v = lambda M v` (no gyroscopic term).
    Symmetric,
    /// First-order companion problem (real Schur form).
    Companion,
}

/// The stability verdict of a steady motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stability {
    /// Every eigenvalue is on the imaginary axis (within tolerance) and the
    /// effective stiffness is positive definite: free vibration stays bounded.
    Stable,
    /// The effective stiffness is indefinite, yet every eigenvalue is on the
    /// imaginary axis: stabilized by the gyroscopic coupling (fragile: any
    /// damping destabilizes it).
    GyroscopicallyStabilized,
    /// The effective stiffness is singular (a zero eigenvalue, no growing
    /// one): the critical point itself; the response drifts linearly.
    Marginal,
    /// A real positive eigenvalue: static divergence (buckling, or the
    /// classical linear model spinning above its first bending frequency).
    Divergence,
    /// A complex eigenvalue with positive real part: flutter.
    Flutter,
}

/// The stability of the modes and their largest growth rate. A growth rate
/// counts above `growth_tolerance` times the largest eigenvalue magnitude
/// (at least `scale`); a growing real mode is divergence, a growing
/// oscillating one flutter; otherwise `singular` (a zero stiffness
/// eigenvalue) is marginal and a negative stiffness eigenvalue is
/// gyroscopically stabilized.
fn classify(
    modes: &[Mode],
    scale: f64,
    options: &EigenOptions,
    singular: bool,
    negative_stiffness_count: usize,
) -> (Stability, f64) {
    let smax = modes
        .iter()
        .map(|m| m.eigenvalue.norm())
        .fold(scale, f64::max);
    let growth_rate = modes
        .iter()
        .map(|m| m.growth_rate)
        .fold(f64::NEG_INFINITY, f64::max);
    let gtol = options.growth_tolerance * smax.max(f64::MIN_POSITIVE);
    let stability = if growth_rate > gtol {
        let worst = modes
            .iter()
            .max_by(|a, b| a.growth_rate.total_cmp(&b.growth_rate))
            .map_or(0.0, |m| m.frequency);
        if worst <= gtol {
            Stability::Divergence
        } else {
            Stability::Flutter
        }
    } else if singular {
        Stability::Marginal
    } else if negative_stiffness_count > 0 {
        Stability::GyroscopicallyStabilized
    } else {
        Stability::Stable
    };
    (stability, growth_rate)
}

impl Stability {
    /// Whether free vibration stays bounded (stable or gyroscopically
    /// stabilized).
    #[must_use]
    pub fn is_bounded(self) -> bool {
        matches!(
            self,
            Stability::Stable | Stability::GyroscopicallyStabilized
        )
    }

    /// Lower-case label (`stable`, `gyroscopically stabilized`, `marginal`,
    /// `divergence`, `flutter`).
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Stability::Stable => "stable",
            Stability::GyroscopicallyStabilized => "gyroscopically stabilized",
            Stability::Marginal => "marginal",
            Stability::Divergence => "divergence",
            Stability::Flutter => "flutter",
        }
    }
}

/// One eigen-solution `q = shape e^{s t}` (with its complex conjugate).
#[derive(Clone, Debug, PartialEq)]
pub struct Mode {
    /// The eigenvalue `s` (rad/s), with `Im s >= 0`.
    pub eigenvalue: Complex<f64>,
    /// Natural (damped) frequency `|Im s|`, rad/s; 0 for a divergent or
    /// rigid-body mode.
    pub frequency: f64,
    /// `Re s`, 1/s: positive means growth.
    pub growth_rate: f64,
    /// The mode shape in the full coordinate vector `q` (empty if
    /// [`EigenOptions::shapes`] is off). Symmetric solver: real and mass normalized
    /// (`v^T M v = 1`). Companion solver: complex, scaled so that its
    /// largest component is `1` (real).
    pub shape: DVector<Complex<f64>>,
    /// Per field (in layout order): the fraction of `shape^H M shape` that
    /// the field's diagonal mass block carries (sums to 1 for the
    /// block-diagonal masses of the shipped models).
    pub field_fractions: Vec<(String, f64)>,
}

impl Mode {
    /// The field with the largest [`Mode::field_fractions`] entry.
    #[must_use]
    pub fn dominant_field(&self) -> &str {
        self.field_fractions
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map_or("", |(f, _)| f.as_str())
    }

    /// The coefficients of one field's modes in the shape (`None` if the
    /// field has no coordinates or [`EigenOptions::shapes`] is off).
    #[must_use]
    pub fn field_shape(
        &self,
        layout: &[CoordinateBlock],
        field: &str,
    ) -> Option<Vec<Complex<f64>>> {
        let b = layout.iter().find(|b| b.field == field)?;
        if self.shape.len() < b.offset + b.count {
            return None;
        }
        Some(self.shape.rows(b.offset, b.count).iter().copied().collect())
    }
}

/// The result of one eigen-analysis.
#[derive(Clone, Debug, PartialEq)]
pub struct Analysis {
    /// The modes, one per conjugate pair (and one per `+-sigma` real pair),
    /// sorted by frequency (divergent and rigid-body modes, frequency 0,
    /// first, largest growth first).
    pub modes: Vec<Mode>,
    /// The verdict.
    pub stability: Stability,
    /// `max Re s` over all eigenvalues (round-off size when stable).
    pub growth_rate: f64,
    /// Smallest eigenvalue of the symmetric part of `K_eff` relative to `M`
    /// (`L^-1 K_s L^-T`), rad^2/s^2; negative means negative effective
    /// stiffness.
    pub min_stiffness_eigenvalue: f64,
    /// How many of those eigenvalues are negative (beyond tolerance).
    pub negative_stiffness_count: usize,
    /// The solver used.
    pub method: EigenMethod,
    /// Where each field's coordinates sit in `q` (for [`Mode::field_shape`]).
    pub layout: Vec<CoordinateBlock>,
}

impl Analysis {
    /// The natural frequencies (rad/s) in [`Analysis::modes`] order.
    #[must_use]
    pub fn frequencies(&self) -> Vec<f64> {
        self.modes.iter().map(|m| m.frequency).collect()
    }

    /// The frequencies of the modes dominated by `field`, ascending.
    #[must_use]
    pub fn frequencies_of(&self, field: &str) -> Vec<f64> {
        self.modes
            .iter()
            .filter(|m| m.dominant_field() == field)
            .map(|m| m.frequency)
            .collect()
    }

    /// The frequencies divided by `scale` (for example
    /// [`characteristic_frequency`]): dimensionless `omega sqrt(rho L^4/EI)`.
    #[must_use]
    pub fn dimensionless(&self, scale: f64) -> Vec<f64> {
        self.modes.iter().map(|m| m.frequency / scale).collect()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    Mass,
    Gyroscopic,
    Stiffness,
    Forcing,
}

struct PlacedTerm {
    slot: Slot,
    row: usize,
    col: usize,
    matrix: DMatrix<f64>,
    motion: crate::ir::MotionPoly,
}

/// A derived system assembled once (all spatial kernels evaluated), ready to
/// be linearized about any steady motion.
pub struct SteadyModel {
    layout: Vec<CoordinateBlock>,
    n: usize,
    terms: Vec<PlacedTerm>,
    mass: DMatrix<f64>,
    chol: Cholesky<f64, Dyn>,
    signals: Vec<String>,
    constants: BTreeMap<String, f64>,
}

impl std::fmt::Debug for SteadyModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SteadyModel")
            .field("layout", &self.layout)
            .field("terms", &self.terms.len())
            .finish()
    }
}

impl SteadyModel {
    /// Assemble `system` with `params` (constants, mode counts, families,
    /// quadrature); the motion is supplied later, per analysis.
    ///
    /// # Errors
    /// Assembly failures ([`GenericError`]), no coordinates, or a mass
    /// matrix that is not symmetric positive definite.
    pub fn new(system: &DerivedSystem, params: &Parameters) -> Result<SteadyModel, FrequencyError> {
        let sys = GenericSystem::new(system, params, Frozen::default())?;
        SteadyModel::from_system(&sys, params.constants.clone())
    }

    /// The same, from an already assembled generic system (its terms and
    /// layout; its own motion is ignored). `constants` are only used by
    /// [`SteadyModel::characteristic_frequency`].
    ///
    /// # Errors
    /// As [`SteadyModel::new`].
    pub fn from_system<M: MotionSource>(
        sys: &GenericSystem<M>,
        constants: BTreeMap<String, f64>,
    ) -> Result<SteadyModel, FrequencyError> {
        let products = sys.product_terms();
        if let Some(first) = products.first() {
            return Err(FrequencyError::Nonlinear {
                order: products.iter().map(|p| p.factors.len()).max().unwrap_or(1),
                equation: first.equation,
                term: first.term,
                degree: first.factors.len(),
            });
        }
        SteadyModel::from_parts(
            sys.coordinate_layout().to_vec(),
            sys.term_matrices(),
            sys.damping_matrix(),
            sys.signals().to_vec(),
            constants,
        )
    }

    /// `damping`: the modal damping of [`Parameters::damping_ratios`] (not a
    /// term of the derived system, so it is placed here as a constant
    /// velocity term).
    fn from_parts(
        layout: Vec<CoordinateBlock>,
        terms: &[TermMatrix],
        damping: &DMatrix<f64>,
        signals: Vec<String>,
        constants: BTreeMap<String, f64>,
    ) -> Result<SteadyModel, FrequencyError> {
        let n: usize = layout.iter().map(|b| b.count).sum();
        if n == 0 {
            return Err(FrequencyError::NoCoordinates);
        }
        let offset = |name: &str| layout.iter().find(|b| b.field == name).map(|b| b.offset);
        let mut placed = Vec::with_capacity(terms.len());
        for tm in terms {
            let Some(row) = offset(&tm.row_field) else {
                continue;
            };
            let (slot, col) = match &tm.coordinate {
                None => (Slot::Forcing, 0),
                Some(c) => {
                    let Some(col) = offset(&c.field) else {
                        continue;
                    };
                    let slot = match c.order {
                        0 => Slot::Stiffness,
                        1 => Slot::Gyroscopic,
                        2 => Slot::Mass,
                        order => {
                            return Err(FrequencyError::Assemble(
                                GenericError::InvalidCoordinateOrder {
                                    field: c.field.clone(),
                                    order,
                                },
                            ));
                        }
                    };
                    (slot, col)
                }
            };
            placed.push(PlacedTerm {
                slot,
                row,
                col,
                matrix: tm.matrix.clone(),
                motion: tm.motion.clone(),
            });
        }
        if damping.nrows() == n && damping.iter().any(|x| *x != 0.0) {
            placed.push(PlacedTerm {
                slot: Slot::Gyroscopic,
                row: 0,
                col: 0,
                matrix: damping.clone(),
                motion: crate::ir::MotionPoly {
                    terms: vec![crate::ir::MotionMonomial {
                        coeff: crate::ir::Rational::new(1, 1),
                        factors: Vec::new(),
                    }],
                },
            });
        }
        let mass = assemble_terms(&placed, n, Slot::Mass, &vec![[0.0; 2]; signals.len()]);
        let scale = mass.amax();
        let asymmetry = if scale > 0.0 {
            (&mass - mass.transpose()).amax() / scale
        } else {
            f64::INFINITY
        };
        if asymmetry.is_nan() || asymmetry > 1e-10 {
            return Err(FrequencyError::MassNotDefinite { asymmetry });
        }
        let chol = Cholesky::new(symmetric_part(&mass))
            .ok_or(FrequencyError::MassNotDefinite { asymmetry })?;
        Ok(SteadyModel {
            layout,
            n,
            terms: placed,
            mass,
            chol,
            signals,
            constants,
        })
    }

    fn assemble(&self, slot: Slot, values: &[[f64; 2]]) -> DMatrix<f64> {
        assemble_terms(&self.terms, self.n, slot, values)
    }

    /// `motion` in the system's signal order.
    fn values(&self, motion: &SteadyMotion) -> Result<Vec<[f64; 2]>, FrequencyError> {
        Ok(motion.bind(&self.signals)?.0)
    }

    /// The system's motion signals, in order ([`DerivedSystem::signals`]).
    #[must_use]
    pub fn signals(&self) -> &[String] {
        &self.signals
    }

    /// Number of coordinates.
    #[must_use]
    pub fn coordinate_count(&self) -> usize {
        self.n
    }

    /// Where each field's coordinates sit in `q`.
    #[must_use]
    pub fn layout(&self) -> &[CoordinateBlock] {
        &self.layout
    }

    /// `sqrt(EI / (rho L^4))` from the model's constants (see
    /// [`characteristic_frequency`]).
    #[must_use]
    pub fn characteristic_frequency(&self, ei: &str) -> Option<f64> {
        characteristic_frequency(&self.constants, ei)
    }

    /// The constant-coefficient matrices at the steady motion `motion`.
    ///
    /// # Errors
    /// [`FrequencyError::UnknownSignal`] if `motion` names a signal the
    /// system lacks.
    pub fn linearize(&self, motion: &SteadyMotion) -> Result<Linearized, FrequencyError> {
        let v = self.values(motion)?;
        Ok(Linearized {
            mass: self.mass.clone(),
            gyroscopic: self.assemble(Slot::Gyroscopic, &v),
            stiffness: self.assemble(Slot::Stiffness, &v),
            forcing: self.assemble(Slot::Forcing, &v).column(0).into_owned(),
            layout: self.layout.clone(),
        })
    }

    /// `L^-1 A L^-T` for `M = L L^T`.
    fn reduce(&self, a: &DMatrix<f64>) -> DMatrix<f64> {
        let l = self.chol.l();
        let mut x = a.clone();
        // x = L^-1 A
        if !l.solve_lower_triangular_mut(&mut x) {
            x.fill(f64::NAN);
            return x;
        }
        // (L^-1 (L^-1 A)^T)^T = L^-1 A L^-T
        let mut y = x.transpose();
        if !l.solve_lower_triangular_mut(&mut y) {
            y.fill(f64::NAN);
        }
        y.transpose()
    }

    /// Eigenvalues (ascending) of `L^-1 K_s L^-T`, `K_s` the symmetric part
    /// of `K_eff` at `motion`: the squared natural frequencies when there is
    /// no gyroscopic coupling, and the definiteness test of the effective
    /// stiffness.
    ///
    /// # Errors
    /// The symmetric eigenvalue iteration failed (non-finite matrices), or
    /// `motion` names an unknown signal.
    pub fn stiffness_eigenvalues(&self, motion: &SteadyMotion) -> Result<Vec<f64>, FrequencyError> {
        let k = symmetric_part(&self.assemble(Slot::Stiffness, &self.values(motion)?));
        let kt = symmetric_part(&self.reduce(&k));
        let eig = symmetric_eigen(kt)?;
        let mut v: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        Ok(v)
    }

    /// Natural frequencies, mode shapes and stability at the steady motion
    /// `motion` (see the module documentation).
    ///
    /// # Errors
    /// An eigenvalue iteration failed (non-finite matrices), or `motion`
    /// names an unknown signal.
    pub fn analyze(
        &self,
        motion: &SteadyMotion,
        options: &EigenOptions,
    ) -> Result<Analysis, FrequencyError> {
        let lin = self.linearize(motion)?;
        let ks = symmetric_part(&lin.stiffness);
        let kt_full = self.reduce(&lin.stiffness);
        let kt_sym = symmetric_part(&self.reduce(&ks));
        let gt = self.reduce(&lin.gyroscopic);
        let kscale = kt_full.amax().max(f64::MIN_POSITIVE);
        let k_asym = (&kt_full - kt_full.transpose()).amax() / kscale;
        let g_small = gt.amax() <= options.gyroscopic_tolerance * kscale.sqrt();

        let stiff = symmetric_eigen(kt_sym)?;
        let lam_max = stiff.eigenvalues.amax();
        let lam_tol = options.stiffness_tolerance * lam_max.max(f64::MIN_POSITIVE);
        let min_stiffness_eigenvalue = stiff.eigenvalues.min();
        let negative_stiffness_count = stiff.eigenvalues.iter().filter(|&&l| l < -lam_tol).count();
        let singular = stiff.eigenvalues.iter().any(|l| l.abs() <= lam_tol);

        let (mut modes, method) = if g_small && k_asym <= 1e-12 {
            (
                self.symmetric_modes(&stiff, lam_tol, options),
                EigenMethod::Symmetric,
            )
        } else {
            (
                self.companion_modes(&kt_full, &gt, options)?,
                EigenMethod::Companion,
            )
        };
        modes.sort_by(|a, b| {
            a.frequency
                .total_cmp(&b.frequency)
                .then(b.growth_rate.total_cmp(&a.growth_rate))
        });
        let (stability, growth_rate) =
            classify(&modes, 0.0, options, singular, negative_stiffness_count);
        Ok(Analysis {
            modes,
            stability,
            growth_rate,
            min_stiffness_eigenvalue,
            negative_stiffness_count,
            method,
            layout: self.layout.clone(),
        })
    }

    fn fractions(&self, shape: &DVector<Complex<f64>>) -> Vec<(String, f64)> {
        let mut parts: Vec<(String, f64)> = self
            .layout
            .iter()
            .map(|b| {
                let v = shape.rows(b.offset, b.count);
                let m = self.mass.view((b.offset, b.offset), (b.count, b.count));
                let mut e = 0.0;
                for i in 0..b.count {
                    for j in 0..b.count {
                        e += (v[i].conj() * v[j]).re * m[(i, j)];
                    }
                }
                (b.field.clone(), e.max(0.0))
            })
            .collect();
        let total: f64 = parts.iter().map(|p| p.1).sum();
        if total > 0.0 {
            for p in &mut parts {
                p.1 /= total;
            }
        }
        parts
    }

    fn symmetric_modes(
        &self,
        eig: &SymmetricEigen<f64, Dyn>,
        lam_tol: f64,
        options: &EigenOptions,
    ) -> Vec<Mode> {
        let l = self.chol.l();
        (0..eig.eigenvalues.len())
            .map(|k| {
                let lam = eig.eigenvalues[k];
                let (s, frequency, growth_rate) = if lam > lam_tol {
                    let w = lam.sqrt();
                    (Complex::new(0.0, w), w, 0.0)
                } else if lam < -lam_tol {
                    let g = (-lam).sqrt();
                    (Complex::new(g, 0.0), 0.0, g)
                } else {
                    (Complex::new(0.0, 0.0), 0.0, 0.0)
                };
                let (shape, field_fractions) = {
                    // v = L^-T y, mass normalized since y is unit.
                    let mut v = eig.eigenvectors.column(k).into_owned();
                    let lt = l.transpose();
                    if !lt.solve_upper_triangular_mut(&mut v) {
                        v.fill(f64::NAN);
                    }
                    // Sign: largest component positive.
                    let imax = v.iamax();
                    if v[imax] < 0.0 {
                        v.neg_mut();
                    }
                    let c = v.map(|x| Complex::new(x, 0.0));
                    let f = self.fractions(&c);
                    (if options.shapes { c } else { DVector::zeros(0) }, f)
                };
                Mode {
                    eigenvalue: s,
                    frequency,
                    growth_rate,
                    shape,
                    field_fractions,
                }
            })
            .collect()
    }

    fn companion_modes(
        &self,
        kt: &DMatrix<f64>,
        gt: &DMatrix<f64>,
        options: &EigenOptions,
    ) -> Result<Vec<Mode>, FrequencyError> {
        let n = self.n;
        let c = kt.amax().sqrt().max(1.0);
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for i in 0..n {
            a[(i, n + i)] = c;
        }
        a.view_mut((n, 0), (n, n)).copy_from(&(kt * (-1.0 / c)));
        a.view_mut((n, n), (n, n)).copy_from(&(-gt));
        if a.iter().any(|x| !x.is_finite()) {
            return Err(FrequencyError::NotConverged { what: "companion" });
        }
        let schur = a
            .try_schur(f64::EPSILON, 10_000)
            .ok_or(FrequencyError::NotConverged { what: "companion" })?;
        let eigs = schur.complex_eigenvalues();
        let smax = eigs.iter().map(|s| s.norm()).fold(0.0, f64::max);
        let im_tol = 1e-10 * smax.max(f64::MIN_POSITIVE);
        let mut keep: Vec<Complex<f64>> = Vec::with_capacity(n);
        let mut reals: Vec<f64> = Vec::new();
        for s in eigs.iter() {
            if s.im > im_tol {
                keep.push(*s);
            } else if s.im.abs() <= im_tol {
                reals.push(s.re);
            }
        }
        // Real eigenvalues of a (nearly) conservative system come in +-sigma
        // pairs: keep the larger half (the growing one of each pair).
        reals.sort_by(|x, y| y.total_cmp(x));
        let n_real = reals.len().div_ceil(2);
        keep.extend(reals.iter().take(n_real).map(|&r| Complex::new(r, 0.0)));

        let l = self.chol.l();
        let lt = l.transpose();
        let kc = kt.map(|x| Complex::new(x, 0.0));
        let gc = gt.map(|x| Complex::new(x, 0.0));
        let mut modes = Vec::with_capacity(keep.len());
        for (idx, s0) in keep.into_iter().enumerate() {
            let (s, y) = refine(&kc, &gc, s0, smax, idx);
            let (shape, field_fractions) = {
                // q = L^-T y (complex: real and imaginary parts separately).
                let mut re = y.map(|z| z.re);
                let mut im = y.map(|z| z.im);
                let ok = lt.solve_upper_triangular_mut(&mut re)
                    && lt.solve_upper_triangular_mut(&mut im);
                let mut q = DVector::from_fn(n, |i, _| Complex::new(re[i], im[i]));
                if !ok {
                    q.fill(Complex::new(f64::NAN, f64::NAN));
                }
                let imax = (0..n)
                    .max_by(|&i, &j| q[i].norm().total_cmp(&q[j].norm()))
                    .unwrap_or(0);
                let p = q[imax];
                if p.norm() > 0.0 {
                    q /= p;
                }
                let f = self.fractions(&q);
                (if options.shapes { q } else { DVector::zeros(0) }, f)
            };
            modes.push(Mode {
                eigenvalue: s,
                frequency: s.im.abs(),
                growth_rate: s.re,
                shape,
                field_fractions,
            });
        }
        Ok(modes)
    }

    /// The smallest `p` between 0 and `limit` (either sign) at which the
    /// effective stiffness of the steady motion `family(p)` stops being
    /// positive definite: the smallest eigenvalue of `L^-1 K_s(p) L^-T`
    /// reaches zero. Found by a scan of `samples` equal steps, then
    /// bisection to relative precision `1e-14`. `Ok(None)` if it stays
    /// positive definite over the whole range (or is not positive definite at 0).
    ///
    /// # Errors
    /// An eigenvalue iteration failed, or `samples == 0`.
    pub fn critical_parameter(
        &self,
        family: impl Fn(f64) -> SteadyMotion,
        limit: f64,
        samples: usize,
    ) -> Result<Option<f64>, FrequencyError> {
        if samples == 0 || !limit.is_finite() {
            return Err(FrequencyError::InvalidInput(format!(
                "critical_parameter: need samples > 0 and a finite limit (got {samples}, {limit})"
            )));
        }
        let f = |p: f64| -> Result<f64, FrequencyError> {
            Ok(self.stiffness_eigenvalues(&family(p))?[0])
        };
        if f(0.0)? <= 0.0 {
            return Ok(None);
        }
        let mut lo = 0.0;
        let mut hi = None;
        for k in 1..=samples {
            let p = limit * k as f64 / samples as f64;
            if f(p)? <= 0.0 {
                hi = Some(p);
                break;
            }
            lo = p;
        }
        let Some(mut hi) = hi else {
            return Ok(None);
        };
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if (hi - lo).abs() <= 1e-14 * hi.abs() || mid == lo || mid == hi {
                break;
            }
            if f(mid)? <= 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Ok(Some(0.5 * (lo + hi)))
    }

    /// The spin rate (rad/s, `0 < w <= max_rate`), the value of the
    /// angular-velocity signal `signal` (e.g. `w3` for a spin about `a3`),
    /// at which the effective stiffness first loses definiteness: for the
    /// classical linear model spinning about an axis normal to the beam, the
    /// first bending frequency in the plane of rotation (in dimensionless
    /// form `gamma = 3.516`); beyond it a single negative stiffness
    /// eigenvalue makes the motion divergent. `Ok(None)` if there is none up
    /// to `max_rate` (the hybrid model stiffens instead).
    ///
    /// # Errors
    /// As [`SteadyModel::critical_parameter`]; an unknown signal.
    pub fn critical_spin_speed(
        &self,
        signal: &str,
        max_rate: f64,
    ) -> Result<Option<f64>, FrequencyError> {
        signal_index(&self.signals, signal)?;
        self.critical_parameter(|w| SteadyMotion::spin(signal, w), max_rate, 256)
    }

    /// The constant base acceleration (m/s^2, between 0 and `limit`, either
    /// sign), the rate of the base-velocity signal `signal` (e.g. `v1` for
    /// an acceleration along `a1`), at which the beam buckles under its own
    /// distributed inertia load: the effective stiffness loses definiteness,
    /// the first frequency goes to zero. For the hybrid model and `v1` a
    /// positive acceleration (the base pushing the beam along its own axis)
    /// compresses it; a uniform cantilever buckles at
    /// `rho a L^3 / EI = 7.837`. `Ok(None)` if nothing buckles up to `limit`
    /// (the classical linear model never does: its stiffness ignores the
    /// axial load).
    ///
    /// # Errors
    /// As [`SteadyModel::critical_parameter`]; an unknown signal.
    pub fn buckling_acceleration(
        &self,
        signal: &str,
        limit: f64,
    ) -> Result<Option<f64>, FrequencyError> {
        signal_index(&self.signals, signal)?;
        self.critical_parameter(|a| SteadyMotion::acceleration(signal, a), limit, 256)
    }

    /// [`SteadyModel::analyze`] at each parameter value of a family of
    /// steady motions: the data of a Campbell diagram.
    ///
    /// # Errors
    /// As [`SteadyModel::analyze`].
    pub fn campbell(
        &self,
        parameters: &[f64],
        family: impl Fn(f64) -> SteadyMotion,
        options: &EigenOptions,
    ) -> Result<Vec<Analysis>, FrequencyError> {
        parameters
            .iter()
            .map(|&p| self.analyze(&family(p), options))
            .collect()
    }
}

fn assemble_terms(terms: &[PlacedTerm], n: usize, slot: Slot, values: &[[f64; 2]]) -> DMatrix<f64> {
    let cols = if slot == Slot::Forcing { 1 } else { n };
    let mut out = DMatrix::zeros(n, cols);
    for t in terms.iter().filter(|t| t.slot == slot) {
        let f = t.motion.eval(values);
        if f == 0.0 {
            continue;
        }
        let mut block = out.view_mut((t.row, t.col), t.matrix.shape());
        block += &t.matrix * f;
    }
    out
}

fn symmetric_eigen(m: DMatrix<f64>) -> Result<SymmetricEigen<f64, Dyn>, FrequencyError> {
    if m.iter().any(|x| !x.is_finite()) {
        return Err(FrequencyError::NotConverged { what: "symmetric" });
    }
    SymmetricEigen::try_new(m, f64::EPSILON, 10_000)
        .ok_or(FrequencyError::NotConverged { what: "symmetric" })
}

/// `s^2 I + s G + K` with the shift perturbed by `1e-14 scale` (so that its
/// factorization is nonsingular at an exact eigenvalue; the perturbation
/// also perturbs the null vector of the *quadratic* pencil, by about its own
/// relative size, so it must stay tiny), or its adjoint.
fn shifted_pencil(
    k: &DMatrix<Complex<f64>>,
    g: &DMatrix<Complex<f64>>,
    s: Complex<f64>,
    scale: f64,
    adjoint: bool,
) -> DMatrix<Complex<f64>> {
    let shift = s + Complex::new(1e-14, 1e-14) * scale.max(1.0);
    let mut q = k + g * shift;
    for i in 0..q.nrows() {
        q[(i, i)] += shift * shift;
    }
    if adjoint { q.adjoint() } else { q }
}

/// A unit null vector of `matrix` (nearly singular) by three steps of
/// inverse iteration from a start vector that depends on `seed` (distinct
/// seeds give distinct vectors in a multiple eigenvalue's eigenspace).
fn null_vector(matrix: DMatrix<Complex<f64>>, seed: usize) -> DVector<Complex<f64>> {
    let n = matrix.nrows();
    let lu = matrix.lu();
    let mut x = DVector::from_fn(n, |i, _| {
        let t = ((i + 1) * (seed + 3)) as f64;
        Complex::new(1.0 + 0.5 * (0.7 * t).sin(), 0.3 * (1.3 * t).cos())
    });
    for _ in 0..3 {
        match lu.solve(&x) {
            Some(y) => {
                let nrm = y.norm();
                if !(nrm.is_finite() && nrm > 0.0) {
                    break;
                }
                x = y.unscale(nrm);
            }
            None => break,
        }
    }
    x
}

/// Refine an eigenvalue `s` of `s^2 I + s G + K` (from the Schur form) and
/// find its right eigenvector: inverse iteration for the right and left
/// vectors `v`, `u`, then `s` := the root nearest `s` of the two-sided
/// quadratic Rayleigh quotient `u^H v s^2 + u^H G v s + u^H K v = 0`
/// (structure preserving: for `K` symmetric and `G` skew, `u = v` and the
/// roots of an imaginary `s` stay imaginary). Two rounds; a step larger
/// than `1e-6 |s|` is refused (another eigenvalue's basin).
fn refine(
    k: &DMatrix<Complex<f64>>,
    g: &DMatrix<Complex<f64>>,
    s0: Complex<f64>,
    scale: f64,
    seed: usize,
) -> (Complex<f64>, DVector<Complex<f64>>) {
    let mut s = s0;
    let mut v = null_vector(shifted_pencil(k, g, s, scale, false), seed);
    for _ in 0..2 {
        let u = null_vector(shifted_pencil(k, g, s, scale, true), seed);
        let a = u.dotc(&v);
        let b = u.dotc(&(g * &v));
        let c = u.dotc(&(k * &v));
        if a.norm() == 0.0 {
            break;
        }
        let disc = (b * b - a * c * 4.0).sqrt();
        let r1 = (-b + disc) / (a * 2.0);
        let r2 = (-b - disc) / (a * 2.0);
        let next = if (r1 - s).norm() <= (r2 - s).norm() {
            r1
        } else {
            r2
        };
        if !(next.re.is_finite() && next.im.is_finite())
            || (next - s0).norm() > 1e-6 * s0.norm().max(1e-300) + 1e-12 * scale
        {
            break;
        }
        s = next;
        v = null_vector(shifted_pencil(k, g, s, scale, false), seed);
    }
    (s, v)
}

// ---- Free speeds: the steady torque-free spin --------------------------------

/// A motion source whose frozen values can be reset between analyses (the
/// prescribed signals of a [`FreeSteadyModel`]).
#[derive(Debug, Default)]
struct Adjustable(std::sync::RwLock<Vec<[f64; 2]>>);

impl Adjustable {
    fn set(&self, values: Vec<[f64; 2]>) {
        match self.0.write() {
            Ok(mut g) => *g = values,
            Err(poisoned) => *poisoned.into_inner() = values,
        }
    }
}

impl MotionSource for Adjustable {
    fn fill(&self, _t: f64, values: &mut [[f64; 2]]) {
        let g = match self.0.read() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        for (k, slot) in values.iter_mut().enumerate() {
            *slot = g.get(k).copied().unwrap_or_default();
        }
    }
}

/// The steady state of a [`FreeSteadyModel`] at one steady motion.
#[derive(Clone, Debug, PartialEq)]
pub struct SteadyState {
    /// The state `y* = [q*; 0]`: the elastic equilibrium `q*`, the free
    /// angles 0 (nothing depends on them), the elastic rates 0, each free
    /// speed at its steady value.
    pub state: DVector<f64>,
    /// `max |qdd|` of the elastic coordinates left at `y*` (Newton's
    /// residual).
    pub elastic_residual: f64,
    /// `max |dw/dt|` of the free speeds at `y*`: zero (to round-off) when
    /// the steady spin is torque-free, i.e. the free speeds' equations hold.
    pub free_residual: f64,
    /// A reference acceleration for both residuals: `max |A| max(|y*|, 1)`
    /// with `A` the Jacobian at `y*`.
    pub scale: f64,
    /// Newton iterations used.
    pub iterations: usize,
}

/// A system with free rigid speeds (a hub of finite inertia), linearized
/// about its steady torque-free motion: the free speeds held at constant
/// values, the inputs zero, the other signals frozen as a [`SteadyMotion`]
/// gives them.
///
/// # Steady state
///
/// [`FreeSteadyModel::steady_state`]: each free speed at its value in the
/// motion (a spin `w3 = Omega` is [`SteadyMotion::spin`]`("w3", Omega)`:
/// the free speed's *value*; a free speed's rate must be zero), `qdot = 0`,
/// the free angles 0 (their value is irrelevant: nothing depends on an
/// angle), and `q*` the static equilibrium of the elastic coordinates under
/// the centrifugal (and base-acceleration) load, by Newton's method on the
/// elastic accelerations of the generic right-hand side with its analytic
/// Jacobian (at order 1 the equations are linear in `q`, `K(Omega) q* =
/// f(Omega)`, one step; the stretch `s*` is nonzero). The free speeds'
/// equations then hold by themselves (the steady spin is torque-free: the
/// partial velocity `a3 x p` of every point `p` is normal to its
/// centripetal acceleration `-Omega^2 p`, term by term in `q`), which is
/// checked ([`FrequencyError::NotSteady`] otherwise).
///
/// # Linearization
///
/// The Jacobian of the right-hand side at `y*` (elastic coordinates, free
/// angles, their rates and the free speeds). A free angle's column is zero
/// (nothing depends on it): it is dropped with its row (`angle' = speed`),
/// leaving the system in `[q_elastic, qdot_elastic, w]`. That system has one
/// zero eigenvalue per free speed (a change of the speed is a neighbouring
/// steady spin: the conserved angular momentum), which with the dropped
/// angle makes the double zero eigenvalue of the *rigid-body mode*. The
/// perturbed speed couples with the in-plane bending (`u2`) modes through
/// the hub equation (at rest with a light hub: the pinned-free beam).
///
/// [`FreeSteadyModel::analyze`] reports each free speed's rigid mode as one
/// [`Mode`] with eigenvalue 0, frequency 0 and the single field fraction
/// `(speed name, 1)` (so its [`Mode::dominant_field`] is the speed, `w3`),
/// first; the elastic modes follow as the eigenvalues of the remaining
/// first-order system (balanced, real Schur form; shapes by inverse
/// iteration), with their field fractions over the elastic fields. The
/// rigid modes do not make the verdict [`Stability::Marginal`]: they are
/// neutral drifts of the angle. The stiffness eigenvalues of the
/// [`Analysis`] are those of the elastic block of `K_eff = -M(y*) A_qq`.
pub struct FreeSteadyModel {
    sys: GenericSystem<std::sync::Arc<Adjustable>>,
    motion: std::sync::Arc<Adjustable>,
    layout: Vec<CoordinateBlock>,
    free: Vec<crate::generic::FreeCoordinate>,
    /// Elastic coordinates.
    ne: usize,
    /// All coordinates (elastic plus free angles).
    n: usize,
    signals: Vec<String>,
    constants: BTreeMap<String, f64>,
}

impl MotionSource for std::sync::Arc<Adjustable> {
    fn fill(&self, t: f64, values: &mut [[f64; 2]]) {
        self.as_ref().fill(t, values);
    }
}

impl std::fmt::Debug for FreeSteadyModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FreeSteadyModel")
            .field("layout", &self.layout)
            .field("free", &self.free)
            .finish_non_exhaustive()
    }
}

impl FreeSteadyModel {
    /// Assemble `system` (which may have free speeds and products of state
    /// variables) with `params`.
    ///
    /// # Errors
    /// Assembly failures, or no elastic coordinates.
    pub fn new(
        system: &DerivedSystem,
        params: &Parameters,
    ) -> Result<FreeSteadyModel, FrequencyError> {
        let motion = std::sync::Arc::new(Adjustable::default());
        let sys = GenericSystem::new(system, params, motion.clone())?;
        let layout = sys.coordinate_layout().to_vec();
        let ne: usize = layout.iter().map(|b| b.count).sum();
        if ne == 0 {
            return Err(FrequencyError::NoCoordinates);
        }
        Ok(FreeSteadyModel {
            free: sys.free_coordinates().to_vec(),
            n: sys.coordinate_count(),
            signals: sys.signals().to_vec(),
            layout,
            ne,
            sys,
            motion,
            constants: params.constants.clone(),
        })
    }

    /// The assembled generic system (its motion is the last analyzed one).
    #[must_use]
    pub fn system(&self) -> &GenericSystem<impl MotionSource> {
        &self.sys
    }

    /// The free speeds' angles (speed, angle, index in `q`).
    #[must_use]
    pub fn free_coordinates(&self) -> &[crate::generic::FreeCoordinate] {
        &self.free
    }

    /// Number of elastic coordinates.
    #[must_use]
    pub fn elastic_count(&self) -> usize {
        self.ne
    }

    /// Where each elastic field's coordinates sit in `q`.
    #[must_use]
    pub fn layout(&self) -> &[CoordinateBlock] {
        &self.layout
    }

    /// `sqrt(EI / (rho L^4))` from the model's constants.
    #[must_use]
    pub fn characteristic_frequency(&self, ei: &str) -> Option<f64> {
        characteristic_frequency(&self.constants, ei)
    }

    fn jacobian(&self, y: &DVector<f64>) -> DMatrix<f64> {
        use crate::system::FirstOrderSystem;
        let mut jac = DMatrix::zeros(2 * self.n, 2 * self.n);
        self.sys.jacobian_at_inplace(0.0, y, &mut jac);
        jac
    }

    fn rhs(&self, y: &DVector<f64>) -> DVector<f64> {
        use crate::system::FirstOrderSystem;
        let mut dy = DVector::zeros(2 * self.n);
        self.sys.rhs_inplace(0.0, y, &mut dy);
        dy
    }

    /// Freeze `motion` (prescribed signals) in the system; the free speeds'
    /// values go into the returned state.
    fn bind(&self, motion: &SteadyMotion) -> Result<DVector<f64>, FrequencyError> {
        let values = motion.bind(&self.signals)?.0;
        let mut y = DVector::zeros(2 * self.n);
        for f in &self.free {
            let [value, rate] = motion.get(&f.speed);
            if rate != 0.0 {
                return Err(FrequencyError::InvalidInput(format!(
                    "the free speed `{}` is a state of the system: a steady motion holds it at a value, its rate must be 0 (got {rate})",
                    f.speed
                )));
            }
            y[self.n + f.index] = value;
        }
        self.motion.set(values);
        Ok(y)
    }

    /// The steady state at `motion` (see the type's documentation).
    ///
    /// # Errors
    /// An unknown signal, a free speed given a rate, a singular elastic
    /// stiffness (no unique equilibrium: a critical speed), or Newton's
    /// method not converging.
    pub fn steady_state(&self, motion: &SteadyMotion) -> Result<SteadyState, FrequencyError> {
        let mut y = self.bind(motion)?;
        let (n, ne) = (self.n, self.ne);
        let mut iterations = 0;
        let mut converged = false;
        for it in 1..=50 {
            iterations = it;
            let dy = self.rhs(&y);
            let r = dy.rows(n, ne).into_owned();
            let jac = self.jacobian(&y);
            let sub = jac.view((n, 0), (ne, ne)).into_owned();
            let step = sub
                .lu()
                .solve(&r)
                .filter(|s| s.iter().all(|x| x.is_finite()))
                .ok_or_else(|| {
                    FrequencyError::InvalidInput(
                        "the elastic stiffness is singular at this steady motion (a critical speed?): no unique equilibrium".into(),
                    )
                })?;
            let qn = y.rows(0, ne).amax();
            for i in 0..ne {
                y[i] -= step[i];
            }
            if step.amax() <= 1e-14 * qn.max(f64::MIN_POSITIVE) || step.amax() == 0.0 {
                converged = true;
                break;
            }
        }
        let dy = self.rhs(&y);
        let jac = self.jacobian(&y);
        let scale = jac.amax() * y.amax().max(1.0);
        let elastic_residual = dy.rows(n, ne).amax();
        let free_residual = dy.rows(n + ne, n - ne).amax();
        if !converged && elastic_residual > 1e-10 * scale {
            return Err(FrequencyError::NotConverged {
                what: "equilibrium",
            });
        }
        Ok(SteadyState {
            state: y,
            elastic_residual,
            free_residual,
            scale,
            iterations,
        })
    }

    /// Natural frequencies about the steady state at `motion`, the rigid
    /// modes first (see the type's documentation).
    ///
    /// # Errors
    /// As [`FreeSteadyModel::steady_state`]; [`FrequencyError::NotSteady`]
    /// if the free speeds' equations do not hold there; an eigenvalue
    /// iteration failed.
    pub fn analyze(
        &self,
        motion: &SteadyMotion,
        options: &EigenOptions,
    ) -> Result<Analysis, FrequencyError> {
        let steady = self.steady_state(motion)?;
        if steady.free_residual.is_nan() || steady.free_residual > 1e-9 * steady.scale {
            return Err(FrequencyError::NotSteady {
                residual: steady.free_residual,
                scale: steady.scale,
            });
        }
        let (n, ne) = (self.n, self.ne);
        let nf = n - ne;
        let y = &steady.state;
        let jac = self.jacobian(y);
        // Kept state components: elastic q, elastic qdot, free speeds.
        let keep: Vec<usize> = (0..ne).chain(n..2 * n).collect();
        let m = keep.len();
        let a_full = DMatrix::from_fn(m, m, |i, j| jac[(keep[i], keep[j])]);
        // Balance: velocities scaled by c.
        let c = a_full.view((ne, 0), (m - ne, ne)).amax().sqrt().max(1.0);
        let mut a = a_full.clone();
        for i in 0..m {
            for j in 0..m {
                let (vi, vj) = (i >= ne, j >= ne);
                if !vi && vj {
                    a[(i, j)] *= c;
                } else if vi && !vj {
                    a[(i, j)] /= c;
                }
            }
        }
        if a.iter().any(|x| !x.is_finite()) {
            return Err(FrequencyError::NotConverged { what: "free-speed" });
        }
        let schur = a
            .clone()
            .try_schur(f64::EPSILON, 10_000)
            .ok_or(FrequencyError::NotConverged { what: "free-speed" })?;
        let mut eigs: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
        // The rigid modes: the nf eigenvalues nearest zero.
        eigs.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
        let rigid_size = eigs.iter().take(nf).map(|s| s.norm()).fold(0.0, f64::max);
        let rest = eigs.split_off(nf.min(eigs.len()));
        let smax = rest.iter().map(|s| s.norm()).fold(0.0, f64::max);
        let im_tol = 1e-10 * smax.max(f64::MIN_POSITIVE);
        let mut kept: Vec<Complex<f64>> = Vec::new();
        let mut reals: Vec<f64> = Vec::new();
        for s in &rest {
            if s.im > im_tol {
                kept.push(*s);
            } else if s.im.abs() <= im_tol {
                reals.push(s.re);
            }
        }
        reals.sort_by(|x, y| y.total_cmp(x));
        let n_real = reals.len().div_ceil(2);
        kept.extend(reals.iter().take(n_real).map(|&r| Complex::new(r, 0.0)));

        let mass = self.sys.mass_matrix_at(y);
        let mee = symmetric_part(&mass.view((0, 0), (ne, ne)).into_owned());
        let chol = Cholesky::new(mee.clone()).ok_or(FrequencyError::MassNotDefinite {
            asymmetry: (&mass - mass.transpose()).amax() / mass.amax().max(f64::MIN_POSITIVE),
        })?;
        let ac = a.map(|x| Complex::new(x, 0.0));
        let mut modes = Vec::with_capacity(kept.len() + nf);
        for f in &self.free {
            let mut shape = DVector::zeros(n);
            shape[f.index] = Complex::new(1.0, 0.0);
            modes.push(Mode {
                eigenvalue: Complex::new(0.0, 0.0),
                frequency: 0.0,
                growth_rate: 0.0,
                shape: if options.shapes {
                    shape
                } else {
                    DVector::zeros(0)
                },
                field_fractions: vec![(f.speed.clone(), 1.0)],
            });
        }
        for (idx, s) in kept.into_iter().enumerate() {
            let mut shifted = ac.clone();
            let shift = s + Complex::new(1e-14, 1e-14) * smax.max(1.0);
            for i in 0..m {
                shifted[(i, i)] -= shift;
            }
            let x = null_vector(shifted, idx);
            // q: elastic part as is; a free angle's amplitude is speed / s.
            let mut q = DVector::from_element(n, Complex::new(0.0, 0.0));
            for i in 0..ne {
                q[i] = x[i];
            }
            for f in &self.free {
                let w = x[ne + ne + (f.index - ne)] * c;
                q[f.index] = if s.norm() > 0.0 {
                    w / s
                } else {
                    Complex::new(0.0, 0.0)
                };
            }
            let imax = (0..ne)
                .max_by(|&i, &j| q[i].norm().total_cmp(&q[j].norm()))
                .unwrap_or(0);
            let p = q[imax];
            if p.norm() > 0.0 {
                q /= p;
            }
            let field_fractions = fractions_of(&self.layout, &mee, &q);
            modes.push(Mode {
                eigenvalue: s,
                frequency: s.im.abs(),
                growth_rate: s.re,
                shape: if options.shapes { q } else { DVector::zeros(0) },
                field_fractions,
            });
        }
        modes.sort_by(|a, b| {
            a.frequency
                .total_cmp(&b.frequency)
                .then(b.growth_rate.total_cmp(&a.growth_rate))
        });

        // Effective stiffness of the elastic block: K = -M A_qq.
        let aqq = jac.view((n, 0), (n, n)).into_owned();
        let k_eff = -(&mass * aqq);
        let kee = symmetric_part(&k_eff.view((0, 0), (ne, ne)).into_owned());
        let l = chol.l();
        let mut x = kee;
        let kt = if l.solve_lower_triangular_mut(&mut x) {
            let mut yt = x.transpose();
            if l.solve_lower_triangular_mut(&mut yt) {
                symmetric_part(&yt)
            } else {
                DMatrix::from_element(ne, ne, f64::NAN)
            }
        } else {
            DMatrix::from_element(ne, ne, f64::NAN)
        };
        let stiff = symmetric_eigen(kt)?;
        let lam_max = stiff.eigenvalues.amax();
        let lam_tol = options.stiffness_tolerance * lam_max.max(f64::MIN_POSITIVE);
        let min_stiffness_eigenvalue = stiff.eigenvalues.min();
        let negative_stiffness_count = stiff.eigenvalues.iter().filter(|&&l| l < -lam_tol).count();

        // The rigid mode's zero eigenvalue is expected, not marginal.
        let (stability, growth_rate) =
            classify(&modes, rigid_size, options, false, negative_stiffness_count);
        let mut layout = self.layout.clone();
        for f in &self.free {
            layout.push(CoordinateBlock {
                field: f.speed.clone(),
                offset: f.index,
                count: 1,
            });
        }
        Ok(Analysis {
            modes,
            stability,
            growth_rate,
            min_stiffness_eigenvalue,
            negative_stiffness_count,
            method: EigenMethod::Companion,
            layout,
        })
    }
}

/// Per elastic field: the fraction of `shape^H M_ee shape` on its diagonal
/// mass block.
fn fractions_of(
    layout: &[CoordinateBlock],
    mass: &DMatrix<f64>,
    shape: &DVector<Complex<f64>>,
) -> Vec<(String, f64)> {
    let mut parts: Vec<(String, f64)> = layout
        .iter()
        .map(|b| {
            let mut e = 0.0;
            for i in 0..b.count {
                for j in 0..b.count {
                    let (ii, jj) = (b.offset + i, b.offset + j);
                    e += (shape[ii].conj() * shape[jj]).re * mass[(ii, jj)];
                }
            }
            (b.field.clone(), e.max(0.0))
        })
        .collect();
    let total: f64 = parts.iter().map(|p| p.1).sum();
    if total > 0.0 {
        for p in &mut parts {
            p.1 /= total;
        }
    }
    parts
}
