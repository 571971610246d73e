//! `kanegen export state-space`: `A, B, C, D` of a time-invariant scene.

use crate::{Error, Scene};

/// The state-space JSON text of a scene, optionally frozen at time `at`.
///
/// # Errors
/// Not built yet.
pub fn state_space_json(scene: &Scene, at: Option<f64>) -> Result<String, Error> {
    let _ = (scene, at);
    Err(Error::new("export state-space: not built yet"))
}
