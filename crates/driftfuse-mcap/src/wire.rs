//! Hand parsers for the MCAP records this crate reads: Schema, Channel, Chunk, Chunk Index,
//! Statistics and the Footer, plus the summary section built from them.
//!
//! Why not `mcap::parse_record`: mcap 0.26 reads every length-prefixed string through binrw
//! (`#[br(count = len)]`), which reserves `len` bytes *before* checking that they fit in the
//! record, so a 23-byte file claiming a 0xffffffff-byte schema name asks for 4 GiB (issue 12).
//! Its `SummaryReader` has the same reservations and also walks into chunks in the summary
//! section, where a crafted record length subtracts with overflow. Here every length is checked
//! against the bytes left in its record before anything is copied, so no allocation exceeds
//! the record it comes from (itself bounded by the file and the record length limit). Strings
//! and byte arrays are borrowed from the record; maps are read entry by entry. Trailing bytes
//! after the known fields are ignored, as the MCAP spec allows records to grow.

use std::collections::btree_map::Entry;
use std::collections::BTreeMap;
use std::sync::Arc;

use mcap::records::{op, ChunkIndex, Statistics};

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

/// A cursor over one record body; every read checks the bytes that remain.
pub(crate) struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Cursor { buf, pos: 0 }
    }

    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The next `n` bytes, or an error naming `what` when fewer remain.
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        if n > self.remaining() {
            return Err(format!(
                "{what} claims {n} bytes, only {} remain in the record",
                self.remaining()
            ));
        }
        let out = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    fn u16(&mut self, what: &str) -> Result<u16, String> {
        self.array(what).map(u16::from_le_bytes)
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        self.array(what).map(u32::from_le_bytes)
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        self.array(what).map(u64::from_le_bytes)
    }

    /// A `u32`-length-prefixed byte array, checked against the record before use.
    fn bytes_u32(&mut self, what: &str) -> Result<&'a [u8], String> {
        let len = self.u32(what)?;
        self.take(usize::try_from(len).unwrap_or(usize::MAX), what)
    }

    /// A `u32`-length-prefixed UTF-8 string, borrowed from the record.
    fn str(&mut self, what: &str) -> Result<&'a str, String> {
        let b = self.bytes_u32(what)?;
        std::str::from_utf8(b).map_err(|_| format!("{what} is not UTF-8"))
    }

    /// A `Map<u16, u64>` (u32 byte length, then 10-byte entries), duplicate keys rejected.
    fn u16_u64_map(&mut self, what: &str) -> Result<BTreeMap<u16, u64>, String> {
        let body = self.bytes_u32(what)?;
        if body.len() % 10 != 0 {
            return Err(format!(
                "{what} is {} bytes long, not a whole number of 10-byte entries",
                body.len()
            ));
        }
        let mut map = BTreeMap::new();
        for e in body.chunks_exact(10) {
            let key = u16::from_le_bytes([e[0], e[1]]);
            let mut v = [0u8; 8];
            v.copy_from_slice(&e[2..]);
            if map.insert(key, u64::from_le_bytes(v)).is_some() {
                return Err(format!("{what} lists key {key} twice"));
            }
        }
        Ok(map)
    }

    /// A `Map<string, string>`: checked (every string fits and is UTF-8) and skipped.
    /// A `Map<string, string>` (u32 byte length, then key/value strings); a later duplicate key
    /// wins, as in mcap's own reader.
    fn string_map(&mut self, what: &str) -> Result<BTreeMap<String, String>, String> {
        let mut inner = Cursor::new(self.bytes_u32(what)?);
        let mut out = BTreeMap::new();
        while inner.remaining() > 0 {
            let k = inner.str(what)?;
            let v = inner.str(what)?;
            out.insert(k.to_string(), v.to_string());
        }
        Ok(out)
    }
}

/// A Schema record (op 0x03), borrowed from its body.
pub(crate) struct SchemaRec<'a> {
    pub id: u16,
    pub name: &'a str,
    pub encoding: &'a str,
    pub data: &'a [u8],
}

pub(crate) fn schema(body: &[u8]) -> Result<SchemaRec<'_>, String> {
    let mut c = Cursor::new(body);
    Ok(SchemaRec {
        id: c.u16("the schema id")?,
        name: c.str("the schema name")?,
        encoding: c.str("the schema encoding")?,
        data: c.bytes_u32("the schema data")?,
    })
}

/// A Channel record (op 0x04), borrowed from its body; the metadata map is checked, not kept.
pub(crate) struct ChannelRec<'a> {
    pub id: u16,
    pub schema_id: u16,
    pub topic: &'a str,
    pub message_encoding: &'a str,
    pub metadata: BTreeMap<String, String>,
}

pub(crate) fn channel(body: &[u8]) -> Result<ChannelRec<'_>, String> {
    let mut c = Cursor::new(body);
    let rec = ChannelRec {
        id: c.u16("the channel id")?,
        schema_id: c.u16("the channel's schema id")?,
        topic: c.str("the channel topic")?,
        message_encoding: c.str("the channel's message encoding")?,
        metadata: c.string_map("the channel metadata")?,
    };
    Ok(rec)
}

/// A Chunk record (op 0x06): the header fields read here (the time range is not: the chunk
/// index has it) and the compressed records, borrowed from its body.
pub(crate) struct ChunkRec<'a> {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: &'a str,
    pub data: &'a [u8],
}

pub(crate) fn chunk(body: &[u8]) -> Result<ChunkRec<'_>, String> {
    let mut c = Cursor::new(body);
    c.take(16, "the chunk's time range")?;
    let uncompressed_size = c.u64("the chunk's uncompressed size")?;
    let uncompressed_crc = c.u32("the chunk CRC")?;
    let compression = c.str("the chunk compression")?;
    let compressed_size = c.u64("the chunk's compressed size")?;
    let data = c.take(
        usize::try_from(compressed_size).unwrap_or(usize::MAX),
        "the chunk's compressed records",
    )?;
    Ok(ChunkRec {
        uncompressed_size,
        uncompressed_crc,
        compression,
        data,
    })
}

/// A Chunk Index record (op 0x08).
pub(crate) fn chunk_index(body: &[u8]) -> Result<ChunkIndex, String> {
    let mut c = Cursor::new(body);
    Ok(ChunkIndex {
        message_start_time: c.u64("the chunk index start time")?,
        message_end_time: c.u64("the chunk index end time")?,
        chunk_start_offset: c.u64("the chunk offset")?,
        chunk_length: c.u64("the chunk length")?,
        message_index_offsets: c.u16_u64_map("the message index offsets")?,
        message_index_length: c.u64("the message index length")?,
        compression: c.str("the chunk index compression")?.to_string(),
        compressed_size: c.u64("the chunk index compressed size")?,
        uncompressed_size: c.u64("the chunk index uncompressed size")?,
    })
}

/// A Statistics record (op 0x0b).
pub(crate) fn statistics(body: &[u8]) -> Result<Statistics, String> {
    let mut c = Cursor::new(body);
    Ok(Statistics {
        message_count: c.u64("the message count")?,
        schema_count: c.u16("the schema count")?,
        channel_count: c.u32("the channel count")?,
        attachment_count: c.u32("the attachment count")?,
        metadata_count: c.u32("the metadata count")?,
        chunk_count: c.u32("the chunk count")?,
        message_start_time: c.u64("the statistics start time")?,
        message_end_time: c.u64("the statistics end time")?,
        channel_message_counts: c.u16_u64_map("the channel message counts")?,
    })
}

/// Footer record plus end magic: opcode, length, summary_start, summary_offset_start, crc, magic.
pub(crate) const FOOTER_AND_MAGIC: usize = 1 + 8 + 8 + 8 + 4 + 8;

/// Where the footer record starts and its `summary_start`, when the file ends with a footer
/// and the end magic (read at their fixed place, like every MCAP reader).
pub(crate) fn footer(buf: &[u8], magic: &[u8; 8]) -> Result<(usize, u64), String> {
    if buf.len() < magic.len() + FOOTER_AND_MAGIC {
        return Err("the file is too short to hold a footer".into());
    }
    if !buf.ends_with(magic) {
        return Err("the file does not end with the MCAP magic (truncated?)".into());
    }
    let at = buf.len() - FOOTER_AND_MAGIC;
    if buf[at] != op::FOOTER {
        return Err(format!("no footer record at byte {at}"));
    }
    let mut c = Cursor::new(&buf[at + 9..]);
    Ok((at, c.u64("the footer's summary start")?))
}

/// What the summary section says: channels (linked to their schemas), chunk indexes, statistics.
#[derive(Debug, Default)]
pub(crate) struct Summary {
    pub channels: BTreeMap<u16, Arc<ChannelInfo>>,
    pub chunk_indexes: Vec<ChunkIndex>,
    pub stats: Option<Statistics>,
}

/// Reads the summary section: the records from the footer's `summary_start` to the footer,
/// walked by their own framing (never into a chunk). `Ok(None)`: the footer says there is no
/// summary. Errors name the byte offset. The rules follow mcap 0.26's summary reader: schema id
/// 0, a channel whose schema the summary does not hold, and a differing redefinition of a schema
/// or channel are errors; statistics keep the last record; other records are skipped.
pub(crate) fn summary(buf: &[u8], magic: &[u8; 8], limit: u64) -> Result<Option<Summary>, String> {
    let (footer_at, start) = footer(buf, magic)?;
    if start == 0 {
        return Ok(None);
    }
    let mut pos = match usize::try_from(start) {
        Ok(p) if p >= magic.len() && p <= footer_at => p,
        _ => {
            return Err(format!(
                "the footer's summary start ({start}) is outside the file's records \
                 (bytes {} to {footer_at})",
                magic.len()
            ))
        }
    };
    let records = &buf[..buf.len() - magic.len()];
    let mut schemas: BTreeMap<u16, Arc<SchemaInfo>> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (u16, Arc<ChannelInfo>)> = BTreeMap::new();
    let mut out = Summary::default();
    loop {
        let Some((opcode, body, end)) = frame(records, pos) else {
            return Err(format!(
                "the summary record at byte {pos} is cut off or has a corrupt length"
            ));
        };
        if body.len() as u64 > limit {
            return Err(format!(
                "the summary record at byte {pos} claims {} bytes, over the record length \
                 limit of {limit} bytes",
                body.len()
            ));
        }
        let corrupt = |what: &str, e: String| format!("the {what} at byte {pos} is corrupt: {e}");
        match opcode {
            op::FOOTER => break,
            op::SCHEMA => {
                let s = schema(body).map_err(|e| corrupt("summary schema record", e))?;
                if s.id == 0 {
                    return Err(format!("the summary schema record at byte {pos} has id 0"));
                }
                match schemas.entry(s.id) {
                    Entry::Occupied(e) => {
                        let old = e.get();
                        if old.name != s.name || old.encoding != s.encoding || old.data != s.data {
                            return Err(format!(
                                "the summary defines schema {} twice, differently (at byte {pos})",
                                s.id
                            ));
                        }
                    }
                    Entry::Vacant(e) => {
                        e.insert(Arc::new(SchemaInfo {
                            id: s.id,
                            name: s.name.to_string(),
                            encoding: s.encoding.to_string(),
                            data: s.data.to_vec(),
                        }));
                    }
                }
            }
            op::CHANNEL => {
                let c = channel(body).map_err(|e| corrupt("summary channel record", e))?;
                let schema = if c.schema_id == 0 {
                    None
                } else {
                    match schemas.get(&c.schema_id) {
                        Some(s) => Some(s.clone()),
                        None => {
                            return Err(format!(
                                "the summary channel {} ({}) at byte {pos} refers to schema {}, \
                                 which the summary does not hold",
                                c.id, c.topic, c.schema_id
                            ))
                        }
                    }
                };
                match channels.entry(c.id) {
                    Entry::Occupied(e) => {
                        let (schema_id, old) = e.get();
                        if old.topic != c.topic
                            || old.message_encoding != c.message_encoding
                            || *schema_id != c.schema_id
                        {
                            return Err(format!(
                                "the summary defines channel {} twice, differently (at byte {pos})",
                                c.id
                            ));
                        }
                    }
                    Entry::Vacant(e) => {
                        e.insert((
                            c.schema_id,
                            Arc::new(ChannelInfo {
                                id: c.id,
                                topic: c.topic.to_string(),
                                message_encoding: c.message_encoding.to_string(),
                                schema,
                                metadata: c.metadata.clone(),
                            }),
                        ));
                    }
                }
            }
            op::CHUNK_INDEX => out
                .chunk_indexes
                .push(chunk_index(body).map_err(|e| corrupt("chunk index record", e))?),
            op::STATISTICS => {
                out.stats = Some(statistics(body).map_err(|e| corrupt("statistics record", e))?)
            }
            _ => {}
        }
        pos = end;
    }
    out.channels = channels.into_iter().map(|(id, (_, c))| (id, c)).collect();
    Ok(Some(out))
}

/// The record at `pos`: opcode, body and end offset, or `None` when it does not fit in `buf`.
pub(crate) fn frame(buf: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = buf.get(pos..pos.checked_add(9)?)?;
    let opcode = head[0];
    let mut len = [0u8; 8];
    len.copy_from_slice(&head[1..9]);
    let len = usize::try_from(u64::from_le_bytes(len)).ok()?;
    let end = (pos + 9).checked_add(len)?;
    let body = buf.get(pos + 9..end)?;
    Some((opcode, body, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: &[u8]) -> Vec<u8> {
        let mut v = (x.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(x);
        v
    }

    #[test]
    fn lengths_past_the_record_are_errors() {
        // Schema: id 1, name length 0xffffffff (the 23-byte reproducer's body).
        let body = [1, 0, 0xff, 0xff, 0xff, 0xff];
        let e = schema(&body).err().unwrap();
        assert!(e.contains("schema name claims 4294967295 bytes"), "{e}");
        // Channel: topic length 0xffffffff.
        let body = [1, 0, 0, 0, 0xff, 0xff, 0xff, 0xff];
        assert!(channel(&body).is_err());
        // Chunk: compressed size past the body.
        let mut body = vec![0u8; 28];
        body.extend(s(b""));
        body.extend(100u64.to_le_bytes());
        body.extend([0u8; 10]);
        let e = chunk(&body).err().unwrap();
        assert!(e.contains("compressed records claims 100 bytes"), "{e}");
        // A map whose byte length is not a whole number of entries.
        let mut body = vec![0u8; 32];
        body.extend(s(&[0u8; 7]));
        assert!(chunk_index(&body).is_err());
    }

    #[test]
    fn well_formed_records_parse() {
        let mut body = 7u16.to_le_bytes().to_vec();
        body.extend(s(b"pkg.Msg"));
        body.extend(s(b"protobuf"));
        body.extend(s(b"\x0a\x00"));
        body.extend(b"trailing fields are ignored");
        let r = schema(&body).unwrap();
        assert_eq!(
            (r.id, r.name, r.encoding, r.data),
            (7, "pkg.Msg", "protobuf", &b"\x0a\x00"[..])
        );

        let mut body = [3u8, 0, 7, 0].to_vec();
        body.extend(s(b"/imu"));
        body.extend(s(b"cdr"));
        let mut meta = s(b"k");
        meta.extend(s(b"v"));
        body.extend(s(&meta));
        let r = channel(&body).unwrap();
        assert_eq!(
            (r.id, r.schema_id, r.topic, r.message_encoding),
            (3, 7, "/imu", "cdr")
        );
    }
}
