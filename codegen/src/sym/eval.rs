//! Numeric evaluation of symbolic expressions at a point.
//!
//! The evaluator gives an [`Expr`] (or a [`Vector`]) a floating-point value
//! once every atom has one: an [`Env`] supplies the model constants, the
//! prescribed motion signals and their time derivatives, the mode functions
//! (with their `x`-derivatives) and the generalized coordinates (with their
//! time derivatives); the caller supplies the values of the spatial
//! variables by nesting depth and, if the expression carries it, the value
//! of the equation index `i`.
//!
//! - A **summation index** ([`Idx::Sum`]) is bound by its monomial: the
//!   monomial is summed over every assignment of its summation indices, each
//!   ranging over `0..Env::mode_count(field)` of the field it indexes.
//! - An **integral** `int_0^{Var(v - 1)} body ds` ([`Atom::Int`]) is computed
//!   by composite Gauss-Legendre quadrature with `s = Var(v)`; its body may
//!   hold further integrals, evaluated recursively. Integrands of a beam
//!   derivation are smooth (products of mode functions and polynomials), so
//!   the default rule (4 panels of 12 points) is accurate to rounding for the
//!   low mode numbers tests use.
//!
//! This is the reference semantics the property tests of the engine compare
//! against (derivatives against finite differences, products against
//! products of values); it is written for clarity, not speed.

use std::sync::Arc;

use kanegen_runtime::quadrature::{GaussRule, QuadratureError, gauss_rule};

use super::expr::{Atom, Expr, Idx, Monomial};
use super::vector::Vector;

/// Numeric values of the atoms of an expression.
///
/// Indices passed to [`Env::mode`] and [`Env::coord`] are 0-based mode
/// numbers, below [`Env::mode_count`] of the field.
pub trait Env {
    /// The value of model constant `id` (see [`Atom::Const`]).
    fn constant(&self, id: u16) -> f64;

    /// Prescribed motion signal `k` (0..6: `w1 w2 w3 v1 v2 v3`),
    /// differentiated `d` times in time.
    fn signal(&self, k: u8, d: u8) -> f64;

    /// Mode function `index` of `field`, differentiated `deriv` times in `x`,
    /// at position `x`.
    fn mode(&self, field: u16, index: usize, deriv: u8, x: f64) -> f64;

    /// Generalized coordinate `index` of `field`, differentiated `order`
    /// times in time.
    fn coord(&self, field: u16, index: usize, order: u8) -> f64;

    /// How many modes `field` has: the range of its summation indices.
    fn mode_count(&self, field: u16) -> usize;
}

/// Why an expression could not be evaluated.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A spatial variable of this depth has no value (neither given by the
    /// caller nor bound by an enclosing integral).
    #[error("spatial variable of depth {0} has no value")]
    UnboundVar(u8),
    /// The expression carries the equation index `i` but no value was given
    /// ([`Evaluator::with_index`]).
    #[error("the expression carries the equation index `i` but no value was given")]
    MissingIndex,
    /// The equation index is not a mode of a field it indexes.
    #[error("equation index {index} is out of range for field {field} ({count} modes)")]
    IndexOutOfRange {
        /// The given index value.
        index: usize,
        /// The field.
        field: u16,
        /// That field's mode count.
        count: usize,
    },
    /// One summation index of a monomial indexes two different fields, so
    /// its range is ambiguous (the engine never builds such a monomial).
    #[error("summation index {index} indexes both field {first} and field {second}")]
    IndexFieldMismatch {
        /// The summation index.
        index: u32,
        /// The first field it indexes.
        first: u16,
        /// Another field it indexes.
        second: u16,
    },
    /// An integral's body is not over its own variable (`Int` with depth 0).
    #[error("integral with variable depth 0 has no upper limit")]
    IntegralWithoutLimit,
    /// The quadrature rule could not be built.
    #[error("quadrature: {0}")]
    Quadrature(String),
}

impl From<QuadratureError> for EvalError {
    fn from(e: QuadratureError) -> Self {
        EvalError::Quadrature(e.to_string())
    }
}

/// Evaluates expressions against an [`Env`].
///
/// ```
/// use kanegen::sym::{Atom, Env, Evaluator, Expr};
///
/// struct Unit;
/// impl Env for Unit {
///     fn constant(&self, _: u16) -> f64 { 2.0 }
///     fn signal(&self, _: u8, _: u8) -> f64 { 0.0 }
///     fn mode(&self, _: u16, _: usize, _: u8, _: f64) -> f64 { 0.0 }
///     fn coord(&self, _: u16, _: usize, _: u8) -> f64 { 0.0 }
///     fn mode_count(&self, _: u16) -> usize { 1 }
/// }
///
/// // int_0^x c * s ds = c x^2 / 2 with c = 2
/// let body = Expr::atom(Atom::Const(0)).mul(&Expr::atom(Atom::Var(1)));
/// let e = body.integrate_from_zero(1);
/// let ev = Evaluator::new(&Unit).unwrap();
/// let v = ev.eval(&e, &[3.0]).unwrap();
/// assert!((v - 9.0).abs() < 1e-12);
/// ```
pub struct Evaluator<'e, E: Env + ?Sized> {
    env: &'e E,
    rule: Arc<GaussRule>,
    panels: usize,
    index: Option<usize>,
}

impl<'e, E: Env + ?Sized> Evaluator<'e, E> {
    /// Default number of quadrature panels per integral.
    pub const DEFAULT_PANELS: usize = 4;
    /// Default Gauss-Legendre order per panel.
    pub const DEFAULT_ORDER: usize = 12;

    /// An evaluator with the default quadrature and no equation index.
    ///
    /// # Errors
    /// [`EvalError::Quadrature`] if the default rule cannot be built (it
    /// always can).
    pub fn new(env: &'e E) -> Result<Self, EvalError> {
        Ok(Evaluator {
            env,
            rule: gauss_rule(Self::DEFAULT_ORDER)?,
            panels: Self::DEFAULT_PANELS,
            index: None,
        })
    }

    /// Use `panels` panels of an `order`-point Gauss-Legendre rule for each
    /// integral (`panels` is raised to at least 1).
    ///
    /// # Errors
    /// [`EvalError::Quadrature`] for `order == 0`.
    pub fn with_quadrature(mut self, panels: usize, order: usize) -> Result<Self, EvalError> {
        self.rule = gauss_rule(order)?;
        self.panels = panels.max(1);
        Ok(self)
    }

    /// Give the equation index `i` ([`Idx::I`]) the value `i`.
    #[must_use]
    pub fn with_index(mut self, i: usize) -> Self {
        self.index = Some(i);
        self
    }

    /// The value of `expr` where spatial variable `v` is `vars[v]`.
    ///
    /// # Errors
    /// A variable or the equation index without a value, an equation index
    /// out of a field's range, or a malformed monomial (see [`EvalError`]).
    pub fn eval(&self, expr: &Expr, vars: &[f64]) -> Result<f64, EvalError> {
        let mut vars = vars.to_vec();
        let mut total = 0.0;
        for m in expr.terms() {
            total += self.monomial(m, &mut vars)?;
        }
        Ok(total)
    }

    /// The components of `v` (see [`Evaluator::eval`]).
    ///
    /// # Errors
    /// As [`Evaluator::eval`], for any component.
    pub fn eval_vector(&self, v: &Vector, vars: &[f64]) -> Result<[f64; 3], EvalError> {
        Ok([
            self.eval(&v.0[0], vars)?,
            self.eval(&v.0[1], vars)?,
            self.eval(&v.0[2], vars)?,
        ])
    }

    /// One monomial, summed over its summation indices.
    fn monomial(&self, m: &Monomial, vars: &mut Vec<f64>) -> Result<f64, EvalError> {
        let mut bound: Vec<(u32, u16)> = Vec::new();
        for (a, _) in &m.atoms {
            self.collect(a, &mut bound)?;
        }
        let counts: Vec<usize> = bound.iter().map(|&(_, f)| self.env.mode_count(f)).collect();
        if counts.contains(&0) {
            return Ok(0.0);
        }
        let mut assign = vec![0usize; bound.len()];
        let mut total = 0.0;
        loop {
            total += self.product(&m.atoms, vars, &bound, &assign)?;
            let mut k = 0;
            loop {
                if k == assign.len() {
                    return Ok(m.coeff.to_f64() * total);
                }
                assign[k] += 1;
                if assign[k] < counts[k] {
                    break;
                }
                assign[k] = 0;
                k += 1;
            }
        }
    }

    /// Record the summation indices of `a` (and the field each indexes);
    /// check the equation index against the fields it indexes.
    fn collect(&self, a: &Atom, bound: &mut Vec<(u32, u16)>) -> Result<(), EvalError> {
        let (field, idx) = match a {
            Atom::Mode { field, idx, .. } | Atom::Coord { field, idx, .. } => (*field, *idx),
            Atom::Int(int) => {
                for (b, _) in &int.body.atoms {
                    self.collect(b, bound)?;
                }
                return Ok(());
            }
            _ => return Ok(()),
        };
        match idx {
            Idx::Sum(n) => match bound.iter().find(|(m, _)| *m == n) {
                Some(&(_, f)) if f != field => Err(EvalError::IndexFieldMismatch {
                    index: n,
                    first: f,
                    second: field,
                }),
                Some(_) => Ok(()),
                None => {
                    bound.push((n, field));
                    Ok(())
                }
            },
            Idx::I => {
                let i = self.index.ok_or(EvalError::MissingIndex)?;
                let count = self.env.mode_count(field);
                if i < count {
                    Ok(())
                } else {
                    Err(EvalError::IndexOutOfRange {
                        index: i,
                        field,
                        count,
                    })
                }
            }
        }
    }

    fn index_value(&self, idx: Idx, bound: &[(u32, u16)], assign: &[usize]) -> usize {
        match idx {
            // `collect` has checked that the index is present.
            Idx::I => self.index.unwrap_or(0),
            Idx::Sum(n) => bound
                .iter()
                .position(|(m, _)| *m == n)
                .map_or(0, |k| assign[k]),
        }
    }

    /// The product of `atoms` under one assignment of the summation indices.
    fn product(
        &self,
        atoms: &[(Atom, i32)],
        vars: &mut Vec<f64>,
        bound: &[(u32, u16)],
        assign: &[usize],
    ) -> Result<f64, EvalError> {
        let mut p = 1.0;
        for (a, pow) in atoms {
            let v = self.atom(a, vars, bound, assign)?;
            p *= v.powi(*pow);
        }
        Ok(p)
    }

    fn var(vars: &[f64], v: u8) -> Result<f64, EvalError> {
        vars.get(usize::from(v))
            .copied()
            .ok_or(EvalError::UnboundVar(v))
    }

    fn atom(
        &self,
        a: &Atom,
        vars: &mut Vec<f64>,
        bound: &[(u32, u16)],
        assign: &[usize],
    ) -> Result<f64, EvalError> {
        Ok(match a {
            Atom::Const(c) => self.env.constant(*c),
            Atom::Signal { k, d } => self.env.signal(*k, *d),
            Atom::Var(v) => Self::var(vars, *v)?,
            Atom::Mode {
                field,
                idx,
                deriv,
                var,
            } => {
                let x = Self::var(vars, *var)?;
                let n = self.index_value(*idx, bound, assign);
                self.env.mode(*field, n, *deriv, x)
            }
            Atom::Coord { field, idx, order } => {
                let n = self.index_value(*idx, bound, assign);
                self.env.coord(*field, n, *order)
            }
            Atom::Int(int) => {
                let v = usize::from(int.var);
                if v == 0 {
                    return Err(EvalError::IntegralWithoutLimit);
                }
                let upper = Self::var(vars, int.var - 1)?;
                let saved = vars.clone();
                vars.resize(v + 1, 0.0);
                let h = upper / self.panels as f64;
                let mut total = 0.0;
                for p in 0..self.panels {
                    let a = h * p as f64;
                    let b = if p + 1 == self.panels {
                        upper
                    } else {
                        h * (p + 1) as f64
                    };
                    let half = 0.5 * (b - a);
                    let mid = 0.5 * (b + a);
                    for (t, w) in self.rule.nodes().iter().zip(self.rule.weights()) {
                        vars[v] = mid + half * t;
                        total += half
                            * w
                            * int.body.coeff.to_f64()
                            * self.product(&int.body.atoms, vars, bound, assign)?;
                    }
                }
                *vars = saved;
                total
            }
        })
    }
}
