//! Walking records: the streamed path over the whole file, the indexed path over the chunks
//! `plan.rs` chose, and the per-record state (channels, chunk decompression, damage) both
//! share.

use super::plan::{groups, unique_chunks};
use super::*;

impl McapFile {
    pub(super) fn read_streamed(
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

    pub(super) fn read_indexed(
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
        let unique = unique_chunks(summary);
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
        let chunks = self.select_chunks(unique, &wanted, st.bounds, order);
        let mut released = 0;
        for (i, j) in groups(&chunks, order) {
            if order == Order::File {
                let ci = chunks[i];
                self.release(ci.chunk_start_offset as usize, &mut released);
                if let Some(body) = st.indexed_chunk_body(buf, ci) {
                    let mut chunk_buf = std::mem::take(&mut st.chunk_buf);
                    let result = st.chunk(ci.chunk_start_offset, body, &mut chunk_buf, sink);
                    st.chunk_buf = chunk_buf;
                    result?;
                }
                continue;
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
