//! The pipeline file: types, parsing with positioned errors, and validation.
//!
//! A pipeline file is TOML. Every table rejects unknown keys (with a did-you-mean); every key
//! that may be left out has a documented default. Errors name the file, line, column and dotted
//! key, and say what to do.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use driftfuse_features::{DeriveOptions, FeatureExpr, GapFill, SlopeWindow, TimeSpan};
use driftfuse_models::{gate::GateSetting, CvSpec, ModelSpec, WeightRuleSpec};
use serde::{Deserialize, Serialize};

use crate::error::{did_you_mean, Location, PipelineError};

/// The whole pipeline file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PipelineSpec {
    /// Pipeline name (names the run directory).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Datasets by name.
    pub datasets: BTreeMap<String, DatasetSource>,
    /// The gyro channel and its scale.
    pub gyro: GyroSignal,
    /// The true drift, where the log has it (simulated files do): enables the oracle row and
    /// RMSE.
    #[serde(default)]
    pub truth: Option<SignalRef>,
    /// Other signals by name (thermometers, photodiode, dither frequency).
    pub signals: BTreeMap<String, SignalRef>,
    /// Grids and gap policy.
    #[serde(default)]
    pub grid: GridSpec,
    /// Named expressions usable in features (`T = "mean(T_a, T_b)"`).
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, String>")]
    pub define: BTreeMap<String, FeatureExpr>,
    /// Derivation settings.
    #[serde(default)]
    pub derive: DeriveSettings,
    /// Models by name. Kept as TOML here; [`Pipeline::models`] holds them parsed.
    #[schemars(with = "BTreeMap<String, ModelTableDoc>")]
    pub models: BTreeMap<String, toml::Table>,
    /// Protocols and readings.
    pub evaluation: EvaluationSpec,
}

/// Where a dataset comes from: exactly one of `sim` or `path`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DatasetSource {
    /// A dataset spec for the simulator (relative to the pipeline file), simulated once into the
    /// cache.
    #[serde(default)]
    pub sim: Option<String>,
    /// An MCAP file, a ROS 2 SQLite3 bag (its directory, a `.db3` file or its
    /// `metadata.yaml`), or a table (`.csv`, `.tsv`, `.txt`, read as `table` says), relative
    /// to the pipeline file.
    #[serde(default)]
    pub path: Option<String>,
    /// For a ROS 2 bag `path`: directories holding `PKG/msg/TYPE.msg` definitions of the
    /// bag's custom message types (relative to the pipeline file), searched before the
    /// built-in std_msgs, geometry_msgs, sensor_msgs, nav_msgs and builtin_interfaces ones.
    /// Humble's bags carry no definitions; a newer rosbag2's bag brings its own, used first.
    #[serde(default)]
    pub msg_paths: Vec<String>,
    /// How to read a table `path`: its time column; its other columns are the fields of
    /// `table.topic` (default `/table`), so `[gyro]` and `[signals]` name them as `topic` +
    /// `field` exactly as in the MCAP `driftfuse import` writes from the same table.
    #[serde(default)]
    pub table: Option<TableSettings>,
    /// What a damaged file (a recorder killed mid-run: truncated, a corrupt chunk) does:
    /// `"refuse"` (default: an error saying what is damaged) or `"use_readable"` (the readable
    /// part is used, and every evaluation that uses the dataset says what was lost).
    #[serde(default)]
    pub damaged: DamagedPolicy,
    /// Noise seed for `sim` (default: the spec's own `seed`).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Duration override for `sim` (`"6h"`).
    #[serde(default)]
    #[schemars(with = "Option<String>")]
    pub duration: Option<TimeSpan>,
    /// Message encoding for `sim`: `"json"` (default) or `"cdr"` (ROS 2).
    #[serde(default)]
    pub encoding: Option<SimEncoding>,
    /// How `sim` writes the gyro: `"pulses"` (default, `/rlg/gyro` `pulses`) or `"imu"`
    /// (`sensor_msgs/msg/Imu` on `/rlg/imu`, `angular_velocity.z` in rad/s; then `[gyro]` needs
    /// `unit = "rad/s"`).
    #[serde(default)]
    pub gyro: Option<SimGyro>,
}

/// What a damaged dataset file does.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum DamagedPolicy {
    /// An error naming the damage and this option.
    #[default]
    Refuse,
    /// Use what can be read; the report names what was lost beside every row that used it.
    UseReadable,
}

/// How a table dataset is read (`[datasets.NAME.table]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TableSettings {
    /// The time column's header.
    pub time: String,
    /// How it is written: `"seconds"` (default), `"milliseconds"`, `"microseconds"`,
    /// `"nanoseconds"` or `"iso8601"`.
    #[serde(default)]
    #[schemars(with = "Option<String>")]
    pub time_format: driftfuse_table::TimeFormat,
    /// Zone of ISO-8601 times written without an offset: `"UTC"` or `"+02:00"`.
    #[serde(default)]
    pub zone: Option<String>,
    /// Cell delimiter, one character (default: sniffed from the header; tab for `.tsv`).
    #[serde(default)]
    pub delimiter: Option<char>,
    /// Decimal separator, `"."` or `","` (default: sniffed).
    #[serde(default)]
    pub decimal: Option<char>,
    /// The topic the columns are read as (default `/table`, what `driftfuse import` writes).
    #[serde(default = "default_table_topic")]
    pub topic: String,
    /// Rows whose time goes backwards: `"error"` (default) or `"drop"`.
    #[serde(default)]
    #[schemars(with = "Option<String>")]
    pub backwards: driftfuse_table::Backwards,
}

fn default_table_topic() -> String {
    driftfuse_table::DEFAULT_TOPIC.to_string()
}

impl TableSettings {
    /// The reader's options.
    pub fn options(&self) -> driftfuse_table::TableOptions {
        let mut o = driftfuse_table::TableOptions::new(&self.time, self.time_format);
        o.zone = self.zone.clone();
        o.delimiter = self.delimiter.and_then(|c| u8::try_from(c).ok());
        o.decimal = self.decimal.and_then(|c| u8::try_from(c).ok());
        o.backwards = self.backwards;
        o
    }
}

/// Message encoding of a simulated dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum SimEncoding {
    /// JSON with jsonschema.
    Json,
    /// ROS 2 CDR with ros2msg.
    Cdr,
}

/// Gyro format of a simulated dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum SimGyro {
    /// Integer pulse counts.
    Pulses,
    /// `sensor_msgs/msg/Imu` in rad/s.
    Imu,
}

/// The gyro: integer pulse counts per sample interval, or a rate (`unit`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GyroSignal {
    /// Topic.
    pub topic: String,
    /// Field holding the pulse count (or the rate, with `unit`). With `axes`, a pattern
    /// holding `{axis}` (`angular_velocity.{axis}`, `gyro_{axis}_mrad_s`).
    pub field: String,
    /// The axes of a multi-axis gyro (a MEMS IMU's or an INS triad's `["x", "y", "z"]`): each
    /// axis is the gyro of its own run through the same datasets, protocols and models, with
    /// its own fitted models; its segments, training sets and rows are labelled `LABEL@AXIS`
    /// (`rov[0.6..]@x`), and one model.json serves every axis (`apply --training-set
    /// rov@y`). Left out: one axis, `field` as written.
    #[serde(default)]
    pub axes: Vec<String>,
    /// The gyro is logged as a rate in this unit (`"rad/s"`, `"deg/s"`, `"deg/h"`), e.g.
    /// `sensor_msgs/msg/Imu` `angular_velocity.z` in rad/s; left out: pulse counts.
    #[serde(default)]
    #[schemars(with = "Option<String>")]
    pub unit: Option<driftfuse_features::RateUnit>,
    /// Angle per pulse, arcsec. For `sim` datasets taken from the dataset spec when left out
    /// (and checked against it when given).
    #[serde(default)]
    pub pulse_equivalent_arcsec: Option<f64>,
    /// Declared reference rate, deg/h. Left out: computed from the `sim` dataset spec's site
    /// (latitude, axis direction), or from `latitude_deg` with a vertical axis.
    #[serde(default)]
    pub reference_rate_dph: Option<f64>,
    /// Site latitude, deg (for the Earth-rate reference of a vertical axis).
    #[serde(default)]
    pub latitude_deg: Option<f64>,
}

/// What `[gyro] field` holds where each axis label goes.
pub const AXIS_PLACEHOLDER: &str = "{axis}";

impl GyroSignal {
    /// The gyro's axes with their fields: `[(None, field)]` for one axis, else one
    /// `(Some(label), field with the label in place of {axis})` per axis.
    pub fn axis_fields(&self) -> Vec<(Option<String>, String)> {
        if self.axes.is_empty() {
            return vec![(None, self.field.clone())];
        }
        self.axes
            .iter()
            .map(|a| (Some(a.clone()), self.field.replace(AXIS_PLACEHOLDER, a)))
            .collect()
    }
}

/// A numeric field of a topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SignalRef {
    /// Topic.
    pub topic: String,
    /// Field path (`temperature`, `data`, `angular_velocity.z`).
    pub field: String,
}

/// The fit and evaluation grids and the gap policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GridSpec {
    /// Fit grid period (training rows), default `"30s"`.
    #[schemars(with = "String")]
    pub fit: TimeSpan,
    /// Evaluation grid period (compensated rate, Allan), default `"1s"`.
    #[schemars(with = "String")]
    pub evaluation: TimeSpan,
    /// Smallest covered fraction of a bin, default 0.5.
    pub coverage_min_fraction: f64,
    /// Longest gap filled in slow signals, default `"30s"`.
    #[schemars(with = "String")]
    pub max_gap: TimeSpan,
    /// `"hold"` (causal, default) or `"linear"`.
    pub fill: GapFill,
}

impl Default for GridSpec {
    fn default() -> Self {
        Self {
            fit: TimeSpan::from_secs(30),
            evaluation: TimeSpan::from_secs(1),
            coverage_min_fraction: 0.5,
            max_gap: TimeSpan::from_secs(30),
            fill: GapFill::Hold,
        }
    }
}

/// Derivation settings (see `driftfuse_features::DeriveOptions`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DeriveSettings {
    /// `"causal"` (default) or `"centred"` slope windows.
    pub slope: SlopeWindow,
    /// Smallest present fraction of a window, default 0.75.
    pub min_window_fraction: f64,
}

impl Default for DeriveSettings {
    fn default() -> Self {
        let d = DeriveOptions::default();
        Self {
            slope: d.slope,
            min_window_fraction: d.min_window_fraction,
        }
    }
}

/// The key path `models.NAME.KEY`.
fn model_key(name: &str, key: &str) -> Vec<Seg> {
    vec![
        Seg::Key("models".into()),
        Seg::Key(name.to_string()),
        Seg::Key(key.to_string()),
    ]
}

/// A key path of plain keys (`["models", "fused", "rule"]`).
fn key(v: &[&str]) -> Vec<Seg> {
    v.iter().map(|x| Seg::Key(x.to_string())).collect()
}

/// Schema of a `[models.NAME]` table, assembled from the types [`Pipeline::load`] reads it
/// into: `role` and `features` beside the models crate's own parameter types for `poly_ls` and
/// `svr`, and [`RawFusion`] for `fusion`. The `kind` arms are `ModelSpec`'s (a test checks that
/// every kind the schema lists is one `ModelSpec` reads, and that each of `ModelSpec::KINDS`
/// is listed).
#[derive(schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[allow(dead_code)]
enum ModelTableDoc {
    /// Least squares over named terms.
    PolyLs(SingleTableDoc<driftfuse_models::PolyLsParams>),
    /// Epsilon-SVR, Gaussian kernel: fixed `c`, `gamma`, `epsilon`, or a `search`.
    Svr(SingleTableDoc<driftfuse_models::SvrSpec>),
    /// A weighted fusion of other models.
    Fusion(FusionTableDoc),
}

/// A model over feature expressions: its role and features, then its kind's parameters.
#[derive(schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct SingleTableDoc<T> {
    /// `baseline` or `submodel`.
    role: Role,
    /// Feature expressions (matrix columns).
    features: Vec<String>,
    #[serde(flatten)]
    params: T,
}

/// A fusion: `role = "fusion"`, then what [`RawFusion`] reads.
#[derive(schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct FusionTableDoc {
    /// `fusion`.
    role: Role,
    #[serde(flatten)]
    fusion: RawFusion,
}

/// A `[models.NAME]` table of `kind = "fusion"` without `role` and `kind`, as parsed.
#[derive(Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct RawFusion {
    /// Member model names.
    members: Vec<String>,
    /// The weight rule.
    rule: WeightRuleSpec,
    /// With `rule = "stacking"`: the model over the members' outputs, a table with its own
    /// `kind` (e.g. `{ kind = "poly_ls", terms = ["1", "svr_a", "svr_b"] }`).
    #[serde(default)]
    #[schemars(with = "Option<BTreeMap<String, serde_json::Value>>")]
    stacker: Option<ModelSpec>,
    /// Out-of-fold folds: `{ folds = 5, guard = "30min" }`.
    #[serde(default)]
    cv: Option<FusionCv>,
    /// The extrapolation gate (weight rules, not `stacking`).
    #[serde(default)]
    gate: GateSetting,
}

/// The JSON Schema of the pipeline file (for editors: `#:schema` in the TOML).
pub fn pipeline_schema() -> String {
    let schema = schemars::schema_for!(PipelineSpec);
    let mut s = serde_json::to_string_pretty(&schema).unwrap_or_default();
    s.push('\n');
    s
}

/// What a model row is in the report.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// A least-squares baseline (the paper's Eq. 1–3).
    Baseline,
    /// A sub-module (the paper's SVRs).
    Submodel,
    /// A fusion of other models.
    Fusion,
}

impl Role {
    /// As written in TOML and the report.
    pub fn name(self) -> &'static str {
        match self {
            Role::Baseline => "baseline",
            Role::Submodel => "submodel",
            Role::Fusion => "fusion",
        }
    }
}

/// A model entry, parsed.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelEntry {
    /// A model fitted on its own features.
    Single {
        /// Role.
        role: Role,
        /// Feature expressions (matrix columns).
        features: Vec<FeatureExpr>,
        /// The model spec.
        spec: ModelSpec,
    },
    /// A fusion of other named models.
    Fusion {
        /// Role (always fusion).
        role: Role,
        /// Member model names.
        members: Vec<String>,
        /// Weight rule.
        rule: WeightRuleSpec,
        /// Stacker for `rule = "stacking"`.
        stacker: Option<ModelSpec>,
        /// Out-of-fold folds.
        cv: CvSpec,
        /// The extrapolation gate on the weights (`"off"`, `"auto"` or a scale).
        gate: GateSetting,
    },
}

impl ModelEntry {
    /// The entry's role.
    pub fn role(&self) -> Role {
        match self {
            ModelEntry::Single { role, .. } | ModelEntry::Fusion { role, .. } => *role,
        }
    }
}

/// Protocols and readings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EvaluationSpec {
    /// The protocols to run, in order.
    pub protocols: Vec<ProtocolSpec>,
    /// The metric rows are ranked by: `"b"` (slope-line B), `"rmse"`, `"rmse_centred"`
    /// (against the true drift), `"residual"`, `"residual_centred"` (against the measured
    /// bias, on the fit grid). Left out: `"b"` where the pipeline has a `[truth]` signal (the
    /// paper's verdict), `"residual_centred"` where it has none (B at the flat bottom cannot
    /// see a thermal compensation whose drift lives at τ beyond T/10; the residual does).
    #[serde(default)]
    pub rank_by: Option<RankBy>,
    /// Allan settings.
    #[serde(default)]
    pub allan: AllanSettings,
    /// Block bootstrap of RMSE intervals.
    #[serde(default)]
    pub bootstrap: BootstrapSpec,
    /// Share of held-out rows outside a feature's training range above which a row is flagged
    /// as extrapolating (default 0.05).
    #[serde(default = "default_extrapolation")]
    pub extrapolation_flag_fraction: f64,
}

fn default_extrapolation() -> f64 {
    0.05
}

/// What ranks the rows.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum RankBy {
    /// The slope-line (flat-bottom) bias instability.
    #[default]
    B,
    /// RMSE against the true drift.
    Rmse,
    /// RMSE against the true drift with the mean removed.
    RmseCentred,
    /// RMSE of the residual: the measured bias minus the prediction, on the fit grid (raw:
    /// the bias itself). Needs no truth.
    Residual,
    /// [`RankBy::Residual`] with its mean removed (a new run's turn-on offset).
    ResidualCentred,
}

impl RankBy {
    /// The name report.json carries (`b`, `rmse`, `rmse_centred`, `residual`,
    /// `residual_centred`).
    pub fn name(self) -> &'static str {
        match self {
            RankBy::B => "b",
            RankBy::Rmse => "rmse",
            RankBy::RmseCentred => "rmse_centred",
            RankBy::Residual => "residual",
            RankBy::ResidualCentred => "residual_centred",
        }
    }
}

impl EvaluationSpec {
    /// The metric that ranks: the one given, else `b` with truth and `residual_centred`
    /// without (see [`EvaluationSpec::rank_by`]).
    pub fn effective_rank_by(&self, has_truth: bool) -> RankBy {
        self.rank_by.unwrap_or(if has_truth {
            RankBy::B
        } else {
            RankBy::ResidualCentred
        })
    }
}

/// Allan settings of the evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AllanSettings {
    /// Longest τ read, as a fraction of the record (default 0.1, the IEEE window).
    pub max_tau_fraction: f64,
    /// Confidence level of the intervals (default 0.683).
    pub confidence: f64,
    /// τ at which every row also reports its Allan deviation (`adev_at_dph`), e.g. `["1h"]`:
    /// the stability a user's navigation needs at their own horizon. Read log-log between
    /// the curve's neighbouring points; absent where the curve does not reach.
    #[schemars(with = "Vec<String>")]
    pub adev_at: Vec<TimeSpan>,
    /// Smallest τ the IEEE fit and the flat-bottom B read (default: the curve's first), e.g.
    /// `"5s"` past a low-pass filter that distorts the short τ.
    #[schemars(with = "Option<String>")]
    pub fit_tau_min: Option<TimeSpan>,
    /// Largest τ they read; given, it is used as given, even past `max_tau_fraction` · T
    /// (the few-cluster points there are the user's call).
    #[schemars(with = "Option<String>")]
    pub fit_tau_max: Option<TimeSpan>,
    /// Two-sided confidence level of every row's navigation-filter parameters (`filter` in
    /// report.json: noise density, bias random walk, Gauss-Markov sigma and tau_c; default
    /// 0.95). Their conservative value is the upper end times `filter_inflation`.
    pub filter_confidence: f64,
    /// Factor (>= 1) the filter parameters' upper bounds are multiplied by for their
    /// conservative values (default 1: none; Kalibr users commonly inflate by about 10).
    pub filter_inflation: f64,
}

impl Default for AllanSettings {
    fn default() -> Self {
        Self {
            max_tau_fraction: 0.1,
            confidence: 0.683,
            adev_at: Vec::new(),
            fit_tau_min: None,
            fit_tau_max: None,
            filter_confidence: 0.95,
            filter_inflation: 1.0,
        }
    }
}

impl AllanSettings {
    /// The window and options both Allan readings of a row use.
    pub fn fit_options(&self) -> driftfuse_allan::FitOptions {
        driftfuse_allan::FitOptions {
            max_tau_fraction: self.max_tau_fraction,
            tau_min_s: self.fit_tau_min.map_or(0.0, |t| t.as_secs_f64()),
            tau_max_s: self.fit_tau_max.map(|t| t.as_secs_f64()),
            ..Default::default()
        }
    }

    /// The options of every row's navigation-filter parameters.
    pub fn filter_options(&self) -> driftfuse_allan::FilterOptions {
        driftfuse_allan::FilterOptions {
            confidence: self.filter_confidence,
            inflation: self.filter_inflation,
            ..Default::default()
        }
    }
}

/// Moving-block bootstrap of the RMSE intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BootstrapSpec {
    /// Replicates (default 200; 0 turns the intervals off).
    pub replicates: usize,
    /// Block length (default `"30min"`): longer than the errors' correlation time.
    #[schemars(with = "String")]
    pub block: TimeSpan,
    /// Seed (default 1).
    pub seed: u64,
}

impl Default for BootstrapSpec {
    fn default() -> Self {
        Self {
            replicates: 200,
            block: TimeSpan::from_secs(1800),
            seed: 1,
        }
    }
}

/// One evaluation protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[non_exhaustive]
pub enum ProtocolSpec {
    /// Train and evaluate on the same rows (as the paper appears to do).
    InSample {
        /// Datasets, each evaluated on itself.
        datasets: Vec<String>,
    },
    /// Train on the first part of a run, test on the rest; windows never read across.
    Chronological {
        /// The dataset.
        dataset: String,
        /// Fraction of the run's time span used for training, in (0, 1).
        train_fraction: f64,
    },
    /// Train on some datasets, test on others.
    CrossDataset {
        /// Training datasets (rows stacked).
        train: Vec<String>,
        /// Test datasets, each evaluated on its own.
        test: Vec<String>,
    },
    /// For each dataset: train on the others, test on it.
    LeaveOneDatasetOut {
        /// Datasets (at least 2).
        datasets: Vec<String>,
    },
}

impl ProtocolSpec {
    /// Name as written in TOML and the report.
    pub fn name(&self) -> &'static str {
        match self {
            ProtocolSpec::InSample { .. } => "in_sample",
            ProtocolSpec::Chronological { .. } => "chronological",
            ProtocolSpec::CrossDataset { .. } => "cross_dataset",
            ProtocolSpec::LeaveOneDatasetOut { .. } => "leave_one_dataset_out",
        }
    }
}

/// A parsed and validated pipeline.
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// The file it came from.
    pub file: PathBuf,
    /// Its text (hashed into the manifest).
    pub text: String,
    /// The spec.
    pub spec: PipelineSpec,
    /// Models by name, parsed.
    pub models: BTreeMap<String, ModelEntry>,
}

/// One step of a key path.
#[derive(Debug, Clone)]
enum Seg {
    Key(String),
    Index(usize),
}

fn path_string(path: &[Seg]) -> String {
    let mut s = String::new();
    for p in path {
        match p {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.bytes().filter(|&b| b == b'\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
    (line, col)
}

/// Byte span of the key (or array element) at `path` in `text`.
fn locate(text: &str, path: &[Seg]) -> Option<usize> {
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut span = None;
    for seg in path {
        match seg {
            Seg::Key(k) => {
                let t = item.as_table_like()?;
                let (key, it) = t.get_key_value(k)?;
                span = key.span().map(|r| r.start).or(span);
                item = it;
            }
            Seg::Index(i) => {
                if let Some(arr) = item.as_array() {
                    let v = arr.get(*i)?;
                    span = v.span().map(|r| r.start).or(span);
                    // Descend into an inline table element.
                    return match v.as_inline_table() {
                        Some(_) => span,
                        None => span,
                    };
                } else if let Some(aot) = item.as_array_of_tables() {
                    let t = aot.get(*i)?;
                    span = t.span().map(|r| r.start).or(span);
                    return span;
                } else {
                    return span;
                }
            }
        }
    }
    span
}

impl Pipeline {
    /// A models-crate spec error at `prefix` + its own path (the pipeline only maps the path
    /// to the file's span).
    fn spec_err(&self, prefix: &[&str], e: driftfuse_models::SpecError) -> PipelineError {
        let mut path = key(prefix);
        for k in &e.path {
            path.push(match k {
                driftfuse_models::SpecKey::Key(s) => Seg::Key((*s).to_string()),
                driftfuse_models::SpecKey::Index(n) => Seg::Index(*n),
            });
        }
        self.err(&path, e.message, e.hint)
    }

    fn err(&self, path: &[Seg], message: impl Into<String>, hint: Option<String>) -> PipelineError {
        spec_error(&self.file, &self.text, path, message, hint)
    }

    /// Reads and validates a pipeline file (everything checkable without reading datasets).
    pub fn load(file: &Path) -> Result<Pipeline, PipelineError> {
        let text = std::fs::read_to_string(file).map_err(|source| PipelineError::Io {
            what: "reading pipeline",
            path: file.to_path_buf(),
            source,
        })?;
        Self::parse(file, text)
    }

    /// Parses and validates pipeline text; `file` names it in errors and anchors relative paths.
    pub fn parse(file: &Path, text: String) -> Result<Pipeline, PipelineError> {
        let spec: PipelineSpec = toml::from_str(&text).map_err(|e| toml_error(file, &text, &e))?;
        let mut p = Pipeline {
            file: file.to_path_buf(),
            text,
            spec,
            models: BTreeMap::new(),
        };
        p.models = p.parse_models()?;
        p.validate()?;
        Ok(p)
    }

    /// A relative path in the pipeline resolved against the pipeline file's folder.
    pub fn resolve(&self, rel: &str) -> PathBuf {
        let p = Path::new(rel);
        if p.is_absolute() {
            return p.to_path_buf();
        }
        self.file
            .parent()
            .map(|d| d.join(p))
            .unwrap_or_else(|| p.to_path_buf())
    }

    fn parse_models(&self) -> Result<BTreeMap<String, ModelEntry>, PipelineError> {
        let mut out = BTreeMap::new();
        for (name, table) in &self.spec.models {
            out.insert(name.clone(), self.parse_model(name, table)?);
        }
        Ok(out)
    }

    /// `[models.NAME]`: its `role` and `kind`, then the kind's own table.
    fn parse_model(&self, name: &str, table: &toml::Table) -> Result<ModelEntry, PipelineError> {
        let here = || vec![Seg::Key("models".into()), Seg::Key(name.to_string())];
        let mut t = table.clone();
        let role_v = t.remove("role").ok_or_else(|| {
            self.err(
                &here(),
                "missing key `role`",
                Some("add role = \"baseline\" | \"submodel\" | \"fusion\"".into()),
            )
        })?;
        let role: Role = role_v.try_into().map_err(|e: toml::de::Error| {
            self.err(
                &model_key(name, "role"),
                format!("bad role: {}", e.message()),
                did_you_mean_hint(e.message()),
            )
        })?;
        let kind = t
            .get("kind")
            .and_then(|v| v.as_str())
            .map(str::to_string)
            .ok_or_else(|| {
                self.err(
                    &here(),
                    "missing string key `kind`",
                    Some(format!(
                        "add kind = {}",
                        ModelSpec::KINDS.map(|k| format!("\"{k}\"")).join(" | ")
                    )),
                )
            })?;
        if kind == "fusion" {
            if role != Role::Fusion {
                return Err(self.err(
                    &model_key(name, "role"),
                    format!("a fusion has role = \"fusion\", not \"{}\"", role.name()),
                    None,
                ));
            }
            t.remove("kind");
            return self.parse_fusion(name, table, t, role);
        }
        if role == Role::Fusion {
            return Err(self.err(
                &model_key(name, "kind"),
                format!("role = \"fusion\" needs kind = \"fusion\", not \"{kind}\""),
                None,
            ));
        }
        self.parse_single(name, table, t, role)
    }

    /// A fusion's table `t` (without `role` and `kind`; `table` as written, for positions).
    fn parse_fusion(
        &self,
        name: &str,
        table: &toml::Table,
        t: toml::Table,
        role: Role,
    ) -> Result<ModelEntry, PipelineError> {
        let raw: RawFusion = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| {
                let path = match offending_key(table, e.message()) {
                    Some(k) => model_key(name, &k),
                    None => vec![Seg::Key("models".into()), Seg::Key(name.to_string())],
                };
                self.err(
                    &path,
                    e.message().to_string(),
                    did_you_mean_hint(e.message()),
                )
            })?;
        Ok(ModelEntry::Fusion {
            role,
            members: raw.members,
            rule: raw.rule,
            stacker: raw.stacker,
            cv: raw.cv.unwrap_or_default().into_cv(),
            gate: raw.gate,
        })
    }

    /// A model over features: table `t` without `role` (`table` as written, for positions).
    fn parse_single(
        &self,
        name: &str,
        table: &toml::Table,
        mut t: toml::Table,
        role: Role,
    ) -> Result<ModelEntry, PipelineError> {
        let features_v = t.remove("features").ok_or_else(|| {
            self.err(
                &[Seg::Key("models".into()), Seg::Key(name.to_string())],
                "missing key `features`",
                Some("list the feature expressions the model reads, e.g. features = [\"T\", \"d/dt(T)@10min\"]".into()),
            )
        })?;
        let features: Vec<FeatureExpr> = features_v.try_into().map_err(|e: toml::de::Error| {
            self.err(&model_key(name, "features"), e.message().to_string(), None)
        })?;
        if features.is_empty() {
            return Err(self.err(
                &model_key(name, "features"),
                "no features",
                Some("list at least one feature expression".into()),
            ));
        }
        let spec: ModelSpec = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| {
                let path = model_key(
                    name,
                    &offending_key(table, e.message()).unwrap_or("kind".into()),
                );
                self.err(
                    &path,
                    e.message().to_string(),
                    did_you_mean_hint(e.message()),
                )
            })?;
        Ok(ModelEntry::Single {
            role,
            features,
            spec,
        })
    }

    fn validate(&self) -> Result<(), PipelineError> {
        self.check_names()?;
        self.check_gyro()?;
        self.check_grid()?;
        self.check_signals()?;
        self.check_models()?;
        self.check_fusion_cycles()?;
        self.check_protocols()?;
        self.check_evaluation()
    }

    /// The pipeline's, datasets' and models' names, and each dataset's source.
    fn check_names(&self) -> Result<(), PipelineError> {
        let s = &self.spec;
        let k = key;
        if s.name.trim().is_empty() || s.name.contains(['/', '\\']) || s.name.starts_with('.') {
            return Err(self.err(
                &k(&["name"]),
                format!("name `{}` cannot name a run directory", s.name),
                Some("use letters, digits, `-` and `_`".into()),
            ));
        }
        if s.datasets.is_empty() {
            return Err(self.err(
                &k(&["datasets"]),
                "no datasets",
                Some("add [datasets.NAME] with sim = \"...\" or path = \"...\"".into()),
            ));
        }
        let plain = |n: &str| {
            !n.is_empty()
                && n.len() <= 64
                && n.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        for name in s.datasets.keys() {
            if !plain(name) {
                return Err(self.err(&k(&["datasets", name]), format!("dataset name `{name}` has characters other than letters, digits, `_` and `-`"), Some("rename it: dataset names become file and folder names".into())));
            }
        }
        for name in self.models.keys() {
            if !plain(name) {
                return Err(self.err(&k(&["models", name]), format!("model name `{name}` has characters other than letters, digits, `_` and `-`"), Some("rename it: model names become CSV columns and table rows".into())));
            }
            if ["raw", "oracle", "bias", "truth", "t_ns"].contains(&name.as_str()) {
                return Err(self.err(
                    &k(&["models", name]),
                    format!("model name `{name}` is reserved for a report row or column"),
                    Some("rename the model".into()),
                ));
            }
        }
        for (name, d) in &s.datasets {
            self.check_dataset_source(name, d)?;
        }
        Ok(())
    }

    /// `[datasets.NAME]`: either `sim` or `path`, and what goes with each.
    fn check_dataset_source(&self, name: &str, d: &DatasetSource) -> Result<(), PipelineError> {
        let k = key;
        let at = k(&["datasets", name]);
        match (&d.sim, &d.path) {
            (Some(_), Some(_)) => {
                return Err(self.err(
                    &at,
                    "both `sim` and `path` given",
                    Some("a dataset is either simulated (sim) or a file (path)".into()),
                ))
            }
            (None, None) => {
                return Err(self.err(
                    &at,
                    "neither `sim` nor `path` given",
                    Some("add sim = \"datasets/paper-default.toml\" or path = \"run.mcap\"".into()),
                ))
            }
            (None, Some(p)) => self.check_file_dataset(name, d, p)?,
            (Some(sim), None) => {
                if d.table.is_some() {
                    return Err(self.err(
                        &k(&["datasets", name, "table"]),
                        "`table` applies to a table `path`, not to a simulated dataset",
                        Some("remove [table]".into()),
                    ));
                }
                let path = self.resolve(sim);
                if !path.is_file() {
                    return Err(self.err(
                        &k(&["datasets", name, "sim"]),
                        format!("dataset spec {} not found", path.display()),
                        Some("paths are relative to the pipeline file".into()),
                    ));
                }
            }
        }
        Ok(())
    }

    /// A dataset read from the file `p`: a table says its time column, and the simulator's
    /// keys do not apply.
    fn check_file_dataset(
        &self,
        name: &str,
        d: &DatasetSource,
        p: &str,
    ) -> Result<(), PipelineError> {
        let k = key;
        let at = k(&["datasets", name]);
        let table = driftfuse_table::is_table_path(std::path::Path::new(p));
        self.check_msg_paths(name, p, &d.msg_paths)?;
        if table && d.table.is_none() {
            return Err(self.err(
                &k(&["datasets", name, "path"]),
                format!("{p} is a table: the pipeline must say which column is the time"),
                Some(format!("add [datasets.{name}.table] with time = \"COLUMN\" (and time_format = \"seconds\" | \"milliseconds\" | \"microseconds\" | \"nanoseconds\" | \"iso8601\"); the other columns are fields of topic \"/table\"")),
            ));
        }
        if let (false, Some(_)) = (table, &d.table) {
            return Err(self.err(
                &k(&["datasets", name, "table"]),
                format!("`table` applies to .csv, .tsv and .txt paths, not {p}"),
                Some("remove [table], or name the table file".into()),
            ));
        }
        if let Some(t) = &d.table {
            for (key, c) in [("delimiter", t.delimiter), ("decimal", t.decimal)] {
                if c.is_some_and(|c| !c.is_ascii() || c == '"') {
                    return Err(self.err(
                        &k(&["datasets", name, "table", key]),
                        format!("{key} must be one ASCII character other than a quote"),
                        Some("e.g. \";\" or \"\\t\"".into()),
                    ));
                }
            }
        }
        if d.seed.is_some() || d.duration.is_some() || d.encoding.is_some() || d.gyro.is_some() {
            return Err(self.err(
                &at,
                "`seed`, `duration`, `encoding` and `gyro` apply to simulated datasets only",
                Some(format!("remove them, or simulate instead of reading {p}")),
            ));
        }
        Ok(())
    }

    /// `[gyro]`: its unit or pulse equivalent, and what each dataset needs of it.
    /// `[gyro] axes` and the `{axis}` pattern of `field` go together; labels are short names.
    fn check_axes(&self) -> Result<(), PipelineError> {
        let g = &self.spec.gyro;
        let k = key;
        let pattern = g.field.contains(AXIS_PLACEHOLDER);
        if g.axes.is_empty() {
            if pattern {
                return Err(self.err(
                    &k(&["gyro", "field"]),
                    format!("`{}` holds {AXIS_PLACEHOLDER} but [gyro] names no axes", g.field),
                    Some("add axes = [\"x\", \"y\", \"z\"] (the labels that replace {axis}), or write the field out".into()),
                ));
            }
            return Ok(());
        }
        if !pattern {
            return Err(self.err(
                &k(&["gyro", "field"]),
                format!("[gyro] names axes but `{}` has no {AXIS_PLACEHOLDER} to put them in", g.field),
                Some("write the field as a pattern, e.g. \"angular_velocity.{axis}\" or \"gyro_{axis}_mrad_s\"".into()),
            ));
        }
        for (i, a) in g.axes.iter().enumerate() {
            let mut at = k(&["gyro", "axes"]);
            at.push(Seg::Index(i));
            let ok = !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !ok {
                return Err(self.err(
                    &at,
                    format!("axis label `{a}` must be letters, digits, `_` or `-`"),
                    Some("labels name training sets and files, e.g. \"x\"".into()),
                ));
            }
            if g.axes[..i].contains(a) {
                return Err(self.err(&at, format!("axis `{a}` is named twice"), None));
            }
        }
        Ok(())
    }

    /// `msg_paths` of a dataset read from `path`: only for a ROS 2 bag, each a directory.
    fn check_msg_paths(
        &self,
        name: &str,
        path: &str,
        dirs: &[String],
    ) -> Result<(), PipelineError> {
        if dirs.is_empty() {
            return Ok(());
        }
        let k = key;
        if !driftfuse_rosbag2::is_bag_path(&self.resolve(path)) {
            return Err(self.err(
                &k(&["datasets", name, "msg_paths"]),
                format!("`msg_paths` applies to a ROS 2 bag (a .db3 file or a bag directory), not {path}"),
                Some("remove msg_paths; an MCAP file carries its own schemas".into()),
            ));
        }
        for (i, d) in dirs.iter().enumerate() {
            let at = self.resolve(d);
            if !at.is_dir() {
                let mut seg = k(&["datasets", name, "msg_paths"]);
                seg.push(Seg::Index(i));
                return Err(self.err(
                    &seg,
                    format!("message path {} is not a directory", at.display()),
                    Some("give a directory holding PKG/msg/TYPE.msg files (relative to the pipeline file)".into()),
                ));
            }
        }
        Ok(())
    }

    fn check_gyro(&self) -> Result<(), PipelineError> {
        let s = &self.spec;
        let k = key;
        self.check_axes()?;
        if s.gyro.unit.is_some() && s.gyro.pulse_equivalent_arcsec.is_some() {
            return Err(self.err(
                &k(&["gyro", "unit"]),
                "both `unit` (a rate) and `pulse_equivalent_arcsec` (pulse counts) given",
                Some("a gyro is logged either as pulse counts or as a rate: keep one".into()),
            ));
        }
        for (name, d) in &s.datasets {
            let imu = d.gyro == Some(SimGyro::Imu);
            if imu && s.gyro.unit.is_none() {
                return Err(self.err(&k(&["datasets", name, "gyro"]), "this dataset writes the gyro as sensor_msgs/Imu in rad/s, but [gyro] reads pulse counts", Some("set [gyro] topic = \"/rlg/imu\", field = \"angular_velocity.z\", unit = \"rad/s\"".into())));
            }
            if !imu && d.sim.is_some() && s.gyro.unit.is_some() {
                return Err(self.err(
                    &k(&["gyro", "unit"]),
                    format!(
                        "[gyro] reads a rate, but simulated dataset `{name}` writes pulse counts"
                    ),
                    Some(format!(
                        "add gyro = \"imu\" to [datasets.{name}], or remove gyro.unit"
                    )),
                ));
            }
        }
        if let Some(p) = s.gyro.pulse_equivalent_arcsec {
            if !(p.is_finite() && p > 0.0) {
                return Err(self.err(
                    &k(&["gyro", "pulse_equivalent_arcsec"]),
                    format!("must be a positive angle per pulse in arcsec, got {p}"),
                    None,
                ));
            }
        }
        if let Some(r) = s.gyro.reference_rate_dph {
            if !r.is_finite() {
                return Err(self.err(&k(&["gyro", "reference_rate_dph"]), "must be finite", None));
            }
        }
        if let Some(l) = s.gyro.latitude_deg {
            if !(l.is_finite() && (-90.0..=90.0).contains(&l)) {
                return Err(self.err(
                    &k(&["gyro", "latitude_deg"]),
                    format!("latitude {l} outside [-90, 90]"),
                    None,
                ));
            }
            if s.gyro.reference_rate_dph.is_some() {
                return Err(self.err(
                    &k(&["gyro", "latitude_deg"]),
                    "both `reference_rate_dph` and `latitude_deg` given",
                    Some("give one: the rate itself, or the latitude it is computed from".into()),
                ));
            }
        }
        Ok(())
    }

    /// `[grid]` and `[derive]`.
    fn check_grid(&self) -> Result<(), PipelineError> {
        let s = &self.spec;
        let k = key;
        let g = &s.grid;
        if g.fit.is_zero() || g.evaluation.is_zero() {
            return Err(self.err(&k(&["grid"]), "grid periods must be longer than 0s", None));
        }
        if g.fit.as_ns() % g.evaluation.as_ns() != 0 {
            return Err(self.err(
                &k(&["grid", "fit"]),
                format!(
                    "the fit period {} is not a whole multiple of the evaluation period {}",
                    g.fit, g.evaluation
                ),
                Some("pick periods such as fit = \"30s\", evaluation = \"1s\"".into()),
            ));
        }
        if !(g.coverage_min_fraction > 0.0 && g.coverage_min_fraction <= 1.0) {
            return Err(self.err(
                &k(&["grid", "coverage_min_fraction"]),
                format!("must be in (0, 1], got {}", g.coverage_min_fraction),
                None,
            ));
        }
        if !(s.derive.min_window_fraction > 0.0 && s.derive.min_window_fraction <= 1.0) {
            return Err(self.err(
                &k(&["derive", "min_window_fraction"]),
                format!("must be in (0, 1], got {}", s.derive.min_window_fraction),
                None,
            ));
        }
        Ok(())
    }

    /// `[signals]` and `[define]`: names, what definitions read, no definition cycles.
    fn check_signals(&self) -> Result<(), PipelineError> {
        let s = &self.spec;
        let k = key;
        // Signal names: unique, not reserved.
        let reserved = ["gyro", "truth", "t_ns", "value", "rate_dph", "bias_dph"];
        for name in s.signals.keys() {
            if reserved.contains(&name.as_str()) {
                return Err(self.err(
                    &k(&["signals", name]),
                    format!("`{name}` is reserved"),
                    Some("give the signal another name".into()),
                ));
            }
        }
        for name in s.define.keys() {
            if s.signals.contains_key(name) {
                return Err(self.err(
                    &k(&["define", name]),
                    format!("`{name}` is both a signal and a definition"),
                    Some("rename one of them".into()),
                ));
            }
        }
        for (name, d) in &s.define {
            self.check_feature(k(&["define", name]), d)?;
        }
        // Definition cycles.
        for name in s.define.keys() {
            let mut stack = vec![name.clone()];
            let mut seen = std::collections::BTreeSet::new();
            while let Some(n) = stack.pop() {
                if let Some(d) = s.define.get(&n) {
                    for sig in d.signals() {
                        if &sig == name {
                            return Err(self.err(
                                &k(&["define", name]),
                                format!("definition `{name}` refers to itself through `{n}`"),
                                Some("definitions may use each other, but not in a cycle".into()),
                            ));
                        }
                        if seen.insert(sig.clone()) {
                            stack.push(sig);
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// A feature reads declared signals (through definitions), never the truth or the gyro.
    fn check_feature(&self, path: Vec<Seg>, f: &FeatureExpr) -> Result<(), PipelineError> {
        let s = &self.spec;
        let known: Vec<&str> = s
            .signals
            .keys()
            .chain(s.define.keys())
            .map(String::as_str)
            .collect();
        for sig in f.signals() {
            if sig == "truth" || sig == "gyro" {
                return Err(self.err(&path, format!("feature `{}` reads `{sig}`", f.name()), Some("models may read only sensor signals, never the gyro output or the true drift".into())));
            }
            if !known.contains(&sig.as_str()) {
                return Err(self.err(
                    &path,
                    format!("feature `{}` reads unknown signal `{sig}`", f.name()),
                    Some(match did_you_mean(&sig, known.iter().copied()) {
                        Some(m) => {
                            format!("did you mean `{m}`? declared: {}", known.join(", "))
                        }
                        None => format!(
                            "declare it under [signals] or [define]; declared: {}",
                            known.join(", ")
                        ),
                    }),
                ));
            }
        }
        Ok(())
    }

    /// `[models]`: at least one, and each entry's own checks.
    fn check_models(&self) -> Result<(), PipelineError> {
        let k = key;
        if self.models.is_empty() {
            return Err(self.err(
                &k(&["models"]),
                "no models",
                Some("add [models.NAME] with role, kind and features".into()),
            ));
        }
        let names: Vec<&str> = self.models.keys().map(String::as_str).collect();
        for (name, m) in &self.models {
            match m {
                ModelEntry::Single { features, spec, .. } => {
                    self.check_single(name, features, spec)?
                }
                ModelEntry::Fusion {
                    members,
                    rule,
                    stacker,
                    cv,
                    gate,
                    ..
                } => {
                    self.check_fusion(name, members, *rule, stacker.as_ref(), cv, *gate, &names)?
                }
            }
        }
        Ok(())
    }

    /// A `poly_ls` or `svr` entry: its features, terms and search folds.
    fn check_single(
        &self,
        name: &str,
        features: &[FeatureExpr],
        spec: &ModelSpec,
    ) -> Result<(), PipelineError> {
        let k = key;
        for (i, f) in features.iter().enumerate() {
            let mut p = k(&["models", name, "features"]);
            p.push(Seg::Index(i));
            self.check_feature(p, f)?;
            if features[..i].iter().any(|g| g.name() == f.name()) {
                let mut p = k(&["models", name, "features"]);
                p.push(Seg::Index(i));
                return Err(self.err(&p, format!("feature `{}` is listed twice", f.name()), None));
            }
        }
        if matches!(spec, ModelSpec::Fusion(_)) {
            return Err(self.err(
                &k(&["models", name, "kind"]),
                "nested fusion specs are written as separate [models.NAME] entries",
                None,
            ));
        }
        let fnames: Vec<String> = features.iter().map(|f| f.name().to_string()).collect();
        spec.check(&fnames)
            .map_err(|e| self.spec_err(&["models", name], e))
    }

    /// A fusion entry: its members, rule, stacker, folds and gate.
    #[allow(clippy::too_many_arguments)]
    fn check_fusion(
        &self,
        name: &str,
        members: &[String],
        rule: WeightRuleSpec,
        stacker: Option<&ModelSpec>,
        cv: &CvSpec,
        gate: GateSetting,
        names: &[&str],
    ) -> Result<(), PipelineError> {
        let k = key;
        for (i, mem) in members.iter().enumerate() {
            let mut p = k(&["models", name, "members"]);
            p.push(Seg::Index(i));
            if !self.models.contains_key(mem) {
                return Err(self.err(
                    &p,
                    format!("member `{mem}` is not a model"),
                    Some(match did_you_mean(mem, names.iter().copied()) {
                        Some(m) => format!("did you mean `{m}`?"),
                        None => format!("models: {}", names.join(", ")),
                    }),
                ));
            }
            if members[..i].contains(mem) {
                return Err(self.err(&p, format!("member `{mem}` is listed twice"), None));
            }
        }
        driftfuse_models::check_fusion(members, rule, stacker, cv, &gate)
            .map_err(|e| self.spec_err(&["models", name], e))
    }

    /// No fusion contains itself, directly or through other fusions.
    fn check_fusion_cycles(&self) -> Result<(), PipelineError> {
        let k = key;
        for name in self.models.keys() {
            let mut stack = vec![(name.clone(), vec![name.clone()])];
            while let Some((n, trail)) = stack.pop() {
                if let Some(ModelEntry::Fusion { members, .. }) = self.models.get(&n) {
                    for m in members {
                        if m == name {
                            return Err(self.err(
                                &k(&["models", name, "members"]),
                                format!("fusion cycle: {} -> {m}", trail.join(" -> ")),
                                Some("a fusion may contain fusions, but not itself".into()),
                            ));
                        }
                        if !trail.contains(m) {
                            let mut t = trail.clone();
                            t.push(m.clone());
                            stack.push((m.clone(), t));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// `[evaluation] protocols`: at least one, each naming datasets that exist.
    fn check_protocols(&self) -> Result<(), PipelineError> {
        let s = &self.spec;
        let k = key;
        let ev = &s.evaluation;
        if ev.protocols.is_empty() {
            return Err(self.err(
                &k(&["evaluation", "protocols"]),
                "no protocols",
                Some(
                    "add e.g. protocols = [{ kind = \"in_sample\", datasets = [\"train\"] }]"
                        .into(),
                ),
            ));
        }
        let ds: Vec<&str> = s.datasets.keys().map(String::as_str).collect();
        for (i, p) in ev.protocols.iter().enumerate() {
            let mut at = k(&["evaluation", "protocols"]);
            at.push(Seg::Index(i));
            let check = |list: &[String], what: &str| -> Result<(), PipelineError> {
                if list.is_empty() {
                    return Err(self.err(&at, format!("`{what}` lists no datasets"), None));
                }
                for (j, d) in list.iter().enumerate() {
                    if list[..j].contains(d) {
                        return Err(self.err(
                            &at,
                            format!("`{what}` lists dataset `{d}` twice"),
                            Some("list each dataset once".into()),
                        ));
                    }
                }
                for d in list {
                    if !ds.contains(&d.as_str()) {
                        return Err(self.err(
                            &at,
                            format!("`{what}` names unknown dataset `{d}`"),
                            Some(match did_you_mean(d, ds.iter().copied()) {
                                Some(m) => format!("did you mean `{m}`?"),
                                None => format!("datasets: {}", ds.join(", ")),
                            }),
                        ));
                    }
                }
                Ok(())
            };
            match p {
                ProtocolSpec::InSample { datasets } => check(datasets, "datasets")?,
                ProtocolSpec::Chronological {
                    dataset,
                    train_fraction,
                } => {
                    check(std::slice::from_ref(dataset), "dataset")?;
                    if !(*train_fraction > 0.0 && *train_fraction < 1.0) {
                        return Err(self.err(
                            &at,
                            format!("train_fraction must be in (0, 1), got {train_fraction}"),
                            None,
                        ));
                    }
                }
                ProtocolSpec::CrossDataset { train, test } => {
                    check(train, "train")?;
                    check(test, "test")?;
                    if let Some(d) = test.iter().find(|d| train.contains(d)) {
                        return Err(self.err(&at, format!("dataset `{d}` is both trained and tested on"), Some("a held-out protocol tests on data it never trained on; use in_sample for that".into())));
                    }
                }
                ProtocolSpec::LeaveOneDatasetOut { datasets } => {
                    check(datasets, "datasets")?;
                    if datasets.len() < 2 {
                        return Err(self.err(
                            &at,
                            "leave_one_dataset_out needs at least 2 datasets",
                            None,
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// The rest of `[evaluation]`: ranking, bootstrap, Allan and filter settings.
    fn check_evaluation(&self) -> Result<(), PipelineError> {
        let s = &self.spec;
        let ev = &s.evaluation;
        let k = key;
        if matches!(ev.rank_by, Some(RankBy::Rmse | RankBy::RmseCentred)) && s.truth.is_none() {
            return Err(self.err(
                &k(&["evaluation", "rank_by"]),
                "ranking by RMSE needs the true drift",
                Some("add a [truth] signal, or rank by the residual against the measured bias: rank_by = \"residual_centred\"".into()),
            ));
        }
        if ev.bootstrap.block < s.grid.evaluation {
            return Err(self.err(
                &k(&["evaluation", "bootstrap", "block"]),
                format!(
                    "the block {} is shorter than the evaluation period {}",
                    ev.bootstrap.block, s.grid.evaluation
                ),
                Some("use a block longer than the errors' correlation time, e.g. \"30min\"".into()),
            ));
        }
        if !(ev.allan.max_tau_fraction > 0.0 && ev.allan.max_tau_fraction <= 0.5) {
            return Err(self.err(
                &k(&["evaluation", "allan", "max_tau_fraction"]),
                format!("must be in (0, 0.5], got {}", ev.allan.max_tau_fraction),
                None,
            ));
        }
        if let (Some(lo), Some(hi)) = (ev.allan.fit_tau_min, ev.allan.fit_tau_max) {
            if lo >= hi {
                return Err(self.err(
                    &k(&["evaluation", "allan", "fit_tau_max"]),
                    format!("the fit window {lo} .. {hi} is empty"),
                    Some("fit_tau_max must exceed fit_tau_min".into()),
                ));
            }
        }
        for (i, tau) in ev.allan.adev_at.iter().enumerate() {
            if *tau < s.grid.evaluation {
                return Err(self.err(
                    &[k(&["evaluation", "allan", "adev_at"]), vec![Seg::Index(i)]].concat(),
                    format!(
                        "τ = {tau} is shorter than the evaluation period {}, the curve's first τ",
                        s.grid.evaluation
                    ),
                    Some("name a τ of at least one evaluation period, e.g. \"1h\"".into()),
                ));
            }
        }
        if !(ev.allan.confidence > 0.0 && ev.allan.confidence < 1.0) {
            return Err(self.err(
                &k(&["evaluation", "allan", "confidence"]),
                format!("must be in (0, 1), got {}", ev.allan.confidence),
                None,
            ));
        }
        if !(ev.allan.filter_confidence > 0.0 && ev.allan.filter_confidence < 1.0) {
            return Err(self.err(
                &k(&["evaluation", "allan", "filter_confidence"]),
                format!("must be in (0, 1), got {}", ev.allan.filter_confidence),
                Some("e.g. 0.95".into()),
            ));
        }
        if !(ev.allan.filter_inflation.is_finite() && ev.allan.filter_inflation >= 1.0) {
            return Err(self.err(
                &k(&["evaluation", "allan", "filter_inflation"]),
                format!("must be a number >= 1, got {}", ev.allan.filter_inflation),
                Some("1 keeps the upper confidence bound as it is".into()),
            ));
        }
        if !(ev.extrapolation_flag_fraction >= 0.0 && ev.extrapolation_flag_fraction <= 1.0) {
            return Err(self.err(
                &k(&["evaluation", "extrapolation_flag_fraction"]),
                "must be in [0, 1]",
                None,
            ));
        }
        if ev.bootstrap.block.is_zero() {
            return Err(self.err(
                &k(&["evaluation", "bootstrap", "block"]),
                "block must be longer than 0s",
                None,
            ));
        }
        if ev.bootstrap.replicates > 100_000 {
            return Err(self.err(
                &k(&["evaluation", "bootstrap", "replicates"]),
                "at most 100000 replicates",
                None,
            ));
        }
        Ok(())
    }

    /// Model names in report order: baselines, then sub-models, then fusions, by name within.
    pub fn model_order(&self) -> Vec<String> {
        let mut v: Vec<(&String, Role)> = self.models.iter().map(|(n, m)| (n, m.role())).collect();
        v.sort_by(|a, b| a.1.cmp(&b.1).then(a.0.cmp(b.0)));
        v.into_iter().map(|(n, _)| n.clone()).collect()
    }

    /// The derive options of this pipeline.
    pub fn derive_options(&self) -> DeriveOptions {
        DeriveOptions {
            slope: self.spec.derive.slope,
            min_window_fraction: self.spec.derive.min_window_fraction,
            define: self.spec.define.clone(),
        }
    }

    /// The feature expressions a model reads (a fusion: the union of its members', recursively,
    /// in first-use order).
    pub fn features_of(&self, model: &str) -> Vec<FeatureExpr> {
        let mut out: Vec<FeatureExpr> = Vec::new();
        let mut visit = vec![model.to_string()];
        let mut order = Vec::new();
        while let Some(n) = visit.pop() {
            order.push(n.clone());
            if let Some(ModelEntry::Fusion { members, .. }) = self.models.get(&n) {
                for m in members.iter().rev() {
                    visit.push(m.clone());
                }
            }
        }
        for n in order {
            if let Some(ModelEntry::Single { features, .. }) = self.models.get(&n) {
                for f in features {
                    if !out.iter().any(|g| g.name() == f.name()) {
                        out.push(f.clone());
                    }
                }
            }
        }
        out
    }
}

/// Out-of-fold folds of a fusion in TOML: `cv = { folds = 5, guard = "30min" }`.
#[derive(Debug, Clone, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct FusionCv {
    /// Folds (default 5).
    #[serde(default)]
    folds: Option<usize>,
    /// Rows within this time of a validation fold are left out of its training rows
    /// (default `"30min"`).
    #[serde(default)]
    #[schemars(with = "Option<String>")]
    guard: Option<TimeSpan>,
}

impl FusionCv {
    fn into_cv(self) -> CvSpec {
        CvSpec {
            folds: self.folds.unwrap_or(5),
            guard_rows: 0,
            guard_ns: Some(self.guard.map_or(1_800_000_000_000, |g| g.as_ns())),
        }
    }
}

/// The key of `table` a serde message is about: the key it names, or the key whose string
/// value it quotes (for "unknown variant `x`").
fn offending_key(table: &toml::Table, msg: &str) -> Option<String> {
    let token = first_backtick(msg)?;
    if table.contains_key(&token) {
        return Some(token);
    }
    table
        .iter()
        .find(|(_, v)| v.as_str() == Some(token.as_str()))
        .map(|(k, _)| k.clone())
}

fn first_backtick(msg: &str) -> Option<String> {
    let a = msg.find('`')?;
    let rest = &msg[a + 1..];
    let b = rest.find('`')?;
    Some(rest[..b].to_string())
}

/// For serde's "unknown field `x`, expected one of `a`, `b`" / "unknown variant": a did-you-mean.
fn did_you_mean_hint(msg: &str) -> Option<String> {
    if !(msg.contains("unknown field") || msg.contains("unknown variant")) {
        return None;
    }
    let ticks: Vec<&str> = msg.split('`').skip(1).step_by(2).collect();
    let (wrong, cands) = ticks.split_first()?;
    match did_you_mean(wrong, cands.iter().copied()) {
        Some(m) => Some(format!("did you mean `{m}`?")),
        None if !cands.is_empty() => Some(format!("allowed: {}", cands.join(", "))),
        None => None,
    }
}

fn toml_error(file: &Path, text: &str, e: &toml::de::Error) -> PipelineError {
    let (line, col) = match e.span() {
        Some(r) => {
            let (l, c) = line_col(text, r.start);
            (Some(l), Some(c))
        }
        None => (None, None),
    };
    PipelineError::Spec {
        at: Box::new(Location {
            file: file.to_path_buf(),
            line,
            col,
            key: None,
        }),
        message: e.message().trim().to_string(),
        hint: did_you_mean_hint(e.message()),
    }
}

fn spec_error(
    file: &Path,
    text: &str,
    path: &[Seg],
    message: impl Into<String>,
    hint: Option<String>,
) -> PipelineError {
    // Locate the longest prefix of the path that exists in the document.
    let mut pos = None;
    for n in (1..=path.len()).rev() {
        if let Some(p) = locate(text, &path[..n]) {
            pos = Some(p);
            break;
        }
    }
    let (line, col) = match pos {
        Some(p) => {
            let (l, c) = line_col(text, p);
            (Some(l), Some(c))
        }
        None => (None, None),
    };
    PipelineError::Spec {
        at: Box::new(Location {
            file: file.to_path_buf(),
            line,
            col,
            key: Some(path_string(path)),
        }),
        message: message.into(),
        hint,
    }
}
