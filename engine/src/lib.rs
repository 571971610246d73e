//! kanegen-engine: from a scene file to answers.
//!
//! The generator (`kanegen`) derives a model's equations and specializes
//! kernels; the runtime (`kanegen-runtime`) integrates systems. This crate
//! is what sits between them and any front end (the `kanegen` command, an
//! FMU exporter, a user's program): it loads a scene ([`Scene`], the same
//! TOML file a build script hands to `kanegen::Config::scene_file`), runs
//! it ([`simulate`] streams rows to a [`RowSink`], [`run()`] keeps a
//! [`History`]), judges CL against HDV ([`judge`]) and linear HDV against
//! its order-3 model ([`linearization`]), and runs the studies:
//! the seed paper's reproduction ([`reproduce`]), validity maps
//! ([`sweep`]), work-precision ([`workprecision`]) and natural frequencies
//! ([`campbell`]). It prints nothing and draws nothing; output files are
//! written atomically ([`output`]).
//!
//! ```no_run
//! use kanegen_engine::{Scene, simulate, CsvSink};
//!
//! let scene = Scene::load("examples/scenes/spin-up-ts15.toml".as_ref())?;
//! let mut csv = CsvSink::new(std::io::stdout(), &scene.solve.outputs);
//! let summary = simulate(&scene, &mut csv, &|_t| {})?;
//! eprintln!("{} rows, {} steps", summary.rows, summary.work.steps);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod campbell;
pub mod export;
pub mod judge;
pub mod linearization;
pub mod output;
pub mod report;
pub mod reproduce;
pub mod run;
pub mod seeds;
pub mod sweep;
pub mod validity;
pub mod workprecision;

pub use kanegen::scene_file::{Scene, SceneError, Signal};
pub use run::{CsvSink, History, RowSink, Stop, Summary, Work, run, simulate};

use std::fmt;

/// An error for the user: a one-line reason first, then optional detail
/// lines (causes, hints), as every front end shows them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error {
    /// The one-line reason.
    pub reason: String,
    /// Further lines.
    pub detail: Vec<String>,
}

impl Error {
    /// An error from a message; its first line is the reason, the rest
    /// detail.
    pub fn new(message: impl Into<String>) -> Error {
        let message: String = message.into();
        let mut lines = message.lines();
        let reason = lines.next().unwrap_or_default().to_string();
        let detail = lines.map(str::to_string).collect();
        Error { reason, detail }
    }

    /// An error with a reason and explicit detail lines.
    #[must_use]
    pub fn with_detail(reason: impl Into<String>, detail: Vec<String>) -> Error {
        Error {
            reason: reason.into(),
            detail,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.reason)?;
        for line in &self.detail {
            write!(f, "\n{line}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Error {}

macro_rules! from_display {
    ($($t:ty),*) => {$(
        impl From<$t> for Error {
            fn from(e: $t) -> Error {
                Error::new(e.to_string())
            }
        }
    )*};
}

from_display!(
    SceneError,
    kanegen::Error,
    kanegen::GenerateError,
    std::io::Error,
    String,
    &str,
    std::fmt::Error,
    serde_json::Error
);
