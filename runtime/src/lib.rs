//! Run-time support for kanegen.
//!
//! - [`ir`]: the derived system (term table), the contract with the generator;
//! - [`system`]: the traits that generated kernels and the generic path implement;
//! - [`motion`]: the prescribed motion signals as the systems see them.

pub mod ir;
pub mod motion;
pub mod system;
