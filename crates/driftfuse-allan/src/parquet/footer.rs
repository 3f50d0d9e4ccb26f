//! A bounds check of a Parquet footer before polars decodes it.
//!
//! polars-parquet 0.55 sizes each Thrift list of the footer from its header
//! (`Vec::with_capacity(list.size)`), so a footer claiming 2^31 row groups asks for tens of GB
//! and aborts the process (found by the `series_table` fuzz target: 89 GB). That is not a panic,
//! so no guard can catch it. Here the footer's Thrift compact encoding is walked without
//! building anything, and every list, map and binary must fit in the bytes that remain (each
//! element takes at least one byte). A damaged footer whose fields keep the wire types their
//! ids have (as every writer's do) is refused here. The check is not airtight: polars reads
//! footer fields by id alone (`FileMetaData` 2/4/5/7 and `RowGroup` 1/4 as lists, whatever their
//! wire type), so a crafted footer with mismatched types can still reach the pre-sizing; the
//! `series_table` fuzz target finds one (see `fuzz/README.md`). Closing that needs a walk that
//! mirrors polars-parquet's own, field by field, or a bounded capacity upstream.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

/// Deepest nesting accepted (a real footer nests about six deep).
const MAX_DEPTH: u32 = 64;

/// Reads the footer of `file` and checks it; `Err` says what is wrong.
pub(super) fn check(file: &mut File) -> Result<(), String> {
    let len = file
        .seek(SeekFrom::End(0))
        .map_err(|e| format!("cannot read it ({e})"))?;
    if len < 12 {
        return Err(format!("{len} bytes are too few for a Parquet file"));
    }
    let mut tail = [0u8; 8];
    file.seek(SeekFrom::End(-8))
        .and_then(|_| file.read_exact(&mut tail))
        .map_err(|e| format!("cannot read its footer ({e})"))?;
    if &tail[4..] != b"PAR1" {
        return Err(
            "it does not end in the Parquet magic `PAR1`; it is not Parquet or is truncated".into(),
        );
    }
    let meta_len = u64::from(u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]));
    if meta_len + 12 > len {
        return Err(format!(
            "its footer claims {meta_len} bytes of metadata in a file of {len}; it is damaged"
        ));
    }
    let mut meta = vec![0u8; meta_len as usize];
    file.seek(SeekFrom::Start(len - 8 - meta_len))
        .and_then(|_| file.read_exact(&mut meta))
        .map_err(|e| format!("cannot read its footer ({e})"))?;
    let mut walker = Walker {
        bytes: &meta,
        at: 0,
    };
    walker
        .skip(STRUCT, 0)
        .map_err(|e| format!("its footer metadata is malformed ({e}); the file is damaged"))
}

const BOOL_TRUE: u8 = 1;
const BOOL_FALSE: u8 = 2;
const BYTE: u8 = 3;
const I16: u8 = 4;
const I32: u8 = 5;
const I64: u8 = 6;
const DOUBLE: u8 = 7;
const BINARY: u8 = 8;
const LIST: u8 = 9;
const SET: u8 = 10;
const MAP: u8 = 11;
const STRUCT: u8 = 12;
const UUID: u8 = 13;

/// A cursor over Thrift compact-protocol bytes that skips values and checks their sizes.
struct Walker<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Walker<'_> {
    fn remaining(&self) -> usize {
        self.bytes.len() - self.at
    }

    fn byte(&mut self) -> Result<u8, String> {
        let b = *self
            .bytes
            .get(self.at)
            .ok_or_else(|| format!("ends inside a value at byte {}", self.at))?;
        self.at += 1;
        Ok(b)
    }

    fn advance(&mut self, n: usize) -> Result<(), String> {
        if n > self.remaining() {
            return Err(format!(
                "a value of {n} bytes at byte {} runs past the end",
                self.at
            ));
        }
        self.at += n;
        Ok(())
    }

    fn varint(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..70).step_by(7) {
            let b = self.byte()?;
            if shift == 63 && b > 1 {
                return Err(format!("a varint overflows 64 bits at byte {}", self.at));
            }
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(format!("a varint runs over 10 bytes at byte {}", self.at))
    }

    /// A binary's length or a collection's element count, which must fit in what remains (an
    /// element takes one byte at least); `what` and `unit` name them in the error.
    fn count(&mut self, n: u64, what: &str, unit: &str) -> Result<usize, String> {
        match usize::try_from(n) {
            Ok(n) if n <= self.remaining() => Ok(n),
            _ => Err(format!(
                "a {what} claims {n} {unit} with {} bytes left",
                self.remaining()
            )),
        }
    }

    /// Skips one value of compact type `t`.
    fn skip(&mut self, t: u8, depth: u32) -> Result<(), String> {
        if depth > MAX_DEPTH {
            return Err(format!("values nest deeper than {MAX_DEPTH}"));
        }
        match t {
            BOOL_TRUE | BOOL_FALSE | BYTE => self.advance(1),
            I16 | I32 | I64 => self.varint().map(|_| ()),
            DOUBLE => self.advance(8),
            UUID => self.advance(16),
            BINARY => {
                let n = self.varint()?;
                let n = self.count(n, "binary", "bytes")?;
                self.advance(n)
            }
            LIST | SET => {
                let header = self.byte()?;
                let elem = header & 0x0f;
                let n = match header >> 4 {
                    15 => self.varint()?,
                    small => u64::from(small),
                };
                let n = self.count(n, "list", "elements")?;
                for _ in 0..n {
                    self.skip(elem, depth + 1)?;
                }
                Ok(())
            }
            MAP => {
                let n = self.varint()?;
                let n = self.count(n, "map", "entries")?;
                if n > 0 {
                    let kv = self.byte()?;
                    for _ in 0..n {
                        self.skip(kv >> 4, depth + 1)?;
                        self.skip(kv & 0x0f, depth + 1)?;
                    }
                }
                Ok(())
            }
            STRUCT => loop {
                let header = self.byte()?;
                if header == 0 {
                    return Ok(());
                }
                if header >> 4 == 0 {
                    // The field id is a zigzag i16 of its own.
                    self.varint()?;
                }
                match header & 0x0f {
                    // A struct field's boolean is its type nibble: no payload.
                    BOOL_TRUE | BOOL_FALSE => {}
                    field => self.skip(field, depth + 1)?,
                }
            },
            other => Err(format!(
                "unknown compact type {other} at byte {}",
                self.at - 1
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Walker;

    fn walk(bytes: &[u8]) -> Result<(), String> {
        let mut w = Walker { bytes, at: 0 };
        w.skip(super::STRUCT, 0)?;
        if w.at != bytes.len() {
            return Err(format!("stopped at {} of {}", w.at, bytes.len()));
        }
        Ok(())
    }

    #[test]
    fn walks_every_compact_type() {
        // Field 1 i32 = 150 (varint 0x96 0x01), field 2 true, field 3 binary "ab", field 4 a
        // list of two i64, field 5 a struct { field 1 double }, long-form field id 300 (i8),
        // field 301 a map of 1 binary -> i32, stop.
        let bytes = [
            0x15, 0x96, 0x01, // 1: i32
            0x11, // 2: true
            0x18, 0x02, b'a', b'b', // 3: binary
            0x19, 0x26, 0x02, 0x04, // 4: list<i64> [1, 2]
            0x1c, 0x17, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0x00, // 5: struct { 1: double 1.0 }
            0x03, 0xd8, 0x04, 0x7f, // id 300 (zigzag 600): i8
            0x0b, 0xda, 0x04, 0x01, 0x85, 0x01, b'k', 0x02, // id 301: map<binary, i32> {k: 1}
            0x00,
        ];
        walk(&bytes).unwrap();
    }

    #[test]
    fn refuses_counts_past_the_end_and_truncation() {
        // A list claiming 2^31 - 1 structs in a few bytes (what aborted polars).
        let huge = [0x19, 0xfc, 0xff, 0xff, 0xff, 0xff, 0x07, 0x00, 0x00];
        assert!(walk(&huge)
            .unwrap_err()
            .contains("claims 2147483647 elements"));
        assert!(walk(&[0x18, 0x05, b'a']).unwrap_err().contains("claims 5"));
        assert!(walk(&[0x15, 0x96]).unwrap_err().contains("ends inside"));
        assert!(walk(&[0x1e])
            .unwrap_err()
            .contains("unknown compact type 14"));
        // Nesting: list of list of ... deeper than the limit.
        let mut deep = vec![0x19];
        deep.extend(std::iter::repeat_n(0x19, 100));
        assert!(walk(&deep).unwrap_err().contains("nest deeper"));
    }
}
