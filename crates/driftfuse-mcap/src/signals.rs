//! Selecting signals: many `(topic, field)` pairs read in one pass into per-signal frames.

use std::collections::{BTreeSet, HashMap};
use std::path::Path;
use std::sync::Arc;

use polars::prelude::{Column, DataFrame};
use polars::series::IsSorted;
use serde::{Deserialize, Serialize};

use crate::decode::{DecodeError, DecoderRegistry, FieldExtractor, Num};
use crate::error::{Damage, IngestError};
use crate::reader::{ChannelInfo, McapFile, MessageSink, Order, RawMessage, ReadOptions, ReadPath};

/// Which timestamp a signal's `t_ns` column takes.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum TimeBase {
    /// The MCAP message log time (the recorder's clock). The default.
    #[default]
    LogTime,
    /// The MCAP message publish time.
    PublishTime,
    /// A time field inside the message, e.g. `header.stamp`: either a struct with `sec` and
    /// `nanosec` (ROS 2) or `nsec` (Foxglove JSON), or a single integer field in nanoseconds.
    Field(String),
}

/// One signal to read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SignalSpec {
    /// Name of the signal in the output (unique within a read).
    pub name: String,
    /// MCAP topic.
    pub topic: String,
    /// Numeric field path, e.g. `angular_velocity.z`.
    pub field: String,
    /// Where time comes from.
    #[serde(default)]
    pub time_base: TimeBase,
}

impl SignalSpec {
    /// A signal on `topic`.`field` with log-time stamps, named after the field.
    pub fn new(name: &str, topic: &str, field: &str) -> Self {
        SignalSpec {
            name: name.into(),
            topic: topic.into(),
            field: field.into(),
            time_base: TimeBase::LogTime,
        }
    }
}

/// Counts about one signal's timestamps (in the order the messages were read).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SignalStats {
    /// Rows in the frame.
    pub rows: u64,
    /// Rows whose timestamp equals the previous one after sorting (kept, not dropped).
    pub duplicate_timestamps: u64,
    /// Rows whose timestamp was earlier than the one read before it (re-sorted, not dropped).
    pub out_of_order: u64,
}

/// One signal's data.
#[derive(Debug, Clone)]
pub struct Signal {
    /// The request.
    pub spec: SignalSpec,
    /// Columns `t_ns: i64` (sorted ascending, stable) and `value: f64`.
    pub frame: DataFrame,
    /// Timestamp counts.
    pub stats: SignalStats,
}

/// The result of [`read_signals`].
#[derive(Debug, Clone)]
pub struct SignalSet {
    /// One entry per requested signal, in request order.
    pub signals: Vec<Signal>,
    /// The read path that ran.
    pub path: ReadPath,
    /// Why the automatic mode fell back to streaming, if it did.
    pub fallback_reason: Option<String>,
    /// Damage found (never set under `strict`, which fails instead).
    pub damage: Option<Damage>,
}

impl SignalSet {
    /// The signal named `name`.
    pub fn get(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.spec.name == name)
    }
}

/// Reads `signals` from `path` in one pass, with the built-in decoders.
pub fn read_signals(
    path: &Path,
    signals: &[SignalSpec],
    options: &ReadOptions,
) -> Result<SignalSet, IngestError> {
    read_signals_with(path, signals, options, &DecoderRegistry::builtin())
}

/// Like [`read_signals`] with a custom decoder registry.
pub fn read_signals_with(
    path: &Path,
    signals: &[SignalSpec],
    options: &ReadOptions,
    registry: &DecoderRegistry,
) -> Result<SignalSet, IngestError> {
    let file = McapFile::open(path)?;
    let mut sink = SignalCollector::new(path, signals, registry)?;
    let report = file.read(options, Order::File, &mut sink)?;
    sink.finish(report.path, report.fallback_reason, report.damage)
}

#[derive(Debug, Clone, Default)]
struct Columns {
    t: Vec<i64>,
    v: Vec<f64>,
    out_of_order: u64,
}

impl Columns {
    fn push(&mut self, t: i64, v: f64) {
        if self.t.last().is_some_and(|&last| t < last) {
            self.out_of_order += 1;
        }
        self.t.push(t);
        self.v.push(v);
    }

    fn into_frame(self, name: &str) -> Result<(DataFrame, SignalStats), IngestError> {
        let Columns {
            mut t,
            mut v,
            out_of_order,
        } = self;
        if out_of_order > 0 {
            let mut idx: Vec<usize> = (0..t.len()).collect();
            idx.sort_by_key(|&i| t[i]); // stable: equal stamps keep read order
            t = idx.iter().map(|&i| t[i]).collect();
            v = idx.iter().map(|&i| v[i]).collect();
        }
        let duplicate_timestamps = t.windows(2).filter(|w| w[0] == w[1]).count() as u64;
        let rows = t.len();
        Ok((
            signal_frame(name, t, v)?,
            SignalStats {
                rows: rows as u64,
                duplicate_timestamps,
                out_of_order,
            },
        ))
    }
}

/// A signal's frame: `t_ns` (sorted ascending, as `t` must be) and `value`.
pub(crate) fn signal_frame(name: &str, t: Vec<i64>, v: Vec<f64>) -> Result<DataFrame, IngestError> {
    let rows = t.len();
    let mut tc = Column::new("t_ns".into(), t);
    tc.set_sorted_flag(IsSorted::Ascending);
    let vc = Column::new("value".into(), v);
    DataFrame::new(rows, vec![tc, vc]).map_err(|source| IngestError::Frame {
        signal: name.to_string(),
        source,
    })
}

/// How one signal gets its time.
enum TimeSlot {
    Log,
    Publish,
    Ns(usize),
    SecNsec(usize, usize),
}

/// The compiled plan of one channel.
struct ChannelPlan {
    extractor: Box<dyn FieldExtractor>,
    slots: Vec<Num>,
    /// (signal index, value slot, time).
    targets: Vec<(usize, usize, TimeSlot)>,
    topic: String,
    schema: String,
}

/// Decodes the requested signals message by message: the decoding [`read_signals`] does, for a
/// caller that walks a file through its own [`MessageSink`] (`driftfuse apply` copies every
/// message and decodes the model's signals in the same pass, in bounded memory).
///
/// Feed it every channel ([`SignalDecoder::channel`]) and message ([`SignalDecoder::decode`]);
/// each decoded sample comes out as (signal index in the request, `t_ns`, value).
pub struct SignalDecoder<'a> {
    path: &'a Path,
    signals: &'a [SignalSpec],
    registry: &'a DecoderRegistry,
    topics: BTreeSet<&'a str>,
    seen_topics: BTreeSet<String>,
    plans: HashMap<u16, ChannelPlan>,
}

/// Collects the requested signals from messages fed to it as a [`MessageSink`], and makes the
/// [`SignalSet`] at the end: what [`read_signals_with`] does with an MCAP file, for a caller that
/// reads another container of the same messages (a ROS 2 bag's SQLite rows) and feeds its
/// channels and messages itself.
pub struct SignalCollector<'a> {
    dec: SignalDecoder<'a>,
    columns: Vec<Columns>,
}

impl<'a> SignalCollector<'a> {
    /// A collector of `signals` (unique names); `path` names the source in errors.
    ///
    /// # Errors
    /// [`IngestError::InvalidSpec`] when two signals share a name.
    pub fn new(
        path: &'a Path,
        signals: &'a [SignalSpec],
        registry: &'a DecoderRegistry,
    ) -> Result<Self, IngestError> {
        Ok(SignalCollector {
            dec: SignalDecoder::new(path, signals, registry)?,
            columns: vec![Columns::default(); signals.len()],
        })
    }

    /// The signals read, one per request in request order, each sorted by time.
    ///
    /// # Errors
    /// [`IngestError::TopicNotFound`] when a requested topic was never seen (see
    /// [`SignalDecoder::check_topics`]); [`IngestError::Frame`] if a frame cannot be built.
    pub fn finish(
        self,
        path: ReadPath,
        fallback_reason: Option<String>,
        damage: Option<Damage>,
    ) -> Result<SignalSet, IngestError> {
        self.dec.check_topics(damage.as_ref())?;
        let mut out = Vec::with_capacity(self.columns.len());
        for (spec, cols) in self.dec.signals.iter().zip(self.columns) {
            let (frame, stats) = cols.into_frame(&spec.name)?;
            out.push(Signal {
                spec: spec.clone(),
                frame,
                stats,
            });
        }
        Ok(SignalSet {
            signals: out,
            path,
            fallback_reason,
            damage,
        })
    }
}

/// The field list an error message shows: the first [`ERROR_FIELDS_SHOWN`] paths, then a count
/// of the rest and where to see them all, so a very wide schema still gives a readable message.
fn join(v: &[String]) -> String {
    if v.is_empty() {
        return "(none)".into();
    }
    if v.len() <= ERROR_FIELDS_SHOWN {
        return v.join(", ");
    }
    // A capped listing already ends in its own "… (N more)" marker: keep it as the tail.
    let tail = match v.last() {
        Some(last) if last.starts_with('…') => format!(" {last}"),
        _ => String::new(),
    };
    let real = v.iter().filter(|f| !f.starts_with('…')).count();
    format!(
        "{}, ... and {} more{tail} (`driftfuse inspect FILE` lists them)",
        v[..ERROR_FIELDS_SHOWN].join(", "),
        real.saturating_sub(ERROR_FIELDS_SHOWN)
    )
}

/// How many field paths an error message lists.
const ERROR_FIELDS_SHOWN: usize = 40;

impl<'a> SignalDecoder<'a> {
    /// A decoder of `signals` (unique names) in the file at `path` (for messages).
    ///
    /// # Errors
    /// [`IngestError::InvalidSpec`] when two signals share a name.
    pub fn new(
        path: &'a Path,
        signals: &'a [SignalSpec],
        registry: &'a DecoderRegistry,
    ) -> Result<Self, IngestError> {
        let mut names = BTreeSet::new();
        for s in signals {
            if !names.insert(s.name.as_str()) {
                return Err(IngestError::InvalidSpec(format!(
                    "two signals are named `{}`; give each a unique name",
                    s.name
                )));
            }
        }
        Ok(SignalDecoder {
            path,
            signals,
            registry,
            topics: signals.iter().map(|s| s.topic.as_str()).collect(),
            seen_topics: BTreeSet::new(),
            plans: HashMap::new(),
        })
    }

    /// Registers a channel: compiles its plan when it carries a requested topic.
    ///
    /// # Errors
    /// The channel's encoding has no decoder, or a requested field is missing or not numeric.
    pub fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        self.seen_topics.insert(channel.topic.clone());
        if self.topics.contains(channel.topic.as_str()) && !self.plans.contains_key(&channel.id) {
            let plan = self.plan(channel)?;
            self.plans.insert(channel.id, plan);
        }
        Ok(())
    }

    /// Whether the channel carries a requested topic.
    pub fn wants(&self, channel: &ChannelInfo) -> bool {
        self.topics.contains(channel.topic.as_str())
    }

    /// Decodes one message, handing each requested sample in it to `out` as
    /// `(signal index, t_ns, value)`. Messages of other channels are ignored.
    ///
    /// # Errors
    /// [`IngestError::Decode`] for a message that does not decode.
    pub fn decode(
        &mut self,
        m: &RawMessage<'_>,
        out: &mut dyn FnMut(usize, i64, f64),
    ) -> Result<(), IngestError> {
        let Some(plan) = self.plans.get_mut(&m.channel_id) else {
            return Ok(());
        };
        if let Err(e) = plan.extractor.extract(m.data, &mut plan.slots) {
            return Err(IngestError::Decode {
                path: self.path.into(),
                topic: plan.topic.clone(),
                schema: plan.schema.clone(),
                sequence: m.sequence,
                log_time_ns: m.log_time,
                offset: m.record_offset,
                reason: e.to_string(),
            });
        }
        for (sig, vslot, time) in &plan.targets {
            let t = match time {
                TimeSlot::Log => i64::try_from(m.log_time).unwrap_or(i64::MAX),
                TimeSlot::Publish => i64::try_from(m.publish_time).unwrap_or(i64::MAX),
                TimeSlot::Ns(s) => plan.slots[*s].as_i64(),
                TimeSlot::SecNsec(s, n) => plan.slots[*s]
                    .as_i64()
                    .saturating_mul(1_000_000_000)
                    .saturating_add(plan.slots[*n].as_i64()),
            };
            out(*sig, t, plan.slots[*vslot].as_f64());
        }
        Ok(())
    }

    /// After the read: every requested topic must have been seen.
    ///
    /// # Errors
    /// [`IngestError::TopicNotFound`] for the first signal whose topic the file lacks, listing
    /// the topics it has (and the damage, which may have hidden it).
    pub fn check_topics(&self, damage: Option<&Damage>) -> Result<(), IngestError> {
        for s in self.signals {
            if !self.seen_topics.contains(&s.topic) {
                return Err(IngestError::TopicNotFound {
                    path: self.path.into(),
                    signal: s.name.clone(),
                    topic: s.topic.clone(),
                    available: join(&self.seen_topics.iter().cloned().collect::<Vec<_>>()),
                    damage_note: damage.map_or(String::new(), |d| {
                        format!("; the file is damaged ({d}), the topic may be in the lost part")
                    }),
                });
            }
        }
        Ok(())
    }

    fn decode_error(&self, ch: &ChannelInfo, err: DecodeError) -> IngestError {
        let path: Box<Path> = self.path.into();
        let topic = ch.topic.clone();
        match err {
            DecodeError::FieldNotFound { field, available } => IngestError::FieldNotFound {
                path,
                topic,
                schema: ch.schema_name().into(),
                field,
                available: join(&available),
            },
            DecodeError::NotNumeric {
                field,
                kind,
                available,
            } => IngestError::NotNumeric {
                path,
                topic,
                field,
                kind,
                available: join(&available),
            },
            DecodeError::Schema(reason) | DecodeError::Data(reason) => IngestError::BadSchema {
                path,
                topic,
                schema: ch.schema_name().into(),
                reason,
            },
        }
    }

    fn plan(&self, ch: &ChannelInfo) -> Result<ChannelPlan, IngestError> {
        let decoder = match self.registry.decoder_for(ch) {
            None => {
                return Err(IngestError::UnknownEncoding {
                    path: self.path.into(),
                    topic: ch.topic.clone(),
                    message_encoding: ch.message_encoding.clone(),
                    schema_encoding: ch.schema_encoding().into(),
                    supported: self.registry.supported(),
                })
            }
            Some(Err(e)) => return Err(self.decode_error(ch, e)),
            Some(Ok(d)) => d,
        };
        let mut paths: Vec<String> = Vec::new();
        let slot_of = |p: &str, paths: &mut Vec<String>| match paths.iter().position(|q| q == p) {
            Some(i) => i,
            None => {
                paths.push(p.to_string());
                paths.len() - 1
            }
        };
        let mut targets = Vec::new();
        for (i, s) in self
            .signals
            .iter()
            .enumerate()
            .filter(|(_, s)| s.topic == ch.topic)
        {
            // Check the value field alone first, for a precise error.
            decoder
                .compile(std::slice::from_ref(&s.field))
                .map_err(|e| self.decode_error(ch, e))?;
            let value = slot_of(&s.field, &mut paths);
            let time = match &s.time_base {
                TimeBase::LogTime => TimeSlot::Log,
                TimeBase::PublishTime => TimeSlot::Publish,
                TimeBase::Field(f) => {
                    let candidates = [
                        vec![f.clone()],
                        vec![format!("{f}.sec"), format!("{f}.nanosec")],
                        vec![format!("{f}.sec"), format!("{f}.nsec")],
                    ];
                    let fit = candidates.iter().find(|c| decoder.compile(c).is_ok());
                    match fit.map(Vec::as_slice) {
                        Some([ns]) => TimeSlot::Ns(slot_of(ns, &mut paths)),
                        Some([sec, nsec]) => {
                            TimeSlot::SecNsec(slot_of(sec, &mut paths), slot_of(nsec, &mut paths))
                        }
                        _ => {
                            let err = decoder.compile(&candidates[1]).err().unwrap_or(
                                DecodeError::FieldNotFound {
                                    field: f.clone(),
                                    available: Vec::new(),
                                },
                            );
                            let err = match err {
                                DecodeError::FieldNotFound { available, .. } => DecodeError::FieldNotFound {
                                    field: format!("{f} (time base: an integer ns field or a struct with sec and nanosec/nsec)"),
                                    available,
                                },
                                other => other,
                            };
                            return Err(self.decode_error(ch, err));
                        }
                    }
                }
            };
            targets.push((i, value, time));
        }
        let extractor = decoder
            .compile(&paths)
            .map_err(|e| self.decode_error(ch, e))?;
        Ok(ChannelPlan {
            extractor,
            slots: vec![Num::F64(f64::NAN); paths.len()],
            targets,
            topic: ch.topic.clone(),
            schema: ch.schema_name().into(),
        })
    }
}

impl MessageSink for SignalCollector<'_> {
    fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        self.dec.channel(channel)
    }

    fn expect_messages(&mut self, channel_id: u16, count: u64) {
        if let Some(plan) = self.dec.plans.get(&channel_id) {
            // A hint from the file's summary: bounded again here, the columns grow past it.
            let n = usize::try_from(count.min(crate::reader::EXPECT_MAX)).unwrap_or(0);
            for (sig, _, _) in &plan.targets {
                let c = &mut self.columns[*sig];
                c.t.reserve(n.saturating_sub(c.t.len()));
                c.v.reserve(n.saturating_sub(c.v.len()));
            }
        }
    }

    fn wants(&self, channel: &ChannelInfo) -> bool {
        self.dec.wants(channel)
    }

    fn message(
        &mut self,
        _channel: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        let columns = &mut self.columns;
        self.dec.decode(m, &mut |sig, t, v| columns[sig].push(t, v))
    }
}
