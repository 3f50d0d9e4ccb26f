//! driftfuse-runfile: a driftfuse run's model file, `model.json`.
//!
//! `format = "driftfuse-run-models"`, `format_version = 1`: the run's grids ([`GridInfo`]),
//! `define`d names, derivation settings ([`DeriveInfo`]), every fitted model per training set
//! ([`Entry`], the model as a `driftfuse_models::Artifact`) and what the models read from a log
//! ([`Inputs`]). This crate is the one definition of that file: the pipeline writes a
//! [`RunModelsFile`], export and apply read a [`RunModels`] and pick one model with
//! [`RunModels::select`].
//!
//! ```
//! use std::collections::BTreeMap;
//! use driftfuse_runfile::{DeriveInfo, GridInfo, RunModels, RunModelsFile};
//!
//! let file: RunModelsFile<serde_json::Value> = RunModelsFile::new(
//!     "demo",
//!     GridInfo::new("30s".parse()?, "1s".parse()?, 0.5, "30s".parse()?, "hold"),
//!     BTreeMap::new(),
//!     DeriveInfo::default(),
//!     BTreeMap::new(),
//!     None,
//! );
//! let text = serde_json::to_string_pretty(&file)?;
//! let back = RunModels::from_json(&text, std::path::Path::new("model.json"))?;
//! assert_eq!(back.pipeline, "demo");
//! assert!(back.select(None, None).is_err(), "no training set to pick from");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod error;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use driftfuse_features::{SlopeWindow, TimeSpan};
use driftfuse_models::{Artifact, FittedModel, ARTIFACT_FORMAT_VERSION};
use serde::{Deserialize, Serialize};
use sha2::Digest;

pub use error::RunFileError;

/// `format` of a run's model file (what `driftfuse run` writes as `model.json`).
pub const RUN_MODELS_FORMAT: &str = "driftfuse-run-models";
/// The run-models `format_version` this build reads.
pub const RUN_MODELS_FORMAT_VERSION: u32 = 1;

/// The grids and gap policy of the run (`grid` in model.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridInfo {
    /// Fit grid period (training rows).
    pub fit: TimeSpan,
    /// Evaluation grid period (where the run applied its models).
    pub evaluation: TimeSpan,
    /// Smallest covered fraction of a bin.
    pub coverage_min_fraction: f64,
    /// Longest gap filled in slow signals.
    pub max_gap: TimeSpan,
    /// `hold` or `linear`.
    pub fill: String,
}

/// Derivation settings of the run (`derive` in model.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeriveInfo {
    /// Window placement of every `d/dt`.
    pub slope: SlopeWindow,
    /// Smallest present fraction of a slope window.
    pub min_window_fraction: f64,
}

/// What the run's models read from a log (`inputs` in model.json; absent from files written
/// before `driftfuse apply` existed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Inputs {
    /// The gyro channel.
    pub gyro: GyroInput,
    /// Signal name → its channel.
    pub signals: BTreeMap<String, SignalInput>,
    /// Dataset name → what its log held.
    #[serde(default)]
    pub datasets: BTreeMap<String, DatasetInput>,
}

/// The gyro channel of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GyroInput {
    /// Topic.
    pub topic: String,
    /// Field path.
    pub field: String,
    /// The rate unit of a gyro logged as a rate (`mrad/s`, `deg/h`, ...); `None` for pulse counts.
    pub unit: Option<driftfuse_features::RateUnit>,
    /// A multi-axis gyro: axis label → that axis's field (`field` is then the pattern). A
    /// training set `LABEL@AXIS` reads its axis's field ([`split_axis`]).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub axes: BTreeMap<String, String>,
}

impl GyroInput {
    /// The field the gyro of `training_set` is read from: its axis's for a `LABEL@AXIS` set,
    /// else `field`. `None` when the set names an axis the file does not list.
    pub fn field_for(&self, training_set: &str) -> Option<&str> {
        match split_axis(training_set).1 {
            Some(axis) => self.axes.get(axis).map(String::as_str),
            None => Some(&self.field),
        }
    }
}

/// The separator of a segment or training-set label and its gyro axis: `rov[0.6..]@x`.
pub const AXIS_SEPARATOR: char = '@';

/// A label and the gyro axis it belongs to: `("rov[..0.6]", Some("x"))` for `rov[..0.6]@x`,
/// `(label, None)` for a one-axis run. A training set of several segments (`a@x+b@x`) is one
/// axis throughout; its last segment's axis is returned with everything before it.
pub fn split_axis(label: &str) -> (&str, Option<&str>) {
    match label.rsplit_once(AXIS_SEPARATOR) {
        Some((base, axis)) if !axis.is_empty() && !axis.contains(['+', '[', ']']) => {
            (base, Some(axis))
        }
        _ => (label, None),
    }
}

/// `label@axis`, or `label` for a one-axis run.
pub fn with_axis(label: &str, axis: Option<&str>) -> String {
    match axis {
        Some(a) => format!("{label}{AXIS_SEPARATOR}{a}"),
        None => label.to_string(),
    }
}

/// A signal's channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalInput {
    /// Topic.
    pub topic: String,
    /// Field path.
    pub field: String,
}

/// What one dataset's log held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetInput {
    /// Pulse equivalent used, arcsec (`None` for a gyro logged as a rate).
    pub pulse_equivalent_arcsec: Option<f64>,
    /// Reference rate used, deg/h.
    pub reference_rate_dph: f64,
    /// Signal (`gyro` included) → nominal sample interval, ns.
    #[serde(default)]
    pub sample_interval_ns: BTreeMap<String, i64>,
    /// Signal → the channel's `unit` metadata, where the log had it.
    #[serde(default)]
    pub channel_units: BTreeMap<String, String>,
}

/// One model row of a training set: read, its artifact is JSON not yet loaded (`A =
/// serde_json::Value`); written, a `driftfuse_models::Artifact`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Entry<A = serde_json::Value> {
    /// `baseline`, `submodel`, `fusion`.
    pub role: String,
    /// Feature names, in column order.
    pub features: Vec<String>,
    /// The artifact (`driftfuse_models::Artifact` JSON).
    pub artifact: A,
}

/// The file as written: `format`, `format_version`, then the body, in this field order.
#[derive(Debug, Clone, Serialize)]
pub struct RunModelsFile<A = Artifact> {
    format: &'static str,
    format_version: u32,
    /// Pipeline name.
    pub pipeline: String,
    /// Grids and gap policy.
    pub grid: GridInfo,
    /// `define`d names → expressions.
    pub define: BTreeMap<String, String>,
    /// Derivation settings.
    pub derive: DeriveInfo,
    /// Training-set label → model name → entry.
    pub training_sets: BTreeMap<String, BTreeMap<String, Entry<A>>>,
    /// What the models read from a log, for `driftfuse apply` to check a new log against.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Inputs>,
}

impl<A: Serialize> RunModelsFile<A> {
    /// A file of this format and version.
    pub fn new(
        pipeline: &str,
        grid: GridInfo,
        define: BTreeMap<String, String>,
        derive: DeriveInfo,
        training_sets: BTreeMap<String, BTreeMap<String, Entry<A>>>,
        inputs: Option<Inputs>,
    ) -> Self {
        Self {
            format: RUN_MODELS_FORMAT,
            format_version: RUN_MODELS_FORMAT_VERSION,
            pipeline: pipeline.to_string(),
            grid,
            define,
            derive,
            training_sets,
            inputs,
        }
    }
}

impl GridInfo {
    /// The grids of a run (`fill`: `hold` or `linear`).
    pub fn new(
        fit: TimeSpan,
        evaluation: TimeSpan,
        coverage_min_fraction: f64,
        max_gap: TimeSpan,
        fill: &str,
    ) -> Self {
        Self {
            fit,
            evaluation,
            coverage_min_fraction,
            max_gap,
            fill: fill.to_string(),
        }
    }
}

impl Default for DeriveInfo {
    fn default() -> Self {
        let d = driftfuse_features::DeriveOptions::default();
        Self {
            slope: d.slope,
            min_window_fraction: d.min_window_fraction,
        }
    }
}

/// A run's model file.
#[derive(Debug, Clone)]
pub struct RunModels {
    /// Where it was read from (for messages).
    pub path: PathBuf,
    /// Pipeline name.
    pub pipeline: String,
    /// Grids and gap policy.
    pub grid: GridInfo,
    /// `define`d names → expressions.
    pub define: BTreeMap<String, String>,
    /// Derivation settings.
    pub derive: DeriveInfo,
    /// Training-set label → model name → entry.
    pub training_sets: BTreeMap<String, BTreeMap<String, Entry>>,
    /// What the models read from a log (`None` in files from before `driftfuse apply`).
    pub inputs: Option<Inputs>,
}

#[derive(Deserialize)]
struct Body {
    pipeline: String,
    grid: GridInfo,
    #[serde(default)]
    define: BTreeMap<String, String>,
    derive: DeriveInfo,
    training_sets: BTreeMap<String, BTreeMap<String, Entry>>,
    #[serde(default)]
    inputs: Option<Inputs>,
}

/// One model picked from a run file, loaded.
#[derive(Debug, Clone)]
pub struct Selected {
    /// Training set label.
    pub training_set: String,
    /// Row (model) name.
    pub row: String,
    /// Its role in the run.
    pub role: String,
    /// The fitted model.
    pub model: FittedModel,
    /// `crate_version` recorded in the artifact (the driftfuse-models that wrote it).
    pub artifact_crate_version: String,
    /// Artifact format version.
    pub artifact_format_version: u32,
    /// SHA-256 (hex) of the artifact's compact JSON (serde_json, struct field order).
    pub sha256: String,
}

/// The error of a model file that cannot be read, with what to pass instead.
fn cannot_read(path: &Path, source: std::io::Error) -> RunFileError {
    RunFileError::Io {
        what: "cannot read",
        path: path.to_path_buf(),
        hint: "; pass the model.json of a run directory (`driftfuse run PIPELINE.toml` writes runs/NAME/model.json)",
        source,
    }
}

impl RunModels {
    /// Reads and parses `path`.
    ///
    /// # Errors
    /// [`RunFileError::Io`], or those of [`RunModels::from_json`].
    pub fn load(path: &Path) -> Result<Self, RunFileError> {
        let text = std::fs::read_to_string(path).map_err(|e| cannot_read(path, e))?;
        Self::from_json(&text, path)
    }

    /// The bytes of the model file at `path` (for a caller that hashes them before parsing
    /// them with [`RunModels::from_json`]).
    ///
    /// # Errors
    /// [`RunFileError::Io`], as [`RunModels::load`] gives it.
    pub fn read_bytes(path: &Path) -> Result<Vec<u8>, RunFileError> {
        std::fs::read(path).map_err(|e| cannot_read(path, e))
    }

    /// Parses a model file's text; `path` is only used in messages.
    ///
    /// # Errors
    /// [`RunFileError::NotRunModels`] when it is not JSON or not a run model file,
    /// [`RunFileError::FormatVersion`] for a file of another format version.
    pub fn from_json(text: &str, path: &Path) -> Result<Self, RunFileError> {
        let not = |reason: String| RunFileError::NotRunModels {
            path: path.to_path_buf(),
            reason,
        };
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| not(format!("invalid JSON: {e}")))?;
        match v.get("format").and_then(|f| f.as_str()) {
            Some(RUN_MODELS_FORMAT) => {}
            Some(other) => {
                let hint = if other == driftfuse_models::ARTIFACT_FORMAT {
                    " (this is a single model artifact)"
                } else {
                    ""
                };
                return Err(not(format!(
                    "format is `{other}`{hint}, expected `{RUN_MODELS_FORMAT}`"
                )));
            }
            None => return Err(not("no `format` key".into())),
        }
        let version = v
            .get("format_version")
            .and_then(|f| f.as_u64())
            .ok_or_else(|| not("no integer `format_version`".into()))?;
        if version != u64::from(RUN_MODELS_FORMAT_VERSION) {
            return Err(RunFileError::FormatVersion {
                path: path.to_path_buf(),
                found: version,
                supported: RUN_MODELS_FORMAT_VERSION,
            });
        }
        let body: Body = serde_json::from_value(v).map_err(|e| not(e.to_string()))?;
        Ok(Self {
            path: path.to_path_buf(),
            pipeline: body.pipeline,
            grid: body.grid,
            define: body.define,
            derive: body.derive,
            training_sets: body.training_sets,
            inputs: body.inputs,
        })
    }

    /// Picks a model: `training_set` defaults to the only one, `row` to the only fusion.
    ///
    /// # Errors
    /// [`RunFileError::TrainingSet`] / [`RunFileError::Row`] listing the choices,
    /// [`RunFileError::ArtifactVersion`] for an artifact of another format version,
    /// [`RunFileError::Artifact`] for one that does not load, [`RunFileError::FeatureList`] when
    /// the entry's feature list disagrees with the artifact.
    pub fn select(
        &self,
        training_set: Option<&str>,
        row: Option<&str>,
    ) -> Result<Selected, RunFileError> {
        let (ts, rows) = self.pick_training_set(training_set)?;
        let (name, entry) = self.pick_row(ts, rows, row)?;
        self.load_entry(ts, name, entry)
    }

    /// The training set named, or the only one.
    fn pick_training_set(
        &self,
        training_set: Option<&str>,
    ) -> Result<(&String, &BTreeMap<String, Entry>), RunFileError> {
        let ts_err = |problem: String| RunFileError::TrainingSet {
            path: self.path.clone(),
            problem,
            available: self.training_sets.keys().cloned().collect(),
        };
        match training_set {
            Some(name) => self
                .training_sets
                .get_key_value(name)
                .ok_or_else(|| ts_err(format!("it has no training set `{name}`"))),
            None => {
                let mut sets = self.training_sets.iter();
                match (sets.next(), sets.next()) {
                    (Some(only), None) => Ok(only),
                    (None, _) => Err(ts_err("it holds no training set".into())),
                    (Some(_), Some(_)) => Err(ts_err(format!(
                        "it holds {} training sets",
                        self.training_sets.len()
                    ))),
                }
            }
        }
    }

    /// The model row named, or the training set's only fusion.
    fn pick_row<'r>(
        &self,
        ts: &str,
        rows: &'r BTreeMap<String, Entry>,
        row: Option<&str>,
    ) -> Result<(&'r String, &'r Entry), RunFileError> {
        let kind = |e: &Entry| {
            e.artifact
                .get("model")
                .and_then(|m| m.get("kind"))
                .and_then(|k| k.as_str())
                .unwrap_or("?")
                .to_string()
        };
        let row_err = |problem: String| RunFileError::Row {
            path: self.path.clone(),
            problem,
            available: rows
                .iter()
                .map(|(n, e)| format!("{n} ({})", kind(e)))
                .collect(),
        };
        match row {
            Some(r) => rows
                .get_key_value(r)
                .ok_or_else(|| row_err(format!("training set `{ts}` has no model `{r}`"))),
            None => {
                let fusions: Vec<(&String, &Entry)> =
                    rows.iter().filter(|(_, e)| kind(e) == "fusion").collect();
                match fusions.as_slice() {
                    [one] => Ok(*one),
                    [] => Err(row_err(format!(
                        "training set `{ts}` has no fusion to default to"
                    ))),
                    many => Err(row_err(format!(
                        "training set `{ts}` has {} fusions",
                        many.len()
                    ))),
                }
            }
        }
    }

    /// The entry's artifact loaded and checked: its format version, its feature list, its
    /// sha256 (of the compact JSON).
    fn load_entry(&self, ts: &str, name: &str, entry: &Entry) -> Result<Selected, RunFileError> {
        let found = entry
            .artifact
            .get("format_version")
            .and_then(|v| v.as_u64());
        if let Some(found) = found {
            if found != u64::from(ARTIFACT_FORMAT_VERSION) {
                return Err(RunFileError::ArtifactVersion {
                    path: self.path.clone(),
                    training_set: ts.to_string(),
                    row: name.to_string(),
                    found,
                    supported: ARTIFACT_FORMAT_VERSION,
                });
            }
        }
        let art_err = |source| RunFileError::Artifact {
            path: self.path.clone(),
            training_set: ts.to_string(),
            row: name.to_string(),
            source: Box::new(source),
        };
        let text = entry.artifact.to_string();
        let model = FittedModel::from_json(&text).map_err(art_err)?;
        let artifact: Artifact = serde_json::from_str(&text)
            .map_err(|e| art_err(driftfuse_models::ModelError::Artifact(e.to_string())))?;
        let compact = serde_json::to_vec(&artifact)
            .map_err(|e| art_err(driftfuse_models::ModelError::Artifact(e.to_string())))?;
        let sha256 = sha2::Sha256::digest(&compact)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        if entry.features != model.feature_names() {
            return Err(RunFileError::FeatureList {
                path: self.path.clone(),
                row: name.to_string(),
                listed: entry.features.join(", "),
                artifact: model.feature_names().join(", "),
            });
        }
        Ok(Selected {
            training_set: ts.to_string(),
            row: name.to_string(),
            role: entry.role.clone(),
            model,
            artifact_crate_version: artifact.crate_version,
            artifact_format_version: artifact.format_version,
            sha256,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_labels_round_trip_and_choose_the_axis_field() {
        assert_eq!(split_axis("rov[0.6..]@x"), ("rov[0.6..]", Some("x")));
        assert_eq!(split_axis("a@y+b@y"), ("a@y+b", Some("y")));
        assert_eq!(split_axis("rov[..0.6]"), ("rov[..0.6]", None));
        assert_eq!(split_axis("rov@"), ("rov@", None));
        assert_eq!(with_axis("rov", Some("z")), "rov@z");
        assert_eq!(with_axis("rov", None), "rov");
        let g = GyroInput {
            topic: "/imu".into(),
            field: "angular_velocity.{axis}".into(),
            unit: None,
            axes: [("x", "angular_velocity.x"), ("y", "angular_velocity.y")]
                .into_iter()
                .map(|(a, f)| (a.to_string(), f.to_string()))
                .collect(),
        };
        assert_eq!(g.field_for("rov@y"), Some("angular_velocity.y"));
        assert_eq!(g.field_for("rov@q"), None);
        assert_eq!(g.field_for("rov"), Some("angular_velocity.{axis}"));
    }
}
