//! `inspect`: what a file holds, channel by channel, with the numeric fields found by decoding.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use serde::Serialize;

use crate::decode::DecoderRegistry;
use crate::error::{Damage, IngestError};
use crate::reader::{ChannelInfo, McapFile, MessageSink, Order, RawMessage, ReadMode, ReadOptions};

/// Options of [`inspect`].
#[derive(Debug, Clone, Default)]
pub struct InspectOptions {
    /// Fail on damage instead of reporting it.
    pub strict: bool,
    /// Check chunk CRCs.
    pub verify_crc: bool,
    /// Record length limit (0: the default).
    pub record_length_limit: u64,
}

/// One channel in an [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelReport {
    /// Topic.
    pub topic: String,
    /// Schema name (empty when none).
    pub schema_name: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Schema encoding (empty when none).
    pub schema_encoding: String,
    /// Messages counted while reading (not copied from the statistics record).
    pub message_count: u64,
    /// First log time, ns (null without messages).
    pub start_ns: Option<u64>,
    /// Last log time, ns.
    pub end_ns: Option<u64>,
    /// Mean rate: (count - 1) / span, Hz (null with fewer than 2 messages or a zero span).
    pub rate_hz: Option<f64>,
    /// Numeric field paths found by decoding a sample of the channel's messages (see
    /// [`SAMPLED_MESSAGES`]): the first message's, then any field a later sampled message adds
    /// (a field that is `null` or absent in the first message of a schemaless channel).
    pub fields: Vec<String>,
    /// Why `fields` is empty, if it is for a reason (no decoder, bad schema). Not in the JSON.
    #[serde(skip)]
    pub fields_note: Option<String>,
}

/// What [`inspect`] found. Its JSON form is a stable contract:
/// `{file, compression, chunks, has_summary, messages, channels: [...], damage}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InspectReport {
    /// The file as given.
    pub file: String,
    /// Chunk compression: `zstd`, `lz4`, `none` (uncompressed chunks or no chunks), or several
    /// joined with `+`.
    pub compression: String,
    /// Chunk records read.
    pub chunks: u64,
    /// Whether the file has a summary section (see the text output for one that does not parse).
    pub has_summary: bool,
    /// Messages read.
    pub messages: u64,
    /// Channels by id.
    pub channels: Vec<ChannelReport>,
    /// Damage found, or null.
    pub damage: Option<Damage>,
    /// Why the summary is unreadable, if it is. Not in the JSON.
    #[serde(skip)]
    pub summary_note: Option<String>,
}

/// Messages of a channel decoded for its field list: the first this many, then the 2^k-th
/// (so a long log adds about log2 of its length), each at most [`SAMPLE_MAX_BYTES`] after the
/// first.
pub const SAMPLED_MESSAGES: u64 = 8;

/// Largest message, after the first, kept for the field list.
pub const SAMPLE_MAX_BYTES: usize = 1 << 20;

struct Acc {
    info: Option<Arc<ChannelInfo>>,
    count: u64,
    start: Option<u64>,
    end: Option<u64>,
    samples: Vec<Vec<u8>>,
}

#[derive(Default)]
struct InspectSink {
    channels: BTreeMap<u16, Acc>,
}

impl InspectSink {
    fn acc(&mut self, id: u16) -> &mut Acc {
        self.channels.entry(id).or_insert(Acc {
            info: None,
            count: 0,
            start: None,
            end: None,
            samples: Vec::new(),
        })
    }
}

impl MessageSink for InspectSink {
    fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        self.acc(channel.id).info = Some(channel.clone());
        Ok(())
    }
    fn message(
        &mut self,
        _channel: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        let acc = self.acc(m.channel_id);
        acc.count += 1;
        acc.start = Some(acc.start.map_or(m.log_time, |s| s.min(m.log_time)));
        acc.end = Some(acc.end.map_or(m.log_time, |e| e.max(m.log_time)));
        let sampled = acc.count <= SAMPLED_MESSAGES || acc.count.is_power_of_two();
        if sampled && (acc.samples.is_empty() || m.data.len() <= SAMPLE_MAX_BYTES) {
            acc.samples.push(m.data.to_vec());
        }
        Ok(())
    }
}

/// The union of the numeric fields of the sampled messages, in first-seen order (the schema's
/// fields for a channel without messages); a note when none decodes.
fn sampled_fields(
    dec: &dyn crate::decode::MessageDecoder,
    samples: &[Vec<u8>],
) -> (Vec<String>, Option<String>) {
    if samples.is_empty() {
        return match dec.numeric_fields(None) {
            Ok(f) => (f, None),
            Err(e) => (Vec::new(), Some(format!("no fields from the schema: {e}"))),
        };
    }
    let mut fields: Vec<String> = Vec::new();
    let mut first_error = None;
    let mut decoded = 0usize;
    for sample in samples {
        match dec.numeric_fields(Some(sample)) {
            Ok(f) => {
                decoded += 1;
                for name in f {
                    if !fields.contains(&name) {
                        fields.push(name);
                    }
                }
            }
            Err(e) => {
                first_error.get_or_insert(e.to_string());
            }
        }
    }
    let note = match (decoded, first_error) {
        (0, Some(e)) => Some(format!("no sampled message decodes: {e}")),
        _ => None,
    };
    (fields, note)
}

/// Reads the whole file (streamed, so every message counts, in chunks or not) and reports it.
pub fn inspect(path: &Path, options: &InspectOptions) -> Result<InspectReport, IngestError> {
    inspect_with(path, options, &DecoderRegistry::builtin())
}

/// [`inspect`] with the decoders of `registry`, so channels in an encoding registered for
/// [`crate::read_signals_with`] list their numeric fields here too.
pub fn inspect_with(
    path: &Path,
    options: &InspectOptions,
    registry: &DecoderRegistry,
) -> Result<InspectReport, IngestError> {
    let file = McapFile::open(path)?;
    let read_options = ReadOptions {
        mode: ReadMode::Streamed,
        strict: options.strict,
        verify_crc: options.verify_crc,
        record_length_limit: if options.record_length_limit == 0 {
            crate::reader::DEFAULT_RECORD_LENGTH_LIMIT
        } else {
            options.record_length_limit
        },
        ..ReadOptions::default()
    };
    let mut sink = InspectSink::default();
    let report = file.read(&read_options, Order::File, &mut sink)?;
    let summary = file.summary(read_options.record_length_limit);
    let mut channels = Vec::new();
    for (id, acc) in sink.channels {
        let info = acc.info.unwrap_or_else(|| {
            Arc::new(ChannelInfo {
                id,
                topic: format!("(channel {id}: no channel record)"),
                message_encoding: String::new(),
                schema: None,
                metadata: Default::default(),
            })
        });
        let (fields, fields_note) = match registry.decoder_for(&info) {
            None => (
                Vec::new(),
                Some(format!(
                    "no decoder for {}/{}",
                    info.message_encoding,
                    if info.schema_encoding().is_empty() {
                        "(no schema)"
                    } else {
                        info.schema_encoding()
                    }
                )),
            ),
            Some(Err(e)) => (Vec::new(), Some(format!("schema does not parse: {e}"))),
            Some(Ok(dec)) => sampled_fields(dec.as_ref(), &acc.samples),
        };
        let rate_hz = match (acc.start, acc.end) {
            (Some(s), Some(e)) if e > s && acc.count > 1 => {
                Some((acc.count - 1) as f64 / ((e - s) as f64 * 1e-9))
            }
            _ => None,
        };
        channels.push(ChannelReport {
            topic: info.topic.clone(),
            schema_name: info.schema_name().into(),
            message_encoding: info.message_encoding.clone(),
            schema_encoding: info.schema_encoding().into(),
            message_count: acc.count,
            start_ns: acc.start,
            end_ns: acc.end,
            rate_hz,
            fields,
            fields_note,
        });
    }
    let compression = if report.compressions.is_empty() {
        "none".to_string()
    } else {
        report
            .compressions
            .iter()
            .map(|c| if c.is_empty() { "none" } else { c.as_str() })
            .collect::<Vec<_>>()
            .join("+")
    };
    // A summary section exists when the footer points at one; it may still fail to parse.
    let (has_summary, summary_note) = match summary {
        Ok(Some(_)) => (true, None),
        Ok(None) => (false, None),
        Err(e) => (file.summary_start().is_some_and(|s| s != 0), Some(e)),
    };
    Ok(InspectReport {
        file: path.display().to_string(),
        compression,
        chunks: report.chunks,
        has_summary,
        messages: report.messages,
        channels,
        damage: report.damage,
        summary_note,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::write::{McapFileWriter, WriterOptions};

    #[test]
    fn fields_are_the_union_over_sampled_messages() {
        // A schemaless JSON channel whose first message has `b` null and no `c`: `b` appears
        // in the second message, `c` only in the 16th (a power of two, so it is sampled).
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("j.mcap");
        let mut w = McapFileWriter::create(&path, &WriterOptions::default()).expect("create");
        let ch = w
            .add_channel("/j", "json", None, &BTreeMap::new())
            .expect("channel");
        for i in 1..=40u64 {
            let msg = match i {
                1 => r#"{"a": 1, "b": null}"#.to_string(),
                16 => r#"{"a": 16, "b": 2.0, "c": {"d": 5}}"#.to_string(),
                _ => format!(r#"{{"a": {i}, "b": 1.5}}"#),
            };
            w.write(ch, i * 1_000_000, i * 1_000_000, msg.as_bytes())
                .expect("write");
        }
        w.finish().expect("finish");
        let r = inspect(&path, &InspectOptions::default()).expect("inspect");
        assert_eq!(r.channels.len(), 1);
        assert_eq!(r.channels[0].fields, ["a", "b", "c.d"]);
        assert_eq!(r.channels[0].fields_note, None);
    }
}
