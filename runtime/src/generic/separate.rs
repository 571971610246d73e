//! Separation of the kernels in the model's constants, so that a consumer
//! that cannot run the quadrature (the exported C of `kanegen export c`)
//! can still assemble the matrices for any constant values.
//!
//! Every built-in mode family is a function of `x / L` on `[0, L]` (see
//! [`crate::modes`]): `d^d phi / dx^d (x) = L^-d phi^(d)(x / L)` on the unit
//! body. So, with `x = L xi`, a kernel whose weights are single monomials
//! `c x^p prod k^e` (the model's constants `k`), nested integrals
//! included, is
//!
//! ```text
//! c prod k^e  L^(levels + sum p - sum d)  N,
//! ```
//!
//! `levels` the number of integrals (the kernel's own, if it is one, and
//! each nested one), `N` the same kernel with weights `x^p` on the unit body
//! (`L = 1`, every other constant 1). Expanding each weight polynomial into
//! its monomials (a nested integral's too, as a product) gives every
//! term's matrix as a short sum of such [`Part`]s. The `N` are computed by
//! the ordinary [`term_matrices`] and [`output_matrices`] on a transformed
//! system, and [`separate`] checks the sum at the given constants against
//! the direct assembly.
//!
//! It does not apply (and [`separate`] says why, [`NotSeparable`]) when the
//! domain's end is not a single constant, a point kernel sits elsewhere
//! than at `0` or the domain's end, or a field's family is not a built-in
//! (dimensionless) one.

use super::{GenericError, OutputMatrix, Parameters, TermMatrix, output_matrices, term_matrices};
use crate::ir::{DerivedSystem, Domain, Integrand, Kernel, WeightMonomial, WeightPoly};
use crate::modes::family_by_name;
use nalgebra::DMatrix;
use std::collections::BTreeMap;

/// `coeff * prod constant^power * matrix`.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    /// The numeric coefficient (the weights' rationals multiplied).
    pub coeff: f64,
    /// The constants with their (nonzero) powers, sorted by name; the
    /// domain's end carries the length scaling too.
    pub constants: Vec<(String, i32)>,
    /// The kernel's matrix on the unit body.
    pub matrix: DMatrix<f64>,
}

impl Part {
    /// `coeff * prod constant^power` for these constant values (a missing
    /// constant counts as NaN).
    #[must_use]
    pub fn scale(&self, constants: &BTreeMap<String, f64>) -> f64 {
        self.constants.iter().fold(self.coeff, |acc, (c, p)| {
            acc * constants.get(c).copied().unwrap_or(f64::NAN).powi(*p)
        })
    }
}

/// The value of a list of parts at these constants (zero of `rows x cols`
/// when there is none).
#[must_use]
pub fn evaluate(
    parts: &[Part],
    constants: &BTreeMap<String, f64>,
    rows: usize,
    cols: usize,
) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(rows, cols);
    for p in parts {
        m += &p.matrix * p.scale(constants);
    }
    m
}

/// One term's parts (same indices as [`TermMatrix`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SeparatedTerm {
    /// Equation family index.
    pub equation: usize,
    /// Term index.
    pub term: usize,
    /// Rows and columns of the term's matrix.
    pub shape: (usize, usize),
    /// The parts (none: the kernel is zero).
    pub parts: Vec<Part>,
}

/// One output term's parts (same indices as [`OutputMatrix`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SeparatedOutput {
    /// Output index.
    pub output: usize,
    /// Term index.
    pub term: usize,
    /// Rows and columns of the term's matrix.
    pub shape: (usize, usize),
    /// The parts.
    pub parts: Vec<Part>,
}

/// Every kept term and output term of a system, separated.
#[derive(Clone, Debug, PartialEq)]
pub struct Separated {
    /// The terms, in [`term_matrices`] order.
    pub terms: Vec<SeparatedTerm>,
    /// The output terms, in [`output_matrices`] order.
    pub outputs: Vec<SeparatedOutput>,
}

impl Separated {
    /// The matrices themselves as one part each with no constant: what a
    /// consumer uses when [`separate`] does not apply (the values are then
    /// those of the constants they were assembled with).
    #[must_use]
    pub fn baked(terms: &[TermMatrix], outputs: &[OutputMatrix]) -> Separated {
        let part = |m: &DMatrix<f64>| Part {
            coeff: 1.0,
            constants: Vec::new(),
            matrix: m.clone(),
        };
        Separated {
            terms: terms
                .iter()
                .map(|t| SeparatedTerm {
                    equation: t.equation,
                    term: t.term,
                    shape: t.matrix.shape(),
                    parts: vec![part(&t.matrix)],
                })
                .collect(),
            outputs: outputs
                .iter()
                .map(|o| SeparatedOutput {
                    output: o.output,
                    term: o.term,
                    shape: o.matrix.shape(),
                    parts: vec![part(&o.matrix)],
                })
                .collect(),
        }
    }
}

/// Why a system's kernels cannot be separated.
#[derive(Clone, Debug, PartialEq)]
pub struct NotSeparable {
    /// The constant (or field) that prevents it.
    pub constant: String,
    /// The kernel that does, if one does (else the domain or a family).
    pub kernel: Option<Kernel>,
    /// What is wrong.
    pub reason: String,
}

/// A failure of [`separate`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SeparateError {
    /// The direct or the unit-body assembly failed.
    #[error(transparent)]
    Generic(#[from] GenericError),
    /// The separated sum does not reproduce the direct assembly (a bug).
    #[error(
        "internal error: the kernels separated in the constants do not reproduce the direct assembly: {what}: relative difference {error:e} (tolerance {tolerance:e})"
    )]
    Mismatch {
        /// The term or output term.
        what: String,
        /// Largest difference over the matrix's largest entry.
        error: f64,
        /// The tolerance.
        tolerance: f64,
    },
}

/// One monomial of an expanded integrand.
#[derive(Clone, Debug)]
struct Piece {
    coeff: f64,
    constants: BTreeMap<String, i32>,
    /// Power of the length: integrals, `x` powers, minus derivative orders.
    length: i32,
    integrand: Integrand,
}

fn expand(integrand: &Integrand) -> Vec<Piece> {
    let derivatives: i32 = integrand
        .modes
        .iter()
        .map(|m| i32::from(m.derivative))
        .sum();
    let mut pieces: Vec<Piece> = integrand
        .weight
        .terms
        .iter()
        .map(|m| Piece {
            coeff: m.coeff.to_f64(),
            constants: m.constants.iter().cloned().collect(),
            length: i32::try_from(m.x_power).unwrap_or(i32::MAX) - derivatives,
            integrand: Integrand {
                weight: WeightPoly {
                    terms: vec![WeightMonomial {
                        coeff: crate::ir::Rational::ONE,
                        x_power: m.x_power,
                        constants: Vec::new(),
                    }],
                },
                modes: integrand.modes.clone(),
                nested: Vec::new(),
            },
        })
        .collect();
    for child in &integrand.nested {
        let inner = expand(child);
        let mut next = Vec::with_capacity(pieces.len() * inner.len());
        for p in &pieces {
            for c in &inner {
                let mut q = p.clone();
                q.coeff *= c.coeff;
                for (k, e) in &c.constants {
                    *q.constants.entry(k.clone()).or_default() += e;
                }
                // The nested integral's own `ds` scales by the length too.
                q.length += c.length + 1;
                q.integrand.nested.push(c.integrand.clone());
                next.push(q);
            }
        }
        pieces = next;
    }
    pieces
}

/// `coeff * prod constant^power`, the scaling of one expanded piece.
type Scaling = (f64, Vec<(String, i32)>);

/// A term's (or output term's) expanded pieces by the transformed system's
/// `(family or output, term)`: the original term and the piece's scaling.
type PieceMap = BTreeMap<(usize, usize), (usize, Scaling)>;

/// The name of the domain's end when it is a single constant (`L`).
fn domain_end(system: &DerivedSystem) -> Option<String> {
    match system.domain_upper.terms.as_slice() {
        [m] if m.coeff == crate::ir::Rational::ONE
            && m.x_power == 0
            && m.constants.len() == 1
            && m.constants[0].1 == 1 =>
        {
            Some(m.constants[0].0.clone())
        }
        _ => None,
    }
}

/// Expand a kernel into `(coeff, constants, kernel on the unit body)`.
fn expand_kernel(
    kernel: &Kernel,
    system: &DerivedSystem,
    end: &str,
) -> Result<Vec<(Scaling, Kernel)>, Box<NotSeparable>> {
    let own = match &kernel.domain {
        Domain::Integral => 1,
        Domain::Point { at } => {
            if !(at.terms.is_empty() || *at == system.domain_upper) {
                return Err(Box::new(NotSeparable {
                    constant: end.to_owned(),
                    kernel: Some(kernel.clone()),
                    reason: format!(
                        "a point kernel sits at a position other than 0 or the domain's end `{end}`"
                    ),
                }));
            }
            0
        }
    };
    Ok(expand(&kernel.integrand)
        .into_iter()
        .map(|mut p| {
            *p.constants.entry(end.to_owned()).or_default() += p.length + own;
            let constants = p.constants.into_iter().filter(|(_, e)| *e != 0).collect();
            (
                (p.coeff, constants),
                Kernel {
                    domain: kernel.domain.clone(),
                    integrand: p.integrand,
                },
            )
        })
        .collect())
}

/// Separate every kept term and output term of `system` in its constants,
/// and check the result at `params.constants` against [`term_matrices`] and
/// [`output_matrices`] to `tolerance` (largest difference over the largest
/// entry of each matrix).
///
/// `Ok(Err(_))`: the kernels are not separable, and why.
///
/// # Errors
/// An assembly failure, or a separated sum that does not reproduce the
/// direct one ([`SeparateError::Mismatch`], a bug).
pub fn separate(
    system: &DerivedSystem,
    params: &Parameters,
    tolerance: f64,
) -> Result<Result<Separated, NotSeparable>, SeparateError> {
    let Some(end) = domain_end(system) else {
        return Ok(Err(NotSeparable {
            constant: format!("{:?}", system.domain_upper),
            kernel: None,
            reason: "the domain's end is not a single constant".into(),
        }));
    };
    for f in &system.fields {
        if params.families.contains_key(&f.name) || family_by_name(&f.family).is_none() {
            return Ok(Err(NotSeparable {
                constant: end.clone(),
                kernel: None,
                reason: format!(
                    "field `{}` uses the family `{}`, not a built-in one known to be a function of x/{end}",
                    f.name, f.family
                ),
            }));
        }
    }
    let mut unit = system.clone();
    // (equation, new term) -> (original term, coeff, constants)
    let mut term_map = PieceMap::new();
    for (e, family) in system.equations.iter().enumerate() {
        let mut terms = Vec::new();
        for (t, term) in family.terms.iter().enumerate() {
            let pieces = match expand_kernel(&term.kernel, system, &end) {
                Ok(p) => p,
                Err(n) => return Ok(Err(*n)),
            };
            for (scaling, kernel) in pieces {
                term_map.insert((e, terms.len()), (t, scaling));
                let mut u = term.clone();
                u.kernel = kernel;
                terms.push(u);
            }
        }
        unit.equations[e].terms = terms;
    }
    let mut output_map = PieceMap::new();
    for (o, output) in system.outputs.iter().enumerate() {
        let mut terms = Vec::new();
        for (t, term) in output.terms.iter().enumerate() {
            let pieces = match expand_kernel(&term.kernel, system, &end) {
                Ok(p) => p,
                Err(n) => return Ok(Err(*n)),
            };
            for (scaling, kernel) in pieces {
                output_map.insert((o, terms.len()), (t, scaling));
                let mut u = term.clone();
                u.kernel = kernel;
                terms.push(u);
            }
        }
        unit.outputs[o].terms = terms;
    }
    let unit_params = Parameters {
        constants: system.constants.iter().map(|c| (c.clone(), 1.0)).collect(),
        mode_counts: params.mode_counts.clone(),
        families: params.families.clone(),
        time_invariant: params.time_invariant,
        quadrature: params.quadrature,
        // Damping is no term of the description: the exporter separates it
        // on its own (from the unit-body mass and stiffness).
        damping_ratios: BTreeMap::new(),
    };
    // The separated form is of matrices: a term with products of state
    // variables (a model of `order` > 1) has none.
    for (e, family) in system.equations.iter().enumerate() {
        if let Some((t, term)) = family
            .terms
            .iter()
            .enumerate()
            .find(|(_, t)| !t.products.is_empty())
        {
            return Err(GenericError::ProductTerm {
                equation: e,
                term: t,
                degree: term.degree(),
                consumer: "the separation in the constants (of `kanegen export c`)",
            }
            .into());
        }
    }
    let reference = term_matrices(system, params)?;
    let reference_out = output_matrices(system, params)?;
    let mut terms: Vec<SeparatedTerm> = reference
        .iter()
        .map(|r| SeparatedTerm {
            equation: r.equation,
            term: r.term,
            shape: r.matrix.shape(),
            parts: Vec::new(),
        })
        .collect();
    for m in term_matrices(&unit, &unit_params)? {
        let Some((t, (coeff, constants))) = term_map.get(&(m.equation, m.term)) else {
            continue;
        };
        if let Some(s) = terms
            .iter_mut()
            .find(|s| s.equation == m.equation && s.term == *t)
        {
            s.parts.push(Part {
                coeff: *coeff,
                constants: constants.clone(),
                matrix: m.matrix,
            });
        }
    }
    let mut outputs: Vec<SeparatedOutput> = reference_out
        .iter()
        .map(|r| SeparatedOutput {
            output: r.output,
            term: r.term,
            shape: r.matrix.shape(),
            parts: Vec::new(),
        })
        .collect();
    for m in output_matrices(&unit, &unit_params)? {
        let Some((t, (coeff, constants))) = output_map.get(&(m.output, m.term)) else {
            continue;
        };
        if let Some(s) = outputs
            .iter_mut()
            .find(|s| s.output == m.output && s.term == *t)
        {
            s.parts.push(Part {
                coeff: *coeff,
                constants: constants.clone(),
                matrix: m.matrix,
            });
        }
    }
    let check = |what: String, parts: &[Part], r: &DMatrix<f64>| -> Result<(), SeparateError> {
        let v = evaluate(parts, &params.constants, r.nrows(), r.ncols());
        let scale = r.amax();
        let diff = (&v - r).amax();
        let error = if scale > 0.0 {
            diff / scale
        } else if diff == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        if error.is_nan() || error > tolerance {
            return Err(SeparateError::Mismatch {
                what,
                error,
                tolerance,
            });
        }
        Ok(())
    };
    for (s, r) in terms.iter().zip(&reference) {
        check(
            format!(
                "equations of `{}`, term {}",
                system.equations[s.equation].field, s.term
            ),
            &s.parts,
            &r.matrix,
        )?;
    }
    for (s, r) in outputs.iter().zip(&reference_out) {
        check(
            format!(
                "output `{}`, term {}",
                system.outputs[s.output].name, s.term
            ),
            &s.parts,
            &r.matrix,
        )?;
    }
    Ok(Ok(Separated { terms, outputs }))
}
