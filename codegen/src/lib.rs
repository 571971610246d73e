//! kanegen: Kane's-method derivation and kernel generation for flexible beams
//! on moving bases.

pub mod ast;
