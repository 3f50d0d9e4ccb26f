//! The crate's error type: each message names the file, topic, signal or setting and says what
//! to do.

use std::path::PathBuf;

/// What can go wrong while applying a model to a log.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ApplyError {
    /// Loading model.json or picking the row failed.
    #[error(transparent)]
    Model(#[from] driftfuse_runfile::RunFileError),
    /// model.json predates `driftfuse apply`: it does not say which channels the model reads.
    #[error("{}: this model file does not list the channels its models read (no `inputs`: it was written before `driftfuse apply` existed); re-run the pipeline with this driftfuse (`driftfuse run PIPELINE.toml`) and apply the new model.json", path.display())]
    NoInputs {
        /// model.json.
        path: PathBuf,
    },
    /// The model file is inconsistent (a feature that does not parse, a signal without a channel).
    #[error("{}: {problem}; re-run the pipeline that wrote it", path.display())]
    BadModelFile {
        /// model.json.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The log does not carry what the model needs, or carries it differently.
    #[error("{}: does not match the model ({}, row `{row}`): {differs}; {hint}", input.display(), model.display())]
    Mismatch {
        /// The log.
        input: PathBuf,
        /// model.json.
        model: PathBuf,
        /// The row applied.
        row: String,
        /// What differs, with both values.
        differs: String,
        /// What to do.
        hint: String,
    },
    /// An option is invalid.
    #[error("{option}: {problem}")]
    Option {
        /// The option (`--chunk`, `--bias-topic`).
        option: &'static str,
        /// What is wrong and what is allowed.
        problem: String,
    },
    /// Reading the log failed (not MCAP, damaged, a message that does not decode).
    #[error("reading {}", input.display())]
    Ingest {
        /// The log.
        input: PathBuf,
        /// The reader's error.
        #[source]
        source: Box<driftfuse_mcap::IngestError>,
    },
    /// Writing the output failed (nothing is left at the output path).
    #[error("writing {}", out.display())]
    Write {
        /// The output path.
        out: PathBuf,
        /// The writer's error.
        #[source]
        source: Box<driftfuse_mcap::write::WriteError>,
    },
    /// Resampling or deriving the features failed.
    #[error("deriving the model's features from {}", input.display())]
    Features {
        /// The log.
        input: PathBuf,
        /// The features crate's error.
        #[source]
        source: Box<driftfuse_features::FeatureError>,
    },
    /// The model failed to predict.
    #[error("predicting with row `{row}`")]
    Predict {
        /// The row.
        row: String,
        /// The models crate's error.
        #[source]
        source: Box<driftfuse_models::ModelError>,
    },
}
