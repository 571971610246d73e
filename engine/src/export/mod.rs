//! Export a scene's specialized system to other tools: plain C
//! ([`c`]), an FMI 2.0 FMU built from that C ([`fmu`]), and state-space
//! matrices ([`state_space`]).
//!
//! Every exporter starts from the same place as `kanegen simulate`: the
//! scene's system, specialized to the scene (fields nothing excites, terms
//! the scene's motion zeroes and outputs it does not want are left out).

pub mod c;
pub mod fmu;
pub mod state_space;
