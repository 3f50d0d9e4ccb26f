//! driftfuse-apply: a fitted model applied to an MCAP log, in bounded memory.
//!
//! [`apply`] reads a run's `model.json` (through [`driftfuse_runfile::RunModels`]: the same loader
//! and row choice as `driftfuse export`), checks that the log carries what the model was trained
//! on (topics, fields, units, sample rates, the gyro's scale), then walks the log once in log-time
//! order and writes a new MCAP beside it:
//!
//! * every schema, channel (same ids, same metadata), message (same channel, sequence, times and
//!   bytes), attachment and metadata record of the input, unchanged;
//! * per evaluation-grid bin, the predicted bias on [`ApplyOptions::bias_topic`]
//!   (`driftfuse/PredictedBias`, `schemas/predicted_bias.schema.json`): `defined: false` with a
//!   `reason` (`warm-up`, `gap`) and the undefined features where the model cannot be evaluated,
//!   never a filled value;
//! * the compensated rate (measured rate − predicted bias, deg/h) on
//!   [`ApplyOptions::compensated_topic`] (`driftfuse/CompensatedRate`,
//!   `schemas/compensated_rate.schema.json`) for the defined bins only, so a reader sees the
//!   undefined ones as gaps;
//! * a `driftfuse.apply` metadata record naming the model (sha256 of model.json and of the
//!   artifact, training set, row, driftfuse version).
//!
//! Messages are stamped with the end of their bin (`log_time = t + period`), when the bin's value
//! is first known.
//!
//! # Key decision: the same bits as training, in bounded memory
//! The features are those the pipeline derives for its evaluation grid, bit for bit: the log is
//! cut into chunks resampled by the pipeline's own `resample` with enough overlap that each
//! chunk's bins are those of the whole-log resample, and one [`driftfuse_features::FeatureStream`]
//! carries the derivation across chunks with `derive`'s exact arithmetic ([`engine`] explains
//! why calling `derive` per chunk would not do). Memory is one chunk of samples (an hour by
//! default), whatever the log's length. `tests/same_bits.rs` checks features and predictions
//! against the whole-log path.
//!
//! The output is written through [`driftfuse_mcap::write::McapFileWriter`]: a temporary file in
//! the output's folder, renamed into place when complete, so a failed or killed apply leaves
//! nothing at the output path. The crate never prints; progress goes to a callback.
#![deny(missing_docs)]

pub mod engine;
mod error;
mod output;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use driftfuse_core::simmeta::{SimMetadata, RECORD as SIM_RECORD};
use driftfuse_features::{
    DeriveOptions, FeatureExpr, GapFill, GyroScale, GyroSpec, ResampleSpec, TimeSpan,
};
use driftfuse_mcap::decode::DecoderRegistry;
use driftfuse_mcap::write::{ChannelId, McapFileWriter, SchemaDef, WriterOptions};
use driftfuse_mcap::{
    ChannelInfo, IngestError, MessageSink, RawMessage, ReadMode, ReadOptions, SignalDecoder,
    SignalSpec,
};
use driftfuse_runfile::{DatasetInput, Inputs, RunModels, Selected};
use ndarray::Array2;
use sha2::Digest;

pub use engine::{Engine, EngineSpec, Row};
pub use error::ApplyError;

/// JSON Schema of the predicted-bias topic (a copy of `schemas/predicted_bias.schema.json`).
pub const PREDICTED_BIAS_SCHEMA: &str = include_str!("../data/schemas/predicted_bias.schema.json");
/// JSON Schema of the compensated-rate topic (a copy of `schemas/compensated_rate.schema.json`).
pub const COMPENSATED_RATE_SCHEMA: &str =
    include_str!("../data/schemas/compensated_rate.schema.json");
/// Default topic of the predicted bias.
pub const DEFAULT_BIAS_TOPIC: &str = "/driftfuse/bias_dph";
/// Default topic of the compensated rate.
pub const DEFAULT_COMPENSATED_TOPIC: &str = "/driftfuse/compensated_rate_dph";
/// Name of the metadata record apply adds.
pub const METADATA_NAME: &str = "driftfuse.apply";
/// Largest relative difference between the model's and the log's sample interval of a signal.
pub const RATE_TOLERANCE: f64 = 0.01;

/// What to apply to what.
#[derive(Debug, Clone)]
pub struct ApplyOptions {
    /// The run's model.json.
    pub model: PathBuf,
    /// Training set (default: the only one).
    pub training_set: Option<String>,
    /// Row (default: the only fusion).
    pub row: Option<String>,
    /// The log.
    pub input: PathBuf,
    /// The output MCAP.
    pub out: PathBuf,
    /// Topic of the predicted bias.
    pub bias_topic: String,
    /// Topic of the compensated rate.
    pub compensated_topic: String,
    /// Chunk of the log resampled at once (whole grid periods); bounds memory.
    pub chunk: TimeSpan,
    /// The message decoders the log is read with (default: the built-in ones); a log in an
    /// encoding of one's own reads with its decoder registered here.
    pub decoders: DecoderRegistry,
}

impl ApplyOptions {
    /// Options with the default topics and a one-hour chunk.
    pub fn new(model: PathBuf, input: PathBuf, out: PathBuf) -> Self {
        ApplyOptions {
            model,
            training_set: None,
            row: None,
            input,
            out,
            bias_topic: DEFAULT_BIAS_TOPIC.into(),
            compensated_topic: DEFAULT_COMPENSATED_TOPIC.into(),
            chunk: TimeSpan::from_secs(3600),
            decoders: DecoderRegistry::builtin(),
        }
    }
}

/// What an apply did.
#[derive(Debug, Clone, PartialEq)]
pub struct ApplySummary {
    /// The output file.
    pub out: PathBuf,
    /// Training set and row applied.
    pub training_set: String,
    /// Row applied.
    pub row: String,
    /// SHA-256 of model.json.
    pub model_sha256: String,
    /// Messages copied from the input.
    pub copied_messages: u64,
    /// Grid bins reported on the bias topic.
    pub bins: u64,
    /// Bins with a prediction (and a compensated-rate message).
    pub defined_bins: u64,
    /// Notes for the user (assumptions made).
    pub notes: Vec<String>,
}

/// Applies the model to the log; `progress` gets the fraction of the input read.
///
/// # Errors
/// [`ApplyError`]: the model file, a log that does not match it (what differs and what to do),
/// a damaged or undecodable log, a write failure. Nothing is left at the output path then.
pub fn apply(
    opts: &ApplyOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<ApplySummary, ApplyError> {
    check_topic_options(opts)?;
    let model_bytes = RunModels::read_bytes(&opts.model)?;
    let model_sha256 = hex(&sha2::Sha256::digest(&model_bytes));
    let text = String::from_utf8_lossy(&model_bytes);
    let run = RunModels::from_json(&text, &opts.model)?;
    let selected = run.select(opts.training_set.as_deref(), opts.row.as_deref())?;
    let plan = Plan::new(&run, &selected, opts)?;
    let ingest = ingest_error(opts);
    let channels = driftfuse_mcap::read_channels(&opts.input).map_err(ingest)?;
    let metadata = driftfuse_mcap::read_metadata(&opts.input).map_err(ingest)?;
    let mut notes = plan.check_log(&channels, &metadata)?;

    let write = write_error(opts);
    check_topics_free(opts, &channels)?;
    let (mut w, ids, bias_ch, comp_ch) = open_output(opts, &channels, &metadata)?;
    let record = provenance(opts, &run, &selected, &model_sha256);
    w.write_metadata(METADATA_NAME, &record).map_err(write)?;

    let engine =
        Engine::new(plan.engine_spec(opts.chunk)).map_err(|source| ApplyError::Features {
            input: opts.input.clone(),
            source: Box::new(source),
        })?;
    let registry = &opts.decoders;
    let file_len = std::fs::metadata(&opts.input)
        .map(|m| m.len().max(1))
        .unwrap_or(1);
    let known = ids.keys().copied().collect();
    let decoder = SignalDecoder::new(&opts.input, &plan.specs, registry).map_err(ingest)?;
    let (out, writer) = output::pair(w, ids);
    // The writer compresses on its own thread while this one reads, decodes and predicts
    // (`output` explains why; the file is the same bytes as one thread would write).
    let (read, written) = std::thread::scope(|scope| {
        let writer = scope.spawn(move || writer.run());
        let mut sink = Sink {
            opts,
            plan: &plan,
            selected: &selected,
            out,
            known,
            rows_start: None,
            decoder,
            engine,
            bias_ch,
            comp_ch,
            rows: Vec::new(),
            copied: 0,
            bins: 0,
            defined: 0,
            rates_checked: false,
            error: None,
            file_len,
            progress: &mut *progress,
            last_fraction: 0.0,
            json: String::with_capacity(256),
        };
        let read = sink.read_all();
        // Closing (or, on an error, dropping) the sending end ends the writer's loop.
        let closed = sink.out.close();
        let counts = (sink.copied, sink.bins, sink.defined);
        drop(sink);
        let written = match writer.join() {
            Ok(w) => w,
            Err(panic) => std::panic::resume_unwind(panic),
        };
        let read = read.and_then(|()| closed.map_err(|output::Closed| writer_stopped()));
        (read.map(|()| counts), written)
    });
    // A write failure stops the read loop too; it is the error to report.
    let w = written.map_err(write)?;
    let (copied, bins, defined) = read?;
    w.finish().map_err(write)?;
    (progress)(1.0);
    if defined == 0 {
        notes.push(format!(
            "no bin had every feature defined (the longest feature needs {} of history); the output has no compensated rate",
            span(plan.history_ns)
        ));
    }
    Ok(ApplySummary {
        out: opts.out.clone(),
        training_set: selected.training_set.clone(),
        row: selected.row.clone(),
        model_sha256,
        copied_messages: copied,
        bins,
        defined_bins: defined,
        notes,
    })
}

/// A read failure of the input log, naming it.
fn ingest_error(
    opts: &ApplyOptions,
) -> impl Fn(driftfuse_mcap::IngestError) -> ApplyError + Copy + '_ {
    |source| ApplyError::Ingest {
        input: opts.input.clone(),
        source: Box::new(source),
    }
}

/// A write failure of the output, naming it.
fn write_error(
    opts: &ApplyOptions,
) -> impl Fn(driftfuse_mcap::write::WriteError) -> ApplyError + Copy + '_ {
    |source| ApplyError::Write {
        out: opts.out.clone(),
        source: Box::new(source),
    }
}

/// The two output topics given and different.
fn check_topic_options(opts: &ApplyOptions) -> Result<(), ApplyError> {
    for (option, topic) in [
        ("--bias-topic", &opts.bias_topic),
        ("--compensated-topic", &opts.compensated_topic),
    ] {
        if topic.is_empty() {
            return Err(ApplyError::Option {
                option,
                problem: "must not be empty".into(),
            });
        }
    }
    if opts.bias_topic == opts.compensated_topic {
        return Err(ApplyError::Option {
            option: "--compensated-topic",
            problem: format!(
                "is the same topic as --bias-topic (`{}`); give two topics",
                opts.bias_topic
            ),
        });
    }
    Ok(())
}

/// Neither output topic is already a channel of the input (an applied log).
fn check_topics_free(opts: &ApplyOptions, channels: &[Arc<ChannelInfo>]) -> Result<(), ApplyError> {
    for c in channels {
        if c.topic == opts.bias_topic || c.topic == opts.compensated_topic {
            return Err(ApplyError::Option {
                option: if c.topic == opts.bias_topic {
                    "--bias-topic"
                } else {
                    "--compensated-topic"
                },
                problem: format!(
                    "the input already has a channel on `{}` (an applied log?); pick another topic or apply to the raw log",
                    c.topic
                ),
            });
        }
    }
    Ok(())
}

/// The output file with the input's schemas and channels under their own ids, apply's two
/// schemas and channels after the largest ids, the input's metadata and attachments.
#[allow(clippy::type_complexity)]
fn open_output(
    opts: &ApplyOptions,
    channels: &[Arc<ChannelInfo>],
    metadata: &[driftfuse_mcap::MetadataRecord],
) -> Result<
    (
        McapFileWriter,
        std::collections::HashMap<u16, ChannelId>,
        ChannelId,
        ChannelId,
    ),
    ApplyError,
> {
    let write = write_error(opts);
    let ingest = ingest_error(opts);
    let mut w = McapFileWriter::create(&opts.out, &WriterOptions::default()).map_err(write)?;
    // The input's channels first, under their own ids; apply's two after the largest ids.
    let mut ids = std::collections::HashMap::new();
    for c in channels {
        ids.insert(c.id, output::register(&mut w, c).map_err(write)?);
    }
    let max_schema = channels
        .iter()
        .filter_map(|c| c.schema.as_ref().map(|s| s.id))
        .max()
        .unwrap_or(0);
    let max_channel = channels.iter().map(|c| c.id).max().unwrap_or(0);
    let (Some(s1), Some(s2), Some(c1), Some(c2)) = (
        max_schema.checked_add(1),
        max_schema.checked_add(2),
        channels
            .is_empty()
            .then_some(0)
            .or(max_channel.checked_add(1)),
        channels
            .is_empty()
            .then_some(1)
            .or(max_channel.checked_add(2)),
    ) else {
        return Err(ApplyError::Option {
            option: "--input",
            problem:
                "the log uses the largest schema or channel ids; no id is left for apply's topics"
                    .into(),
        });
    };
    let mut unit = BTreeMap::new();
    unit.insert("unit".to_string(), "deg/h".to_string());
    let bias_schema = SchemaDef {
        name: "driftfuse/PredictedBias",
        encoding: "jsonschema",
        data: PREDICTED_BIAS_SCHEMA.as_bytes(),
    };
    let comp_schema = SchemaDef {
        name: "driftfuse/CompensatedRate",
        encoding: "jsonschema",
        data: COMPENSATED_RATE_SCHEMA.as_bytes(),
    };
    w.add_schema_with_id(s1, bias_schema).map_err(write)?;
    w.add_schema_with_id(s2, comp_schema).map_err(write)?;
    let bias_ch = w
        .add_channel_with_id(c1, s1, &opts.bias_topic, "json", &unit)
        .map_err(write)?;
    let comp_ch = w
        .add_channel_with_id(c2, s2, &opts.compensated_topic, "json", &unit)
        .map_err(write)?;
    for m in metadata {
        w.write_metadata(&m.name, &m.entries).map_err(write)?;
    }
    let mut attachment_error = None;
    driftfuse_mcap::for_each_attachment(&opts.input, &mut |a| {
        if let Err(e) = w.write_attachment(a.log_time, a.create_time, a.name, a.media_type, a.data)
        {
            attachment_error = Some(e);
        }
        Ok(())
    })
    .map_err(ingest)?;
    if let Some(e) = attachment_error {
        return Err(write(e));
    }
    Ok((w, ids, bias_ch, comp_ch))
}

/// The `driftfuse.apply` metadata record: the model (file, sha256s, row), its features and
/// grid, the topics written.
fn provenance(
    opts: &ApplyOptions,
    run: &RunModels,
    selected: &Selected,
    model_sha256: &str,
) -> BTreeMap<String, String> {
    let mut record = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        record.insert(k.to_string(), v);
    };
    put("driftfuse_version", env!("CARGO_PKG_VERSION").into());
    put("model_file", file_name(&opts.model));
    put("model_sha256", model_sha256.to_string());
    put("artifact_sha256", selected.sha256.clone());
    put("pipeline", run.pipeline.clone());
    put("training_set", selected.training_set.clone());
    put("row", selected.row.clone());
    put("role", selected.role.clone());
    put("features", selected.model.feature_names().join("; "));
    put("grid", run.grid.evaluation.to_string());
    put("bias_topic", opts.bias_topic.clone());
    put("compensated_topic", opts.compensated_topic.clone());
    put(
        "compensated_rate",
        "rate_dph = measured gyro rate of the bin - bias_dph (predicted), deg/h".into(),
    );
    record
}

/// A duration in ns as the pipeline writes spans (`"10ms"`, `"1s"`).
fn span(ns: i64) -> String {
    TimeSpan::from_ns(ns).map_or_else(|| format!("{ns} ns"), |s| s.to_string())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// What the selected model needs from a log, resolved from model.json.
struct Plan {
    model_path: PathBuf,
    input: PathBuf,
    row: String,
    inputs: Inputs,
    /// The training set's datasets (as model.json's `inputs.datasets` describe them).
    datasets: Vec<(String, DatasetInput)>,
    /// Signals read: `gyro` first, then the model's signals.
    specs: Vec<SignalSpec>,
    signals: Vec<String>,
    features: Vec<FeatureExpr>,
    derive: DeriveOptions,
    resample: ResampleSpec,
    history_ns: i64,
}

/// The signals apply reads: the gyro (the training set's axis of it) first, then the model's
/// signals, each on the topic and field the run's `inputs` name.
fn signal_specs(
    inputs: &Inputs,
    training_set: &str,
    signals: &[String],
    bad: &impl Fn(String) -> ApplyError,
) -> Result<Vec<SignalSpec>, ApplyError> {
    // A multi-axis run's training set `LABEL@AXIS` reads that axis's field.
    let gyro_field = inputs.gyro.field_for(training_set).ok_or_else(|| {
        bad(format!(
            "training set `{}` names an axis that inputs.gyro.axes does not list ({})",
            training_set,
            inputs
                .gyro
                .axes
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })?;
    let mut specs = vec![SignalSpec::new("gyro", &inputs.gyro.topic, gyro_field)];
    for s in signals {
        let c = inputs.signals.get(s).ok_or_else(|| {
            bad(format!(
                "the model reads signal `{s}`, which `inputs.signals` does not list"
            ))
        })?;
        specs.push(SignalSpec::new(s, &c.topic, &c.field));
    }
    Ok(specs)
}

/// The evaluation grid as the run resampled it, with the gyro's scale (its rate unit, or the
/// training datasets' pulse equivalent) and reference rate.
fn resample_spec(
    run: &RunModels,
    inputs: &Inputs,
    datasets: &[(String, DatasetInput)],
    bad: &impl Fn(String) -> ApplyError,
) -> Result<ResampleSpec, ApplyError> {
    let fill: GapFill = match run.grid.fill.as_str() {
        "hold" => GapFill::Hold,
        "linear" => GapFill::Linear,
        other => return Err(bad(format!("grid.fill is `{other}`, not hold or linear"))),
    };
    let scale = match inputs.gyro.unit {
        Some(unit) => GyroScale::Rate { unit },
        None => {
            let q = datasets
                .iter()
                .find_map(|(_, d)| d.pulse_equivalent_arcsec)
                .ok_or_else(|| {
                    bad("the gyro is pulse counts but no training dataset records its pulse equivalent".into())
                })?;
            let q = driftfuse_core::units::PulseEquivalent::from_arcsec(q)
                .map_err(|e| bad(format!("the training dataset's pulse equivalent: {e}")))?;
            GyroScale::pulses(q)
        }
    };
    let reference_rate_dph = datasets
        .first()
        .map(|(_, d)| d.reference_rate_dph)
        .unwrap_or(0.0);
    let resample = ResampleSpec {
        period: run.grid.evaluation,
        coverage_min_fraction: run.grid.coverage_min_fraction,
        max_gap: run.grid.max_gap,
        fill,
        gyro: GyroSpec {
            signal: "gyro".into(),
            scale,
            reference_rate_dph,
        },
    };
    Ok(resample)
}

impl Plan {
    fn new(run: &RunModels, sel: &Selected, opts: &ApplyOptions) -> Result<Self, ApplyError> {
        let bad = |problem: String| ApplyError::BadModelFile {
            path: opts.model.clone(),
            problem,
        };
        let inputs = run.inputs.clone().ok_or_else(|| ApplyError::NoInputs {
            path: opts.model.clone(),
        })?;
        let mut define = BTreeMap::new();
        for (k, v) in &run.define {
            let e = FeatureExpr::parse(v).map_err(|e| bad(format!("define `{k}`: {e}")))?;
            define.insert(k.clone(), e);
        }
        let derive = DeriveOptions {
            slope: run.derive.slope,
            min_window_fraction: run.derive.min_window_fraction,
            define,
        };
        let features: Vec<FeatureExpr> = sel
            .model
            .feature_names()
            .iter()
            .map(|f| FeatureExpr::parse(f).map_err(|e| bad(format!("feature `{f}`: {e}"))))
            .collect::<Result<_, _>>()?;
        let signals = derive.signals_of(&features);
        let specs = signal_specs(&inputs, &sel.training_set, &signals, &bad)?;
        // The training set's datasets: its label is `a+b`, a split side `a[..0.5]`, one axis of
        // several `a@x`.
        let mut datasets = Vec::new();
        for part in sel.training_set.split('+') {
            let part = driftfuse_runfile::split_axis(part).0;
            let name = part.split('[').next().unwrap_or(part);
            if let Some(d) = inputs.datasets.get(name) {
                datasets.push((name.to_string(), d.clone()));
            }
        }
        let resample = resample_spec(run, &inputs, &datasets, &bad)?;
        let probe = driftfuse_features::FeatureStream::new(
            &features,
            &derive,
            run.grid.evaluation,
            &signals,
        )
        .map_err(|e| {
            bad(format!(
                "the model's features cannot be derived while streaming: {e}"
            ))
        })?;
        let history_ns = (probe.history_bins() as i64 + 1) * run.grid.evaluation.as_ns();
        Ok(Plan {
            model_path: opts.model.clone(),
            input: opts.input.clone(),
            row: sel.row.clone(),
            inputs,
            datasets,
            specs,
            signals,
            features,
            derive,
            resample,
            history_ns,
        })
    }

    fn engine_spec(&self, chunk: TimeSpan) -> EngineSpec {
        EngineSpec {
            resample: self.resample.clone(),
            signals: self.signals.clone(),
            features: self.features.clone(),
            derive: self.derive.clone(),
            chunk,
        }
    }

    fn mismatch(&self, differs: String, hint: String) -> ApplyError {
        ApplyError::Mismatch {
            input: self.input.clone(),
            model: self.model_path.clone(),
            row: self.row.clone(),
            differs,
            hint,
        }
    }

    /// A missing topic or field from the reader, as a mismatch with the model.
    fn topic_error(&self, e: IngestError) -> ApplyError {
        match e {
            IngestError::TopicNotFound {
                signal,
                topic,
                available,
                ..
            } => self.mismatch(
                format!("the model reads signal `{signal}` from topic `{topic}`, which the log does not have (its topics: {available})"),
                "apply the model to a log of the same test setup, or re-run the pipeline with [signals] pointing at this log's topics".into(),
            ),
            IngestError::FieldNotFound {
                topic,
                field,
                available,
                ..
            } => self.mismatch(
                format!("the model reads field `{field}` of `{topic}`, which the log's messages do not have (fields: {available})"),
                "apply the model to a log whose messages have that field, or re-run the pipeline on such logs".into(),
            ),
            other => ApplyError::Ingest {
                input: self.input.clone(),
                source: Box::new(other),
            },
        }
    }

    /// Checks topics, channel units and the gyro's scale against what the model was trained on.
    fn check_log(
        &self,
        channels: &[Arc<ChannelInfo>],
        metadata: &[driftfuse_mcap::MetadataRecord],
    ) -> Result<Vec<String>, ApplyError> {
        let mut notes = Vec::new();
        let topics: BTreeSet<&str> = channels.iter().map(|c| c.topic.as_str()).collect();
        for s in &self.specs {
            if !topics.contains(s.topic.as_str()) {
                let list: Vec<&str> = topics.iter().copied().collect();
                return Err(self.topic_error(IngestError::TopicNotFound {
                    path: self.input.clone().into(),
                    signal: s.name.clone(),
                    topic: s.topic.clone(),
                    available: list.join(", "),
                    damage_note: String::new(),
                }));
            }
        }
        // Channel units, where both the training log and this log name one.
        for s in &self.specs {
            let log_unit = channels
                .iter()
                .find(|c| c.topic == s.topic)
                .and_then(|c| c.metadata.get("unit"));
            for (d, info) in &self.datasets {
                if let (Some(want), Some(got)) = (info.channel_units.get(&s.name), log_unit) {
                    if want != got {
                        return Err(self.mismatch(
                            format!("signal `{}` (topic {}) is in {got} in this log, in {want} in the training log `{d}`", s.name, s.topic),
                            format!("convert the log's {} to {want}, or train a model on logs in {got}", s.topic),
                        ));
                    }
                }
            }
        }
        // The gyro's scale, where the log says it (files from `driftfuse sim`).
        let sim = match metadata.iter().find(|m| m.name == SIM_RECORD) {
            Some(m) => Some(SimMetadata::from_entries(&m.entries).map_err(|e| {
                self.mismatch(
                    e.to_string(),
                    "the log's simulator metadata is damaged: simulate it again".into(),
                )
            })?),
            None => None,
        };
        let log_gyro_unit = sim.as_ref().and_then(|m| m.gyro_unit);
        match (self.inputs.gyro.unit, log_gyro_unit) {
            (Some(u), Some(lu)) if u != lu => {
                return Err(self.mismatch(
                    format!("the gyro is logged in {lu} (driftfuse.sim metadata), the model was trained on a gyro in {u}"),
                    "apply a model trained on logs with this gyro unit".into(),
                ))
            }
            (None, Some(lu)) => {
                return Err(self.mismatch(
                    format!("the gyro is logged as a rate in {lu} (driftfuse.sim metadata), the model was trained on pulse counts"),
                    "apply a model trained on rate logs (a pipeline with gyro.unit), or a log of pulse counts".into(),
                ))
            }
            _ => {}
        }
        if let GyroScale::Pulses {
            pulse_equivalent_deg,
        } = self.resample.gyro.scale
        {
            let q = pulse_equivalent_deg * 3600.0;
            match sim.as_ref().and_then(|m| m.pulse_equivalent_arcsec) {
                Some(lq) if (lq - q).abs() > 1e-9 * q.abs() => {
                    return Err(self.mismatch(
                        format!("the log's gyro pulse equivalent is {lq} arcsec (driftfuse.sim metadata), the model's {q} arcsec"),
                        "apply a model trained on a gyro with this pulse equivalent".into(),
                    ))
                }
                Some(_) => {}
                None => notes.push(format!(
                    "the log does not state its gyro's pulse equivalent; the model's {q} arcsec is used"
                )),
            }
        }
        Ok(notes)
    }
}

/// Copies every message, decodes the model's signals, writes apply's messages.
struct Sink<'a> {
    opts: &'a ApplyOptions,
    plan: &'a Plan,
    selected: &'a Selected,
    /// The writer thread's queue.
    out: output::Output,
    /// Input channel ids registered in the output.
    known: std::collections::HashSet<u16>,
    /// Start of the first reported bin.
    rows_start: Option<i64>,
    decoder: SignalDecoder<'a>,
    engine: Engine,
    bias_ch: ChannelId,
    comp_ch: ChannelId,
    rows: Vec<Row>,
    copied: u64,
    bins: u64,
    defined: u64,
    rates_checked: bool,
    error: Option<ApplyError>,
    file_len: u64,
    progress: &'a mut dyn FnMut(f64),
    last_fraction: f64,
    json: String,
}

impl Sink<'_> {
    /// Reads the whole log through this sink, then derives and writes the last bins.
    fn read_all(&mut self) -> Result<(), ApplyError> {
        let read_opts = ReadOptions {
            mode: ReadMode::Auto,
            strict: true,
            ..ReadOptions::default()
        };
        let input = self.opts.input.clone();
        let read = driftfuse_mcap::read_messages(&input, &read_opts, self);
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let report = read.map_err(|e| self.plan.topic_error(e))?;
        self.decoder
            .check_topics(report.damage.as_ref())
            .map_err(|e| self.plan.topic_error(e))?;
        let mut rows = std::mem::take(&mut self.rows);
        self.engine
            .finish(&mut rows)
            .map_err(|e| self.features_err(e))?;
        if self.rows_start.is_none() {
            self.rows_start = rows.first().map(|r| r.t_ns);
        }
        self.check_rates()?;
        self.emit(&mut rows)
    }

    fn features_err(&self, source: driftfuse_features::FeatureError) -> ApplyError {
        ApplyError::Features {
            input: self.opts.input.clone(),
            source: Box::new(source),
        }
    }

    /// Once the first chunk has measured them: the sample interval of every signal must be the
    /// training logs'.
    fn check_rates(&mut self) -> Result<(), ApplyError> {
        if self.rates_checked || self.engine.sample_intervals().is_empty() {
            return Ok(());
        }
        self.rates_checked = true;
        for (name, got) in self.engine.sample_intervals() {
            for (d, info) in &self.plan.datasets {
                let Some(want) = info.sample_interval_ns.get(name) else {
                    continue;
                };
                let (g, w) = (*got as f64, *want as f64);
                if (g - w).abs() > RATE_TOLERANCE * w {
                    let topic = self
                        .plan
                        .specs
                        .iter()
                        .find(|s| &s.name == name)
                        .map_or("?", |s| s.topic.as_str());
                    return Err(self.plan.mismatch(
                        format!(
                            "signal `{name}` ({topic}) is sampled every {} ({} Hz) in this log, every {} ({} Hz) in the training log `{d}`",
                            span(*got),
                            1e9 / g,
                            span(*want),
                            1e9 / w
                        ),
                        "apply a model trained on logs of this rate (the features' noise and windows depend on it), or resample the log to the training rate".into(),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Predicts the defined rows and writes their messages.
    fn emit(&mut self, rows: &mut Vec<Row>) -> Result<(), ApplyError> {
        if rows.is_empty() {
            return Ok(());
        }
        let period = self.plan.resample.period.as_ns();
        let d = self.plan.features.len();
        let defined: Vec<usize> = (0..rows.len()).filter(|&i| rows[i].defined()).collect();
        let mut x = Array2::<f64>::zeros((defined.len(), d));
        for (r, &i) in defined.iter().enumerate() {
            for j in 0..d {
                x[[r, j]] = rows[i].features[j];
            }
        }
        let pred = if defined.is_empty() {
            ndarray::Array1::zeros(0)
        } else {
            self.selected
                .model
                .predict(x.view())
                .map_err(|source| ApplyError::Predict {
                    row: self.selected.row.clone(),
                    source: Box::new(source),
                })?
        };
        let mut k = 0;
        let history = self.plan.history_ns;
        let mut last_gap_end: Option<i64> = None;
        for row in rows.iter() {
            let t_end = row.t_ns.saturating_add(period);
            let stamp = u64::try_from(t_end).unwrap_or(0);
            self.json.clear();
            let mut comp = None;
            match row.rate_dph {
                None => {
                    last_gap_end = Some(t_end);
                    self.json.push_str(&format!(
                        "{{\"defined\":false,\"reason\":\"gap\",\"interval_ns\":{period}}}"
                    ));
                }
                Some(rate) if row.defined() => {
                    let b = pred[k];
                    k += 1;
                    if b.is_finite() {
                        self.json.push_str(&format!(
                            "{{\"defined\":true,\"bias_dph\":{},\"interval_ns\":{period}}}",
                            num(b)
                        ));
                        comp = Some((rate - b, b)).filter(|(r, _)| r.is_finite());
                    } else {
                        self.json.push_str(&format!(
                            "{{\"defined\":false,\"reason\":\"model\",\"interval_ns\":{period}}}"
                        ));
                    }
                }
                Some(_) => {
                    let undefined: Vec<String> = self
                        .plan
                        .features
                        .iter()
                        .zip(&row.features)
                        .filter(|(_, v)| !v.is_finite())
                        .map(|(f, _)| serde_json::Value::String(f.name().to_string()).to_string())
                        .collect();
                    let since_start = self.rows_start.map_or(0, |s| row.t_ns - s);
                    let since_gap = last_gap_end.map_or(i64::MAX, |g| row.t_ns - g);
                    let reason = if since_start < history || since_gap < history {
                        "warm-up"
                    } else {
                        "window"
                    };
                    self.json.push_str(&format!(
                        "{{\"defined\":false,\"reason\":\"{reason}\",\"undefined\":[{}],\"interval_ns\":{period}}}",
                        undefined.join(",")
                    ));
                }
            }
            self.out
                .derived(self.bias_ch, stamp, self.json.as_bytes())
                .map_err(|output::Closed| writer_stopped())?;
            self.bins += 1;
            if let Some((r, b)) = comp {
                let msg = format!(
                    "{{\"rate_dph\":{},\"bias_dph\":{},\"interval_ns\":{period}}}",
                    num(r),
                    num(b)
                );
                self.out
                    .derived(self.comp_ch, stamp, msg.as_bytes())
                    .map_err(|output::Closed| writer_stopped())?;
                self.defined += 1;
            }
        }
        rows.clear();
        Ok(())
    }
}

/// The read loop's error when the writer thread has stopped; the writer's own error (what
/// `apply` reports) comes when the thread is joined.
fn writer_stopped() -> ApplyError {
    ApplyError::Option {
        option: "--out",
        problem: "the output's writer stopped".into(),
    }
}

/// A finite f64 as a JSON number that parses back to the same bits (Rust's shortest
/// round-trip form).
fn num(v: f64) -> String {
    // `{:?}` prints `1e-7` style exponents and `1.0`; both are JSON numbers.
    format!("{v:?}")
}

impl MessageSink for Sink<'_> {
    fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        // Channels the summary did not list (a file read streamed) are registered as met.
        if self.known.insert(channel.id) && self.out.channel(channel).is_err() {
            self.error = Some(writer_stopped());
            return Err(IngestError::InvalidSpec("stopped: writing failed".into()));
        }
        self.decoder.channel(channel)
    }

    fn message(
        &mut self,
        channel: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        let stop = |s: &mut Self, e: ApplyError| {
            s.error = Some(e);
            Err(IngestError::InvalidSpec("stopped".into()))
        };
        if !self.known.contains(&m.channel_id) || channel.is_none() {
            return stop(
                self,
                ApplyError::Ingest {
                    input: self.opts.input.clone(),
                    source: Box::new(IngestError::InvalidSpec(format!(
                        "a message at byte {} is on channel {}, which no Channel record defines; the log is malformed and cannot be copied",
                        m.record_offset, m.channel_id
                    ))),
                },
            );
        };
        if self.out.copy(m).is_err() {
            return stop(self, writer_stopped());
        }
        self.copied += 1;
        let engine = &mut self.engine;
        self.decoder
            .decode(m, &mut |sig, t, v| engine.push(sig, t, v))?;
        let now = i64::try_from(m.log_time).unwrap_or(i64::MAX);
        let mut rows = std::mem::take(&mut self.rows);
        if let Err(e) = self.engine.advance(now, &mut rows) {
            let e = self.features_err(e);
            return stop(self, e);
        }
        if !rows.is_empty() {
            if self.rows_start.is_none() {
                self.rows_start = rows.first().map(|r| r.t_ns);
            }
            if let Err(e) = self.check_rates().and_then(|_| self.emit(&mut rows)) {
                return stop(self, e);
            }
        }
        self.rows = rows;
        let f = m.record_offset as f64 / self.file_len as f64;
        if f - self.last_fraction >= 0.002 {
            self.last_fraction = f;
            (self.progress)(f.min(1.0));
        }
        Ok(())
    }

    fn wants(&self, _channel: &ChannelInfo) -> bool {
        true
    }
}
