//! The MCAP file writer behind [`super::McapFileWriter`]: records are appended to an in-memory
//! chunk and each chunk is compressed in one call when it is full.
//!
//! Why not `mcap::Writer`: mcap 0.26 streams every record into its compressor as it is
//! written, about six small writes a message (opcode, length, each header field, the data),
//! and each write is a call into zstd. On the simulator's 5.7 million messages that per-call
//! work cost more than the compression itself (about a quarter of the simulator's time).
//! Here a message is one append to a buffer, and zstd or LZ4 sees a whole chunk at once.
//!
//! The layout is what `mcap::Writer` writes with its defaults: the Header; chunks holding the
//! Schema and Channel records as they are registered, then the messages, each chunk followed by
//! its Message Index records (one per channel with messages in it); Metadata and Attachment
//! records between chunks; Data End with the data section's CRC; a summary section (every
//! schema and channel again, Statistics, Chunk, Attachment and Metadata Indexes, one Summary
//! Offset per group) and the Footer with the summary's CRC. A chunk closes before the message
//! that would start past `chunk_size` bytes of records.

use std::collections::{BTreeMap, HashMap};
use std::io::{self, Write};

use mcap::records::op;

use super::records::{self as rec, Attachment, Channel, ChunkIndex, MessageHeader, Schema};
use super::ChunkCompression;

/// What the writer refused or failed at; [`super::McapFileWriter`] adds the path.
#[derive(Debug)]
pub(crate) enum Fault {
    Io(io::Error),
    TooLong,
    SchemaIdZero,
    UnknownSchema(u16),
    UnknownChannel(u16),
    ConflictingSchema(u16),
    ConflictingChannel(u16),
    TooManySchemas,
    TooManyChannels,
    /// An earlier write failed; the file is incomplete and stays so.
    Failed,
}

impl From<io::Error> for Fault {
    fn from(e: io::Error) -> Self {
        Fault::Io(e)
    }
}

impl From<rec::TooLong> for Fault {
    fn from(_: rec::TooLong) -> Self {
        Fault::TooLong
    }
}

/// Bytes out to the file, counted and hashed (the data section's CRC, later the summary's).
struct Sink<W: Write> {
    out: W,
    pos: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> Sink<W> {
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.out.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }
}

/// Chunk compression, with its context kept from chunk to chunk.
enum Codec {
    None,
    Zstd(Box<zstd::bulk::Compressor<'static>>),
    Lz4(u32),
}

impl Codec {
    fn new(c: ChunkCompression, level: u32) -> io::Result<Self> {
        Ok(match c {
            ChunkCompression::None => Codec::None,
            ChunkCompression::Zstd => {
                let level = i32::try_from(level).unwrap_or(i32::MAX);
                Codec::Zstd(Box::new(zstd::bulk::Compressor::new(level)?))
            }
            ChunkCompression::Lz4 => Codec::Lz4(level),
        })
    }

    fn name(&self) -> &'static str {
        match self {
            Codec::None => "",
            Codec::Zstd(_) => "zstd",
            Codec::Lz4(_) => "lz4",
        }
    }

    /// Compresses `src` into `dst` (cleared first); `None` copies nothing and says so.
    fn compress(&mut self, src: &[u8], dst: &mut Vec<u8>) -> io::Result<bool> {
        dst.clear();
        match self {
            Codec::None => return Ok(false),
            Codec::Zstd(z) => {
                dst.reserve(zstd::zstd_safe::compress_bound(src.len()));
                z.compress_to_buffer(src, dst)?;
            }
            Codec::Lz4(level) => {
                // The block checksum off, as mcap::Writer does: some MCAP tools check it wrongly,
                // and the chunk's own CRC covers the data.
                let mut enc = lz4::EncoderBuilder::new()
                    .level(*level)
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .build(std::mem::take(dst))?;
                enc.write_all(src)?;
                let (out, r) = enc.finish();
                *dst = out;
                r?;
            }
        }
        Ok(true)
    }
}

/// The chunk being filled.
#[derive(Default)]
struct OpenChunk {
    records: Vec<u8>,
    open: bool,
    bounds: Option<(u64, u64)>,
    index: BTreeMap<u16, Vec<(u64, u64)>>,
}

/// Registered schemas and channels by id, and the first id of each content.
#[derive(Default)]
struct Registry {
    schemas: BTreeMap<u16, Schema>,
    schema_ids: HashMap<Schema, u16>,
    channels: BTreeMap<u16, Channel>,
    channel_ids: HashMap<Channel, u16>,
    next_schema: u16,
    next_channel: u16,
}

/// Where the writer is: writing, or failed (every later call refused).
pub(crate) struct RawWriter<W: Write> {
    sink: Sink<W>,
    codec: Codec,
    chunk_size: u64,
    chunk: OpenChunk,
    compressed: Vec<u8>,
    scratch: Vec<u8>,
    reg: Registry,
    stats: rec::Statistics,
    chunk_indexes: Vec<ChunkIndex>,
    attachment_indexes: Vec<u8>,
    metadata_indexes: Vec<u8>,
    failed: bool,
}

/// File magic, at both ends.
const MAGIC: &[u8] = mcap::MAGIC;

impl<W: Write> RawWriter<W> {
    /// Writes the magic and the Header.
    pub(crate) fn new(
        out: W,
        compression: ChunkCompression,
        level: u32,
        chunk_size: u64,
        profile: &str,
        library: &str,
    ) -> Result<Self, Fault> {
        let mut w = Self {
            sink: Sink {
                out,
                pos: 0,
                crc: crc32fast::Hasher::new(),
            },
            codec: Codec::new(compression, level)?,
            chunk_size,
            chunk: OpenChunk::default(),
            compressed: Vec::new(),
            scratch: Vec::new(),
            reg: Registry {
                next_schema: 1,
                next_channel: 1,
                ..Registry::default()
            },
            stats: rec::Statistics::default(),
            chunk_indexes: Vec::new(),
            attachment_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            failed: false,
        };
        let mut head = MAGIC.to_vec();
        rec::header(&mut head, profile, library)?;
        w.sink.put(&head)?;
        Ok(w)
    }

    /// Runs `f`, and marks the writer failed if it fails on the file (a refused argument
    /// leaves the writer usable).
    fn guard<T>(&mut self, f: impl FnOnce(&mut Self) -> Result<T, Fault>) -> Result<T, Fault> {
        if self.failed {
            return Err(Fault::Failed);
        }
        let r = f(self);
        if let Err(Fault::Io(_)) = &r {
            self.failed = true;
        }
        r
    }

    /// Appends a record to the open chunk, opening one if none is.
    fn append_to_chunk(
        &mut self,
        f: impl FnOnce(&mut Vec<u8>) -> Result<(), rec::TooLong>,
    ) -> Result<(), Fault> {
        f(&mut self.chunk.records)?;
        self.chunk.open = true;
        Ok(())
    }

    pub(crate) fn add_schema(&mut self, s: Schema) -> Result<u16, Fault> {
        self.guard(|w| {
            if let Some(&id) = w.reg.schema_ids.get(&s) {
                return Ok(id);
            }
            let id =
                next_free(&mut w.reg.next_schema, &w.reg.schemas).ok_or(Fault::TooManySchemas)?;
            w.register_schema(id, s)?;
            Ok(id)
        })
    }

    pub(crate) fn add_schema_with_id(&mut self, id: u16, s: Schema) -> Result<u16, Fault> {
        self.guard(|w| {
            if id == 0 {
                return Err(Fault::SchemaIdZero);
            }
            match w.reg.schemas.get(&id) {
                Some(known) if *known == s => Ok(id),
                Some(_) => Err(Fault::ConflictingSchema(id)),
                None => {
                    w.register_schema(id, s)?;
                    Ok(id)
                }
            }
        })
    }

    fn register_schema(&mut self, id: u16, s: Schema) -> Result<(), Fault> {
        self.append_to_chunk(|b| rec::schema(b, id, &s))?;
        self.reg.schema_ids.entry(s.clone()).or_insert(id);
        self.reg.schemas.insert(id, s);
        Ok(())
    }

    pub(crate) fn add_channel(&mut self, c: Channel) -> Result<u16, Fault> {
        self.guard(|w| {
            if let Some(&id) = w.reg.channel_ids.get(&c) {
                return Ok(id);
            }
            w.check_schema(&c)?;
            let id = next_free(&mut w.reg.next_channel, &w.reg.channels)
                .ok_or(Fault::TooManyChannels)?;
            w.register_channel(id, c)?;
            Ok(id)
        })
    }

    pub(crate) fn add_channel_with_id(&mut self, id: u16, c: Channel) -> Result<u16, Fault> {
        self.guard(|w| {
            w.check_schema(&c)?;
            match w.reg.channels.get(&id) {
                Some(known) if *known == c => Ok(id),
                Some(_) => Err(Fault::ConflictingChannel(id)),
                None => {
                    w.register_channel(id, c)?;
                    Ok(id)
                }
            }
        })
    }

    fn check_schema(&self, c: &Channel) -> Result<(), Fault> {
        if c.schema_id != 0 && !self.reg.schemas.contains_key(&c.schema_id) {
            return Err(Fault::UnknownSchema(c.schema_id));
        }
        Ok(())
    }

    fn register_channel(&mut self, id: u16, c: Channel) -> Result<(), Fault> {
        self.append_to_chunk(|b| rec::channel(b, id, &c))?;
        self.reg.channel_ids.entry(c.clone()).or_insert(id);
        self.reg.channels.insert(id, c);
        Ok(())
    }

    /// Appends a message to the open chunk, closing the chunk first when it is full.
    pub(crate) fn message(&mut self, h: &MessageHeader, data: &[u8]) -> Result<(), Fault> {
        if self.failed {
            return Err(Fault::Failed);
        }
        if !self.reg.channels.contains_key(&h.channel_id) {
            return Err(Fault::UnknownChannel(h.channel_id));
        }
        if self.chunk.records.len() as u64 > self.chunk_size {
            self.guard(|w| w.close_chunk())?;
        }
        let t = h.log_time_ns;
        let c = &mut self.chunk;
        c.open = true;
        c.bounds = Some(match c.bounds {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        c.index
            .entry(h.channel_id)
            .or_default()
            .push((t, c.records.len() as u64));
        rec::message(&mut c.records, h, data);
        *self
            .stats
            .channel_message_counts
            .entry(h.channel_id)
            .or_insert(0) += 1;
        Ok(())
    }

    /// Compresses and writes the open chunk and its message indexes, if a chunk is open.
    fn close_chunk(&mut self) -> Result<(), Fault> {
        if !self.chunk.open {
            return Ok(());
        }
        let records = &self.chunk.records;
        let uncompressed_crc = crc32fast::hash(records);
        let compressed = self.codec.compress(records, &mut self.compressed)?;
        let data: &[u8] = if compressed {
            &self.compressed
        } else {
            records
        };
        let (start, end) = self.chunk.bounds.unwrap_or((0, 0));
        let mut ix = ChunkIndex {
            message_start_time: start,
            message_end_time: end,
            chunk_start_offset: self.sink.pos,
            chunk_length: 0,
            message_index_offsets: BTreeMap::new(),
            message_index_length: 0,
            compression: self.codec.name(),
            compressed_size: data.len() as u64,
            uncompressed_size: records.len() as u64,
        };
        self.scratch.clear();
        rec::chunk_head(&mut self.scratch, &ix, uncompressed_crc)?;
        ix.chunk_length = self.scratch.len() as u64 + ix.compressed_size;
        self.sink.put(&self.scratch)?;
        self.sink.put(data)?;
        self.scratch.clear();
        for (&channel, entries) in &self.chunk.index {
            let at = self.sink.pos + self.scratch.len() as u64;
            ix.message_index_offsets.insert(channel, at);
            rec::message_index(&mut self.scratch, channel, entries)?;
        }
        ix.message_index_length = self.scratch.len() as u64;
        self.sink.put(&self.scratch)?;
        self.chunk_indexes.push(ix);
        let c = &mut self.chunk;
        c.records.clear();
        c.index.clear();
        c.bounds = None;
        c.open = false;
        Ok(())
    }

    /// Writes a Metadata record between chunks.
    pub(crate) fn metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), Fault> {
        self.guard(|w| {
            let mut buf = Vec::new();
            rec::metadata(&mut buf, name, entries)?;
            let (offset, length) = w.between_chunks(&buf)?;
            // The name fitted the record, so it fits the index.
            rec::metadata_index(&mut w.metadata_indexes, offset, length, name)?;
            w.stats.metadata_count += 1;
            Ok(())
        })
    }

    /// Writes an Attachment record between chunks.
    pub(crate) fn attachment(&mut self, a: &Attachment<'_>) -> Result<(), Fault> {
        self.guard(|w| {
            let mut buf = Vec::with_capacity(a.data.len() + 64);
            rec::attachment(&mut buf, a)?;
            let (offset, length) = w.between_chunks(&buf)?;
            rec::attachment_index(&mut w.attachment_indexes, offset, length, a)?;
            w.stats.attachment_count += 1;
            Ok(())
        })
    }

    /// Closes the open chunk and writes the finished record `buf` after it; its offset and
    /// length, for its summary index.
    fn between_chunks(&mut self, buf: &[u8]) -> Result<(u64, u64), Fault> {
        self.close_chunk()?;
        let offset = self.sink.pos;
        self.sink.put(buf)?;
        Ok((offset, buf.len() as u64))
    }

    /// Closes the last chunk, writes Data End, the summary section, the Footer and the magic,
    /// and hands back the output.
    pub(crate) fn finish(mut self) -> Result<W, Fault> {
        self.guard(|w| w.close_chunk())?;
        let mut end = Vec::new();
        rec::data_end(&mut end, self.sink.crc.clone().finalize());
        self.sink.put(&end)?;
        self.sink.crc = crc32fast::Hasher::new();
        let summary_start = self.sink.pos;
        let (summary, offsets) = self.summary(summary_start)?;
        let summary_offset_start = summary_start + summary.len() as u64;
        let mut tail = summary;
        tail.extend_from_slice(&offsets);
        rec::footer_head(&mut tail, summary_start, summary_offset_start);
        self.sink.put(&tail)?;
        let crc = self.sink.crc.clone().finalize();
        let mut last = crc.to_le_bytes().to_vec();
        last.extend_from_slice(MAGIC);
        self.sink.put(&last)?;
        Ok(self.sink.out)
    }

    /// The summary's groups, and a Summary Offset record for each, starting at `start`.
    fn summary(&mut self, start: u64) -> Result<(Vec<u8>, Vec<u8>), Fault> {
        let mut s = Vec::new();
        let mut offsets = Vec::new();
        let mut group = |s: &mut Vec<u8>, opcode: u8, from: usize| {
            if s.len() > from {
                rec::summary_offset(
                    &mut offsets,
                    opcode,
                    start + from as u64,
                    (s.len() - from) as u64,
                );
            }
        };
        let from = s.len();
        for (&id, schema) in &self.reg.schemas {
            rec::schema(&mut s, id, schema)?;
        }
        group(&mut s, op::SCHEMA, from);
        let from = s.len();
        for (&id, channel) in &self.reg.channels {
            rec::channel(&mut s, id, channel)?;
        }
        group(&mut s, op::CHANNEL, from);
        let from = s.len();
        let st = &mut self.stats;
        st.schema_count = u16::try_from(self.reg.schemas.len()).unwrap_or(u16::MAX);
        st.channel_count = self.reg.channels.len() as u32;
        st.chunk_count = u32::try_from(self.chunk_indexes.len()).unwrap_or(u32::MAX);
        st.message_count = st.channel_message_counts.values().sum();
        // The file's first and last log times: over the chunks that hold messages.
        let with_messages = self
            .chunk_indexes
            .iter()
            .filter(|c| !c.message_index_offsets.is_empty());
        st.message_start_time = with_messages
            .clone()
            .map(|c| c.message_start_time)
            .min()
            .unwrap_or(0);
        st.message_end_time = with_messages.map(|c| c.message_end_time).max().unwrap_or(0);
        rec::statistics(&mut s, st)?;
        group(&mut s, op::STATISTICS, from);
        let from = s.len();
        for ix in &self.chunk_indexes {
            rec::chunk_index(&mut s, ix)?;
        }
        group(&mut s, op::CHUNK_INDEX, from);
        let from = s.len();
        s.extend_from_slice(&self.attachment_indexes);
        group(&mut s, op::ATTACHMENT_INDEX, from);
        let from = s.len();
        s.extend_from_slice(&self.metadata_indexes);
        group(&mut s, op::METADATA_INDEX, from);
        Ok((s, offsets))
    }
}

/// The first id from `next` on that `used` does not hold, and `next` moved past it.
fn next_free<T>(next: &mut u16, used: &BTreeMap<u16, T>) -> Option<u16> {
    while used.contains_key(next) {
        *next = next.checked_add(1)?;
    }
    let id = *next;
    *next = next.wrapping_add(1).max(1);
    Some(id)
}
