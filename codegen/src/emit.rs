//! Emission: a [`Specialized`] system to Rust tokens (`quote!`), and the
//! tokens of a file to formatted source (`syn` + `prettyplease`) with the
//! `@generated` header.
//!
//! # What a kernel looks like
//!
//! For each kept field `a` with `n_a` modes, the coordinates `q_a` sit at a
//! fixed offset of `q` (`n = sum n_a`), and the state is `y = [q; qdot]`
//! (`N = 2 n`). Every surviving term's motion factor is split into
//! monomials; the scene's known values are folded in ([`crate::specialize::fold_monomial`]);
//! monomials are grouped by their time-varying part (`1`, `w3`, `w3^2`,
//! `dw3`, ...). Each group `g` gets the physical matrices `K_g` (multiplying
//! `q`), `G_g` (multiplying `qdot`) and `F_g` (forcing), and the
//! pre-multiplied `A_g = -M^-1 [K_g G_g]` and `B_g = M^-1 F_g`, so that
//!
//! ```text
//! qdd = sum_g c_g(t) (A_g y + B_g),   c_g = the group's monomial at t
//! ```
//!
//! is a handful of fixed-size `gemv`/`axpy` calls. With beam properties
//! baked, the physical matrices are literals and `M^-1`, `A_g`, `B_g` are
//! computed by `const fn`s at compile time
//! ([`kanegen_runtime::kernels`]); with run-time beam properties everything
//! is assembled once in the constructor through the runtime's quadrature.

use crate::plan::{
    Contribution, Factors, MotionGroup, MotionPlan, Poly, ProductContribution, Slot, signal_vars,
};
use crate::scene::SignalClass;
use crate::specialize::{Specialized, signal_name};
use kanegen_runtime::generic::{OutputMatrix, OutputTensor, TermMatrix};
use kanegen_runtime::ir::{
    CoordRef, DerivedSystem, Domain, EquationFamily, FieldInfo, Index, Integrand, Kernel,
    ModeFactor, MotionMonomial, MotionPoly, Output, OutputTerm, Rational, SignalRef, Term,
    TermKind, WeightMonomial, WeightPoly,
};
use proc_macro2::{Ident, TokenStream};
use quote::{format_ident, quote};
use std::collections::{BTreeMap, BTreeSet};

/// A failure to emit a kernel.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EmitError {
    /// The model has free rigid speeds, which the C export does not handle
    /// (the Rust kernels do).
    #[error(
        "model `{model}`: free speeds are not supported by the C export (free: {speeds}); use the Rust kernels (build.rs)"
    )]
    FreeSpeeds {
        /// Model name.
        model: String,
        /// The free speeds' names.
        speeds: String,
    },
    /// A system with free speeds that the free-speed kernels cannot emit
    /// (run-time beam properties, run-time constant signals, a use of a
    /// free speed that is not linear in the accelerations).
    #[error("model `{model}` (free speeds {speeds}): {message}")]
    FreeSpeedKernel {
        /// Model name.
        model: String,
        /// The free speeds' names.
        speeds: String,
        /// What cannot be emitted.
        message: String,
    },
    /// A term multiplying accelerations has a motion-dependent factor.
    #[error("model `{model}`: {term}: a mass term must have a constant motion factor")]
    NonConstantMass {
        /// Model name.
        model: String,
        /// The term, rendered.
        term: String,
    },
    /// A coordinate's time-derivative order cannot be used where it appears.
    #[error("model `{model}`: {what}: time-derivative order {order} is not supported here")]
    UnsupportedOrder {
        /// Model name.
        model: String,
        /// The term or output, rendered.
        what: String,
        /// The order.
        order: u8,
    },
    /// A term of degree 2 or more (a higher-order model's product of
    /// coordinates) where only linear terms can be emitted.
    #[error("model `{model}` (order {order}): {term}: {reason}")]
    ProductTerms {
        /// Model.
        model: String,
        /// The model's order.
        order: u8,
        /// The first such term, rendered.
        term: String,
        /// Why it cannot be emitted here, and what to use instead.
        reason: String,
    },
    /// Nothing is left to integrate.
    #[error(
        "no degree of freedom is left (every field of model `{model}` was dropped for scene `{scene}`); \
         check the wanted outputs and the initially nonzero fields"
    )]
    Empty {
        /// Model.
        model: String,
        /// Scene.
        scene: String,
    },
    /// A baked kernel value is missing or not finite.
    #[error("model `{model}`: {what}: {message}")]
    KernelValue {
        /// Model.
        model: String,
        /// The term, rendered.
        what: String,
        /// What is wrong.
        message: String,
    },
    /// The baked mass matrix is singular.
    #[error("model `{model}`: the mass matrix of the kept coordinates is singular")]
    SingularMass {
        /// Model.
        model: String,
    },
    /// A name cannot be turned into a Rust identifier.
    #[error("`{name}` cannot be used as a Rust identifier ({what})")]
    BadIdentifier {
        /// The name.
        name: String,
        /// What it names.
        what: String,
    },
    /// The emitted tokens do not parse (a generator bug).
    #[error("internal error: the generated tokens do not parse: {message}")]
    Unparsable {
        /// The parser's message.
        message: String,
        /// The raw tokens, for inspection.
        tokens: String,
    },
}

/// Numeric values for a kernel whose beam properties are baked at build time.
#[derive(Clone, Copy, Debug)]
pub struct BakedValues<'a> {
    /// Every term's matrix, from [`kanegen_runtime::generic::term_matrices`]
    /// applied to the specialized system.
    pub terms: &'a [TermMatrix],
    /// Every output term's matrix, from
    /// [`kanegen_runtime::generic::output_matrices`] (terms of up to two
    /// coordinates, see [`output_values`]).
    pub outputs: &'a [OutputMatrix],
    /// The tensor of every output term of three or four coordinates (a
    /// higher-order model's outputs are of degree up to `order + 1`), from
    /// [`output_values`]; empty for a linear model.
    pub output_tensors: &'a [OutputTensor],
    /// The modal damping matrix of the scene's `[damping]` (n x n over the
    /// kept coordinates, from
    /// [`kanegen_runtime::generic::GenericSystem::damping_matrix`]), added
    /// to the constant group's velocity matrix; `None`: undamped.
    pub damping: Option<&'a kanegen_runtime::nalgebra::DMatrix<f64>>,
    /// The kernel tensor of every term of degree 2 or more (a higher-order
    /// model's products of coordinates), from [`product_tensors`]; empty
    /// for a linear model.
    pub tensors: &'a [TermTensor],
}

/// The numeric tensor of one term with products of coordinates: index `I`
/// over the row field, `J`, `K`, `L` over the term's factors
/// ([`Term::factors`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TermTensor {
    /// Equation family index.
    pub equation: usize,
    /// Term index within the family.
    pub term: usize,
    /// The values.
    pub tensor: kanegen_runtime::assemble::KernelTensor,
}

/// `system` without its terms of degree 2 or more: the linear part, whose
/// mass and stiffness define, e.g., the modal damping.
#[must_use]
pub fn linear_part(system: &DerivedSystem) -> DerivedSystem {
    let mut lin = system.clone();
    for eq in &mut lin.equations {
        eq.terms.retain(|t| t.products.is_empty());
    }
    lin
}

/// [`kanegen_runtime::generic::term_matrices`] of the terms of degree at
/// most 1 (indexed as in `system`): the matrices a kernel bakes beside the
/// [`product_tensors`] of a higher-order model. Identical to
/// `term_matrices` for a linear model.
///
/// # Errors
/// As `term_matrices`.
pub fn linear_term_matrices(
    system: &DerivedSystem,
    params: &kanegen_runtime::generic::Parameters,
) -> Result<Vec<TermMatrix>, kanegen_runtime::generic::GenericError> {
    use kanegen_runtime::generic::GenericError;
    let kept: Vec<Vec<usize>> = system
        .equations
        .iter()
        .map(|e| {
            (0..e.terms.len())
                .filter(|t| e.terms[*t].products.is_empty())
                .collect()
        })
        .collect();
    if kept
        .iter()
        .zip(&system.equations)
        .all(|(k, e)| k.len() == e.terms.len())
    {
        return kanegen_runtime::generic::term_matrices(system, params);
    }
    let back = |e: usize, t: usize| kept.get(e).and_then(|k| k.get(t)).copied().unwrap_or(t);
    let mut out =
        kanegen_runtime::generic::term_matrices(&linear_part(system), params).map_err(|err| {
            match err {
                GenericError::Assemble {
                    equation,
                    term,
                    source,
                } => GenericError::Assemble {
                    equation,
                    term: back(equation, term),
                    source,
                },
                other => other,
            }
        })?;
    for m in &mut out {
        m.term = back(m.equation, m.term);
    }
    Ok(out)
}

/// The numeric values of every output term of `system` (a specialized
/// system): terms of up to two coordinates as matrices, indexed as in
/// `system` (what [`kanegen_runtime::generic::output_matrices`] gives for a
/// linear model), and the longer terms of a higher-order model (the
/// foreshortening of the tip to degree `order + 1`) as tensors, which
/// `output_matrices` refuses. Terms of zero-mode fields are left out.
///
/// # Errors
/// As `output_matrices`.
pub fn output_values(
    system: &DerivedSystem,
    params: &kanegen_runtime::generic::Parameters,
) -> Result<(Vec<OutputMatrix>, Vec<OutputTensor>), kanegen_runtime::generic::GenericError> {
    use kanegen_runtime::generic::{output_matrices, output_tensors};
    let kept: Vec<Vec<usize>> = system
        .outputs
        .iter()
        .map(|o| {
            (0..o.terms.len())
                .filter(|t| o.terms[*t].coordinates.len() <= 2)
                .collect()
        })
        .collect();
    if kept
        .iter()
        .zip(&system.outputs)
        .all(|(k, o)| k.len() == o.terms.len())
    {
        return Ok((output_matrices(system, params)?, Vec::new()));
    }
    let mut short = system.clone();
    for o in &mut short.outputs {
        o.terms.retain(|t| t.coordinates.len() <= 2);
    }
    let back = |o: usize, t: usize| kept.get(o).and_then(|k| k.get(t)).copied().unwrap_or(t);
    // (An assembly error names the output, not the term: nothing to renumber.)
    let mut matrices = output_matrices(&short, params)?;
    for m in &mut matrices {
        m.term = back(m.output, m.term);
    }
    let tensors = output_tensors(system, params)?
        .into_iter()
        .filter(|t| t.coordinates.len() > 2)
        .collect();
    Ok((matrices, tensors))
}

/// The kernel tensors of every term of degree 2 or more of `system` (a
/// specialized system), evaluated with the same constants, families, mode
/// counts and quadrature as [`kanegen_runtime::generic::term_matrices`]:
/// what a kernel with baked beam properties bakes for its products of
/// coordinates. Terms of zero-mode fields are left out.
///
/// # Errors
/// An unknown family or field, a missing mode count, a kernel that cannot
/// be evaluated.
pub fn product_tensors(
    system: &DerivedSystem,
    params: &kanegen_runtime::generic::Parameters,
) -> Result<Vec<TermTensor>, kanegen_runtime::generic::GenericError> {
    use kanegen_runtime::generic::GenericError;
    if !system
        .equations
        .iter()
        .any(|e| e.terms.iter().any(|t| !t.products.is_empty()))
    {
        return Ok(Vec::new());
    }
    let mut families = Vec::new();
    for f in &system.fields {
        let family: std::sync::Arc<dyn kanegen_runtime::modes::ModeFamily> =
            match params.families.get(&f.name) {
                Some(fam) => std::sync::Arc::clone(fam),
                None => kanegen_runtime::modes::family_by_name(&f.family)
                    .map(std::sync::Arc::from)
                    .ok_or_else(|| GenericError::UnknownFamily {
                        field: f.name.clone(),
                        family: f.family.clone(),
                    })?,
            };
        let count = params
            .mode_counts
            .get(&f.name)
            .or_else(|| params.mode_counts.get(&f.count))
            .copied()
            .ok_or_else(|| GenericError::MissingModeCount {
                field: f.name.clone(),
                count: f.count.clone(),
            })?;
        families.push((f.name.clone(), family, count));
    }
    let mut ctx = kanegen_runtime::assemble::KernelContext::new(system, params.constants.clone())
        .map_err(GenericError::Domain)?
        .with_options(params.quadrature);
    for (name, family, count) in &families {
        ctx.add_field(name.clone(), family.as_ref(), *count);
    }
    let count = |name: &str| {
        families
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, _, c)| *c)
            .ok_or_else(|| GenericError::UnknownField { field: name.into() })
    };
    let mut out = Vec::new();
    let free_names = kanegen_runtime::ir::free_speed_names(system);
    for (e, family) in system.equations.iter().enumerate() {
        // A free speed's equation: one row, kernels without index `I`.
        let free_row = free_names.contains(&family.field);
        if !free_row && count(&family.field)? == 0 {
            continue;
        }
        let row = (!free_row).then_some(family.field.as_str());
        for (t, term) in family.terms.iter().enumerate() {
            if term.products.is_empty() {
                continue;
            }
            let fields: Vec<&str> = term.factors().map(|c| c.field.as_str()).collect();
            let mut empty = false;
            for f in &fields {
                empty |= count(f)? == 0;
            }
            if empty {
                continue;
            }
            let tensor = kanegen_runtime::assemble::kernel_tensor(&term.kernel, row, &fields, &ctx)
                .map_err(|source| GenericError::Assemble {
                    equation: e,
                    term: t,
                    source,
                })?;
            out.push(TermTensor {
                equation: e,
                term: t,
                tensor,
            });
        }
    }
    Ok(out)
}

/// Options of [`emit_kernel`].
#[derive(Clone, Debug)]
pub struct EmitOptions<'a> {
    /// Name of the generated type (CamelCase).
    pub type_name: String,
    /// `Some`: beam properties baked (literals); `None`: run-time parameters
    /// of the constructor.
    pub baked: Option<BakedValues<'a>>,
}

/// What was emitted for one kernel.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelSummary {
    /// The generated type.
    pub type_name: String,
    /// Scene name.
    pub scene: String,
    /// State dimension `N`.
    pub state_dim: usize,
    /// Kept fields with their mode counts.
    pub fields: Vec<(String, usize)>,
    /// Whether the system is linear time-invariant.
    pub time_invariant: bool,
    /// Signals (and rates) read from the motion source at run time.
    pub varying: Vec<String>,
    /// Constructor parameters for constant signals (and rates).
    pub parameters: Vec<String>,
    /// Names of the motion groups (`1`, `w3`, `w3^2`, ...).
    pub groups: Vec<String>,
    /// Wanted outputs.
    pub outputs: Vec<String>,
    /// Whether beam properties are baked.
    pub baked: bool,
    /// The model's order (1: linear; more: products of coordinates).
    pub order: u8,
    /// Nonzero baked entries of the product terms (0 for a linear kernel).
    pub product_entries: usize,
}

/// An emitted kernel: its items and a summary.
#[derive(Clone, Debug)]
pub struct EmittedKernel {
    /// The items (struct and impls).
    pub tokens: TokenStream,
    /// What they are.
    pub summary: KernelSummary,
}

impl Group {
    fn is_const(&self) -> bool {
        self.poly.len() == 1 && self.poly[0].0.is_empty()
    }
}

#[derive(Clone, Debug)]
struct Group {
    /// The group's motion factor.
    poly: Poly,
    /// Name fragment (`CONST`, `W3_2`, `P0`).
    name: String,
    /// Rendered motion factor (`1`, `w3^2`, `w1^2 + w3^2`).
    label: String,
    slots: BTreeMap<Slot, Vec<Contribution>>,
    /// Baked: dense values per (slot, params) part, zero parts removed.
    parts: BTreeMap<Slot, Vec<(Factors, Vec<f64>)>>,
}

/// How one half (`q` or `qdot` columns) of a group's `A_g` is applied.
#[derive(Clone, Debug)]
enum HalfLayout {
    /// One `gemv` over the whole half.
    Dense,
    /// Block by block: `(row field, column field)`.
    Blocks(Vec<(usize, usize)>),
}

/// How a group's `A_g` is applied.
#[derive(Clone, Debug)]
enum BlockLayout {
    /// One `gemv` over `[q; qdot]`.
    Dense,
    /// Per half (absent, dense or blockwise).
    Halves([Option<HalfLayout>; 2]),
}

#[derive(Clone, Debug)]
struct Param {
    signal: u8,
    derivative: u8,
    name: String,
}

struct Plan<'s> {
    spec: &'s Specialized,
    counts: Vec<usize>,
    offsets: Vec<usize>,
    n: usize,
    mass: Vec<Contribution>,
    groups: Vec<Group>,
    params: Vec<Param>,
    /// Per-signal variable names (lower-case identifiers).
    signal_vars: Vec<[String; 2]>,
    baked: Option<BakedValues<'s>>,
    mass_values: Vec<f64>,
    /// Fields with modal damping (their diagonal blocks of the constant
    /// group's velocity matrix are nonzero without a term of their own).
    damped_fields: Vec<usize>,
    type_name: String,
    /// The terms of degree 2 and more.
    products: Vec<ProductContribution>,
    /// Their baked sparse entries, by motion factor.
    nonlinear: Vec<ProductGroup>,
    /// Tensor entries left out as numerically zero.
    dropped_entries: usize,
}

/// A factor's place in one sparse entry of a product term.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct EntryKey {
    /// Row (coordinate index `0..n`).
    row: usize,
    /// `Some(column)`: an entry of the state-dependent mass matrix (the
    /// factor `qdd_j`); `None`: an entry of the residual.
    mass_col: Option<usize>,
    /// The other factors' state indices (`q` at `0..n`, `qdot` at
    /// `n..2n`), sorted: products commute, so permutations merge.
    state: Vec<usize>,
}

/// The product terms that share one motion factor, baked into sparse
/// entries: `r_row += c(t) * v * prod y[state]` (residual) or `M(q)[row,
/// col] += c * v * prod y[state]` (mass).
#[derive(Clone, Debug)]
struct ProductGroup {
    /// The time-varying part of the motion factor.
    poly: Poly,
    /// Its run-time constant parameter factors.
    params: Factors,
    /// Name fragment (`N0`, `N1`, ...).
    name: String,
    /// The terms, rendered.
    terms: Vec<String>,
    /// The entries, merged.
    entries: BTreeMap<EntryKey, f64>,
}

pub(crate) fn ident(name: &str, what: &str) -> Result<Ident, EmitError> {
    syn::parse_str::<Ident>(name).map_err(|_| EmitError::BadIdentifier {
        name: name.into(),
        what: what.into(),
    })
}

pub(crate) fn lit(v: f64) -> TokenStream {
    // `{:?}` is the shortest representation that round-trips, and always a
    // valid float literal (`1.0`, `0.1`, `1e-7`, `-3.5e20`).
    let s = format!("{v:?}");
    s.parse().unwrap_or_else(|_| quote!(::core::f64::NAN))
}

pub(crate) fn usize_lit(v: usize) -> TokenStream {
    let l = proc_macro2::Literal::usize_unsuffixed(v);
    quote!(#l)
}

pub(crate) fn doc(text: &str) -> TokenStream {
    let lines: Vec<TokenStream> = text
        .lines()
        .map(|l| {
            let l = format!(" {l}");
            let l = if l.trim().is_empty() {
                String::new()
            } else {
                l
            };
            quote!(#[doc = #l])
        })
        .collect();
    quote!(#(#lines)*)
}

/// CamelCase of a snake-case (or any) name: `hdv_spin_up` to `HdvSpinUp`.
#[must_use]
pub fn camel_case(name: &str) -> String {
    let mut out = String::new();
    for part in name.split(|c: char| !c.is_ascii_alphanumeric()) {
        let mut cs = part.chars();
        if let Some(c) = cs.next() {
            out.push(c.to_ascii_uppercase());
            out.extend(cs);
        }
    }
    if out.chars().next().is_some_and(|c| c.is_ascii_digit()) {
        out.insert(0, 'K');
    }
    out
}

impl<'s> Plan<'s> {
    fn new(spec: &'s Specialized, opts: &EmitOptions<'s>) -> Result<Plan<'s>, EmitError> {
        let sys = &spec.system;
        let MotionPlan {
            counts,
            offsets,
            n,
            mass,
            groups,
            products,
        } = MotionPlan::new(spec)?;
        if let Some(p) = products.first()
            && opts.baked.is_none()
        {
            return Err(EmitError::ProductTerms {
                model: sys.model.clone(),
                order: sys.order,
                term: p.what.clone(),
                reason: "kernels of a higher-order model need baked beam properties \
                         (`Config::constants`); with run-time constants use the generic path"
                    .into(),
            });
        }
        let signal_vars = signal_vars(sys);
        let mut params = Vec::new();
        for (k, class) in spec.signal_classes.iter().enumerate() {
            let d = match class {
                SignalClass::Constant(None) => 0,
                SignalClass::ConstantRate(None) => 1,
                _ => continue,
            };
            params.push(Param {
                signal: k as u8,
                derivative: d,
                name: signal_vars[k][d as usize].clone(),
            });
        }

        let mut plan = Plan {
            spec,
            counts,
            offsets,
            n,
            mass,
            groups: Vec::new(),
            params,
            signal_vars,
            baked: opts.baked,
            mass_values: Vec::new(),
            damped_fields: Vec::new(),
            type_name: opts.type_name.clone(),
            products,
            nonlinear: Vec::new(),
            dropped_entries: 0,
        };
        let mut polys = 0;
        for MotionGroup { poly, slots } in groups {
            let name = if poly.len() == 1 {
                plan.suffix(&poly[0].0)
            } else {
                polys += 1;
                format!("P{}", polys - 1)
            };
            let label = plan.render_poly(&poly);
            plan.groups.push(Group {
                poly,
                name,
                label,
                slots,
                parts: BTreeMap::new(),
            });
        }
        if let Some(b) = opts.baked {
            plan.bake(b)?;
            plan.bake_products(b)?;
        }
        Ok(plan)
    }

    fn model(&self) -> &str {
        &self.spec.system.model
    }

    fn term_matrix<'b>(
        &self,
        b: &BakedValues<'b>,
        c: &Contribution,
    ) -> Result<&'b TermMatrix, EmitError> {
        b.terms
            .iter()
            .find(|m| m.equation == c.e && m.term == c.t)
            .ok_or_else(|| EmitError::KernelValue {
                model: self.model().into(),
                what: c.what.clone(),
                message: "no numeric matrix was supplied for this term".into(),
            })
    }

    /// Dense row-major sum of contributions (`n x n`, or `n` for forcing).
    fn dense(
        &self,
        b: &BakedValues<'_>,
        cs: &[&Contribution],
        vector: bool,
    ) -> Result<Vec<f64>, EmitError> {
        let n = self.n;
        let cols = if vector { 1 } else { n };
        let mut out = vec![0.0; n * cols];
        for c in cs {
            let m = &self.term_matrix(b, c)?.matrix;
            let r0 = self.offsets[c.row];
            let c0 = c.col.map_or(0, |k| self.offsets[k]);
            let (nr, nc) = (self.counts[c.row], c.col.map_or(1, |k| self.counts[k]));
            if m.nrows() != nr || m.ncols() != nc {
                return Err(EmitError::KernelValue {
                    model: self.model().into(),
                    what: c.what.clone(),
                    message: format!(
                        "expected a {nr} x {nc} matrix, got {} x {}",
                        m.nrows(),
                        m.ncols()
                    ),
                });
            }
            for i in 0..nr {
                for j in 0..nc {
                    let v = m[(i, j)];
                    if !v.is_finite() {
                        return Err(EmitError::KernelValue {
                            model: self.model().into(),
                            what: c.what.clone(),
                            message: format!("entry ({i}, {j}) is {v}"),
                        });
                    }
                    out[(r0 + i) * cols + c0 + j] += c.coeff * v;
                }
            }
        }
        Ok(out)
    }

    fn bake(&mut self, b: BakedValues<'s>) -> Result<(), EmitError> {
        let mass: Vec<&Contribution> = self.mass.iter().collect();
        self.mass_values = self.dense(&b, &mass, false)?;
        if !invertible(&self.mass_values, self.n) {
            return Err(EmitError::SingularMass {
                model: self.model().into(),
            });
        }
        let mut groups = std::mem::take(&mut self.groups);
        for g in &mut groups {
            for (slot, cs) in &g.slots {
                let mut by_params: BTreeMap<Factors, Vec<&Contribution>> = BTreeMap::new();
                for c in cs {
                    by_params.entry(c.params.clone()).or_default().push(c);
                }
                let mut parts = Vec::new();
                for (p, cs) in by_params {
                    let v = self.dense(&b, &cs, *slot == Slot::F)?;
                    if v.iter().any(|x| *x != 0.0) {
                        parts.push((p, v));
                    }
                }
                if !parts.is_empty() {
                    g.parts.insert(*slot, parts);
                }
            }
        }
        if let Some(c) = b.damping.filter(|c| c.iter().any(|x| *x != 0.0)) {
            let n = self.n;
            if c.shape() != (n, n) || c.iter().any(|x| !x.is_finite()) {
                return Err(EmitError::KernelValue {
                    model: self.model().into(),
                    what: "the modal damping matrix".into(),
                    message: format!("expected {n} x {n} finite entries, got {:?}", c.shape()),
                });
            }
            let Some(g) = groups.iter_mut().find(|g| g.is_const()) else {
                return Err(EmitError::KernelValue {
                    model: self.model().into(),
                    what: "the modal damping matrix".into(),
                    message: "no constant motion group to carry it".into(),
                });
            };
            let parts = g.parts.entry(Slot::G).or_default();
            let values = match parts.iter_mut().find(|(p, _)| p.is_empty()) {
                Some((_, v)) => v,
                None => {
                    parts.push((Vec::new(), vec![0.0; n * n]));
                    &mut parts.last_mut().expect("just pushed").1
                }
            };
            for i in 0..n {
                for j in 0..n {
                    values[i * n + j] += c[(i, j)];
                }
            }
            self.damped_fields = (0..self.counts.len())
                .filter(|&f| {
                    let (o, k) = (self.offsets[f], self.counts[f]);
                    k > 0 && c.view((o, o), (k, k)).iter().any(|x| *x != 0.0)
                })
                .collect();
        }
        self.groups = groups;
        Ok(())
    }

    /// Bake the product terms into sparse entries grouped by motion
    /// factor, leaving out numerically zero ones: a tensor entry below
    /// `1e-13` of its term's largest (the quadrature's relative accuracy)
    /// is indistinguishable from zero, and most entries of a cubic kernel
    /// vanish by symmetry or mode orthogonality.
    fn bake_products(&mut self, b: BakedValues<'s>) -> Result<(), EmitError> {
        type Key = (Factors, Vec<(Factors, u64)>);
        // Groups in order of first appearance (the term table's order).
        let mut index: BTreeMap<Key, usize> = BTreeMap::new();
        let mut groups: Vec<ProductGroup> = Vec::new();
        let n = self.n;
        let products = std::mem::take(&mut self.products);
        for p in &products {
            let tensor = b
                .tensors
                .iter()
                .find(|m| m.equation == p.e && m.term == p.t)
                .map(|m| &m.tensor)
                .ok_or_else(|| EmitError::KernelValue {
                    model: self.model().into(),
                    what: p.what.clone(),
                    message: "no numeric tensor was supplied for this term".into(),
                })?;
            let mut dims = [self.counts[p.row], 1, 1, 1];
            for (k, (f, _)) in p.factors.iter().enumerate() {
                dims[k + 1] = self.counts[*f];
            }
            if tensor.dims != dims || tensor.data.len() != dims.iter().product::<usize>() {
                return Err(EmitError::KernelValue {
                    model: self.model().into(),
                    what: p.what.clone(),
                    message: format!(
                        "expected a tensor of extents {dims:?}, got {:?}",
                        tensor.dims
                    ),
                });
            }
            if let Some(v) = tensor.data.iter().find(|v| !v.is_finite()) {
                return Err(EmitError::KernelValue {
                    model: self.model().into(),
                    what: p.what.clone(),
                    message: format!("an entry is {v}"),
                });
            }
            // The term's motion factor, split like the linear terms'.
            let param_free = p.motion.keys().all(|(q, _)| q.is_empty());
            let mut shares: Vec<(Key, f64)> = Vec::new();
            if p.motion.len() > 1 && param_free {
                let lead = *p.motion.values().next().unwrap_or(&1.0);
                let poly = p
                    .motion
                    .iter()
                    .map(|((_, v), c)| (v.clone(), (c / lead).to_bits()))
                    .collect();
                shares.push(((Vec::new(), poly), lead));
            } else {
                for ((q, v), c) in &p.motion {
                    shares.push(((q.clone(), vec![(v.clone(), 1.0f64.to_bits())]), *c));
                }
            }
            let mut merged: BTreeMap<EntryKey, f64> = BTreeMap::new();
            let mut idx = [0usize; 4];
            for (flat, v) in tensor.data.iter().enumerate() {
                let mut rest = flat;
                for a in (0..4).rev() {
                    idx[a] = rest % dims[a];
                    rest /= dims[a];
                }
                if *v == 0.0 {
                    continue;
                }
                let mut mass_col = None;
                let mut state = Vec::new();
                for (k, (f, order)) in p.factors.iter().enumerate() {
                    let c = self.offsets[*f] + idx[k + 1];
                    match order {
                        2 => mass_col = Some(c),
                        o => state.push(usize::from(*o) * n + c),
                    }
                }
                state.sort_unstable();
                *merged
                    .entry(EntryKey {
                        row: self.offsets[p.row] + idx[0],
                        mass_col,
                        state,
                    })
                    .or_default() += v;
            }
            let scale = merged.values().fold(0.0f64, |m, v| m.max(v.abs()));
            let before = tensor.data.len();
            merged.retain(|_, v| v.abs() > 1e-13 * scale);
            self.dropped_entries += before - merged.len();
            for (key, c) in shares {
                let k = *index.entry(key.clone()).or_insert_with(|| {
                    groups.push(ProductGroup {
                        poly: key
                            .1
                            .iter()
                            .map(|(f, c)| (f.clone(), f64::from_bits(*c)))
                            .collect(),
                        params: key.0.clone(),
                        name: String::new(),
                        terms: Vec::new(),
                        entries: BTreeMap::new(),
                    });
                    groups.len() - 1
                });
                let g = &mut groups[k];
                g.terms.push(p.what.clone());
                for (k, v) in &merged {
                    *g.entries.entry(k.clone()).or_default() += c * v;
                }
            }
        }
        self.products = products;
        for g in &mut groups {
            // Merged contributions of several terms may cancel.
            g.entries.retain(|_, v| *v != 0.0);
        }
        groups.retain(|g| !g.entries.is_empty());
        for (k, g) in groups.iter_mut().enumerate() {
            g.name = format!("N{k}");
        }
        self.nonlinear = groups;
        Ok(())
    }

    /// Whether group `g` has slot `s` (after dropping numerically zero parts).
    fn has(&self, g: &Group, s: Slot) -> bool {
        if self.baked.is_some() {
            g.parts.contains_key(&s)
        } else {
            g.slots.get(&s).is_some_and(|c| !c.is_empty())
        }
    }

    fn live_groups(&self) -> Vec<&Group> {
        self.groups
            .iter()
            .filter(|g| [Slot::K, Slot::G, Slot::F].iter().any(|s| self.has(g, *s)))
            .collect()
    }

    /// Stored as struct fields (true) or associated consts (false).
    fn stored(&self) -> bool {
        self.baked.is_none() || !self.params.is_empty()
    }

    fn suffix(&self, f: &Factors) -> String {
        if f.is_empty() {
            return "CONST".into();
        }
        f.iter()
            .map(|(s, p)| {
                let v = self.signal_vars[s.signal as usize][s.derivative as usize].to_uppercase();
                if *p == 1 { v } else { format!("{v}_{p}") }
            })
            .collect::<Vec<_>>()
            .join("_")
    }

    fn label(&self, f: &Factors) -> String {
        if f.is_empty() {
            return "1".into();
        }
        f.iter()
            .map(|(s, p)| {
                let v = signal_name(&self.spec.system.signals, s);
                if *p == 1 { v } else { format!("{v}^{p}") }
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Access to a matrix named `NAME` (const) or `name` (field).
    fn acc(&self, name: &str) -> TokenStream {
        if self.stored() && !(name.starts_with("MASS") && self.baked.is_some()) {
            let id = format_ident!("{}", name.to_lowercase());
            quote!(self.#id)
        } else {
            let id = format_ident!("{}", name);
            quote!(Self::#id)
        }
    }

    fn var(&self, s: &SignalRef) -> Ident {
        format_ident!(
            "{}",
            self.signal_vars[s.signal as usize][s.derivative as usize]
        )
    }

    /// Render a group polynomial.
    fn render_poly(&self, poly: &Poly) -> String {
        let mut s = String::new();
        for (k, (f, c)) in poly.iter().enumerate() {
            let m = self.label(f);
            let (neg, a) = (*c < 0.0, c.abs());
            if k > 0 {
                s.push_str(if neg { " - " } else { " + " });
            } else if neg {
                s.push('-');
            }
            if a == 1.0 {
                s.push_str(&m);
            } else {
                s.push_str(&format!("{a:?} {m}"));
            }
        }
        s
    }

    /// Expression of a group polynomial.
    fn poly_expr(&self, poly: &Poly) -> TokenStream {
        let mut e: Option<TokenStream> = None;
        for (f, c) in poly {
            let m = if f.is_empty() {
                quote!(1.0)
            } else {
                self.product(f)
            };
            let a = c.abs();
            let term = if a == 1.0 {
                m
            } else {
                let a = lit(a);
                quote!(#a * #m)
            };
            e = Some(match (e, *c < 0.0) {
                (None, false) => term,
                (None, true) => quote!(-(#term)),
                (Some(e), false) => quote!(#e + #term),
                (Some(e), true) => quote!(#e - #term),
            });
        }
        e.unwrap_or_else(|| quote!(0.0))
    }

    /// Product expression of factors (which must be non-empty).
    fn product(&self, f: &Factors) -> TokenStream {
        let mut parts = Vec::new();
        for (s, p) in f {
            let v = self.var(s);
            match p {
                1 => parts.push(quote!(#v)),
                2 => parts.push(quote!(#v * #v)),
                3 => parts.push(quote!(#v * #v * #v)),
                p => {
                    let p = *p as i32;
                    parts.push(quote!(#v.powi(#p)));
                }
            }
        }
        let mut it = parts.into_iter();
        let first = it.next().unwrap_or_else(|| quote!(1.0));
        it.fold(first, |acc, p| quote!(#acc * #p))
    }

    /// Motion bindings for the given groups, and the coefficient expression
    /// of each (`None` for the constant group).
    fn motion_prelude(&self, groups: &[&Group]) -> (TokenStream, Vec<Option<TokenStream>>, bool) {
        let mut used: BTreeSet<(u8, u8)> = BTreeSet::new();
        for g in groups {
            for (f, _) in &g.poly {
                for (s, _) in f {
                    used.insert((s.signal, s.derivative));
                }
            }
        }
        if used.is_empty() {
            return (quote!(), groups.iter().map(|_| None).collect(), false);
        }
        // The motion's values in a stack array of the model's signal count
        // (a generated kernel knows it), so reading them never allocates.
        let ns = usize_lit(self.spec.system.signals.len());
        let mut binds = vec![quote! {
            let mut motion = [[0.0f64; 2]; #ns];
            self.motion.fill(t, &mut motion);
        }];
        for (s, d) in &used {
            let v = format_ident!("{}", self.signal_vars[*s as usize][*d as usize]);
            let (si, di) = (usize_lit(*s as usize), usize_lit(*d as usize));
            binds.push(quote!(let #v = motion[#si][#di];));
        }
        let mut coeffs = Vec::new();
        for g in groups {
            if g.is_const() {
                coeffs.push(None);
            } else if g.poly.len() == 1 && g.poly[0].0.len() == 1 && g.poly[0].0[0].1 == 1 {
                let v = self.var(&g.poly[0].0[0].0);
                coeffs.push(Some(quote!(#v)));
            } else {
                let id = format_ident!("c_{}", g.name.to_lowercase());
                let e = self.poly_expr(&g.poly);
                binds.push(quote!(let #id = #e;));
                coeffs.push(Some(quote!(#id)));
            }
        }
        (quote!(#(#binds)*), coeffs, true)
    }

    /// Connected components of the fields under mass coupling.
    fn mass_components(&self) -> Vec<usize> {
        let nf = self.counts.len();
        let mut comp: Vec<usize> = (0..nf).collect();
        fn root(c: &mut [usize], mut k: usize) -> usize {
            while c[k] != k {
                c[k] = c[c[k]];
                k = c[k];
            }
            k
        }
        for m in &self.mass {
            if let Some(b) = m.col {
                let (ra, rb) = (root(&mut comp, m.row), root(&mut comp, b));
                comp[ra] = rb;
            }
        }
        (0..nf).map(|k| root(&mut comp, k)).collect()
    }

    /// Which blocks of `A_g` (rows: fields; columns: `q` then `qdot` fields)
    /// can be nonzero, and how to apply them.
    fn block_layout(&self, g: &Group, comps: &[usize]) -> BlockLayout {
        let nf = self.counts.len();
        let n = self.n;
        let mut halves: [Option<HalfLayout>; 2] = [None, None];
        let mut nnz_total = 0;
        for (h, slot) in [Slot::K, Slot::G].into_iter().enumerate() {
            if !self.has(g, slot) {
                continue;
            }
            let mut blocks = BTreeSet::new();
            for c in g.slots.get(&slot).into_iter().flatten() {
                let Some(b) = c.col else { continue };
                for a in (0..nf).filter(|a| comps[*a] == comps[c.row]) {
                    blocks.insert((a, b));
                }
            }
            if slot == Slot::G && g.is_const() {
                for &f in &self.damped_fields {
                    for a in (0..nf).filter(|a| comps[*a] == comps[f]) {
                        blocks.insert((a, f));
                    }
                }
            }
            let nnz: usize = blocks
                .iter()
                .map(|(a, b)| self.counts[*a] * self.counts[*b])
                .sum();
            nnz_total += nnz;
            halves[h] = Some(if 4 * nnz >= 3 * n * n {
                HalfLayout::Dense
            } else {
                HalfLayout::Blocks(blocks.into_iter().collect())
            });
        }
        if 4 * nnz_total >= 3 * 2 * n * n {
            BlockLayout::Dense
        } else {
            BlockLayout::Halves(halves)
        }
    }

    fn time_invariant(&self) -> bool {
        self.live_groups().iter().all(|g| g.is_const())
    }
}

/// The generated pieces of a kernel's product terms.
struct NonlinearParts {
    /// Sparse tables (associated consts).
    consts: Vec<TokenStream>,
    /// Statements appended to `rhs_inplace` once the linear `qdd` is known.
    rhs_tail: TokenStream,
    /// Body of `jacobian_at_inplace` (after the linear Jacobian).
    jac_body: TokenStream,
    /// Run-time constant signals the products read (stored as fields).
    params: Vec<Param>,
}

impl Plan<'_> {
    /// The product groups as motion groups (for [`Plan::motion_prelude`]).
    fn product_motion_groups(&self) -> Vec<Group> {
        self.nonlinear
            .iter()
            .map(|g| Group {
                poly: g.poly.clone(),
                name: g.name.clone(),
                label: self.render_poly(&g.poly),
                slots: BTreeMap::new(),
                parts: BTreeMap::new(),
            })
            .collect()
    }

    /// Whether any product entry goes to the state-dependent mass matrix.
    fn has_mass_products(&self) -> bool {
        self.nonlinear
            .iter()
            .any(|g| g.entries.keys().any(|k| k.mass_col.is_some()))
    }

    fn nonlinear_parts(&self, coeffs: &[Option<TokenStream>]) -> NonlinearParts {
        let n = self.n;
        let n_l = usize_lit(n);
        let nn_l = usize_lit(2 * n);
        let vec_n = svector(n);
        let mat_nn = smatrix(n, n);
        let mat_rows = smatrix(n, 2 * n);
        let mut consts = Vec::new();
        let mut rhs_loops = Vec::new();
        let mut jac_loops = Vec::new();
        let mut binds = Vec::new();
        let mut params: Vec<Param> = Vec::new();
        let mut has_r = false;
        let has_m = self.has_mass_products();
        for (g, c) in self.nonlinear.iter().zip(coeffs) {
            // The group's coefficient: motion part times run-time constants.
            let mut parts: Vec<TokenStream> = c.iter().cloned().collect();
            if !g.params.is_empty() {
                parts.push(self.product(&g.params));
                for (sr, _) in &g.params {
                    if let Some(p) = self
                        .params
                        .iter()
                        .find(|p| p.signal == sr.signal && p.derivative == sr.derivative)
                        && !params.iter().any(|q| q.name == p.name)
                    {
                        params.push(p.clone());
                    }
                }
            }
            let k = if parts.is_empty() {
                None
            } else {
                let id = format_ident!("k_{}", g.name.to_lowercase());
                let mut it = parts.into_iter();
                let first = it.next().unwrap_or_default();
                let e = it.fold(first, |a, b| quote!(#a * #b));
                binds.push(quote!(let #id = #e;));
                Some(quote!(#id))
            };
            let scaled = |v: TokenStream| match &k {
                Some(k) => quote!(#k * #v),
                None => v,
            };
            // Tables by kind (residual or mass) and arity.
            let mut tables: BTreeMap<(bool, usize), Vec<(&EntryKey, f64)>> = BTreeMap::new();
            for (key, v) in &g.entries {
                tables
                    .entry((key.mass_col.is_some(), key.state.len()))
                    .or_default()
                    .push((key, *v));
            }
            let terms_doc = g
                .terms
                .iter()
                .map(|t| format!("- `{t}`"))
                .collect::<Vec<_>>()
                .join("\n");
            for ((mass, arity), entries) in tables {
                let name = format_ident!("{}{arity}_{}", if mass { "MQ" } else { "R" }, g.name);
                // A `&'static` slice, not an array: an associated array
                // constant of the generic kernel type is not promoted to a
                // static, so each use would copy the whole table onto the
                // stack (hundreds of kB at 5 modes per field).
                let arity_l = usize_lit(arity);
                let rows: Vec<TokenStream> = entries
                    .iter()
                    .map(|(key, v)| {
                        let i = usize_lit(key.row);
                        let st = key.state.iter().map(|x| usize_lit(*x));
                        let v = lit(*v);
                        match key.mass_col {
                            Some(j) => {
                                let j = usize_lit(j);
                                quote!((#i, #j, [#(#st),*], #v))
                            }
                            None => quote!((#i, [#(#st),*], #v)),
                        }
                    })
                    .collect();
                // The entry scaled by the group's coefficient, if it has one
                // (`let v = v;` would be a redundant local).
                let scale_v = k.as_ref().map(|k| quote!(let v = #k * v;));
                let vars: Vec<Ident> = (0..arity).map(|a| format_ident!("s{a}")).collect();
                let prod: TokenStream = {
                    let ys: Vec<TokenStream> = vars.iter().map(|v| quote!(y[#v])).collect();
                    let mut it = ys.into_iter();
                    let first = it.next().unwrap_or_else(|| quote!(1.0));
                    it.fold(first, |a, b| quote!(#a * #b))
                };
                // The product of all factors but one, for each one.
                let partials: Vec<(Ident, TokenStream)> = (0..arity)
                    .map(|skip| {
                        let ys: Vec<TokenStream> = vars
                            .iter()
                            .enumerate()
                            .filter(|(a, _)| *a != skip)
                            .map(|(_, v)| quote!(y[#v]))
                            .collect();
                        let mut it = ys.into_iter();
                        let e = match it.next() {
                            None => quote!(1.0),
                            Some(first) => it.fold(first, |a, b| quote!(#a * #b)),
                        };
                        (vars[skip].clone(), e)
                    })
                    .collect();
                let d = if mass {
                    doc(&format!(
                        "Entries `(row, column, [state indices], value)` of the state-dependent \
                         mass matrix `M(q)[row, column] += {}value * prod y[state]`, multiplied by \
                         `{}`; the motion group's terms (those multiplying accelerations \
                         go here, the others to the residual):\n{terms_doc}",
                        if k.is_some() { "c * " } else { "" },
                        self.render_poly(&g.poly)
                    ))
                } else {
                    doc(&format!(
                        "Entries `(row, [state indices], value)` of the residual \
                         `r[row] += {}value * prod y[state]` (state `y = [q; qdot]`), multiplied \
                         by `{}`; the motion group's terms:\n{terms_doc}",
                        if k.is_some() { "c * " } else { "" },
                        self.render_poly(&g.poly)
                    ))
                };
                if mass {
                    consts.push(quote!(#d const #name: &'static [(usize, usize, [usize; #arity_l], f64)] = &[#(#rows),*];));
                    let sv = scaled(quote!(v));
                    rhs_loops.push(quote! {
                        for &(i, j, [#(#vars),*], v) in Self::#name {
                            m2[(i, j)] += #sv * #prod;
                        }
                    });
                    let ds = partials.iter().map(|(s, e)| quote!(d[(i, #s)] += w * #e;));
                    jac_loops.push(quote! {
                        for &(i, j, [#(#vars),*], v) in Self::#name {
                            #scale_v
                            m2[(i, j)] += v * #prod;
                            let w = v * qdd[j];
                            #(#ds)*
                        }
                    });
                } else {
                    has_r = true;
                    consts.push(quote!(#d const #name: &'static [(usize, [usize; #arity_l], f64)] = &[#(#rows),*];));
                    let sv = scaled(quote!(v));
                    rhs_loops.push(quote! {
                        for &(i, [#(#vars),*], v) in Self::#name {
                            r[i] += #sv * #prod;
                        }
                    });
                    let ds = partials.iter().map(|(s, e)| quote!(d[(i, #s)] += v * #e;));
                    jac_loops.push(quote! {
                        for &(i, [#(#vars),*], v) in Self::#name {
                            #scale_v
                            #(#ds)*
                        }
                    });
                }
            }
        }
        let param_binds: Vec<TokenStream> = params
            .iter()
            .map(|p| {
                let id = format_ident!("{}", p.name);
                quote!(let #id = self.#id;)
            })
            .collect();
        let r_decl = if has_r {
            quote!(let mut r: #vec_n = <#vec_n>::zeros();)
        } else {
            quote!()
        };
        let m_decl = if has_m {
            quote!(let mut m2: #mat_nn = <#mat_nn>::zeros();)
        } else {
            quote!()
        };
        let solve = match (has_m, has_r) {
            (false, _) => quote!(qdd.gemv(-1.0, &Self::MASS_INV, &r, 1.0);),
            (true, r) => {
                let lhs = if r {
                    quote!(m2 * qdd + r)
                } else {
                    quote!(m2 * qdd)
                };
                quote! {
                    // a = M(q)^-1 (F - G qd - K q - r) = qdd_lin - M(q)^-1 (M2(q) qdd_lin + r),
                    // with M(q) = M + M2(q) and qdd_lin = M^-1 (F - G qd - K q).
                    let lhs: #vec_n = #lhs;
                    match (Self::MASS + m2).lu().solve(&lhs) {
                        ::core::option::Option::Some(x) => qdd -= x,
                        ::core::option::Option::None => qdd.fill(f64::NAN),
                    }
                }
            }
        };
        let rhs_tail = quote! {
            #(#param_binds)*
            #(#binds)*
            #r_decl
            #m_decl
            #(#rhs_loops)*
            #solve
        };
        let qdd_bind = if has_m {
            quote! {
                let mut dy = <::kanegen_runtime::nalgebra::SVector<f64, #nn_l>>::zeros();
                ::kanegen_runtime::system::FirstOrderSystem::rhs_inplace(self, t, y, &mut dy);
                let qdd: #vec_n = dy.fixed_rows::<#n_l>(#n_l).into_owned();
            }
        } else {
            quote!()
        };
        let corr = if has_m {
            quote! {
                let lin: #mat_rows = jac.fixed_view::<#n_l, #nn_l>(#n_l, 0).into_owned();
                let lhs: #mat_rows = m2 * lin + d;
                let corr: #mat_rows = match (Self::MASS + m2).lu().solve(&lhs) {
                    ::core::option::Option::Some(x) => x,
                    ::core::option::Option::None => <#mat_rows>::from_element(f64::NAN),
                };
            }
        } else {
            quote!(let corr: #mat_rows = Self::MASS_INV * d;)
        };
        let jac_body = quote! {
            #qdd_bind
            #(#param_binds)*
            #(#binds)*
            let mut d: #mat_rows = <#mat_rows>::zeros();
            #m_decl
            #(#jac_loops)*
            #corr
            let mut lower = jac.fixed_view_mut::<#n_l, #nn_l>(#n_l, 0);
            lower -= corr;
        };
        NonlinearParts {
            consts,
            rhs_tail,
            jac_body,
            params,
        }
    }
}

fn invertible(m: &[f64], n: usize) -> bool {
    let mut a = m.to_vec();
    let scale = a.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    for k in 0..n {
        let p = (k..n)
            .max_by(|x, y| a[x * n + k].abs().total_cmp(&a[y * n + k].abs()))
            .unwrap_or(k);
        if a[p * n + k].abs() <= scale * 1e-14 {
            return false;
        }
        for c in 0..n {
            a.swap(k * n + c, p * n + c);
        }
        for r in k + 1..n {
            let f = a[r * n + k] / a[k * n + k];
            for c in k..n {
                a[r * n + c] -= f * a[k * n + c];
            }
        }
    }
    true
}

fn rows_tokens(v: &[f64], rows: usize, cols: usize) -> TokenStream {
    let rs: Vec<TokenStream> = (0..rows)
        .map(|r| {
            let xs: Vec<TokenStream> = (0..cols).map(|c| lit(v[r * cols + c])).collect();
            quote!([#(#xs),*])
        })
        .collect();
    quote!([#(#rs),*])
}

fn matrix_const(v: &[f64], rows: usize, cols: usize) -> TokenStream {
    let t = rows_tokens(v, rows, cols);
    quote!(::kanegen_runtime::kernels::rows(#t))
}

fn vector_const(v: &[f64]) -> TokenStream {
    let xs: Vec<TokenStream> = v.iter().map(|x| lit(*x)).collect();
    quote!(::kanegen_runtime::kernels::vector([#(#xs),*]))
}

pub(crate) fn smatrix(r: usize, c: usize) -> TokenStream {
    let (r, c) = (usize_lit(r), usize_lit(c));
    quote!(::kanegen_runtime::nalgebra::SMatrix<f64, #r, #c>)
}

pub(crate) fn svector(r: usize) -> TokenStream {
    let r = usize_lit(r);
    quote!(::kanegen_runtime::nalgebra::SVector<f64, #r>)
}

/// Emit one kernel type for a specialized system.
///
/// # Errors
/// See [`EmitError`].
pub fn emit_kernel(spec: &Specialized, opts: &EmitOptions<'_>) -> Result<EmittedKernel, EmitError> {
    if !spec.system.free_speeds.is_empty() {
        return crate::emit_free::emit_free_kernel(spec, opts);
    }
    let plan = Plan::new(spec, opts)?;
    let ty = ident(&plan.type_name, "the kernel's type name")?;
    for p in &plan.params {
        ident(&p.name, "a signal name")?;
    }
    let n = plan.n;
    let nn = 2 * n;
    let (n_l, nn_l) = (usize_lit(n), usize_lit(nn));
    let mat_nn = smatrix(n, n);
    let mat_rows = smatrix(n, nn);
    let vec_n = svector(n);
    let vec_nn = svector(nn);
    let sq_nn = smatrix(nn, nn);
    let groups = plan.live_groups();
    let ti = plan.time_invariant();
    let stored = plan.stored();
    let sys = &spec.system;

    // ---- constants and stored fields -------------------------------------
    let mut consts = Vec::new();
    let mut fields = Vec::new(); // (ident, type, doc)
    let mut ctor = Vec::new(); // statements of new()
    let mut field_inits = Vec::new();

    let mass_doc = format!(
        "The mass matrix `M` ({n} x {n}), from:\n{}",
        plan.mass
            .iter()
            .map(|c| format!("- `{}`", c.what))
            .collect::<Vec<_>>()
            .join("\n")
    );
    if let Some(_b) = plan.baked {
        let m = matrix_const(&plan.mass_values, n, n);
        let d = doc(&mass_doc);
        consts.push(quote! {
            #d
            pub const MASS: #mat_nn = #m;
            /// `M^-1`, computed at compile time.
            const MASS_INV: #mat_nn = ::kanegen_runtime::kernels::inverse(&Self::MASS);
        });
    } else {
        fields.push((format_ident!("mass"), mat_nn.clone(), mass_doc.clone()));
    }

    // Physical matrices of each group.
    let group_label = |g: &Group| g.label.clone();
    for g in &groups {
        let sfx = g.name.clone();
        for slot in [Slot::K, Slot::G, Slot::F] {
            if !plan.has(g, slot) {
                continue;
            }
            let ty_m = if slot == Slot::F {
                vec_n.clone()
            } else {
                mat_nn.clone()
            };
            let what = match slot {
                Slot::K => "stiffness `K`",
                Slot::G => "velocity coupling `G`",
                Slot::F => "forcing `F`",
            };
            let mut terms: Vec<String> = g
                .slots
                .get(&slot)
                .into_iter()
                .flatten()
                .map(|c| {
                    let p = if c.params.is_empty() {
                        String::new()
                    } else {
                        format!(" (times {})", plan.label(&c.params))
                    };
                    format!("- `{}`{p}", c.what)
                })
                .collect();
            if slot == Slot::G && g.is_const() {
                for &f in &plan.damped_fields {
                    let name = &plan.spec.system.fields[f].name;
                    let zeta = plan.spec.scene.damping.get(name).copied().unwrap_or(0.0);
                    terms.push(format!(
                        "- modal damping of `{name}` (zeta = {zeta}): `2 zeta sqrt(K) sqrt(M)` in the field's own elastic modes"
                    ));
                }
            }
            let text = format!(
                "Part of the {what} multiplied by `{}`, from:\n{}",
                group_label(g),
                terms.join("\n")
            );
            let name = format!("{}_{sfx}", slot.prefix());
            match (&plan.baked, stored) {
                (Some(_), false) => {
                    let (_, v) = &g.parts[&slot][0];
                    let value = if slot == Slot::F {
                        vector_const(v)
                    } else {
                        matrix_const(v, n, n)
                    };
                    let id = format_ident!("{name}");
                    let d = doc(&text);
                    consts.push(quote!(#d const #id: #ty_m = #value;));
                }
                (Some(_), true) => {
                    // One literal per parameter monomial, combined in new().
                    let mut sum = Vec::new();
                    for (k, (p, v)) in g.parts[&slot].iter().enumerate() {
                        let value = if slot == Slot::F {
                            vector_const(v)
                        } else {
                            matrix_const(v, n, n)
                        };
                        let id = format_ident!("{name}_P{k}");
                        let d = doc(&format!("`{name}` part multiplied by `{}`.", plan.label(p)));
                        consts.push(quote!(#d const #id: #ty_m = #value;));
                        if p.is_empty() {
                            sum.push(quote!(Self::#id));
                        } else {
                            let e = plan.product(p);
                            sum.push(quote!(Self::#id * (#e)));
                        }
                    }
                    let lid = format_ident!("{}", name.to_lowercase());
                    let mut it = sum.into_iter();
                    let first = it.next().unwrap_or_default();
                    let e = it.fold(first, |a, b| quote!(#a + #b));
                    ctor.push(quote!(let #lid: #ty_m = #e;));
                    fields.push((lid.clone(), ty_m.clone(), text));
                    field_inits.push(quote!(#lid));
                }
                (None, _) => {
                    let lid = format_ident!("{}", name.to_lowercase());
                    fields.push((lid.clone(), ty_m.clone(), text));
                    field_inits.push(quote!(#lid));
                }
            }
        }
    }
    // Pre-multiplied rows of each group.
    let minv = if plan.baked.is_some() {
        quote!(&Self::MASS_INV)
    } else {
        quote!(&mass_inv)
    };
    let mut premult = Vec::new();
    for g in &groups {
        let sfx = g.name.clone();
        let lbl = group_label(g);
        let opt = |slot: Slot| {
            if plan.has(g, slot) {
                let a = plan.acc(&format!("{}_{sfx}", slot.prefix()));
                let a = if stored {
                    let id =
                        format_ident!("{}_{}", slot.prefix().to_lowercase(), sfx.to_lowercase());
                    quote!(#id)
                } else {
                    a
                };
                quote!(::core::option::Option::Some(&#a))
            } else {
                quote!(::core::option::Option::None)
            }
        };
        if plan.has(g, Slot::K) || plan.has(g, Slot::G) {
            let (k, gg) = (opt(Slot::K), opt(Slot::G));
            let text = format!(
                "`-M^-1 [K G]` of the part multiplied by `{lbl}` (lower rows of the first-order matrix)."
            );
            let e = quote!(::kanegen_runtime::kernels::first_order_rows(#minv, #k, #gg));
            if stored {
                let id = format_ident!("a_{}", sfx.to_lowercase());
                premult.push(quote!(let #id: #mat_rows = #e;));
                fields.push((id.clone(), mat_rows.clone(), text));
                field_inits.push(quote!(#id));
            } else {
                let id = format_ident!("A_{sfx}");
                let d = doc(&text);
                consts.push(quote!(#d const #id: #mat_rows = #e;));
            }
        }
        if plan.has(g, Slot::F) {
            let text = format!("`M^-1 F` of the part multiplied by `{lbl}`.");
            if stored {
                let id = format_ident!("b_{}", sfx.to_lowercase());
                let f = format_ident!("f_{}", sfx.to_lowercase());
                premult.push(quote!(let #id: #vec_n = ::kanegen_runtime::kernels::premultiplied(#minv, &#f);));
                fields.push((id.clone(), vec_n.clone(), text));
                field_inits.push(quote!(#id));
            } else {
                let id = format_ident!("B_{sfx}");
                let f = format_ident!("F_{sfx}");
                let d = doc(&text);
                consts.push(quote!(#d const #id: #vec_n = ::kanegen_runtime::kernels::premultiplied(&Self::MASS_INV, &Self::#f);));
            }
        }
    }
    let const_group = groups.iter().find(|g| g.is_const()).copied();
    let has_a_const = const_group.is_some_and(|g| plan.has(g, Slot::K) || plan.has(g, Slot::G));
    let has_b_const = const_group.is_some_and(|g| plan.has(g, Slot::F));
    if ti && !stored {
        let a = if has_a_const {
            quote!(::kanegen_runtime::kernels::first_order_system(
                &Self::A_CONST
            ))
        } else {
            quote!(::kanegen_runtime::kernels::zeros())
        };
        let b = if has_b_const {
            quote!(::kanegen_runtime::kernels::first_order_offset(
                &Self::B_CONST
            ))
        } else {
            quote!(::kanegen_runtime::kernels::zeros())
        };
        consts.push(quote! {
            /// The constant system matrix `A` of `y' = A y + b` (this scene's motion is constant).
            pub const SYSTEM_MATRIX: #sq_nn = #a;
            /// The constant offset `b` of `y' = A y + b`.
            pub const SYSTEM_OFFSET: #vec_nn = #b;
        });
    }

    // ---- outputs ------------------------------------------------------------
    let field_index = |name: &str| sys.fields.iter().position(|f| f.name == name);
    let mut out_exprs = Vec::new();
    let mut out_reads_state = false;
    let mut out_ctor = Vec::new();
    for (o, output) in sys.outputs.iter().enumerate() {
        let mut parts = Vec::new();
        for (t, term) in output.terms.iter().enumerate() {
            let mut slices = Vec::new();
            let mut bases = Vec::new();
            for c in &term.coordinates {
                if c.order > 1 {
                    return Err(EmitError::UnsupportedOrder {
                        model: sys.model.clone(),
                        what: format!("output {}", output.name),
                        order: c.order,
                    });
                }
                let k = field_index(&c.field).ok_or_else(|| EmitError::KernelValue {
                    model: sys.model.clone(),
                    what: format!("output {}", output.name),
                    message: format!("unknown field `{}`", c.field),
                })?;
                let base = c.order as usize * n + plan.offsets[k];
                bases.push(base);
                let (off, len) = (usize_lit(base), usize_lit(plan.counts[k]));
                slices.push((quote!(y.fixed_rows::<#len>(#off)), plan.counts[k]));
            }
            let name = format!("OUT_{o}_{t}");
            if slices.len() > 2 {
                // A higher-order model's output term (degree up to
                // `order + 1`): a sparse table, like the product terms.
                if let Some(e) = long_output(&plan, sys, o, t, &bases, &slices, &mut consts)? {
                    out_reads_state = true;
                    parts.push(e);
                }
                continue;
            }
            let ty_o = match slices.len() {
                0 => quote!(f64),
                1 => svector(slices[0].1),
                2 => smatrix(slices[0].1, slices[1].1),
                k => {
                    return Err(EmitError::UnsupportedOrder {
                        model: sys.model.clone(),
                        what: format!("output {} with {k} coordinates", output.name),
                        order: 0,
                    });
                }
            };
            let acc = if plan.baked.is_some() {
                let id = format_ident!("{name}");
                let m = plan
                    .baked
                    .and_then(|b| b.outputs.iter().find(|m| m.output == o && m.term == t))
                    .ok_or_else(|| EmitError::KernelValue {
                        model: sys.model.clone(),
                        what: format!("output {}", output.name),
                        message: "no numeric matrix was supplied for this output term".into(),
                    })?;
                let mv = &m.matrix;
                let vals: Vec<f64> = (0..mv.nrows())
                    .flat_map(|i| (0..mv.ncols()).map(move |j| mv[(i, j)]))
                    .collect();
                if vals.iter().any(|v| !v.is_finite()) {
                    return Err(EmitError::KernelValue {
                        model: sys.model.clone(),
                        what: format!("output {}", output.name),
                        message: "a kernel value is not finite".into(),
                    });
                }
                let value = match slices.len() {
                    0 => lit(vals[0]),
                    1 => vector_const(&vals),
                    _ => matrix_const(&vals, mv.nrows(), mv.ncols()),
                };
                let d = doc(&format!(
                    "Output `{}`, term `{}`.",
                    output.name,
                    crate::specialize::render_kernel(&term.kernel)
                ));
                consts.push(quote!(#d const #id: #ty_o = #value;));
                quote!(Self::#id)
            } else {
                let id = format_ident!("{}", name.to_lowercase());
                let (oi, ti_) = (usize_lit(o), usize_lit(t));
                let stmt = if slices.is_empty() {
                    quote!((#oi, #ti_) => { #id += om.matrix[(0, 0)]; })
                } else {
                    quote!((#oi, #ti_) => { ::kanegen_runtime::kernels::add_block(&mut #id, 0, 0, 1.0, &om.matrix); })
                };
                out_ctor.push((id.clone(), ty_o.clone(), stmt, slices.is_empty()));
                fields.push((
                    id.clone(),
                    ty_o,
                    format!("Output `{}`, term {t}.", output.name),
                ));
                field_inits.push(quote!(#id));
                quote!(self.#id)
            };
            out_reads_state |= !slices.is_empty();
            let e = match slices.as_slice() {
                [] => acc,
                [(a, _)] => quote!(#acc.dot(&#a)),
                [(a, _), (b, _)] => quote!(#a.dot(&(#acc * #b))),
                more => {
                    // The derivation never produces these (outputs are of
                    // degree <= 2); a hand-built term table could.
                    return Err(EmitError::KernelValue {
                        model: sys.model.clone(),
                        what: format!("output {}", output.name),
                        message: format!(
                            "an output term multiplies {} coordinates; at most 2 are supported",
                            more.len()
                        ),
                    });
                }
            };
            parts.push(e);
        }
        let oi = usize_lit(o);
        let e = if parts.is_empty() {
            quote!(0.0)
        } else {
            let mut it = parts.into_iter();
            let first = it.next().unwrap_or_default();
            it.fold(first, |a, b| quote!(#a + #b))
        };
        out_exprs.push(quote!(out[#oi] = #e;));
    }

    // ---- rhs, jacobian, physical matrices -----------------------------------
    // Product terms (a higher-order model): their motion factors are read
    // with the linear groups' (one motion evaluation per call).
    let product_groups = plan.product_motion_groups();
    let mut motion_groups = groups.clone();
    motion_groups.extend(product_groups.iter());
    let (prelude, mut coeffs, uses_t) = plan.motion_prelude(&motion_groups);
    let product_coeffs = coeffs.split_off(groups.len());
    let nonlinear = (!plan.nonlinear.is_empty()).then(|| plan.nonlinear_parts(&product_coeffs));
    if let Some(nl) = &nonlinear {
        consts.extend(nl.consts.iter().cloned());
        for p in &nl.params {
            let id = format_ident!("{}", p.name);
            fields.push((
                id.clone(),
                quote!(f64),
                format!(
                    "The run-time constant `{}` (a factor of product terms).",
                    p.name
                ),
            ));
            field_inits.push(quote!(#id));
        }
    }
    let t_arg = if uses_t { quote!(t) } else { quote!(_t) };
    // Block structure: `A_g = -M^-1 [K_g G_g]` is nonzero only in the rows
    // of the mass components that `K_g`, `G_g` touch, so sparse groups are
    // applied block by block (each nonzero entry used once), dense halves
    // with one `gemv`.
    let comps = plan.mass_components();
    let mut rhs = Vec::new();
    let mut jac = Vec::new();
    let mut rhs_binds = Vec::new();
    let mut jac_binds = Vec::new();
    let init_b = if has_b_const {
        plan.acc("B_CONST")
    } else {
        quote!(<#vec_n>::zeros())
    };
    let mut first_dense_const = false;
    for (g, c) in groups.iter().zip(&coeffs) {
        let sfx = g.name.clone();
        if plan.has(g, Slot::K) || plan.has(g, Slot::G) {
            let a = plan.acc(&format!("A_{sfx}"));
            let aref = format_ident!("a_{}", sfx.to_lowercase());
            rhs_binds.push(quote!(let #aref = &#a;));
            jac_binds.push(quote!(let #aref = &#a;));
            let coef = c.clone().unwrap_or_else(|| quote!(1.0));
            let scaled = |e: TokenStream| match c {
                Some(c) => quote!(#e * #c),
                None => e,
            };
            // The Jacobian is assembled densely (it is not evaluated per stage).
            let e = scaled(quote!(#aref));
            jac.push(quote!(lower += #e;));
            let layout = plan.block_layout(g, &comps);
            match layout {
                BlockLayout::Dense => {
                    if c.is_none() && !has_b_const && rhs.is_empty() {
                        first_dense_const = true;
                        rhs.push(quote!(let mut qdd: #vec_n = #aref * y;));
                    } else {
                        rhs.push(quote!(qdd.gemv(#coef, #aref, y, 1.0);));
                    }
                }
                BlockLayout::Halves(halves) => {
                    for (h, blocks) in halves.iter().enumerate() {
                        let hoff = usize_lit(h * n);
                        match blocks {
                            None => {}
                            Some(HalfLayout::Dense) => {
                                rhs.push(quote!(qdd.gemv(#coef, &#aref.fixed_columns::<#n_l>(#hoff), &y.fixed_rows::<#n_l>(#hoff), 1.0);));
                            }
                            Some(HalfLayout::Blocks(bl)) => {
                                for &(a, b) in bl {
                                    let (ra, na) =
                                        (usize_lit(plan.offsets[a]), usize_lit(plan.counts[a]));
                                    let (cb, nb) = (
                                        usize_lit(h * n + plan.offsets[b]),
                                        usize_lit(plan.counts[b]),
                                    );
                                    rhs.push(quote!(qdd.fixed_rows_mut::<#na>(#ra).gemv(#coef, &#aref.fixed_view::<#na, #nb>(#ra, #cb), &y.fixed_rows::<#nb>(#cb), 1.0);));
                                }
                            }
                        }
                    }
                }
            }
        }
        if let Some(c) = c
            && plan.has(g, Slot::F)
        {
            let b = plan.acc(&format!("B_{sfx}"));
            rhs.push(quote!(qdd.axpy(#c, &#b, 1.0);));
        }
    }
    if !first_dense_const {
        rhs.insert(0, quote!(let mut qdd: #vec_n = #init_b;));
    }
    if rhs.len() == 1 && nonlinear.is_none() {
        // Nothing accumulates: bind immutably.
        let r = rhs[0].to_string().replacen("let mut qdd", "let qdd", 1);
        rhs[0] = r.parse().unwrap_or_default();
    }
    let mut rhs = [rhs_binds, rhs].concat();
    if let Some(nl) = &nonlinear {
        rhs.push(nl.rhs_tail.clone());
    }
    let nonlinear_fns = match &nonlinear {
        None => quote!(),
        Some(nl) => {
            let (pre, _, _) = plan.motion_prelude(&product_groups.iter().collect::<Vec<_>>());
            let body = &nl.jac_body;
            quote! {
                fn jacobian_at_inplace(&self, t: f64, y: &#vec_nn, jac: &mut #sq_nn) {
                    ::kanegen_runtime::system::FirstOrderSystem::jacobian_inplace(self, t, jac);
                    #pre
                    #body
                }

                fn is_affine(&self) -> bool {
                    false
                }
            }
        }
    };
    let jac = [jac_binds, jac].concat();
    let lower_decl = if jac.is_empty() {
        quote!()
    } else {
        quote!(let mut lower = jac.fixed_view_mut::<#n_l, #nn_l>(#n_l, 0);)
    };
    let a_groups: Vec<&Group> = groups
        .iter()
        .copied()
        .filter(|g| plan.has(g, Slot::K) || plan.has(g, Slot::G))
        .collect();
    let (jac_prelude, _, jac_uses_t) = plan.motion_prelude(&a_groups);
    let jac_t_arg = if jac_uses_t { quote!(t) } else { quote!(_t) };
    let jac_body = if ti && !stored {
        quote!(jac.copy_from(&Self::SYSTEM_MATRIX);)
    } else {
        quote! {
            #jac_prelude
            jac.fill(0.0);
            jac.fixed_view_mut::<#n_l, #n_l>(0, #n_l).fill_with_identity();
            #lower_decl
            #(#jac)*
        }
    };

    // stiffness_at / gyroscopic_at / forcing_at
    let physical = |slot: Slot, ty_m: &TokenStream| -> TokenStream {
        let gs: Vec<&Group> = groups
            .iter()
            .copied()
            .filter(|g| plan.has(g, slot))
            .collect();
        let (pre, cs, uses) = plan.motion_prelude(&gs);
        let targ = if uses { quote!(t) } else { quote!(_t) };
        let mut init = None;
        let mut terms = Vec::new();
        for (g, c) in gs.iter().zip(&cs) {
            let m = plan.acc(&format!("{}_{}", slot.prefix(), g.name.clone()));
            match c {
                None => init = Some(m),
                Some(c) => terms.push(quote!(#m * #c)),
            }
        }
        // Start from the constant part, else from the first varying one.
        let init = match init {
            Some(i) => i,
            None if terms.is_empty() => quote!(<#ty_m>::zeros()),
            None => terms.remove(0),
        };
        let adds: Vec<TokenStream> = terms.iter().map(|t| quote!(out += #t;)).collect();
        let body = if adds.is_empty() {
            quote! {
                #pre
                #init
            }
        } else {
            quote! {
                #pre
                let mut out: #ty_m = #init;
                #(#adds)*
                out
            }
        };
        quote!((#targ) { #body })
    };
    let gyro = physical(Slot::G, &mat_nn);
    let forcing = physical(Slot::F, &vec_n);
    let (stiff_args, stiff_body) = split_fn(physical(Slot::K, &mat_nn));
    let (gyro_args, gyro_body) = split_fn(gyro);
    let (forc_args, forc_body) = split_fn(forcing);

    // ---- constructor ----------------------------------------------------------
    let param_args: Vec<TokenStream> = plan
        .params
        .iter()
        .map(|p| {
            let used = plan.groups.iter().any(|g| {
                g.slots.values().flatten().any(|c| {
                    c.params
                        .iter()
                        .any(|(s, _)| s.signal == p.signal && s.derivative == p.derivative)
                })
            }) || nonlinear
                .as_ref()
                .is_some_and(|nl| nl.params.iter().any(|q| q.name == p.name));
            let id = if used {
                format_ident!("{}", p.name)
            } else {
                format_ident!("_{}", p.name)
            };
            quote!(#id: f64)
        })
        .collect();
    let param_docs: String = plan
        .params
        .iter()
        .map(|p| {
            let what = if p.derivative == 0 {
                "constant value"
            } else {
                "constant rate"
            };
            format!("\n- `{}`: the {what} of the signal.", p.name)
        })
        .collect();
    let fwd_args: Vec<Ident> = plan
        .params
        .iter()
        .map(|p| format_ident!("{}", p.name))
        .collect();
    let fwd_decls: Vec<TokenStream> = fwd_args.iter().map(|id| quote!(#id: f64)).collect();
    let from_motion_fn = if plan.baked.is_some() {
        let d = doc(&format!(
            "A kernel driven by `motion`, bound by signal name to [`Self::SIGNALS`] \
             (a signal it does not name is zero){}",
            if param_docs.is_empty() {
                ".".to_string()
            } else {
                format!(", with this scene's run-time constant signals as in `new`:{param_docs}")
            }
        ));
        quote! {
            #d
            ///
            /// # Errors
            /// `motion` names a signal the model does not have.
            pub fn from_motion(
                motion: &::kanegen_runtime::profile::Motion,
                #(#fwd_decls),*
            ) -> ::core::result::Result<Self, ::kanegen_runtime::motion::UnknownSignal> {
                ::core::result::Result::Ok(Self::new(motion.bind(&Self::SIGNALS)?, #(#fwd_args),*))
            }
        }
    } else {
        quote! {
            /// A kernel driven by `motion`, bound by signal name to [`Self::SIGNALS`]
            /// (a signal it does not name is zero), with the beam's constants as in `new`.
            ///
            /// # Errors
            /// `motion` names a signal the model does not have; as `new`.
            pub fn from_motion(
                motion: &::kanegen_runtime::profile::Motion,
                constants: &[(&str, f64)],
                #(#fwd_decls),*
            ) -> ::core::result::Result<Self, ::kanegen_runtime::kernels::KernelError> {
                Self::new(motion.bind(&Self::SIGNALS)?, constants, #(#fwd_args),*)
            }
        }
    };
    let struct_fields: Vec<TokenStream> = fields
        .iter()
        .map(|(id, ty, text)| {
            let d = doc(text);
            quote!(#d #id: #ty,)
        })
        .collect();
    let new_fn = if plan.baked.is_some() && !stored {
        quote! {
            /// A kernel driven by `motion`.
            #[must_use]
            pub const fn new(motion: M) -> Self {
                Self { motion }
            }
        }
    } else if plan.baked.is_some() {
        let d = doc(&format!(
            "A kernel driven by `motion`, with this scene's run-time constant signals:{param_docs}"
        ));
        quote! {
            #d
            #[must_use]
            pub fn new(motion: M, #(#param_args),*) -> Self {
                #(#ctor)*
                #(#premult)*
                Self { motion, #(#field_inits),* }
            }
        }
    } else {
        // Run-time beam properties: assemble through the runtime.
        let ir = ir_tokens(sys);
        let modes: Vec<TokenStream> = sys
            .fields
            .iter()
            .zip(&plan.counts)
            .map(|(f, c)| {
                let name = &f.name;
                let c = usize_lit(*c);
                quote!((#name, #c))
            })
            .collect();
        let mut decls = vec![quote!(let mut mass: #mat_nn = <#mat_nn>::zeros();)];
        let mut arms: BTreeMap<(usize, usize), Vec<TokenStream>> = BTreeMap::new();
        for c in &plan.mass {
            let (r, col) = (
                usize_lit(plan.offsets[c.row]),
                usize_lit(c.col.map_or(0, |k| plan.offsets[k])),
            );
            let coeff = lit(c.coeff);
            arms.entry((c.e, c.t))
                .or_default()
                .push(quote!(::kanegen_runtime::kernels::add_block(&mut mass, #r, #col, #coeff, &tm.matrix);));
        }
        for g in &groups {
            let sfx = g.name.clone().to_lowercase();
            for slot in [Slot::K, Slot::G, Slot::F] {
                let Some(cs) = g.slots.get(&slot) else {
                    continue;
                };
                if cs.is_empty() {
                    continue;
                }
                let id = format_ident!("{}_{sfx}", slot.prefix().to_lowercase());
                let ty_m = if slot == Slot::F {
                    vec_n.clone()
                } else {
                    mat_nn.clone()
                };
                decls.push(quote!(let mut #id: #ty_m = <#ty_m>::zeros();));
                for c in cs {
                    let (r, col) = (
                        usize_lit(plan.offsets[c.row]),
                        usize_lit(c.col.map_or(0, |k| plan.offsets[k])),
                    );
                    let coeff = coeff_expr(&plan, c.coeff, &c.params);
                    arms.entry((c.e, c.t))
                        .or_default()
                        .push(quote!(::kanegen_runtime::kernels::add_block(&mut #id, #r, #col, #coeff, &tm.matrix);));
                }
            }
        }
        let arms: Vec<TokenStream> = arms
            .into_iter()
            .map(|((e, t), stmts)| {
                let (e, t) = (usize_lit(e), usize_lit(t));
                quote!((#e, #t) => { #(#stmts)* })
            })
            .collect();
        let out_decls: Vec<TokenStream> = out_ctor
            .iter()
            .map(|(id, ty, _, scalar)| {
                if *scalar {
                    quote!(let mut #id: f64 = 0.0;)
                } else {
                    quote!(let mut #id: #ty = <#ty>::zeros();)
                }
            })
            .collect();
        let out_arms: Vec<&TokenStream> = out_ctor.iter().map(|(_, _, s, _)| s).collect();
        let out_loop = if out_arms.is_empty() {
            quote!()
        } else {
            quote! {
                for om in &::kanegen_runtime::generic::output_matrices(&system, &params)? {
                    match (om.output, om.term) {
                        #(#out_arms)*
                        _ => {}
                    }
                }
            }
        };
        let d = doc(&format!(
            "A kernel driven by `motion`, with the beam's constants (`{}`) given at run \
             time; every kernel is assembled here, once, by the runtime's quadrature.{}",
            sys.constants.join("`, `"),
            if param_docs.is_empty() {
                String::new()
            } else {
                format!("\n\nRun-time constant signals:{param_docs}")
            }
        ));
        quote! {
            #d
            ///
            /// # Errors
            /// Missing constants, kernels that cannot be evaluated, a singular mass matrix.
            pub fn new(
                motion: M,
                constants: &[(&str, f64)],
                #(#param_args),*
            ) -> ::core::result::Result<Self, ::kanegen_runtime::kernels::KernelError> {
                let system = Self::derived_system();
                let params = ::kanegen_runtime::generic::Parameters {
                    constants: constants.iter().map(|(k, v)| ((*k).to_string(), *v)).collect(),
                    mode_counts: [#(#modes),*].iter().map(|(k, v)| ((*k).to_string(), *v)).collect(),
                    ..::core::default::Default::default()
                };
                #(#decls)*
                for tm in &::kanegen_runtime::generic::term_matrices(&system, &params)? {
                    match (tm.equation, tm.term) {
                        #(#arms)*
                        _ => {}
                    }
                }
                #(#out_decls)*
                #out_loop
                let mass_inv = mass
                    .try_inverse()
                    .ok_or(::kanegen_runtime::kernels::KernelError::SingularMass)?;
                #(#premult)*
                ::core::result::Result::Ok(Self { motion, mass, #(#field_inits),* })
            }

            /// The specialized term table this kernel assembles at construction.
            #[must_use]
            pub fn derived_system() -> ::kanegen_runtime::ir::DerivedSystem {
                #ir
            }
        }
    };

    // ---- docs -------------------------------------------------------------------
    let coords: Vec<TokenStream> = sys
        .fields
        .iter()
        .zip(plan.offsets.iter().zip(&plan.counts))
        .map(|(f, (o, c))| {
            let name = &f.name;
            let (o, c) = (usize_lit(*o), usize_lit(*c));
            quote!((#name, #o, #c))
        })
        .collect();
    let n_fields = usize_lit(sys.fields.len());
    let out_names: Vec<&str> = sys.outputs.iter().map(|o| o.name.as_str()).collect();
    let n_out = usize_lit(out_names.len());
    let sig_names: Vec<&str> = sys.signals.iter().map(String::as_str).collect();
    let n_sig = usize_lit(sig_names.len());
    let varying: Vec<String> = {
        let mut v = BTreeSet::new();
        for g in &groups {
            for (f, _) in &g.poly {
                for (s, _) in f {
                    v.insert(signal_name(&sys.signals, s));
                }
            }
        }
        v.into_iter().collect()
    };
    let summary = KernelSummary {
        type_name: plan.type_name.clone(),
        scene: spec.scene.name.clone(),
        state_dim: nn,
        fields: sys
            .fields
            .iter()
            .map(|f| f.name.clone())
            .zip(plan.counts.iter().copied())
            .collect(),
        time_invariant: ti,
        varying: varying.clone(),
        parameters: plan.params.iter().map(|p| p.name.clone()).collect(),
        groups: groups.iter().map(|g| g.label.clone()).collect(),
        outputs: out_names.iter().map(|s| (*s).to_string()).collect(),
        baked: plan.baked.is_some(),
        order: sys.order,
        product_entries: plan.nonlinear.iter().map(|g| g.entries.len()).sum(),
    };
    let dropped_fields: Vec<String> = spec
        .dropped
        .iter()
        .filter(|d| d.kind == crate::specialize::DroppedKind::Field)
        .map(|d| format!("- {}: {}", d.what, d.why))
        .collect();
    let n_dropped_terms = spec
        .dropped
        .iter()
        .filter(|d| d.kind != crate::specialize::DroppedKind::Field)
        .count();
    let struct_doc = format!(
        "Model `{}`, scene `{}`: {}.\n\nState `y = [q; qdot]`, {nn} entries; coordinates: {}.\n\n\
         {}\n\nMotion read at run time: {}.{}{}",
        sys.model,
        spec.scene.name,
        spec.scene.describe_for(&sys.signals),
        summary
            .fields
            .iter()
            .zip(&plan.offsets)
            .map(|((f, c), o)| format!("`{f}` (`q[{o}..{}]`)", o + c))
            .collect::<Vec<_>>()
            .join(", "),
        if ti {
            "The motion is constant: the system is linear time-invariant.".to_string()
        } else {
            format!(
                "Motion groups: {}.",
                summary
                    .groups
                    .iter()
                    .map(|g| format!("`{g}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        },
        if varying.is_empty() {
            "none".to_string()
        } else {
            varying
                .iter()
                .map(|v| format!("`{v}`"))
                .collect::<Vec<_>>()
                .join(", ")
        },
        if dropped_fields.is_empty() {
            String::new()
        } else {
            format!("\n\nDropped fields:\n{}", dropped_fields.join("\n"))
        },
        if n_dropped_terms == 0 {
            String::new()
        } else {
            format!(
                "\n\n{n_dropped_terms} terms, monomials or outputs were dropped as well (see the audit)."
            )
        },
    );
    let struct_doc = if plan.nonlinear.is_empty() {
        struct_doc
    } else {
        let entries: usize = plan.nonlinear.iter().map(|g| g.entries.len()).sum();
        format!(
            "{struct_doc}\n\nOrder {}: {} terms of degree 2 and more, baked into {entries} \
             nonzero entries in {} motion groups ({} numerically zero or merged tensor entries \
             left out){}. `rhs_inplace` adds them to the linear part and \
             `jacobian_at_inplace` differentiates them analytically; the system is not affine.",
            sys.order,
            plan.products.len(),
            plan.nonlinear.len(),
            plan.dropped_entries,
            if plan.has_mass_products() {
                "; the mass matrix depends on `q` and is factorized (fixed-size LU) per evaluation"
            } else {
                ""
            },
        )
    };
    let sdoc = doc(&struct_doc);
    let ti_fn = if ti {
        quote!(
            fn is_time_invariant(&self) -> bool {
                true
            }
        )
    } else {
        quote!()
    };
    let system_fns = if ti {
        if stored {
            let a = if has_a_const {
                let a = plan.acc("A_CONST");
                quote!(::kanegen_runtime::kernels::first_order_system(&#a))
            } else {
                quote!(::kanegen_runtime::kernels::zeros())
            };
            let b = if has_b_const {
                let b = plan.acc("B_CONST");
                quote!(::kanegen_runtime::kernels::first_order_offset(&#b))
            } else {
                quote!(::kanegen_runtime::kernels::zeros())
            };
            quote! {
                /// The constant system matrix `A` of `y' = A y + b`.
                #[must_use]
                pub fn system_matrix(&self) -> #sq_nn { #a }
                /// The constant offset `b` of `y' = A y + b`.
                #[must_use]
                pub fn system_offset(&self) -> #vec_nn { #b }
            }
        } else {
            quote! {
                /// The constant system matrix `A` of `y' = A y + b`.
                #[must_use]
                pub fn system_matrix(&self) -> #sq_nn { Self::SYSTEM_MATRIX }
                /// The constant offset `b` of `y' = A y + b`.
                #[must_use]
                pub fn system_offset(&self) -> #vec_nn { Self::SYSTEM_OFFSET }
            }
        }
    } else {
        quote!()
    };
    let out_y = if out_reads_state {
        quote!(y)
    } else {
        quote!(_y)
    };
    let out_o = if out_exprs.is_empty() {
        quote!(_out)
    } else {
        quote!(out)
    };
    let mass_acc = plan.acc("MASS");
    let derive = quote!(#[derive(Clone, Debug)]);
    // dead_code: a kernel offers accessors (mass matrix, forcing, ...) that a
    // given simulator may not call; they must not warn in the user's crate.
    let allow = quote!(#[allow(dead_code, clippy::approx_constant, clippy::excessive_precision, clippy::unreadable_literal, clippy::too_many_arguments, clippy::similar_names, clippy::too_many_lines, clippy::doc_markdown)]);
    let tokens = quote! {
        #sdoc
        #derive
        #allow
        pub struct #ty<M> {
            /// The prescribed motion.
            motion: M,
            #(#struct_fields)*
        }

        #allow
        impl<M: ::kanegen_runtime::motion::MotionSource> #ty<M> {
            /// State dimension `N` (twice the number of coordinates).
            pub const STATE_DIM: usize = #nn_l;
            /// The kept fields: `(name, offset in q, mode count)`.
            pub const COORDINATES: [(&'static str, usize, usize); #n_fields] = [#(#coords),*];
            /// Output names, in the order `outputs_inplace` writes them.
            pub const OUTPUT_NAMES: [&'static str; #n_out] = [#(#out_names),*];
            /// The model's motion signals, in the order the motion source fills them.
            pub const SIGNALS: [&'static str; #n_sig] = [#(#sig_names),*];
            #(#consts)*

            #new_fn

            /// The prescribed motion.
            pub fn motion(&self) -> &M {
                &self.motion
            }

            /// The constant mass matrix `M`.
            #[must_use]
            pub fn mass_matrix(&self) -> #mat_nn {
                #mass_acc
            }

            /// The stiffness `K(t)` (elastic plus motion-dependent).
            #[must_use]
            pub fn stiffness_at(&self, #stiff_args: f64) -> #mat_nn #stiff_body

            /// The velocity coupling `G(t)` (gyroscopic plus damping).
            #[must_use]
            pub fn gyroscopic_at(&self, #gyro_args: f64) -> #mat_nn #gyro_body

            /// The forcing `F(t)`.
            #[must_use]
            pub fn forcing_at(&self, #forc_args: f64) -> #vec_n #forc_body

            #system_fns
        }

        #allow
        impl #ty<::kanegen_runtime::profile::BoundMotion> {
            #from_motion_fn
        }

        #allow
        impl<M: ::kanegen_runtime::motion::MotionSource> ::kanegen_runtime::system::FirstOrderSystem for #ty<M> {
            type Dim = ::kanegen_runtime::nalgebra::Const<#nn_l>;

            fn dim(&self) -> Self::Dim {
                ::kanegen_runtime::nalgebra::Const
            }

            fn rhs_inplace(&self, #t_arg: f64, y: &#vec_nn, dy: &mut #vec_nn) {
                #prelude
                #(#rhs)*
                dy.fixed_rows_mut::<#n_l>(0).copy_from(&y.fixed_rows::<#n_l>(#n_l));
                dy.fixed_rows_mut::<#n_l>(#n_l).copy_from(&qdd);
            }

            fn jacobian_inplace(&self, #jac_t_arg: f64, jac: &mut #sq_nn) {
                #jac_body
            }

            #ti_fn

            #nonlinear_fns
        }

        #allow
        impl<M: ::kanegen_runtime::motion::MotionSource> ::kanegen_runtime::system::Outputs for #ty<M> {
            type OutDim = ::kanegen_runtime::nalgebra::Const<#nn_l>;

            fn output_names(&self) -> &[&'static str] {
                &Self::OUTPUT_NAMES
            }

            fn outputs_inplace(&self, #out_y: &#vec_nn, #out_o: &mut [f64]) {
                #(#out_exprs)*
            }
        }
    };
    Ok(EmittedKernel { tokens, summary })
}

/// `(args) { body }` split into the argument name and the body block.
fn split_fn(ts: TokenStream) -> (TokenStream, TokenStream) {
    let mut it = ts.into_iter();
    let args = match it.next() {
        Some(proc_macro2::TokenTree::Group(g)) => g.stream(),
        _ => quote!(_t),
    };
    let body: TokenStream = it.collect();
    (args, body)
}

fn coeff_expr(plan: &Plan<'_>, coeff: f64, params: &Factors) -> TokenStream {
    if params.is_empty() {
        return lit(coeff);
    }
    let p = plan.product(params);
    if coeff == 1.0 {
        p
    } else if coeff == -1.0 {
        quote!(-(#p))
    } else {
        let c = lit(coeff);
        quote!(#c * #p)
    }
}

// ---- IR as Rust expressions (kernels assembled at run time) ------------------

fn s(x: &str) -> TokenStream {
    quote!(::std::string::String::from(#x))
}

fn rational(r: Rational) -> TokenStream {
    let (n, d) = (r.num, r.den);
    quote!(::kanegen_runtime::ir::Rational { num: #n, den: #d })
}

fn weight(w: &WeightPoly) -> TokenStream {
    let terms = w.terms.iter().map(|m: &WeightMonomial| {
        let c = rational(m.coeff);
        let x = m.x_power;
        let cs = m.constants.iter().map(|(n, p)| {
            let n = s(n);
            quote!((#n, #p))
        });
        quote!(::kanegen_runtime::ir::WeightMonomial { coeff: #c, x_power: #x, constants: vec![#(#cs),*] })
    });
    quote!(::kanegen_runtime::ir::WeightPoly {
        terms: vec![#(#terms),*]
    })
}

fn integrand(i: &Integrand) -> TokenStream {
    let w = weight(&i.weight);
    let modes = i.modes.iter().map(|m: &ModeFactor| {
        let f = s(&m.field);
        let idx = match m.index {
            Index::I => quote!(::kanegen_runtime::ir::Index::I),
            Index::J => quote!(::kanegen_runtime::ir::Index::J),
            Index::K => quote!(::kanegen_runtime::ir::Index::K),
            Index::L => quote!(::kanegen_runtime::ir::Index::L),
        };
        let d = m.derivative;
        quote!(::kanegen_runtime::ir::ModeFactor { field: #f, index: #idx, derivative: #d })
    });
    let nested = i.nested.iter().map(integrand);
    quote!(::kanegen_runtime::ir::Integrand { weight: #w, modes: vec![#(#modes),*], nested: vec![#(#nested),*] })
}

fn kernel(k: &Kernel) -> TokenStream {
    let d = match &k.domain {
        Domain::Integral => quote!(::kanegen_runtime::ir::Domain::Integral),
        Domain::Point { at } => {
            let at = weight(at);
            quote!(::kanegen_runtime::ir::Domain::Point { at: #at })
        }
    };
    let i = integrand(&k.integrand);
    quote!(::kanegen_runtime::ir::Kernel { domain: #d, integrand: #i })
}

fn coord(c: &CoordRef) -> TokenStream {
    let f = s(&c.field);
    let o = c.order;
    quote!(::kanegen_runtime::ir::CoordRef { field: #f, order: #o })
}

fn motion(m: &MotionPoly) -> TokenStream {
    let terms = m.terms.iter().map(|m: &MotionMonomial| {
        let c = rational(m.coeff);
        let fs = m.factors.iter().map(|(sr, p)| {
            let (sg, d) = (sr.signal, sr.derivative);
            quote!((::kanegen_runtime::ir::SignalRef { signal: #sg, derivative: #d }, #p))
        });
        quote!(::kanegen_runtime::ir::MotionMonomial { coeff: #c, factors: vec![#(#fs),*] })
    });
    quote!(::kanegen_runtime::ir::MotionPoly {
        terms: vec![#(#terms),*]
    })
}

fn term(t: &Term) -> TokenStream {
    let kind = match t.kind {
        TermKind::Mass => quote!(Mass),
        TermKind::Gyroscopic => quote!(Gyroscopic),
        TermKind::Damping => quote!(Damping),
        TermKind::Stiffness => quote!(Stiffness),
        TermKind::StiffnessCorrection => quote!(StiffnessCorrection),
        TermKind::Forcing => quote!(Forcing),
    };
    let c = match &t.coordinate {
        None => quote!(::core::option::Option::None),
        Some(c) => {
            let c = coord(c);
            quote!(::core::option::Option::Some(#c))
        }
    };
    let products = t.products.iter().map(coord);
    let m = motion(&t.motion);
    let k = kernel(&t.kernel);
    quote!(::kanegen_runtime::ir::Term { kind: ::kanegen_runtime::ir::TermKind::#kind, coordinate: #c, products: vec![#(#products),*], motion: #m, kernel: #k })
}

/// The sparse table of an output term of three or four coordinates (a
/// higher-order model's), `out += sum value * prod y[state]`, and the
/// expression that sums it; `None` when every entry is numerically zero.
/// Entries are merged over permutations of the state indices (products
/// commute) and those below `1e-13` of the largest left out, as for the
/// product terms (`bake_products`). Needs baked beam properties: with
/// run-time ones the kernel would have to assemble a tensor at run time,
/// which the higher-order kernels do not do (they are refused earlier).
fn long_output(
    plan: &Plan<'_>,
    sys: &DerivedSystem,
    o: usize,
    t: usize,
    bases: &[usize],
    slices: &[(TokenStream, usize)],
    consts: &mut Vec<TokenStream>,
) -> Result<Option<TokenStream>, EmitError> {
    let output = &sys.outputs[o];
    let what = format!("output {}", output.name);
    let err = |message: String| EmitError::KernelValue {
        model: sys.model.clone(),
        what: what.clone(),
        message,
    };
    let b = plan.baked.ok_or_else(|| {
        err(format!(
            "an output term multiplies {} coordinates, which needs baked beam properties",
            slices.len()
        ))
    })?;
    let tensor = b
        .output_tensors
        .iter()
        .find(|m| m.output == o && m.term == t)
        .map(|m| &m.tensor)
        .ok_or_else(|| err("no numeric tensor was supplied for this output term".into()))?;
    let mut dims = [1usize; 4];
    for (a, (_, c)) in slices.iter().enumerate() {
        dims[a] = *c;
    }
    if tensor.dims != dims || tensor.data.len() != dims.iter().product::<usize>() {
        return Err(err(format!(
            "expected a tensor of extents {dims:?}, got {:?}",
            tensor.dims
        )));
    }
    if let Some(v) = tensor.data.iter().find(|v| !v.is_finite()) {
        return Err(err(format!("an entry is {v}")));
    }
    let mut merged: BTreeMap<Vec<usize>, f64> = BTreeMap::new();
    let mut idx = [0usize; 4];
    for (flat, v) in tensor.data.iter().enumerate() {
        if *v == 0.0 {
            continue;
        }
        let mut rest = flat;
        for a in (0..4).rev() {
            idx[a] = rest % dims[a];
            rest /= dims[a];
        }
        let mut state: Vec<usize> = bases.iter().zip(idx).map(|(b, i)| b + i).collect();
        state.sort_unstable();
        *merged.entry(state).or_default() += v;
    }
    let scale = merged.values().fold(0.0f64, |m, v| m.max(v.abs()));
    merged.retain(|_, v| *v != 0.0 && v.abs() > 1e-13 * scale);
    if merged.is_empty() {
        return Ok(None);
    }
    let arity = slices.len();
    let arity_l = usize_lit(arity);
    let rows = merged.iter().map(|(st, v)| {
        let st = st.iter().map(|x| usize_lit(*x));
        let v = lit(*v);
        quote!(([#(#st),*], #v))
    });
    let id = format_ident!("OUT_{o}_{t}");
    let d = doc(&format!(
        "Output `{}`, term `{}`: entries `([state indices], value)` of \
         `out += value * prod y[state]` (state `y = [q; qdot]`).",
        output.name,
        crate::specialize::render_kernel(&output.terms[t].kernel)
    ));
    consts.push(quote!(#d const #id: &'static [([usize; #arity_l], f64)] = &[#(#rows),*];));
    let vars: Vec<Ident> = (0..arity).map(|a| format_ident!("s{a}")).collect();
    let prod = vars.iter().fold(quote!(v), |a, s| quote!(#a * y[#s]));
    Ok(Some(quote!(
        Self::#id.iter().map(|&([#(#vars),*], v)| #prod).sum::<f64>()
    )))
}

fn ir_tokens(sys: &DerivedSystem) -> TokenStream {
    let model = s(&sys.model);
    let constants = sys.constants.iter().map(|c| s(c));
    let signals = sys.signals.iter().map(|c| s(c));
    let fields = sys.fields.iter().map(|f: &FieldInfo| {
        let (n, fam, cnt) = (s(&f.name), s(&f.family), s(&f.count));
        let dir = match f.direction {
            None => quote!(::core::option::Option::None),
            Some(d) => quote!(::core::option::Option::Some(#d)),
        };
        let md = f.max_derivative;
        quote!(::kanegen_runtime::ir::FieldInfo { name: #n, family: #fam, count: #cnt, direction: #dir, max_derivative: #md })
    });
    let upper = weight(&sys.domain_upper);
    let order = sys.order;
    let free = sys.free_speeds.iter().map(|f| {
        let (signal, angle) = (f.signal, s(&f.angle));
        quote!(::kanegen_runtime::ir::FreeSpeed { signal: #signal, angle: #angle })
    });
    let inputs = &sys.inputs;
    let eqs = sys.equations.iter().map(|e: &EquationFamily| {
        let f = s(&e.field);
        let ts = e.terms.iter().map(term);
        quote!(::kanegen_runtime::ir::EquationFamily { field: #f, terms: vec![#(#ts),*] })
    });
    let outs = sys.outputs.iter().map(|o: &Output| {
        let n = s(&o.name);
        let ts = o.terms.iter().map(|t: &OutputTerm| {
            let cs = t.coordinates.iter().map(coord);
            let k = kernel(&t.kernel);
            quote!(::kanegen_runtime::ir::OutputTerm { coordinates: vec![#(#cs),*], kernel: #k })
        });
        quote!(::kanegen_runtime::ir::Output { name: #n, terms: vec![#(#ts),*] })
    });
    quote! {
        ::kanegen_runtime::ir::DerivedSystem {
            model: #model,
            constants: vec![#(#constants),*],
            signals: vec![#(#signals),*],
            fields: vec![#(#fields),*],
            domain_upper: #upper,
            equations: vec![#(#eqs),*],
            outputs: vec![#(#outs),*],
            order: #order,
            free_speeds: vec![#(#free),*],
            inputs: vec![#(#inputs),*],
        }
    }
}

// ---- files ------------------------------------------------------------------------

/// Format the items of a generated file and prepend its header: the
/// `@generated` line (with `version`, if given) and `info` as `//` comment
/// lines. (`//!` lines are not possible: a file pulled in with `include!`
/// may not carry inner attributes or inner doc comments, error E0753; the
/// same information is on each type's `///` documentation.)
///
/// # Errors
/// [`EmitError::Unparsable`] if the tokens do not parse (a generator bug).
pub fn render_file(
    version: Option<&str>,
    info: &[String],
    items: TokenStream,
) -> Result<String, EmitError> {
    let file = syn::parse2::<syn::File>(items.clone()).map_err(|e| EmitError::Unparsable {
        message: e.to_string(),
        tokens: items.to_string(),
    })?;
    let body = prettyplease::unparse(&file);
    let mut out = match version {
        Some(v) => format!("// @generated by kanegen {v}. Do not edit.\n"),
        None => "// @generated by kanegen. Do not edit.\n".to_string(),
    };
    out.push_str("//\n");
    for l in info {
        for l in l.lines() {
            if l.is_empty() {
                out.push_str("//\n");
            } else {
                out.push_str("// ");
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    out.push('\n');
    out.push_str(&body);
    Ok(out)
}

/// FNV-1a 64-bit hash, stable across platforms and Rust versions.
#[must_use]
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
