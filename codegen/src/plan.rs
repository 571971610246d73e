//! Motion planning shared by the emitters ([`crate::emit`] for Rust,
//! [`crate::emit_c`] for C): the emitter-neutral part of turning a
//! [`Specialized`] system into a kernel.
//!
//! Every surviving term's motion factor is split into monomials; the scene's
//! known values are folded in ([`fold_monomial`]); monomials are grouped by
//! their time-varying part (`1`, `w3`, `w3^2`, `dw3`, ...). Each group `g`
//! collects the contributions to its stiffness `K_g` (multiplying `q`),
//! velocity coupling `G_g` (multiplying `qdot`) and forcing `F_g`, so that an
//! emitter can write
//!
//! ```text
//! qdd = sum_g c_g(t) (A_g y + B_g),   A_g = -M^-1 [K_g G_g],  B_g = M^-1 F_g
//! ```
//!
//! How the matrices are stored, named and evaluated is the emitter's.

use crate::emit::EmitError;
use crate::specialize::{Specialized, fold_monomial, render_term, signal_name};
use kanegen_runtime::ir::{DerivedSystem, SignalRef};
use std::collections::BTreeMap;

/// Signal factors with their powers (sorted, no duplicates).
pub(crate) type Factors = Vec<(SignalRef, u32)>;

/// Which physical matrix of a group a contribution goes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub(crate) enum Slot {
    /// Stiffness, multiplies `q`.
    K,
    /// Velocity coupling, multiplies `qdot`.
    G,
    /// Forcing.
    F,
}

impl Slot {
    /// Upper-case name fragment (`K`, `G`, `F`).
    pub(crate) fn prefix(self) -> &'static str {
        match self {
            Slot::K => "K",
            Slot::G => "G",
            Slot::F => "F",
        }
    }
}

/// One term's share of a matrix: `coeff * params * kernel(e, t)`, placed at
/// the row field `row` and column field `col` (`None` for forcing).
#[derive(Clone, Debug)]
pub(crate) struct Contribution {
    /// Equation family index.
    pub(crate) e: usize,
    /// Term index in that family.
    pub(crate) t: usize,
    /// Row field (index into the kept fields).
    pub(crate) row: usize,
    /// Column field, `None` for forcing.
    pub(crate) col: Option<usize>,
    /// The rational coefficient times the scene's known signal values.
    pub(crate) coeff: f64,
    /// Factors that are constant run-time parameters.
    pub(crate) params: Factors,
    /// The term, rendered (for comments and errors).
    pub(crate) what: String,
}

/// A polynomial in the time-varying signals: `(factors, coefficient)`,
/// normalized so that the first coefficient is 1.
pub(crate) type Poly = Vec<(Factors, f64)>;

/// Ordering key of a [`Poly`] (coefficients by their bits).
type PolyKey = Vec<(Factors, u64)>;

/// One motion group: its factor `c_g` and its contributions per slot.
#[derive(Clone, Debug)]
pub(crate) struct MotionGroup {
    /// The group's motion factor.
    pub(crate) poly: Poly,
    /// Contributions per slot.
    pub(crate) slots: BTreeMap<Slot, Vec<Contribution>>,
}

/// A term of degree 2 or 3 (products of coordinates, a higher-order model):
/// its factors and its motion factor, folded like the linear terms'.
#[derive(Clone, Debug)]
pub(crate) struct ProductContribution {
    /// Equation family index.
    pub(crate) e: usize,
    /// Term index in that family.
    pub(crate) t: usize,
    /// Row field (index into the kept fields).
    pub(crate) row: usize,
    /// The factors in order (`J`, `K`, `L`): kept field index and
    /// time-derivative order. A factor of order 2 (only the first: an
    /// inertia nonlinearity) goes to the state-dependent mass matrix.
    pub(crate) factors: Vec<(usize, u8)>,
    /// The folded motion factor: `(run-time parameter factors, varying
    /// factors) -> coefficient`, no zero coefficient.
    pub(crate) motion: BTreeMap<(Factors, Factors), f64>,
    /// The term, rendered (for comments and errors).
    pub(crate) what: String,
}

/// The coordinate layout, the mass contributions and the motion groups.
#[derive(Clone, Debug)]
pub(crate) struct MotionPlan {
    /// Mode count per kept field.
    pub(crate) counts: Vec<usize>,
    /// Offset of each kept field in `q`.
    pub(crate) offsets: Vec<usize>,
    /// Number of coordinates.
    pub(crate) n: usize,
    /// Contributions to the mass matrix (constant motion factor).
    pub(crate) mass: Vec<Contribution>,
    /// The groups, the constant group (`1`) first, then by factor.
    pub(crate) groups: Vec<MotionGroup>,
    /// The terms of degree 2 and more (empty for a linear model), in table
    /// order; they are kept out of `mass` and `groups`.
    pub(crate) products: Vec<ProductContribution>,
}

/// Lower-case identifier of a name: `w3`, `dw3`, `s_1x` for `1x`.
pub(crate) fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if s.chars().next().is_none_or(|c| c.is_ascii_digit()) {
        format!("s_{s}")
    } else {
        s
    }
}

/// Per-signal variable names (value, rate) as lower-case identifiers.
pub(crate) fn signal_vars(sys: &DerivedSystem) -> Vec<[String; 2]> {
    // Signal positions are `u8` in the term table: no factor can refer
    // beyond 256 signals.
    (0..=u8::MAX)
        .take(sys.signals.len())
        .map(|k| {
            [0u8, 1].map(|d| {
                sanitize(&signal_name(
                    &sys.signals,
                    &SignalRef {
                        signal: k,
                        derivative: d,
                    },
                ))
            })
        })
        .collect()
}

impl MotionPlan {
    /// Group the specialized system's terms.
    ///
    /// # Errors
    /// No coordinate left, a mass term with a motion-dependent factor, or a
    /// time-derivative order beyond 2.
    pub(crate) fn new(spec: &Specialized) -> Result<MotionPlan, EmitError> {
        let sys = &spec.system;
        let model = sys.model.clone();
        let counts = spec.modes.clone();
        let mut offsets = Vec::new();
        let mut n = 0;
        for c in &counts {
            offsets.push(n);
            n += c;
        }
        if n == 0 {
            return Err(EmitError::Empty {
                model,
                scene: spec.scene.name.clone(),
            });
        }
        let field_index = |name: &str| sys.fields.iter().position(|f| f.name == name);
        let mut mass = Vec::new();
        let mut products = Vec::new();
        let mut groups: BTreeMap<PolyKey, BTreeMap<Slot, Vec<Contribution>>> = BTreeMap::new();
        groups
            .entry(vec![(Vec::new(), 1.0f64.to_bits())])
            .or_default();
        for (e, eq) in sys.equations.iter().enumerate() {
            let Some(row) = field_index(&eq.field) else {
                continue;
            };
            for (t, term) in eq.terms.iter().enumerate() {
                let what = render_term(&eq.field, term, &sys.signals);
                if !term.products.is_empty() {
                    let mut factors = Vec::new();
                    for (k, c) in term.factors().enumerate() {
                        let Some(b) = field_index(&c.field) else {
                            return Err(EmitError::KernelValue {
                                model,
                                what,
                                message: format!("unknown field `{}`", c.field),
                            });
                        };
                        // Accelerations enter linearly, times a function of
                        // the coordinates only (the mass matrix M(q)).
                        let mass_rate = k > 0
                            && c.order > 0
                            && term.coordinate.as_ref().is_some_and(|j| j.order == 2);
                        if c.order > 2 || (k > 0 && c.order > 1) || mass_rate {
                            return Err(EmitError::UnsupportedOrder {
                                model,
                                what,
                                order: c.order,
                            });
                        }
                        factors.push((b, c.order));
                    }
                    let mut motion: BTreeMap<(Factors, Factors), f64> = BTreeMap::new();
                    for m in &term.motion.terms {
                        let f = fold_monomial(m, &spec.signal_classes);
                        if f.coeff != 0.0 {
                            *motion.entry((f.parameters, f.varying)).or_default() += f.coeff;
                        }
                    }
                    motion.retain(|_, c| *c != 0.0);
                    if factors[0].1 == 2
                        && motion.keys().any(|(p, v)| !(p.is_empty() && v.is_empty()))
                    {
                        return Err(EmitError::NonConstantMass { model, term: what });
                    }
                    if !motion.is_empty() {
                        products.push(ProductContribution {
                            e,
                            t,
                            row,
                            factors,
                            motion,
                            what,
                        });
                    }
                    continue;
                }
                let col = match &term.coordinate {
                    None => None,
                    Some(c) => field_index(&c.field),
                };
                let slot = match &term.coordinate {
                    None => Some(Slot::F),
                    Some(c) => match c.order {
                        0 => Some(Slot::K),
                        1 => Some(Slot::G),
                        2 => None,
                        order => {
                            return Err(EmitError::UnsupportedOrder { model, what, order });
                        }
                    },
                };
                // Fold the scene's known values; merge monomials that now
                // share their run-time factors.
                let mut folded: BTreeMap<(Factors, Factors), f64> = BTreeMap::new();
                for m in &term.motion.terms {
                    let f = fold_monomial(m, &spec.signal_classes);
                    if f.coeff != 0.0 {
                        *folded.entry((f.parameters, f.varying)).or_default() += f.coeff;
                    }
                }
                folded.retain(|_, c| *c != 0.0);
                let contribution = |coeff: f64, params: Factors| Contribution {
                    e,
                    t,
                    row,
                    col,
                    coeff,
                    params,
                    what: what.clone(),
                };
                let Some(slot) = slot else {
                    for ((p, v), c) in folded {
                        if !(v.is_empty() && p.is_empty()) {
                            return Err(EmitError::NonConstantMass { model, term: what });
                        }
                        mass.push(contribution(c, p));
                    }
                    continue;
                };
                let param_free = folded.keys().all(|(p, _)| p.is_empty());
                if folded.len() > 1 && param_free {
                    // One group for the whole polynomial: a term costs one
                    // matrix, however many monomials its factor has.
                    let lead = *folded.values().next().unwrap_or(&1.0);
                    let key: PolyKey = folded
                        .iter()
                        .map(|((_, v), c)| (v.clone(), (c / lead).to_bits()))
                        .collect();
                    groups
                        .entry(key)
                        .or_default()
                        .entry(slot)
                        .or_default()
                        .push(contribution(lead, Vec::new()));
                } else {
                    for ((p, v), c) in folded {
                        groups
                            .entry(vec![(v, 1.0f64.to_bits())])
                            .or_default()
                            .entry(slot)
                            .or_default()
                            .push(contribution(c, p));
                    }
                }
            }
        }
        let groups = groups
            .into_iter()
            .map(|(key, slots)| MotionGroup {
                poly: key
                    .into_iter()
                    .map(|(f, c)| (f, f64::from_bits(c)))
                    .collect(),
                slots,
            })
            .collect();
        Ok(MotionPlan {
            counts,
            offsets,
            n,
            mass,
            groups,
            products,
        })
    }

    /// Whether a group has any contribution in `slot`.
    pub(crate) fn has(g: &MotionGroup, slot: Slot) -> bool {
        g.slots.get(&slot).is_some_and(|c| !c.is_empty())
    }
}
