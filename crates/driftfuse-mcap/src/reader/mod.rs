//! Raw message access: the indexed and streamed read paths over a memory-mapped file.
//!
//! Both paths walk the file themselves (top-level records are `opcode u8, length u64, body`), so
//! every message and every failure carries an exact byte offset, messages are handed out as
//! slices borrowed from the map or from one reusable chunk buffer (no copy, no allocation per
//! message), and memory stays at one decompressed chunk (or one group of chunks whose log times
//! overlap, for log-time order). Records and the summary section are parsed by hand too
//! (`wire.rs`): every length inside a record is checked against the bytes left in it before any
//! allocation, which mcap 0.26's `parse_record` and `SummaryReader` do not do (issue 12).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::op;
use serde::Serialize;

mod plan;
mod walk;

use crate::error::{Damage, IngestError};
use crate::wire::{self, frame, ChunkRec, Summary};
pub use crate::wire::{ChannelInfo, SchemaInfo};

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Default [`ReadOptions::record_length_limit`]: 1 GiB.
pub const DEFAULT_RECORD_LENGTH_LIMIT: u64 = 1 << 30;

/// The most output a zstd frame can give per input byte: a block of at most 128 KiB takes at
/// least 4 bytes (block header and one RLE byte).
const ZSTD_MAX_RATIO: u64 = 32 * 1024;

/// The largest count [`MessageSink::expect_messages`] passes on (4 Mi messages): the summary's
/// counts and sizes are unchecked claims, so a sink must not allocate by them unbounded.
pub const EXPECT_MAX: u64 = 1 << 22;

/// Which read path to take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ReadMode {
    /// Indexed when the summary has chunk indexes and parses and the data section holds no
    /// message outside chunks; streamed otherwise.
    #[default]
    Auto,
    /// Only through the summary's chunk indexes; an error ([`IngestError::IndexUnavailable`])
    /// if the file has none or if messages outside chunks would be missed.
    Indexed,
    /// From start to end, no summary needed.
    Streamed,
}

/// The path a read actually took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReadPath {
    /// Through the summary's chunk indexes: only chunks holding wanted channels and times.
    Indexed,
    /// Every record from start to end.
    Streamed,
}

/// How to read a file. `Default` gives: automatic path, lenient about damage, no CRC checks, whole
/// time range, 1 GiB record length limit.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// Which read path to take.
    pub mode: ReadMode,
    /// Turn any damage (truncation, corrupt chunk, bad CRC) into [`IngestError::Damaged`].
    pub strict: bool,
    /// Check each chunk's CRC of its uncompressed content (when the writer stored one).
    pub verify_crc: bool,
    /// Keep only messages with `log_time >= start_ns`.
    pub start_ns: Option<i64>,
    /// Keep only messages with `log_time < end_ns`.
    pub end_ns: Option<i64>,
    /// Largest record or decompressed chunk accepted, in bytes: the guard against corrupt lengths.
    pub record_length_limit: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            mode: ReadMode::Auto,
            strict: false,
            verify_crc: false,
            start_ns: None,
            end_ns: None,
            record_length_limit: DEFAULT_RECORD_LENGTH_LIMIT,
        }
    }
}

/// One message as stored, borrowed from the map or the current chunk buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawMessage<'a> {
    /// Channel id.
    pub channel_id: u16,
    /// Sequence number.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Serialized message.
    pub data: &'a [u8],
    /// Byte offset of the top-level record holding the message (its chunk, when chunked).
    pub record_offset: u64,
}

/// What a read saw, besides the messages.
#[derive(Debug, Clone, Serialize)]
pub struct ReadReport {
    /// The path that ran.
    pub path: ReadPath,
    /// Why the automatic mode fell back to streaming, if it did.
    pub fallback_reason: Option<String>,
    /// Messages delivered (after the time filter).
    pub messages: u64,
    /// Chunk records read.
    pub chunks: u64,
    /// Compression strings of the chunks read (`""` for none).
    pub compressions: BTreeSet<String>,
    /// Damage found, if any (never set under `strict`, which returns an error instead).
    pub damage: Option<Damage>,
}

/// Receives channels and messages during a read (internal iteration: messages borrow from the
/// reader's buffers, so they are lent to the sink rather than returned by an iterator).
pub trait MessageSink {
    /// Called once per channel, before any of its messages. Channels come from the summary on the
    /// indexed path and from Channel records, as met, on the streamed path. Ignored by default
    /// (each message carries its channel too).
    fn channel(&mut self, _channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        Ok(())
    }
    /// Called for each message; `channel` is `None` when no Channel record defines its id.
    fn message(
        &mut self,
        channel: Option<&Arc<ChannelInfo>>,
        message: &RawMessage<'_>,
    ) -> Result<(), IngestError>;
    /// Whether messages of this channel are wanted at all (lets the indexed path skip chunks).
    fn wants(&self, _channel: &ChannelInfo) -> bool {
        true
    }
    /// How many messages the channel should have, from the statistics (indexed path, whole time
    /// range only), bounded by what the chunks can hold and by [`EXPECT_MAX`]. A hint from
    /// claims in the file: lets a sink reserve its columns once, never a promise.
    fn expect_messages(&mut self, _channel_id: u16, _count: u64) {}
}

/// Message order requested from the indexed path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Order {
    /// Chunks in file order, records in chunk order (the same order the streamed path gives).
    File,
    /// By log time, ties in file order.
    LogTime,
}

/// Bytes on each side of a released range also dropped: wider than the kernel's fault-around
/// window (64 KiB by default).
const FAULT_AROUND: u64 = 256 << 10;

/// A memory-mapped MCAP file.
pub(crate) struct McapFile {
    path: PathBuf,
    map: Option<memmap2::Mmap>,
    /// Bytes held in memory instead of a map (tests).
    owned: Vec<u8>,
}

impl fmt::Debug for McapFile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("McapFile")
            .field("path", &self.path)
            .field("len", &self.bytes().len())
            .finish()
    }
}

/// Reads every message of `path` through `sink`.
///
/// With [`ReadMode::Indexed`] (or `Auto` on an indexed file) messages come in log-time order, ties
/// in file order; streamed, in file order. This is the raw level the conformance tests check.
pub fn read_messages(
    path: &Path,
    options: &ReadOptions,
    sink: &mut dyn MessageSink,
) -> Result<ReadReport, IngestError> {
    McapFile::open(path)?.read(options, Order::LogTime, sink)
}

/// The channels of `path`, without reading messages: from the summary on an indexed file (no
/// chunk is decompressed), else from every Channel record met walking the file.
pub fn read_channels(path: &Path) -> Result<Vec<Arc<ChannelInfo>>, IngestError> {
    struct Channels(Vec<Arc<ChannelInfo>>);
    impl MessageSink for Channels {
        fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
            self.0.push(channel.clone());
            Ok(())
        }
        fn message(
            &mut self,
            _channel: Option<&Arc<ChannelInfo>>,
            _message: &RawMessage<'_>,
        ) -> Result<(), IngestError> {
            Ok(())
        }
        fn wants(&self, _channel: &ChannelInfo) -> bool {
            false
        }
    }
    let mut sink = Channels(Vec::new());
    McapFile::open(path)?.read(&ReadOptions::default(), Order::File, &mut sink)?;
    Ok(sink.0)
}

impl McapFile {
    /// Opens and maps `path`.
    pub(crate) fn open(path: &Path) -> Result<Self, IngestError> {
        let io = |source| IngestError::Io {
            path: path.into(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let map = if len == 0 {
            None
        } else {
            // SAFETY: the map is read-only; a file truncated by another process while mapped
            // would fault, the usual and documented risk of reading logs by memory map.
            Some(unsafe { memmap2::Mmap::map(&file) }.map_err(io)?)
        };
        Ok(McapFile {
            path: path.into(),
            map,
            owned: Vec::new(),
        })
    }

    #[cfg(test)]
    pub(crate) fn from_bytes(name: &str, bytes: Vec<u8>) -> Self {
        McapFile {
            path: PathBuf::from(name),
            map: None,
            owned: bytes,
        }
    }

    pub(crate) fn bytes(&self) -> &[u8] {
        self.map.as_deref().unwrap_or(&self.owned)
    }

    /// Drops the mapped pages of `[*released, upto)` from this process's resident set once 16 MiB
    /// have been read past, so a long read keeps the map's footprint small (the pages stay in the
    /// page cache and fault back in from the file if touched again).
    pub(crate) fn release(&self, upto: usize, released: &mut usize) {
        const STEP: usize = 16 << 20;
        const PAGE: usize = 4096;
        let Some(map) = self.map.as_ref() else {
            return;
        };
        let upto = upto.min(map.len()) / PAGE * PAGE;
        if upto >= *released + STEP {
            // SAFETY: the map is a read-only file mapping; MADV_DONTNEED on it only drops
            // resident pages, which fault back in with the same file content. Errors (e.g. a
            // larger page size) only mean the pages stay resident.
            let _ = unsafe {
                map.unchecked_advise_range(
                    memmap2::UncheckedAdvice::DontNeed,
                    *released,
                    upto - *released,
                )
            };
            *released = upto;
        }
    }

    /// Drops the mapped pages of `[start, start + len)`, widened by [`FAULT_AROUND`] on each side,
    /// from the resident set. Log-time order reads chunks out of file order, so `release`'s
    /// running mark does not apply there. The widening is there because the kernel maps a window
    /// of neighbouring pages on each fault ("fault-around", 64 KiB by default): reading a chunk
    /// maps the tail of the record before it, probing an index maps its neighbours. Dropping a
    /// page that is still wanted costs only a fault: it comes back with the same file content.
    pub(crate) fn release_range(&self, start: u64, len: u64) {
        const PAGE: usize = 4096;
        let Some(map) = self.map.as_ref() else {
            return;
        };
        let start = usize::try_from(start.saturating_sub(FAULT_AROUND)).unwrap_or(usize::MAX);
        let len = usize::try_from(len.saturating_add(2 * FAULT_AROUND)).unwrap_or(usize::MAX);
        let end = start.saturating_add(len).min(map.len());
        let start = start / PAGE * PAGE;
        if end > start {
            // SAFETY: a read-only file mapping: MADV_DONTNEED only drops resident pages, which
            // fault back in with the same file content if touched again (a message delivered
            // straight from the map stays valid). Errors only mean the pages stay resident.
            let _ = unsafe {
                map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, start, end - start)
            };
        }
    }

    /// Drops the mapped pages near `offset`, after a small probe there (an index record's header).
    fn release_around(&self, offset: u64) {
        self.release_range(offset, 64);
    }

    fn check_magic(&self) -> Result<(), IngestError> {
        let buf = self.bytes();
        if buf.len() < MAGIC.len() || &buf[..MAGIC.len()] != MAGIC {
            let found: String = buf
                .iter()
                .take(8)
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(" ");
            return Err(IngestError::BadMagic {
                path: self.path.as_path().into(),
                found: if found.is_empty() {
                    "(empty file)".into()
                } else {
                    found
                },
            });
        }
        Ok(())
    }

    /// The footer's `summary_start`, when the footer is intact.
    pub(crate) fn summary_start(&self) -> Option<u64> {
        wire::footer(self.bytes(), MAGIC)
            .ok()
            .map(|(_, start)| start)
    }

    /// Reads the summary with the record length limit. `Ok(None)`: complete file without summary.
    pub(crate) fn summary(&self, limit: u64) -> Result<Option<Summary>, String> {
        wire::summary(self.bytes(), MAGIC, limit)
    }

    /// Reads the file through `sink` with the path `options.mode` asks for.
    pub(crate) fn read(
        &self,
        options: &ReadOptions,
        order: Order,
        sink: &mut dyn MessageSink,
    ) -> Result<ReadReport, IngestError> {
        self.check_magic()?;
        let mut fallback_reason = None;
        let report = if options.mode == ReadMode::Streamed {
            self.read_streamed(options, sink)?
        } else {
            match self.indexable(options.record_length_limit) {
                Ok(summary) => self.read_indexed(&summary, options, order, sink)?,
                Err(reason) if options.mode == ReadMode::Indexed => {
                    return Err(IngestError::IndexUnavailable {
                        path: self.path.as_path().into(),
                        reason,
                    })
                }
                Err(reason) => {
                    fallback_reason = Some(reason);
                    self.read_streamed(options, sink)?
                }
            }
        };
        let report = ReadReport {
            fallback_reason,
            ..report
        };
        if options.strict {
            if let Some(damage) = report.damage {
                return Err(IngestError::Damaged {
                    path: self.path.as_path().into(),
                    damage: Box::new(damage),
                });
            }
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Eq)]
    struct Msg(u16, u32, u64, u64, Vec<u8>);

    #[derive(Default)]
    struct Collect(Vec<Msg>);

    impl MessageSink for Collect {
        fn message(
            &mut self,
            _: Option<&Arc<ChannelInfo>>,
            m: &RawMessage<'_>,
        ) -> Result<(), IngestError> {
            self.0.push(Msg(
                m.channel_id,
                m.sequence,
                m.log_time,
                m.publish_time,
                m.data.to_vec(),
            ));
            Ok(())
        }
    }

    const N: u32 = 120;

    /// A small multi-chunk file: two JSON channels, 120 messages, chunks of ~400 bytes.
    fn small_file(compression: Option<mcap::Compression>) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(400))
            .compression_threads(0)
            .create(&mut out)
            .unwrap();
        let schema = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let a = w
            .add_channel(schema, "/a", "json", &Default::default())
            .unwrap();
        let b = w
            .add_channel(schema, "/b", "json", &Default::default())
            .unwrap();
        for i in 0..N {
            let header = mcap::records::MessageHeader {
                channel_id: if i % 3 == 0 { b } else { a },
                sequence: i,
                log_time: 1000 + u64::from(i) * 10,
                publish_time: 999 + u64::from(i) * 10,
            };
            let data = format!("{{\"v\":{},\"k\":{}}}", f64::from(i) * 0.5, i % 7);
            w.write_to_known_channel(&header, data.as_bytes()).unwrap();
        }
        w.finish().unwrap();
        drop(w);
        out.into_inner()
    }

    fn read(
        bytes: Vec<u8>,
        mode: ReadMode,
        strict: bool,
    ) -> Result<(Vec<Msg>, ReadReport), IngestError> {
        let file = McapFile::from_bytes("test.mcap", bytes);
        let mut sink = Collect::default();
        let options = ReadOptions {
            mode,
            strict,
            verify_crc: true,
            ..ReadOptions::default()
        };
        let r = file.read(&options, Order::File, &mut sink)?;
        Ok((sink.0, r))
    }

    /// A file whose messages share log times (in pairs, and out of order), so chunk boundaries
    /// fall between messages of the same time and chunks overlap in time.
    fn tied_file(times: impl Fn(u32) -> u64) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(300))
            .create(&mut out)
            .unwrap();
        let schema = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let a = w
            .add_channel(schema, "/a", "json", &Default::default())
            .unwrap();
        for i in 0..N {
            let t = times(i);
            let header = mcap::records::MessageHeader {
                channel_id: a,
                sequence: i,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, format!("{{\"i\":{i}}}").as_bytes())
                .unwrap();
        }
        w.finish().unwrap();
        drop(w);
        out.into_inner()
    }

    #[test]
    fn log_time_order_keeps_ties_in_file_order_across_chunk_boundaries() {
        let pairs = |i: u32| 1000 + u64::from(i / 2) * 10;
        let shuffled = |i: u32| 1000 + u64::from((i * 37) % 60 / 2) * 10;
        let steps = |i: u32| 1000 + u64::from(i / 9) * 10;
        for (k, times) in [&pairs as &dyn Fn(u32) -> u64, &shuffled, &steps]
            .into_iter()
            .enumerate()
        {
            let file = McapFile::from_bytes("tied.mcap", tied_file(times));
            let options = ReadOptions::default();
            let mut in_file = Collect::default();
            let r = file.read(&options, Order::File, &mut in_file).unwrap();
            assert!(r.chunks > 5, "multi-chunk: {}", r.chunks);
            let mut by_time = Collect::default();
            file.read(&options, Order::LogTime, &mut by_time).unwrap();
            let mut want = in_file.0.clone();
            want.sort_by_key(|m| m.2); // stable: ties stay in file order
            let first = by_time.0.iter().zip(&want).position(|(a, b)| a != b);
            assert_eq!(
                (by_time.0.len(), first),
                (want.len(), None),
                "variant {k}: first difference at {first:?}: {:?} vs {:?}",
                first.map(|i| &by_time.0[i]),
                first.map(|i| &want[i])
            );
        }
    }

    #[test]
    fn cut_at_every_offset_gives_a_prefix_or_an_error() {
        for compression in [
            Some(mcap::Compression::Zstd),
            Some(mcap::Compression::Lz4),
            None,
        ] {
            let bytes = small_file(compression);
            let (all, report) = read(bytes.clone(), ReadMode::Auto, true).unwrap();
            assert_eq!(all.len(), N as usize);
            assert!(report.chunks > 5, "multi-chunk: {}", report.chunks);
            assert_eq!(report.path, ReadPath::Indexed);
            let mut best = 0;
            for cut in 0..bytes.len() {
                let part = bytes[..cut].to_vec();
                match read(part.clone(), ReadMode::Auto, false) {
                    Ok((got, r)) => {
                        assert_eq!(got[..], all[..got.len()], "cut at {cut}: not a prefix");
                        assert!(r.damage.is_some(), "cut at {cut}: damage not reported");
                        best = best.max(got.len());
                    }
                    Err(IngestError::BadMagic { .. }) => assert!(cut < 8, "cut at {cut}"),
                    Err(e) => panic!("cut at {cut}: {e}"),
                }
                assert!(
                    read(part, ReadMode::Streamed, true).is_err(),
                    "strict accepts a cut at {cut}"
                );
            }
            assert_eq!(best, N as usize, "a cut in the summary keeps every message");
        }
    }

    #[test]
    fn flipped_bytes_give_a_subsequence_or_an_error() {
        let bytes = small_file(Some(mcap::Compression::Zstd));
        let (all, _) = read(bytes.clone(), ReadMode::Streamed, true).unwrap();
        for i in 0..bytes.len() {
            let modes: &[ReadMode] = if i % 4 == 0 {
                &[ReadMode::Auto, ReadMode::Streamed]
            } else {
                &[ReadMode::Auto]
            };
            for &mode in modes {
                let mut bad = bytes.clone();
                bad[i] ^= 0x5a;
                if let Ok((got, _)) = read(bad, mode, false) {
                    // Every message delivered is one of the originals, in order.
                    let mut it = all.iter();
                    for m in &got {
                        assert!(
                            it.any(|o| o == m),
                            "flip at {i} ({mode:?}): message {m:?} is not original"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn real_multi_chunk_file_cut_at_many_offsets() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/data/mcap/crate-testdata/compressed.mcap"
        );
        let bytes = std::fs::read(path).unwrap();
        let (all, _) = read(bytes.clone(), ReadMode::Streamed, true).unwrap();
        assert_eq!(all.len(), 826);
        let mut last = 0;
        for k in 0..400 {
            let cut = 8 + k * (bytes.len() - 8) / 400 + k % 13;
            let (got, r) = read(bytes[..cut].to_vec(), ReadMode::Auto, false).unwrap();
            assert_eq!(got[..], all[..got.len()], "cut at {cut}");
            assert!(r.damage.is_some());
            assert!(
                got.len() >= last,
                "cut at {cut}: fewer messages than a shorter cut"
            );
            last = got.len();
        }
        assert!(last > 800);
    }
}
