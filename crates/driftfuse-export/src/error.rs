//! The crate's error type: every message names the file, training set, row or feature and says
//! what to do.

use std::path::PathBuf;

/// What can go wrong while loading a run's `model.json` and exporting a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// Writing a file failed.
    #[error("{what} {}{hint}", path.display())]
    Io {
        /// What was being done (`reading`, `writing`).
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// What to do (may be empty), starting with `; `.
        hint: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The run's model file does not read, or names no such model.
    #[error(transparent)]
    RunFile(#[from] driftfuse_runfile::RunFileError),
    /// A feature cannot be derived by the streaming state machine.
    #[error("feature `{feature}`: {reason}; {hint}")]
    Feature {
        /// The feature (expression).
        feature: String,
        /// Why it cannot be exported.
        reason: String,
        /// What to do.
        hint: String,
    },
    /// A kind of model this driftfuse-export does not lower (a newer driftfuse-models).
    #[error("model `{row}` is a kind of model this exporter cannot write as source; update driftfuse-export")]
    Unsupported {
        /// Model row.
        row: String,
    },
    /// A model holds a number that has no literal (NaN or infinity).
    #[error("model `{row}`: {what} is {value}, which a source file cannot hold as a number; the model is unusable, re-fit it")]
    NonFinite {
        /// Model row.
        row: String,
        /// Which number.
        what: String,
        /// The value.
        value: f64,
    },
}
