//! The error type of this crate.

use std::fmt;
use std::path::Path;

use serde::Serialize;

/// Everything that can go wrong while reading an MCAP file into signals.
///
/// Each variant names the file and, where it applies, the byte offset, the topic and the field,
/// and its message says what to do about it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IngestError {
    /// The file could not be opened or mapped.
    #[error("{path}: cannot read the file (check the path and permissions)")]
    Io {
        /// The file.
        path: Box<Path>,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error(
        "{path}: not an MCAP file (the first bytes are {found}, MCAP files start with `\\x89MCAP0\\r\\n`); \
         check the path, or convert the log to MCAP first"
    )]
    BadMagic {
        /// The file.
        path: Box<Path>,
        /// The first bytes found, hex-encoded.
        found: String,
    },
    /// A record (or a chunk's uncompressed content) is longer than the configured limit.
    #[error(
        "{path}: {what} at byte {offset} claims {length} bytes, over the record length limit of {limit} bytes; \
         the length field is probably corrupt (the file is likely damaged); if the file is genuine, \
         raise the limit: `driftfuse inspect --record-length-limit BYTES`, or \
         `ReadOptions::record_length_limit` when using the library"
    )]
    RecordTooLong {
        /// The file.
        path: Box<Path>,
        /// What the length belongs to (e.g. `chunk (uncompressed)`).
        what: String,
        /// Byte offset of the record.
        offset: u64,
        /// The claimed length.
        length: u64,
        /// The limit in force.
        limit: u64,
    },
    /// A chunk uses a compression this build cannot decompress.
    #[error(
        "{path}: chunk at byte {offset} uses compression `{compression}`, which driftfuse cannot decompress \
         (supported: zstd, lz4, none); recompress the file with `mcap compress` or `mcap convert`"
    )]
    UnknownCompression {
        /// The file.
        path: Box<Path>,
        /// Byte offset of the chunk record.
        offset: u64,
        /// The compression string of the chunk.
        compression: String,
    },
    /// The file is damaged (truncated, corrupt chunk, CRC mismatch) and strict reading was asked for.
    #[error(
        "{path}: damaged file (strict mode): {damage}; drop `--strict` to read the intact part"
    )]
    Damaged {
        /// The file.
        path: Box<Path>,
        /// What was damaged and what was lost.
        damage: Box<Damage>,
    },
    /// The metadata records cannot be read: the file is damaged before or inside them.
    #[error("{path}: cannot read its metadata records: {damage}; the file is damaged where they would be, so rewrite or re-record it (its messages may still read with `inspect`)")]
    MetadataUnreadable {
        /// The file.
        path: Box<Path>,
        /// What was damaged.
        damage: Box<Damage>,
    },
    /// Indexed reading was forced but the file has no usable index.
    #[error("{path}: indexed reading is not possible: {reason}; use the streamed or automatic read mode")]
    IndexUnavailable {
        /// The file.
        path: Box<Path>,
        /// Why the summary cannot serve an indexed read.
        reason: String,
    },
    /// A requested topic is not in the file.
    #[error(
        "{path}: topic `{topic}` not found (signal `{signal}`); topics in the file: {available}{damage_note}"
    )]
    TopicNotFound {
        /// The file.
        path: Box<Path>,
        /// The signal that asked for it.
        signal: String,
        /// The missing topic.
        topic: String,
        /// Topics present, comma-separated.
        available: String,
        /// Empty, or the damage that may have hidden the topic.
        damage_note: String,
    },
    /// A requested field is not in the channel's messages.
    #[error(
        "{path}: field `{field}` not found on topic {topic} (schema `{schema}`); available numeric fields: {available}"
    )]
    FieldNotFound {
        /// The file.
        path: Box<Path>,
        /// The topic.
        topic: String,
        /// The schema name.
        schema: String,
        /// The missing field path.
        field: String,
        /// Numeric field paths present, comma-separated.
        available: String,
    },
    /// A requested field exists but is not a number.
    #[error("{path}: field `{field}` on topic {topic} is {kind}, not a number; pick a numeric field: {available}")]
    NotNumeric {
        /// The file.
        path: Box<Path>,
        /// The topic.
        topic: String,
        /// The field path.
        field: String,
        /// What the field is.
        kind: String,
        /// Numeric field paths present, comma-separated.
        available: String,
    },
    /// No decoder is registered for the channel's encodings.
    #[error(
        "{path}: topic {topic} uses message encoding `{message_encoding}` with schema encoding `{schema_encoding}`, \
         which driftfuse cannot decode (supported: {supported}); re-record with a supported encoding or register a decoder"
    )]
    UnknownEncoding {
        /// The file.
        path: Box<Path>,
        /// The topic.
        topic: String,
        /// The channel's message encoding.
        message_encoding: String,
        /// The schema's encoding (empty when the channel has no schema).
        schema_encoding: String,
        /// Supported pairs.
        supported: String,
    },
    /// The channel's schema could not be parsed.
    #[error("{path}: schema `{schema}` of topic {topic} cannot be parsed: {reason}; check the writer's schema")]
    BadSchema {
        /// The file.
        path: Box<Path>,
        /// The topic.
        topic: String,
        /// The schema name.
        schema: String,
        /// The parser's complaint.
        reason: String,
    },
    /// A message did not decode with its channel's schema.
    #[error(
        "{path}: message on topic {topic} (sequence {sequence}, log_time {log_time_ns} ns, record at byte {offset}) \
         does not match schema `{schema}`: {reason}; the schema and the data disagree, check the writer"
    )]
    Decode {
        /// The file.
        path: Box<Path>,
        /// The topic.
        topic: String,
        /// The schema name.
        schema: String,
        /// Message sequence number.
        sequence: u32,
        /// Message log time.
        log_time_ns: u64,
        /// Byte offset of the record holding the message (the chunk for chunked messages).
        offset: u64,
        /// The decoder's complaint.
        reason: String,
    },
    /// A topic that cannot be read as an evenly sampled series ([`crate::read_series`]).
    #[error("{path}: topic {topic} field {field}: {reason}")]
    Series {
        /// The file.
        path: Box<Path>,
        /// The topic.
        topic: String,
        /// The field.
        field: String,
        /// What is wrong and what to do.
        reason: String,
    },
    /// The signal specifications are inconsistent.
    #[error("invalid signal selection: {0}")]
    InvalidSpec(String),
    /// Building the output frame failed.
    #[cfg(feature = "frames")]
    #[error("building the frame of signal `{signal}`")]
    Frame {
        /// The signal.
        signal: String,
        /// The polars error.
        #[source]
        source: polars::error::PolarsError,
    },
}

/// What a damaged file lost. Reading stops at damage to the record framing; a chunk whose content
/// is corrupt is skipped and reading goes on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Damage {
    /// Byte offset of the first damaged record.
    pub offset: u64,
    /// What was wrong there.
    pub reason: String,
    /// Complete messages read (all of them were delivered).
    pub messages_read: u64,
    /// Chunks that could not be read (cut off or corrupt).
    pub chunks_lost: u64,
    /// Messages lost, when the file's statistics say how many there should be.
    pub messages_lost: Option<u64>,
    /// Bytes from the point reading stopped to the end of the file (0 when only chunks were skipped).
    pub bytes_unread: u64,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "at byte {}: {}; messages read: {}, chunks lost: {}",
            self.offset, self.reason, self.messages_read, self.chunks_lost
        )?;
        if let Some(lost) = self.messages_lost {
            write!(f, ", messages lost: {lost}")?;
        }
        if self.bytes_unread > 0 {
            write!(f, ", bytes unread: {}", self.bytes_unread)?;
        }
        Ok(())
    }
}
