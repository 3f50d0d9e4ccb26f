//! MCAP ingest for driftfuse (stage 1): read MCAP logs into per-signal tables.
//!
//! A *signal* is a numeric field of the messages on one topic ([`SignalSpec`]: topic, field path
//! such as `angular_velocity.z`, and a [`TimeBase`]). [`read_signals`] reads any number of them
//! in one pass and returns, per signal, a polars frame `t_ns: i64, value: f64` sorted by time,
//! with duplicate and out-of-order timestamps counted ([`SignalStats`]), never dropped.
//! [`inspect`] reports what a file holds, channel by channel, including the numeric field paths
//! found by decoding a message. [`read_messages`] is the raw level under both: every message
//! (channel, sequence, log time, publish time, bytes), the level the conformance suite checks.
//!
//! ```
//! use driftfuse_mcap::{read_signals, ReadOptions, SignalSpec, TimeBase};
//! # fn main() -> Result<(), driftfuse_mcap::IngestError> {
//! # let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/mcap/rlg-fixtures/rlg_ros2_cdr.mcap"));
//! let gyro = SignalSpec {
//!     time_base: TimeBase::Field("header.stamp".into()),
//!     ..SignalSpec::new("gyro", "/rlg/imu", "angular_velocity.z")
//! };
//! let temp = SignalSpec::new("t_block", "/rlg/temperature/block", "temperature");
//! let set = read_signals(path, &[gyro, temp], &ReadOptions::default())?;
//! let gyro = set.get("gyro").expect("requested");
//! assert_eq!(gyro.frame.height(), 1000);
//! assert_eq!(gyro.stats.out_of_order, 0);
//! # Ok(())
//! # }
//! ```
//!
//! # Key decisions
//! - **Two read paths, one walker.** The file is memory-mapped and walked record by record by this
//!   crate, so every message and every failure has an exact byte offset and no message is copied.
//!   The *indexed* path reads the summary (walked by this crate too, with a record length limit)
//!   and decompresses only the chunks that hold wanted channels in the wanted time range; the
//!   *streamed* path needs no summary. [`ReadMode::Auto`] streams when the summary is missing,
//!   does not parse (as with mcap 0.26, a summary repeating channels but not schemas fails), has
//!   no chunk indexes, does not repeat the channels, or when the data section holds Message records
//!   outside chunks (found by walking the top-level record framing, one 9-byte header per
//!   record, jumping over the indexed chunks): the indexed path would miss those. A chunk listed
//!   twice is read once; counts and sizes from the summary only ever size a bounded reservation.
//!   Memory is one decompressed chunk (log-time order: one group of chunks whose times overlap),
//!   never the whole decompressed file.
//! - **Damage is data, not a crash.** A cut or corrupt file yields every complete message before
//!   the damage plus a [`Damage`] report (offset, chunks and messages lost); a chunk whose content
//!   is corrupt (bad compression, CRC mismatch with [`ReadOptions::verify_crc`]) is skipped and
//!   reading goes on. [`ReadOptions::strict`] turns damage into [`IngestError::Damaged`]. Lengths
//!   are checked against the file and [`ReadOptions::record_length_limit`] before any allocation,
//!   and every length inside a record against the bytes left in it: Schema, Channel, Chunk and
//!   the summary's records are parsed here, not by mcap 0.26 (whose `parse_record` and
//!   `SummaryReader` reserve a claimed length first: 4 GiB from a 23-byte file, issue 12).
//!   A protobuf schema prost-reflect would panic on is a [`IngestError::BadSchema`].
//! - **Decoders compile a plan.** [`decode::MessageDecoder`] is built once per channel from its
//!   schema, keyed by `(message_encoding, schema_encoding)` in a [`decode::DecoderRegistry`], and
//!   compiles the wanted paths into a [`decode::FieldExtractor`] that reads only those numbers.
//!   Built in: `json` (+ `jsonschema` or none, via serde_json), `protobuf` with a
//!   FileDescriptorSet (via prost-reflect), and `cdr` + `ros2msg`, written here: no crate decodes
//!   CDR from a run-time schema (see `decode/cdr.rs` for the rules implemented).
//! - Integers come out as `f64` values too (pulse counts); times stay exact `i64`.

#![deny(missing_docs)]

mod attachments;
pub mod decode;
mod error;
mod inspect;
mod reader;
#[cfg(feature = "frames")]
mod series;
#[cfg(feature = "frames")]
mod signal_cache;
#[cfg(feature = "frames")]
mod signals;
mod wire;
pub mod write;

pub use error::{Damage, IngestError};
pub use inspect::{inspect, inspect_with, ChannelReport, InspectOptions, InspectReport};
pub use reader::{
    read_channels, read_messages, ChannelInfo, MessageSink, RawMessage, ReadMode, ReadOptions,
    ReadPath, ReadReport, SchemaInfo, DEFAULT_RECORD_LENGTH_LIMIT, EXPECT_MAX,
};
#[cfg(feature = "frames")]
pub use signal_cache::{Lookup, SignalCache, DEFAULT_MAX_ENTRY_BYTES};
#[cfg(feature = "frames")]
pub use signals::{
    read_signals, read_signals_with, Signal, SignalCollector, SignalDecoder, SignalSet, SignalSpec,
    SignalStats, TimeBase,
};
mod metadata;
pub use attachments::{for_each_attachment, AttachmentRef};
pub use metadata::{read_metadata, read_metadata_readable, MetadataRecord};
#[cfg(feature = "frames")]
pub use series::{
    read_series, read_series_many, GAP_FILL_CEILING, GAP_FILL_FACTOR, GAP_FILL_FLOOR,
};
