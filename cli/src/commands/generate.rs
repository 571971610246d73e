//! `kanegen generate MODEL --modes A,B,C [--scene SCENE.toml] [-o FILE]`.

use std::path::Path;

use kanegen::Config;

use kanegen_engine::Scene;
use kanegen_engine::run as engine;

use crate::CliError;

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
    overrides: &[(String, f64)],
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
            let mut scene = Scene::load(path)?;
            scene.set_constants(overrides);
            // Bake only the constants the model has.
            let values: Vec<(String, f64)> = scene
                .constants()
                .into_iter()
                .filter(|(n, _)| d.system.constants.contains(n))
                .collect();
            let values: Vec<(&str, f64)> = values.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            config.scene(scene.spec(&d.system)).constants(&values);
        }
        None if overrides.is_empty() => {
            config.runtime_constants();
        }
        None => {
            // Constants given on the command line are baked; the model's
            // others must all be given then.
            let values: Vec<(&str, f64)> =
                overrides.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            config.constants(&values);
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
        Some(path) => kanegen_engine::output::write(path, code.as_bytes())
            .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display()))),
        None => {
            print!("{code}");
            Ok(())
        }
    }
}
