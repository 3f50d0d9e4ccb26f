//! The crate's error type: every variant says what, where (file, line, key, dataset, model)
//! and what to do.

use std::fmt;
use std::path::PathBuf;

use thiserror::Error;

/// A position in the pipeline file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The pipeline file.
    pub file: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// 1-based column, when known.
    pub col: Option<usize>,
    /// Dotted key path (`models.fused.members[1]`), when known.
    pub key: Option<String>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
            if let Some(c) = self.col {
                write!(f, ":{c}")?;
            }
        }
        if let Some(k) = &self.key {
            write!(f, " (key `{k}`)")?;
        }
        Ok(())
    }
}

/// What went wrong in a pipeline.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The pipeline file does not parse or has a value of the wrong shape.
    #[error("{at}: {message}{}", hint_suffix(.hint))]
    Spec {
        /// Where.
        at: Box<Location>,
        /// What.
        message: String,
        /// What to do (did-you-mean, allowed values), if anything.
        hint: Option<String>,
    },
    /// A file could not be read or written.
    #[error("{what} {}; check the path and its permissions", .path.display())]
    Io {
        /// What was being done.
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A dataset could not be simulated.
    #[error("dataset `{dataset}`: simulating {}", .spec.display())]
    Sim {
        /// Dataset name.
        dataset: String,
        /// The dataset spec file.
        spec: PathBuf,
        /// The simulator's error.
        source: Box<driftfuse_sim::SimError>,
    },
    /// A dataset given as a table could not be read.
    #[error("dataset `{dataset}`: reading the table")]
    Table {
        /// Dataset name.
        dataset: String,
        /// The table reader's error (it names the file, line and column).
        source: Box<driftfuse_table::TableError>,
    },
    /// A dataset given as a ROS 2 bag could not be read.
    #[error("dataset `{dataset}`: reading the ROS 2 bag")]
    Bag {
        /// Dataset name.
        dataset: String,
        /// The bag reader's error (it names the file, topic, type or row).
        source: Box<driftfuse_rosbag2::BagError>,
    },
    /// A dataset could not be read.
    #[error("dataset `{dataset}`: reading {}", .path.display())]
    Ingest {
        /// Dataset name.
        dataset: String,
        /// The MCAP file.
        path: PathBuf,
        /// The reader's error.
        source: Box<driftfuse_mcap::IngestError>,
    },
    /// Resampling or feature derivation failed.
    #[error("dataset `{dataset}`, {stage}")]
    Features {
        /// Dataset (and segment) name.
        dataset: String,
        /// Which step (resampling the fit grid, deriving model `x`'s features, ...).
        stage: String,
        /// The features crate's error.
        source: Box<driftfuse_features::FeatureError>,
    },
    /// A model could not be fitted or applied.
    #[error("model `{model}` ({stage})")]
    Model {
        /// Model name.
        model: String,
        /// `fit on train`, `predict on rerun`, ...
        stage: String,
        /// The models crate's error.
        source: Box<driftfuse_models::ModelError>,
    },
    /// The Allan analysis of a row failed.
    #[error("Allan analysis of row `{row}` on `{dataset}`")]
    Allan {
        /// Row name.
        row: String,
        /// Dataset.
        dataset: String,
        /// The Allan crate's error.
        source: Box<driftfuse_allan::AllanError>,
    },
    /// Data that passed validation cannot be evaluated (no rows left, etc.).
    #[error("{what}; {hint}")]
    Data {
        /// What.
        what: String,
        /// What to do.
        hint: String,
    },
    /// Writing the report failed.
    #[error("writing the report: {0}")]
    Report(#[from] Box<driftfuse_report::ReportError>),
}

fn hint_suffix(h: &Option<String>) -> String {
    match h {
        Some(h) => format!("; {h}"),
        None => String::new(),
    }
}

/// The closest of `candidates` to `word` (Jaro–Winkler ≥ 0.8 or edit distance ≤ 2).
pub fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    let mut best: Option<(f64, &str)> = None;
    for c in candidates {
        let jw = strsim::jaro_winkler(word, c);
        let lev = strsim::levenshtein(word, c);
        let ok = jw >= 0.8 || lev <= 2;
        if ok && best.is_none_or(|(s, _)| jw > s) {
            best = Some((jw, c));
        }
    }
    best.map(|(_, c)| c.to_string())
}
