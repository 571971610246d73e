//! `kanegen export c`: the scene's specialized kernel as C99.

use crate::{Error, Scene};

/// The emitted C files of one scene.
#[derive(Clone, Debug)]
pub struct CFiles {
    /// File name of the header (`PREFIX.h`).
    pub header_name: String,
    /// The header's text.
    pub header: String,
    /// File name of the source (`PREFIX.c`).
    pub source_name: String,
    /// The source's text.
    pub source: String,
}

/// Emit the scene's specialized kernel as C, with symbols prefixed `prefix_`.
///
/// # Errors
/// Not built yet.
pub fn c_files(scene: &Scene, prefix: &str) -> Result<CFiles, Error> {
    let _ = (scene, prefix);
    Err(Error::new("export c: not built yet"))
}
