//! The derived system: the term table that the generator (`kanegen`) derives
//! from a model description and that everything downstream consumes.
//!
//! This module is the contract between the build-time generator and the
//! run-time crate. It lives here, in the light part of the runtime (no
//! solver), so that the generator can depend on it without pulling in any
//! integrator, and so that the generic (dynamic-size) path can evaluate a
//! derived system read back from its JSON form.
//!
//! # Conventions
//!
//! One [`EquationFamily`] per deformation field `a` (the field whose
//! generalized speed `qdot_{a,i}` the Kane partial velocity is taken with
//! respect to); row index `i` runs over that field's modes. Every equation
//! reads
//!
//! ```text
//! sum_{terms t, kind != Forcing}  motion_t * sum_j kernel_t[i, j] * d^k q_{b_t, j}/dt^k
//!     = sum_{terms t, kind == Forcing} motion_t * kernel_t[i]
//! ```
//!
//! i.e. mass, gyroscopic and stiffness terms are stated on the left-hand side
//! exactly as they come out of `int rho (dvP/dqdot_i) . aP + dU/dq_i = 0`,
//! and forcing terms are the negated coordinate-free remainder moved to the
//! right.
//!
//! A [`Kernel`] is a spatial integral (or a point evaluation) whose integrand
//! is a weight polynomial in `x` and the model's constants (constants may
//! have negative powers: `x / L` is `x L^-1`) times a product of mode
//! functions (indexed `i` or `j`) and nested integrals `int_0^x`.
//!
//! The JSON form of [`DerivedSystem`] (serde, field names as below) is the
//! documented machine-readable schema of `kanegen audit --format json`.
//!
//! # Products of state variables (higher order, free rigid speeds)
//!
//! A linear (order-1) model's terms multiply at most one coordinate vector.
//! Two extensions put *products of state variables* into a term, and they
//! share one representation:
//!
//! - **Higher-order models** ([`DerivedSystem::order`] `K > 1`) keep terms of
//!   total degree up to `K` in the elastic coordinates and their rates. A term
//!   of degree `d` carries its first coordinate in [`Term::coordinate`]
//!   (index `J`) and the other `d - 1` in [`Term::products`] (indices `K`,
//!   `L`, in order): `motion * sum_{j,k,l} kernel[i,j,k,l] * c_j * p_k * p_l`.
//!   The factors are in canonical order, highest time derivative first, so
//!   the [`TermKind`] still names what the term multiplies (a `Mass` term
//!   with products is an inertia nonlinearity `q_k q_l qdd_j`, a `Stiffness`
//!   term with products a geometric one `q_j q_k q_l`); a kernel is a
//!   spatial integral of a product of up to four mode functions (and nested
//!   integrals), evaluated as a tensor.
//! - **Free rigid speeds** (a hub's spin driven by a torque) are signals of
//!   [`DerivedSystem::signals`] whose values are states rather than
//!   prescribed functions of time. Their monomials in a [`MotionPoly`] are
//!   then products of state variables too (`w3^2 q_j`, `dw3 q_j`), and the
//!   run-time lowers both kinds of factor, coordinates and free signals,
//!   into one list of state factors per term; a rate of a free signal is an
//!   acceleration and goes, like `qdd`, to the (state-dependent) mass matrix.
//!
//! ## Free speeds and inputs: the representation
//!
//! A free speed ([`DerivedSystem::free_speeds`]) is a frame's angular-velocity
//! (or base-velocity) component that is a generalized speed of the system,
//! its angle (or position) a generalized coordinate (`theta3' = w3`). It
//! **stays a signal** of [`DerivedSystem::signals`] (a [`FreeSpeed::signal`]
//! index): every motion polynomial that mentions it is unchanged in form,
//! and the equations of a model with `w3` free are, term by term, those of
//! the same model with `w3` prescribed, plus one equation per free speed. At
//! run time its value is a state (`w3`) and its rate an acceleration (`dw3`,
//! [`SignalRef::derivative`] 1), not a function of time.
//!
//! - **Its equation** is one more [`EquationFamily`] per free speed, after
//!   the field families, in the order of [`DerivedSystem::free_speeds`],
//!   with [`EquationFamily::field`] the speed's name (`"w3"`). It is a
//!   single row: its kernels carry no mode index [`Index::I`] (only `J`,
//!   `K`, `L` of the coordinates it multiplies). It reads like every
//!   equation (left-hand side = forcing), with the Kane partial velocity
//!   taken with respect to the speed: `int rho (dvP/dw3) . aP dx + rigid
//!   bodies + point masses - applied loads = 0`.
//! - **Rigid-body terms** (a hub's `J dw3`) have kernels without modes: a
//!   [`Domain::Point`] at `0` (an empty `at`) whose integrand is a weight of
//!   constants only, no mode factor, no nested integral: the kernel's value
//!   is that weight.
//! - **Term kinds stay those of the elastic coordinates**: a term without
//!   coordinates is [`TermKind::Forcing`] even when its motion factor has a
//!   free speed, so `(J + int rho (R + x)^2) dw3` is stated as the forcing
//!   terms `-dw3 * J` and `-dw3 * int rho (R + x)^2`, and `w3^2 M q` is a
//!   [`TermKind::StiffnessCorrection`]. A run time lowers each monomial's
//!   free-signal factors to state factors (beside the coordinates): a
//!   monomial with a free rate (`dw3`) belongs to the mass matrix's row and
//!   column of that speed, one with a free value (`w3`) is a state-dependent
//!   term, the rest is forcing.
//! - **Inputs** ([`DerivedSystem::inputs`]): the applied loads' named input
//!   signals (a torque `T`, a force `F`) are appended to `signals` after the
//!   frame's six and listed in `inputs` (indices into `signals`), so that the
//!   forcing terms carry them as motion factors of degree 1 (`T` in the hub
//!   equation, `F phi_i(L)` in an elastic one). An input is supplied like a
//!   prescribed signal (its rate is never used).
//!
//! Everything of an order-1 model without free speeds serializes exactly as
//! before (the new fields are omitted when empty or 1).

use serde::{Deserialize, Serialize};
use std::fmt;

/// A rational number `num/den` in lowest terms with `den > 0`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Rational {
    /// Numerator.
    pub num: i64,
    /// Denominator, always positive.
    pub den: i64,
}

impl Rational {
    /// Zero.
    pub const ZERO: Rational = Rational { num: 0, den: 1 };
    /// One.
    pub const ONE: Rational = Rational { num: 1, den: 1 };

    /// `num/den` reduced to lowest terms.
    ///
    /// # Panics
    /// Panics if `den == 0` (a generator bug, never a user input).
    #[must_use]
    pub fn new(num: i64, den: i64) -> Rational {
        assert!(den != 0, "rational with zero denominator");
        let g = gcd(num.unsigned_abs(), den.unsigned_abs()).max(1) as i64;
        let s = if den < 0 { -1 } else { 1 };
        Rational {
            num: s * num / g,
            den: s * den / g,
        }
    }

    /// The value as `f64`.
    #[must_use]
    pub fn to_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }

    /// Whether this is zero.
    #[must_use]
    pub fn is_zero(self) -> bool {
        self.num == 0
    }
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a
}

impl fmt::Display for Rational {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.den == 1 {
            write!(f, "{}", self.num)
        } else {
            write!(f, "{}/{}", self.num, self.den)
        }
    }
}

/// The whole derived, linearized system of one model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DerivedSystem {
    /// Model name, from the description.
    pub model: String,
    /// Names of the model's constants (beam properties, hub offset, ...), in
    /// declaration order. Values are supplied when kernels are evaluated.
    pub constants: Vec<String>,
    /// The names of the prescribed motion signals, in the order the
    /// description declares them; [`SignalRef::signal`] indexes this list
    /// and a [`crate::motion::MotionSource`] fills values in this order.
    /// The shipped models have six, the frame's angular velocity and base
    /// velocity components `w1 w2 w3 v1 v2 v3`; other descriptions may name
    /// and count them differently.
    pub signals: Vec<String>,
    /// The deformation fields that carry generalized coordinates, in
    /// declaration order; the full coordinate vector concatenates them.
    pub fields: Vec<FieldInfo>,
    /// The upper end of the body's domain `0..upper` (usually the constant `L`).
    pub domain_upper: WeightPoly,
    /// One equation family per field, same order as `fields`.
    pub equations: Vec<EquationFamily>,
    /// Physical outputs (tip displacements), as polynomials of degree at most
    /// two in the coordinates.
    pub outputs: Vec<Output>,
    /// The highest total degree in the elastic coordinates (and their rates)
    /// that the equations keep: 1 is the linearized model. Omitted from the
    /// JSON form when 1.
    #[serde(default = "order_one", skip_serializing_if = "is_order_one")]
    pub order: u8,
    /// The free rigid speeds (see the module docs): signals whose values are
    /// states; each has one equation family after the field families, in
    /// this order. Empty (and omitted from the JSON form) when every rigid
    /// motion is prescribed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub free_speeds: Vec<FreeSpeed>,
    /// The applied loads' input signals, as indices into [`Self::signals`]
    /// (appended after the frame's components). Empty (and omitted) without
    /// loads.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<u8>,
}

impl DerivedSystem {
    /// The equation family of a free speed (by its position in
    /// [`Self::free_speeds`]), if the table has it.
    #[must_use]
    pub fn free_equation(&self, n: usize) -> Option<&EquationFamily> {
        let s = self.free_speeds.get(n)?;
        let name = self.signals.get(usize::from(s.signal))?;
        self.equations.iter().find(|e| &e.field == name)
    }
}

/// The free speeds' names (`w3`), in the order of
/// [`DerivedSystem::free_speeds`].
#[must_use]
pub fn free_speed_names(system: &DerivedSystem) -> Vec<String> {
    system
        .free_speeds
        .iter()
        .map(|s| {
            system
                .signals
                .get(usize::from(s.signal))
                .cloned()
                .unwrap_or_else(|| format!("#{}", s.signal))
        })
        .collect()
}

/// A free rigid speed (see the module docs, "Free speeds and inputs").
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FreeSpeed {
    /// The speed, as an index into [`DerivedSystem::signals`] (`w3`): it
    /// stays a signal of the motion polynomials, its value and rate states.
    pub signal: u8,
    /// The name of its generalized coordinate (`theta3`, with `theta3' =
    /// w3`); the equations never mention it (nothing depends on the angle).
    pub angle: String,
}

fn order_one() -> u8 {
    1
}

// serde's `skip_serializing_if` passes a reference.
#[allow(clippy::trivially_copy_pass_by_ref)]
fn is_order_one(order: &u8) -> bool {
    *order == 1
}

/// A deformation field expanded in a mode family.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldInfo {
    /// Field name (`s`, `u1`, `u2`, ...).
    pub name: String,
    /// Mode family name (`axial`, `bending`, `polynomial`, or a user family).
    pub family: String,
    /// Name of the mode-count parameter in the description (`mu1`, ...).
    pub count: String,
    /// Direction of the field in the frame basis (0, 1, 2), if it is a pure
    /// displacement component; used to label equation families.
    pub direction: Option<u8>,
    /// Highest `x`-derivative of this field's modes that any kernel uses.
    pub max_derivative: u8,
}

/// All terms of the equations generated by the partial velocities of one field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EquationFamily {
    /// The field whose generalized speeds define these equations.
    pub field: String,
    /// The terms, sorted canonically (kind, coordinate, kernel).
    pub terms: Vec<Term>,
}

/// What a term contributes, in the vocabulary of structural dynamics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TermKind {
    /// Multiplies a generalized acceleration; motion factor is constant.
    Mass,
    /// Multiplies a generalized speed with a motion-dependent factor
    /// (Coriolis coupling).
    Gyroscopic,
    /// Multiplies a generalized speed with a constant factor.
    Damping,
    /// Multiplies a coordinate with a constant factor (elastic stiffness).
    Stiffness,
    /// Multiplies a coordinate with a motion-dependent factor (centrifugal
    /// softening, geometric stiffening, angular-acceleration coupling).
    StiffnessCorrection,
    /// Coordinate-free: the right-hand side.
    Forcing,
}

impl TermKind {
    /// Lower-case name used in audits.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            TermKind::Mass => "mass",
            TermKind::Gyroscopic => "gyroscopic",
            TermKind::Damping => "damping",
            TermKind::Stiffness => "stiffness",
            TermKind::StiffnessCorrection => "stiffness correction",
            TermKind::Forcing => "forcing",
        }
    }
}

/// A reference to the coordinates of one field, differentiated in time.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CoordRef {
    /// Field name.
    pub field: String,
    /// Time-derivative order: 0 = `q`, 1 = `qdot`, 2 = `qddot`.
    pub order: u8,
}

/// One term of an equation family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Term {
    /// Kind of term.
    pub kind: TermKind,
    /// The coordinates it multiplies (summed over their index `j`); `None`
    /// for forcing.
    pub coordinate: Option<CoordRef>,
    /// Further coordinate factors of a term of degree 2 or more (index `K`
    /// for the first, `L` for the second; see the module docs): empty in a
    /// linear model, and then omitted from the JSON form. Never without a
    /// `coordinate`, and never of a higher time derivative than it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub products: Vec<CoordRef>,
    /// The motion factor: a polynomial in the prescribed signals.
    pub motion: MotionPoly,
    /// The spatial kernel, evaluated for row `i` (and column `j`).
    pub kernel: Kernel,
}

impl Term {
    /// The coordinate factors in order (index `J`, then `K`, `L`): none for
    /// forcing.
    pub fn factors(&self) -> impl Iterator<Item = &CoordRef> {
        self.coordinate.iter().chain(&self.products)
    }

    /// Total degree in the coordinates (0 for forcing, 1 for a linear term).
    #[must_use]
    pub fn degree(&self) -> usize {
        self.factors().count()
    }
}

/// A prescribed motion signal or one of its time derivatives.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct SignalRef {
    /// Position in [`DerivedSystem::signals`].
    pub signal: u8,
    /// Time-derivative order (0 = the signal, 1 = its rate).
    pub derivative: u8,
}

/// `coeff * prod signal^power`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct MotionMonomial {
    /// Rational coefficient.
    pub coeff: Rational,
    /// Signal factors with their powers, sorted, no duplicates.
    pub factors: Vec<(SignalRef, u32)>,
}

/// A polynomial in the motion signals.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default)]
pub struct MotionPoly {
    /// Monomials, sorted, no two with the same factors, none zero.
    pub terms: Vec<MotionMonomial>,
}

impl MotionPoly {
    /// Whether the polynomial has no signal factor at all (a pure number).
    #[must_use]
    pub fn is_constant(&self) -> bool {
        self.terms.iter().all(|m| m.factors.is_empty())
    }

    /// Evaluate for signal values `values[signal][derivative]`.
    #[must_use]
    pub fn eval(&self, values: &[[f64; 2]]) -> f64 {
        self.terms
            .iter()
            .map(|m| {
                m.factors.iter().fold(m.coeff.to_f64(), |acc, (s, p)| {
                    acc * values[s.signal as usize][s.derivative as usize].powi(*p as i32)
                })
            })
            .sum()
    }
}

/// `coeff * x^x_power * prod constant^power`.
///
/// Constants may carry negative powers (a description's `x / L` is
/// `x L^-1`): the weight domain is Laurent in the constants, polynomial in
/// `x`. In the JSON form a power is a signed integer; files written when
/// powers were unsigned read back unchanged.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct WeightMonomial {
    /// Rational coefficient.
    pub coeff: Rational,
    /// Power of the spatial variable (never negative).
    pub x_power: u32,
    /// Constants (by name) with their powers, sorted, no duplicates, no zero
    /// power; a negative power divides by the constant.
    pub constants: Vec<(String, i32)>,
}

/// A polynomial in the spatial variable and the model's constants (whose
/// powers may be negative, see [`WeightMonomial`]).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default)]
pub struct WeightPoly {
    /// Monomials, sorted, no two alike, none zero.
    pub terms: Vec<WeightMonomial>,
}

impl WeightPoly {
    /// Evaluate at `x`, looking constants up with `constant`. A negative
    /// power divides (`L^-1` is `1 / L`, infinite for `L = 0`).
    pub fn eval(&self, x: f64, constant: &impl Fn(&str) -> f64) -> f64 {
        self.terms
            .iter()
            .map(|m| {
                let mut v = m.coeff.to_f64() * x.powi(i32::try_from(m.x_power).unwrap_or(i32::MAX));
                for (c, p) in &m.constants {
                    v *= constant(c).powi(*p);
                }
                v
            })
            .sum()
    }

    /// Whether the polynomial depends on `x`.
    #[must_use]
    pub fn depends_on_x(&self) -> bool {
        self.terms.iter().any(|m| m.x_power > 0)
    }
}

/// Which index a mode factor carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Index {
    /// The equation (row) index.
    I,
    /// The coordinate (column) index.
    J,
    /// The index of a term's first further coordinate ([`Term::products`]).
    K,
    /// The index of a term's second further coordinate.
    L,
}

impl Index {
    /// The index of the `n`-th coordinate factor of a term (0 is
    /// [`Term::coordinate`], 1 and 2 the [`Term::products`]), if the table
    /// has one.
    #[must_use]
    pub fn of_factor(n: usize) -> Option<Index> {
        [Index::J, Index::K, Index::L].get(n).copied()
    }

    /// The index's letter in audits and generated code.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Index::I => "i",
            Index::J => "j",
            Index::K => "k",
            Index::L => "l",
        }
    }
}

/// `d^derivative phi_{field, index} / dx^derivative`, at the integration variable.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ModeFactor {
    /// The field whose mode family supplies the function.
    pub field: String,
    /// Row or column index.
    pub index: Index,
    /// `x`-derivative order.
    pub derivative: u8,
}

/// `int_0^{outer variable} weight(s) * prod modes(s) * prod nested(s) ds`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Integrand {
    /// Weight polynomial in the integration variable and the constants.
    pub weight: WeightPoly,
    /// Mode factors, sorted.
    pub modes: Vec<ModeFactor>,
    /// Nested integrals `int_0^s`, sorted.
    pub nested: Vec<Integrand>,
}

/// Where a kernel is evaluated.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Domain {
    /// `int_0^{domain_upper} ... dx` over the whole body.
    Integral,
    /// Evaluated at the point `x = at` (a polynomial of constants): point masses.
    Point {
        /// Position of the point.
        at: WeightPoly,
    },
}

/// A spatial kernel: a definite integral over the body or a point value.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Kernel {
    /// Integral over the body or point evaluation.
    pub domain: Domain,
    /// The integrand (for a point, the expression evaluated there; a nested
    /// integral at a point `p` runs over `0..p`).
    pub integrand: Integrand,
}

/// A physical output: a polynomial of degree <= 2 in the coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Output {
    /// Output name (`tip_u1`, `tip_u2`, `tip_u3`).
    pub name: String,
    /// Terms; each multiplies zero, one or two coordinate vectors.
    pub terms: Vec<OutputTerm>,
}

/// `coeff * sum_{i,j} kernel[i,j] * q_{a,i} * q_{b,j}` (or fewer coordinates).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutputTerm {
    /// Coordinates multiplied: the first carries index `i`, the second `j`.
    pub coordinates: Vec<CoordRef>,
    /// Spatial kernel (usually a point evaluation, or a definite integral
    /// for HDV's axial shortening).
    pub kernel: Kernel,
}
