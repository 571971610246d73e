//! A planar geometrically exact Euler-Bernoulli beam on a moving base: the
//! project's own reference for measuring where kanegen's linearized models
//! stop being accurate (issue 15).
//!
//! It shares nothing with kanegen's derivation: the beam is discretized by
//! gradient-deficient absolute-nodal-coordinate elements (Berzeri & Shabana
//! 2000: cubic Hermite interpolation of the position and its gradient per
//! node, constant mass matrix) with Reissner's exact strains, stretch
//! `eps = |r_X| - 1` and curvature `kappa = (r_X x r_XX)/|r_X|^2`, and no
//! small-deflection assumption anywhere. Shear and rotary inertia are left
//! out, as in kanegen's models, so the two differ only by what linearization
//! drops (and by their discretizations, which the checks bound).
//!
//! - [`element`]: Hermite shape functions and the strain energy density
//!   with exact derivatives.
//! - [`model`]: the cantilever clamped in the moving frame A, its mass and
//!   frame matrices, elastic forces and tangent stiffness, frequencies at
//!   rest, statics under a dead tip load.
//! - [`motion`]: kanegen's spin-up and lateral translation.
//! - [`integrate`]: generalized-alpha with Newton.
//! - [`compare`]: the same scene run by kanegen's engine (linear HDV or a
//!   higher order) and the error measures of the study.
//!
//! Nothing in kanegen's generator, runtime, engine or command depends on
//! this crate; it depends on the engine only to run the model it checks.

pub mod band;
pub mod compare;
pub mod element;
pub mod integrate;
pub mod model;
pub mod motion;

pub use integrate::{Response, Settings, simulate};
pub use model::{Beam, Model};
pub use motion::Motion;

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input: the message names the parameter.
    #[error("{0}")]
    Input(String),
    /// A numerical failure (Newton, factorization).
    #[error("{0}")]
    Numerics(String),
    /// The kanegen engine refused or failed a scene.
    #[error("kanegen: {0}")]
    Engine(#[from] kanegen_engine::Error),
}
