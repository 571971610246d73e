//! The `linearize` phase: from Kane's integrands (already truncated to the
//! derivation's order in the coordinates by `derive`) to the term table
//! `M qdd + G(w) qd + (K + Kc(motion)) q = F(motion)` (plus, above order 1,
//! terms that multiply products of coordinates).
//!
//! Each monomial of an integrand splits into a motion factor (signals), its
//! coordinate factors (none for forcing, one for a linear term, up to three
//! at order 3; canonical order: highest time derivative first, then the
//! field's declaration order, so the term's kind names its first factor),
//! and a spatial part (constants, powers of `x`, mode functions, nested
//! integrals), which becomes a kernel. Double integrals
//! `int_0^L p(x) [int_0^x g(s) ds] dx` whose outer factor `p` is a
//! polynomial are reduced by swapping the order of integration to
//! `int_0^L g(x) [P(L) - P(x)] dx` (`P' = p`); anything else keeps its
//! nested form for numerical evaluation.

use crate::derive::{Kinematics, Names, Site};
use crate::sym::{Atom, Expr, Idx, Monomial, Q};
use kanegen_runtime::ir::{
    CoordRef, DerivedSystem, Domain, EquationFamily, FieldInfo, Index, Integrand, Kernel,
    ModeFactor, MotionMonomial, MotionPoly, Output, OutputTerm, SignalRef, Term, TermKind,
    WeightMonomial, WeightPoly,
};
use std::collections::BTreeMap;

/// Swap the order of integration where the outer factor is a polynomial.
fn reduce_double_integrals(e: &Expr, upper: &Expr) -> Expr {
    let mut out = Expr::zero();
    for m in e.terms() {
        let ints: Vec<usize> = (0..m.atoms.len())
            .filter(|&k| matches!(&m.atoms[k].0, Atom::Int(i) if i.var == 1))
            .collect();
        let has_mode0 = m
            .atoms
            .iter()
            .any(|(a, _)| matches!(a, Atom::Mode { var: 0, .. }));
        if ints.len() != 1 || m.atoms[ints[0]].1 != 1 || has_mode0 {
            out = out.add(&Expr::from_monomials(vec![m.clone()]));
            continue;
        }
        let Atom::Int(int) = &m.atoms[ints[0]].0 else {
            continue;
        };
        let p = m
            .atoms
            .iter()
            .find_map(|(a, p)| matches!(a, Atom::Var(0)).then_some(p.unsigned_abs()))
            .unwrap_or(0);
        let rest: Vec<(Atom, i32)> = m
            .atoms
            .iter()
            .enumerate()
            .filter(|(k, (a, _))| *k != ints[0] && !matches!(a, Atom::Var(0)))
            .map(|(_, a)| a.clone())
            .collect();
        let rest = Monomial {
            coeff: m.coeff * Q::new(1, i128::from(p) + 1),
            atoms: rest,
        };
        let x = Expr::atom(Atom::Var(0));
        let swap = upper.pow(p + 1).sub(&x.pow(p + 1));
        let body = int.body.shift_vars(1, -1);
        out = out.add(&same_scope_product(&rest, &swap, &body));
    }
    out
}

/// `a * b * c` where `a` and `c` share summation indices (split from one
/// monomial) and `b` has none.
fn same_scope_product(ma: &Monomial, b: &Expr, mc: &Monomial) -> Expr {
    let mut ms = Vec::new();
    {
        for mb in b.terms() {
            {
                let mut atoms = ma.atoms.clone();
                atoms.extend(mb.atoms.iter().cloned());
                atoms.extend(mc.atoms.iter().cloned());
                ms.push(Monomial {
                    coeff: ma.coeff * mb.coeff * mc.coeff,
                    atoms: merged(atoms),
                });
            }
        }
    }
    Expr::from_monomials(ms)
}

fn merged(mut atoms: Vec<(Atom, i32)>) -> Vec<(Atom, i32)> {
    atoms.sort();
    let mut out: Vec<(Atom, i32)> = Vec::new();
    for (a, p) in atoms {
        match out.last_mut() {
            Some((b, q)) if *b == a => *q += p,
            _ => out.push((a, p)),
        }
    }
    out.retain(|(_, p)| *p != 0);
    out
}

/// Convert an expression of constants (and `x`) to a weight polynomial
/// (constants may have negative powers, `x` may not).
fn weight_of(e: &Expr, names: &Names) -> Option<WeightPoly> {
    let mut terms = Vec::new();
    for m in e.terms() {
        let mut x_power = 0;
        let mut constants = Vec::new();
        for (a, p) in &m.atoms {
            match a {
                Atom::Var(0) => x_power += u32::try_from(*p).ok()?,
                Atom::Const(c) => constants.push((names.constants[*c as usize].clone(), *p)),
                _ => return None,
            }
        }
        terms.push(WeightMonomial {
            coeff: m.coeff.to_ir(),
            x_power,
            constants,
        });
    }
    Some(canonical_weight(terms))
}

fn canonical_weight(mut terms: Vec<WeightMonomial>) -> WeightPoly {
    terms.sort_by(|a, b| (a.x_power, &a.constants).cmp(&(b.x_power, &b.constants)));
    let mut out: Vec<WeightMonomial> = Vec::new();
    for t in terms {
        match out.last_mut() {
            Some(last) if last.x_power == t.x_power && last.constants == t.constants => {
                let s = Q::new(i128::from(last.coeff.num), i128::from(last.coeff.den))
                    + Q::new(i128::from(t.coeff.num), i128::from(t.coeff.den));
                last.coeff = s.to_ir();
            }
            _ => out.push(t),
        }
    }
    out.retain(|t| !t.coeff.is_zero());
    WeightPoly { terms: out }
}

fn q_of(r: kanegen_runtime::ir::Rational) -> Q {
    Q::new(i128::from(r.num), i128::from(r.den))
}

/// x power, constants, modes, nested integrands.
type SpatialParts = (u32, Vec<(String, i32)>, Vec<ModeFactor>, Vec<Integrand>);

/// Output terms grouped by coordinates, modes and nesting.
type OutputGroups = BTreeMap<(Vec<CoordRef>, Vec<ModeFactor>, Vec<Integrand>), Vec<WeightMonomial>>;

/// Spatial part of a monomial at depth `var`: (weight monomial without
/// coefficient, modes, nested integrands). Index map sends summation indices
/// to `J` (the coordinate's) or `I`.
fn spatial_integrand(
    atoms: &[(Atom, i32)],
    var: u8,
    names: &Names,
    index_of: &impl Fn(Idx) -> Option<Index>,
) -> Option<SpatialParts> {
    let mut x_power = 0;
    let mut constants = Vec::new();
    let mut modes = Vec::new();
    let mut nested = Vec::new();
    for (a, p) in atoms {
        match a {
            Atom::Var(v) if *v == var => x_power += u32::try_from(*p).ok()?,
            Atom::Const(c) => constants.push((names.constants[*c as usize].clone(), *p)),
            Atom::Mode {
                field,
                idx,
                deriv,
                var: v,
            } if *v == var => {
                let index = index_of(*idx)?;
                for _ in 0..*p {
                    modes.push(ModeFactor {
                        field: names.fields[*field as usize].name.clone(),
                        index,
                        derivative: *deriv,
                    });
                }
            }
            Atom::Int(int) if int.var == var + 1 => {
                let (xp, cs, ms, ns) =
                    spatial_integrand(&int.body.atoms, var + 1, names, index_of)?;
                let inner = Integrand {
                    weight: canonical_weight(vec![WeightMonomial {
                        coeff: kanegen_runtime::ir::Rational::ONE,
                        x_power: xp,
                        constants: cs,
                    }]),
                    modes: ms,
                    nested: ns,
                };
                for _ in 0..*p {
                    nested.push(inner.clone());
                }
            }
            _ => return None,
        }
    }
    modes.sort();
    nested.sort();
    Some((x_power, constants, modes, nested))
}

/// A monomial split into its parts.
struct Split {
    /// Coordinate factors in canonical order (see [`canonical_factors`]).
    coords: Vec<CoordRef>,
    motion: Vec<(SignalRef, u32)>,
    x_power: u32,
    constants: Vec<(String, i32)>,
    modes: Vec<ModeFactor>,
    nested: Vec<Integrand>,
}

/// The coordinate factors of a monomial, one entry per power.
type Factors = Vec<(CoordRef, u16, Idx)>;

/// Put coordinate factors in canonical order and give each its kernel index
/// (`first`, then the next of [`Index::J`], [`Index::K`], [`Index::L`]):
/// `key` orders them; among factors with equal references (`q_k q_l` of one
/// field) every assignment of their summation indices is tried and the one
/// with the smallest kernel kept, so that equal terms written with the
/// indices swapped group into one.
/// The canonical factors of a term and its integrand key (x power,
/// constants, mode factors, nested integrals), as [`canonical_factors`]
/// returns them.
type Canonical = (
    Vec<CoordRef>,
    (u32, Vec<(String, i32)>, Vec<ModeFactor>, Vec<Integrand>),
);

fn canonical_factors(
    mut coords: Factors,
    key: impl Fn(&(CoordRef, u16, Idx)) -> (u8, u16),
    first: Index,
    spatial: &[(Atom, i32)],
    names: &Names,
) -> Option<Canonical> {
    coords.sort_by_key(|c| key(c));
    let letters: Vec<Index> = std::iter::once(first)
        .chain((0..3).filter_map(Index::of_factor).filter(|i| *i != first))
        .collect();
    if coords.len() > letters.len() {
        return None;
    }
    // Runs of equal references; their indices may be permuted.
    let n = coords.len();
    let mut best: Option<SpatialParts> = None;
    let mut perm: Vec<usize> = (0..n).collect();
    loop {
        let runs_ok = (0..n).all(|p| coords[perm[p]].0 == coords[p].0);
        if runs_ok {
            let index_of = |i: Idx| -> Option<Index> {
                match i {
                    Idx::I if first != Index::I => Some(Index::I),
                    s => (0..n).find(|&p| coords[perm[p]].2 == s).map(|p| letters[p]),
                }
            };
            let parts = spatial_integrand(spatial, 0, names, &index_of)?;
            let better = match &best {
                None => true,
                Some(b) => (&parts.2, &parts.3) < (&b.2, &b.3),
            };
            if better {
                best = Some(parts);
            }
        }
        if !next_permutation(&mut perm) {
            break;
        }
    }
    Some((coords.into_iter().map(|c| c.0).collect(), best?))
}

/// Advance to the next permutation in lexicographic order (false after the
/// last). At most three factors: six permutations.
fn next_permutation(p: &mut [usize]) -> bool {
    let n = p.len();
    if n < 2 {
        return false;
    }
    let mut i = n - 1;
    while i > 0 && p[i - 1] >= p[i] {
        i -= 1;
    }
    if i == 0 {
        return false;
    }
    let mut j = n - 1;
    while p[j] <= p[i - 1] {
        j -= 1;
    }
    p.swap(i - 1, j);
    p[i..].reverse();
    true
}

fn split(m: &Monomial, names: &Names) -> Result<Split, String> {
    let mut coords: Factors = Vec::new();
    let mut motion = Vec::new();
    let mut spatial = Vec::new();
    for (a, p) in &m.atoms {
        match a {
            Atom::Signal { k, d } => motion.push((
                SignalRef {
                    signal: *k,
                    derivative: *d,
                },
                u32::try_from(*p).map_err(|_| "a term divides by a motion signal".to_string())?,
            )),
            Atom::Coord { field, idx, order } => {
                if *p > 1 {
                    return Err("a term has a squared coordinate with one summation index".into());
                }
                coords.push((
                    CoordRef {
                        field: names.fields[*field as usize].name.clone(),
                        order: *order,
                    },
                    *field,
                    *idx,
                ));
            }
            _ => spatial.push((a.clone(), *p)),
        }
    }
    if coords.len() > 3 {
        return Err(format!(
            "a term of the equations multiplies {} coordinates; the term table holds at most 3",
            coords.len()
        ));
    }
    // Highest time derivative first, then the field's declaration order.
    let (coords, (x_power, constants, modes, nested)) = canonical_factors(
        coords,
        |(c, f, _)| (u8::MAX - c.order, *f),
        Index::J,
        &spatial,
        names,
    )
    .ok_or_else(|| {
        format!("a term has a spatial factor the kernel table cannot represent: {m:?}")
    })?;
    Ok(Split {
        coords,
        motion,
        x_power,
        constants,
        modes,
        nested,
    })
}

type GroupKey = (
    Vec<CoordRef>,
    Vec<(SignalRef, u32)>,
    Domain,
    Vec<ModeFactor>,
    Vec<Integrand>,
);

/// Collect one field's Kane integrands into terms.
fn collect_terms(k: &Kinematics, f: usize, upper_w: &WeightPoly) -> Result<Vec<Term>, String> {
    // Step 1: group monomials by everything but the weight; sum the weights.
    let mut groups: BTreeMap<GroupKey, Vec<WeightMonomial>> = BTreeMap::new();
    for c in &k.equations[f] {
        let (domain, integrand) = match &c.site {
            Site::Body => (
                Domain::Integral,
                reduce_double_integrals(&c.integrand, &k.upper),
            ),
            Site::Point(at) => (
                Domain::Point {
                    at: weight_of(at, &k.names)
                        .ok_or("a point mass position must be an expression of constants")?,
                },
                c.integrand.clone(),
            ),
        };
        for m in integrand.terms() {
            let s = split(m, &k.names)?;
            groups
                .entry((s.coords, s.motion, domain.clone(), s.modes, s.nested))
                .or_default()
                .push(WeightMonomial {
                    coeff: m.coeff.to_ir(),
                    x_power: s.x_power,
                    constants: s.constants,
                });
        }
    }
    let _ = upper_w;
    // Step 2: normalize each weight (content 1, leading term positive) and
    // regroup by kernel, summing motion monomials.
    type KernelKey = (Vec<CoordRef>, Kernel);
    let mut kernels: BTreeMap<KernelKey, BTreeMap<Vec<(SignalRef, u32)>, Q>> = BTreeMap::new();
    for ((coords, motion, domain, modes, nested), ws) in groups {
        let w = canonical_weight(ws);
        if w.terms.is_empty() {
            continue;
        }
        let content = w.terms.iter().fold(Q::ZERO, |g, t| g.gcd(q_of(t.coeff)));
        let content = if w.terms[0].coeff.num < 0 {
            -content
        } else {
            content
        };
        let normalized = WeightPoly {
            terms: w
                .terms
                .iter()
                .map(|t| WeightMonomial {
                    coeff: (q_of(t.coeff) * content.recip()).to_ir(),
                    x_power: t.x_power,
                    constants: t.constants.clone(),
                })
                .collect(),
        };
        let kernel = Kernel {
            domain,
            integrand: Integrand {
                weight: normalized,
                modes,
                nested,
            },
        };
        let e = kernels
            .entry((coords, kernel))
            .or_default()
            .entry(motion)
            .or_insert(Q::ZERO);
        *e = *e + content;
    }
    // Step 3: terms, with kinds. Forcing is moved to the right-hand side.
    let mut terms = Vec::new();
    for ((coords, kernel), motions) in kernels {
        let sign = if coords.is_empty() { -Q::ONE } else { Q::ONE };
        let mut mt: Vec<MotionMonomial> = motions
            .into_iter()
            .filter(|(_, c)| !c.is_zero())
            .map(|(factors, c)| MotionMonomial {
                coeff: (c * sign).to_ir(),
                factors,
            })
            .collect();
        if mt.is_empty() {
            continue;
        }
        mt.sort_by(|a, b| a.factors.cmp(&b.factors));
        let motion = MotionPoly { terms: mt };
        let mut coords = coords.into_iter();
        let coord = coords.next();
        let products: Vec<CoordRef> = coords.collect();
        let kind = match &coord {
            None => TermKind::Forcing,
            Some(c) => match (c.order, motion.is_constant()) {
                (2, _) => TermKind::Mass,
                (1, false) => TermKind::Gyroscopic,
                (1, true) => TermKind::Damping,
                (0, true) => TermKind::Stiffness,
                (0, false) => TermKind::StiffnessCorrection,
                _ => return Err("a coordinate differentiated more than twice".into()),
            },
        };
        terms.push(Term {
            kind,
            coordinate: coord,
            products,
            motion,
            kernel,
        });
    }
    terms.sort_by(|a, b| {
        (a.kind, &a.coordinate, &a.products, &a.kernel).cmp(&(
            b.kind,
            &b.coordinate,
            &b.products,
            &b.kernel,
        ))
    });
    Ok(terms)
}

/// Outputs: the displacement components at the end of the domain, to degree
/// `max(2, order + 1)` in the coordinates (an output is a function of the
/// state, not part of the equations: its terms are exact to that degree).
fn outputs(k: &Kinematics) -> Result<Vec<Output>, String> {
    let at = weight_of(&k.upper, &k.names)
        .ok_or("the domain's upper end must be an expression of constants")?;
    let degree = (u32::from(k.order) + 1).max(2);
    let mut out = Vec::new();
    for (c, comp) in k.displacement.0.iter().enumerate() {
        let mut groups: OutputGroups = BTreeMap::new();
        for m in comp.truncate(degree).terms() {
            let mut coords: Factors = Vec::new();
            let mut spatial = Vec::new();
            for (a, p) in &m.atoms {
                match a {
                    Atom::Coord { field, idx, order } => {
                        for _ in 0..*p {
                            coords.push((
                                CoordRef {
                                    field: k.names.fields[*field as usize].name.clone(),
                                    order: *order,
                                },
                                *field,
                                *idx,
                            ));
                        }
                    }
                    Atom::Signal { .. } => {
                        return Err("the displacement depends on the prescribed motion".into());
                    }
                    _ => spatial.push((a.clone(), *p)),
                }
            }
            // By reference (field name, then time derivative), as before;
            // the first carries `I`.
            let refs: Vec<CoordRef> = {
                let mut r: Vec<CoordRef> = coords.iter().map(|c| c.0.clone()).collect();
                r.sort();
                r.dedup();
                r
            };
            let rank = |c: &(CoordRef, u16, Idx)| {
                let p = refs.iter().position(|r| *r == c.0).unwrap_or(0);
                (0, u16::try_from(p).unwrap_or(u16::MAX))
            };
            let (coordinates, (x_power, constants, modes, nested)) =
                canonical_factors(coords, rank, Index::I, &spatial, &k.names)
                    .ok_or("an output has a spatial factor the kernel table cannot represent")?;
            groups
                .entry((coordinates, modes, nested))
                .or_default()
                .push(WeightMonomial {
                    coeff: m.coeff.to_ir(),
                    x_power,
                    constants,
                });
        }
        let terms = groups
            .into_iter()
            .map(|((coordinates, modes, nested), ws)| OutputTerm {
                coordinates,
                kernel: Kernel {
                    domain: Domain::Point { at: at.clone() },
                    integrand: Integrand {
                        weight: canonical_weight(ws),
                        modes,
                        nested,
                    },
                },
            })
            .filter(|t| !t.kernel.integrand.weight.terms.is_empty())
            .collect();
        out.push(Output {
            name: format!("tip_{}", component_name(k, c)),
            terms,
        });
    }
    Ok(out)
}

fn component_name(k: &Kinematics, c: usize) -> String {
    format!("{}{}", k.names.displacement, c + 1)
}

/// Highest `x`-derivative of each field's modes used by any kernel.
fn max_derivatives(eqs: &[EquationFamily], outs: &[Output], field: &str) -> u8 {
    fn walk(i: &Integrand, field: &str, m: &mut u8) {
        for f in &i.modes {
            if f.field == field {
                *m = (*m).max(f.derivative);
            }
        }
        for n in &i.nested {
            walk(n, field, m);
        }
    }
    let mut m = 0;
    for e in eqs {
        for t in &e.terms {
            walk(&t.kernel.integrand, field, &mut m);
        }
    }
    for o in outs {
        for t in &o.terms {
            walk(&t.kernel.integrand, field, &mut m);
        }
    }
    m
}

/// Collect the derivation into the term table.
///
/// # Errors
/// A message when a term cannot be represented (a description whose
/// equations are not linearizable into the table's form).
pub fn linearize(k: &Kinematics) -> Result<DerivedSystem, String> {
    // The reductions below rebuild expressions: they must keep the degrees
    // the derivation kept (and the outputs' one more).
    crate::sym::with_max_order(u32::from(k.order) + 1, || linearize_at(k))
}

fn linearize_at(k: &Kinematics) -> Result<DerivedSystem, String> {
    let _ = crate::sym::take_overflow();
    let upper = weight_of(&k.upper, &k.names)
        .ok_or("the domain's upper end must be an expression of constants")?;
    let mut equations = Vec::new();
    for (f, meta) in k.names.fields.iter().enumerate() {
        equations.push(EquationFamily {
            field: meta.name.clone(),
            terms: collect_terms(k, f, &upper)?,
        });
    }
    let outputs = outputs(k)?;
    if crate::sym::take_overflow() {
        return Err(
            "a coefficient of the equations is too large for exact rational arithmetic (128-bit)"
                .into(),
        );
    }
    let fields = k
        .names
        .fields
        .iter()
        .map(|m| FieldInfo {
            name: m.name.clone(),
            family: m.family.clone(),
            count: m.count.clone(),
            direction: m.direction,
            max_derivative: max_derivatives(&equations, &outputs, &m.name),
        })
        .collect();
    Ok(DerivedSystem {
        model: k.names.model.clone(),
        constants: k.names.constants.clone(),
        signals: k.names.signals.clone(),
        fields,
        domain_upper: upper,
        equations,
        outputs,
        order: k.order,
    })
}
