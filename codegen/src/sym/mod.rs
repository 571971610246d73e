//! A focused symbolic engine for Kane's method on a continuum body.
//!
//! Not a general CAS: an expression is a sum of monomials over exact
//! rational coefficients, and a monomial is a product of *atoms* raised to
//! nonzero integer powers (negative only for constants: `x / L` is
//! `x L^-1`). The atoms are exactly what the derivation of a beam on a
//! moving base needs: the model's constants, the prescribed motion signals
//! (and their time derivatives), spatial variables, mode functions with
//! symbolic indices, generalized coordinates (and their time derivatives),
//! and nested integrals `int_0^{upper} ... ds`.
//!
//! Two design choices keep it small and fast:
//!
//! - **Mode expansions are symbolic sums.** A field `u2` is the single
//!   monomial `phi_{u2,n}(x) q_{u2,n}` with an implied sum over a summation
//!   index `n`. Each monomial binds its own summation indices, so products
//!   rename the right factor's indices apart ([`Expr::mul`]) and
//!   differentiation with respect to `qdot_{a,i}` is a Kronecker delta that
//!   renames `n` to the equation index `i`.
//! - **Integrals are normalized on construction.** Everything that does not
//!   depend on the integration variable (coordinates, signals, constants,
//!   outer variables) is pulled out, and sums are split, so an integral atom
//!   holds one purely spatial monomial. Spatial variables are numbered by
//!   nesting depth (`x` = 0, the variable of an integral whose upper limit is
//!   variable `k` is `k + 1`), which makes equal integrals structurally equal.
//!
//! Expressions are truncated at [`MAX_ORDER`] in the generalized coordinates:
//! the linearized equations need no more (see `linearize`); a derivation to
//! a higher order raises the bound for its duration ([`with_max_order`]).

mod eval;
mod expr;
mod rational;
mod vector;

pub use eval::{Env, EvalError, Evaluator};
pub use expr::{Atom, Expr, Idx, Integral, MAX_ORDER, Monomial, max_order, with_max_order};
pub use rational::{Q, take_overflow};
pub use vector::Vector;
