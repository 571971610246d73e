//! `kanegen export fmu`: an FMI 2.0 FMU (model exchange and co-simulation)
//! built from the C of [`super::c`].

use std::path::Path;

use crate::{Error, Scene};

/// Build the FMU of a scene at `out`.
///
/// # Errors
/// Not built yet.
pub fn fmu(scene: &Scene, out: &Path) -> Result<(), Error> {
    let _ = (scene, out);
    Err(Error::new("export fmu: not built yet"))
}
