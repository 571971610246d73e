//! The generic (dynamic-size) path: a [`DerivedSystem`] evaluated
//! numerically at run time, for any mode counts, without generated code.
//!
//! Every term's kernel is assembled once at construction (with the
//! [`crate::assemble`] machinery). The right-hand side is structured: the
//! terms are grouped by motion monomial into constant operators
//! `-M^-1 [K_m | G_m]` and forcings `M^-1 F_m`, premultiplied by the mass
//! matrix's inverse once, so that an evaluation is the monomials' scalars
//! and a few dense block products (no assembly, no solve, no allocation);
//! see the `structured` submodule. The physical matrices
//! ([`GenericSystem::stiffness_at`] and friends) are summed from the terms
//! on request.
//!
//! Coordinates concatenate the fields in `DerivedSystem::fields` order,
//! skipping fields with zero modes (terms that multiply them, and equation
//! families they own, are dropped), and the state is `y = [q; qdot]`.
//!
//! # State layout with free speeds
//!
//! A free rigid speed (`DerivedSystem::free_speeds`, e.g. a hub's `w3`)
//! adds one coordinate, its angle (`theta3`), after the elastic
//! coordinates, in `free_speeds` order: `q = [elastic.., angles..]`, `y =
//! [q; qdot]`, so the speed's value is its angle's rate, `w3 = y[n +
//! index]` ([`GenericSystem::free_coordinates`]). Its equation is the row
//! of its angle. The outputs are each free speed's name and its angle's
//! name (`w3`, `theta3`), then the model's. A free speed's signal is never
//! read from the motion source: its monomials are lowered into state
//! factors of the polynomial part (see [`poly`], "Free rigid speeds"), so
//! the system is not affine. Inputs (`DerivedSystem::inputs`) are read
//! from the motion source like prescribed signals.

use crate::assemble::{
    AssembleError, KernelContext, KernelTensor, kernel_matrix, kernel_tensor, output_term_matrix,
    output_term_tensor,
};
use crate::ir::{CoordRef, DerivedSystem, MotionPoly, TermKind};
use crate::modes::{ModeFamily, family_by_name};
use crate::motion::{MotionSource, UnknownSignal};
use crate::profile::{BoundMotion, Motion};
use crate::quadrature::QuadratureOptions;
use crate::system::{FirstOrderSystem, Outputs};
use nalgebra::{Cholesky, DMatrix, DVector, Dyn, LU};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex, OnceLock};

pub mod damping;
pub mod poly;
pub mod separate;
mod structured;
use poly::{Poly, PolyScratch, ProductTerm, StateFactor};
use structured::{Builder, Slot, Structured};

/// Signal counts up to this keep the right-hand side's motion values on the
/// stack (the shipped models have six); more use the system's scratch.
const STACK_SIGNALS: usize = 16;

/// Why a generic system could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GenericError {
    /// Kernel evaluation failed.
    #[error("term {term} of equation family {equation}: {source}")]
    Assemble {
        /// Equation family index (`usize::MAX` for outputs and the domain).
        equation: usize,
        /// Term index within the family (or output index).
        term: usize,
        /// The underlying failure.
        source: AssembleError,
    },
    /// The length of the body could not be evaluated.
    #[error("domain: {0}")]
    Domain(AssembleError),
    /// A field names a family that is neither built in nor overridden.
    #[error("field `{field}`: unknown mode family `{family}` (and no override given)")]
    UnknownFamily {
        /// Field name.
        field: String,
        /// Family name.
        family: String,
    },
    /// No mode count for a field (by field name or count-parameter name).
    #[error("no mode count for field `{field}` (give `{field}` or `{count}`)")]
    MissingModeCount {
        /// Field name.
        field: String,
        /// The description's count parameter.
        count: String,
    },
    /// An equation family or term refers to an undeclared field.
    #[error("reference to undeclared field `{field}`")]
    UnknownField {
        /// The name used.
        field: String,
    },
    /// A term multiplying accelerations has a motion-dependent factor.
    #[error(
        "term {term} of equation family {equation} multiplies accelerations with a motion-dependent factor"
    )]
    NonConstantMass {
        /// Equation family index.
        equation: usize,
        /// Term index.
        term: usize,
    },
    /// A coordinate's time-derivative order is not usable where it appears.
    #[error("coordinate `{field}` with time-derivative order {order} cannot appear here")]
    InvalidCoordinateOrder {
        /// Field.
        field: String,
        /// Order.
        order: u8,
    },
    /// A motion factor refers to a signal or derivative that does not exist.
    #[error(
        "motion factor refers to signal {signal} derivative {derivative} (the system has {count} signals, rates up to 1)"
    )]
    InvalidSignal {
        /// Signal position.
        signal: u8,
        /// Derivative order.
        derivative: u8,
        /// Number of signals of the system.
        count: usize,
    },
    /// A motion names a signal the system does not have.
    #[error(transparent)]
    UnknownSignal(#[from] UnknownSignal),
    /// A modal damping ratio names no field, or its field's blocks have no
    /// modes to damp.
    #[error("damping of field `{field}`: {message}")]
    Damping {
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A consumer that handles only linear terms met a term with products
    /// of state variables (a higher-order model's term).
    #[error(
        "term {term} of equation family {equation} has degree {degree} in the state (a model of `order` > 1): {consumer} handles only linear terms"
    )]
    ProductTerm {
        /// Equation family index.
        equation: usize,
        /// Term index.
        term: usize,
        /// The term's degree in the coordinates.
        degree: usize,
        /// What refused it.
        consumer: &'static str,
    },
    /// A consumer that handles only outputs of degree <= 2 met a longer one.
    #[error(
        "output `{output}` has a term of degree {degree} in the coordinates (a model of `order` > 1): {consumer} handles outputs of degree up to 2"
    )]
    OutputDegree {
        /// The output's name.
        output: String,
        /// The term's degree.
        degree: usize,
        /// What refused it.
        consumer: &'static str,
    },
    /// The mass matrix is singular or numerically so.
    #[error("the mass matrix is singular or ill-conditioned (pivot ratio {ratio:e})")]
    SingularMass {
        /// Smallest over largest pivot magnitude.
        ratio: f64,
    },
    /// A term's use of a free rigid speed that the evaluator does not
    /// support (a second rate, a rate to a power, a rate times an
    /// acceleration or times a motion-dependent factor).
    #[error("term {term} of equation family {equation}: free speed `{speed}`: {message}")]
    FreeSpeed {
        /// Equation family index.
        equation: usize,
        /// Term index.
        term: usize,
        /// The free speed's name.
        speed: String,
        /// What is unsupported.
        message: String,
    },
}

/// Numbers and choices that turn a derived system into a numeric one.
#[derive(Clone, Default)]
pub struct Parameters {
    /// Values of the model's constants.
    pub constants: BTreeMap<String, f64>,
    /// Mode count per field, keyed by field name or by the field's
    /// count-parameter name (`mu2`); the field name wins if both are given.
    pub mode_counts: BTreeMap<String, usize>,
    /// Per-field family overrides (else `FieldInfo::family` is looked up
    /// with [`family_by_name`]).
    pub families: BTreeMap<String, Arc<dyn ModeFamily>>,
    /// Declare the motion constant in time (the system cannot see that from
    /// a [`MotionSource`]); see [`GenericSystem::is_time_invariant`].
    pub time_invariant: bool,
    /// Quadrature settings for the kernels.
    pub quadrature: QuadratureOptions,
    /// Modal damping ratio per field (by field name; a scene's `[damping]`
    /// table): each adds `C_ff = M_ff Phi diag(2 zeta omega_k) Phi^T M_ff`
    /// to the constant velocity matrix, in the field's own elastic modes
    /// (see [`damping`]). Fields not named, and fields with no modes, are
    /// undamped.
    pub damping_ratios: BTreeMap<String, f64>,
}

/// Where one field's coordinates sit in `q`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CoordinateBlock {
    /// Field name.
    pub field: String,
    /// Offset of its first coordinate in `q`.
    pub offset: usize,
    /// Number of coordinates (modes), never zero.
    pub count: usize,
}

/// One term's numeric kernel, with what it needs to be used or baked.
#[derive(Clone, Debug, PartialEq)]
pub struct TermMatrix {
    /// Equation family index in `DerivedSystem::equations`.
    pub equation: usize,
    /// Term index in that family.
    pub term: usize,
    /// Kind of the term.
    pub kind: TermKind,
    /// The equation family's field (rows).
    pub row_field: String,
    /// The coordinates multiplied (columns), `None` for forcing.
    pub coordinate: Option<CoordRef>,
    /// Motion factor.
    pub motion: MotionPoly,
    /// `count(row) x count(col)`, or `count(row) x 1` for forcing.
    pub matrix: DMatrix<f64>,
}

/// One product term's numeric kernel (a term of degree >= 2 in the
/// state, see [`crate::ir::Term::factors`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TermTensor {
    /// Equation family index in `DerivedSystem::equations`.
    pub equation: usize,
    /// Term index in that family.
    pub term: usize,
    /// Kind of the term.
    pub kind: TermKind,
    /// The equation family's field (index `I`).
    pub row_field: String,
    /// The coordinate factors (indices `J`, `K`, `L`).
    pub factors: Vec<CoordRef>,
    /// Motion factor.
    pub motion: MotionPoly,
    /// `T[i, j, k, l]` (see [`KernelTensor`]).
    pub tensor: KernelTensor,
}

/// One output term's numeric tensor (any number of coordinates up to 4).
#[derive(Clone, Debug, PartialEq)]
pub struct OutputTensor {
    /// Output index in `DerivedSystem::outputs`.
    pub output: usize,
    /// Term index.
    pub term: usize,
    /// Coordinates multiplied (index `I`, `J`, `K`, `L` in order).
    pub coordinates: Vec<CoordRef>,
    /// The kernel over those indices.
    pub tensor: KernelTensor,
}

/// One output term's numeric kernel.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputMatrix {
    /// Output index in `DerivedSystem::outputs`.
    pub output: usize,
    /// Term index.
    pub term: usize,
    /// Coordinates multiplied (0, 1 or 2).
    pub coordinates: Vec<CoordRef>,
    /// `1 x 1`, `count_a x 1` or `count_a x count_b`.
    pub matrix: DMatrix<f64>,
}

struct Field {
    name: String,
    family: Arc<dyn ModeFamily>,
    count: usize,
}

fn resolve_fields(system: &DerivedSystem, params: &Parameters) -> Result<Vec<Field>, GenericError> {
    system
        .fields
        .iter()
        .map(|info| {
            let family = match params.families.get(&info.name) {
                Some(f) => Arc::clone(f),
                None => family_by_name(&info.family).map(Arc::from).ok_or_else(|| {
                    GenericError::UnknownFamily {
                        field: info.name.clone(),
                        family: info.family.clone(),
                    }
                })?,
            };
            let count = params
                .mode_counts
                .get(&info.name)
                .or_else(|| params.mode_counts.get(&info.count))
                .copied()
                .ok_or_else(|| GenericError::MissingModeCount {
                    field: info.name.clone(),
                    count: info.count.clone(),
                })?;
            Ok(Field {
                name: info.name.clone(),
                family,
                count,
            })
        })
        .collect()
}

fn context<'a>(
    system: &DerivedSystem,
    params: &Parameters,
    fields: &'a [Field],
) -> Result<KernelContext<'a>, GenericError> {
    let mut ctx = KernelContext::new(system, params.constants.clone())
        .map_err(GenericError::Domain)?
        .with_options(params.quadrature);
    for f in fields {
        ctx.add_field(f.name.clone(), f.family.as_ref(), f.count);
    }
    Ok(ctx)
}

fn count_of(fields: &[Field], name: &str) -> Result<usize, GenericError> {
    fields
        .iter()
        .find(|f| f.name == name)
        .map(|f| f.count)
        .ok_or_else(|| GenericError::UnknownField { field: name.into() })
}

/// Every kept term's kernel: linear terms (and forcing) as matrices,
/// terms with products as tensors. Terms of zero-mode fields are left out.
fn assemble_terms(
    system: &DerivedSystem,
    fields: &[Field],
    ctx: &KernelContext<'_>,
) -> Result<(Vec<TermMatrix>, Vec<TermTensor>), GenericError> {
    let mut out = Vec::new();
    let mut products = Vec::new();
    let free_names = crate::ir::free_speed_names(system);
    for (e, family) in system.equations.iter().enumerate() {
        // A free speed's equation: one row, kernels without index `I`.
        let free_row = free_names.contains(&family.field);
        if !free_row && count_of(fields, &family.field)? == 0 {
            continue;
        }
        let row: Option<&str> = (!free_row).then_some(family.field.as_str());
        'terms: for (t, term) in family.terms.iter().enumerate() {
            for c in term.factors() {
                if count_of(fields, &c.field)? == 0 {
                    continue 'terms;
                }
            }
            let wrap = |source| GenericError::Assemble {
                equation: e,
                term: t,
                source,
            };
            if !term.products.is_empty() {
                let names: Vec<&str> = term.factors().map(|c| c.field.as_str()).collect();
                let tensor = kernel_tensor(&term.kernel, row, &names, ctx).map_err(wrap)?;
                products.push(TermTensor {
                    equation: e,
                    term: t,
                    kind: term.kind,
                    row_field: family.field.clone(),
                    factors: term.factors().cloned().collect(),
                    motion: term.motion.clone(),
                    tensor,
                });
                continue;
            }
            let col = term.coordinate.as_ref().map(|c| c.field.as_str());
            let matrix = match row {
                Some(row) => kernel_matrix(&term.kernel, row, col, ctx).map_err(wrap)?,
                None => {
                    let names: Vec<&str> = col.into_iter().collect();
                    let t = kernel_tensor(&term.kernel, None, &names, ctx).map_err(wrap)?;
                    DMatrix::from_row_slice(1, t.dims[1], &t.data)
                }
            };
            out.push(TermMatrix {
                equation: e,
                term: t,
                kind: term.kind,
                row_field: family.field.clone(),
                coordinate: term.coordinate.clone(),
                motion: term.motion.clone(),
                matrix,
            });
        }
    }
    Ok((out, products))
}

/// Refuse a product term (for consumers of the linear form only).
fn refuse_products(products: &[TermTensor], consumer: &'static str) -> Result<(), GenericError> {
    match products.first() {
        Some(p) => Err(GenericError::ProductTerm {
            equation: p.equation,
            term: p.term,
            degree: p.factors.len(),
            consumer,
        }),
        None => Ok(()),
    }
}

/// Output terms of up to two coordinates as matrices, longer ones (a
/// higher-order model's) as tensors.
fn output_terms_with(
    system: &DerivedSystem,
    fields: &[Field],
    ctx: &KernelContext<'_>,
) -> Result<(Vec<OutputMatrix>, Vec<OutputTensor>), GenericError> {
    let mut short = system.clone();
    let mut long = false;
    for o in &mut short.outputs {
        let before = o.terms.len();
        o.terms.retain(|t| t.coordinates.len() <= 2);
        long |= o.terms.len() != before;
    }
    if !long {
        return Ok((output_matrices_with(system, fields, ctx)?, Vec::new()));
    }
    let matrices = output_matrices_with(&short, fields, ctx)?;
    // Term indices of the short system are renumbered; only `output` and
    // the coordinates are used here.
    let tensors = output_tensors_with(system, fields, ctx)?
        .into_iter()
        .filter(|t| t.coordinates.len() > 2)
        .collect();
    Ok((matrices, tensors))
}

fn output_matrices_with(
    system: &DerivedSystem,
    fields: &[Field],
    ctx: &KernelContext<'_>,
) -> Result<Vec<OutputMatrix>, GenericError> {
    let mut out = Vec::new();
    for (o, output) in system.outputs.iter().enumerate() {
        'terms: for (t, term) in output.terms.iter().enumerate() {
            for c in &term.coordinates {
                if count_of(fields, &c.field)? == 0 {
                    continue 'terms;
                }
            }
            if term.coordinates.len() > 2 {
                return Err(GenericError::OutputDegree {
                    output: output.name.clone(),
                    degree: term.coordinates.len(),
                    consumer: "output_matrices (use output_tensors)",
                });
            }
            let matrix =
                output_term_matrix(term, ctx).map_err(|source| GenericError::Assemble {
                    equation: usize::MAX,
                    term: o,
                    source,
                })?;
            out.push(OutputMatrix {
                output: o,
                term: t,
                coordinates: term.coordinates.clone(),
                matrix,
            });
        }
    }
    Ok(out)
}

/// The numeric matrix of every kept term, per (equation family, term
/// index): what the kernel generator bakes into generated code. Terms of
/// zero-mode fields are left out.
///
/// # Errors
/// See [`GenericError`]; [`GenericError::ProductTerm`] for a term with
/// products of state variables (a model of `order` > 1), which has a
/// tensor, not a matrix: see [`term_tensors`].
pub fn term_matrices(
    system: &DerivedSystem,
    params: &Parameters,
) -> Result<Vec<TermMatrix>, GenericError> {
    let fields = resolve_fields(system, params)?;
    let ctx = context(system, params, &fields)?;
    let (matrices, products) = assemble_terms(system, &fields, &ctx)?;
    refuse_products(&products, "term_matrices (use term_tensors)")?;
    Ok(matrices)
}

/// The numeric tensor of every kept term with products of state variables
/// (empty for a linear model); the linear terms are [`term_matrices`]'s.
///
/// # Errors
/// See [`GenericError`].
pub fn term_tensors(
    system: &DerivedSystem,
    params: &Parameters,
) -> Result<Vec<TermTensor>, GenericError> {
    let fields = resolve_fields(system, params)?;
    let ctx = context(system, params, &fields)?;
    Ok(assemble_terms(system, &fields, &ctx)?.1)
}

/// The numeric tensor of every kept output term, whatever its degree (up
/// to four coordinates).
///
/// # Errors
/// See [`GenericError`].
pub fn output_tensors(
    system: &DerivedSystem,
    params: &Parameters,
) -> Result<Vec<OutputTensor>, GenericError> {
    let fields = resolve_fields(system, params)?;
    let ctx = context(system, params, &fields)?;
    output_tensors_with(system, &fields, &ctx)
}

fn output_tensors_with(
    system: &DerivedSystem,
    fields: &[Field],
    ctx: &KernelContext<'_>,
) -> Result<Vec<OutputTensor>, GenericError> {
    let mut out = Vec::new();
    for (o, output) in system.outputs.iter().enumerate() {
        'terms: for (t, term) in output.terms.iter().enumerate() {
            for c in &term.coordinates {
                if count_of(fields, &c.field)? == 0 {
                    continue 'terms;
                }
            }
            let tensor =
                output_term_tensor(term, ctx).map_err(|source| GenericError::Assemble {
                    equation: usize::MAX,
                    term: o,
                    source,
                })?;
            out.push(OutputTensor {
                output: o,
                term: t,
                coordinates: term.coordinates.clone(),
                tensor,
            });
        }
    }
    Ok(out)
}

/// `sum T[i, j, k, l] v_0[i] v_1[j] ..` over a tensor's extents, the
/// vectors given for its coordinates in order (missing ones count 1).
fn contract_all(tensor: &KernelTensor, vectors: &[&[f64]]) -> f64 {
    let dims = tensor.dims;
    let one = [1.0];
    let v = |a: usize| vectors.get(a).copied().unwrap_or(&one);
    let (v0, v1, v2, v3) = (v(0), v(1), v(2), v(3));
    let mut sum = 0.0;
    let mut b = 0;
    for i in 0..dims[0] {
        for j in 0..dims[1] {
            let vij = v0[i] * v1[j];
            for k in 0..dims[2] {
                let vijk = vij * v2[k];
                for l in 0..dims[3] {
                    sum += tensor.data[b] * vijk * v3[l];
                    b += 1;
                }
            }
        }
    }
    sum
}

/// The numeric matrix of every kept output term (see [`term_matrices`]).
///
/// # Errors
/// See [`GenericError`].
pub fn output_matrices(
    system: &DerivedSystem,
    params: &Parameters,
) -> Result<Vec<OutputMatrix>, GenericError> {
    let fields = resolve_fields(system, params)?;
    let ctx = context(system, params, &fields)?;
    output_matrices_with(system, &fields, &ctx)
}

/// Output names must be `&'static str` for the [`Outputs`] trait; names are
/// interned so that building many systems leaks each distinct name once.
fn intern(name: &str) -> &'static str {
    static NAMES: OnceLock<Mutex<BTreeSet<&'static str>>> = OnceLock::new();
    let names = NAMES.get_or_init(|| Mutex::new(BTreeSet::new()));
    match names.lock() {
        Ok(mut set) => {
            if let Some(s) = set.get(name) {
                s
            } else {
                let s: &'static str = Box::leak(name.to_owned().into_boxed_str());
                set.insert(s);
                s
            }
        }
        Err(_) => Box::leak(name.to_owned().into_boxed_str()),
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Stiffness,
    Gyroscopic,
    Forcing,
}

/// A motion-dependent term, placed in the global coordinate vector: what
/// [`GenericSystem::stiffness_at`] and friends sum (the right-hand side
/// uses [`Structured`] instead).
struct Varying {
    target: Target,
    motion: MotionPoly,
    row: usize,
    col: usize,
    matrix: DMatrix<f64>,
}

enum MassSolver {
    Cholesky(Cholesky<f64, Dyn>),
    Lu(LU<f64, Dyn, Dyn>),
}

impl MassSolver {
    /// `b = M^-1 b` (used at construction only).
    fn solve_mut(&self, b: &mut DMatrix<f64>) {
        match self {
            MassSolver::Cholesky(c) => c.solve_mut(b),
            MassSolver::Lu(lu) => {
                if !lu.solve_mut(b) {
                    b.fill(f64::NAN);
                }
            }
        }
    }
}

struct OutputEval {
    constant: f64,
    /// (state offset, vector)
    linear: Vec<(usize, DVector<f64>)>,
    /// (state offset a, state offset b, matrix)
    quadratic: Vec<(usize, usize, DMatrix<f64>)>,
    /// Terms of three or four coordinates: (state offsets, tensor).
    higher: Vec<(Vec<usize>, KernelTensor)>,
}

/// A derived system evaluated numerically, for any mode counts.
pub struct GenericSystem<M: MotionSource> {
    motion: M,
    layout: Vec<CoordinateBlock>,
    free_coordinates: Vec<FreeCoordinate>,
    n: usize,
    mass: DMatrix<f64>,
    elastic: DMatrix<f64>,
    damping: DMatrix<f64>,
    k0: DMatrix<f64>,
    g0: DMatrix<f64>,
    f0: DVector<f64>,
    varying: Vec<Varying>,
    structured: Structured,
    /// Terms with products of state variables (`None`: a linear system,
    /// evaluated by `structured` alone, exactly as before they existed).
    poly: Option<Poly>,
    poly_scratch: Mutex<PolyScratch>,
    /// Every motion factor is a pure number.
    constant_motion: bool,
    terms: Vec<TermMatrix>,
    outputs: Vec<OutputEval>,
    output_names: Vec<&'static str>,
    time_invariant: bool,
    /// The spectral-radius bound of a time-invariant system, computed on
    /// first use (the motion, hence the bound, does not change).
    invariant_bound: OnceLock<Option<f64>>,
    signals: Vec<String>,
    scratch: Mutex<Scratch>,
}

/// Buffers sized at construction: the padded motion values (`[1, 1]`, then
/// one `[value, rate]` per signal) for systems with more than [`STACK_SIGNALS`] signals, and
/// the monomial values of the spectral-radius bound. The counts are the
/// description's, unbounded, hence not fixed-capacity stack arrays; a
/// `Mutex` (not a `Cell`/`RefCell`) keeps the system `Sync`, so integrators
/// may share it across threads. An evaluation that finds the buffers in use
/// by another thread allocates its own instead of waiting.
struct Scratch {
    motion: Vec<[f64; 2]>,
    monomials: Vec<f64>,
}

fn check_signals(motion: &MotionPoly, count: usize) -> Result<(), GenericError> {
    for m in &motion.terms {
        for (s, _) in &m.factors {
            if usize::from(s.signal) >= count || s.derivative >= 2 {
                return Err(GenericError::InvalidSignal {
                    signal: s.signal,
                    derivative: s.derivative,
                    count,
                });
            }
        }
    }
    Ok(())
}

/// A free rigid speed's angle among the coordinates (see the module docs,
/// "State layout").
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FreeCoordinate {
    /// The speed's name (`w3`), a signal of the derived system.
    pub speed: String,
    /// Its angle's name (`theta3`).
    pub angle: String,
    /// The angle's index in `q`: the speed is `y[n + index]`.
    pub index: usize,
}

/// A motion monomial's free-speed part (see [`split_free`]).
struct FreePart {
    /// The monomial without its free-speed factors.
    rest: MotionPoly,
    /// Value factors: (angle index in `q`, power).
    free: Vec<(usize, u32)>,
    /// The rate factor's angle index (power 1).
    accel: Option<usize>,
}

fn free_error(equation: usize, term: usize, speed: &str, message: &str) -> GenericError {
    GenericError::FreeSpeed {
        equation,
        term,
        speed: speed.to_string(),
        message: message.to_string(),
    }
}

/// `motion` with every coefficient times `sign` (plus or minus one).
fn scaled(motion: &MotionPoly, sign: f64) -> MotionPoly {
    let mut m = motion.clone();
    if sign < 0.0 {
        for t in &mut m.terms {
            t.coeff = crate::ir::Rational::new(-t.coeff.num, t.coeff.den);
        }
    }
    m
}

/// Split `motion` into its monomials without free speeds (kept, for the
/// structured linear part) and one [`FreePart`] per monomial with some:
/// `w^p` becomes a value factor, `dw` an acceleration factor; a second
/// rate, a rate to a power above one or a higher derivative is refused.
fn split_free(
    motion: &MotionPoly,
    free_of: &[Option<usize>],
    names: &[String],
    n_elastic: usize,
    (equation, term): (usize, usize),
) -> Result<(MotionPoly, Vec<FreePart>), GenericError> {
    let mut kept = MotionPoly::default();
    let mut parts = Vec::new();
    for m in &motion.terms {
        let mut rest = m.clone();
        rest.factors.clear();
        let mut free = Vec::new();
        let mut accel = None;
        for (sref, p) in &m.factors {
            let Some(a) = free_of.get(usize::from(sref.signal)).copied().flatten() else {
                rest.factors.push((sref.clone(), *p));
                continue;
            };
            let name = &names[a - n_elastic];
            match sref.derivative {
                0 => free.push((a, *p)),
                1 if *p == 1 && accel.is_none() => accel = Some(a),
                1 if *p > 1 => {
                    return Err(free_error(
                        equation,
                        term,
                        name,
                        &format!(
                            "its rate to the power {p} (equations are linear in accelerations)"
                        ),
                    ));
                }
                1 => {
                    return Err(free_error(
                        equation,
                        term,
                        name,
                        "a product of two free rates (equations are linear in accelerations)",
                    ));
                }
                d => {
                    return Err(free_error(
                        equation,
                        term,
                        name,
                        &format!("time derivative {d} (only the speed and its rate are states)"),
                    ));
                }
            }
        }
        if free.is_empty() && accel.is_none() {
            kept.terms.push(m.clone());
        } else {
            parts.push(FreePart {
                rest: MotionPoly { terms: vec![rest] },
                free,
                accel,
            });
        }
    }
    Ok((kept, parts))
}

impl GenericSystem<BoundMotion> {
    /// Assemble `system` with `params`, driven by `motion` bound by name to
    /// the system's signals ([`Motion::bind`]). The system is declared
    /// time-invariant if `params` says so or every profile is constant.
    ///
    /// # Errors
    /// [`GenericError::UnknownSignal`] if `motion` names a signal the system
    /// lacks; otherwise as [`GenericSystem::new`].
    pub fn with_motion(
        system: &DerivedSystem,
        params: &Parameters,
        motion: &Motion,
    ) -> Result<Self, GenericError> {
        let bound = motion.bind(&system.signals)?;
        let invariant = params.time_invariant || bound.is_time_invariant();
        Ok(GenericSystem::new(system, params, bound)?.with_time_invariant(invariant))
    }
}

impl<M: MotionSource> GenericSystem<M> {
    /// Assemble `system` with `params`, driven by `motion`.
    ///
    /// # Errors
    /// See [`GenericError`]: unknown families or fields, missing counts or
    /// constants, kernels that cannot be evaluated, a motion-dependent or
    /// singular mass matrix.
    pub fn new(
        system: &DerivedSystem,
        params: &Parameters,
        motion: M,
    ) -> Result<Self, GenericError> {
        let fields = resolve_fields(system, params)?;
        let ctx = context(system, params, &fields)?;
        let mut layout = Vec::new();
        let mut n = 0;
        for f in &fields {
            if f.count > 0 {
                layout.push(CoordinateBlock {
                    field: f.name.clone(),
                    offset: n,
                    count: f.count,
                });
                n += f.count;
            }
        }
        // The free speeds' angles follow the elastic coordinates (see the
        // module docs, "State layout").
        let n_elastic = n;
        let speed_names = crate::ir::free_speed_names(system);
        let mut free_coordinates = Vec::new();
        let mut free_of = vec![None; system.signals.len()];
        for (k, fs) in system.free_speeds.iter().enumerate() {
            if let Some(slot) = free_of.get_mut(usize::from(fs.signal)) {
                *slot = Some(n_elastic + k);
            }
            free_coordinates.push(FreeCoordinate {
                speed: speed_names[k].clone(),
                angle: fs.angle.clone(),
                index: n_elastic + k,
            });
        }
        n += free_coordinates.len();
        let mut full_layout = layout.clone();
        full_layout.extend(free_coordinates.iter().map(|c| CoordinateBlock {
            field: c.angle.clone(),
            offset: c.index,
            count: 1,
        }));
        // Rows of a field's equations, or of a free speed's one equation.
        let offset = |name: &str| {
            layout
                .iter()
                .find(|b| b.field == name)
                .map(|b| b.offset)
                .or_else(|| {
                    free_coordinates
                        .iter()
                        .find(|c| c.speed == name)
                        .map(|c| c.index)
                })
        };
        let (terms, product_tensors) = assemble_terms(system, &fields, &ctx)?;
        let mut mass = DMatrix::zeros(n, n);
        let mut elastic = DMatrix::zeros(n, n);
        let mut k0 = DMatrix::zeros(n, n);
        let mut g0 = DMatrix::zeros(n, n);
        let mut f0 = DVector::zeros(n);
        let mut varying = Vec::new();
        let mut builder = Builder::new(n);
        let no_motion = vec![[0.0; 2]; system.signals.len()];
        let mut free_products = Vec::new();
        for tm in &terms {
            let row = offset(&tm.row_field).unwrap_or(0);
            let (rows, cols) = tm.matrix.shape();
            let (kept, lowered) = split_free(
                &tm.motion,
                &free_of,
                &speed_names,
                n_elastic,
                (tm.equation, tm.term),
            )?;
            let sign = if tm.kind == TermKind::Forcing {
                -1.0
            } else {
                1.0
            };
            for part in lowered {
                check_signals(&part.rest, system.signals.len())?;
                if let Some(a) = part.accel {
                    if tm.coordinate.as_ref().is_some_and(|c| c.order == 2) {
                        return Err(free_error(
                            tm.equation,
                            tm.term,
                            &speed_names[a - n_elastic],
                            "its rate multiplies an acceleration",
                        ));
                    }
                    if tm.coordinate.is_none() && part.free.is_empty() {
                        // `c dw` in a coordinate-free term: a constant entry
                        // of M0 in the speed's column (the forcing side's
                        // sign turned to the left-hand side).
                        let c = sign * part.rest.eval(&[]);
                        for i in 0..rows {
                            mass[(row + i, a)] += c * tm.matrix[(i, 0)];
                        }
                        continue;
                    }
                }
                let factors = match &tm.coordinate {
                    None => Vec::new(),
                    Some(c) => {
                        if c.order > 2 {
                            return Err(GenericError::InvalidCoordinateOrder {
                                field: c.field.clone(),
                                order: c.order,
                            });
                        }
                        vec![StateFactor {
                            offset: offset(&c.field).unwrap_or(0),
                            count: cols,
                            derivative: c.order,
                        }]
                    }
                };
                let mut data = Vec::with_capacity(rows * cols);
                for i in 0..rows {
                    data.extend(tm.matrix.row(i).iter());
                }
                free_products.push(ProductTerm {
                    equation: tm.equation,
                    term: tm.term,
                    kind: tm.kind,
                    rows: row..row + rows,
                    factors,
                    motion: scaled(&part.rest, sign),
                    tensor: KernelTensor {
                        dims: [rows, cols, 1, 1],
                        data,
                    },
                    free: part.free,
                    accel: part.accel,
                });
            }
            if kept.terms.is_empty() && !tm.motion.terms.is_empty() {
                continue;
            }
            let tm = &TermMatrix {
                motion: kept,
                ..tm.clone()
            };
            check_signals(&tm.motion, system.signals.len())?;
            let constant = tm.motion.is_constant();
            let factor = if constant {
                tm.motion.eval(&no_motion)
            } else {
                0.0
            };
            let (slot, col) = match &tm.coordinate {
                None => (Slot::Forcing, 0),
                Some(coord) => {
                    let col = offset(&coord.field).unwrap_or(0);
                    match coord.order {
                        2 => {
                            if !constant {
                                return Err(GenericError::NonConstantMass {
                                    equation: tm.equation,
                                    term: tm.term,
                                });
                            }
                            let mut block = mass.view_mut((row, col), (rows, cols));
                            block += &tm.matrix * factor;
                            continue;
                        }
                        1 => (Slot::Qd, col),
                        0 => (Slot::Q, col),
                        order => {
                            return Err(GenericError::InvalidCoordinateOrder {
                                field: coord.field.clone(),
                                order,
                            });
                        }
                    }
                }
            };
            // The right-hand side's form: every monomial of the factor on
            // its own (a factor like `1 + w3^2` is partly constant).
            for m in &tm.motion.terms {
                builder.add(&m.factors, m.coeff.to_f64(), slot, row, col, &tm.matrix);
            }
            // The physical matrices' form, per term.
            let target = match slot {
                Slot::Forcing => Target::Forcing,
                Slot::Qd => Target::Gyroscopic,
                Slot::Q => Target::Stiffness,
            };
            if !constant {
                varying.push(Varying {
                    target,
                    motion: tm.motion.clone(),
                    row,
                    col,
                    matrix: tm.matrix.clone(),
                });
                continue;
            }
            match target {
                Target::Forcing => f0
                    .rows_mut(row, rows)
                    .axpy(factor, &tm.matrix.column(0), 1.0),
                Target::Stiffness | Target::Gyroscopic => {
                    let dest = if target == Target::Stiffness {
                        &mut k0
                    } else {
                        &mut g0
                    };
                    let mut block = dest.view_mut((row, col), (rows, cols));
                    block += &tm.matrix * factor;
                    if tm.kind == TermKind::Stiffness && target == Target::Stiffness {
                        let mut block = elastic.view_mut((row, col), (rows, cols));
                        block += &tm.matrix * factor;
                    }
                }
            }
        }
        // Modal damping: constant, on the field's diagonal block, in the
        // constant velocity operator (so the structured right-hand side, the
        // Jacobian and the spectral bound see it) and in `G`.
        if let Some(field) = params
            .damping_ratios
            .keys()
            .find(|f| !system.fields.iter().any(|g| &g.name == *f))
        {
            return Err(GenericError::Damping {
                field: field.clone(),
                message: format!("model `{}` has no such field", system.model),
            });
        }
        let damping = damping_matrix(&layout, &mass, &elastic, &params.damping_ratios)?;
        if damping.iter().any(|x| *x != 0.0) {
            g0 += &damping;
            for blk in &layout {
                let c = damping
                    .view((blk.offset, blk.offset), (blk.count, blk.count))
                    .into_owned();
                if c.iter().any(|x| *x != 0.0) {
                    builder.add(&[], 1.0, Slot::Qd, blk.offset, blk.offset, &c);
                }
            }
        }
        let solver = factorize(&mass)?;
        let structured = builder.finish(&full_layout, |b| solver.solve_mut(b));
        let poly = if product_tensors.is_empty() && free_products.is_empty() {
            None
        } else {
            let block = |name: &str| {
                full_layout
                    .iter()
                    .find(|b| b.field == name)
                    .map(|b| (b.offset, b.count))
                    .or_else(|| offset(name).map(|o| (o, 1)))
                    .ok_or_else(|| GenericError::UnknownField { field: name.into() })
            };
            let mut placed = Vec::with_capacity(product_tensors.len() + free_products.len());
            for term in free_products {
                if term.is_mass() && !term.motion.is_constant() {
                    return Err(GenericError::NonConstantMass {
                        equation: term.equation,
                        term: term.term,
                    });
                }
                placed.push(term);
            }
            for tt in product_tensors {
                let (kept, lowered) = split_free(
                    &tt.motion,
                    &free_of,
                    &speed_names,
                    n_elastic,
                    (tt.equation, tt.term),
                )?;
                let (row, rows) = block(&tt.row_field)?;
                let mut factors = Vec::with_capacity(tt.factors.len());
                for (p, c) in tt.factors.iter().enumerate() {
                    // Accelerations only as the first factor (canonical
                    // order, highest derivative first): the equations stay
                    // linear in them, which the mass solve needs.
                    if c.order > 2 || (c.order == 2 && p > 0) {
                        return Err(GenericError::InvalidCoordinateOrder {
                            field: c.field.clone(),
                            order: c.order,
                        });
                    }
                    let (offset, count) = block(&c.field)?;
                    factors.push(StateFactor {
                        offset,
                        count,
                        derivative: c.order,
                    });
                }
                let mut parts = lowered;
                if !kept.terms.is_empty() || tt.motion.terms.is_empty() {
                    parts.push(FreePart {
                        rest: kept,
                        free: Vec::new(),
                        accel: None,
                    });
                }
                for FreePart {
                    rest: motion,
                    free,
                    accel,
                } in parts
                {
                    check_signals(&motion, system.signals.len())?;
                    if let Some(a) = accel
                        && factors.first().is_some_and(|f| f.derivative == 2)
                    {
                        return Err(free_error(
                            tt.equation,
                            tt.term,
                            &speed_names[a - n_elastic],
                            "its rate multiplies an acceleration",
                        ));
                    }
                    let term = ProductTerm {
                        equation: tt.equation,
                        term: tt.term,
                        kind: tt.kind,
                        rows: row..row + rows,
                        factors: factors.clone(),
                        motion,
                        tensor: tt.tensor.clone(),
                        free,
                        accel,
                    };
                    if term.is_mass() && !term.motion.is_constant() {
                        return Err(GenericError::NonConstantMass {
                            equation: term.equation,
                            term: term.term,
                        });
                    }
                    placed.push(term);
                }
            }
            let mut mass_inv = DMatrix::identity(n, n);
            solver.solve_mut(&mut mass_inv);
            Poly::new(n, placed, &mass, mass_inv)
        };

        let mut outputs = Vec::new();
        let mut output_names = Vec::new();
        let (out_terms, out_tensors) = output_terms_with(system, &fields, &ctx)?;
        let state_offset = |c: &CoordRef| -> Result<usize, GenericError> {
            let base = match c.order {
                0 => 0,
                1 => n,
                order => {
                    return Err(GenericError::InvalidCoordinateOrder {
                        field: c.field.clone(),
                        order,
                    });
                }
            };
            Ok(base + offset(&c.field).unwrap_or(0))
        };
        for (o, output) in system.outputs.iter().enumerate() {
            output_names.push(intern(&output.name));
            let mut eval = OutputEval {
                constant: 0.0,
                linear: Vec::new(),
                quadratic: Vec::new(),
                higher: Vec::new(),
            };
            for ot in out_tensors.iter().filter(|t| t.output == o) {
                let offsets = ot
                    .coordinates
                    .iter()
                    .map(&state_offset)
                    .collect::<Result<Vec<_>, _>>()?;
                eval.higher.push((offsets, ot.tensor.clone()));
            }
            for om in out_terms.iter().filter(|t| t.output == o) {
                let mut state_offset = Vec::new();
                for c in &om.coordinates {
                    let base = match c.order {
                        0 => 0,
                        1 => n,
                        order => {
                            return Err(GenericError::InvalidCoordinateOrder {
                                field: c.field.clone(),
                                order,
                            });
                        }
                    };
                    state_offset.push(base + offset(&c.field).unwrap_or(0));
                }
                match state_offset.as_slice() {
                    [] => eval.constant += om.matrix[(0, 0)],
                    [a] => eval.linear.push((*a, om.matrix.column(0).into_owned())),
                    [a, b] => eval.quadratic.push((*a, *b, om.matrix.clone())),
                    _ => {}
                }
            }
            outputs.push(eval);
        }
        // Each free speed's value and angle, before the model's outputs
        // (the rigid motion first, as a scene's CSV orders its columns).
        let model_outputs = outputs.len();
        for c in &free_coordinates {
            for (name, at) in [(&c.speed, n + c.index), (&c.angle, c.index)] {
                output_names.push(intern(name));
                outputs.push(OutputEval {
                    constant: 0.0,
                    linear: vec![(at, DVector::from_element(1, 1.0))],
                    quadratic: Vec::new(),
                    higher: Vec::new(),
                });
            }
        }
        output_names.rotate_left(model_outputs);
        outputs.rotate_left(model_outputs);
        let constant_motion =
            varying.is_empty() && !poly.as_ref().is_some_and(Poly::is_time_varying);
        let time_invariant = params.time_invariant || constant_motion;
        Ok(GenericSystem {
            constant_motion,
            poly_scratch: Mutex::new(PolyScratch::new(if poly.is_some() { n } else { 0 })),
            poly,
            motion,
            layout,
            free_coordinates,
            n,
            mass,
            elastic,
            damping,
            k0,
            g0,
            f0,
            varying,
            terms,
            outputs,
            output_names,
            time_invariant,
            invariant_bound: OnceLock::new(),
            signals: system.signals.clone(),
            scratch: Mutex::new(Scratch {
                motion: vec![[0.0; 2]; system.signals.len() + 1],
                monomials: vec![0.0; 1 + structured.monomial_count()],
            }),
            structured,
        })
    }

    /// Declare (or deny) that the motion is constant in time, overriding
    /// [`Parameters::time_invariant`]. A system whose every motion factor is
    /// a pure number is time invariant whatever this says.
    #[must_use]
    pub fn with_time_invariant(mut self, time_invariant: bool) -> Self {
        self.time_invariant = time_invariant || self.constant_motion;
        self.invariant_bound = OnceLock::new();
        self
    }

    /// The prescribed motion.
    pub fn motion(&self) -> &M {
        &self.motion
    }

    /// The system's motion signals, in the order the motion source fills
    /// them ([`DerivedSystem::signals`]).
    #[must_use]
    pub fn signals(&self) -> &[String] {
        &self.signals
    }

    /// The motion values at `t`, one `[value, rate]` per signal (allocates;
    /// the right-hand side uses its own buffer).
    #[must_use]
    pub fn motion_values(&self, t: f64) -> Vec<[f64; 2]> {
        let mut values = vec![[0.0; 2]; self.signals.len()];
        self.motion.fill(t, &mut values);
        values
    }

    /// Number of coordinates (half the state dimension).
    #[must_use]
    pub fn coordinate_count(&self) -> usize {
        self.n
    }

    /// Where each (non-empty) field's coordinates sit in `q` (the elastic
    /// coordinates; the free speeds' angles follow them, see
    /// [`GenericSystem::free_coordinates`]).
    #[must_use]
    pub fn coordinate_layout(&self) -> &[CoordinateBlock] {
        &self.layout
    }

    /// The free rigid speeds' angles, after the elastic coordinates, in
    /// [`DerivedSystem::free_speeds`] order (empty without free speeds).
    #[must_use]
    pub fn free_coordinates(&self) -> &[FreeCoordinate] {
        &self.free_coordinates
    }

    /// The constant mass matrix `M`.
    #[must_use]
    pub fn mass_matrix(&self) -> &DMatrix<f64> {
        &self.mass
    }

    /// The elastic stiffness (terms of kind [`TermKind::Stiffness`]).
    #[must_use]
    pub fn elastic_stiffness(&self) -> &DMatrix<f64> {
        &self.elastic
    }

    /// The modal damping matrix `C` of [`Parameters::damping_ratios`] (zero
    /// without them); [`GenericSystem::gyroscopic_at`] includes it.
    #[must_use]
    pub fn damping_matrix(&self) -> &DMatrix<f64> {
        &self.damping
    }

    /// Every kept term's numeric matrix (see [`term_matrices`]).
    #[must_use]
    pub fn term_matrices(&self) -> &[TermMatrix] {
        &self.terms
    }

    fn accumulate(&self, target: Target, t: f64, dest: &mut DMatrix<f64>) {
        let values = self.motion_values(t);
        for v in self.varying.iter().filter(|v| v.target == target) {
            let f = v.motion.eval(&values);
            let mut block = dest.view_mut((v.row, v.col), v.matrix.shape());
            block += &v.matrix * f;
        }
    }

    /// The total stiffness `K(t)` (elastic plus motion-dependent).
    #[must_use]
    pub fn stiffness_at(&self, t: f64) -> DMatrix<f64> {
        let mut k = self.k0.clone();
        self.accumulate(Target::Stiffness, t, &mut k);
        k
    }

    /// The total velocity matrix `G(t)` (gyroscopic plus damping).
    #[must_use]
    pub fn gyroscopic_at(&self, t: f64) -> DMatrix<f64> {
        let mut g = self.g0.clone();
        self.accumulate(Target::Gyroscopic, t, &mut g);
        g
    }

    /// The forcing `F(t)`.
    #[must_use]
    pub fn forcing_at(&self, t: f64) -> DVector<f64> {
        let mut f = self.f0.clone();
        let values = self.motion_values(t);
        for v in self.varying.iter().filter(|v| v.target == Target::Forcing) {
            let factor = v.motion.eval(&values);
            f.rows_mut(v.row, v.matrix.nrows())
                .axpy(factor, &v.matrix.column(0), 1.0);
        }
        f
    }

    /// The mass matrix at state `y`: [`GenericSystem::mass_matrix`] plus the
    /// configuration-dependent entries of mass product terms (a
    /// higher-order model's, and a free speed's `dw q` terms in its column).
    /// Allocates; NaN for a state of the wrong length.
    #[must_use]
    pub fn mass_matrix_at(&self, y: &DVector<f64>) -> DMatrix<f64> {
        if y.len() != 2 * self.n {
            return DMatrix::from_element(self.n, self.n, f64::NAN);
        }
        match &self.poly {
            Some(p) if p.terms().iter().any(poly::ProductTerm::is_mass) => {
                p.mass_matrix_at(y.as_slice())
            }
            _ => self.mass.clone(),
        }
    }

    /// `1/2 qdot^T M qdot`: the kinetic energy of the elastic motion relative
    /// to the moving frame (NaN for a state of the wrong length). Above
    /// order 1 the mass matrix is the configuration's, `M(q)` (the Hessian of
    /// the relative kinetic energy in the rates, to the order kept).
    #[must_use]
    pub fn kinetic_energy(&self, y: &DVector<f64>) -> f64 {
        if y.len() != 2 * self.n {
            return f64::NAN;
        }
        let qd = y.rows(self.n, self.n);
        match &self.poly {
            Some(p) if p.terms().iter().any(poly::ProductTerm::is_mass) => {
                0.5 * qd.dot(&(p.mass_matrix_at(y.as_slice()) * qd))
            }
            _ => 0.5 * qd.dot(&(&self.mass * qd)),
        }
    }

    /// `1/2 q^T K_elastic q` (NaN for a state of the wrong length); above
    /// order 1 plus, for each elastic product term of degree `d` (kind
    /// [`TermKind::Stiffness`], constant factor, coordinates only) with
    /// force `f_d(q)`, `q . f_d / (d + 1)`: the strain energy whose gradient
    /// the elastic forces are (Kane's method derives them so).
    #[must_use]
    pub fn strain_energy(&self, y: &DVector<f64>) -> f64 {
        if y.len() != 2 * self.n {
            return f64::NAN;
        }
        let q = y.rows(0, self.n);
        let linear = 0.5 * q.dot(&(&self.elastic * q));
        match &self.poly {
            Some(p) => linear + p.strain_energy(y.as_slice()),
            None => linear,
        }
    }

    /// The terms with products of state variables, assembled (empty for a
    /// linear model; [`GenericSystem::term_matrices`] has the others).
    #[must_use]
    pub fn product_terms(&self) -> &[ProductTerm] {
        self.poly.as_ref().map_or(&[], Poly::terms)
    }

    /// Run `f` with the polynomial part's scratch (a fresh one if another
    /// thread holds it).
    fn with_poly_scratch<R>(&self, f: impl FnOnce(&mut PolyScratch) -> R) -> R {
        match self.poly_scratch.try_lock() {
            Ok(mut s) => f(&mut s),
            Err(_) => f(&mut PolyScratch::new(self.n)),
        }
    }

    /// The outputs for state `y`, in [`Outputs::output_names`] order.
    #[must_use]
    pub fn evaluate_outputs(&self, y: &DVector<f64>) -> Vec<f64> {
        let mut out = vec![0.0; self.outputs.len()];
        self.outputs_inplace(y, &mut out);
        out
    }

    /// Multiply-adds of one right-hand side when every motion monomial is
    /// nonzero (the structured form's nonzero blocks; monomials of signals
    /// at rest are skipped at run time), and the number of distinct motion
    /// monomials. For diagnostics and benchmarks.
    #[must_use]
    pub fn rhs_cost(&self) -> (usize, usize) {
        (
            self.structured.multiply_adds(),
            self.structured.monomial_count(),
        )
    }

    /// Call `f` with the padded motion values at `t`, flattened
    /// (`[1, 1, w_0, dw_0, w_1, ..]`, see [`structured::padded_index`]): on
    /// the stack for up to [`STACK_SIGNALS`] signals (no lock), else in the
    /// scratch buffer (or a fresh one if another thread holds it).
    #[inline]
    fn with_motion_values<R>(&self, t: f64, f: impl FnOnce(&[f64]) -> R) -> R {
        let k = self.signals.len();
        if k <= STACK_SIGNALS {
            let mut padded = [[0.0; 2]; STACK_SIGNALS + 1];
            padded[0] = [1.0; 2];
            self.motion.fill(t, &mut padded[1..=k]);
            return f(padded[..=k].as_flattened());
        }
        let mut guard = self.scratch.try_lock();
        let mut local;
        let padded: &mut [[f64; 2]] = match guard.as_deref_mut() {
            Ok(s) => &mut s.motion,
            Err(_) => {
                local = vec![[0.0; 2]; k + 1];
                &mut local
            }
        };
        padded[0] = [1.0; 2];
        padded[1..].fill([0.0; 2]);
        self.motion.fill(t, &mut padded[1..]);
        f(padded.as_flattened())
    }

    /// The spectral-radius bound at `t` (see
    /// [`FirstOrderSystem::spectral_radius_bound`]).
    fn radius_bound(&self, t: f64) -> Option<f64> {
        let mut guard = self.scratch.try_lock();
        let mut local;
        let Scratch {
            motion: padded,
            monomials: s,
        } = match guard.as_deref_mut() {
            Ok(s) => s,
            Err(_) => {
                local = Scratch {
                    motion: vec![[0.0; 2]; self.signals.len() + 1],
                    monomials: vec![0.0; 1 + self.structured.monomial_count()],
                };
                &mut local
            }
        };
        padded[0] = [1.0; 2];
        padded[1..].fill([0.0; 2]);
        self.motion.fill(t, &mut padded[1..]);
        let ext = padded.as_flattened();
        self.structured.monomial_values(ext, s);
        let (a, b) = self.structured.norm_bounds(s);
        let bound = 0.5 * (b + (b * b + 4.0 * a).sqrt());
        bound.is_finite().then_some(bound.max(1.0))
    }
}

/// The modal damping matrix of `ratios` (by field name) over `layout`: each
/// field's block from its diagonal blocks of `mass` and `elastic`
/// ([`damping::modal_damping`]); off-diagonal blocks stay zero.
///
/// # Errors
/// [`GenericError::Damping`]: blocks with no modes to damp. A ratio of a
/// field the layout lacks (zero modes, or left out by specialization) is
/// skipped: there is nothing to damp.
pub fn damping_matrix(
    layout: &[CoordinateBlock],
    mass: &DMatrix<f64>,
    elastic: &DMatrix<f64>,
    ratios: &BTreeMap<String, f64>,
) -> Result<DMatrix<f64>, GenericError> {
    let n = mass.nrows();
    let mut c = DMatrix::zeros(n, n);
    for (field, zeta) in ratios {
        let Some(blk) = layout.iter().find(|b| &b.field == field) else {
            continue;
        };
        let (o, k) = (blk.offset, blk.count);
        let m_ff = mass.view((o, o), (k, k)).into_owned();
        let k_ff = elastic.view((o, o), (k, k)).into_owned();
        let c_ff = damping::modal_damping(&m_ff, &k_ff, *zeta).map_err(|message| {
            GenericError::Damping {
                field: field.clone(),
                message,
            }
        })?;
        c.view_mut((o, o), (k, k)).copy_from(&c_ff);
    }
    Ok(c)
}

/// Cholesky when `M` is symmetric (to quadrature accuracy) and positive
/// definite, LU otherwise; refuse pivots below `n eps` of the largest.
fn factorize(mass: &DMatrix<f64>) -> Result<MassSolver, GenericError> {
    let n = mass.nrows();
    if n == 0 {
        return Ok(MassSolver::Lu(LU::new(DMatrix::zeros(0, 0))));
    }
    let threshold = (n as f64) * f64::EPSILON;
    let scale = mass.amax();
    let asym = (mass - mass.transpose()).amax();
    if !(scale.is_finite() && scale > 0.0) {
        return Err(GenericError::SingularMass { ratio: 0.0 });
    }
    if asym <= 1e-10 * scale {
        let sym = (mass + mass.transpose()) * 0.5;
        if let Some(c) = Cholesky::new(sym) {
            let d = c.l_dirty().diagonal();
            let (lo, hi) = (d.min(), d.max());
            let ratio = (lo * lo) / (hi * hi);
            if ratio > threshold {
                return Ok(MassSolver::Cholesky(c));
            }
            return Err(GenericError::SingularMass { ratio });
        }
    }
    let lu = LU::new(mass.clone());
    let d = lu.u().diagonal().map(f64::abs);
    let ratio = d.min() / d.max();
    if ratio > threshold && ratio.is_finite() {
        Ok(MassSolver::Lu(lu))
    } else {
        Err(GenericError::SingularMass { ratio })
    }
}

impl<M: MotionSource> FirstOrderSystem for GenericSystem<M> {
    type Dim = Dyn;

    fn dim(&self) -> Dyn {
        Dyn(2 * self.n)
    }

    /// `[qdot; M^-1 (F - G qdot - K q)]`, evaluated in the structured form
    /// `c_0 + A_0 y + sum_m s_m(t) (c_m + A_m y)` (no solve, no allocation;
    /// systems with more than 16 signals use an internal buffer, a new one
    /// only if another thread is using it). A state of the wrong length
    /// yields NaN.
    fn rhs_inplace(&self, t: f64, y: &DVector<f64>, dy: &mut DVector<f64>) {
        let n = self.n;
        if y.len() != 2 * n || dy.len() != 2 * n {
            dy.fill(f64::NAN);
            return;
        }
        let y = y.as_slice();
        let (dq, dqd) = dy.as_mut_slice().split_at_mut(n);
        dq.copy_from_slice(&y[n..]);
        if let Some(poly) = &self.poly {
            self.with_motion_values(t, |ext| {
                self.structured.qdd(ext, y, dqd);
                let values = ext.get(2..).unwrap_or(&[]).as_chunks::<2>().0;
                self.with_poly_scratch(|s| poly.accelerations(values, y, dqd, s));
            });
            return;
        }
        if self.structured.monomial_count() == 0 {
            // Nothing depends on the motion: do not evaluate it.
            self.structured.qdd(&[], y, dqd);
        } else {
            self.with_motion_values(t, |values| self.structured.qdd(values, y, dqd));
        }
    }

    /// From the same operators as the right-hand side (no allocation). With
    /// products of state variables: the Jacobian at `y = 0` (allocates).
    fn jacobian_inplace(&self, t: f64, jac: &mut DMatrix<f64>) {
        if self.poly.is_some() {
            return self.jacobian_at_inplace(t, &DVector::zeros(2 * self.n), jac);
        }
        let n = self.n;
        if jac.shape() != (2 * n, 2 * n) {
            jac.fill(f64::NAN);
            return;
        }
        jac.view_mut((0, 0), (n, 2 * n)).fill(0.0);
        jac.view_mut((0, n), (n, n)).fill_with_identity();
        let mut lower = jac.view_mut((n, 0), (n, 2 * n));
        self.with_motion_values(t, |values| self.structured.operator(values, &mut lower));
    }

    /// The linear part's operator, plus the polynomial part's
    /// `da/dq = -M(q)^-1 (K + dr/dq + (dM/dq) a)`,
    /// `da/dqd = -M(q)^-1 (G + dr/dqd + (dM/dqd) a)` (see `poly.rs`).
    fn jacobian_at_inplace(&self, t: f64, y: &DVector<f64>, jac: &mut DMatrix<f64>) {
        let Some(poly) = &self.poly else {
            return self.jacobian_inplace(t, jac);
        };
        let n = self.n;
        if jac.shape() != (2 * n, 2 * n) || y.len() != 2 * n {
            jac.fill(f64::NAN);
            return;
        }
        jac.view_mut((0, 0), (n, 2 * n)).fill(0.0);
        jac.view_mut((0, n), (n, n)).fill_with_identity();
        let y = y.as_slice();
        self.with_motion_values(t, |ext| {
            let values = ext.get(2..).unwrap_or(&[]).as_chunks::<2>().0;
            self.with_poly_scratch(|s| {
                let mut lower = std::mem::take(&mut s.lower);
                let mut b = std::mem::take(&mut s.b);
                self.structured
                    .operator(ext, &mut lower.view_mut((0, 0), (n, 2 * n)));
                self.structured.qdd(ext, y, b.as_mut_slice());
                poly.jacobian(values, y, b.as_slice(), &mut lower, s);
                jac.view_mut((n, 0), (n, 2 * n)).copy_from(&lower);
                s.lower = lower;
                s.b = b;
            });
        });
    }

    fn is_time_invariant(&self) -> bool {
        self.time_invariant
    }

    /// False when the model has products of state variables.
    fn is_affine(&self) -> bool {
        self.poly.is_none()
    }

    /// From `lambda^2 v + lambda B v + A v = 0` (`A = M^-1 K`, `B = M^-1 G`):
    /// `|lambda| <= (|B| + sqrt(|B|^2 + 4 |A|)) / 2` with Frobenius norms,
    /// which are scalar work per call: `|A(t)|^2 = s^T Gram s` over the
    /// monomial values `s` with the operators' Gram matrix precomputed (a
    /// time-invariant system computes the bound once).
    fn spectral_radius_bound(&self, t: f64) -> Option<f64> {
        if self.time_invariant {
            *self.invariant_bound.get_or_init(|| self.radius_bound(t))
        } else {
            self.radius_bound(t)
        }
    }
}

impl<M: MotionSource> Outputs for GenericSystem<M> {
    type OutDim = Dyn;

    fn output_names(&self) -> &[&'static str] {
        &self.output_names
    }

    /// Writes `min(out.len(), outputs)` values; NaN for a state of the
    /// wrong length.
    fn outputs_inplace(&self, y: &DVector<f64>, out: &mut [f64]) {
        if y.len() != 2 * self.n {
            out.fill(f64::NAN);
            return;
        }
        for (o, eval) in out.iter_mut().zip(&self.outputs) {
            let mut v = eval.constant;
            for (a, vec) in &eval.linear {
                v += vec.dot(&y.rows(*a, vec.len()));
            }
            for (a, b, m) in &eval.quadratic {
                let ya = y.rows(*a, m.nrows());
                let yb = y.rows(*b, m.ncols());
                v += ya.dot(&(m * yb));
            }
            for (offsets, tensor) in &eval.higher {
                let ys = y.as_slice();
                let mut vectors: [&[f64]; 4] = [&[]; 4];
                for (a, off) in offsets.iter().enumerate() {
                    vectors[a] = &ys[*off..*off + tensor.dims[a]];
                }
                v += contract_all(tensor, &vectors[..offsets.len()]);
            }
            *o = v;
        }
    }
}

/// The elastic displacement components (the model's outputs, e.g. `u1 u2 u3`)
/// at any station `x` of the body, for state `y = [q; qdot]` laid out as in
/// [`GenericSystem::coordinate_layout`]. HDV's `u1` includes the quadratic
/// shortening `-1/2 int_0^x (u2'^2 + u3'^2)`, as its description defines it.
///
/// The derived outputs are the displacement at the body's end; this
/// evaluates the same expressions at `x` instead (kernels are assembled on
/// each call: meant for post-processing, not for the right-hand side).
///
/// Returns `(output name without its tip_ prefix, value)` pairs.
///
/// # Errors
/// As [`output_matrices`]; `x` outside the body is allowed (the expressions
/// are polynomials and mode functions, defined everywhere) but must be finite.
pub fn displacement_at(
    system: &DerivedSystem,
    params: &Parameters,
    y: &DVector<f64>,
    x: f64,
) -> Result<Vec<(String, f64)>, GenericError> {
    use crate::ir::{Domain, Rational, WeightMonomial, WeightPoly};
    if !x.is_finite() {
        return Err(GenericError::Domain(AssembleError::InvalidDomain {
            reason: format!("station x = {x} is not finite"),
        }));
    }
    const STATION: &str = "__kanegen_station_x";
    let mut moved = system.clone();
    let station = WeightPoly {
        terms: vec![WeightMonomial {
            coeff: Rational::ONE,
            x_power: 0,
            constants: vec![(STATION.to_string(), 1)],
        }],
    };
    for o in &mut moved.outputs {
        for t in &mut o.terms {
            if let Domain::Point { at } = &mut t.kernel.domain {
                *at = station.clone();
            }
        }
    }
    let mut p = params.clone();
    p.constants.insert(STATION.to_string(), x);
    let fields = resolve_fields(system, params)?;
    let mut offsets = BTreeMap::new();
    let mut n = 0;
    for f in &fields {
        if f.count > 0 {
            offsets.insert(f.name.clone(), (n, f.count));
            n += f.count;
        }
    }
    let mut values = vec![0.0; system.outputs.len()];
    let q = |c: &CoordRef| -> Option<nalgebra::DVectorView<'_, f64>> {
        let (off, count) = *offsets.get(&c.field)?;
        let base = if c.order == 0 { 0 } else { n };
        (y.len() >= base + off + count).then(|| y.rows(base + off, count))
    };
    let fields = resolve_fields(&moved, &p)?;
    let ctx = context(&moved, &p, &fields)?;
    let (matrices, tensors) = output_terms_with(&moved, &fields, &ctx)?;
    for t in tensors {
        let vectors: Option<Vec<&[f64]>> = t
            .coordinates
            .iter()
            .map(|c| q(c).map(|v| v.data.into_slice()))
            .collect();
        if let Some(vectors) = vectors {
            values[t.output] += contract_all(&t.tensor, &vectors);
        }
    }
    for m in matrices {
        let v = match m.coordinates.as_slice() {
            [] => m.matrix[(0, 0)],
            [a] => q(a).map_or(0.0, |qa| m.matrix.column(0).dot(&qa)),
            [a, b] => match (q(a), q(b)) {
                (Some(qa), Some(qb)) => qa.dot(&(&m.matrix * qb)),
                _ => 0.0,
            },
            _ => 0.0,
        };
        values[m.output] += v;
    }
    Ok(system
        .outputs
        .iter()
        .zip(values)
        .map(|(o, v)| {
            (
                o.name.strip_prefix("tip_").unwrap_or(&o.name).to_string(),
                v,
            )
        })
        .collect())
}
