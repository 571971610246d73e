//! The model descriptions shipped with kanegen, available by name.
//!
//! - `cl`: the classical linear beam (the seed paper's CL modeling): the
//!   displacement components are expanded in modes directly.
//! - `hdv`: the hybrid-deformation-variable beam: the axial *stretch* is
//!   expanded, and the axial displacement follows from it and the bending
//!   slopes, which keeps the motion-induced stiffening CL loses.
//!
//! The files live in `codegen/models/` and double as examples of the
//! description language.

/// The names of the shipped descriptions.
pub const SHIPPED: &[&str] = &["cl", "hdv"];

/// The source text of a shipped description (`"cl"`, `"hdv"`), or `None`.
#[must_use]
pub fn shipped(name: &str) -> Option<&'static str> {
    match name {
        "cl" => Some(include_str!("../models/cl.kane")),
        "hdv" => Some(include_str!("../models/hdv.kane")),
        _ => None,
    }
}
