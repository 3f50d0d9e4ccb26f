//! Attachment records (op 0x09): a named, typed blob, such as a calibration file or a test
//! protocol stored beside the log.
//!
//! [`for_each_attachment`] walks the data section's top-level record framing (chunks jumped over
//! by their length, never decompressed: attachments live outside chunks) and lends each
//! attachment to a callback, so a file with many or large attachments is never held whole in
//! memory beyond its map. The discipline of `wire.rs`: every length is checked against the file,
//! the record length limit and the record it sits in before anything is read. Read strictly, as
//! metadata is: a cut data section is an error.

use std::path::Path;

use mcap::records::op;

use crate::error::Damage;
use crate::reader::{McapFile, DEFAULT_RECORD_LENGTH_LIMIT};
use crate::wire::frame;
use crate::IngestError;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// One Attachment record, borrowed from the file's map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttachmentRef<'a> {
    /// Log time, ns.
    pub log_time: u64,
    /// Creation time, ns.
    pub create_time: u64,
    /// Name, e.g. `calibration.json`.
    pub name: &'a str,
    /// Media type, e.g. `application/json`.
    pub media_type: &'a str,
    /// The attached bytes.
    pub data: &'a [u8],
    /// Byte offset of the record.
    pub offset: u64,
}

/// Calls `each` for every Attachment record of the MCAP file at `path`, in file order.
///
/// # Errors
/// [`IngestError::Io`], [`IngestError::BadMagic`], [`IngestError::RecordTooLong`] (over
/// [`DEFAULT_RECORD_LENGTH_LIMIT`]), [`IngestError::MetadataUnreadable`] when the data section is
/// cut off or an attachment is malformed, or what `each` returns.
pub fn for_each_attachment(
    path: &Path,
    each: &mut dyn FnMut(&AttachmentRef<'_>) -> Result<(), IngestError>,
) -> Result<(), IngestError> {
    // The walk visits one record header after another through the whole file; the map's pages
    // behind it leave the resident set as it goes, so memory stays flat on long logs.
    let file = McapFile::open(path)?;
    let mut released = 0;
    walk(
        path,
        file.bytes(),
        DEFAULT_RECORD_LENGTH_LIMIT,
        each,
        &mut |pos| file.release(pos, &mut released),
    )
}

fn walk(
    path: &Path,
    buf: &[u8],
    limit: u64,
    each: &mut dyn FnMut(&AttachmentRef<'_>) -> Result<(), IngestError>,
    release: &mut dyn FnMut(usize),
) -> Result<(), IngestError> {
    if buf.len() < MAGIC.len() || &buf[..MAGIC.len()] != MAGIC {
        let found: Vec<String> = buf.iter().take(8).map(|b| format!("{b:02x}")).collect();
        return Err(IngestError::BadMagic {
            path: path.into(),
            found: if found.is_empty() {
                "(empty file)".into()
            } else {
                found.join(" ")
            },
        });
    }
    let damaged = |offset: usize, reason: String| IngestError::MetadataUnreadable {
        path: path.into(),
        damage: Box::new(Damage {
            offset: offset as u64,
            reason: format!("{reason} (attachments are read strictly)"),
            messages_read: 0,
            chunks_lost: 0,
            messages_lost: None,
            bytes_unread: buf.len().saturating_sub(offset) as u64,
        }),
    };
    let mut pos = MAGIC.len();
    loop {
        release(pos);
        if pos >= buf.len() {
            return Err(damaged(
                pos,
                "the file ends without a data end record or footer".into(),
            ));
        }
        let Some((opcode, body, end)) = frame(buf, pos) else {
            return Err(damaged(
                pos,
                format!("the record at byte {pos} is cut off or has a corrupt length"),
            ));
        };
        match opcode {
            op::ATTACHMENT => {
                if body.len() as u64 > limit {
                    return Err(IngestError::RecordTooLong {
                        path: path.into(),
                        what: "attachment record".into(),
                        offset: pos as u64,
                        length: body.len() as u64,
                        limit,
                    });
                }
                let a = attachment(body, pos).map_err(|r| damaged(pos, r))?;
                each(&a)?;
            }
            op::DATA_END | op::FOOTER => return Ok(()),
            _ => {}
        }
        pos = end;
    }
}

/// Parses an Attachment body: log_time u64, create_time u64, name, media_type, data (u64
/// length), crc u32 (not checked here).
fn attachment(body: &[u8], at: usize) -> Result<AttachmentRef<'_>, String> {
    let mut c = Cur { body, pos: 0, at };
    let log_time = c.u64("the log time")?;
    let create_time = c.u64("the create time")?;
    let name = c.str("the name")?;
    let media_type = c.str("the media type")?;
    let n = c.u64("the data length")?;
    let data = c.take(n, "the data")?;
    Ok(AttachmentRef {
        log_time,
        create_time,
        name,
        media_type,
        data,
        offset: at as u64,
    })
}

struct Cur<'a> {
    body: &'a [u8],
    pos: usize,
    at: usize,
}

impl<'a> Cur<'a> {
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        let left = self.body.len() - self.pos;
        let n = usize::try_from(n).unwrap_or(usize::MAX);
        if n > left {
            return Err(format!(
                "in the attachment at byte {}: {what} claims {n} bytes, only {left} remain",
                self.at
            ));
        }
        let out = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8, what)?);
        Ok(u64::from_le_bytes(a))
    }

    fn str(&mut self, what: &str) -> Result<&'a str, String> {
        let mut a = [0u8; 4];
        a.copy_from_slice(self.take(4, what)?);
        let b = self.take(u64::from(u32::from_le_bytes(a)), what)?;
        std::str::from_utf8(b)
            .map_err(|_| format!("in the attachment at byte {}: {what} is not UTF-8", self.at))
    }
}
