//! MCAP record bodies, appended to a byte buffer (spec: <https://mcap.dev/spec>).
//!
//! Every record is an opcode, a `u64` body length and the body; integers are little-endian,
//! strings and byte arrays carry a `u32` length (a chunk's and an attachment's data a `u64`),
//! and maps and arrays a `u32` length in bytes. A field that cannot fit its length prefix is
//! refused ([`TooLong`]) before anything is appended.

use std::collections::BTreeMap;

use mcap::records::op;

/// A string, byte array or map longer than its `u32` length prefix allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct TooLong;

/// Appends a record: the opcode, a placeholder length, the body `f` writes, then the real
/// length. On an error from `f` the buffer is cut back to where it was.
pub(crate) fn record(
    buf: &mut Vec<u8>,
    opcode: u8,
    f: impl FnOnce(&mut Vec<u8>) -> Result<(), TooLong>,
) -> Result<(), TooLong> {
    let start = buf.len();
    buf.push(opcode);
    buf.extend_from_slice(&[0; 8]);
    if let Err(e) = f(buf) {
        buf.truncate(start);
        return Err(e);
    }
    let len = (buf.len() - start - 9) as u64;
    buf[start + 1..start + 9].copy_from_slice(&len.to_le_bytes());
    Ok(())
}

pub(crate) fn u16(buf: &mut Vec<u8>, v: u16) {
    buf.extend_from_slice(&v.to_le_bytes());
}

pub(crate) fn u32(buf: &mut Vec<u8>, v: u32) {
    buf.extend_from_slice(&v.to_le_bytes());
}

pub(crate) fn u64(buf: &mut Vec<u8>, v: u64) {
    buf.extend_from_slice(&v.to_le_bytes());
}

fn len32(n: usize) -> Result<u32, TooLong> {
    u32::try_from(n).map_err(|_| TooLong)
}

/// A `u32`-length-prefixed byte array (also a string's encoding).
pub(crate) fn bytes32(buf: &mut Vec<u8>, v: &[u8]) -> Result<(), TooLong> {
    u32(buf, len32(v.len())?);
    buf.extend_from_slice(v);
    Ok(())
}

pub(crate) fn string(buf: &mut Vec<u8>, s: &str) -> Result<(), TooLong> {
    bytes32(buf, s.as_bytes())
}

/// A map or array: a `u32` byte length, then what `f` appends.
fn sized(
    buf: &mut Vec<u8>,
    f: impl FnOnce(&mut Vec<u8>) -> Result<(), TooLong>,
) -> Result<(), TooLong> {
    let at = buf.len();
    u32(buf, 0);
    f(buf)?;
    let n = len32(buf.len() - at - 4)?;
    buf[at..at + 4].copy_from_slice(&n.to_le_bytes());
    Ok(())
}

pub(crate) fn string_map(buf: &mut Vec<u8>, m: &BTreeMap<String, String>) -> Result<(), TooLong> {
    sized(buf, |buf| {
        for (k, v) in m {
            string(buf, k)?;
            string(buf, v)?;
        }
        Ok(())
    })
}

pub(crate) fn id_map(buf: &mut Vec<u8>, m: &BTreeMap<u16, u64>) -> Result<(), TooLong> {
    sized(buf, |buf| {
        for (&k, &v) in m {
            u16(buf, k);
            u64(buf, v);
        }
        Ok(())
    })
}

/// The Header record.
pub(crate) fn header(buf: &mut Vec<u8>, profile: &str, library: &str) -> Result<(), TooLong> {
    record(buf, op::HEADER, |b| {
        string(b, profile)?;
        string(b, library)
    })
}

/// A schema's content, as registered.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct Schema {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel's content, as registered.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct Channel {
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

pub(crate) fn schema(buf: &mut Vec<u8>, id: u16, s: &Schema) -> Result<(), TooLong> {
    record(buf, op::SCHEMA, |b| {
        u16(b, id);
        string(b, &s.name)?;
        string(b, &s.encoding)?;
        bytes32(b, &s.data)
    })
}

pub(crate) fn channel(buf: &mut Vec<u8>, id: u16, c: &Channel) -> Result<(), TooLong> {
    record(buf, op::CHANNEL, |b| {
        u16(b, id);
        u16(b, c.schema_id);
        string(b, &c.topic)?;
        string(b, &c.message_encoding)?;
        string_map(b, &c.metadata)
    })
}

/// Where a message record goes and what it carries beside its data.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MessageHeader {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
}

/// The Message record: the hot path, one reservation and five appends.
pub(crate) fn message(buf: &mut Vec<u8>, h: &MessageHeader, data: &[u8]) {
    buf.reserve(31 + data.len());
    buf.push(op::MESSAGE);
    u64(buf, 22 + data.len() as u64);
    u16(buf, h.channel_id);
    u32(buf, h.sequence);
    u64(buf, h.log_time_ns);
    u64(buf, h.publish_time_ns);
    buf.extend_from_slice(data);
}

/// A Message Index record: (log time, offset in the chunk's records) per message.
pub(crate) fn message_index(
    buf: &mut Vec<u8>,
    channel_id: u16,
    entries: &[(u64, u64)],
) -> Result<(), TooLong> {
    record(buf, op::MESSAGE_INDEX, |b| {
        u16(b, channel_id);
        sized(b, |b| {
            for &(t, off) in entries {
                u64(b, t);
                u64(b, off);
            }
            Ok(())
        })
    })
}

/// What a Chunk Index says of its chunk.
#[derive(Debug, Clone)]
pub(crate) struct ChunkIndex {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub chunk_start_offset: u64,
    pub chunk_length: u64,
    pub message_index_offsets: BTreeMap<u16, u64>,
    pub message_index_length: u64,
    pub compression: &'static str,
    pub compressed_size: u64,
    pub uncompressed_size: u64,
}

/// The Chunk record up to (and including) its records' `u64` length; the compressed records
/// follow it. `record_len` is the body's whole length.
pub(crate) fn chunk_head(
    buf: &mut Vec<u8>,
    ix: &ChunkIndex,
    uncompressed_crc: u32,
) -> Result<(), TooLong> {
    buf.push(op::CHUNK);
    let body = 8 + 8 + 8 + 4 + 4 + ix.compression.len() as u64 + 8 + ix.compressed_size;
    u64(buf, body);
    u64(buf, ix.message_start_time);
    u64(buf, ix.message_end_time);
    u64(buf, ix.uncompressed_size);
    u32(buf, uncompressed_crc);
    string(buf, ix.compression)?;
    u64(buf, ix.compressed_size);
    Ok(())
}

pub(crate) fn chunk_index(buf: &mut Vec<u8>, ix: &ChunkIndex) -> Result<(), TooLong> {
    record(buf, op::CHUNK_INDEX, |b| {
        u64(b, ix.message_start_time);
        u64(b, ix.message_end_time);
        u64(b, ix.chunk_start_offset);
        u64(b, ix.chunk_length);
        id_map(b, &ix.message_index_offsets)?;
        u64(b, ix.message_index_length);
        string(b, ix.compression)?;
        u64(b, ix.compressed_size);
        u64(b, ix.uncompressed_size);
        Ok(())
    })
}

/// An attachment, as written.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Attachment<'a> {
    pub log_time_ns: u64,
    pub create_time_ns: u64,
    pub name: &'a str,
    pub media_type: &'a str,
    pub data: &'a [u8],
}

/// The Attachment record; its CRC covers every field before it.
pub(crate) fn attachment(buf: &mut Vec<u8>, a: &Attachment<'_>) -> Result<(), TooLong> {
    record(buf, op::ATTACHMENT, |b| {
        let from = b.len();
        u64(b, a.log_time_ns);
        u64(b, a.create_time_ns);
        string(b, a.name)?;
        string(b, a.media_type)?;
        u64(b, a.data.len() as u64);
        b.extend_from_slice(a.data);
        let crc = crc32fast::hash(&b[from..]);
        u32(b, crc);
        Ok(())
    })
}

/// An Attachment Index: the record at `offset`, `length` bytes long.
pub(crate) fn attachment_index(
    buf: &mut Vec<u8>,
    offset: u64,
    length: u64,
    a: &Attachment<'_>,
) -> Result<(), TooLong> {
    record(buf, op::ATTACHMENT_INDEX, |b| {
        u64(b, offset);
        u64(b, length);
        u64(b, a.log_time_ns);
        u64(b, a.create_time_ns);
        u64(b, a.data.len() as u64);
        string(b, a.name)?;
        string(b, a.media_type)
    })
}

pub(crate) fn metadata(
    buf: &mut Vec<u8>,
    name: &str,
    entries: &BTreeMap<String, String>,
) -> Result<(), TooLong> {
    record(buf, op::METADATA, |b| {
        string(b, name)?;
        string_map(b, entries)
    })
}

/// A Metadata Index: the record at `offset`, `length` bytes long.
pub(crate) fn metadata_index(
    buf: &mut Vec<u8>,
    offset: u64,
    length: u64,
    name: &str,
) -> Result<(), TooLong> {
    record(buf, op::METADATA_INDEX, |b| {
        u64(b, offset);
        u64(b, length);
        string(b, name)
    })
}

/// The Statistics record's counts.
#[derive(Debug, Clone, Default)]
pub(crate) struct Statistics {
    pub message_count: u64,
    pub schema_count: u16,
    pub channel_count: u32,
    pub attachment_count: u32,
    pub metadata_count: u32,
    pub chunk_count: u32,
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

pub(crate) fn statistics(buf: &mut Vec<u8>, s: &Statistics) -> Result<(), TooLong> {
    record(buf, op::STATISTICS, |b| {
        u64(b, s.message_count);
        u16(b, s.schema_count);
        u32(b, s.channel_count);
        u32(b, s.attachment_count);
        u32(b, s.metadata_count);
        u32(b, s.chunk_count);
        u64(b, s.message_start_time);
        u64(b, s.message_end_time);
        id_map(b, &s.channel_message_counts)
    })
}

pub(crate) fn summary_offset(buf: &mut Vec<u8>, group_opcode: u8, start: u64, length: u64) {
    // Fixed-size fields only: the closure cannot fail.
    let _ = record(buf, op::SUMMARY_OFFSET, |b| {
        b.push(group_opcode);
        u64(b, start);
        u64(b, length);
        Ok(())
    });
}

pub(crate) fn data_end(buf: &mut Vec<u8>, data_section_crc: u32) {
    let _ = record(buf, op::DATA_END, |b| {
        u32(b, data_section_crc);
        Ok(())
    });
}

/// The Footer up to its CRC, which covers the summary section and these bytes.
pub(crate) fn footer_head(buf: &mut Vec<u8>, summary_start: u64, summary_offset_start: u64) {
    buf.push(op::FOOTER);
    u64(buf, 8 + 8 + 4);
    u64(buf, summary_start);
    u64(buf, summary_offset_start);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_carries_its_body_length_and_a_failed_body_leaves_nothing() {
        let mut buf = vec![0xAA];
        header(&mut buf, "ros2", "lib").unwrap();
        assert_eq!(buf[1], op::HEADER);
        let len = u64::from_le_bytes(buf[2..10].try_into().unwrap());
        assert_eq!(len as usize, buf.len() - 10);
        assert_eq!(len, 4 + 4 + 4 + 3);
        let before = buf.clone();
        let r = record(&mut buf, op::METADATA, |b| {
            u64(b, 7);
            Err(TooLong)
        });
        assert_eq!(r, Err(TooLong));
        assert_eq!(buf, before);
    }

    #[test]
    fn the_message_record_matches_the_generic_framing() {
        let h = MessageHeader {
            channel_id: 3,
            sequence: 9,
            log_time_ns: 11,
            publish_time_ns: 12,
        };
        let mut fast = Vec::new();
        message(&mut fast, &h, b"xyz");
        let mut slow = Vec::new();
        record(&mut slow, op::MESSAGE, |b| {
            u16(b, 3);
            u32(b, 9);
            u64(b, 11);
            u64(b, 12);
            b.extend_from_slice(b"xyz");
            Ok(())
        })
        .unwrap();
        assert_eq!(fast, slow);
    }
}
