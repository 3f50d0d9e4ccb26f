//! driftfuse-pipeline: declarative TOML pipelines, from MCAP logs to a compared report.
//!
//! The only crate that knows every stage. [`Pipeline::load`] parses and validates a pipeline
//! file (positioned errors with did-you-mean), [`run()`] executes it (datasets, signals, grids,
//! features, models, fusions, protocols, Allan and RMSE evaluation) into a [`RunOutcome`], and
//! [`write_run_dir`] writes `report.json`, `report.md`, `model.json`, predictions and Allan
//! curves as CSV and `manifest.json`, atomically.
//!
//! ```no_run
//! use driftfuse_pipeline::{run, write_run_dir, Pipeline, RunOptions};
//! let p = Pipeline::load("pipelines/paper.toml".as_ref())?;
//! let opts = RunOptions { cache_dir: ".cache/datasets".into(), ..Default::default() };
//! let outcome = run(&p, &opts, &mut |_| {})?;
//! write_run_dir(&p, &outcome, "runs/paper".as_ref())?;
//! # Ok::<(), driftfuse_pipeline::PipelineError>(())
//! ```
#![deny(missing_docs)]

mod cluster;
mod error;
pub mod matrix;
mod output;
mod parallel;
mod run;
mod spec;

pub use error::{did_you_mean, Location, PipelineError};
pub use output::{write_run_dir, MODELS_FORMAT};
pub use run::{
    dataset_input, hex, parse_named_override, run, DatasetInfo, DatasetInput, DatasetOverride,
    EvalTables, RunOptions, RunOutcome, Stage,
};
pub use spec::{
    pipeline_schema, AllanSettings, BootstrapSpec, DamagedPolicy, DatasetSource, DeriveSettings,
    EvaluationSpec, GridSpec, GyroSignal, ModelEntry, Pipeline, PipelineSpec, ProtocolSpec, RankBy,
    Role, SignalRef, SimEncoding, SimGyro, TableSettings, AXIS_PLACEHOLDER,
};
