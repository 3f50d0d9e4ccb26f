//! The runner: datasets → signals → grids → features → fitted models → evaluated rows.
//!
//! Data flow of one run:
//! 1. every dataset the protocols name is simulated into the cache (or read from its file) and
//!    ingested once ([`driftfuse_mcap::read_signals_with`], [`RunOptions::decoders`]);
//! 2. protocols are expanded into *evaluations*: a training set (one or more dataset segments)
//!    and a test segment. A chronological split cuts the signals themselves at the split time,
//!    so no window or lag on either side reads across it;
//! 3. each segment is resampled once on the fit grid and once on the evaluation grid;
//! 4. each model is fitted once per training set (fusions reuse their fitted members and the
//!    members' out-of-fold predictions, see `driftfuse_models::fuse`);
//! 5. on the test segment's evaluation grid every model predicts where its features are
//!    defined; rows are judged on the rows where *every* model is defined (and the truth, where
//!    there is one), with holes left as gaps for the Allan analysis.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use driftfuse_allan::{
    analyze, fit_ieee, fit_slope_lines, AllanCurve, AllanOptions, CiOptions, DataKind, GapPolicy,
    RateUnit,
};
use driftfuse_core::cache::{key_hash, FileStamp};
use driftfuse_core::simmeta::{SimMetadata, RECORD as SIM_RECORD};
use driftfuse_features::{
    derive, resample, Aligned, FeatureExpr, FeatureTable, GyroSpec, ResampleSpec, TimeSpan,
    BIAS_COLUMN, TIME_COLUMN,
};
use driftfuse_mcap::decode::DecoderRegistry;
use driftfuse_mcap::{read_signals_with, ReadOptions, SignalCache, SignalSpec};
use driftfuse_models::{fuse, out_of_fold, FittedModel, Model};
use driftfuse_report::{tie_ranks, AllanReadings, Evaluation, ModelSummary, Row, RunReport};
use ndarray::{Array1, Array2, Axis};
use polars::prelude::DataFrame;

use crate::spec::{ModelEntry, Pipeline, ProtocolSpec, RankBy};
use crate::PipelineError;

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Folder simulated datasets are cached in.
    pub cache_dir: PathBuf,
    /// Dataset sources replaced from the command line: name → an MCAP file or a dataset spec.
    pub dataset_overrides: BTreeMap<String, DatasetOverride>,
    /// The message decoders the datasets' MCAP files are read with (default: the built-in
    /// json, cdr + ros2msg and protobuf); a caller with its own encoding registers it here.
    pub decoders: DecoderRegistry,
    /// Folder of decoded signals and input hashes ([`driftfuse_mcap::SignalCache`]), so an
    /// unchanged MCAP file is decoded and hashed once, not on every run (`None`: every run
    /// decodes and hashes its inputs; `driftfuse run` keeps it in `CACHE/signals`). Only what
    /// the built-in decoders read is kept, and a changed file is always read again.
    pub signal_cache: Option<PathBuf>,
}

/// What replaces a pipeline's dataset (`driftfuse run --dataset NAME=PATH|SPEC.toml[@SEED]`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum DatasetOverride {
    /// An MCAP file.
    File(PathBuf),
    /// A dataset spec for the simulator (relative to the working directory, not the pipeline),
    /// simulated into the cache with `seed` (default: the spec's own). The replaced dataset's
    /// `encoding`, `gyro` and `duration` are kept: they are what the pipeline reads.
    Sim {
        /// The spec file.
        spec: PathBuf,
        /// Noise seed.
        seed: Option<u64>,
    },
}

impl DatasetOverride {
    /// Parses the part after `NAME=`: a path ending in `.toml` (optionally `@SEED`) is a
    /// dataset spec, anything else an MCAP file.
    pub fn parse(text: &str) -> Result<DatasetOverride, PipelineError> {
        let bad = |what: String| PipelineError::Data {
            what,
            hint: "write PATH.mcap, SPEC.toml or SPEC.toml@SEED (a non-negative integer)".into(),
        };
        if text.is_empty() {
            return Err(bad("an empty dataset source".into()));
        }
        if let Some((spec, seed)) = text.rsplit_once('@') {
            if spec.ends_with(".toml") {
                let seed: u64 = seed
                    .parse()
                    .map_err(|_| bad(format!("`{text}`: the seed after @ is not an integer")))?;
                return Ok(DatasetOverride::Sim {
                    spec: spec.into(),
                    seed: Some(seed),
                });
            }
        }
        if text.ends_with(".toml") {
            return Ok(DatasetOverride::Sim {
                spec: text.into(),
                seed: None,
            });
        }
        Ok(DatasetOverride::File(text.into()))
    }

    /// The form [`DatasetOverride::parse`] reads back.
    pub fn to_arg(&self) -> String {
        match self {
            DatasetOverride::File(p) => p.display().to_string(),
            DatasetOverride::Sim { spec, seed: None } => spec.display().to_string(),
            DatasetOverride::Sim {
                spec,
                seed: Some(s),
            } => format!("{}@{s}", spec.display()),
        }
    }
}

/// Parses `NAME=PATH|SPEC.toml[@SEED]` (the `--dataset` / `--datasets` argument).
pub fn parse_named_override(text: &str) -> Result<(String, DatasetOverride), PipelineError> {
    let Some((name, src)) = text.split_once('=') else {
        return Err(PipelineError::Data {
            what: format!("`{text}` is not NAME=SOURCE"),
            hint: "e.g. rerun=logs/run2.mcap or fast=pipelines/datasets/fast-cycles.toml@12".into(),
        });
    };
    if name.is_empty() {
        return Err(PipelineError::Data {
            what: format!("`{text}` has no NAME before ="),
            hint: "e.g. rerun=logs/run2.mcap".into(),
        });
    }
    Ok((name.to_string(), DatasetOverride::parse(src)?))
}

/// A stage of the run, for progress display.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Stage {
    /// Simulating a dataset into the cache.
    Simulating {
        /// Dataset name.
        dataset: String,
        /// Completed fraction.
        fraction: f64,
    },
    /// An SVR search: `done` of `total` (candidate, fold) solves; `total` grows when the
    /// default grid grows past its edge.
    Searching {
        /// Model name.
        model: String,
        /// Training set (dataset names joined by `+`).
        training_set: String,
        /// Solves done.
        done: usize,
        /// Solves known so far.
        total: usize,
    },
    /// Something else, in words.
    Step(String),
}

/// Where a dataset's bytes came from and its gyro scale.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DatasetInfo {
    /// Dataset name.
    pub name: String,
    /// The MCAP file read.
    pub file: PathBuf,
    /// SHA-256 of the file.
    pub sha256: String,
    /// `sim` spec (path) and seed, when simulated.
    pub simulated_from: Option<(PathBuf, u64)>,
    /// How the gyro signal was scaled to deg/h.
    #[serde(skip)]
    pub scale: driftfuse_features::GyroScale,
    /// Pulse equivalent used, arcsec (null for a gyro logged as a rate).
    pub pulse_equivalent_arcsec: Option<f64>,
    /// Reference rate used, deg/h.
    pub reference_rate_dph: f64,
    /// Damage found while reading, if any.
    pub damage: Option<String>,
    /// Which gyro the run is of, where known: for simulated datasets the spec's unit seed and
    /// spread (`sim unit 1 (spread 0.15)`).
    pub unit: Option<String>,
    /// Nominal sample interval of each signal (`gyro` included), ns, as resampling measured it
    /// (model.json's `inputs`, which `driftfuse apply` checks a new log against).
    #[serde(skip)]
    pub sample_interval_ns: BTreeMap<String, i64>,
    /// The `unit` channel metadata of each signal's topic, where the file has it.
    #[serde(skip)]
    pub channel_units: BTreeMap<String, String>,
}

/// In words, how a held-out segment relates to the training segments: another run of the same
/// unit, another unit, or not known.
fn unit_relation(
    infos: &[DatasetInfo],
    sources: &BTreeMap<String, SegmentSource>,
    train: &[String],
    test: &str,
) -> String {
    let unit_of = |label: &str| {
        sources
            .get(label)
            .and_then(|(d, _)| infos.iter().find(|i| &i.name == d))
            .and_then(|i| i.unit.clone())
    };
    let test_unit = unit_of(test);
    let train_units: Vec<Option<String>> = train.iter().map(|t| unit_of(t)).collect();
    match test_unit {
        Some(u) if train_units.iter().all(|t| t.as_deref() == Some(u.as_str())) => format!(
            "another run of the same unit ({u}): a new turn-on, with run-to-run offsets no signal predicts"
        ),
        Some(u) if train_units.iter().all(|t| t.is_some()) => format!(
            "another unit ({u}; trained on {}): unit-to-unit transfer",
            train_units.iter().flatten().cloned().collect::<Vec<_>>().join(", ")
        ),
        _ => "another run (whether of the same unit is not known: the logs do not say)".into(),
    }
}

/// Everything a run produced, ready to be written.
pub struct RunOutcome {
    /// The report.
    pub report: RunReport,
    /// Fitted models: training-set label → model name → (features, model).
    pub models: BTreeMap<String, BTreeMap<String, (Vec<String>, FittedModel)>>,
    /// Per evaluation: predictions table and Allan curves.
    pub tables: Vec<EvalTables>,
    /// Datasets read.
    pub datasets: Vec<DatasetInfo>,
    /// Seconds per stage.
    pub timings_s: Vec<(String, f64)>,
}

impl RunOutcome {
    /// Every row without figures, as (evaluation dataset, model, error): a non-empty list
    /// means the run was partial (`driftfuse run` exits 3 after writing everything else).
    pub fn failures(&self) -> Vec<(&str, &str, &str)> {
        self.report
            .evaluations
            .iter()
            .flat_map(|e| {
                e.rows.iter().filter_map(move |r| {
                    r.error
                        .as_deref()
                        .map(|why| (e.dataset.as_str(), r.name.as_str(), why))
                })
            })
            .collect()
    }
}

/// The per-evaluation tables written as CSV.
pub struct EvalTables {
    /// File stem (`e01-cross_dataset-rerun`).
    pub stem: String,
    /// What the evaluation is, for titles (`cross_dataset on rerun, trained on train`).
    pub title: String,
    /// Evaluation grid times of the evaluated rows.
    pub t_ns: Vec<i64>,
    /// Columns: `bias_dph`, `truth_dph` (if any), `<model>_dph`...
    pub columns: Vec<(String, Vec<f64>)>,
    /// Allan curves per row.
    pub curves: Vec<(String, AllanCurve)>,
    /// The pipeline's signals (`[signals]` names) on the same rows as `t_ns`, for the pictures.
    pub signals: Vec<(String, Vec<f64>)>,
}

/// One segment of one dataset (a whole run, or one side of a chronological split).
struct Segment {
    label: String,
    fit: Aligned,
    eval: Aligned,
}

/// A training matrix, its target, its (shifted) row times and its column names.
type Stacked = (Array2<f64>, Array1<f64>, Vec<i64>, Vec<String>);

/// Where a segment comes from: its dataset and, for one side of a chronological split, the
/// split time and whether the segment is the part before it.
type SegmentSource = (String, Option<(i64, bool)>);

/// RMSE, centred RMSE and their intervals.
type RmseStats = (f64, f64, Option<[f64; 2]>, Option<[f64; 2]>);

/// A model's name, its predictions on the evaluation grid and its feature table there.
type Predictions = (String, Vec<f64>, FeatureTable);

struct Trained {
    /// Stacked training matrix (model's own columns), target and shifted timestamps.
    x: Array2<f64>,
    y: Array1<f64>,
    t: Vec<i64>,
    names: Vec<String>,
    model: FittedModel,
    /// Out-of-fold predictions by the folds they were made with.
    oof: BTreeMap<String, Array1<f64>>,
    /// Each row's excess over the range of the fold that predicted it out of fold, by folds
    /// (made only for gated fusions).
    oof_excess: BTreeMap<String, Array1<f64>>,
}

fn cv_key(cv: &driftfuse_models::CvSpec) -> String {
    format!("{}|{}|{:?}", cv.folds, cv.guard_rows, cv.guard_ns)
}

fn feat_err(
    dataset: &str,
    stage: impl Into<String>,
) -> impl FnOnce(driftfuse_features::FeatureError) -> PipelineError {
    let dataset = dataset.to_string();
    let stage = stage.into();
    move |source| PipelineError::Features {
        dataset,
        stage,
        source: Box::new(source),
    }
}

fn model_err(
    model: &str,
    stage: impl Into<String>,
) -> impl FnOnce(driftfuse_models::ModelError) -> PipelineError {
    let model = model.to_string();
    let stage = stage.into();
    move |source| PipelineError::Model {
        model,
        stage,
        source: Box::new(source),
    }
}

/// The content id of a dataset file; of a bag directory, the hash of its `.db3` files' names
/// and hashes in name order (the metadata.yaml is left out: rosbag2 rewrites it on reindex).
pub(crate) fn sha256_file(path: &Path) -> Result<String, PipelineError> {
    use sha2::Digest;
    if path.is_dir() {
        let entries = std::fs::read_dir(path).map_err(|source| PipelineError::Io {
            what: "listing",
            path: path.to_path_buf(),
            source,
        })?;
        let mut files: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|f| f.extension().is_some_and(|e| e.eq_ignore_ascii_case("db3")))
            .collect();
        files.sort();
        let mut h = sha2::Sha256::new();
        for f in &files {
            let name = f
                .file_name()
                .map_or(String::new(), |n| n.to_string_lossy().into_owned());
            h.update(format!("{name} {}\n", sha256_one_file(f)?).as_bytes());
        }
        return Ok(hex(&h.finalize()));
    }
    sha256_one_file(path)
}

/// [`sha256_file`] of a file, remembered in `cache` (when given) under the file's canonical
/// path with its [`FileStamp`]: an unchanged file is not read again (a changed stamp, or an
/// unreadable entry, hashes it afresh). A folder is hashed every time.
pub(crate) fn sha256_file_cached(
    path: &Path,
    cache: Option<&Path>,
) -> Result<String, PipelineError> {
    let Some(dir) = cache.filter(|_| path.is_file()) else {
        return sha256_file(path);
    };
    let (Ok(canonical), Ok(stamp)) = (path.canonicalize(), FileStamp::of(path)) else {
        return sha256_file(path);
    };
    let canonical = canonical.to_string_lossy().into_owned();
    let entry = dir.join(format!(
        "{:016x}.sha256.json",
        key_hash(canonical.as_bytes())
    ));
    #[derive(serde::Serialize, serde::Deserialize, PartialEq)]
    struct Entry {
        path: String,
        stamp: FileStamp,
        sha256: String,
    }
    if let Some(e) = std::fs::read(&entry)
        .ok()
        .and_then(|b| serde_json::from_slice::<Entry>(&b).ok())
    {
        if e.path == canonical && e.stamp == stamp {
            return Ok(e.sha256);
        }
    }
    let sha256 = sha256_one_file(path)?;
    if FileStamp::of(path).ok() == Some(stamp) {
        let e = Entry {
            path: canonical,
            stamp,
            sha256: sha256.clone(),
        };
        // A cache that cannot be written is only slower: the hash is right either way.
        if let Ok(bytes) = serde_json::to_vec(&e) {
            let _ = std::fs::create_dir_all(dir)
                .and_then(|()| driftfuse_core::atomic::write(&entry, &bytes));
        }
    }
    Ok(sha256)
}

fn sha256_one_file(path: &Path) -> Result<String, PipelineError> {
    use sha2::Digest;
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|source| PipelineError::Io {
        what: "hashing",
        path: path.to_path_buf(),
        source,
    })?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(|source| PipelineError::Io {
            what: "hashing",
            path: path.to_path_buf(),
            source,
        })?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(hex(&h.finalize()))
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The datasets the protocols use, in first-use order.
pub(crate) fn used_datasets(p: &Pipeline) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut add = |d: &String| {
        if !out.contains(d) {
            out.push(d.clone());
        }
    };
    for pr in &p.spec.evaluation.protocols {
        match pr {
            ProtocolSpec::InSample { datasets } | ProtocolSpec::LeaveOneDatasetOut { datasets } => {
                datasets.iter().for_each(&mut add)
            }
            ProtocolSpec::Chronological { dataset, .. } => add(dataset),
            ProtocolSpec::CrossDataset { train, test } => {
                train.iter().chain(test.iter()).for_each(&mut add)
            }
        }
    }
    out
}

/// Where one dataset of a run comes from, before anything is simulated: what the cell key of
/// a compare matrix hashes (see [`crate::matrix`]).
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum DatasetInput {
    /// An MCAP file.
    File(PathBuf),
    /// A simulated dataset.
    Sim {
        /// The spec file.
        spec_path: PathBuf,
        /// Its text (what is hashed).
        spec_text: String,
        /// The parsed spec.
        spec: Box<driftfuse_sim::DatasetSpec>,
        /// Noise seed.
        seed: u64,
        /// Duration, encoding and gyro format.
        options: driftfuse_sim::SimOptions,
    },
}

/// The source of dataset `name` of `p` under `opts` (an override, the pipeline's `sim` or
/// its `path`); sim specs are read and parsed, nothing is simulated.
pub fn dataset_input(
    p: &Pipeline,
    name: &str,
    opts: &RunOptions,
) -> Result<DatasetInput, PipelineError> {
    let src = p
        .spec
        .datasets
        .get(name)
        .ok_or_else(|| PipelineError::Data {
            what: format!("the pipeline declares no dataset `{name}`"),
            hint: "this is a bug in the runner".into(),
        })?;
    let sim_source = match opts.dataset_overrides.get(name) {
        Some(DatasetOverride::File(f)) => return Ok(DatasetInput::File(f.clone())),
        Some(DatasetOverride::Sim { spec, seed }) => Some((spec.clone(), *seed)),
        None => src.sim.as_ref().map(|sim| (p.resolve(sim), src.seed)),
    };
    let Some((spec_path, seed_choice)) = sim_source else {
        return match &src.path {
            Some(path) => Ok(DatasetInput::File(p.resolve(path))),
            None => Err(PipelineError::Data {
                what: format!("dataset `{name}` has no source"),
                hint: "give sim or path".into(),
            }),
        };
    };
    let spec_text = std::fs::read_to_string(&spec_path).map_err(|source| PipelineError::Io {
        what: "reading dataset spec",
        path: spec_path.clone(),
        source,
    })?;
    let spec = driftfuse_sim::DatasetSpec::from_toml_str(&spec_text).map_err(|source| {
        PipelineError::Sim {
            dataset: name.into(),
            spec: spec_path.clone(),
            source: Box::new(source),
        }
    })?;
    let seed = seed_choice.unwrap_or(spec.seed);
    let options = driftfuse_sim::SimOptions {
        duration_s: src.duration.map(|d| d.as_secs_f64()),
        encoding: match src.encoding {
            Some(crate::spec::SimEncoding::Cdr) => driftfuse_sim::Encoding::Cdr,
            _ => driftfuse_sim::Encoding::Json,
        },
        gyro_format: match src.gyro {
            Some(crate::spec::SimGyro::Imu) => driftfuse_sim::GyroFormat::Imu,
            _ => driftfuse_sim::GyroFormat::Pulses,
        },
    };
    Ok(DatasetInput::Sim {
        spec_path,
        spec_text,
        spec: Box::new(spec),
        seed,
        options,
    })
}

/// One simulation the cache lacks: dataset name, spec file, spec, seed, options.
type SimJob = (
    String,
    PathBuf,
    Box<driftfuse_sim::DatasetSpec>,
    u64,
    driftfuse_sim::SimOptions,
);

/// Simulates the datasets the cache lacks side by side, one per core, before they are
/// resolved in order (which then finds each in the cache). Each simulation is one thread's
/// work and its file's bytes depend on the spec, seed and options alone, so the cache is the
/// same as simulating one after the other; two datasets with the same spec, seed and options
/// are simulated once. Errors are reported in dataset order.
fn simulate_side_by_side(
    p: &Pipeline,
    used: &[String],
    opts: &RunOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<(), PipelineError> {
    let mut jobs: Vec<SimJob> = Vec::new();
    let mut files: Vec<PathBuf> = Vec::new();
    for d in used {
        if let DatasetInput::Sim {
            spec_path,
            spec,
            seed,
            options,
            ..
        } = dataset_input(p, d, opts)?
        {
            let file = opts
                .cache_dir
                .join(driftfuse_sim::cached_file_name(&spec, seed, &options));
            if !file.is_file() && !files.contains(&file) {
                files.push(file);
                jobs.push((d.clone(), spec_path, spec, seed, options));
            }
        }
    }
    // One simulation gains nothing from a thread; resolve_dataset runs it with its progress.
    if jobs.len() < 2 {
        return Ok(());
    }
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let index: Vec<usize> = (0..jobs.len()).collect();
    let results = forward_progress(
        |tx| {
            crate::parallel::par_map(&index, workers, |&i| {
                let (_, _, spec, seed, options) = &jobs[i];
                driftfuse_sim::ensure_cached(&opts.cache_dir, spec, *seed, options, &mut |f| {
                    let _ = tx.send((i, f));
                })
            })
        },
        |(i, fraction)| {
            progress(Stage::Simulating {
                dataset: jobs[i].0.clone(),
                fraction,
            })
        },
    )
    .ok_or_else(|| PipelineError::Data {
        what: "a simulation thread panicked".into(),
        hint: "this is a bug: please report it with the dataset spec".into(),
    })?;
    for ((name, spec_path, ..), r) in jobs.iter().zip(results) {
        if let Err(source) = r {
            return Err(PipelineError::Sim {
                dataset: name.clone(),
                spec: spec_path.clone(),
                source: Box::new(source),
            });
        }
    }
    Ok(())
}

/// Resolves a dataset to a file (simulating it when needed) and its gyro scale.
fn resolve_dataset(
    p: &Pipeline,
    name: &str,
    opts: &RunOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<DatasetInfo, PipelineError> {
    let g = &p.spec.gyro;
    let (file, simulated_from, sim_spec) = match dataset_input(p, name, opts)? {
        DatasetInput::File(path) => (path, None, None),
        DatasetInput::Sim {
            spec_path,
            spec,
            seed,
            options,
            ..
        } => {
            let ds = name.to_string();
            let file =
                driftfuse_sim::ensure_cached(&opts.cache_dir, &spec, seed, &options, &mut |f| {
                    progress(Stage::Simulating {
                        dataset: ds.clone(),
                        fraction: f,
                    })
                })
                .map_err(|source| PipelineError::Sim {
                    dataset: name.into(),
                    spec: spec_path.clone(),
                    source: Box::new(source),
                })?;
            (file, Some((spec_path, seed)), Some(*spec))
        }
    };
    // A file written by `driftfuse sim` carries its spec in a `driftfuse.sim` metadata record:
    // values the pipeline leaves out are read from it, and a value contradicting it is an error.
    let sim_meta = read_sim_metadata(p, name, &file)?;
    let sim_spec = match (
        sim_spec,
        sim_meta.as_ref().and_then(|m| m.spec_toml.as_ref()),
    ) {
        (Some(s), _) => Some(s),
        (None, Some(text)) => driftfuse_sim::DatasetSpec::from_toml_str(text).ok(),
        (None, None) => None,
    };
    let meta_unit = sim_meta.as_ref().and_then(|m| m.gyro_unit);
    let source = if sim_meta.is_some() && simulated_from.is_none() {
        "the file's driftfuse.sim metadata"
    } else {
        "the simulator spec"
    };
    let (scale, pulse_equivalent_arcsec, reference_rate_dph) =
        gyro_calibration(g, name, meta_unit, sim_spec.as_ref(), source)?;
    let sha256 = sha256_file_cached(&file, opts.signal_cache.as_deref())?;
    Ok(DatasetInfo {
        name: name.into(),
        file,
        sha256,
        simulated_from,
        scale,
        pulse_equivalent_arcsec,
        reference_rate_dph,
        damage: None,
        unit: sim_spec
            .as_ref()
            .map(|s| format!("sim unit {} (spread {})", s.unit.seed, s.unit.spread)),
        sample_interval_ns: BTreeMap::new(),
        channel_units: BTreeMap::new(),
    })
}

/// The `driftfuse.sim` record of dataset `name`'s `file`, through its one type (`None` for a
/// table, a bag, or a file without one). A table has no metadata records: `[gyro]` says
/// everything. A damaged file's metadata may be in the lost part: with
/// `damaged = "use_readable"` it is then read as having none.
fn read_sim_metadata(
    p: &Pipeline,
    name: &str,
    file: &Path,
) -> Result<Option<SimMetadata>, PipelineError> {
    let use_readable = p.spec.datasets[name].damaged == crate::spec::DamagedPolicy::UseReadable;
    let meta = if driftfuse_table::is_table_path(file) || driftfuse_rosbag2::is_bag_path(file) {
        Vec::new()
    } else {
        let read = if use_readable {
            driftfuse_mcap::read_metadata_readable(file).map(|(m, _)| m)
        } else {
            driftfuse_mcap::read_metadata(file)
        };
        match read {
            Ok(m) => m,
            Err(driftfuse_mcap::IngestError::MetadataUnreadable { damage, .. }) => {
                return Err(PipelineError::Data {
                    what: format!("dataset `{name}`: {} is damaged ({damage})", file.display()),
                    hint: format!("a recorder killed mid-run leaves this; to use the readable part, add damaged = \"use_readable\" to [datasets.{name}] (metadata records before the damage are still read), or repair the file"),
                });
            }
            Err(source) => {
                return Err(PipelineError::Ingest {
                    dataset: name.into(),
                    path: file.to_path_buf(),
                    source: Box::new(source),
                })
            }
        }
    };
    Ok(match meta.iter().find(|m| m.name == SIM_RECORD) {
        Some(m) => {
            Some(
                SimMetadata::from_entries(&m.entries).map_err(|e| PipelineError::Data {
                    what: format!("dataset `{name}` ({}): {e}", file.display()),
                    hint: "the file's simulator metadata is damaged: simulate it again".into(),
                })?,
            )
        }
        None => None,
    })
}

/// The gyro's scale (a rate unit, or pulse counts and their pulse equivalent, arcsec) and its
/// reference rate (deg/h), from `[gyro]`, checked against what the file's simulator metadata
/// (`meta_unit`) or the simulator spec says (`source` names which, for messages).
fn gyro_calibration(
    g: &crate::spec::GyroSignal,
    name: &str,
    meta_unit: Option<driftfuse_features::RateUnit>,
    sim_spec: Option<&driftfuse_sim::DatasetSpec>,
    source: &str,
) -> Result<(driftfuse_features::GyroScale, Option<f64>, f64), PipelineError> {
    let (scale, pulse_equivalent_arcsec) = match g.unit {
        Some(unit) => {
            if let Some(mu) = meta_unit {
                if mu != unit {
                    return Err(PipelineError::Data {
                        what: format!("gyro.unit = \"{}\" but dataset `{name}` logs the gyro in {mu} ({source})", unit.as_str()),
                        hint: format!("set gyro.unit = \"{mu}\""),
                    });
                }
            } else if sim_spec.is_some() {
                return Err(PipelineError::Data {
                    what: format!("gyro.unit = \"{}\" but dataset `{name}` logs the gyro as pulse counts ({source})", unit.as_str()),
                    hint: "remove gyro.unit (pulses are scaled by the pulse equivalent), or simulate with gyro = \"imu\"".into(),
                });
            }
            (driftfuse_features::GyroScale::Rate { unit }, None)
        }
        None => {
            if let Some(mu) = meta_unit {
                return Err(PipelineError::Data {
                    what: format!("dataset `{name}` logs the gyro as a rate in {mu} ({source}), but [gyro] has no unit"),
                    hint: format!("add gyro.unit = \"{mu}\" and the rate's topic and field"),
                });
            }
            let spec_q = sim_spec.as_ref().map(|s| s.noise.pulse_equivalent_arcsec);
            let q = match (g.pulse_equivalent_arcsec, spec_q) {
                (Some(q), Some(sq)) if (q - sq).abs() > 1e-9 * sq.abs() => {
                    return Err(PipelineError::Data {
                        what: format!("gyro.pulse_equivalent_arcsec = {q} contradicts dataset `{name}`'s {source} ({sq} arcsec)"),
                        hint: "remove the key (it is read from there) or fix it".into(),
                    })
                }
                (Some(q), _) => q,
                (None, Some(sq)) => sq,
                (None, None) => {
                    return Err(PipelineError::Data {
                        what: format!("dataset `{name}` is a file without driftfuse.sim metadata and [gyro] gives no pulse_equivalent_arcsec"),
                        hint: "add gyro.pulse_equivalent_arcsec (the angle of one pulse, arcsec), or gyro.unit for a gyro logged as a rate".into(),
                    })
                }
            };
            let pe = driftfuse_core::units::PulseEquivalent::from_arcsec(q).map_err(|e| {
                PipelineError::Data {
                    what: format!("dataset `{name}`: {e}"),
                    hint: "fix gyro.pulse_equivalent_arcsec (the angle of one pulse, arcsec)"
                        .into(),
                }
            })?;
            (driftfuse_features::GyroScale::pulses(pe), Some(q))
        }
    };
    let spec_ref = sim_spec
        .as_ref()
        .map(|s| driftfuse_sim::reference_rate_dph(&s.site));
    let from_lat = g
        .latitude_deg
        .map(|l| driftfuse_sim::EARTH_RATE_DPH * l.to_radians().sin());
    let reference_rate_dph = match (g.reference_rate_dph.or(from_lat), spec_ref) {
        (Some(r), Some(sr)) if (r - sr).abs() > 1e-6 * sr.abs().max(1e-3) => {
            return Err(PipelineError::Data {
                what: format!("the gyro reference rate {r} deg/h contradicts dataset `{name}`'s simulated site ({sr} deg/h, {source})"),
                hint: "remove gyro.reference_rate_dph / latitude_deg (they are read from there) or fix them".into(),
            })
        }
        (Some(r), _) => r,
        (None, Some(sr)) => sr,
        (None, None) => {
            return Err(PipelineError::Data {
                what: format!("dataset `{name}` is a file without driftfuse.sim metadata and [gyro] gives no reference rate"),
                hint: "add gyro.reference_rate_dph, or gyro.latitude_deg for a vertical sensitive axis".into(),
            })
        }
    };
    Ok((scale, pulse_equivalent_arcsec, reference_rate_dph))
}

/// Names, on an evaluation and each of its rows, the damaged datasets it was trained or
/// tested on.
fn note_damage(
    e: &mut Evaluation,
    pl: &Plan,
    sources: &BTreeMap<String, SegmentSource>,
    infos: &[DatasetInfo],
) {
    let mut notes: Vec<String> = Vec::new();
    for label in pl.train.iter().chain(std::iter::once(&pl.test)) {
        let note = sources
            .get(label)
            .and_then(|(d, _)| infos.iter().find(|i| &i.name == d))
            .and_then(|i| i.damage.clone());
        if let Some(n) = note {
            if !notes.contains(&n) {
                notes.push(n);
            }
        }
    }
    if !notes.is_empty() {
        for r in e.rows.iter_mut() {
            r.flags.push("damaged_input".into());
        }
    }
    e.damaged_inputs = notes;
}

/// One dataset's signals as read, the damage note and the channels' `unit` metadata.
struct Ingested {
    frames: Vec<(String, DataFrame)>,
    damage: Option<String>,
    units: BTreeMap<String, String>,
}

/// Reads one dataset's signals (a table or an MCAP file).
fn ingest_one(
    p: &Pipeline,
    info: &DatasetInfo,
    specs: &[SignalSpec],
    decoders: &DecoderRegistry,
    cache: Option<&SignalCache>,
) -> Result<Ingested, PipelineError> {
    if driftfuse_table::is_table_path(&info.file) {
        let settings = p.spec.datasets[&info.name].table.as_ref();
        return Ok(Ingested {
            frames: read_table_signals(info, settings, specs)?,
            damage: None,
            units: BTreeMap::new(),
        });
    }
    if driftfuse_rosbag2::is_bag_path(&info.file) {
        return Ok(Ingested {
            frames: read_bag_signals(p, info, specs, decoders)?,
            damage: None,
            units: BTreeMap::new(),
        });
    }
    let read = match cache {
        Some(c) => c
            .read_signals(&info.file, specs, &ReadOptions::default(), decoders)
            .map(|(set, _)| set),
        None => read_signals_with(&info.file, specs, &ReadOptions::default(), decoders),
    };
    let set = read.map_err(|source| PipelineError::Ingest {
        dataset: info.name.clone(),
        path: info.file.clone(),
        source: Box::new(source),
    })?;
    let damage = match &set.damage {
        Some(d) => Some(damage_note(p, info, d, &set)?),
        None => None,
    };
    // The channels' `unit` metadata, for model.json (cheap: the summary, no messages).
    let mut units = BTreeMap::new();
    if let Ok(channels) = driftfuse_mcap::read_channels(&info.file) {
        for s in specs {
            if let Some(u) = channels
                .iter()
                .find(|c| c.topic == s.topic)
                .and_then(|c| c.metadata.get("unit"))
            {
                units.insert(s.name.clone(), u.clone());
            }
        }
    }
    Ok(Ingested {
        frames: set
            .signals
            .iter()
            .map(|s| (s.spec.name.clone(), s.frame.clone()))
            .collect(),
        damage,
        units,
    })
}

/// What a damaged dataset lost, in words, when the pipeline opted in to its readable part;
/// the error that says how to opt in otherwise.
fn damage_note(
    p: &Pipeline,
    info: &DatasetInfo,
    d: &driftfuse_mcap::Damage,
    set: &driftfuse_mcap::SignalSet,
) -> Result<String, PipelineError> {
    if p.spec.datasets[&info.name].damaged != crate::spec::DamagedPolicy::UseReadable {
        return Err(PipelineError::Data {
            what: format!(
                "dataset `{}`: {} is damaged ({d})",
                info.name,
                info.file.display()
            ),
            hint: format!("to use the readable part, add damaged = \"use_readable\" to [datasets.{}] (every evaluation that uses it then says what was lost); or repair the file (driftfuse inspect shows the damage)", info.name),
        });
    }
    // The gyro (its first axis, for a multi-axis gyro).
    let gyro = set
        .signals
        .iter()
        .find(|s| driftfuse_runfile::split_axis(&s.spec.name).0 == GYRO);
    let gyro_end = gyro.and_then(|s| s.frame.column(TIME_COLUMN).ok()?.i64().ok()?.last());
    let gyro_start = gyro.and_then(|s| s.frame.column(TIME_COLUMN).ok()?.i64().ok()?.first());
    let span = match (gyro_start, gyro_end) {
        (Some(a), Some(b)) => format!(
            "the gyro is readable for {:.2} h from its first sample; what followed is lost",
            (b - a) as f64 / 3.6e12
        ),
        _ => "no gyro sample is readable".into(),
    };
    let lost = d
        .messages_lost
        .map_or(String::new(), |m| format!(", {m} messages lost"));
    Ok(format!(
        "`{}` is damaged at byte {} ({}): {} messages read{lost}, {} chunk(s) and {} bytes unread; {span}",
        info.name, d.offset, d.reason, d.messages_read, d.chunks_lost, d.bytes_unread
    ))
}

/// The signals of a ROS 2 bag dataset, its custom definitions under the dataset's `msg_paths`.
fn read_bag_signals(
    p: &Pipeline,
    info: &DatasetInfo,
    specs: &[SignalSpec],
    decoders: &DecoderRegistry,
) -> Result<Vec<(String, DataFrame)>, PipelineError> {
    let msg_paths: Vec<PathBuf> = p.spec.datasets[&info.name]
        .msg_paths
        .iter()
        .map(|d| p.resolve(d))
        .collect();
    let bag_err = |source| PipelineError::Bag {
        dataset: info.name.clone(),
        source: Box::new(source),
    };
    let bag = driftfuse_rosbag2::Bag::open(&info.file, &msg_paths).map_err(bag_err)?;
    let set = driftfuse_rosbag2::read_signals(&bag, specs, decoders).map_err(bag_err)?;
    Ok(set
        .signals
        .into_iter()
        .map(|s| (s.spec.name, s.frame))
        .collect())
}

/// The signals of a table dataset: each spec's field a column of the table, read as the
/// table's topic; frames as the MCAP ingest makes them (`t_ns`, `value`).
fn read_table_signals(
    info: &DatasetInfo,
    settings: Option<&crate::spec::TableSettings>,
    specs: &[SignalSpec],
) -> Result<Vec<(String, DataFrame)>, PipelineError> {
    let Some(settings) = settings else {
        return Err(PipelineError::Data {
            what: format!(
                "dataset `{}` is the table {}, but the pipeline gives no [datasets.{}.table]",
                info.name,
                info.file.display(),
                info.name
            ),
            hint: "add [datasets.NAME.table] with time = \"COLUMN\" (a --dataset override keeps the replaced dataset's table settings)".into(),
        });
    };
    if let Some(s) = specs.iter().find(|s| s.topic != settings.topic) {
        return Err(PipelineError::Data {
            what: format!(
                "signal `{}` reads topic `{}`, but dataset `{}` is a table whose columns are fields of `{}`",
                s.name, s.topic, info.name, settings.topic
            ),
            hint: format!("set that signal's topic = \"{}\" (or the table's topic)", settings.topic),
        });
    }
    let wanted: Vec<&str> = specs.iter().map(|s| s.field.as_str()).collect();
    let table = driftfuse_table::read_table(&info.file, &settings.options(), &wanted).map_err(
        |source| PipelineError::Table {
            dataset: info.name.clone(),
            source: Box::new(source),
        },
    )?;
    let mut out = Vec::with_capacity(specs.len());
    for (spec, col) in specs.iter().zip(table.columns) {
        let rows = col.t_ns.len();
        let mut tc = polars::prelude::Column::new(TIME_COLUMN.into(), col.t_ns);
        tc.set_sorted_flag(polars::series::IsSorted::Ascending);
        let vc = polars::prelude::Column::new(driftfuse_features::VALUE_COLUMN.into(), col.values);
        let frame = DataFrame::new(rows, vec![tc, vc]).map_err(|e| PipelineError::Data {
            what: format!("dataset `{}` column `{}`: {e}", info.name, spec.field),
            hint: "this is a bug in the runner".into(),
        })?;
        out.push((spec.name.clone(), frame));
    }
    Ok(out)
}

fn split_frame(
    frame: &DataFrame,
    at_ns: i64,
    before: bool,
) -> Result<DataFrame, polars::error::PolarsError> {
    let t = frame.column(TIME_COLUMN)?.i64()?;
    let mask: polars::prelude::BooleanChunked = t
        .iter()
        .map(|v| v.map(|v| if before { v < at_ns } else { v >= at_ns }))
        .collect();
    frame.filter(&mask)
}

fn frame_span(frames: &[(String, DataFrame)]) -> Option<(i64, i64)> {
    let mut lo = i64::MAX;
    let mut hi = i64::MIN;
    for (_, f) in frames {
        if let Ok(c) = f.column(TIME_COLUMN).and_then(|c| c.i64().cloned()) {
            if let (Some(a), Some(b)) = (c.first(), c.last()) {
                lo = lo.min(a);
                hi = hi.max(b);
            }
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// One evaluation before it runs.
struct Plan {
    /// Index of the protocol in the pipeline (evaluations of one protocol are pooled).
    group: usize,
    protocol: &'static str,
    train: Vec<String>,
    test: String,
    segment: &'static str,
    tests: String,
}

/// Runs the pipeline. `progress` receives stages (the CLI draws them on a TTY).
pub fn run(
    p: &Pipeline,
    opts: &RunOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<RunOutcome, PipelineError> {
    let mut timings: Vec<(String, f64)> = Vec::new();
    let mut clock = Instant::now();
    // A stage met again (once per gyro axis) adds to its first entry.
    let mut lap = |what: &str, timings: &mut Vec<(String, f64)>| {
        let dt = clock.elapsed().as_secs_f64();
        match timings.iter_mut().find(|(w, _)| w == what) {
            Some((_, t)) => *t += dt,
            None => timings.push((what.to_string(), dt)),
        }
        clock = Instant::now();
    };
    check_overrides(p, opts)?;
    let used = used_datasets(p);
    simulate_side_by_side(p, &used, opts, progress)?;
    let mut infos = Vec::new();
    for d in &used {
        infos.push(resolve_dataset(p, d, opts, progress)?);
    }
    lap("datasets", &mut timings);
    let frames = ingest_all(p, &mut infos, opts, progress)?;
    lap("ingest", &mut timings);
    let derive_opts = p.derive_options();
    let order = p.model_order();
    let mut fits = BTreeMap::new();
    let mut evaluations = Vec::new();
    let mut tables = Vec::new();
    let mut pooled_rows = Vec::new();
    // Each gyro axis is a run of its own through the same stages (one pass without axes).
    for (axis, _) in p.spec.gyro.axis_fields() {
        let axis = axis.as_deref();
        let frames = frames_for_axis(&frames, axis);
        let (plans, seg_sources) = expand_protocols(p, &frames, &infos, axis)?;
        let segments = resample_segments(p, &seg_sources, &frames, &mut infos, progress)?;
        lap("resample", &mut timings);
        let mut axis_fits = fit_all(p, &plans, &segments, &order, &derive_opts, progress)?;
        lap("fit", &mut timings);
        let first = evaluations.len();
        for pl in &plans {
            progress(Stage::Step(format!(
                "evaluating {} on {}",
                pl.protocol, pl.test
            )));
            let seg = &segments[&pl.test];
            let models = axis_fits.entry(pl.train.join("+")).or_default();
            let (mut e, tb) =
                evaluate(p, pl, evaluations.len(), seg, models, &order, &derive_opts)?;
            note_damage(&mut e, pl, &seg_sources, &infos);
            e.axis = axis.map(str::to_string);
            evaluations.push(e);
            tables.push(tb);
        }
        lap("evaluate", &mut timings);
        pooled_rows.extend(pooled(p, &plans, &evaluations[first..], &tables[first..])?);
        fits.extend(axis_fits);
    }
    let (models_report, models_out) = model_summaries(p, &fits);
    let rank_by = p
        .spec
        .evaluation
        .effective_rank_by(p.spec.truth.is_some())
        .name();
    let report = RunReport {
        format: driftfuse_report::REPORT_FORMAT.into(),
        format_version: driftfuse_report::REPORT_FORMAT_VERSION,
        pipeline: p.spec.name.clone(),
        description: p.spec.description.clone(),
        rank_by: rank_by.into(),
        method_notes: method_notes(p),
        pooled: pooled_rows,
        evaluations,
        models: models_report,
    };
    Ok(RunOutcome {
        report,
        models: models_out,
        tables,
        datasets: infos,
        timings_s: timings,
    })
}

/// Every `--dataset` override names a dataset the pipeline declares.
fn check_overrides(p: &Pipeline, opts: &RunOptions) -> Result<(), PipelineError> {
    for name in opts.dataset_overrides.keys() {
        if !p.spec.datasets.contains_key(name) {
            let names: Vec<&str> = p.spec.datasets.keys().map(String::as_str).collect();
            return Err(PipelineError::Data {
                what: format!("--dataset names `{name}`, which the pipeline does not declare"),
                hint: match crate::did_you_mean(name, names.iter().copied()) {
                    Some(m) => format!("did you mean `{m}`?"),
                    None => format!("datasets: {}", names.join(", ")),
                },
            });
        }
    }
    Ok(())
}

/// Each dataset's files read into one frame per channel (gyro, signals, truth). The files are
/// read side by side (each reader is one thread); results are applied in dataset order, so
/// the first error reported is the first dataset's. Damage and channel units go into `infos`.
fn ingest_all(
    p: &Pipeline,
    infos: &mut [DatasetInfo],
    opts: &RunOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<BTreeMap<String, Vec<(String, DataFrame)>>, PipelineError> {
    let cache = opts.signal_cache.as_ref().map(SignalCache::new);
    // One gyro signal per axis: `gyro`, or `gyro@x`, `gyro@y`, ... (see frames_for_axis).
    let mut specs: Vec<SignalSpec> = p
        .spec
        .gyro
        .axis_fields()
        .iter()
        .map(|(axis, field)| {
            let name = driftfuse_runfile::with_axis(GYRO, axis.as_deref());
            SignalSpec::new(&name, &p.spec.gyro.topic, field)
        })
        .collect();
    for (n, s) in &p.spec.signals {
        specs.push(SignalSpec::new(n, &s.topic, &s.field));
    }
    if let Some(t) = &p.spec.truth {
        specs.push(SignalSpec::new("truth", &t.topic, &t.field));
    }
    progress(Stage::Step(format!(
        "reading {}",
        infos
            .iter()
            .map(|i| i.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    )));
    let read: Vec<Result<Ingested, PipelineError>> = {
        use rayon::prelude::*;
        infos
            .par_iter()
            .map(|info| ingest_one(p, info, &specs, &opts.decoders, cache.as_ref()))
            .collect()
    };
    let mut frames = BTreeMap::new();
    for (info, r) in infos.iter_mut().zip(read) {
        let got = r?;
        if got.damage.is_some() {
            info.damage = got.damage;
        }
        info.channel_units.extend(got.units);
        frames.insert(info.name.clone(), got.frames);
    }
    Ok(frames)
}

/// The name of the gyro signal every stage reads (`gyro@AXIS` per axis as ingested).
const GYRO: &str = "gyro";

/// The frames one axis's run reads: that axis's gyro as `gyro`, the other axes' left out;
/// everything for a one-axis run.
fn frames_for_axis(
    frames: &BTreeMap<String, Vec<(String, DataFrame)>>,
    axis: Option<&str>,
) -> BTreeMap<String, Vec<(String, DataFrame)>> {
    let pick = |(name, f): &(String, DataFrame)| match driftfuse_runfile::split_axis(name) {
        (GYRO, Some(a)) if Some(a) == axis => Some((GYRO.to_string(), f.clone())),
        (GYRO, Some(_)) => None,
        _ => Some((name.clone(), f.clone())),
    };
    frames
        .iter()
        .map(|(d, signals)| (d.clone(), signals.iter().filter_map(pick).collect()))
        .collect()
}

/// The evaluation protocols expanded into plans (a training set, a test segment) and the
/// segments they name (a whole dataset, or one side of a chronological split). A new protocol
/// is one arm here.
fn expand_protocols(
    p: &Pipeline,
    frames: &BTreeMap<String, Vec<(String, DataFrame)>>,
    infos: &[DatasetInfo],
    axis: Option<&str>,
) -> Result<(Vec<Plan>, BTreeMap<String, SegmentSource>), PipelineError> {
    let mut plans: Vec<Plan> = Vec::new();
    let mut seg_sources: BTreeMap<String, SegmentSource> = BTreeMap::new();
    // A segment's label: the dataset (or its split side), `@axis` for one axis of several.
    let label = |l: String| driftfuse_runfile::with_axis(&l, axis);
    let whole = |d: &String, s: &mut BTreeMap<String, SegmentSource>| {
        let l = label(d.clone());
        s.entry(l.clone()).or_insert((d.clone(), None));
        l
    };
    for (group, pr) in p.spec.evaluation.protocols.iter().enumerate() {
        let plan = |train: Vec<String>, test: String, segment: &'static str, tests: String| Plan {
            group,
            protocol: pr.name(),
            train,
            test,
            segment,
            tests,
        };
        match pr {
            ProtocolSpec::InSample { datasets } => {
                for d in datasets {
                    let l = whole(d, &mut seg_sources);
                    plans.push(plan(vec![l.clone()], l, "train", "the training rows themselves (in-sample: flatters, as the fit absorbs noise)".into()));
                }
            }
            ProtocolSpec::Chronological {
                dataset,
                train_fraction,
            } => {
                let (lo, hi) = frame_span(&frames[dataset]).ok_or_else(|| PipelineError::Data {
                    what: format!("dataset `{dataset}` has no samples"),
                    hint: "check the topics in [gyro] and [signals]".into(),
                })?;
                let at = lo + ((hi - lo) as f64 * train_fraction) as i64;
                let a = label(format!("{dataset}[..{train_fraction}]"));
                let b = label(format!("{dataset}[{train_fraction}..]"));
                seg_sources.insert(a.clone(), (dataset.clone(), Some((at, true))));
                seg_sources.insert(b.clone(), (dataset.clone(), Some((at, false))));
                plans.push(plan(vec![a], b, "test", "the later part of the same run (same unit, same turn-on; the temperature envelope may differ)".into()));
            }
            ProtocolSpec::CrossDataset { train, test } => {
                let tr: Vec<String> = train.iter().map(|d| whole(d, &mut seg_sources)).collect();
                for d in test {
                    let l = whole(d, &mut seg_sources);
                    let tests = unit_relation(infos, &seg_sources, &tr, &l);
                    plans.push(plan(tr.clone(), l, "test", tests));
                }
            }
            ProtocolSpec::LeaveOneDatasetOut { datasets } => {
                for d in datasets {
                    let l = whole(d, &mut seg_sources);
                    let tr: Vec<String> = datasets
                        .iter()
                        .filter(|x| *x != d)
                        .map(|x| whole(x, &mut seg_sources))
                        .collect();
                    let tests = unit_relation(infos, &seg_sources, &tr, &l);
                    plans.push(plan(tr, l, "test", tests));
                }
            }
        }
    }
    Ok((plans, seg_sources))
}

/// Each segment resampled onto the fit grid and the evaluation grid; the signals' sample
/// intervals seen there go into `infos`.
fn resample_segments(
    p: &Pipeline,
    seg_sources: &BTreeMap<String, SegmentSource>,
    frames: &BTreeMap<String, Vec<(String, DataFrame)>>,
    infos: &mut [DatasetInfo],
    progress: &mut dyn FnMut(Stage),
) -> Result<BTreeMap<String, Segment>, PipelineError> {
    let grid = &p.spec.grid;
    let mut segments: BTreeMap<String, Segment> = BTreeMap::new();
    for (label, (dataset, split)) in seg_sources {
        progress(Stage::Step(format!("resampling {label}")));
        let info = infos
            .iter_mut()
            .find(|i| &i.name == dataset)
            .ok_or_else(|| PipelineError::Data {
                what: format!("dataset `{dataset}` was not read"),
                hint: "this is a bug in the runner".into(),
            })?;
        let mut fr = frames[dataset].clone();
        if let Some((at, before)) = split {
            for (_, f) in fr.iter_mut() {
                *f = split_frame(f, *at, *before).map_err(|e| PipelineError::Data {
                    what: format!("splitting `{dataset}`: {e}"),
                    hint: "this is a bug in the runner".into(),
                })?;
            }
        }
        let gyro = GyroSpec {
            signal: GYRO.into(),
            scale: info.scale,
            reference_rate_dph: info.reference_rate_dph,
        };
        let rs = |period: TimeSpan| ResampleSpec {
            period,
            coverage_min_fraction: grid.coverage_min_fraction,
            max_gap: grid.max_gap,
            fill: grid.fill,
            gyro: gyro.clone(),
        };
        let fit =
            resample(&fr, &rs(grid.fit)).map_err(feat_err(label, "resampling the fit grid"))?;
        let eval = resample(&fr, &rs(grid.evaluation))
            .map_err(feat_err(label, "resampling the evaluation grid"))?;
        for (name, g) in &eval.gap_report.per_signal {
            info.sample_interval_ns
                .entry(name.clone())
                .or_insert(g.sample_interval_ns);
        }
        segments.insert(
            label.clone(),
            Segment {
                label: label.clone(),
                fit,
                eval,
            },
        );
    }
    Ok(segments)
}

/// Every model fitted on every training set the plans name, keyed `train+sets`.
fn fit_all(
    p: &Pipeline,
    plans: &[Plan],
    segments: &BTreeMap<String, Segment>,
    order: &[String],
    derive_opts: &driftfuse_features::DeriveOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<BTreeMap<String, TrainingSetFit>, PipelineError> {
    let mut fits = BTreeMap::new();
    for pl in plans {
        let key = pl.train.join("+");
        if fits.contains_key(&key) {
            continue;
        }
        progress(Stage::Step(format!("fitting on {key}")));
        let fitted = fit_training_set(p, segments, &pl.train, order, derive_opts, progress)?;
        fits.insert(key, fitted);
    }
    Ok(fits)
}

/// report.json's model summaries and model.json's models, per training set.
#[allow(clippy::type_complexity)]
fn model_summaries(
    p: &Pipeline,
    fits: &BTreeMap<String, TrainingSetFit>,
) -> (
    BTreeMap<String, BTreeMap<String, ModelSummary>>,
    BTreeMap<String, BTreeMap<String, (Vec<String>, FittedModel)>>,
) {
    let mut models_report = BTreeMap::new();
    let mut models_out = BTreeMap::new();
    for (key, fit) in fits {
        let mut rep = BTreeMap::new();
        let mut out = BTreeMap::new();
        for (name, tr) in &fit.done {
            let d = tr.model.describe();
            rep.insert(
                name.clone(),
                ModelSummary {
                    role: p.models[name].role().name().into(),
                    kind: d.kind,
                    features: tr.names.clone(),
                    hyperparameters: d.hyperparameters,
                    // JSON has no NaN: a metric that is not finite (r2 of a constant target) is
                    // left out rather than written as null where a number is promised.
                    metrics: d
                        .metrics
                        .into_iter()
                        .filter(|(_, v)| v.is_finite())
                        .collect(),
                    training_rows: tr.y.len(),
                },
            );
            out.insert(name.clone(), (tr.names.clone(), tr.model.clone()));
        }
        models_report.insert(key.clone(), rep);
        models_out.insert(key.clone(), out);
    }
    (models_report, models_out)
}

/// The models of one training set: those fitted, and those that failed with why.
#[derive(Default)]
struct TrainingSetFit {
    done: BTreeMap<String, Trained>,
    /// Model → the error that stopped it (a fit, a feature or a fusion's weights), or the
    /// member whose failure skipped a fusion.
    failed: BTreeMap<String, String>,
}

/// Fits every model of the pipeline on one training set: singles in order, then fusions in
/// dependency order. A model that fails is recorded in `failed` and the run goes on; a fusion
/// with a failed member is skipped with that reason. Only a runner bug is an `Err`.
fn fit_training_set(
    p: &Pipeline,
    segments: &BTreeMap<String, Segment>,
    ts: &[String],
    order: &[String],
    derive_opts: &driftfuse_features::DeriveOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<TrainingSetFit, PipelineError> {
    let key = ts.join("+");
    let mut done: BTreeMap<String, Trained> = BTreeMap::new();
    let mut failed: BTreeMap<String, String> = BTreeMap::new();
    let mut pending: Vec<String> = order.to_vec();
    let mut guard = 0;
    while !pending.is_empty() {
        guard += 1;
        if guard > 10_000 {
            return Err(PipelineError::Data {
                what: "fusion members could not be ordered".into(),
                hint: "check for cycles".into(),
            });
        }
        let name = pending.remove(0);
        let outcome = match &p.models[&name] {
            ModelEntry::Single { features, spec, .. } => {
                progress(Stage::Step(format!("fitting {name} on {key}")));
                fit_single(
                    segments,
                    ts,
                    features,
                    spec,
                    derive_opts,
                    &name,
                    &key,
                    progress,
                )
            }
            ModelEntry::Fusion { members, .. } => {
                if let Some(m) = members.iter().find(|m| failed.contains_key(*m)) {
                    failed.insert(
                        name,
                        format!("skipped: member `{m}` failed on {key} ({})", failed[m]),
                    );
                    continue;
                }
                if members.iter().any(|m| !done.contains_key(m)) {
                    pending.push(name);
                    continue;
                }
                fit_fusion(p, segments, ts, &mut done, derive_opts, &name, &key)
            }
        };
        match outcome {
            Ok(t) => {
                done.insert(name, t);
            }
            Err(e) => {
                failed.insert(name, error_chain(&e));
            }
        }
    }
    Ok(TrainingSetFit { done, failed })
}

/// An error and its sources on one line, for a report row.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        let t = c.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        src = c.source();
    }
    s
}

#[allow(clippy::too_many_arguments)]
fn fit_single(
    segments: &BTreeMap<String, Segment>,
    ts: &[String],
    features: &[FeatureExpr],
    spec: &driftfuse_models::ModelSpec,
    derive_opts: &driftfuse_features::DeriveOptions,
    name: &str,
    key: &str,
    progress: &mut dyn FnMut(Stage),
) -> Result<Trained, PipelineError> {
    let (x, y, t, names) = stacked(segments, ts, features, derive_opts, name)?;
    let model = fit_with_progress(spec, &x, &names, &y, &t, name, key, progress)
        .map_err(model_err(name, format!("fit on {key}")))?;
    Ok(Trained {
        x,
        y,
        t,
        names,
        model,
        oof: BTreeMap::new(),
        oof_excess: BTreeMap::new(),
    })
}

/// Sends a search's progress to the thread that draws it.
struct SearchTicks(std::sync::mpsc::Sender<(usize, usize)>);

impl driftfuse_models::FitObserver for SearchTicks {
    fn search_progress(&self, done: usize, total: usize) {
        // The receiver outlives the fit; a closed channel only loses a tick.
        let _ = self.0.send((done, total));
    }
}

/// Fits `spec` while its search progress reaches `progress` ([`forward_progress`]); the fit's
/// own work runs on the rayon pool as always.
#[allow(clippy::too_many_arguments)]
fn fit_with_progress(
    spec: &driftfuse_models::ModelSpec,
    x: &Array2<f64>,
    names: &[String],
    y: &Array1<f64>,
    t: &[i64],
    name: &str,
    key: &str,
    progress: &mut dyn FnMut(Stage),
) -> Result<FittedModel, driftfuse_models::ModelError> {
    forward_progress(
        |tx| spec.fit_observed(x.view(), names, y.view(), Some(t), &SearchTicks(tx)),
        |(done, total)| {
            progress(Stage::Searching {
                model: name.to_string(),
                training_set: key.to_string(),
                done,
                total,
            })
        },
    )
    .unwrap_or_else(|| {
        Err(driftfuse_models::ModelError::InvalidParam {
            name: name.to_string(),
            value: "fit".into(),
            why: "the fit panicked (a bug: please report it with the pipeline)".into(),
        })
    })
}

/// Runs `work` on a scoped thread with a sender, while this thread hands every message it
/// sends to `on` (which need not be `Send`, as a progress display is not) until the work
/// ends. `None` when the work panicked.
fn forward_progress<M: Send, T: Send>(
    work: impl FnOnce(std::sync::mpsc::Sender<M>) -> T + Send,
    mut on: impl FnMut(M),
) -> Option<T> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::scope(|scope| {
        let handle = scope.spawn(move || work(tx));
        for m in rx {
            on(m);
        }
        handle.join().ok()
    })
}

/// A fusion's weights from its members' out-of-fold predictions (computed once per member and
/// fold layout, kept in `done` for the next fusion over the same member).
fn fit_fusion(
    p: &Pipeline,
    segments: &BTreeMap<String, Segment>,
    ts: &[String],
    done: &mut BTreeMap<String, Trained>,
    derive_opts: &driftfuse_features::DeriveOptions,
    name: &str,
    key: &str,
) -> Result<Trained, PipelineError> {
    let ModelEntry::Fusion {
        members,
        rule,
        stacker,
        cv,
        gate,
        ..
    } = &p.models[name]
    else {
        return Err(PipelineError::Data {
            what: format!("`{name}` is not a fusion"),
            hint: "this is a bug in the runner".into(),
        });
    };
    let ck = cv_key(cv);
    member_oof(done, members, cv, &ck, !gate.is_off(), key)?;
    let (common, oof, oof_excess, y) = oof_matrix(done, members, &ck)?;
    let fitted_members: Vec<(String, FittedModel)> = members
        .iter()
        .map(|m| (m.clone(), done[m].model.clone()))
        .collect();
    let fm = fuse(
        fitted_members,
        oof.view(),
        y.view(),
        Some(&common),
        *rule,
        stacker.as_ref(),
        cv,
    )
    .map_err(model_err(name, format!("fusion weights on {key}")))?;
    let member_x: Vec<ndarray::ArrayView2<f64>> =
        members.iter().map(|m| done[m].x.view()).collect();
    let fm = fm
        .with_gate(
            *gate,
            &member_x,
            oof.view(),
            oof_excess.view(),
            y.view(),
            Some(&common),
        )
        .map_err(model_err(name, format!("the extrapolation gate on {key}")))?;
    let model = FittedModel::Fusion(fm);
    let names = model.feature_names().to_vec();
    // The fusion's training matrix (for ranges): the union features on the common rows.
    let feats = p.features_of(name);
    let (x, y2, t2, n2) = stacked(segments, ts, &feats, derive_opts, name)?;
    let idx: Vec<usize> = names
        .iter()
        .filter_map(|n| n2.iter().position(|m| m == n))
        .collect();
    let x = x.select(Axis(1), &idx);
    Ok(Trained {
        x,
        y: y2,
        t: t2,
        names,
        model,
        oof: BTreeMap::new(),
        oof_excess: BTreeMap::new(),
    })
}

/// Each member's out-of-fold predictions (and, for a gated fusion, its out-of-fold range
/// excess) under the folds `cv` (key `ck`), computed once per member and folds.
fn member_oof(
    done: &mut BTreeMap<String, Trained>,
    members: &[String],
    cv: &driftfuse_models::CvSpec,
    ck: &str,
    gated: bool,
    key: &str,
) -> Result<(), PipelineError> {
    for m in members {
        if let Some(d) = done.get_mut(m) {
            if !d.oof.contains_key(ck) {
                let o = out_of_fold(&d.model, d.x.view(), d.y.view(), Some(&d.t), cv)
                    .map_err(model_err(m, format!("out-of-fold predictions on {key}")))?;
                d.oof.insert(ck.to_string(), o);
            }
            if gated && !d.oof_excess.contains_key(ck) {
                let e = driftfuse_models::gate::out_of_fold_excess(d.x.view(), Some(&d.t), cv)
                    .map_err(model_err(m, format!("out-of-fold ranges on {key}")))?;
                d.oof_excess.insert(ck.to_string(), e);
            }
        }
    }
    Ok(())
}

/// A fusion's training rows ([`oof_matrix`]): times, out-of-fold predictions and range
/// excesses (a column per member), target.
type OofRows = (Vec<i64>, Array2<f64>, Array2<f64>, Array1<f64>);

/// The fusion's training rows: the times where every member has a training row, the members'
/// out-of-fold predictions and range excesses there (one column per member) and the target.
fn oof_matrix(
    done: &BTreeMap<String, Trained>,
    members: &[String],
    ck: &str,
) -> Result<OofRows, PipelineError> {
    let mut common: Vec<i64> = done[&members[0]].t.clone();
    for m in &members[1..] {
        let tm = &done[m].t;
        common.retain(|t| tm.binary_search(t).is_ok());
    }
    let mut oof = Array2::zeros((common.len(), members.len()));
    let mut oof_excess = Array2::zeros((common.len(), members.len()));
    let mut y = Array1::zeros(common.len());
    for (j, m) in members.iter().enumerate() {
        let d = &done[m];
        let o = d.oof.get(ck).ok_or_else(|| PipelineError::Data {
            what: format!("no out-of-fold predictions for `{m}`"),
            hint: "this is a bug in the runner".into(),
        })?;
        let e = d.oof_excess.get(ck);
        for (i, t) in common.iter().enumerate() {
            if let Ok(k) = d.t.binary_search(t) {
                oof[[i, j]] = o[k];
                y[i] = d.y[k];
                if let Some(e) = e {
                    oof_excess[[i, j]] = e[k];
                }
            }
        }
    }
    Ok((common, oof, oof_excess, y))
}

/// `num / den` where both are known and `den > 0` (B ratios to raw and to the oracle).
fn ratio(num: Option<f64>, den: Option<f64>) -> Option<f64> {
    match (num, den) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    }
}

/// Pools, per protocol with several held-out segments, each row's Allan curves over them.
fn pooled(
    p: &Pipeline,
    plans: &[Plan],
    evaluations: &[Evaluation],
    tables: &[EvalTables],
) -> Result<Vec<driftfuse_report::Pooled>, PipelineError> {
    let ev = &p.spec.evaluation;
    let fit_opts = ev.allan.fit_options();
    let mut out = Vec::new();
    for group in 0..ev.protocols.len() {
        let idx: Vec<usize> = (0..plans.len())
            .filter(|&i| plans[i].group == group && plans[i].segment == "test")
            .collect();
        if idx.len() < 2 {
            continue;
        }
        let first = &evaluations[idx[0]];
        let mut rows = Vec::new();
        for row in &first.rows {
            let curves: Vec<AllanCurve> = idx
                .iter()
                .filter_map(|&i| {
                    tables[i]
                        .curves
                        .iter()
                        .find(|(n, _)| *n == row.name)
                        .map(|(_, c)| c.clone())
                })
                .collect();
            // A row that failed on one of the runs has nothing to pool.
            if curves.len() < idx.len() {
                continue;
            }
            let pooled = driftfuse_allan::pool_curves_at(&curves, ev.allan.confidence).map_err(
                |source| PipelineError::Allan {
                    row: row.name.clone(),
                    dataset: format!("pooled {}", first.protocol),
                    source: Box::new(source),
                },
            )?;
            let slope = fit_slope_lines(&pooled, RateUnit::DEG_PER_H, &fit_opts);
            rows.push(driftfuse_report::PooledRow {
                name: row.name.clone(),
                kind: row.kind.clone(),
                b_deg_h: slope.b_deg_h,
                b_ci_deg_h: slope.b_ci_deg_h,
                b_tau_s: slope.tau_read_s[2],
                b_edf: slope.b_edf,
                b_improvement: None,
                oracle_ratio: None,
                rank: None,
                flags: if slope.b_at_window_edge {
                    vec!["b_at_window_edge".into()]
                } else {
                    Vec::new()
                },
            });
        }
        let raw_b = rows.first().and_then(|r| r.b_deg_h);
        let oracle_b = rows
            .iter()
            .find(|r| r.kind == "oracle")
            .and_then(|r| r.b_deg_h);
        let ms: Vec<Option<[f64; 2]>> = rows
            .iter()
            .map(|r| r.b_deg_h.map(|b| r.b_ci_deg_h.unwrap_or([b, b])))
            .collect();
        for (r, rank) in rows.iter_mut().zip(tie_ranks(&ms)) {
            r.rank = rank;
            r.b_improvement = ratio(raw_b, r.b_deg_h);
            r.oracle_ratio = ratio(r.b_deg_h, oracle_b);
        }
        out.push(driftfuse_report::Pooled {
            protocol: first.protocol.clone(),
            datasets: idx
                .iter()
                .map(|&i| evaluations[i].dataset.clone())
                .collect(),
            rows,
        });
    }
    Ok(out)
}

fn method_notes(p: &Pipeline) -> Vec<String> {
    let a = &p.spec.evaluation.allan;
    let ev = &p.spec.evaluation;
    let has_truth = p.spec.truth.is_some();
    let rank = ev.effective_rank_by(has_truth);
    let why = match (ev.rank_by, rank) {
        (Some(_), _) => "as the pipeline's `rank_by` says".to_string(),
        (None, RankBy::B) => "the default with a [truth] signal: the paper's verdict".to_string(),
        _ => "the default without a [truth] signal: the flat-bottom B reads τ ≤ T/10, where a thermal drift of hours barely shows, so it cannot tell a compensation that removes the drift from one that does not; the residual against the measured bias can".to_string(),
    };
    let lo = a.fit_tau_min.map(|t| format!("{t} ≤ "));
    let window = match (lo, a.fit_tau_max) {
        (lo, Some(hi)) => format!(
            "{}τ ≤ {hi} (as the pipeline sets it)",
            lo.unwrap_or_default()
        ),
        (Some(lo), None) => format!(
            "{lo}τ ≤ {} T (the low end as the pipeline sets it)",
            a.max_tau_fraction
        ),
        (None, None) => format!("τ ≤ {} T", a.max_tau_fraction),
    };
    let mut notes = vec![format!("Why `{}` ranks: {why}.", rank.name())];
    notes.extend([
        format!("B is the slope-line reading: the minimum of the overlapping Allan deviation over {window} (the IEEE fit's window too), divided by 0.6643; its interval is that point's χ² interval at {:.1} % confidence. It ranks because it reads the curve where bias instability shows; the IEEE fit's B is listed below the table (weighted by each point's spread plus a 5 % model error, and flagged fit_poor where the model cannot describe the curve), but on drifting curves its R and K terms absorb the drift, so it is not comparable across compensations.", a.confidence * 100.0),
        "Every row of an evaluation is judged on the same evaluation-grid rows: those where every model's features (and the truth) are defined; holes are gaps in the Allan analysis, never filled.".into(),
        format!("RMSE is against the true drift where the log has it; `centred` removes the mean error, i.e. the turn-on and mode-hop offsets of a new run that no signal predicts. Intervals: moving-block bootstrap at {:.1} % ({} replicates, blocks of {}, seed {}); none when the record holds fewer than two blocks.", p.spec.evaluation.allan.confidence * 100.0, p.spec.evaluation.bootstrap.replicates, p.spec.evaluation.bootstrap.block, p.spec.evaluation.bootstrap.seed),
        "rank = 1 + the number of rows better beyond both intervals; rows whose intervals overlap share ranks (ties).".into(),
        format!("Flags: `over_fitted` = B below the oracle's (the fit absorbed noise; in-sample only), `extrapolating` = more than {:.0} % of the rows outside some feature's training range, `b_at_window_edge` = the curve still falls at the window's end (B is an upper bound), `damaged_input` = a dataset it was trained or tested on is damaged and only its readable part was used (the evaluation says what was lost), `error` = the model failed to fit or predict, or a fusion over it was skipped: its row carries the error and the run is partial.", p.spec.evaluation.extrapolation_flag_fraction * 100.0),
        format!("The residual is the measured bias (gyro rate minus the reference rate) minus the prediction, averaged over each fit-grid period ({}); its RMSE needs no truth and sees the drift a compensation removes or leaves; `centred` removes its mean. Raw's residual is the bias itself. Intervals: the same moving-block bootstrap as RMSE, in fit-grid periods.", p.spec.grid.fit),
    ]);
    if !a.adev_at.is_empty() {
        notes.push(format!(
            "σ(τ) columns: the overlapping Allan deviation of each row's residual at τ = {}, read log-log between the curve's neighbouring points.",
            a.adev_at.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", ")
        ));
    }
    notes
}

/// The model's features derived on each training segment's fit grid, rows stacked in segment
/// order; timestamps of later segments shifted so they stay increasing with a day's gap.
fn stacked(
    segments: &BTreeMap<String, Segment>,
    ts: &[String],
    features: &[FeatureExpr],
    opts: &driftfuse_features::DeriveOptions,
    model: &str,
) -> Result<Stacked, PipelineError> {
    let names: Vec<String> = features.iter().map(|f| f.name().to_string()).collect();
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    let mut t_all: Vec<i64> = Vec::new();
    // Each segment's shift depends on its grid only (never on which rows a model keeps), so a
    // row has the same shifted time in every model and fusions pair the right rows.
    let mut next_start: Option<i64> = None;
    for label in ts {
        let seg = &segments[label];
        let (g0, g1) = grid_span(&seg.fit);
        let shift = match next_start {
            Some(start) => start.saturating_sub(g0),
            None => 0,
        };
        next_start = Some(g1.saturating_add(shift).saturating_add(86_400_000_000_000));
        let table = derive(&seg.fit, features, opts).map_err(feat_err(
            label,
            format!("deriving model `{model}`'s features on the fit grid"),
        ))?;
        let (x, t) = table
            .to_matrix(&names)
            .map_err(feat_err(label, "feature matrix"))?;
        let y = table.target_dph().map_err(feat_err(label, "target"))?;
        t_all.extend(t.iter().map(|v| v.saturating_add(shift)));
        xs.push(x);
        ys.push(y);
    }
    let views: Vec<_> = xs.iter().map(|a| a.view()).collect();
    let x = ndarray::concatenate(Axis(0), &views).map_err(|e| PipelineError::Data {
        what: format!("stacking training rows: {e}"),
        hint: "this is a bug in the runner".into(),
    })?;
    let yv: Vec<_> = ys.iter().map(|a| a.view()).collect();
    let y = ndarray::concatenate(Axis(0), &yv).map_err(|e| PipelineError::Data {
        what: format!("stacking targets: {e}"),
        hint: "this is a bug in the runner".into(),
    })?;
    Ok((x, y, t_all, names))
}

/// Whether every number of an IEEE fit is finite (JSON cannot hold the others).
fn ieee_finite(c: &driftfuse_allan::Coefficients) -> bool {
    serde_json::to_value(c)
        .ok()
        .and_then(|v| v.as_object().cloned())
        .is_some_and(|o| o.values().all(|v| !v.is_null()))
}

/// First and last bin time of an aligned grid (0, 0 when empty).
fn grid_span(a: &Aligned) -> (i64, i64) {
    let t = a
        .frame
        .column(TIME_COLUMN)
        .ok()
        .and_then(|c| c.i64().ok().cloned());
    match t {
        Some(t) => (t.first().unwrap_or(0), t.last().unwrap_or(0)),
        None => (0, 0),
    }
}

fn column(frame: &DataFrame, name: &str) -> Option<Vec<f64>> {
    let c = frame.column(name).ok()?;
    Some(
        c.f64()
            .ok()?
            .iter()
            .map(|v| v.unwrap_or(f64::NAN))
            .collect(),
    )
}

/// RMSE and centred RMSE of `err` with moving-block bootstrap intervals (central `conf`).
fn rmse_with_ci(err: &[f64], block: usize, reps: usize, seed: u64, conf: f64) -> RmseStats {
    let n = err.len();
    let stats = |sum: f64, sum2: f64, k: f64| {
        let m = sum / k;
        let ms = sum2 / k;
        (ms.sqrt(), (ms - m * m).max(0.0).sqrt())
    };
    let (s, s2) = err.iter().fold((0.0, 0.0), |(a, b), e| (a + e, b + e * e));
    let (r, rc) = stats(s, s2, n as f64);
    if reps == 0 || n < 2 {
        return (r, rc, None, None);
    }
    // Fewer than two blocks: resampling blocks says nothing about the spread.
    if n < 2 * block.max(1) {
        return (r, rc, None, None);
    }
    let block = block.max(1);
    // Prefix sums for O(1) block sums.
    let mut p1 = vec![0.0; n + 1];
    let mut p2 = vec![0.0; n + 1];
    for i in 0..n {
        p1[i + 1] = p1[i] + err[i];
        p2[i + 1] = p2[i] + err[i] * err[i];
    }
    let blocks = n.div_ceil(block);
    let starts = (n - block + 1) as u64;
    let mut rng = driftfuse_core::rng::SplitMix64::new(seed);
    let mut rs = Vec::with_capacity(reps);
    let mut rcs = Vec::with_capacity(reps);
    for _ in 0..reps {
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..blocks {
            let st = (rng.next_u64() % starts) as usize;
            a += p1[st + block] - p1[st];
            b += p2[st + block] - p2[st];
        }
        let (x, y) = stats(a, b, (blocks * block) as f64);
        rs.push(x);
        rcs.push(y);
    }
    let q = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let lo = ((1.0 - conf) / 2.0 * (v.len() - 1) as f64).round() as usize;
        let hi = ((1.0 + conf) / 2.0 * (v.len() - 1) as f64).round() as usize;
        [v[lo], v[hi.min(v.len() - 1)]]
    };
    (r, rc, Some(q(&mut rs)), Some(q(&mut rcs)))
}

/// The model's predictions on the test segment's evaluation grid (NaN where its features are
/// undefined) and its feature table there. A fusion whose members were predicted already
/// (`earlier`, with the same fitted models) combines their predictions instead of predicting
/// through every member again: the same bits, a fraction of the time.
#[allow(clippy::too_many_arguments)]
fn predict_on_grid(
    p: &Pipeline,
    seg: &Segment,
    name: &str,
    tr: &Trained,
    grid_t: &[i64],
    opts: &driftfuse_features::DeriveOptions,
    earlier: &[Predictions],
    done: &BTreeMap<String, Trained>,
) -> Result<(Vec<f64>, FeatureTable), PipelineError> {
    let feats = p.features_of(name);
    let table = derive(&seg.eval, &feats, opts).map_err(feat_err(
        &seg.label,
        format!("deriving model `{name}`'s features on the evaluation grid"),
    ))?;
    if let Some(full) = combine_members(&tr.model, grid_t, earlier, done, &table)
        .map_err(model_err(name, format!("combine on {}", seg.label)))?
    {
        return Ok((full, table));
    }
    let (x, t) = table
        .to_matrix(tr.model.feature_names())
        .map_err(feat_err(&seg.label, "feature matrix"))?;
    let y = tr
        .model
        .predict(x.view())
        .map_err(model_err(name, format!("predict on {}", seg.label)))?;
    let mut full = vec![f64::NAN; grid_t.len()];
    for (k, tk) in t.iter().enumerate() {
        if let Ok(i) = grid_t.binary_search(tk) {
            full[i] = y[k];
        }
    }
    Ok((full, table))
}

/// A model's features on the evaluated rows of the grid (columns `tr.names`), for the
/// figures read from them: the gated weights and the shares outside the training ranges.
fn evaluated_features(
    tr: &Trained,
    table: &FeatureTable,
    g: &EvalGrid,
    label: &str,
) -> Result<Array2<f64>, PipelineError> {
    let (x, t) = table
        .to_matrix(&tr.names)
        .map_err(feat_err(label, "feature matrix"))?;
    let rows: Vec<usize> = t
        .iter()
        .enumerate()
        .filter(|(_, tk)| g.t_ns.binary_search(tk).is_ok_and(|i| g.mask[i]))
        .map(|(k, _)| k)
        .collect();
    Ok(x.select(Axis(0), &rows))
}

/// A fusion's weights for its evaluation row: the fixed ones, or for a gated fusion the mean
/// of its per-row weights over the evaluated rows `xe` (`true`); `None` for a model that is no
/// fusion.
fn fusion_weights(
    name: &str,
    tr: &Trained,
    xe: Option<&Array2<f64>>,
) -> Result<(Option<BTreeMap<String, f64>>, bool), PipelineError> {
    let FittedModel::Fusion(f) = &tr.model else {
        return Ok((None, false));
    };
    let (Some(_), Some(xe)) = (f.gate(), xe) else {
        return Ok((Some(f.weights().into_iter().collect()), false));
    };
    let rw = f
        .row_weights(xe.view())
        .map_err(model_err(name, "the gated weights"))?;
    let count = rw.nrows().max(1) as f64;
    let means = f
        .members()
        .iter()
        .zip(rw.axis_iter(Axis(1)))
        .map(|(m, col)| (m.name.clone(), col.iter().sum::<f64>() / count))
        .collect();
    Ok((Some(means), true))
}

/// A fusion's grid predictions from its members' (`None` when `model` is no fusion, or a member
/// was not predicted here or is not the model the pipeline fitted under its name). A fusion is
/// defined where all of its members are, as its union of features is; a gated one reads its
/// features from `table` (its own feature table on this grid).
fn combine_members(
    model: &FittedModel,
    grid_t: &[i64],
    earlier: &[Predictions],
    done: &BTreeMap<String, Trained>,
    table: &FeatureTable,
) -> Result<Option<Vec<f64>>, driftfuse_models::ModelError> {
    let FittedModel::Fusion(f) = model else {
        return Ok(None);
    };
    let mut cols: Vec<&Vec<f64>> = Vec::with_capacity(f.members().len());
    for m in f.members() {
        let same = done.get(&m.name).is_some_and(|d| d.model == m.model);
        match earlier.iter().find(|(n, _, _)| *n == m.name) {
            Some((_, v, _)) if same => cols.push(v),
            _ => return Ok(None),
        }
    }
    let (rows, y) = if f.gate().is_some() {
        // The gated weights depend on the features: the rows where they are all defined.
        let Ok((x, t)) = table.to_matrix(f.feature_names()) else {
            return Ok(None);
        };
        let mut rows = Vec::with_capacity(t.len());
        for tk in &t {
            match grid_t.binary_search(tk) {
                Ok(i) if cols.iter().all(|c| c[i].is_finite()) => rows.push(i),
                _ => return Ok(None),
            }
        }
        let mp = Array2::from_shape_fn((rows.len(), cols.len()), |(k, j)| cols[j][rows[k]]);
        let y = f.combine_at(x.view(), mp.view())?;
        (rows, y)
    } else {
        let rows: Vec<usize> = (0..grid_t.len())
            .filter(|&i| cols.iter().all(|c| c[i].is_finite()))
            .collect();
        let mp = Array2::from_shape_fn((rows.len(), cols.len()), |(k, j)| cols[j][rows[k]]);
        let y = f.combine(mp.view())?;
        (rows, y)
    };
    let mut full = vec![f64::NAN; grid_t.len()];
    for (k, &i) in rows.iter().enumerate() {
        full[i] = y[k];
    }
    Ok(Some(full))
}

/// Means of `v` (at increasing times `t`, on a grid of `period_ns`) over consecutive windows
/// of `window_ns` from `t0`: the fit grid's periods. A window keeps its mean only when at
/// least half of the rows it could hold are there, so a gap's edge does not weigh as much as a
/// full period. With `window_ns <= period_ns` every row is its own window.
fn period_means(t: &[i64], v: &[f64], t0: i64, window_ns: i64, period_ns: i64) -> Vec<f64> {
    let per_window = (window_ns / period_ns.max(1)).max(1) as usize;
    let need = per_window.div_ceil(2);
    let mut out = Vec::new();
    let mut current: Option<i64> = None;
    let (mut sum, mut count) = (0.0, 0usize);
    for (&ti, &vi) in t.iter().zip(v) {
        let w = (ti - t0).div_euclid(window_ns.max(1));
        if current != Some(w) {
            if count >= need {
                out.push(sum / count as f64);
            }
            current = Some(w);
            sum = 0.0;
            count = 0;
        }
        if vi.is_finite() {
            sum += vi;
            count += 1;
        }
    }
    if count >= need {
        out.push(sum / count as f64);
    }
    out
}

/// The deviation of `curve` at `tau_s`, read log-log between the neighbouring points;
/// `None` outside the curve's τ range.
fn dev_at(curve: &AllanCurve, tau_s: f64) -> Option<f64> {
    let pts = &curve.points;
    let k = pts.iter().position(|q| q.tau_s >= tau_s)?;
    let hi = &pts[k];
    if (hi.tau_s - tau_s).abs() <= 1e-9 * tau_s || k == 0 {
        return ((hi.tau_s - tau_s).abs() <= 1e-9 * tau_s).then_some(hi.dev);
    }
    let lo = &pts[k - 1];
    if !(lo.dev > 0.0 && hi.dev > 0.0) {
        return None;
    }
    let w = (tau_s.ln() - lo.tau_s.ln()) / (hi.tau_s.ln() - lo.tau_s.ln());
    Some((lo.dev.ln() + w * (hi.dev.ln() - lo.dev.ln())).exp())
}

/// The row of a model that has no figures on this evaluation, with why.
fn error_row(p: &Pipeline, pl: &Plan, seg: &Segment, name: &str, why: &str) -> Row {
    Row {
        name: name.to_string(),
        kind: p.models[name].role().name().into(),
        dataset: seg.label.clone(),
        protocol: pl.protocol.into(),
        segment: pl.segment.into(),
        b_deg_h: None,
        b_ci_deg_h: None,
        b_tau_s: None,
        rmse_dph: None,
        rmse_ci_dph: None,
        rmse_centred_dph: None,
        rmse_centred_ci_dph: None,
        residual_rmse_dph: None,
        residual_rmse_ci_dph: None,
        residual_rmse_centred_dph: None,
        residual_rmse_centred_ci_dph: None,
        adev_at_dph: BTreeMap::new(),
        error: Some(why.to_string()),
        b_improvement: None,
        oracle_ratio: None,
        rank: None,
        weights: None,
        weights_gated: false,
        flags: vec!["error".into()],
        outside_training_range: BTreeMap::new(),
        allan: AllanReadings::default(),
    }
}

/// Ratios to raw and to the oracle, the over-fit flag, and the tie-aware ranks by the
/// evaluation's metric (rows without it, such as failed ones, stay unranked).
fn rank_rows(rows: &mut [Row], pl: &Plan, ev: &crate::spec::EvaluationSpec, has_truth: bool) {
    let raw_b = rows.first().and_then(|r| r.b_deg_h);
    let oracle_b = rows
        .iter()
        .find(|r| r.kind == "oracle")
        .and_then(|r| r.b_deg_h);
    for r in rows.iter_mut() {
        r.b_improvement = ratio(raw_b, r.b_deg_h);
        r.oracle_ratio = ratio(r.b_deg_h, oracle_b);
        if r.kind != "oracle" && r.kind != "raw" && pl.segment == "train" {
            if let (Some(b), Some(o)) = (r.b_deg_h, oracle_b) {
                if b < o {
                    r.flags.push("over_fitted".into());
                }
            }
        }
    }
    // A metric without an interval ranks as the point [v, v].
    let rank_by = ev.effective_rank_by(has_truth).name();
    let ms: Vec<Option<[f64; 2]>> = rows.iter().map(|r| r.metric_interval(rank_by)).collect();
    // The oracle is a floor, not a competitor; it is ranked like the rest for reference.
    for (r, rank) in rows.iter_mut().zip(tie_ranks(&ms)) {
        r.rank = rank;
    }
}

/// RMSE and centred RMSE of one error series, with their bootstrap intervals.
#[derive(Default)]
struct ErrorStats {
    rmse: Option<f64>,
    rmse_centred: Option<f64>,
    rmse_ci: Option<[f64; 2]>,
    rmse_centred_ci: Option<[f64; 2]>,
}

/// [`ErrorStats`] of `err` (moving blocks of `block` samples); nothing for no rows.
fn error_stats(ev: &crate::spec::EvaluationSpec, err: &[f64], block: usize) -> ErrorStats {
    if err.is_empty() {
        return ErrorStats::default();
    }
    let (a, b, c, d) = rmse_with_ci(
        err,
        block,
        ev.bootstrap.replicates,
        ev.bootstrap.seed,
        ev.allan.confidence,
    );
    ErrorStats {
        rmse: Some(a),
        rmse_centred: Some(b),
        rmse_ci: c,
        rmse_centred_ci: d,
    }
}

/// The IEEE fit (or why it failed), the navigation-filter parameters read from it, and the
/// slope-line readings of one curve (deg/h).
fn allan_readings(
    curve: &AllanCurve,
    fit_opts: &driftfuse_allan::FitOptions,
    filter_opts: &driftfuse_allan::FilterOptions,
) -> (AllanReadings, driftfuse_allan::SlopeCoefficients) {
    let (ieee, ieee_error) = match fit_ieee(curve, RateUnit::DEG_PER_H, fit_opts) {
        Ok(c) if ieee_finite(&c) => (Some(c), None),
        Ok(_) => (
            None,
            Some("the fit gave a non-finite coefficient or uncertainty".to_string()),
        ),
        Err(e) => (None, Some(e.to_string())),
    };
    let (filter, filter_error) = match &ieee {
        Some(c) => match driftfuse_allan::filter_params(curve, c, RateUnit::DEG_PER_H, filter_opts)
        {
            Ok(f) => (Some(f), None),
            Err(e) => (None, Some(e.to_string())),
        },
        None => (None, Some("no IEEE fit to read them from".to_string())),
    };
    let slope = fit_slope_lines(curve, RateUnit::DEG_PER_H, fit_opts);
    let readings = AllanReadings {
        ieee,
        ieee_error,
        slope: Some(slope),
        filter,
        filter_error,
    };
    (readings, slope)
}

/// One evaluation's grid: its times, the measured bias, the truth where there is one, and the
/// rows every model is defined on (`mask`), with the regular Allan series drawn from them.
struct EvalGrid {
    t_ns: Vec<i64>,
    bias: Vec<f64>,
    truth: Option<Vec<f64>>,
    mask: Vec<bool>,
    /// The evaluated rows' times (set with the mask by `restrict`).
    t_masked: Vec<i64>,
    first: usize,
    last: usize,
    period_ns: i64,
    period_s: f64,
}

impl EvalGrid {
    /// The grid's times, bias and truth columns of `seg`.
    fn read(p: &Pipeline, seg: &Segment) -> Result<EvalGrid, PipelineError> {
        let frame = &seg.eval.frame;
        let t_ns: Vec<i64> = frame
            .column(TIME_COLUMN)
            .and_then(|c| c.i64().map(|ca| ca.into_no_null_iter().collect()))
            .map_err(|e| PipelineError::Data {
                what: format!("reading the evaluation grid of {}: {e}", seg.label),
                hint: "this is a bug".into(),
            })?;
        let bias = column(frame, BIAS_COLUMN).ok_or_else(|| PipelineError::Data {
            what: format!("no bias column on {}", seg.label),
            hint: "this is a bug".into(),
        })?;
        let truth = if p.spec.truth.is_some() {
            column(frame, "truth")
        } else {
            None
        };
        Ok(EvalGrid {
            mask: vec![true; t_ns.len()],
            t_masked: t_ns.clone(),
            t_ns,
            bias,
            truth,
            first: 0,
            last: 0,
            period_ns: p.spec.grid.evaluation.as_ns(),
            period_s: p.spec.grid.evaluation.as_secs_f64(),
        })
    }

    /// Keeps the rows where the bias, the truth and every prediction are defined; at least 16.
    fn restrict(&mut self, preds: &[Predictions], label: &str) -> Result<(), PipelineError> {
        let n = self.t_ns.len();
        self.mask = (0..n)
            .map(|i| {
                self.bias[i].is_finite()
                    && preds.iter().all(|(_, v, _)| v[i].is_finite())
                    && self.truth.as_ref().is_none_or(|t| t[i].is_finite())
            })
            .collect();
        let rows = self.rows_evaluated();
        if rows < 16 {
            return Err(PipelineError::Data {
                what: format!("{label}: only {rows} evaluation rows where every model is defined"),
                hint: "use a longer run, shorter feature windows, or a looser gap policy".into(),
            });
        }
        self.first = self.mask.iter().position(|m| *m).unwrap_or(0);
        self.last = self.mask.iter().rposition(|m| *m).unwrap_or(0);
        self.t_masked = (0..n)
            .filter(|&i| self.mask[i])
            .map(|i| self.t_ns[i])
            .collect();
        Ok(())
    }

    fn rows_evaluated(&self) -> usize {
        self.mask.iter().filter(|m| **m).count()
    }

    /// `vals(i)` on the evaluated rows, in order.
    fn masked(&self, vals: impl Fn(usize) -> f64) -> Vec<f64> {
        (0..self.t_ns.len())
            .filter(|&i| self.mask[i])
            .map(vals)
            .collect()
    }

    /// The evaluated rows' times.
    fn masked_t(&self) -> &[i64] {
        &self.t_masked
    }

    /// `vals(i)` on a regular grid from the first to the last evaluated row, NaN in between
    /// (the Allan analysis splits at the gaps).
    fn regular(&self, vals: impl Fn(usize) -> f64) -> Vec<f64> {
        let t0 = self.t_ns[self.first];
        let len = ((self.t_ns[self.last] - t0) / self.period_ns) as usize + 1;
        let mut out = vec![f64::NAN; len];
        for i in self.first..=self.last {
            if self.mask[i] {
                out[((self.t_ns[i] - t0) / self.period_ns) as usize] = vals(i);
            }
        }
        out
    }

    /// Seconds from the first to the last evaluated row, plus one period.
    fn duration_s(&self) -> f64 {
        (self.t_ns[self.last] - self.t_ns[self.first]) as f64 * 1e-9 + self.period_s
    }
}

/// A row of an evaluation before its figures: the series the Allan analysis reads (the
/// residual rate), the prediction it came from, and what the report says beside it.
struct RowSeries {
    name: String,
    kind: String,
    series: Vec<f64>,
    pred: Vec<f64>,
    weights: Option<BTreeMap<String, f64>>,
    gated: bool,
    outside: BTreeMap<String, f64>,
}

/// Every model's grid predictions, in `order`, and the models without any (failed to fit,
/// skipped, or failed to predict here) with why.
#[allow(clippy::type_complexity)]
fn predict_models(
    p: &Pipeline,
    seg: &Segment,
    models: &TrainingSetFit,
    order: &[String],
    grid_t: &[i64],
    opts: &driftfuse_features::DeriveOptions,
) -> (Vec<Predictions>, Vec<(String, String)>) {
    let mut preds: Vec<Predictions> = Vec::new();
    let mut failures: Vec<(String, String)> = Vec::new();
    for name in order {
        if let Some(why) = models.failed.get(name) {
            failures.push((name.clone(), why.clone()));
            continue;
        }
        let Some(tr) = models.done.get(name) else {
            failures.push((name.clone(), "was not fitted".into()));
            continue;
        };
        match predict_on_grid(p, seg, name, tr, grid_t, opts, &preds, &models.done) {
            Ok((full, table)) => preds.push((name.clone(), full, table)),
            Err(e) => failures.push((name.clone(), error_chain(&e))),
        }
    }
    (preds, failures)
}

/// Per feature of `tr`, the share of the evaluated rows `xe` outside its training range.
fn outside_shares(tr: &Trained, xe: &Array2<f64>) -> BTreeMap<String, f64> {
    let ranges = driftfuse_models::gate::training_ranges(tr.x.view());
    let rows = xe.nrows();
    tr.names
        .iter()
        .zip(&ranges)
        .zip(xe.axis_iter(Axis(1)))
        .map(|((fname, &[lo, hi]), col)| {
            let out = col.iter().filter(|&&v| v < lo || v > hi).count();
            let share = if rows > 0 {
                out as f64 / rows as f64
            } else {
                0.0
            };
            (fname.clone(), share)
        })
        .collect()
}

/// The rows' series: raw, the oracle (with a truth), and each predicted model.
fn row_series(
    p: &Pipeline,
    pl: &Plan,
    seg: &Segment,
    g: &EvalGrid,
    preds: &[Predictions],
    done: &BTreeMap<String, Trained>,
) -> Result<Vec<RowSeries>, PipelineError> {
    let n = g.t_ns.len();
    let plain = |name: &str, series: Vec<f64>, pred: Vec<f64>| RowSeries {
        name: name.into(),
        kind: name.into(),
        series,
        pred,
        weights: None,
        gated: false,
        outside: BTreeMap::new(),
    };
    let mut out = vec![plain("raw", g.regular(|i| g.bias[i]), vec![0.0; n])];
    if let Some(tv) = &g.truth {
        out.push(plain(
            "oracle",
            g.regular(|i| g.bias[i] - tv[i]),
            tv.clone(),
        ));
    }
    for (name, pr, table) in preds {
        let tr = &done[name];
        let gated = matches!(&tr.model, FittedModel::Fusion(f) if f.gate().is_some());
        let xe = if gated || pl.segment == "test" {
            Some(evaluated_features(tr, table, g, &seg.label)?)
        } else {
            None
        };
        let (weights, gated) = fusion_weights(name, tr, xe.as_ref())?;
        let outside = match (&xe, pl.segment) {
            (Some(xe), "test") => outside_shares(tr, xe),
            _ => BTreeMap::new(),
        };
        out.push(RowSeries {
            name: name.clone(),
            kind: p.models[name].role().name().into(),
            series: g.regular(|i| g.bias[i] - pr[i]),
            pred: pr.clone(),
            weights,
            gated,
            outside,
        });
    }
    Ok(out)
}

/// One row's figures: its Allan curve and readings, its error against the truth and its
/// residual against the measured bias (on fit-grid periods, needing no truth), its flags.
fn row_figures(
    p: &Pipeline,
    pl: &Plan,
    seg: &Segment,
    g: &EvalGrid,
    r: &RowSeries,
) -> Result<(Row, AllanCurve), PipelineError> {
    let ev = &p.spec.evaluation;
    let period_ns = g.period_ns;
    let allan_opts = AllanOptions {
        ci: CiOptions {
            confidence: ev.allan.confidence,
            ..Default::default()
        },
        gaps: GapPolicy::Split,
        ..Default::default()
    };
    let curve =
        analyze(&r.series, DataKind::Rate, 1.0 / g.period_s, &allan_opts).map_err(|source| {
            PipelineError::Allan {
                row: r.name.clone(),
                dataset: seg.label.clone(),
                source: Box::new(source),
            }
        })?;
    let (allan, slope) =
        allan_readings(&curve, &ev.allan.fit_options(), &ev.allan.filter_options());
    let block_rows = (ev.bootstrap.block.as_ns() / period_ns).max(1) as usize;
    let truth_err = match &g.truth {
        Some(tv) => error_stats(ev, &g.masked(|i| r.pred[i] - tv[i]), block_rows),
        None => ErrorStats::default(),
    };
    let fit_period_ns = p.spec.grid.fit.as_ns().max(period_ns);
    let block_bins = (ev.bootstrap.block.as_ns() / fit_period_ns).max(1) as usize;
    let resid = g.masked(|i| g.bias[i] - r.pred[i]);
    let bins = period_means(
        g.masked_t(),
        &resid,
        g.t_ns[g.first],
        fit_period_ns,
        period_ns,
    );
    let resid_err = error_stats(ev, &bins, block_bins);
    let adev_at_dph: BTreeMap<String, f64> = ev
        .allan
        .adev_at
        .iter()
        .filter_map(|tau| dev_at(&curve, tau.as_secs_f64()).map(|d| (tau.to_string(), d)))
        .collect();
    let mut flags = Vec::new();
    if slope.b_at_window_edge {
        flags.push("b_at_window_edge".to_string());
    }
    if r.outside
        .values()
        .any(|v| *v > ev.extrapolation_flag_fraction)
    {
        flags.push("extrapolating".to_string());
    }
    let row = Row {
        name: r.name.clone(),
        kind: r.kind.clone(),
        dataset: seg.label.clone(),
        protocol: pl.protocol.into(),
        segment: pl.segment.into(),
        b_deg_h: slope.b_deg_h,
        b_ci_deg_h: slope.b_ci_deg_h,
        b_tau_s: slope.tau_read_s[2],
        rmse_dph: truth_err.rmse,
        rmse_ci_dph: truth_err.rmse_ci,
        rmse_centred_dph: truth_err.rmse_centred,
        rmse_centred_ci_dph: truth_err.rmse_centred_ci,
        residual_rmse_dph: resid_err.rmse,
        residual_rmse_ci_dph: resid_err.rmse_ci,
        residual_rmse_centred_dph: resid_err.rmse_centred,
        residual_rmse_centred_ci_dph: resid_err.rmse_centred_ci,
        adev_at_dph,
        error: None,
        b_improvement: None,
        oracle_ratio: None,
        rank: None,
        weights: r.weights.clone(),
        weights_gated: r.gated,
        flags,
        outside_training_range: r.outside.clone(),
        allan,
    };
    Ok((row, curve))
}

/// The evaluation's tables for the run directory: the bias, truth and predictions on the
/// evaluated rows, the signals there, and the rows' Allan curves.
fn eval_tables(
    p: &Pipeline,
    pl: &Plan,
    ei: usize,
    seg: &Segment,
    g: &EvalGrid,
    preds: &[Predictions],
    curves: Vec<(String, AllanCurve)>,
) -> EvalTables {
    let mut columns = vec![("bias_dph".to_string(), g.masked(|i| g.bias[i]))];
    if let Some(tv) = &g.truth {
        columns.push(("truth_dph".into(), g.masked(|i| tv[i])));
    }
    for (name, pr, _) in preds {
        columns.push((format!("{name}_dph"), g.masked(|i| pr[i])));
    }
    let safe = driftfuse_core::cache::file_name_part(&seg.label);
    let frame = &seg.eval.frame;
    EvalTables {
        stem: format!("e{:02}-{}-{}", ei + 1, pl.protocol, safe),
        title: format!(
            "{} on {} (trained on {})",
            pl.protocol,
            seg.label,
            pl.train.join(", ")
        ),
        t_ns: g.masked_t().to_vec(),
        columns,
        curves,
        signals: p
            .spec
            .signals
            .keys()
            .filter_map(|name| column(frame, name).map(|v| (name.clone(), g.masked(|i| v[i]))))
            .collect(),
    }
}

/// One evaluation: every model predicted on the segment, each row's figures, the failures as
/// error rows, the ranks, and the tables for the run directory.
fn evaluate(
    p: &Pipeline,
    pl: &Plan,
    ei: usize,
    seg: &Segment,
    models: &TrainingSetFit,
    order: &[String],
    opts: &driftfuse_features::DeriveOptions,
) -> Result<(Evaluation, EvalTables), PipelineError> {
    let mut g = EvalGrid::read(p, seg)?;
    let (preds, failures) = predict_models(p, seg, models, order, &g.t_ns, opts);
    g.restrict(&preds, &seg.label)?;
    let series = row_series(p, pl, seg, &g, &preds, &models.done)?;
    let mut rows = Vec::with_capacity(series.len() + failures.len());
    let mut curves = Vec::with_capacity(series.len());
    for r in &series {
        let (row, curve) = row_figures(p, pl, seg, &g, r)?;
        rows.push(row);
        curves.push((r.name.clone(), curve));
    }
    for (name, why) in &failures {
        rows.push(error_row(p, pl, seg, name, why));
    }
    let ev = &p.spec.evaluation;
    rank_rows(&mut rows, pl, ev, p.spec.truth.is_some());
    let e = Evaluation {
        protocol: pl.protocol.into(),
        train: pl.train.clone(),
        dataset: seg.label.clone(),
        axis: None,
        segment: pl.segment.into(),
        tests: pl.tests.clone(),
        rows_evaluated: g.rows_evaluated(),
        period_s: g.period_s,
        duration_s: g.duration_s(),
        damaged_inputs: Vec::new(),
        rows,
    };
    let tb = eval_tables(p, pl, ei, seg, &g, &preds, curves);
    Ok((e, tb))
}
