//! Writing MCAP files (used by the simulator and by `apply`).
//!
//! [`McapFileWriter`] writes zstd-chunked MCAP to a temporary file next to the destination and
//! renames it into place on [`McapFileWriter::finish`]; dropped without `finish`, the temporary
//! file is removed, so a destination path never holds a half-written log. Nothing in the output
//! depends on the wall clock, the machine or the thread count: the same calls give the same bytes
//! (each chunk is compressed in one call, in the caller's thread).
//!
//! The records are this crate's own, not `mcap::Writer`'s: that writer hands every record to
//! zstd as about six small writes, and on the simulator's logs those calls cost more than the
//! compression. Here a message is one append to the chunk's buffer, and a full chunk is
//! compressed at once (simulating paper-default: 4.2 s -> 2.3 s). The layout is the one
//! `mcap::Writer` writes, with every index, statistic and CRC (`tests/writer_conformance.rs`
//! checks it with the mcap crate's readers).
//!
//! [`CdrWriter`] is a small serializer for ROS 2 messages (XCDR1 little-endian with the 4-byte
//! encapsulation header, primitives aligned to their size relative to the end of that header),
//! enough for `std_msgs/msg/Float64`, `std_msgs/msg/Header` and `sensor_msgs/msg/Temperature`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

mod file;
mod records;

use file::{Fault, RawWriter};

/// Everything that can go wrong while writing an MCAP file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    /// Creating the temporary file in the destination's folder failed.
    #[error("cannot create a temporary file in {} for {} (does the folder exist and is it writable?)", dir.display(), path.display())]
    CreateTemp {
        /// Destination path.
        path: PathBuf,
        /// Folder the temporary file was to be created in.
        dir: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Writing to the temporary file (or compressing a chunk) failed.
    #[error("writing MCAP {what} for {} failed", path.display())]
    Io {
        /// Destination path.
        path: PathBuf,
        /// Which record or step (e.g. `channel /rlg/gyro`).
        what: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A record the MCAP format cannot hold, or that contradicts one already written.
    #[error("cannot write MCAP {what} for {}: {why}", path.display())]
    Refused {
        /// Destination path.
        path: PathBuf,
        /// Which record (e.g. `schema sensor_msgs/msg/Imu (id 3)`).
        what: String,
        /// Why, and what would be accepted.
        why: String,
    },
    /// An earlier write to this file failed; nothing more is written to it.
    #[error("MCAP {what} for {} not written: an earlier write to the file failed", path.display())]
    AfterFailure {
        /// Destination path.
        path: PathBuf,
        /// Which record.
        what: String,
    },
    /// Flushing or renaming the finished temporary file failed.
    #[error("cannot move the finished MCAP into place at {}", path.display())]
    Persist {
        /// Destination path.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A channel handle that this writer did not hand out.
    #[error(
        "unknown channel handle {channel} for {path}: register channels with add_channel first"
    )]
    UnknownChannel {
        /// Destination path.
        path: PathBuf,
        /// The handle given.
        channel: u16,
    },
}

/// Options of an [`McapFileWriter`], with documented defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// Chunk compression; default zstd.
    pub compression: ChunkCompression,
    /// zstd compression level; default 1 (fast; `0` means zstd's default, 3).
    pub compression_level: u32,
    /// Target uncompressed chunk size in bytes; default 4 MiB.
    pub chunk_size_bytes: u64,
    /// MCAP header `profile`; default empty. Use `"ros2"` for CDR files.
    pub profile: String,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd,
            compression_level: 1,
            chunk_size_bytes: 4 * 1024 * 1024,
            profile: String::new(),
        }
    }
}

/// Chunk compression choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ChunkCompression {
    /// No compression.
    None,
    /// zstd (default).
    Zstd,
    /// LZ4 frames.
    Lz4,
}

/// Handle of a registered channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ChannelId(u16);

/// A schema to register with a channel.
#[derive(Debug, Clone, Copy)]
pub struct SchemaDef<'a> {
    /// Schema name, e.g. `sensor_msgs/msg/Temperature`.
    pub name: &'a str,
    /// Schema encoding: `jsonschema`, `ros2msg`, ...
    pub encoding: &'a str,
    /// Schema text.
    pub data: &'a [u8],
}

/// Summary of a finished file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteSummary {
    /// Where the file now is.
    pub path: PathBuf,
    /// Messages written.
    pub message_count: u64,
}

/// A chunked MCAP writer that only ever exposes a complete file at its destination.
pub struct McapFileWriter {
    path: PathBuf,
    inner: Option<RawWriter<BufWriter<NamedTempFile>>>,
    sequences: BTreeMap<u16, u32>,
    message_count: u64,
}

impl std::fmt::Debug for McapFileWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapFileWriter")
            .field("path", &self.path)
            .field("message_count", &self.message_count)
            .finish()
    }
}

impl McapFileWriter {
    /// Starts a file that will appear at `path` on [`finish`](Self::finish).
    pub fn create(path: impl AsRef<Path>, options: &WriterOptions) -> Result<Self, WriteError> {
        let path = path.as_ref().to_path_buf();
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let tmp =
            driftfuse_core::atomic::temp_beside(&path, "", ".mcap.tmp").map_err(|source| {
                WriteError::CreateTemp {
                    path: path.clone(),
                    dir,
                    source,
                }
            })?;
        let library = format!("driftfuse-mcap {}", env!("CARGO_PKG_VERSION"));
        let writer = RawWriter::new(
            BufWriter::with_capacity(1 << 20, tmp),
            options.compression,
            options.compression_level,
            options.chunk_size_bytes,
            &options.profile,
            &library,
        )
        .map_err(|f| fault(&path, "header", f))?;
        Ok(Self {
            path,
            inner: Some(writer),
            sequences: BTreeMap::new(),
            message_count: 0,
        })
    }

    /// Destination path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn writer(&mut self) -> (&Path, &mut RawWriter<BufWriter<NamedTempFile>>) {
        // `inner` is only taken by `finish`, which consumes `self`.
        match self.inner.as_mut() {
            Some(w) => (&self.path, w),
            None => unreachable!("McapFileWriter used after finish"),
        }
    }

    /// Registers a channel on `topic` with `message_encoding` (`json`, `cdr`, ...), its schema
    /// (or none) and channel metadata (e.g. `unit`). A schema or channel with the content of
    /// one registered before gets that one's id.
    pub fn add_channel(
        &mut self,
        topic: &str,
        message_encoding: &str,
        schema: Option<SchemaDef<'_>>,
        metadata: &BTreeMap<String, String>,
    ) -> Result<ChannelId, WriteError> {
        let (path, w) = self.writer();
        let schema_id = match schema {
            Some(s) => w
                .add_schema(s.content())
                .map_err(|f| fault(path, &format!("schema {}", s.name), f))?,
            None => 0,
        };
        let id = w
            .add_channel(channel(schema_id, topic, message_encoding, metadata))
            .map_err(|f| fault(path, &format!("channel {topic}"), f))?;
        self.sequences.entry(id).or_insert(0);
        Ok(ChannelId(id))
    }

    /// Registers a schema under its id in another file (`id` > 0), so a copied file keeps its
    /// schema ids; the same content may be registered under several ids.
    pub fn add_schema_with_id(
        &mut self,
        id: u16,
        schema: SchemaDef<'_>,
    ) -> Result<u16, WriteError> {
        let (path, w) = self.writer();
        w.add_schema_with_id(id, schema.content())
            .map_err(|f| fault(path, &format!("schema {} (id {id})", schema.name), f))
    }

    /// Registers a channel under its id in another file, on a schema registered with
    /// [`add_schema_with_id`](Self::add_schema_with_id) (or 0 for none), with its metadata.
    pub fn add_channel_with_id(
        &mut self,
        id: u16,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<ChannelId, WriteError> {
        let (path, w) = self.writer();
        let id = w
            .add_channel_with_id(id, channel(schema_id, topic, message_encoding, metadata))
            .map_err(|f| fault(path, &format!("channel {topic} (id {id})"), f))?;
        self.sequences.entry(id).or_insert(0);
        Ok(ChannelId(id))
    }

    /// Writes an attachment record.
    pub fn write_attachment(
        &mut self,
        log_time_ns: u64,
        create_time_ns: u64,
        name: &str,
        media_type: &str,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let (path, w) = self.writer();
        w.attachment(&records::Attachment {
            log_time_ns,
            create_time_ns,
            name,
            media_type,
            data,
        })
        .map_err(|f| fault(path, &format!("attachment {name}"), f))
    }

    /// Writes one message with an explicit sequence number.
    pub fn write_with_sequence(
        &mut self,
        channel: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let header = records::MessageHeader {
            channel_id: channel.0,
            sequence,
            log_time_ns,
            publish_time_ns,
        };
        let (path, w) = self.writer();
        w.message(&header, data)
            .map_err(|f| fault(path, &format!("message on channel {}", channel.0), f))?;
        self.message_count += 1;
        Ok(())
    }

    /// Writes one message; the sequence number counts up per channel from 0.
    pub fn write(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let seq = match self.sequences.get_mut(&channel.0) {
            Some(s) => {
                let v = *s;
                *s = s.wrapping_add(1);
                v
            }
            None => {
                return Err(WriteError::UnknownChannel {
                    path: self.path.as_path().into(),
                    channel: channel.0,
                })
            }
        };
        self.write_with_sequence(channel, seq, log_time_ns, publish_time_ns, data)
    }

    /// Writes a metadata record (name plus string map).
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        let (path, w) = self.writer();
        w.metadata(name, entries)
            .map_err(|f| fault(path, &format!("metadata {name}"), f))
    }

    /// Writes the summary and footer, flushes, and renames the file into place.
    pub fn finish(mut self) -> Result<WriteSummary, WriteError> {
        let path = self.path.clone();
        let w = match self.inner.take() {
            Some(w) => w,
            None => unreachable!("McapFileWriter finished twice"),
        };
        let buf = w
            .finish()
            .map_err(|f| fault(&path, "summary and footer", f))?;
        let tmp = buf.into_inner().map_err(|e| WriteError::Persist {
            path: path.clone(),
            source: e.into_error(),
        })?;
        tmp.as_file()
            .sync_all()
            .map_err(|source| WriteError::Persist {
                path: path.clone(),
                source,
            })?;
        let file: File = tmp.persist(&path).map_err(|e| WriteError::Persist {
            path: path.clone(),
            source: e.error,
        })?;
        drop(file);
        Ok(WriteSummary {
            path,
            message_count: self.message_count,
        })
    }
}

impl SchemaDef<'_> {
    fn content(&self) -> records::Schema {
        records::Schema {
            name: self.name.to_string(),
            encoding: self.encoding.to_string(),
            data: self.data.to_vec(),
        }
    }
}

fn channel(
    schema_id: u16,
    topic: &str,
    message_encoding: &str,
    metadata: &BTreeMap<String, String>,
) -> records::Channel {
    records::Channel {
        schema_id,
        topic: topic.to_string(),
        message_encoding: message_encoding.to_string(),
        metadata: metadata.clone(),
    }
}

/// The public error for a writer fault on `what` in the file for `path`.
fn fault(path: &Path, what: &str, f: Fault) -> WriteError {
    let path = path.to_path_buf();
    let what = what.to_string();
    let why = match f {
        Fault::Io(source) => return WriteError::Io { path, what, source },
        Fault::Failed => return WriteError::AfterFailure { path, what },
        Fault::UnknownChannel(channel) => return WriteError::UnknownChannel { path, channel },
        Fault::TooLong => {
            "a string, map or byte array is longer than MCAP's 4 GiB length field".into()
        }
        Fault::SchemaIdZero => "schema id 0 means 'no schema'; give an id from 1 to 65535".into(),
        Fault::UnknownSchema(id) => {
            format!("schema id {id} is not registered; register it with add_schema_with_id first")
        }
        Fault::ConflictingSchema(id) => {
            format!("schema id {id} is already registered with other content")
        }
        Fault::ConflictingChannel(id) => {
            format!("channel id {id} is already registered with other content")
        }
        Fault::TooManySchemas => "all 65535 schema ids are taken".into(),
        Fault::TooManyChannels => "all 65536 channel ids are taken".into(),
    };
    WriteError::Refused { path, what, why }
}

/// Serializer for ROS 2 CDR messages (little-endian, with the `00 01 00 00` encapsulation
/// header). Reuse one value across messages with [`CdrWriter::start`] to avoid allocations.
#[derive(Debug, Clone, Default)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    /// Encapsulation header for CDR little-endian.
    pub const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

    /// An empty writer; call [`start`](Self::start) before each message.
    pub fn new() -> Self {
        let mut w = Self {
            buf: Vec::with_capacity(64),
        };
        w.start();
        w
    }

    /// Clears the buffer and writes the encapsulation header.
    pub fn start(&mut self) -> &mut Self {
        self.buf.clear();
        self.buf.extend_from_slice(&Self::HEADER);
        self
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - Self::HEADER.len();
        let pad = (n - pos % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    /// Appends a `uint8`/`byte`/`bool`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    /// Appends an `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends an `int64`.
    pub fn i64(&mut self, v: i64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a `uint64`.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a `float32`.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a `string`: `uint32` length including the NUL, the bytes, a NUL.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }
    /// Appends a `std_msgs/msg/Header` (`builtin_interfaces/Time stamp`, `string frame_id`) for a
    /// stamp in nanoseconds.
    pub fn header(&mut self, stamp_ns: u64, frame_id: &str) -> &mut Self {
        let sec = (stamp_ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        let nanosec = (stamp_ns % 1_000_000_000) as u32;
        self.i32(sec).u32(nanosec).string(frame_id)
    }
    /// The message bytes so far.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_temperature_layout() {
        let mut w = CdrWriter::new();
        w.header(1_500_000_000, "ab").f64(21.5).f64(0.25);
        let b = w.as_bytes();
        assert_eq!(&b[..4], &CdrWriter::HEADER);
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&b[12..16], &3u32.to_le_bytes());
        assert_eq!(&b[16..19], b"ab\0");
        // 15 bytes of body so far -> pad to 16 before the f64.
        assert_eq!(b[19], 0);
        assert_eq!(&b[20..28], &21.5f64.to_le_bytes());
        assert_eq!(&b[28..36], &0.25f64.to_le_bytes());
        assert_eq!(b.len(), 36);
    }

    #[test]
    fn drop_without_finish_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.mcap");
        {
            let mut w = McapFileWriter::create(&path, &WriterOptions::default()).unwrap();
            let c = w.add_channel("/a", "json", None, &BTreeMap::new()).unwrap();
            w.write(c, 1, 1, b"{}").unwrap();
        }
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[cfg(unix)]
    #[test]
    fn finished_file_has_an_ordinary_mode_not_the_temp_files() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.mcap");
        let w = McapFileWriter::create(&path, &WriterOptions::default()).unwrap();
        w.finish().unwrap();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        // Same mode as a file created the ordinary way (0666 less the umask), not the temp
        // file's private 0600.
        let plain = dir.path().join("plain");
        std::fs::write(&plain, b"").unwrap();
        let plain_mode = std::fs::metadata(&plain).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, plain_mode & 0o777, "mode {mode:o}");
    }

    #[test]
    fn finish_is_deterministic_and_readable() {
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = Vec::new();
        for name in ["a.mcap", "b.mcap"] {
            let path = dir.path().join(name);
            let mut w = McapFileWriter::create(&path, &WriterOptions::default()).unwrap();
            let schema = SchemaDef {
                name: "t",
                encoding: "jsonschema",
                data: br#"{"type":"object"}"#,
            };
            let c = w
                .add_channel("/a", "json", Some(schema), &BTreeMap::new())
                .unwrap();
            for i in 0..1000u64 {
                w.write(c, i * 10, i * 10, format!("{{\"v\":{i}}}").as_bytes())
                    .unwrap();
            }
            let mut md = BTreeMap::new();
            md.insert("k".to_string(), "v".to_string());
            w.write_metadata("m", &md).unwrap();
            let s = w.finish().unwrap();
            assert_eq!(s.message_count, 1000);
            bytes.push(std::fs::read(&path).unwrap());
        }
        assert_eq!(bytes[0], bytes[1]);
        let n = mcap::MessageStream::new(&bytes[0]).unwrap().count();
        assert_eq!(n, 1000);
    }
}
