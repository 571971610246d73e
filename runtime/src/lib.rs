//! Run-time support for kanegen.
//!
//! - [`ir`]: the derived system (term table), the contract with the generator;
//! - [`system`]: the traits that generated kernels and the generic path implement;
//! - [`motion`]: the prescribed motion signals as the systems see them;
//! - [`profile`]: motion profiles, and [`profile::Motion`], a motion by signal name.

pub mod assemble;
pub mod csv;
pub mod generic;
#[cfg(feature = "solvers")]
pub mod integrate;
pub mod ir;
pub mod kernels;
pub(crate) mod linalg;
pub mod modes;
pub mod motion;
pub mod profile;
pub mod quadrature;
pub mod system;

/// The nalgebra version the generated kernels are written against.
pub use nalgebra;
pub mod frequencies;
