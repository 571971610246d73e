//! Scalar expressions: sums of monomials over rational coefficients.

use super::rational::Q;
use std::cell::Cell;
use std::collections::BTreeMap;

/// Expressions are truncated above this total order in the generalized
/// coordinates by default. The linearized equations need the velocity and
/// the strain energy to second order (a partial velocity loses one order) and
/// nothing beyond, so truncating every product here is exact for them. A
/// derivation to order `K` raises the bound to `K + 1` for its duration
/// ([`with_max_order`]).
pub const MAX_ORDER: u32 = 2;

thread_local! {
    static TRUNCATION: Cell<u32> = const { Cell::new(MAX_ORDER) };
}

/// The total order above which products and sums drop monomials now.
#[must_use]
pub fn max_order() -> u32 {
    TRUNCATION.with(Cell::get)
}

/// Run `f` with expressions truncated above `max` instead of [`MAX_ORDER`]
/// (restored afterwards, also on unwinding). Truncating every product at the
/// highest degree a derivation needs is exact for it, because degrees only
/// add, and it is what keeps the expressions small.
pub fn with_max_order<T>(max: u32, f: impl FnOnce() -> T) -> T {
    struct Restore(u32);
    impl Drop for Restore {
        fn drop(&mut self) {
            TRUNCATION.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(TRUNCATION.with(|c| c.replace(max)));
    f()
}

/// A mode index: the equation index `i`, or a summation index bound by the
/// monomial it occurs in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Idx {
    /// The equation index `i` (from a partial derivative by `qdot_{a,i}`).
    I,
    /// A summation index of a mode expansion.
    Sum(u32),
}

/// A factor of a monomial.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Atom {
    /// A model constant (index into the model's constant list).
    Const(u16),
    /// Prescribed motion signal `k` (0..6), differentiated `d` times in time.
    Signal {
        /// Signal number.
        k: u8,
        /// Time-derivative order.
        d: u8,
    },
    /// Spatial variable of nesting depth `v` (`x` is 0).
    Var(u8),
    /// Mode function of a field, `x`-differentiated `deriv` times, at variable `var`.
    Mode {
        /// Field number.
        field: u16,
        /// Mode index.
        idx: Idx,
        /// `x`-derivative order.
        deriv: u8,
        /// Spatial variable it is evaluated at.
        var: u8,
    },
    /// Generalized coordinate of a field, differentiated `order` times in time.
    Coord {
        /// Field number.
        field: u16,
        /// Mode index.
        idx: Idx,
        /// Time-derivative order.
        order: u8,
    },
    /// `int_0^{Var(var - 1)} body ds` with `s = Var(var)`.
    Int(Box<Integral>),
}

/// A normalized integral: the body is one purely spatial monomial with unit
/// coefficient that depends on the integration variable only.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Integral {
    /// The integration variable's depth; the upper limit is `Var(var - 1)`.
    pub var: u8,
    /// The integrand.
    pub body: Monomial,
}

/// `coeff * prod atom^power`, atoms sorted and distinct.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Monomial {
    /// Coefficient.
    pub coeff: Q,
    /// Factors and their powers, never zero. Only constants ([`Atom::Const`])
    /// may have negative powers (division by a constant, see
    /// [`Expr::recip_constant`]); every other atom's power is positive.
    pub atoms: Vec<(Atom, i32)>,
}

/// A sum of monomials, canonical: sorted, like terms combined, no zeros.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Expr {
    terms: Vec<Monomial>,
}

thread_local! {
    static FRESH: Cell<u32> = const { Cell::new(1 << 20) };
}

fn fresh() -> u32 {
    FRESH.with(|c| {
        let v = c.get();
        c.set(v.wrapping_add(1).max(1 << 20));
        v
    })
}

impl Atom {
    /// Whether the atom depends on spatial variable `v`.
    fn depends_on_var(&self, v: u8) -> bool {
        match self {
            Atom::Var(w) => *w == v,
            Atom::Mode { var, .. } => *var == v,
            Atom::Int(int) => int.var == v + 1,
            _ => false,
        }
    }

    fn is_coord(&self) -> bool {
        matches!(self, Atom::Coord { .. })
    }

    fn map_idx(&self, f: &mut impl FnMut(Idx) -> Idx) -> Atom {
        match self {
            Atom::Mode {
                field,
                idx,
                deriv,
                var,
            } => Atom::Mode {
                field: *field,
                idx: f(*idx),
                deriv: *deriv,
                var: *var,
            },
            Atom::Coord { field, idx, order } => Atom::Coord {
                field: *field,
                idx: f(*idx),
                order: *order,
            },
            Atom::Int(int) => Atom::Int(Box::new(Integral {
                var: int.var,
                body: int.body.map_idx(f),
            })),
            other => other.clone(),
        }
    }

    fn visit_idx(&self, f: &mut impl FnMut(Idx)) {
        match self {
            Atom::Mode { idx, .. } | Atom::Coord { idx, .. } => f(*idx),
            Atom::Int(int) => {
                for (a, _) in &int.body.atoms {
                    a.visit_idx(f);
                }
            }
            _ => {}
        }
    }

    /// Rename spatial variables `v >= from` to `v + delta` (delta may be negative).
    fn shift_vars(&self, from: u8, delta: i8) -> Atom {
        let sh = |v: u8| {
            if v >= from {
                (i16::from(v) + i16::from(delta)) as u8
            } else {
                v
            }
        };
        match self {
            Atom::Var(v) => Atom::Var(sh(*v)),
            Atom::Mode {
                field,
                idx,
                deriv,
                var,
            } => Atom::Mode {
                field: *field,
                idx: *idx,
                deriv: *deriv,
                var: sh(*var),
            },
            Atom::Int(int) => Atom::Int(Box::new(Integral {
                var: sh(int.var),
                body: int.body.shift_vars(from, delta),
            })),
            other => other.clone(),
        }
    }

    /// The atom with summation indices masked, for canonical ordering.
    fn masked(&self) -> Atom {
        self.map_idx(&mut |i| match i {
            Idx::I => Idx::I,
            Idx::Sum(_) => Idx::Sum(0),
        })
    }
}

impl Monomial {
    /// A bare coefficient.
    #[must_use]
    pub fn constant(coeff: Q) -> Monomial {
        Monomial {
            coeff,
            atoms: Vec::new(),
        }
    }

    /// Total order in the generalized coordinates.
    #[must_use]
    pub fn order(&self) -> u32 {
        self.atoms
            .iter()
            .filter(|(a, _)| a.is_coord())
            .map(|(_, p)| p.unsigned_abs())
            .sum()
    }

    fn map_idx(&self, f: &mut impl FnMut(Idx) -> Idx) -> Monomial {
        let mut atoms: Vec<(Atom, i32)> =
            self.atoms.iter().map(|(a, p)| (a.map_idx(f), *p)).collect();
        merge_atoms(&mut atoms);
        Monomial {
            coeff: self.coeff,
            atoms,
        }
    }

    /// Rename spatial variables `v >= from` by `delta`.
    pub fn shift_vars(&self, from: u8, delta: i8) -> Monomial {
        let mut atoms: Vec<(Atom, i32)> = self
            .atoms
            .iter()
            .map(|(a, p)| (a.shift_vars(from, delta), *p))
            .collect();
        merge_atoms(&mut atoms);
        Monomial {
            coeff: self.coeff,
            atoms,
        }
    }

    /// Rename every summation index to a fresh one (alpha-renaming apart).
    fn freshen(&self) -> Monomial {
        let mut map: BTreeMap<u32, u32> = BTreeMap::new();
        self.map_idx(&mut |i| match i {
            Idx::Sum(n) => Idx::Sum(*map.entry(n).or_insert_with(fresh)),
            Idx::I => Idx::I,
        })
    }

    /// Rename summation indices to `0, 1, ...` in a canonical order so that
    /// alpha-equivalent monomials compare equal (exact when no two atoms
    /// differ only by their summation indices, which covers every linearized
    /// term; otherwise it only misses some combinations of like terms).
    fn canonical(self) -> Monomial {
        let mut has_sum = false;
        for (a, _) in &self.atoms {
            a.visit_idx(&mut |i| has_sum |= matches!(i, Idx::Sum(_)));
        }
        if !has_sum {
            return self;
        }
        let mut order: Vec<usize> = (0..self.atoms.len()).collect();
        let masked: Vec<Atom> = self.atoms.iter().map(|(a, _)| a.masked()).collect();
        order.sort_by(|&x, &y| {
            masked[x]
                .cmp(&masked[y])
                .then(self.atoms[x].1.cmp(&self.atoms[y].1))
        });
        let mut map: BTreeMap<u32, u32> = BTreeMap::new();
        for &k in &order {
            self.atoms[k].0.visit_idx(&mut |i| {
                if let Idx::Sum(n) = i {
                    let next = map.len() as u32;
                    map.entry(n).or_insert(next);
                }
            });
        }
        self.map_idx(&mut |i| match i {
            Idx::Sum(n) => Idx::Sum(map[&n]),
            Idx::I => Idx::I,
        })
    }

    fn mul(&self, other: &Monomial) -> Option<Monomial> {
        if self.order() + other.order() > max_order() {
            return None;
        }
        let other = other.freshen();
        let mut atoms = self.atoms.clone();
        atoms.extend(other.atoms);
        merge_atoms(&mut atoms);
        Some(
            Monomial {
                coeff: self.coeff * other.coeff,
                atoms,
            }
            .canonical(),
        )
    }

    /// The monomial without its `k`-th atom (power lowered by one).
    fn lower(&self, k: usize) -> Monomial {
        let mut atoms = self.atoms.clone();
        if atoms[k].1 == 1 {
            atoms.remove(k);
        } else {
            atoms[k].1 -= 1;
        }
        Monomial {
            coeff: self.coeff * Q::int(i128::from(self.atoms[k].1)),
            atoms,
        }
    }

    /// Whether any atom depends on spatial variable `v`.
    #[must_use]
    pub fn depends_on_var(&self, v: u8) -> bool {
        self.atoms.iter().any(|(a, _)| a.depends_on_var(v))
    }
}

/// A single atom as a monomial, not canonicalized.
fn raw(a: Atom) -> Monomial {
    Monomial {
        coeff: Q::ONE,
        atoms: vec![(a, 1)],
    }
}

/// Sort atoms and combine equal ones; factors whose powers cancel
/// (`L^3 L^-3`) are dropped.
fn merge_atoms(atoms: &mut Vec<(Atom, i32)>) {
    atoms.sort();
    let mut out: Vec<(Atom, i32)> = Vec::with_capacity(atoms.len());
    for (a, p) in atoms.drain(..) {
        match out.last_mut() {
            Some((b, q)) if *b == a => *q += p,
            _ => out.push((a, p)),
        }
    }
    out.retain(|(_, p)| *p != 0);
    *atoms = out;
}

impl Expr {
    /// Zero.
    #[must_use]
    pub fn zero() -> Expr {
        Expr::default()
    }

    /// A rational number.
    #[must_use]
    pub fn num(q: Q) -> Expr {
        Expr::from_monomials(vec![Monomial::constant(q)])
    }

    /// One.
    #[must_use]
    pub fn one() -> Expr {
        Expr::num(Q::ONE)
    }

    /// A single atom.
    #[must_use]
    pub fn atom(a: Atom) -> Expr {
        Expr::from_monomials(vec![Monomial {
            coeff: Q::ONE,
            atoms: vec![(a, 1)],
        }])
    }

    /// Build from monomials (canonicalized, combined, zeros dropped).
    #[must_use]
    pub fn from_monomials(ms: Vec<Monomial>) -> Expr {
        let mut map: BTreeMap<Vec<(Atom, i32)>, Q> = BTreeMap::new();
        let max = max_order();
        for m in ms {
            if m.coeff.is_zero() || m.order() > max {
                continue;
            }
            let m = m.canonical();
            let e = map.entry(m.atoms).or_insert(Q::ZERO);
            *e = *e + m.coeff;
        }
        Expr {
            terms: map
                .into_iter()
                .filter(|(_, c)| !c.is_zero())
                .map(|(atoms, coeff)| Monomial { coeff, atoms })
                .collect(),
        }
    }

    /// The monomials.
    #[must_use]
    pub fn terms(&self) -> &[Monomial] {
        &self.terms
    }

    /// Whether zero.
    #[must_use]
    pub fn is_zero(&self) -> bool {
        self.terms.is_empty()
    }

    /// The value if the expression is a pure number.
    #[must_use]
    pub fn as_number(&self) -> Option<Q> {
        match self.terms.as_slice() {
            [] => Some(Q::ZERO),
            [m] if m.atoms.is_empty() => Some(m.coeff),
            _ => None,
        }
    }

    /// Sum.
    #[must_use]
    pub fn add(&self, o: &Expr) -> Expr {
        let mut v = self.terms.clone();
        v.extend(o.terms.iter().cloned());
        Expr::from_monomials(v)
    }

    /// Difference.
    #[must_use]
    pub fn sub(&self, o: &Expr) -> Expr {
        self.add(&o.neg())
    }

    /// Negation.
    #[must_use]
    pub fn neg(&self) -> Expr {
        self.scale(-Q::ONE)
    }

    /// Times a rational.
    #[must_use]
    pub fn scale(&self, q: Q) -> Expr {
        Expr::from_monomials(
            self.terms
                .iter()
                .map(|m| Monomial {
                    coeff: m.coeff * q,
                    atoms: m.atoms.clone(),
                })
                .collect(),
        )
    }

    /// Product, truncated above [`max_order`]; the right factor's summation
    /// indices are renamed apart from the left's.
    #[must_use]
    pub fn mul(&self, o: &Expr) -> Expr {
        let mut v = Vec::with_capacity(self.terms.len() * o.terms.len());
        for a in &self.terms {
            for b in &o.terms {
                if let Some(m) = a.mul(b) {
                    v.push(m);
                }
            }
        }
        Expr::from_monomials(v)
    }

    /// `1 / self` when `self` is a single monomial of constants with a
    /// nonzero coefficient (`2 L`, `EA L^2`, `1/2`): the coefficient's
    /// reciprocal times the constants' negated powers. `None` for anything
    /// else (a sum, a factor of `x`, a field or a signal, zero).
    #[must_use]
    pub fn recip_constant(&self) -> Option<Expr> {
        let [m] = self.terms.as_slice() else {
            return None;
        };
        if m.coeff.is_zero() || !m.atoms.iter().all(|(a, _)| matches!(a, Atom::Const(_))) {
            return None;
        }
        Some(Expr {
            terms: vec![Monomial {
                coeff: m.coeff.recip(),
                atoms: m.atoms.iter().map(|(a, p)| (a.clone(), -p)).collect(),
            }],
        })
    }

    /// Integer power.
    #[must_use]
    pub fn pow(&self, n: u32) -> Expr {
        let mut r = Expr::one();
        for _ in 0..n {
            r = r.mul(self);
        }
        r
    }

    /// Keep only monomials of coordinate order `<= max`.
    #[must_use]
    pub fn truncate(&self, max: u32) -> Expr {
        Expr {
            terms: self
                .terms
                .iter()
                .filter(|m| m.order() <= max)
                .cloned()
                .collect(),
        }
    }

    /// Keep only monomials of coordinate order exactly `k`.
    #[must_use]
    pub fn order_part(&self, k: u32) -> Expr {
        Expr {
            terms: self
                .terms
                .iter()
                .filter(|m| m.order() == k)
                .cloned()
                .collect(),
        }
    }

    /// Apply a rule to each monomial: the rule returns the derivative of an
    /// atom as raw monomials (not canonicalized: they share the summation
    /// indices of the monomial the atom came from), or `None` when it is
    /// zero; the product rule assembles the rest.
    fn product_rule(&self, mut d_atom: impl FnMut(&Atom) -> Option<Vec<Monomial>>) -> Expr {
        let mut out = Vec::new();
        for m in &self.terms {
            for k in 0..m.atoms.len() {
                if let Some(da) = d_atom(&m.atoms[k].0) {
                    let rest = m.lower(k);
                    for d in da {
                        let mut atoms = rest.atoms.clone();
                        atoms.extend(d.atoms);
                        merge_atoms(&mut atoms);
                        out.push(Monomial {
                            coeff: rest.coeff * d.coeff,
                            atoms,
                        });
                    }
                }
            }
        }
        Expr::from_monomials(out)
    }

    /// Time derivative in the moving frame (coordinates and signals advance
    /// their derivative order; spatial factors and constants are fixed).
    #[must_use]
    pub fn d_time(&self) -> Expr {
        self.product_rule(|a| match a {
            Atom::Coord { field, idx, order } => Some(vec![raw(Atom::Coord {
                field: *field,
                idx: *idx,
                order: order + 1,
            })]),
            Atom::Signal { k, d } => Some(vec![raw(Atom::Signal { k: *k, d: d + 1 })]),
            _ => None,
        })
    }

    /// Partial derivative with respect to spatial variable `v`.
    #[must_use]
    pub fn d_var(&self, v: u8) -> Expr {
        self.product_rule(|a| match a {
            Atom::Var(w) if *w == v => Some(vec![Monomial::constant(Q::ONE)]),
            Atom::Mode {
                field,
                idx,
                deriv,
                var,
            } if *var == v => Some(vec![raw(Atom::Mode {
                field: *field,
                idx: *idx,
                deriv: deriv + 1,
                var: *var,
            })]),
            // d/dv int_0^v f(s) ds = f(v): rename the integration variable to v.
            Atom::Int(int) if int.var == v + 1 => Some(vec![int.body.shift_vars(int.var, -1)]),
            _ => None,
        })
    }

    /// Partial derivative with respect to `q_{field,i}` differentiated
    /// `order` times in time (`order = 1`: a generalized speed). The
    /// Kronecker delta renames the matched summation index to `i`.
    #[must_use]
    pub fn d_coord(&self, field: u16, order: u8) -> Expr {
        let mut out = Vec::new();
        for m in &self.terms {
            for k in 0..m.atoms.len() {
                if let Atom::Coord {
                    field: f,
                    idx,
                    order: o,
                } = &m.atoms[k].0
                    && *f == field
                    && *o == order
                {
                    let rest = m.lower(k);
                    let rest = match idx {
                        Idx::Sum(n) => {
                            let n = *n;
                            rest.map_idx(&mut |j| if j == Idx::Sum(n) { Idx::I } else { j })
                        }
                        Idx::I => rest,
                    };
                    out.push(rest);
                }
            }
        }
        Expr::from_monomials(out)
    }

    /// Partial derivative by the motion signal `k` differentiated `d` times
    /// (a free speed's partial velocity: `d vP / d w3`). Signals never occur
    /// inside nested integrals (those are purely spatial).
    #[must_use]
    pub fn d_signal(&self, k: u8, d: u8) -> Expr {
        let mut out = Vec::new();
        for m in &self.terms {
            for n in 0..m.atoms.len() {
                if m.atoms[n].0 == (Atom::Signal { k, d }) {
                    out.push(m.lower(n));
                }
            }
        }
        Expr::from_monomials(out)
    }

    /// Rename spatial variables `v >= from` by `delta`.
    #[must_use]
    pub fn shift_vars(&self, from: u8, delta: i8) -> Expr {
        Expr::from_monomials(
            self.terms
                .iter()
                .map(|m| m.shift_vars(from, delta))
                .collect(),
        )
    }

    /// `int_0^{Var(var - 1)} self ds`, where `self` is already written in
    /// `Var(var)`: factors independent of the integration variable are pulled
    /// out and sums split, so each integral atom holds one spatial monomial.
    #[must_use]
    pub fn integrate_from_zero(&self, var: u8) -> Expr {
        let mut out = Vec::new();
        for m in &self.terms {
            let (dep, indep): (Vec<_>, Vec<_>) = m
                .atoms
                .iter()
                .cloned()
                .partition(|(a, _)| a.depends_on_var(var));
            let mut atoms = indep;
            if dep.is_empty() {
                // int_0^u c ds = c u
                atoms.push((Atom::Var(var - 1), 1));
            } else {
                atoms.push((
                    Atom::Int(Box::new(Integral {
                        var,
                        body: Monomial {
                            coeff: Q::ONE,
                            atoms: dep,
                        },
                    })),
                    1,
                ));
            }
            merge_atoms(&mut atoms);
            out.push(Monomial {
                coeff: m.coeff,
                atoms,
            });
        }
        Expr::from_monomials(out)
    }

    /// Substitute atoms: `f` returns a replacement expression for an atom
    /// (applied to top-level atoms only), or `None` to keep it. Replacements
    /// must not carry summation indices (they are signals and constants). An
    /// atom with a negative power is replaced only when the replacement is
    /// invertible ([`Expr::recip_constant`]).
    #[must_use]
    pub fn substitute(&self, mut f: impl FnMut(&Atom) -> Option<Expr>) -> Expr {
        let mut out = Vec::new();
        for m in &self.terms {
            let mut acc = vec![Monomial::constant(m.coeff)];
            for (a, p) in &m.atoms {
                let replacement = f(a).and_then(|e| {
                    if *p < 0 {
                        e.recip_constant().map(|r| r.pow(p.unsigned_abs()))
                    } else {
                        Some(e.pow(p.unsigned_abs()))
                    }
                });
                let factor: Vec<Monomial> = match replacement {
                    Some(e) => e.terms,
                    None => vec![Monomial {
                        coeff: Q::ONE,
                        atoms: vec![(a.clone(), *p)],
                    }],
                };
                let mut next = Vec::with_capacity(acc.len() * factor.len());
                for x in &acc {
                    for y in &factor {
                        let mut atoms = x.atoms.clone();
                        atoms.extend(y.atoms.iter().cloned());
                        merge_atoms(&mut atoms);
                        next.push(Monomial {
                            coeff: x.coeff * y.coeff,
                            atoms,
                        });
                    }
                }
                acc = next;
            }
            out.extend(acc);
        }
        Expr::from_monomials(out)
    }
}
