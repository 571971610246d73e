//! `kanegen generate MODEL --modes A,B,C [--scene SCENE.toml] [-o FILE]`.

use std::path::Path;

use kanegen::Config;

use crate::CliError;
use crate::engine;
use crate::scene::Scene;

/// Print or write the generated kernel source, as `build.rs` would produce
/// it with [`kanegen::Config`]: the model's fields get `modes` in
/// declaration order. With a scene, the kernel is specialized to it and its
/// beam properties are baked in; without, it is the unspecialized kernel
/// with run-time beam properties.
///
/// # Errors
/// A model that cannot be derived, a wrong number of mode counts, a scene
/// that cannot be read or does not fit, or an output that cannot be written.
pub fn run(
    model: &str,
    modes: &[usize],
    scene: Option<&Path>,
    output: Option<&Path>,
) -> Result<(), CliError> {
    let d = engine::derivation(model)?;
    let fields: Vec<&str> = d.system.fields.iter().map(|f| f.name.as_str()).collect();
    if modes.len() != fields.len() {
        return Err(CliError::new(format!(
            "`--modes`: model `{model}` has {} fields ({}), so give {} counts, got {}",
            fields.len(),
            fields.join(", "),
            fields.len(),
            modes.len()
        )));
    }
    let counts: Vec<(&str, usize)> = fields.iter().copied().zip(modes.iter().copied()).collect();
    let mut config = Config::new();
    config
        .model(model)
        .modes(&counts)
        .emit_rerun_if_changed(false);
    match scene {
        Some(path) => {
            let scene = Scene::load(path)?;
            // Bake only the constants the model has.
            let values: Vec<(String, f64)> = engine::beam_constants(&scene)
                .into_iter()
                .filter(|(n, _)| d.system.constants.contains(n))
                .collect();
            let values: Vec<(&str, f64)> = values.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            config
                .scene(engine::scene_spec(&d.system, &scene))
                .constants(&values);
        }
        None => {
            config.runtime_constants();
        }
    }
    let generated = config
        .generate()
        .map_err(|e| CliError::new(kanegen::config::report(&e)))?;
    let code: String = generated
        .files
        .iter()
        .map(|(_, code)| code.as_str())
        .collect::<Vec<_>>()
        .join("\n");
    match output {
        Some(path) => crate::atomic::write(path, code.as_bytes())
            .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display()))),
        None => {
            print!("{code}");
            Ok(())
        }
    }
}
