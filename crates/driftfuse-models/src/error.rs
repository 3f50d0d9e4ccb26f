//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong while fitting, predicting or loading a model.
///
/// Each variant says what was wrong, where (row, column, feature or term name) and, where it
/// helps, what to do about it.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ModelError {
    /// Feature matrix, target and feature names disagree in size.
    #[error("shape mismatch: {what}")]
    ShapeMismatch {
        /// Which lengths disagree, with their values.
        what: String,
    },
    /// Too few rows to fit (or to cross-validate) the model.
    #[error("too few rows: {got} given, {need} needed ({why})")]
    TooFewRows {
        /// Rows available.
        got: usize,
        /// Rows needed.
        need: usize,
        /// Why that many are needed.
        why: String,
    },
    /// A NaN or infinite value in the input.
    #[error(
        "non-finite value {value} in {place} at row {row}; drop or fill such rows before fitting"
    )]
    NonFinite {
        /// `feature '<name>'` or `target`.
        place: String,
        /// Row index (0-based).
        row: usize,
        /// The offending value.
        value: f64,
    },
    /// A feature is constant on the training rows, so it cannot be standardized.
    #[error("feature '{feature}' is constant ({value}) on the {rows} training rows; remove it from the feature set")]
    ConstantFeature {
        /// Feature name.
        feature: String,
        /// Its constant value.
        value: f64,
        /// Rows it was constant over.
        rows: usize,
    },
    /// A term names a feature the matrix does not have.
    #[error("term '{term}' uses unknown feature '{feature}'; available features: {available}")]
    UnknownFeature {
        /// The term as written.
        term: String,
        /// The unknown feature name.
        feature: String,
        /// The feature names that exist.
        available: String,
    },
    /// A term could not be parsed.
    #[error("cannot parse term '{term}': {why} (write terms like \"1\", \"T\", \"T^2\", \"T*dT/dt@60s\")")]
    BadTerm {
        /// The term as written.
        term: String,
        /// What is wrong with it.
        why: String,
    },
    /// The least-squares design matrix is rank deficient.
    #[error("design matrix is rank deficient: term '{term}' is (nearly) a linear combination of the terms before it (relative pivot {relative_pivot:.3e}); drop it or one of its collinear partners")]
    RankDeficient {
        /// The term found collinear.
        term: String,
        /// Its pivot relative to the largest.
        relative_pivot: f64,
    },
    /// A hyperparameter is out of range.
    #[error("invalid hyperparameter {name} = {value}: {why}")]
    InvalidParam {
        /// Parameter name.
        name: String,
        /// Value given (as text).
        value: String,
        /// Allowed range.
        why: String,
    },
    /// The prediction input does not match the features the model was fitted on.
    #[error("prediction input has features [{got}] but the model was fitted on [{expected}]")]
    FeatureMismatch {
        /// Names the model expects.
        expected: String,
        /// Names given.
        got: String,
    },
    /// The linfa-svm solver failed.
    #[error("linfa-svm failed: {0}")]
    Linfa(String),
    /// An artifact could not be read or written.
    #[error("model artifact: {0}")]
    Artifact(String),
    /// An artifact has a format version this build cannot read.
    #[error("model artifact has format version {found}, this build reads version {supported}; refit the model or use a matching driftfuse")]
    ArtifactVersion {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
}
