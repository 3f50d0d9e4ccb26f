//! The crate's error type: every message names the file, training set or row and says what to
//! do.

use std::path::PathBuf;

/// What can go wrong while reading a run's `model.json` and picking a model in it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunFileError {
    /// Reading the file failed.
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
    /// The file is not JSON or lacks the run-models structure.
    #[error("{}: not a driftfuse run model file: {reason}; pass the model.json that `driftfuse run` wrote into its run directory", path.display())]
    NotRunModels {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The file's `format_version` is not the one this build reads.
    #[error("{}: model file format_version {found}, this driftfuse reads version {supported}; re-run the pipeline with this driftfuse (`driftfuse run PIPELINE.toml`), or export with the driftfuse version that wrote the file", path.display())]
    FormatVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u64,
        /// Version this build reads.
        supported: u32,
    },
    /// A model artifact has a format version this build cannot read.
    #[error("{}: model `{row}` of training set `{training_set}` is an artifact of format_version {found}, this driftfuse reads version {supported}; re-run the pipeline with this driftfuse, or export with the driftfuse version that wrote it", path.display())]
    ArtifactVersion {
        /// The file.
        path: PathBuf,
        /// Training set label.
        training_set: String,
        /// Model row.
        row: String,
        /// Version in the artifact.
        found: u64,
        /// Version this build reads.
        supported: u32,
    },
    /// A model artifact does not load (bad structure, inconsistent model).
    #[error("{}: model `{row}` of training set `{training_set}` does not load; the file may be damaged or hand-edited, re-run the pipeline", path.display())]
    Artifact {
        /// The file.
        path: PathBuf,
        /// Training set label.
        training_set: String,
        /// Model row.
        row: String,
        /// What the models crate said.
        source: Box<driftfuse_models::ModelError>,
    },
    /// `--training-set` is needed (several) or names none of them.
    #[error("{}: {problem}; pass --training-set with one of: {}", path.display(), available.join(", "))]
    TrainingSet {
        /// The file.
        path: PathBuf,
        /// What is wrong (`it holds 2 training sets`, `no training set `x``).
        problem: String,
        /// The labels in the file.
        available: Vec<String>,
    },
    /// `--row` is needed (not exactly one fusion) or names none of the rows.
    #[error("{}: {problem}; pass --row with one of: {}", path.display(), available.join(", "))]
    Row {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
        /// `name (kind)` of every row of the training set.
        available: Vec<String>,
    },
    /// The file's feature list and the artifact's feature names disagree.
    #[error("{}: model `{row}`: the file lists features [{listed}] but the artifact reads [{artifact}]; the file is inconsistent, re-run the pipeline", path.display())]
    FeatureList {
        /// The file.
        path: PathBuf,
        /// Model row.
        row: String,
        /// Features listed in the entry.
        listed: String,
        /// Features of the artifact.
        artifact: String,
    },
}
