//! The simulator's error type.

use std::path::PathBuf;

/// What can go wrong reading a spec or writing a simulated log.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The spec text is not valid TOML or has an unknown key / wrong type.
    #[error("dataset spec, line {line}, column {column}: {message}")]
    Spec {
        /// 1-based line (0 if unknown).
        line: usize,
        /// 1-based column (0 if unknown).
        column: usize,
        /// The parser's message (names the key).
        message: String,
    },
    /// Same as [`SimError::Spec`], for a spec read from a file.
    #[error("{}:{line}:{column}: {message}", path.display())]
    SpecFile {
        /// Spec file.
        path: PathBuf,
        /// 1-based line (0 if unknown).
        line: usize,
        /// 1-based column (0 if unknown).
        column: usize,
        /// The parser's message (names the key).
        message: String,
    },
    /// The spec file could not be read.
    #[error("cannot read dataset spec {}", path.display())]
    ReadSpec {
        /// Spec file.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A value is out of range in a spec read from a file.
    #[error("{}: key `{key}`: {message}", path.display())]
    InvalidInFile {
        /// Spec file.
        path: PathBuf,
        /// Dotted key, e.g. `noise.pulse_equivalent_arcsec`.
        key: String,
        /// What is wrong and what is expected.
        message: String,
    },
    /// A value is out of range.
    #[error("dataset spec key `{key}`: {message}")]
    Invalid {
        /// Dotted key, e.g. `noise.pulse_equivalent_arcsec`.
        key: String,
        /// What is wrong and what is expected.
        message: String,
    },
    /// The model left the range of f64 / the pulse counter: the spec's coefficients, though
    /// finite and each in range, combine to a non-physical rig.
    #[error(
        "simulation diverged at t = {t_s} s: {what} left the representable range; the spec's \
         coefficients are far outside physical values (check drift.*, noise.*, thermal.* and the \
         temperatures)"
    )]
    Diverged {
        /// Simulated time, s.
        t_s: f64,
        /// Which quantity.
        what: &'static str,
    },
    /// The dataset cache folder could not be created.
    #[error("cannot create dataset cache folder {}", path.display())]
    CacheDir {
        /// The folder.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Writing the MCAP failed.
    #[error(transparent)]
    Write(#[from] driftfuse_mcap::write::WriteError),
}
