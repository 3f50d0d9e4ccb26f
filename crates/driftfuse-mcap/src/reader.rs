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

use crate::error::{Damage, IngestError};
use crate::wire::{self, frame, ChunkRec, Summary};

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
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

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaInfo {
    /// Schema id.
    pub id: u16,
    /// Schema name, e.g. `sensor_msgs/msg/Imu`.
    pub name: String,
    /// Schema encoding, e.g. `ros2msg`.
    pub encoding: String,
    /// Schema data (text or a serialized descriptor).
    pub data: Vec<u8>,
}

/// A channel record, linked to its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding, e.g. `cdr`.
    pub message_encoding: String,
    /// The schema, `None` for schema id 0.
    pub schema: Option<Arc<SchemaInfo>>,
    /// The channel's metadata map (e.g. `unit`), as stored.
    pub metadata: BTreeMap<String, String>,
}

impl ChannelInfo {
    /// The schema's name, or empty.
    pub fn schema_name(&self) -> &str {
        self.schema.as_ref().map_or("", |s| s.name.as_str())
    }
    /// The schema's encoding, or empty for a schemaless channel.
    pub fn schema_encoding(&self) -> &str {
        self.schema.as_ref().map_or("", |s| s.encoding.as_str())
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
    /// indexed path and from Channel records, as met, on the streamed path.
    fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError>;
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

    /// A summary fit for indexed reading, or why there is none.
    fn indexable(&self, limit: u64) -> Result<Summary, String> {
        match self.summary(limit) {
            Err(e) => Err(format!("the summary cannot be read ({e})")),
            Ok(None) => Err("the file has no summary".into()),
            Ok(Some(s)) if s.chunk_indexes.is_empty() => Err(
                "the summary has no chunk indexes (messages outside chunks are only found by streaming)"
                    .into(),
            ),
            Ok(Some(s)) => {
                // Every channel a chunk index names must be known from the summary.
                for ci in &s.chunk_indexes {
                    if let Some(id) = ci
                        .message_index_offsets
                        .keys()
                        .find(|id| !s.channels.contains_key(id))
                    {
                        return Err(format!(
                            "the summary does not repeat channel {id}, which chunk at byte {} holds",
                            ci.chunk_start_offset
                        ));
                    }
                }
                if s.channels.is_empty() {
                    return Err("the summary repeats no channels".into());
                }
                if let Some(reason) = self.unindexed_messages(&s) {
                    return Err(reason);
                }
                Ok(s)
            }
        }
    }

    /// Why the indexed path could miss messages, or `None` when it cannot.
    ///
    /// The indexed path reads only the chunks the summary lists, so a Message record stored
    /// outside every chunk would be dropped. Statistics counts cannot rule that out (they are
    /// optional and may be wrong), so the rule is structural: walk the top-level record framing
    /// of the data section, from the header to the Data End record (or the summary start),
    /// jumping over each listed chunk by its indexed length and over every other record by its
    /// length prefix. Only one 9-byte record header is read per record and no chunk is
    /// decompressed. Any top-level Message record, or framing that cannot be walked (damage:
    /// then none can be ruled out), makes the read stream instead.
    fn unindexed_messages(&self, s: &Summary) -> Option<String> {
        let reason = self.walk_data_section(s);
        // The walk touched a record header every few hundred KiB of the file: none of it is
        // needed until the read proper, so none of it stays resident.
        self.release_range(0, u64::MAX);
        reason
    }

    fn walk_data_section(&self, s: &Summary) -> Option<String> {
        let buf = self.bytes();
        let chunks: BTreeMap<u64, u64> = s
            .chunk_indexes
            .iter()
            .map(|ci| (ci.chunk_start_offset, ci.chunk_length))
            .collect();
        let data_end = self
            .summary_start()
            .filter(|&at| at > 0)
            .map_or(buf.len(), |at| usize::try_from(at).unwrap_or(usize::MAX))
            .min(buf.len());
        let cannot_walk = |pos: usize| {
            format!(
                "the data section's record framing cannot be walked at byte {pos} (damaged), \
                 so messages outside chunks cannot be ruled out"
            )
        };
        let mut pos = MAGIC.len();
        let mut released = 0;
        while pos < data_end {
            self.release(pos, &mut released);
            if let Some(&len) = chunks.get(&(pos as u64)) {
                match usize::try_from(len)
                    .ok()
                    .filter(|&l| l >= 9)
                    .and_then(|l| pos.checked_add(l))
                    .filter(|&e| e <= data_end)
                {
                    Some(end) => {
                        pos = end;
                        continue;
                    }
                    None => return Some(cannot_walk(pos)),
                }
            }
            let Some((opcode, _, end)) = frame(buf, pos).filter(|&(_, _, e)| e <= data_end) else {
                return Some(cannot_walk(pos));
            };
            match opcode {
                op::MESSAGE => {
                    return Some(format!(
                        "the data section holds a message record outside chunks (at byte {pos}), \
                         which only streaming reads"
                    ))
                }
                op::DATA_END | op::FOOTER => return None,
                _ => pos = end,
            }
        }
        None
    }

    fn read_streamed(
        &self,
        options: &ReadOptions,
        sink: &mut dyn MessageSink,
    ) -> Result<ReadReport, IngestError> {
        let buf = self.bytes();
        let mut st = State::new(self, options, ReadPath::Streamed);
        let mut pos = MAGIC.len();
        let mut ended = false;
        let mut released = 0;
        while pos < buf.len() {
            self.release(pos, &mut released);
            let Some((opcode, body, end)) = frame(buf, pos) else {
                let reason = truncated_reason(buf, pos);
                if is_chunk_at(buf, pos) {
                    let rest = buf.get(pos + 9..).unwrap_or(&[]);
                    let recovered = st.partial_chunk(pos as u64, rest, sink)?;
                    st.stop(
                        pos,
                        format!("{reason}; {recovered} messages recovered from the cut chunk"),
                        true,
                    );
                } else {
                    st.stop(pos, reason, false);
                }
                break;
            };
            let offset = pos as u64;
            // Records that get parsed or handed on are bounded; others (attachments, metadata)
            // are skipped in place in the map, whatever their size.
            if matches!(opcode, op::MESSAGE | op::SCHEMA | op::CHANNEL) {
                st.check_len("record", offset, body.len() as u64)?;
            }
            match opcode {
                op::CHUNK => {
                    let mut chunk_buf = std::mem::take(&mut st.chunk_buf);
                    let result = st.chunk(offset, body, &mut chunk_buf, sink);
                    st.chunk_buf = chunk_buf;
                    result?;
                }
                op::MESSAGE | op::SCHEMA | op::CHANNEL => {
                    if let Err(reason) = st.inner_record(opcode, body, offset, sink)? {
                        st.stop(pos, reason, false);
                        break;
                    }
                }
                op::DATA_END | op::FOOTER => {
                    ended = true;
                    break;
                }
                _ => {}
            }
            pos = end;
        }
        if st.damage.is_none() && !ended {
            st.stop(
                buf.len(),
                "the file ends without a data end record (cut at a record boundary)".into(),
                false,
            );
        }
        if st.damage.is_none() && !buf.ends_with(MAGIC) {
            st.stop(
                buf.len(),
                "the summary or footer is cut off (all messages were read)".into(),
                false,
            );
        }
        Ok(st.finish())
    }

    fn read_indexed(
        &self,
        summary: &Summary,
        options: &ReadOptions,
        order: Order,
        sink: &mut dyn MessageSink,
    ) -> Result<ReadReport, IngestError> {
        let buf = self.bytes();
        let mut st = State::new(self, options, ReadPath::Indexed);
        let mut ids: Vec<u16> = summary.channels.keys().copied().collect();
        ids.sort_unstable();
        let mut wanted = BTreeSet::new();
        for id in ids {
            let info = summary.channels[&id].clone();
            if sink.wants(&info) {
                wanted.insert(id);
            }
            sink.channel(&info)?;
            st.set_channel(info);
        }
        // A chunk listed twice (a corrupt or odd summary) is read once.
        let mut unique: Vec<&mcap::records::ChunkIndex> = summary.chunk_indexes.iter().collect();
        unique.sort_by_key(|ci| ci.chunk_start_offset);
        unique.dedup_by_key(|ci| ci.chunk_start_offset);
        if let (Some(stats), None, None) = (&summary.stats, options.start_ns, options.end_ns) {
            // A message record takes at least 31 bytes: bound corrupt counts by the chunk sizes,
            // and by EXPECT_MAX, since the summary's sizes are only claims.
            let room: u64 = unique
                .iter()
                .map(|ci| ci.uncompressed_size.min(options.record_length_limit) / 31)
                .fold(0, u64::saturating_add);
            for (&id, &count) in &stats.channel_message_counts {
                if wanted.contains(&id) {
                    sink.expect_messages(id, count.min(room).min(EXPECT_MAX));
                }
            }
        }
        let (lo, hi) = st.bounds;
        let mut chunks: Vec<&mcap::records::ChunkIndex> = unique
            .into_iter()
            .filter(|ci| {
                let has_wanted = ci.message_index_offsets.is_empty()
                    || ci.message_index_offsets.iter().any(|(id, &at)| {
                        let has = wanted.contains(id) && index_has_entries(buf, at);
                        // The probe faulted in the map around `at`: give those pages back now,
                        // or a long file's indexes would stay resident all through the read.
                        self.release_around(at);
                        has
                    });
                has_wanted && ci.message_end_time >= lo && ci.message_start_time < hi
            })
            .collect();
        match order {
            Order::File => chunks.sort_by_key(|ci| ci.chunk_start_offset),
            Order::LogTime => {
                chunks.sort_by_key(|ci| (ci.message_start_time, ci.chunk_start_offset))
            }
        }
        let mut i = 0;
        let mut released = 0;
        while i < chunks.len() {
            if order == Order::File {
                let ci = chunks[i];
                self.release(ci.chunk_start_offset as usize, &mut released);
                if let Some(body) = st.indexed_chunk_body(buf, ci) {
                    let mut chunk_buf = std::mem::take(&mut st.chunk_buf);
                    let result = st.chunk(ci.chunk_start_offset, body, &mut chunk_buf, sink);
                    st.chunk_buf = chunk_buf;
                    result?;
                }
                i += 1;
                continue;
            }
            // Log-time order: chunks whose log-time ranges overlap are merged as one group.
            // A chunk starting exactly where the group ends joins it only if it lies earlier in
            // the file than one of the group's chunks (ties are delivered in file order);
            // otherwise delivering the group first already gives that order. Without this,
            // writers that cut chunks between two messages of the same time would chain every
            // chunk of the file into one group, held in memory at once.
            let mut j = i + 1;
            let mut group_end = chunks[i].message_end_time;
            let mut group_last_offset = chunks[i].chunk_start_offset;
            while j < chunks.len()
                && (chunks[j].message_start_time < group_end
                    || (chunks[j].message_start_time == group_end
                        && chunks[j].chunk_start_offset < group_last_offset))
            {
                group_end = group_end.max(chunks[j].message_end_time);
                group_last_offset = group_last_offset.max(chunks[j].chunk_start_offset);
                j += 1;
            }
            // Collected in file order, so the collector's stable sort keeps ties in file order.
            let mut group: Vec<&mcap::records::ChunkIndex> = chunks[i..j].to_vec();
            group.sort_by_key(|ci| ci.chunk_start_offset);
            let mut collector = Collector::default();
            for ci in &group {
                if let Some(body) = st.indexed_chunk_body(buf, ci) {
                    let mut chunk_buf = std::mem::take(&mut st.chunk_buf);
                    let result =
                        st.chunk(ci.chunk_start_offset, body, &mut chunk_buf, &mut collector);
                    st.chunk_buf = chunk_buf;
                    result?;
                }
            }
            collector.deliver(sink)?;
            // The group's messages were copied into the collector's arena: its chunks' mapped
            // pages are not read again, so they leave the resident set (as in file order).
            // Their message indexes follow them and were probed: those pages go too.
            for ci in &chunks[i..j] {
                self.release_range(
                    ci.chunk_start_offset,
                    ci.chunk_length.saturating_add(ci.message_index_length),
                );
            }
            i = j;
        }
        if let (Some(damage), Some(stats)) = (st.damage.as_mut(), summary.stats.as_ref()) {
            if options.start_ns.is_none()
                && options.end_ns.is_none()
                && wanted.len() == summary.channels.len()
            {
                damage.messages_lost = Some(stats.message_count.saturating_sub(st.messages));
            }
        }
        Ok(st.finish())
    }
}

/// A message kept for sorting: header fields plus where its bytes are in the arena.
struct Pending {
    channel: Option<Arc<ChannelInfo>>,
    channel_id: u16,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    start: usize,
    end: usize,
    record_offset: u64,
}

/// Collects a group of chunks' messages (copied into one arena) to deliver them in log-time order.
#[derive(Default)]
struct Collector {
    channels: Vec<Arc<ChannelInfo>>,
    pending: Vec<Pending>,
    arena: Vec<u8>,
}

impl Collector {
    fn deliver(mut self, sink: &mut dyn MessageSink) -> Result<(), IngestError> {
        for ch in &self.channels {
            sink.channel(ch)?;
        }
        // Stable: ties keep file order.
        self.pending.sort_by_key(|p| p.log_time);
        for p in &self.pending {
            let msg = RawMessage {
                channel_id: p.channel_id,
                sequence: p.sequence,
                log_time: p.log_time,
                publish_time: p.publish_time,
                data: &self.arena[p.start..p.end],
                record_offset: p.record_offset,
            };
            sink.message(p.channel.as_ref(), &msg)?;
        }
        Ok(())
    }
}

impl MessageSink for Collector {
    fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        self.channels.push(channel.clone());
        Ok(())
    }
    fn message(
        &mut self,
        channel: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        let start = self.arena.len();
        self.arena.extend_from_slice(m.data);
        self.pending.push(Pending {
            channel: channel.cloned(),
            channel_id: m.channel_id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            start,
            end: self.arena.len(),
            record_offset: m.record_offset,
        });
        Ok(())
    }
}

/// Reading state shared by both paths.
struct State<'f> {
    file: &'f McapFile,
    path: ReadPath,
    schemas: Vec<Option<Arc<SchemaInfo>>>,
    channels: Vec<Option<Arc<ChannelInfo>>>,
    limit: u64,
    verify_crc: bool,
    bounds: (u64, u64),
    messages: u64,
    chunks: u64,
    compressions: BTreeSet<String>,
    damage: Option<Damage>,
    chunk_buf: Vec<u8>,
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

impl<'f> State<'f> {
    fn new(file: &'f McapFile, options: &ReadOptions, path: ReadPath) -> Self {
        let lo = options.start_ns.map_or(0, |t| t.max(0) as u64);
        let hi = options.end_ns.map_or(u64::MAX, |t| t.max(0) as u64);
        State {
            file,
            path,
            schemas: Vec::new(),
            channels: Vec::new(),
            limit: options.record_length_limit,
            verify_crc: options.verify_crc,
            bounds: (lo, hi),
            messages: 0,
            chunks: 0,
            compressions: BTreeSet::new(),
            damage: None,
            chunk_buf: Vec::new(),
            zstd: None,
        }
    }

    fn finish(mut self) -> ReadReport {
        if let Some(d) = self.damage.as_mut() {
            d.messages_read = self.messages;
        }
        ReadReport {
            path: self.path,
            fallback_reason: None,
            messages: self.messages,
            chunks: self.chunks,
            compressions: self.compressions,
            damage: self.damage,
        }
    }

    fn check_len(&self, what: &str, offset: u64, length: u64) -> Result<(), IngestError> {
        if length > self.limit {
            return Err(IngestError::RecordTooLong {
                path: self.file.path.as_path().into(),
                what: what.into(),
                offset,
                length,
                limit: self.limit,
            });
        }
        Ok(())
    }

    /// Reading stops here: record the damage.
    fn stop(&mut self, offset: usize, reason: String, chunk_lost: bool) {
        let total = self.file.bytes().len();
        let lost = u64::from(chunk_lost);
        match self.damage.as_mut() {
            Some(d) => {
                d.chunks_lost += lost;
                d.bytes_unread = (total - offset.min(total)) as u64;
            }
            None => {
                self.damage = Some(Damage {
                    offset: offset as u64,
                    reason,
                    messages_read: 0,
                    chunks_lost: lost,
                    messages_lost: None,
                    bytes_unread: (total - offset.min(total)) as u64,
                })
            }
        }
    }

    /// A chunk was skipped but reading goes on.
    fn skip_chunk(&mut self, offset: u64, reason: String) {
        match self.damage.as_mut() {
            Some(d) => d.chunks_lost += 1,
            None => {
                self.damage = Some(Damage {
                    offset,
                    reason,
                    messages_read: 0,
                    chunks_lost: 1,
                    messages_lost: None,
                    bytes_unread: 0,
                })
            }
        }
    }

    fn set_channel(&mut self, info: Arc<ChannelInfo>) {
        let id = usize::from(info.id);
        if self.channels.len() <= id {
            self.channels.resize(id + 1, None);
        }
        self.channels[id] = Some(info);
    }

    fn channel(&self, id: u16) -> Option<&Arc<ChannelInfo>> {
        self.channels.get(usize::from(id)).and_then(|c| c.as_ref())
    }

    /// Handles a Schema, Channel or Message record (top level or inside a chunk). The outer
    /// `Err` is fatal (from the sink); the inner `Err` is damage with its reason.
    fn inner_record(
        &mut self,
        opcode: u8,
        body: &[u8],
        record_offset: u64,
        sink: &mut dyn MessageSink,
    ) -> Result<Result<(), String>, IngestError> {
        match opcode {
            op::MESSAGE => {
                let Some(msg) = parse_message(body, record_offset) else {
                    return Ok(Err("a message record is shorter than its header".into()));
                };
                if msg.log_time < self.bounds.0 || msg.log_time >= self.bounds.1 {
                    return Ok(Ok(()));
                }
                self.messages += 1;
                let ch = self
                    .channels
                    .get(usize::from(msg.channel_id))
                    .and_then(|c| c.as_ref());
                sink.message(ch, &msg)?;
            }
            op::SCHEMA => match wire::schema(body) {
                Ok(schema) => {
                    if schema.id != 0 {
                        let id = usize::from(schema.id);
                        if self.schemas.len() <= id {
                            self.schemas.resize(id + 1, None);
                        }
                        if self.schemas[id].is_none() {
                            self.schemas[id] = Some(Arc::new(SchemaInfo {
                                id: schema.id,
                                name: schema.name.to_string(),
                                encoding: schema.encoding.to_string(),
                                data: schema.data.to_vec(),
                            }));
                        }
                    }
                }
                Err(e) => return Ok(Err(format!("a schema record is corrupt ({e})"))),
            },
            op::CHANNEL => match wire::channel(body) {
                Ok(ch) => {
                    if self.channel(ch.id).is_none() {
                        let schema = if ch.schema_id == 0 {
                            None
                        } else {
                            self.schemas
                                .get(usize::from(ch.schema_id))
                                .and_then(|s| s.clone())
                        };
                        let info = Arc::new(ChannelInfo {
                            id: ch.id,
                            topic: ch.topic.to_string(),
                            message_encoding: ch.message_encoding.to_string(),
                            schema,
                            metadata: ch.metadata,
                        });
                        sink.channel(&info)?;
                        self.set_channel(info);
                    }
                }
                Err(e) => return Ok(Err(format!("a channel record is corrupt ({e})"))),
            },
            _ => {}
        }
        Ok(Ok(()))
    }

    /// Decompresses and walks one chunk record. Corrupt content skips the chunk (damage);
    /// unknown compression and over-long chunks are fatal.
    fn chunk(
        &mut self,
        offset: u64,
        body: &[u8],
        out: &mut Vec<u8>,
        sink: &mut dyn MessageSink,
    ) -> Result<(), IngestError> {
        let header = match wire::chunk(body) {
            Ok(header) => header,
            Err(e) => {
                self.skip_chunk(offset, format!("the chunk header is corrupt ({e})"));
                return Ok(());
            }
        };
        self.chunks += 1;
        self.check_len("chunk (uncompressed)", offset, header.uncompressed_size)?;
        let content: &[u8] = match self.decompress(offset, &header, out)? {
            Ok(true) => out.as_slice(),
            Ok(false) => header.data,
            Err(reason) => {
                self.skip_chunk(offset, reason);
                return Ok(());
            }
        };
        self.compressions.insert(header.compression.to_string());
        if self.verify_crc && header.uncompressed_crc != 0 {
            let crc = crc32fast::hash(content);
            if crc != header.uncompressed_crc {
                self.skip_chunk(
                    offset,
                    format!(
                        "chunk CRC mismatch (stored {:08x}, computed {crc:08x})",
                        header.uncompressed_crc
                    ),
                );
                return Ok(());
            }
        }
        // Walk the records in the chunk (no magic inside).
        let mut pos = 0;
        while pos < content.len() {
            let Some((opcode, rec, end)) = frame(content, pos) else {
                self.skip_chunk(
                    offset,
                    format!("a record inside the chunk is cut at chunk byte {pos}"),
                );
                return Ok(());
            };
            if let Err(reason) = self.inner_record(opcode, rec, offset, sink)? {
                self.skip_chunk(offset, format!("{reason} inside the chunk"));
                return Ok(());
            }
            pos = end;
        }
        Ok(())
    }

    /// Recovers the complete messages of a chunk cut off by the end of the file (or by a corrupt
    /// length): decompresses what is there and walks the complete records. Returns how many.
    fn partial_chunk(
        &mut self,
        offset: u64,
        rest: &[u8],
        sink: &mut dyn MessageSink,
    ) -> Result<u64, IngestError> {
        let Some((compression, uncompressed_size, data)) = partial_chunk_header(rest) else {
            return Ok(0);
        };
        self.chunks += 1;
        self.compressions.insert(compression.to_string());
        let cap = uncompressed_size.min(self.limit) as usize;
        let mut out = Vec::new();
        let content: &[u8] = match compression {
            "" => &data[..data.len().min(cap)],
            "zstd" => {
                if let Ok(dec) = zstd::stream::read::Decoder::new(data) {
                    // An error is expected at the cut; the bytes before it are kept.
                    let _ = dec.take(cap as u64).read_to_end(&mut out);
                }
                &out
            }
            "lz4" => {
                if let Ok(dec) = lz4::Decoder::new(data) {
                    let _ = dec.take(cap as u64).read_to_end(&mut out);
                }
                &out
            }
            _ => &[],
        };
        let before = self.messages;
        let mut pos = 0;
        while let Some((opcode, rec, end)) = frame(content, pos) {
            if self.inner_record(opcode, rec, offset, sink)?.is_err() {
                break;
            }
            pos = end;
        }
        Ok(self.messages - before)
    }

    /// `Ok(true)`: content is in `out`; `Ok(false)`: uncompressed, use `data`; inner `Err`: damage.
    fn decompress(
        &mut self,
        offset: u64,
        header: &ChunkRec<'_>,
        out: &mut Vec<u8>,
    ) -> Result<Result<bool, String>, IngestError> {
        let data = header.data;
        let size = header.uncompressed_size as usize;
        match header.compression {
            "" => {
                if data.len() as u64 != header.uncompressed_size {
                    return Ok(Err(format!(
                        "uncompressed chunk holds {} bytes, its header says {}",
                        data.len(),
                        header.uncompressed_size
                    )));
                }
                Ok(Ok(false))
            }
            "zstd" => {
                // The output buffer is reserved in full (bulk decompression), so bound the claim
                // by what the compressed bytes can hold first: a zstd block takes at least 4
                // bytes (3-byte header, 1-byte RLE content) for at most 128 KiB of output.
                if header.uncompressed_size / ZSTD_MAX_RATIO > data.len() as u64 {
                    return Ok(Err(format!(
                        "zstd chunk of {} bytes cannot decompress to the {size} bytes its header \
                         claims (at most {} per compressed byte)",
                        data.len(),
                        ZSTD_MAX_RATIO
                    )));
                }
                // Check the frame's own size field before reserving anything.
                if let Ok(Some(declared)) = zstd::zstd_safe::get_frame_content_size(data) {
                    if declared != header.uncompressed_size {
                        return Ok(Err(format!(
                            "zstd frame holds {declared} bytes, the chunk header says {size}"
                        )));
                    }
                }
                out.clear();
                out.reserve(size);
                let dec = match self.zstd.as_mut() {
                    Some(d) => d,
                    None => match zstd::bulk::Decompressor::new() {
                        Ok(d) => self.zstd.insert(d),
                        Err(e) => return Ok(Err(format!("zstd init failed ({e})"))),
                    },
                };
                match dec.decompress_to_buffer(data, out) {
                    Ok(n) if n == size => Ok(Ok(true)),
                    Ok(n) => Ok(Err(format!(
                        "zstd chunk decompressed to {n} bytes, its header says {size}"
                    ))),
                    Err(e) => Ok(Err(format!("zstd chunk does not decompress ({e})"))),
                }
            }
            "lz4" => {
                out.clear();
                let dec = match lz4::Decoder::new(data) {
                    Ok(d) => d,
                    Err(e) => return Ok(Err(format!("lz4 chunk does not decompress ({e})"))),
                };
                // Grow with the output rather than trusting the header's size up front.
                let mut limited = dec.take(header.uncompressed_size.saturating_add(1));
                match limited.read_to_end(out) {
                    Ok(n) if n == size => Ok(Ok(true)),
                    Ok(n) => Ok(Err(format!(
                        "lz4 chunk decompresses to {n} bytes, its header says {size}"
                    ))),
                    Err(e) => Ok(Err(format!("lz4 chunk does not decompress ({e})"))),
                }
            }
            other => Err(IngestError::UnknownCompression {
                path: self.file.path.as_path().into(),
                offset,
                compression: other.into(),
            }),
        }
    }

    /// The chunk record body a chunk index points at, or `None` (damage recorded).
    fn indexed_chunk_body<'b>(
        &mut self,
        buf: &'b [u8],
        ci: &mcap::records::ChunkIndex,
    ) -> Option<&'b [u8]> {
        let pos = ci.chunk_start_offset as usize;
        match frame(buf, pos) {
            Some((op::CHUNK, body, _)) => Some(body),
            _ => {
                self.skip_chunk(
                    ci.chunk_start_offset,
                    "the chunk index points at no complete chunk record".into(),
                );
                None
            }
        }
    }
}

/// Whether the MessageIndex record at `offset` lists any message (writers such as Go's emit an
/// empty index for every known channel). Unreadable: assume it does.
fn index_has_entries(buf: &[u8], offset: u64) -> bool {
    let Ok(pos) = usize::try_from(offset) else {
        return true;
    };
    match frame(buf, pos) {
        // Body: channel_id u16, then the byte length (u32) of the (timestamp, offset) pairs.
        Some((op::MESSAGE_INDEX, body, _)) if body.len() >= 6 => body[2..6] != [0, 0, 0, 0],
        _ => true,
    }
}

fn is_chunk_at(buf: &[u8], pos: usize) -> bool {
    buf.get(pos) == Some(&op::CHUNK)
}

fn truncated_reason(buf: &[u8], pos: usize) -> String {
    let name = match buf.get(pos) {
        Some(&op::CHUNK) => "a chunk record",
        Some(&op::MESSAGE) => "a message record",
        Some(_) => "a record",
        None => "the file",
    };
    format!("{name} is cut off or has a corrupt length (the file is truncated or damaged)")
}

/// The compression, uncompressed size and available compressed bytes of a possibly cut chunk body.
fn partial_chunk_header(rest: &[u8]) -> Option<(&str, u64, &[u8])> {
    let u64_at = |i: usize| -> Option<u64> {
        let b = rest.get(i..i + 8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Some(u64::from_le_bytes(a))
    };
    // message_start_time, message_end_time, uncompressed_size, uncompressed_crc (u32).
    let uncompressed_size = u64_at(16)?;
    let len_bytes = rest.get(28..32)?;
    let clen =
        u32::from_le_bytes([len_bytes[0], len_bytes[1], len_bytes[2], len_bytes[3]]) as usize;
    let name_end = 32usize.checked_add(clen)?;
    let compression = std::str::from_utf8(rest.get(32..name_end)?).ok()?;
    let compressed_size = u64_at(name_end)?;
    let data = rest.get(name_end + 8..)?;
    let n = usize::try_from(compressed_size)
        .unwrap_or(usize::MAX)
        .min(data.len());
    Some((compression, uncompressed_size, &data[..n]))
}

/// Parses a Message record body by hand (fixed 22-byte header): no allocation.
fn parse_message(body: &[u8], record_offset: u64) -> Option<RawMessage<'_>> {
    if body.len() < 22 {
        return None;
    }
    let u64_at = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&body[i..i + 8]);
        u64::from_le_bytes(b)
    };
    Some(RawMessage {
        channel_id: u16::from_le_bytes([body[0], body[1]]),
        sequence: u32::from_le_bytes([body[2], body[3], body[4], body[5]]),
        log_time: u64_at(6),
        publish_time: u64_at(14),
        data: &body[22..],
        record_offset,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Eq)]
    struct Msg(u16, u32, u64, u64, Vec<u8>);

    #[derive(Default)]
    struct Collect(Vec<Msg>);

    impl MessageSink for Collect {
        fn channel(&mut self, _: &Arc<ChannelInfo>) -> Result<(), IngestError> {
            Ok(())
        }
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
