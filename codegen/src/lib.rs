//! kanegen: Kane's-method derivation and kernel generation for flexible beams
//! on moving bases.
//!
//! The pipeline is a chain of named phases, one module each:
//! [`parse`] (description text to [`ast`]) → [`check`] (names, types,
//! smoothness; all problems reported together) → [`derive`](mod@derive) (partial
//! velocities, acceleration, Kane's integrands, symbolically with [`sym`]) →
//! [`linearize`] (collection into the term table [`ir::DerivedSystem`]) →
//! [`audit`] (equations for people and tools).

pub mod ast;
pub mod audit;
pub mod derive;
pub mod linearize;
pub mod sym;

pub use kanegen_runtime::ir;

use std::path::Path;

/// Everything derived from one description.
#[derive(Clone, Debug)]
pub struct Derivation {
    /// The term table.
    pub system: ir::DerivedSystem,
    /// The symbolic kinematics behind it (for audits).
    pub kinematics: derive::Kinematics,
    /// The description file it came from, if any (for `cargo:rerun-if-changed`).
    pub source_path: Option<std::path::PathBuf>,
}

/// Errors of the generator, each naming where the problem is.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The description does not parse, does not check, or cannot be derived.
    #[error("{0}")]
    Description(Box<diagnostic::Diagnostics>),
    /// A model name that is neither shipped nor a readable file.
    #[error("unknown model `{name}`: expected one of {shipped:?} or a path to a description file")]
    UnknownModel {
        /// What was asked for.
        name: String,
        /// The shipped model names.
        shipped: Vec<String>,
    },
    /// A description file that exists but cannot be used (unreadable, not
    /// UTF-8 text, a folder).
    #[error("{path}: {cause}")]
    ModelFile {
        /// The file as given.
        path: String,
        /// The real cause.
        cause: String,
    },
    /// An order of the derivation that is not supported.
    #[error("{}", derive::unsupported_order_message(i64::from(*order)))]
    UnsupportedOrder {
        /// What was asked for.
        order: u8,
    },
    /// The derived equations cannot be put in the term table's form.
    #[error("model `{model}`: {message}")]
    Linearize {
        /// Model name.
        model: String,
        /// What went wrong.
        message: String,
    },
}

pub(crate) fn ast_count_text(fd: &ast::FieldDecl) -> String {
    match &fd.count {
        ast::ModeCount::Param(n) => n.text.clone(),
        ast::ModeCount::Fixed(k, _) => k.to_string(),
    }
}

/// Derive a model from description text, linearized (order 1). `file`
/// names it in diagnostics.
///
/// # Errors
/// Every problem of the description, rendered with file, line, column and a
/// caret, or a failure to collect the equations.
pub fn derive_source(source: &str, file: &str) -> Result<Derivation, Error> {
    derive_source_order(source, file, 1)
}

/// Derive a model from description text, keeping every term of degree at
/// most `order` (one of [`derive::SUPPORTED_ORDERS`]) in the coordinates and
/// their rates.
///
/// # Errors
/// An unsupported order, every problem of the description, or a failure to
/// collect the equations.
pub fn derive_source_order(source: &str, file: &str, order: u8) -> Result<Derivation, Error> {
    if !derive::SUPPORTED_ORDERS.contains(&order) {
        return Err(Error::UnsupportedOrder { order });
    }
    let model = parse::parse_str(source, file).map_err(|d| Error::Description(Box::new(d)))?;
    check::check(&model, &kanegen_runtime::modes::family_max_derivative)
        .map_err(|d| Error::Description(Box::new(d.with_source(file, source))))?;
    check::check_order(&model, order).map_err(|e| {
        let mut d = diagnostic::Diagnostics::new(file, source);
        d.push(e);
        Error::Description(Box::new(d))
    })?;
    let kin = derive::derive_order(&model, order).map_err(|errs| {
        let mut d = diagnostic::Diagnostics::new(file, source);
        for e in errs {
            d.push(diagnostic::Diagnostic::new(e.message, e.span));
        }
        Error::Description(Box::new(d))
    })?;
    let system = linearize::linearize(&kin).map_err(|message| Error::Linearize {
        model: kin.names.model.clone(),
        message,
    })?;
    Ok(Derivation {
        system,
        kinematics: kin,
        source_path: None,
    })
}

/// Derive a shipped model by name (`cl`, `hdv`) or a description file by
/// path, linearized (order 1).
///
/// # Errors
/// An unknown name or unreadable file, or any problem of the description.
pub fn derive_model(name_or_path: &str) -> Result<Derivation, Error> {
    derive_model_order(name_or_path, 1)
}

/// [`derive_model`] to a given order (see [`derive_source_order`]).
///
/// # Errors
/// An unsupported order, an unknown name or unreadable file, or any problem
/// of the description.
pub fn derive_model_order(name_or_path: &str, order: u8) -> Result<Derivation, Error> {
    if let Some(src) = models::shipped(name_or_path) {
        return derive_source_order(src, &format!("<shipped model `{name_or_path}`>"), order);
    }
    let path = Path::new(name_or_path);
    // A name that is no file at all is an unknown model; a file that exists
    // but cannot be read (or is not text) is named with the real cause.
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Error::UnknownModel {
                name: name_or_path.to_string(),
                shipped: models::SHIPPED.iter().map(|s| (*s).to_string()).collect(),
            });
        }
        Err(e) => {
            return Err(Error::ModelFile {
                path: name_or_path.to_string(),
                cause: if path.is_dir() {
                    "is a folder, not a description file".to_string()
                } else {
                    format!("cannot read the description file: {e}")
                },
            });
        }
    };
    let src = String::from_utf8(bytes).map_err(|e| Error::ModelFile {
        path: name_or_path.to_string(),
        cause: format!(
            "not a description file: not UTF-8 text at byte {}",
            e.utf8_error().valid_up_to()
        ),
    })?;
    let mut d = derive_source_order(&src, name_or_path, order)?;
    d.source_path = Some(path.to_path_buf());
    Ok(d)
}
pub mod check;
pub mod config;
pub mod diagnostic;
pub mod emit;
pub mod emit_c;
mod emit_free;
pub mod models;
pub mod parse;
mod plan;
pub mod scene;
pub mod scene_file;
pub mod specialize;
pub use config::{Config, GenerateError, Generated};
