//! `kanegen audit MODEL [--format ...] [--scene SCENE.toml] [--diff OTHER]
//! [--order K]`.

use std::fmt::Write as _;
use std::path::Path;

use kanegen::audit;
use kanegen::specialize::specialize;

use kanegen_engine::Scene;
use kanegen_engine::run as engine;

use crate::CliError;

/// Audit output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Markdown with LaTeX math.
    Markdown,
    /// A LaTeX fragment.
    Latex,
    /// The term table as JSON (the documented schema of
    /// `kanegen_runtime::ir::DerivedSystem`); with `--scene`, an object
    /// `{"system": <specialized system>, "dropped": [{kind, what, why}]}`.
    Json,
    /// Plain text for terminals.
    Text,
}

impl Format {
    fn library(self) -> audit::Format {
        match self {
            Format::Markdown => audit::Format::Markdown,
            Format::Latex => audit::Format::Latex,
            Format::Json => audit::Format::Json,
            Format::Text => audit::Format::Text,
        }
    }
}

/// Print the audit of `model` to standard output, derived to `order` (else
/// the scene's order, else 1); a `diff` model is derived to the same order.
///
/// # Errors
/// A model that cannot be derived (also at the order asked), or a scene that
/// cannot be read or does not fit the model.
pub fn run(
    model: &str,
    format: Format,
    scene: Option<&Path>,
    diff: Option<&str>,
    overrides: &[(String, f64)],
    order: Option<u8>,
) -> Result<(), CliError> {
    if scene.is_none() && !overrides.is_empty() {
        return Err(CliError::new(
            "`--constant` needs `--scene`: the audited equations are symbolic in the constants",
        ));
    }
    let loaded = scene.map(Scene::load).transpose()?;
    let order = order.or(loaded.as_ref().map(Scene::order)).unwrap_or(1);
    let a = engine::derivation_order(model, order)?;
    let mut out = match diff {
        Some(other) => {
            let b = engine::derivation_order(other, order)?;
            audit::diff(&a, &b, format.library())
        }
        None if scene.is_some() && format == Format::Json => String::new(),
        None => audit::render(&a, format.library()),
    };
    if let Some(mut scene) = loaded {
        scene.set_constants(overrides);
        if let Some((n, _)) = overrides
            .iter()
            .find(|(n, _)| !a.system.constants.contains(n))
        {
            return Err(CliError::new(format!(
                "`--constant {n}=...`: model `{model}` has no constant `{n}` (its constants: {})",
                a.system.constants.join(", ")
            )));
        }
        let modes = scene
            .field_modes(&a.system)
            .map_err(|e| CliError::new(format!("{}: {e}", scene.file)))?;
        let spec = scene.spec(&a.system);
        let sp = specialize(&a.system, &spec, &modes)
            .map_err(|e| CliError::new(format!("{}: {e}", scene.file)))?;
        if format == Format::Json {
            let dropped: Vec<serde_json::Value> = sp
                .dropped
                .iter()
                .map(|d| {
                    serde_json::json!({
                        "kind": format!("{:?}", d.kind).to_lowercase(),
                        "what": d.what,
                        "why": d.why,
                    })
                })
                .collect();
            let v = serde_json::json!({ "system": sp.system, "dropped": dropped });
            out = serde_json::to_string_pretty(&v).map_err(CliError::from)? + "\n";
        } else {
            let mut title = format!(
                "Specialization to scene `{}` ({}), modes {}",
                spec.name,
                spec.describe(),
                modes
                    .iter()
                    .map(|(f, n)| format!("{f} = {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            if !overrides.is_empty() {
                let given: Vec<String> = overrides
                    .iter()
                    .map(|(n, v)| format!("{n} = {v}"))
                    .collect();
                let _ = write!(title, ", constants {}", given.join(", "));
            }
            let _ = match format {
                Format::Markdown => writeln!(out, "\n## {title}\n"),
                Format::Latex => writeln!(
                    out,
                    "\n\\section*{{{}}}\n\\begin{{itemize}}",
                    latex_escape(&title)
                ),
                _ => writeln!(
                    out,
                    "\n{title}\n{}",
                    "=".repeat(title.chars().count().min(78))
                ),
            };
            if sp.dropped.is_empty() {
                let _ = writeln!(out, "Nothing is dropped.");
            }
            for d in &sp.dropped {
                let _ = match format {
                    Format::Markdown => writeln!(out, "- `{}`: {}", d.what, d.why),
                    Format::Latex => writeln!(
                        out,
                        "\\item \\texttt{{{}}}: {}",
                        latex_escape(&d.what),
                        latex_escape(&d.why)
                    ),
                    _ => writeln!(out, "- {}: {}", d.what, d.why),
                };
            }
            if format == Format::Latex {
                let _ = writeln!(out, "\\end{{itemize}}");
            }
            let _ = writeln!(
                out,
                "{}Kept: {} coordinates ({}), {}.",
                if format == Format::Markdown { "\n" } else { "" },
                sp.coordinates(),
                sp.system
                    .fields
                    .iter()
                    .zip(&sp.modes)
                    .map(|(f, n)| format!("{} x {n}", f.name))
                    .collect::<Vec<_>>()
                    .join(", "),
                if sp.is_time_invariant() {
                    "time-invariant"
                } else {
                    "time-varying"
                }
            );
        }
    }
    print!("{out}");
    Ok(())
}

fn latex_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '_' | '%' | '&' | '#' | '$' | '{' | '}' => {
                o.push('\\');
                o.push(c);
            }
            '^' => o.push_str("\\^{}"),
            '\\' => o.push_str("\\textbackslash{}"),
            _ => o.push(c),
        }
    }
    o
}
