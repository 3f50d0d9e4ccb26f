//! The compare matrix: pipelines × datasets as content-addressed cells.
//!
//! A *cell* is one `driftfuse run` of one pipeline in which every *held-out* dataset of the
//! pipeline (a dataset that a `cross_dataset` protocol tests on and no protocol trains on) is
//! replaced by the matrix dataset, through the same override `driftfuse run --dataset
//! NAME=SOURCE` uses. Training stays what the pipeline says; the cell judges the pipeline's
//! strategies on the matrix dataset. A matrix without datasets has one cell per pipeline,
//! the pipeline as written.
//!
//! Each cell is keyed by the SHA-256 of its inputs: the tool identity (driftfuse version and,
//! from the CLI, the executable's own hash), the pipeline file's bytes and, for every dataset
//! the run reads, either the file's SHA-256 or the spec text's SHA-256 with seed, duration,
//! encoding and gyro format. The key names the cell's folder `cells/KEY/` (a normal run
//! directory), so a rerun computes only cells whose inputs changed, and a cluster job that
//! writes the same folder is the same cell. [`plan`] builds the cells, [`run_cells`] computes
//! the missing ones (in parallel, one worker per job; each run is deterministic, so the bytes
//! do not depend on the number of workers), [`gather`] assembles whatever has finished into a
//! [`CompareReport`], naming the missing cells, and [`write_plan`] writes the matrix as jobs for
//! other engines (a JSON-lines job list, a Slurm array script, a Kubernetes Indexed Job).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use driftfuse_report::{compare, CompareReport, RunReport};
use serde::{Deserialize, Serialize};
use sha2::Digest;

use crate::cluster;
pub use crate::cluster::{sh_quote, ClusterParams, ClusterSpec};
use crate::parallel::par_map;
use crate::run::{
    dataset_input, hex, sha256_file, used_datasets, DatasetInput, DatasetOverride, RunOptions,
};
use crate::spec::{Pipeline, ProtocolSpec};
use crate::PipelineError;

/// `format` of plan.json.
pub const PLAN_FORMAT: &str = "driftfuse-compare-plan";

/// A dataset of the matrix: a label (its column) and its source.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MatrixDataset {
    /// The column label (`fast-cycles-s12`).
    pub label: String,
    /// What replaces each held-out dataset of a pipeline.
    pub source: DatasetOverride,
}

/// What to compare.
#[derive(Debug, Clone, Default)]
pub struct MatrixSpec {
    /// Pipeline files.
    pub pipelines: Vec<PathBuf>,
    /// Matrix datasets (empty: each pipeline as written).
    pub datasets: Vec<MatrixDataset>,
    /// Identity of the tool computing the cells (part of every key): at least the driftfuse
    /// version; the CLI adds the SHA-256 of its executable, so a rebuilt binary with other
    /// physics or models never reuses a stale cell.
    pub tool: String,
}

/// One cell of the matrix.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cell {
    /// Content key (SHA-256 hex of the inputs); the cell's folder is `cells/KEY`.
    pub key: String,
    /// The pipeline file.
    pub pipeline_file: PathBuf,
    /// SHA-256 of the pipeline file (gather checks the run's manifest against it).
    pub pipeline_sha256: String,
    /// The pipeline's `name`.
    pub pipeline: String,
    /// The matrix dataset's label; `None` for the pipeline as written.
    pub dataset: Option<String>,
    /// The pipeline's held-out datasets the matrix dataset replaces.
    pub replaces: Vec<String>,
    /// Identity of the matrix dataset's source (12 hex digits: of the file's SHA-256, or of
    /// the spec's SHA-256 and the seed): the column's content id. A simulated dataset is one
    /// column however each pipeline's log format writes it (JSON pulses, ROS 2 Imu).
    #[serde(default)]
    pub dataset_id: Option<String>,
    /// The `--dataset` overrides of the run.
    pub overrides: BTreeMap<String, DatasetOverride>,
}

impl Cell {
    /// `pipeline × dataset`, for messages.
    pub fn title(&self) -> String {
        match &self.dataset {
            Some(d) => format!("{} × {d}", self.pipeline),
            None => format!("{} (as written)", self.pipeline),
        }
    }
}

/// A simulated dataset some cell needs.
#[derive(Debug, Clone)]
pub struct SimInput {
    /// Spec file.
    pub spec_path: PathBuf,
    /// Parsed spec.
    pub spec: driftfuse_sim::DatasetSpec,
    /// Seed.
    pub seed: u64,
    /// Options.
    pub options: driftfuse_sim::SimOptions,
    /// Cells (keys) that read it.
    pub keys: Vec<String>,
}

/// The matrix, planned.
#[derive(Debug, Clone)]
pub struct MatrixPlan {
    /// The tool identity the keys were computed with.
    pub tool: String,
    /// Cells in matrix order (pipeline-major). Two cells with the same inputs share a key.
    pub cells: Vec<Cell>,
    /// Simulated datasets, once each (by cache file name).
    pub sims: BTreeMap<String, SimInput>,
}

impl MatrixPlan {
    /// Distinct keys in first-seen order (the jobs).
    pub fn jobs(&self) -> Vec<&Cell> {
        job_cells(&self.cells)
    }
}

/// plan.json: what [`gather`] needs to assemble a planned matrix.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlanFile {
    /// Always [`PLAN_FORMAT`].
    pub format: String,
    /// 1.
    pub format_version: u32,
    /// Tool identity of the keys.
    pub tool: String,
    /// Every cell.
    pub cells: Vec<Cell>,
}

fn data_err(what: String, hint: &str) -> PipelineError {
    PipelineError::Data {
        what,
        hint: hint.into(),
    }
}

/// Datasets a `cross_dataset` protocol tests on that no protocol trains on (in first-use
/// order): the ones a matrix dataset replaces.
pub fn held_out_datasets(p: &Pipeline) -> Vec<String> {
    let mut trained: Vec<&String> = Vec::new();
    let mut tested: Vec<&String> = Vec::new();
    for pr in &p.spec.evaluation.protocols {
        match pr {
            ProtocolSpec::InSample { datasets } | ProtocolSpec::LeaveOneDatasetOut { datasets } => {
                trained.extend(datasets)
            }
            ProtocolSpec::Chronological { dataset, .. } => trained.push(dataset),
            ProtocolSpec::CrossDataset { train, test } => {
                trained.extend(train);
                tested.extend(test);
            }
        }
    }
    let mut out: Vec<String> = Vec::new();
    for t in tested {
        if !trained.contains(&t) && !out.contains(t) {
            out.push(t.clone());
        }
    }
    out
}

/// Absolute form of a path (relative to the working directory), without resolving links.
fn absolute(p: &Path) -> Result<PathBuf, PipelineError> {
    std::path::absolute(p).map_err(|source| PipelineError::Io {
        what: "resolving",
        path: p.to_path_buf(),
        source,
    })
}

/// Plans the matrix: loads every pipeline, builds its cells and their keys. Paths in the plan
/// are absolute, so its command lines run from any folder of a machine that sees the same
/// files.
pub fn plan(spec: &MatrixSpec) -> Result<MatrixPlan, PipelineError> {
    if spec.pipelines.is_empty() {
        return Err(data_err(
            "no pipelines to compare".into(),
            "give --pipelines A.toml B.toml ... (or run directories)",
        ));
    }
    let datasets = matrix_datasets(spec)?;
    let mut file_hashes: BTreeMap<PathBuf, String> = BTreeMap::new();
    let source_ids = source_ids(&datasets, &mut file_hashes)?;
    let mut cells = Vec::new();
    for file in &spec.pipelines {
        let file = absolute(file)?;
        let p = Pipeline::load(&file)?;
        let held = held_out_datasets(&p);
        let pipeline_sha256 = hex(&sha2::Sha256::digest(p.text.as_bytes()));
        for (d, overrides) in variants(&p, &file, &held, &datasets)? {
            let key = cell_key(
                &spec.tool,
                &p,
                &pipeline_sha256,
                &overrides,
                &mut file_hashes,
            )?;
            cells.push(Cell {
                key,
                pipeline_file: file.clone(),
                pipeline_sha256: pipeline_sha256.clone(),
                pipeline: p.spec.name.clone(),
                dataset: d.map(|d| d.label.clone()),
                dataset_id: d.and_then(|d| source_ids.get(&d.label).cloned()),
                replaces: if d.is_some() { held.clone() } else { vec![] },
                overrides,
            });
        }
    }
    let sims = cell_sims(&job_cells(&cells))?;
    Ok(MatrixPlan {
        tool: spec.tool.clone(),
        cells,
        sims,
    })
}

/// The matrix datasets with absolute paths, each label once.
fn matrix_datasets(spec: &MatrixSpec) -> Result<Vec<MatrixDataset>, PipelineError> {
    let mut labels = std::collections::BTreeSet::new();
    for d in &spec.datasets {
        if !labels.insert(d.label.clone()) {
            return Err(data_err(
                format!("dataset label `{}` is given twice", d.label),
                "give every matrix dataset its own NAME",
            ));
        }
    }
    spec.datasets
        .iter()
        .map(|d| {
            Ok(MatrixDataset {
                label: d.label.clone(),
                source: match &d.source {
                    DatasetOverride::File(f) => DatasetOverride::File(absolute(f)?),
                    DatasetOverride::Sim { spec, seed } => DatasetOverride::Sim {
                        spec: absolute(spec)?,
                        seed: *seed,
                    },
                },
            })
        })
        .collect()
}

/// Each matrix dataset's short content id (12 hex digits of its file's sha256, or of its
/// spec's and seed's), by label; the files' hashes are kept in `file_hashes` for the keys.
fn source_ids(
    datasets: &[MatrixDataset],
    file_hashes: &mut BTreeMap<PathBuf, String>,
) -> Result<BTreeMap<String, String>, PipelineError> {
    let mut ids = BTreeMap::new();
    for d in datasets {
        let id = match &d.source {
            DatasetOverride::File(f) => {
                let h = sha256_file(f)?;
                file_hashes.insert(f.clone(), h.clone());
                h
            }
            DatasetOverride::Sim { spec, seed } => {
                let text = std::fs::read(spec).map_err(|source| PipelineError::Io {
                    what: "reading dataset spec",
                    path: spec.clone(),
                    source,
                })?;
                let seed = seed.map_or("spec".to_string(), |s| s.to_string());
                hex(&sha2::Sha256::digest(
                    format!("{}\nseed {seed}", hex(&sha2::Sha256::digest(&text))).as_bytes(),
                ))
            }
        };
        ids.insert(d.label.clone(), id.chars().take(12).collect());
    }
    Ok(ids)
}

/// One cell of a pipeline: the matrix dataset it reads (none: the pipeline as written) and the
/// overrides that put it in place of the held-out datasets.
type Variant<'d> = (Option<&'d MatrixDataset>, BTreeMap<String, DatasetOverride>);

/// A pipeline's cells: as written when the matrix has no datasets, else one per matrix
/// dataset, which replaces every held-out dataset (`held`) of the pipeline.
fn variants<'d>(
    p: &Pipeline,
    file: &Path,
    held: &[String],
    datasets: &'d [MatrixDataset],
) -> Result<Vec<Variant<'d>>, PipelineError> {
    if datasets.is_empty() {
        return Ok(vec![(None, BTreeMap::new())]);
    }
    if held.is_empty() {
        return Err(data_err(
            format!(
                "pipeline `{}` ({}) has no held-out dataset for a matrix dataset to replace",
                p.spec.name,
                file.display()
            ),
            "give it a cross_dataset protocol whose test datasets are not trained on, or compare it without --datasets",
        ));
    }
    Ok(datasets
        .iter()
        .map(|d| {
            (
                Some(d),
                held.iter().map(|h| (h.clone(), d.source.clone())).collect(),
            )
        })
        .collect())
}

/// A cell's key: sha256 of the tool, the pipeline's bytes and, per dataset the run reads (with
/// `overrides`), its file's sha256 or its spec's with seed, duration, encoding and gyro format.
fn cell_key(
    tool: &str,
    p: &Pipeline,
    pipeline_sha256: &str,
    overrides: &BTreeMap<String, DatasetOverride>,
    file_hashes: &mut BTreeMap<PathBuf, String>,
) -> Result<String, PipelineError> {
    let opts = RunOptions {
        cache_dir: PathBuf::new(),
        dataset_overrides: overrides.clone(),
        ..Default::default()
    };
    let mut key_text =
        format!("driftfuse compare cell v1\ntool {tool}\npipeline {pipeline_sha256}\n");
    for name in used_datasets(p) {
        match dataset_input(p, &name, &opts)? {
            DatasetInput::File(f) => {
                let h = match file_hashes.get(&f) {
                    Some(h) => h.clone(),
                    None => {
                        let h = sha256_file(&f)?;
                        file_hashes.insert(f.clone(), h.clone());
                        h
                    }
                };
                key_text.push_str(&format!("dataset {name} file {h}\n"));
            }
            DatasetInput::Sim {
                spec_text,
                seed,
                options,
                ..
            } => {
                key_text.push_str(&format!(
                    "dataset {name} sim {} seed {seed} duration {:?} encoding {} gyro {}\n",
                    hex(&sha2::Sha256::digest(spec_text.as_bytes())),
                    options.duration_s,
                    options.encoding.as_str(),
                    options.gyro_format.as_str()
                ));
            }
        }
    }
    Ok(hex(&sha2::Sha256::digest(key_text.as_bytes())))
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&sha2::Sha256::digest(bytes))
}

/// Whether `dir` holds a finished run (write_run_dir swaps a run in only when complete).
pub fn is_complete(dir: &Path) -> bool {
    dir.join("report.json").is_file() && dir.join("manifest.json").is_file()
}

/// What happened to a cell in [`run_cells`].
#[derive(Debug, Clone, PartialEq)]
pub enum CellStatus {
    /// Its folder was already complete: nothing computed.
    Hit,
    /// Computed now, in this many seconds.
    Computed(f64),
    /// Failed: the error chain in words.
    Failed(String),
}

/// An event of [`run_cells`], for progress display.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum MatrixEvent<'a> {
    /// A dataset is being simulated into the cache.
    Simulating(&'a str),
    /// A cell starts.
    Started(&'a Cell),
    /// A cell is done.
    Done(&'a Cell, &'a CellStatus),
}

fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// Runs one cell in-process into `out` (what the job's `driftfuse run` command does).
pub fn run_cell(cell: &Cell, out: &Path, dataset_cache: &Path) -> Result<(), PipelineError> {
    let p = Pipeline::load(&cell.pipeline_file)?;
    let now = hex(&sha2::Sha256::digest(p.text.as_bytes()));
    if now != cell.pipeline_sha256 {
        return Err(data_err(
            format!(
                "{} changed since the matrix was planned",
                cell.pipeline_file.display()
            ),
            "plan the matrix again",
        ));
    }
    let opts = RunOptions {
        cache_dir: dataset_cache.to_path_buf(),
        dataset_overrides: cell.overrides.clone(),
        signal_cache: Some(dataset_cache.join("signals")),
        ..Default::default()
    };
    let outcome = crate::run(&p, &opts, &mut |_| {})?;
    crate::write_run_dir(&p, &outcome, out)?;
    Ok(())
}

/// Computes every cell of `plan` whose folder `cache/cells/KEY` is not complete: first the
/// simulated datasets those cells need (into `cache/datasets`), then the cells, `jobs` at a
/// time. Returns one status per cell of `plan.cells` (a key shared by two cells is computed
/// once). A failed cell fails alone.
pub fn run_cells(
    plan: &MatrixPlan,
    cache: &Path,
    jobs: usize,
    events: &(dyn Fn(MatrixEvent<'_>) + Sync),
) -> Vec<CellStatus> {
    let cells_dir = cache.join("cells");
    let ds_dir = cache.join("datasets");
    let todo: Vec<&Cell> = plan
        .jobs()
        .into_iter()
        .filter(|c| !is_complete(&cells_dir.join(&c.key)))
        .collect();
    let todo_keys: Vec<&str> = todo.iter().map(|c| c.key.as_str()).collect();
    let sims: Vec<(&String, &SimInput)> = plan
        .sims
        .iter()
        .filter(|(f, s)| {
            !ds_dir.join(f).is_file() && s.keys.iter().any(|k| todo_keys.contains(&k.as_str()))
        })
        .collect();
    // Simulating failures surface again in the cells that need the dataset.
    par_map(&sims, jobs, |(file, s)| {
        events(MatrixEvent::Simulating(file));
        let _ = std::fs::create_dir_all(&ds_dir);
        let _ = driftfuse_sim::ensure_cached(&ds_dir, &s.spec, s.seed, &s.options, &mut |_| {});
    });
    let done = par_map(&todo, jobs, |c| {
        events(MatrixEvent::Started(c));
        let t = std::time::Instant::now();
        let st = match run_cell(c, &cells_dir.join(&c.key), &ds_dir) {
            Ok(()) => CellStatus::Computed(t.elapsed().as_secs_f64()),
            Err(e) => CellStatus::Failed(chain(&e)),
        };
        events(MatrixEvent::Done(c, &st));
        st
    });
    let by_key: BTreeMap<&str, &CellStatus> = todo
        .iter()
        .map(|c| c.key.as_str())
        .zip(done.iter())
        .collect();
    plan.cells
        .iter()
        .map(|c| {
            by_key
                .get(c.key.as_str())
                .map_or(CellStatus::Hit, |s| (*s).clone())
        })
        .collect()
}

/// The distinct cells of `cells` in first-seen order: job `i` of a written plan is the `i`-th.
pub fn job_cells(cells: &[Cell]) -> Vec<&Cell> {
    let mut seen = std::collections::BTreeSet::new();
    cells
        .iter()
        .filter(|c| seen.insert(c.key.as_str()))
        .collect()
}

/// The simulated datasets `cells` read, by cache file name, each with the keys that read it.
/// Pipelines are loaded again and checked against the planned bytes.
///
/// # Errors
/// A pipeline that no longer loads or has changed since the plan, a dataset spec that does not
/// read.
pub fn cell_sims(cells: &[&Cell]) -> Result<BTreeMap<String, SimInput>, PipelineError> {
    let mut loaded: BTreeMap<&Path, Pipeline> = BTreeMap::new();
    let mut sims: BTreeMap<String, SimInput> = BTreeMap::new();
    for c in cells {
        if !loaded.contains_key(c.pipeline_file.as_path()) {
            let p = Pipeline::load(&c.pipeline_file)?;
            if hex(&sha2::Sha256::digest(p.text.as_bytes())) != c.pipeline_sha256 {
                return Err(data_err(
                    format!(
                        "{} changed since the matrix was planned",
                        c.pipeline_file.display()
                    ),
                    "plan the matrix again",
                ));
            }
            loaded.insert(&c.pipeline_file, p);
        }
        let Some(p) = loaded.get(c.pipeline_file.as_path()) else {
            continue;
        };
        let opts = RunOptions {
            cache_dir: PathBuf::new(),
            dataset_overrides: c.overrides.clone(),
            ..Default::default()
        };
        for name in used_datasets(p) {
            if let DatasetInput::Sim {
                spec_path,
                spec,
                seed,
                options,
                ..
            } = dataset_input(p, &name, &opts)?
            {
                let file = driftfuse_sim::cached_file_name(&spec, seed, &options);
                let e = sims.entry(file).or_insert_with(|| SimInput {
                    spec_path,
                    spec: *spec,
                    seed,
                    options,
                    keys: Vec::new(),
                });
                if !e.keys.contains(&c.key) {
                    e.keys.push(c.key.clone());
                }
            }
        }
    }
    Ok(sims)
}

/// What [`prepare`] did: cache file names simulated now and found already there.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Prepared {
    /// Simulated now.
    pub simulated: Vec<String>,
    /// Already in the folder (nothing written).
    pub cached: Vec<String>,
}

/// Simulates into `datasets_dir` every dataset `cells` read that is not there yet, `jobs` at a
/// time (each file written atomically). Two processes that may run it at once (a cluster's
/// tasks) hold one lock around it, as the plan's scripts do (`flock DIR/datasets/.lock`): then
/// no file is simulated twice, and a second caller only checks.
///
/// # Errors
/// Those of [`cell_sims`]; the first dataset that fails to simulate (the others still run).
pub fn prepare(
    cells: &[&Cell],
    datasets_dir: &Path,
    jobs: usize,
    events: &(dyn Fn(MatrixEvent<'_>) + Sync),
) -> Result<Prepared, PipelineError> {
    let sims = cell_sims(cells)?;
    std::fs::create_dir_all(datasets_dir).map_err(|source| PipelineError::Io {
        what: "creating",
        path: datasets_dir.to_path_buf(),
        source,
    })?;
    let mut out = Prepared::default();
    let mut todo = Vec::new();
    for (file, s) in &sims {
        if datasets_dir.join(file).is_file() {
            out.cached.push(file.clone());
        } else {
            todo.push((file, s));
        }
    }
    let results = par_map(&todo, jobs, |(file, s)| {
        events(MatrixEvent::Simulating(file));
        driftfuse_sim::ensure_cached(datasets_dir, &s.spec, s.seed, &s.options, &mut |_| {})
            .map_err(|e| PipelineError::Sim {
                dataset: (*file).clone(),
                spec: s.spec_path.clone(),
                source: Box::new(e),
            })
    });
    for ((file, _), r) in todo.iter().zip(results) {
        r?;
        out.simulated.push((*file).clone());
    }
    Ok(out)
}

/// Reads a run directory: its report.json (format checked) and, from manifest.json, each
/// dataset's content identity (the first 12 hex digits of its SHA-256; empty where the
/// manifest is missing).
pub fn load_run_dir(dir: &Path) -> Result<(RunReport, BTreeMap<String, String>), PipelineError> {
    let mut ids = BTreeMap::new();
    if let Ok(text) = std::fs::read_to_string(dir.join("manifest.json")) {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
            for d in v["datasets"].as_array().into_iter().flatten() {
                if let (Some(n), Some(h)) = (d["name"].as_str(), d["sha256"].as_str()) {
                    ids.insert(n.to_string(), h.chars().take(12).collect::<String>());
                }
            }
        }
    }
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path).map_err(|source| PipelineError::Io {
        what: "reading (give run directories written by `driftfuse run`)",
        path: path.clone(),
        source,
    })?;
    let r: RunReport = serde_json::from_str(&text).map_err(|e| {
        data_err(
            format!(
                "{} is not a driftfuse report.json of this version: {e}",
                path.display()
            ),
            "rerun `driftfuse run`",
        )
    })?;
    if r.format != driftfuse_report::REPORT_FORMAT
        || r.format_version != driftfuse_report::REPORT_FORMAT_VERSION
    {
        return Err(data_err(
            format!(
                "{} has format {} version {}, this build reads {} version {}",
                path.display(),
                r.format,
                r.format_version,
                driftfuse_report::REPORT_FORMAT,
                driftfuse_report::REPORT_FORMAT_VERSION
            ),
            "rerun `driftfuse run`",
        ));
    }
    Ok((r, ids))
}

fn manifest_pipeline_sha(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("manifest.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["pipeline_sha256"].as_str().map(str::to_string)
}

/// Assembles the finished cells of `cells` (folders `cells_dir/KEY`) into one comparison.
/// Per pipeline, the held-out evaluations of its cells become columns named by the matrix
/// dataset's label (a cell that replaces two held-out datasets with the same source gives one
/// column); cells without a matrix dataset contribute every evaluation, as `driftfuse compare
/// RUN_DIR...` does. Missing cells (and cells whose run does not match the planned pipeline
/// bytes) are named in `missing`; a matrix dataset with the same bytes as a dataset the
/// pipeline trains on is named in `notes` (it is an in-sample reading).
pub fn gather(cells: &[Cell], cells_dir: &Path) -> Result<CompareReport, PipelineError> {
    let mut order: Vec<&Path> = Vec::new();
    for c in cells {
        if !order.contains(&c.pipeline_file.as_path()) {
            order.push(&c.pipeline_file);
        }
    }
    let mut reports: Vec<RunReport> = Vec::new();
    let mut ids: Vec<BTreeMap<String, String>> = Vec::new();
    let mut missing = Vec::new();
    let mut notes = Vec::new();
    // Per matrix dataset: the file contents each pipeline read (sha prefix → pipelines).
    let mut read_as: BTreeMap<String, Vec<(String, Vec<String>)>> = BTreeMap::new();
    for file in order {
        let mut merged: Option<RunReport> = None;
        let mut merged_ids = BTreeMap::new();
        for c in cells.iter().filter(|c| c.pipeline_file == file) {
            let dir = cells_dir.join(&c.key);
            if !is_complete(&dir) {
                missing.push(format!("{} (cell {})", c.title(), &c.key[..12]));
                continue;
            }
            if manifest_pipeline_sha(&dir).as_deref() != Some(c.pipeline_sha256.as_str()) {
                missing.push(format!(
                    "{} (cell {}: its run is of another version of {})",
                    c.title(),
                    &c.key[..12],
                    c.pipeline_file.display()
                ));
                continue;
            }
            let (mut r, cell_ids) = load_run_dir(&dir)?;
            let Some(label) = &c.dataset else {
                // As written: one report per cell, like `driftfuse compare RUN_DIR...`.
                reports.push(r);
                ids.push(cell_ids);
                continue;
            };
            let bytes_id = c.replaces.iter().find_map(|h| cell_ids.get(h)).cloned();
            if let Some(b) = &bytes_id {
                let seen = read_as.entry(label.clone()).or_default();
                match seen.iter_mut().find(|(x, _)| x == b) {
                    Some((_, ps)) => ps.push(c.pipeline.clone()),
                    None => seen.push((b.clone(), vec![c.pipeline.clone()])),
                }
            }
            let id = c.dataset_id.clone().or_else(|| bytes_id.clone());
            if let Some(id) = &bytes_id {
                for (name, other) in &cell_ids {
                    if !c.replaces.contains(name) && other == id {
                        notes.push(format!(
                            "{}: the dataset has the same bytes as `{name}`, which {} trains on; its rows there are in-sample",
                            c.title(),
                            c.pipeline
                        ));
                    }
                }
            }
            let evals = held_out_evaluations(&mut r, c, label, merged.as_ref());
            if let Some(id) = id {
                merged_ids.insert(label.clone(), id);
            }
            match &mut merged {
                Some(m) => m.evaluations.extend(evals),
                None => {
                    r.evaluations = evals;
                    r.pooled.clear();
                    merged = Some(r);
                }
            }
        }
        if let Some(m) = merged {
            reports.push(m);
            ids.push(merged_ids);
        }
    }
    notes.extend(read_as_notes(&read_as));
    let mut c = compare(&reports, &ids);
    c.missing = missing;
    c.notes = notes;
    Ok(c)
}

/// The test evaluations of a cell's report `r` on the datasets its matrix dataset replaced,
/// relabelled as `label`; one per protocol, leaving out those already `merged` from another
/// cell of the same pipeline.
fn held_out_evaluations(
    r: &mut RunReport,
    c: &Cell,
    label: &str,
    merged: Option<&RunReport>,
) -> Vec<driftfuse_report::Evaluation> {
    let mut evals = Vec::new();
    for mut e in std::mem::take(&mut r.evaluations) {
        let base = e.dataset.split('[').next().unwrap_or(&e.dataset);
        if e.segment != "test" || !c.replaces.iter().any(|h| h == base) {
            continue;
        }
        let already =
            |x: &driftfuse_report::Evaluation| x.protocol == e.protocol && x.dataset == label;
        if evals.iter().any(already)
            || merged
                .as_ref()
                .is_some_and(|m| m.evaluations.iter().any(already))
        {
            continue;
        }
        e.dataset = label.to_string();
        for row in &mut e.rows {
            row.dataset = label.to_string();
        }
        evals.push(e);
    }
    evals
}

/// A note for each matrix dataset that the pipelines read as different files (each in the
/// log format it reads): `read_as` holds, per label, each file's id and who read it.
fn read_as_notes(read_as: &BTreeMap<String, Vec<(String, Vec<String>)>>) -> Vec<String> {
    let mut out = Vec::new();
    for (label, seen) in read_as {
        if seen.len() > 1 {
            out.push(format!(
                "`{label}` is one dataset (one source and seed) written as {} different files, in the log format each pipeline reads ({}); its raw and oracle rows are those of the first",
                seen.len(),
                seen.iter()
                    .map(|(b, ps)| format!("{} read {b}", ps.join(", ")))
                    .collect::<Vec<_>>()
                    .join("; ")
            ));
        }
    }
    out
}

/// One job of a written plan (a line of jobs.jsonl).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Job {
    /// 0-based index (Slurm array task id, Kubernetes completion index).
    pub index: usize,
    /// The cell key.
    pub key: String,
    /// Which cells (`pipeline × dataset`) it serves.
    pub cells: Vec<String>,
    /// Inputs: the pipeline file and each overridden dataset's source.
    pub pipeline: PathBuf,
    /// `--dataset` overrides, NAME → SOURCE.
    pub datasets: BTreeMap<String, String>,
    /// The run directory the job writes.
    pub out: PathBuf,
    /// The command, as argv.
    pub argv: Vec<String>,
    /// The same, as one shell line.
    pub command: String,
}

/// The jobs of a plan written into `dir` (absolute): one `driftfuse run` per distinct key,
/// writing `dir/cells/KEY` with simulated datasets cached in `dir/datasets`.
pub fn plan_jobs(plan: &MatrixPlan, dir: &Path, exe: &str) -> Vec<Job> {
    plan.jobs()
        .into_iter()
        .enumerate()
        .map(|(index, c)| {
            let out = dir.join("cells").join(&c.key);
            let mut argv = vec![
                exe.to_string(),
                "run".into(),
                c.pipeline_file.display().to_string(),
            ];
            let datasets: BTreeMap<String, String> = c
                .overrides
                .iter()
                .map(|(k, v)| (k.clone(), v.to_arg()))
                .collect();
            for (k, v) in &datasets {
                argv.push("--dataset".into());
                argv.push(format!("{k}={v}"));
            }
            argv.extend([
                "--out".into(),
                out.display().to_string(),
                "--cache".into(),
                dir.join("datasets").display().to_string(),
                "-q".into(),
            ]);
            let command = argv
                .iter()
                .map(|a| sh_quote(a))
                .collect::<Vec<_>>()
                .join(" ");
            Job {
                index,
                cells: plan
                    .cells
                    .iter()
                    .filter(|x| x.key == c.key)
                    .map(Cell::title)
                    .collect(),
                key: c.key.clone(),
                pipeline: c.pipeline_file.clone(),
                datasets,
                out,
                argv,
                command,
            }
        })
        .collect()
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PipelineError> {
    driftfuse_report::write_atomic(path, bytes).map_err(|e| match e {
        driftfuse_report::ReportError::Write { path, source } => PipelineError::Io {
            what: "writing",
            path,
            source,
        },
        other => data_err(other.to_string(), "check the folder"),
    })
}

/// Writes the plan into `dir`: plan.json (for `--gather` and `--prepare`), jobs.jsonl (one
/// [`Job`] a line), jobs.txt (the same commands, one shell line each, e.g. for `xargs -P`),
/// keys.txt, slurm.sh (a job array), slurm-datasets.sh (the datasets job it runs after),
/// submit.sh (both, chained) and k8s-indexed-job.yaml, with `cluster`'s resources (see
/// `cluster.rs` for how a task runs a cell); and the empty folders logs/, datasets/ and
/// cells/. `exe` is the command that runs driftfuse on the workers (`driftfuse` on their PATH).
/// Returns the file names.
pub fn write_plan(
    plan: &MatrixPlan,
    dir: &Path,
    exe: &str,
    cluster: &ClusterParams,
) -> Result<Vec<String>, PipelineError> {
    for sub in ["logs", "datasets", "cells"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|source| PipelineError::Io {
            what: "creating",
            path: dir.join(sub),
            source,
        })?;
    }
    let dir = absolute(dir)?;
    let d = dir.display().to_string();
    let jobs = plan_jobs(plan, &dir, exe);
    let pf = PlanFile {
        format: PLAN_FORMAT.into(),
        format_version: 1,
        tool: plan.tool.clone(),
        cells: plan.cells.clone(),
    };
    let mut pj = serde_json::to_string_pretty(&pf)
        .map_err(|e| data_err(format!("serializing the plan: {e}"), "this is a bug"))?;
    pj.push('\n');
    let mut jl = String::new();
    let mut txt = String::new();
    let mut keys = String::new();
    for j in &jobs {
        jl.push_str(
            &serde_json::to_string(j)
                .map_err(|e| data_err(format!("serializing a job: {e}"), "this is a bug"))?,
        );
        jl.push('\n');
        txt.push_str(&j.command);
        txt.push('\n');
        keys.push_str(&j.key);
        keys.push('\n');
    }
    let files = [
        ("plan.json", pj),
        ("jobs.jsonl", jl),
        ("jobs.txt", txt),
        ("keys.txt", keys),
        (
            "slurm.sh",
            cluster::slurm_script(&d, exe, jobs.len(), &plan.tool, cluster),
        ),
        (
            "slurm-datasets.sh",
            cluster::slurm_datasets_script(&d, exe, cluster),
        ),
        ("submit.sh", cluster::submit_script(&d)),
        (
            "k8s-indexed-job.yaml",
            cluster::k8s_manifest(&d, exe, jobs.len(), &plan.tool, cluster),
        ),
    ];
    for (name, text) in &files {
        write_file(&dir.join(name), text.as_bytes())?;
    }
    Ok(files.iter().map(|(n, _)| n.to_string()).collect())
}

/// Reads a plan folder's plan.json.
pub fn read_plan(dir: &Path) -> Result<PlanFile, PipelineError> {
    let path = dir.join("plan.json");
    let text = std::fs::read_to_string(&path).map_err(|source| PipelineError::Io {
        what: "reading (give a folder written by `driftfuse compare --plan`)",
        path: path.clone(),
        source,
    })?;
    let pf: PlanFile = serde_json::from_str(&text).map_err(|e| {
        data_err(
            format!("{} is not a driftfuse plan: {e}", path.display()),
            "write it again with `driftfuse compare --plan`",
        )
    })?;
    if pf.format != PLAN_FORMAT || pf.format_version != 1 {
        return Err(data_err(
            format!(
                "{} has format {} version {}",
                path.display(),
                pf.format,
                pf.format_version
            ),
            "write it again with this build's `driftfuse compare --plan`",
        ));
    }
    Ok(pf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_keeps_plain_words_and_quotes_the_rest() {
        assert_eq!(sh_quote("/a/b-c.toml"), "/a/b-c.toml");
        assert_eq!(sh_quote("a b"), "'a b'");
        assert_eq!(sh_quote("it's"), "'it'\\''s'");
        assert_eq!(sh_quote(""), "''");
    }

    const TINY: &str = r#"name = "tiny"
seed = 3
duration = "30min"
[rates]
gyro_hz = 10.0
[[chamber.segment]]
hold = "5min"
[[chamber.segment]]
ramp_to_celsius = 40.0
rate_celsius_per_min = 2.0
[[chamber.segment]]
hold = "15min"
"#;

    const PIPE: &str = r#"name = "p"
[datasets.train]
sim = "tiny.toml"
seed = 1
[datasets.other]
sim = "tiny.toml"
seed = 2
[gyro]
topic = "/rlg/gyro"
field = "pulses"
[truth]
topic = "/truth/drift_dph"
field = "data"
[signals]
T_a = { topic = "/rlg/temperature/cavity_a", field = "temperature" }
[grid]
fit = "60s"
evaluation = "10s"
[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T_a"]
terms = ["1", "T_a"]
[evaluation]
protocols = [{ kind = "cross_dataset", train = ["train"], test = ["other"] }]
"#;

    #[test]
    fn a_written_plan_prepares_each_dataset_once_then_only_checks() {
        let tmp = tempfile::tempdir().expect("temp dir");
        let d = tmp.path();
        std::fs::write(d.join("tiny.toml"), TINY).expect("spec");
        std::fs::write(d.join("p.toml"), PIPE).expect("pipeline");
        let sim = |label: &str, seed| MatrixDataset {
            label: label.into(),
            source: DatasetOverride::Sim {
                spec: d.join("tiny.toml"),
                seed: Some(seed),
            },
        };
        let spec = MatrixSpec {
            pipelines: vec![d.join("p.toml")],
            datasets: vec![sim("a", 5), sim("b", 6)],
            tool: "test".into(),
        };
        let m = plan(&spec).expect("plan");
        let cluster = ClusterSpec {
            max_parallel: 1,
            mem: "1G".into(),
            ..ClusterSpec::default()
        }
        .check()
        .expect("cluster");
        let dir = d.join("plan");
        let files = write_plan(&m, &dir, "driftfuse", &cluster).expect("write");
        for f in [
            "slurm.sh",
            "slurm-datasets.sh",
            "submit.sh",
            "k8s-indexed-job.yaml",
        ] {
            assert!(files.iter().any(|x| x == f), "{f}: {files:?}");
        }
        let slurm = std::fs::read_to_string(dir.join("slurm.sh")).expect("slurm.sh");
        assert!(slurm.contains("#SBATCH --array=0-1%1\n"), "{slurm}");
        assert!(slurm.contains("#SBATCH --mem=1G\n"), "{slurm}");
        let pf = read_plan(&dir).expect("plan.json");
        let jobs = job_cells(&pf.cells);
        let keys = std::fs::read_to_string(dir.join("keys.txt")).expect("keys");
        assert_eq!(
            jobs.iter().map(|c| c.key.as_str()).collect::<Vec<_>>(),
            keys.lines().collect::<Vec<_>>(),
            "job i of --prepare --index is line i+1 of keys.txt"
        );
        let ds = dir.join("datasets");
        let quiet = |_: MatrixEvent<'_>| {};
        // Job 0 reads train@1 and a@5; then the whole plan adds b@6; then nothing is left.
        let one = prepare(&jobs[..1], &ds, 1, &quiet).expect("job 0");
        assert_eq!((one.simulated.len(), one.cached.len()), (2, 0), "{one:?}");
        let all = prepare(&jobs, &ds, 2, &quiet).expect("all");
        assert_eq!((all.simulated.len(), all.cached.len()), (1, 2), "{all:?}");
        let again = prepare(&jobs, &ds, 2, &quiet).expect("again");
        assert_eq!(
            (again.simulated.len(), again.cached.len()),
            (0, 3),
            "{again:?}"
        );
        // The planned pipeline changed: prepare refuses rather than simulating its datasets.
        std::fs::write(d.join("p.toml"), PIPE.replace("seed = 1", "seed = 9")).expect("edit");
        let e = prepare(&jobs, &ds, 1, &quiet).expect_err("changed");
        assert!(e.to_string().contains("changed since"), "{e}");
    }
}
