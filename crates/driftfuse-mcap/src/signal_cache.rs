//! A folder of decoded signal sets, so that reading the same signals from the same unchanged
//! file again costs a copy instead of a decode: what makes a pipeline's second run on a large
//! log (or a compare matrix's hundredth cell on a simulated dataset) start in a fraction of a
//! second.
//!
//! An entry is keyed by the file's canonical path and the request (the signal specs and the
//! read options), and holds the [`FileStamp`] of the file it was decoded from; a lookup whose
//! file has another stamp, or whose entry is unreadable, cut short or of another format,
//! decodes the file again and replaces the entry. Only clean reads are stored: a damaged
//! file's set, a read through a registry with decoders of the caller's own (whose behaviour
//! the cache cannot know) or a set over [`DEFAULT_MAX_ENTRY_BYTES`] (about 16 bytes a
//! sample) is decoded every time. Nothing is evicted: an entry of a file that changed is
//! replaced at its next read, and the folder may be deleted at any time (the next read
//! decodes again).
//!
//! The entry format (little-endian): `DFSIGNAL`, the header's length (u64) and the header
//! (JSON: format, crate version, path, request, stamp, read path, per signal its row counts),
//! then per signal `rows` i64 times followed by `rows` f64 values. Entries are written to a
//! temporary file and renamed, so a reader running beside a writer sees the old entry or the
//! new one, never a part.

use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use driftfuse_core::cache::{file_name_part, key_hash, FileStamp};
use polars::prelude::{DataFrame, Float64Chunked, Int64Chunked};
use serde::{Deserialize, Serialize};

use crate::decode::DecoderRegistry;
use crate::error::IngestError;
use crate::reader::{ReadOptions, ReadPath};
use crate::signals::{read_signals_with, signal_frame, Signal, SignalSet, SignalSpec, SignalStats};

/// Bumped whenever the entry layout, or what a decode yields for the same bytes, changes.
const FORMAT: u32 = 1;
const MAGIC: &[u8; 8] = b"DFSIGNAL";

/// A folder of decoded signal sets (see the module notes).
#[derive(Debug, Clone)]
pub struct SignalCache {
    dir: PathBuf,
    max_entry_bytes: u64,
}

/// The largest entry a [`SignalCache`] stores by default: 2 GiB, some 134 million samples (a
/// 100 Hz gyro and a dozen slower channels for two weeks). A larger set is decoded each time
/// rather than doubling a very large log's footprint on disk.
pub const DEFAULT_MAX_ENTRY_BYTES: u64 = 2 << 30;

/// What a cached read did.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Lookup {
    /// The set came from the cache.
    Hit,
    /// The file was decoded and the set stored.
    Stored,
    /// The file was decoded and the set not stored, for the reason given.
    NotStored(String),
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Header {
    format: u32,
    crate_version: String,
    path: String,
    request: String,
    stamp: FileStamp,
    read_path: ReadPath,
    fallback_reason: Option<String>,
    signals: Vec<Counts>,
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Counts {
    name: String,
    rows: u64,
    duplicate_timestamps: u64,
    out_of_order: u64,
}

impl SignalCache {
    /// A cache in `dir` (created at the first store), storing entries of at most
    /// [`DEFAULT_MAX_ENTRY_BYTES`].
    pub fn new(dir: impl Into<PathBuf>) -> SignalCache {
        SignalCache {
            dir: dir.into(),
            max_entry_bytes: DEFAULT_MAX_ENTRY_BYTES,
        }
    }

    /// The same cache storing entries of at most `bytes` (about 16 bytes per sample); larger
    /// sets are decoded every time ([`Lookup::NotStored`]).
    pub fn with_max_entry_bytes(mut self, bytes: u64) -> SignalCache {
        self.max_entry_bytes = bytes;
        self
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// [`read_signals_with`] through the cache: the stored set when the file is unchanged
    /// since it was stored, else a decode (stored when the read was clean).
    ///
    /// # Errors
    /// What [`read_signals_with`] returns; a cache that cannot be read or written is never an
    /// error (the set is decoded, and [`Lookup::NotStored`] says why it was not kept).
    pub fn read_signals(
        &self,
        path: &Path,
        signals: &[SignalSpec],
        options: &ReadOptions,
        registry: &DecoderRegistry,
    ) -> Result<(SignalSet, Lookup), IngestError> {
        if !registry.is_builtin() {
            let set = read_signals_with(path, signals, options, registry)?;
            return Ok((set, Lookup::NotStored("custom decoders".into())));
        }
        let (Ok(canonical), Ok(before)) = (path.canonicalize(), FileStamp::of(path)) else {
            let set = read_signals_with(path, signals, options, registry)?;
            return Ok((set, Lookup::NotStored("the file has no stamp".into())));
        };
        let canonical = canonical.to_string_lossy().into_owned();
        let request = request_key(signals, options);
        let entry = self.entry_path(&canonical, &request);
        if let Some(set) = load(&entry, &canonical, &request, before, signals) {
            return Ok((set, Lookup::Hit));
        }
        let set = read_signals_with(path, signals, options, registry)?;
        let rows: u64 = set.signals.iter().map(|s| s.stats.rows).sum();
        let lookup = if set.damage.is_some() {
            Lookup::NotStored("the file is damaged".into())
        } else if rows.saturating_mul(16) > self.max_entry_bytes {
            Lookup::NotStored(format!(
                "{rows} samples are over the cache's {} bytes per entry",
                self.max_entry_bytes
            ))
        } else if FileStamp::of(path).ok() != Some(before) {
            Lookup::NotStored("the file changed while it was read".into())
        } else {
            match store(&entry, &canonical, &request, before, &set) {
                Ok(()) => Lookup::Stored,
                Err(e) => Lookup::NotStored(format!("{}: {e}", entry.display())),
            }
        };
        Ok((set, lookup))
    }

    fn entry_path(&self, canonical: &str, request: &str) -> PathBuf {
        let h = key_hash(format!("{canonical}\n{request}").as_bytes());
        let stem: String = Path::new(canonical)
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned())
            .chars()
            .take(48)
            .collect();
        let safe = file_name_part(&stem);
        self.dir.join(format!("{safe}-{h:016x}.signals"))
    }
}

/// The request as text: the specs and every read option that changes what is read.
fn request_key(signals: &[SignalSpec], options: &ReadOptions) -> String {
    let specs = serde_json::to_string(signals).unwrap_or_default();
    format!("{specs}\n{options:?}")
}

fn load(
    entry: &Path,
    canonical: &str,
    request: &str,
    stamp: FileStamp,
    specs: &[SignalSpec],
) -> Option<SignalSet> {
    let file = std::fs::File::open(entry).ok()?;
    let total = file.metadata().ok()?.len();
    let mut r = BufReader::with_capacity(1 << 16, file);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).ok()?;
    if &magic != MAGIC {
        return None;
    }
    let header_len = read_u64(&mut r)?;
    if header_len > total {
        return None;
    }
    let mut text = vec![0u8; usize::try_from(header_len).ok()?];
    r.read_exact(&mut text).ok()?;
    let h: Header = serde_json::from_slice(&text).ok()?;
    let fits = h.format == FORMAT
        && h.crate_version == env!("CARGO_PKG_VERSION")
        && h.path == canonical
        && h.request == request
        && h.stamp == stamp
        && h.signals.len() == specs.len();
    let rows: u64 = h.signals.iter().map(|c| c.rows).sum();
    if !fits || 16 + header_len + rows.checked_mul(16)? != total {
        return None;
    }
    let mut out = Vec::with_capacity(specs.len());
    for (spec, c) in specs.iter().zip(&h.signals) {
        if c.name != spec.name {
            return None;
        }
        let n = usize::try_from(c.rows).ok()?;
        let t = read_words(&mut r, n, i64::from_le_bytes)?;
        let v = read_words(&mut r, n, f64::from_le_bytes)?;
        out.push(Signal {
            spec: spec.clone(),
            frame: signal_frame(&spec.name, t, v).ok()?,
            stats: SignalStats {
                rows: c.rows,
                duplicate_timestamps: c.duplicate_timestamps,
                out_of_order: c.out_of_order,
            },
        });
    }
    Some(SignalSet {
        signals: out,
        path: h.read_path,
        fallback_reason: h.fallback_reason,
        damage: None,
    })
}

fn read_u64(r: &mut impl Read) -> Option<u64> {
    let mut b = [0u8; 8];
    r.read_exact(&mut b).ok()?;
    Some(u64::from_le_bytes(b))
}

/// `n` eight-byte words, read in blocks.
fn read_words<T>(r: &mut impl Read, n: usize, word: fn([u8; 8]) -> T) -> Option<Vec<T>> {
    let mut out = Vec::with_capacity(n);
    let mut block = vec![0u8; 8 * 8192];
    let mut left = n;
    while left > 0 {
        let k = left.min(8192);
        let bytes = &mut block[..8 * k];
        r.read_exact(bytes).ok()?;
        out.extend(bytes.chunks_exact(8).map(|c| {
            let mut w = [0u8; 8];
            w.copy_from_slice(c);
            word(w)
        }));
        left -= k;
    }
    Some(out)
}

fn store(
    entry: &Path,
    canonical: &str,
    request: &str,
    stamp: FileStamp,
    set: &SignalSet,
) -> std::io::Result<()> {
    let columns = set
        .signals
        .iter()
        .map(|s| frame_columns(&s.frame))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| std::io::Error::other("a frame is not (t_ns: i64, value: f64)"))?;
    // Written from the frames' own arrays: no second copy of the columns in memory.
    let header = Header {
        format: FORMAT,
        crate_version: env!("CARGO_PKG_VERSION").into(),
        path: canonical.into(),
        request: request.into(),
        stamp,
        read_path: set.path,
        fallback_reason: set.fallback_reason.clone(),
        signals: set
            .signals
            .iter()
            .map(|s| Counts {
                name: s.spec.name.clone(),
                rows: s.stats.rows,
                duplicate_timestamps: s.stats.duplicate_timestamps,
                out_of_order: s.stats.out_of_order,
            })
            .collect(),
    };
    let text = serde_json::to_vec(&header).map_err(std::io::Error::other)?;
    if let Some(dir) = entry.parent() {
        std::fs::create_dir_all(dir)?;
    }
    // No fsync: a cache entry lost or cut short by a crash is a miss (the length check).
    let tmp = driftfuse_core::atomic::temp_beside(entry, "signals-", ".tmp")?;
    let mut w = BufWriter::with_capacity(1 << 16, tmp);
    w.write_all(MAGIC)?;
    w.write_all(&(text.len() as u64).to_le_bytes())?;
    w.write_all(&text)?;
    let mut block = Vec::with_capacity(8 * 8192);
    for (t, v) in columns {
        write_words(&mut w, &mut block, t.into_no_null_iter(), i64::to_le_bytes)?;
        let v = v.iter().map(|x| x.unwrap_or(f64::NAN));
        write_words(&mut w, &mut block, v, f64::to_le_bytes)?;
    }
    let tmp = w.into_inner().map_err(|e| e.into_error())?;
    tmp.persist(entry).map_err(|e| e.error)?;
    Ok(())
}

/// `words` as eight-byte words, converted in blocks of 8192.
fn write_words<T>(
    w: &mut impl Write,
    block: &mut Vec<u8>,
    words: impl Iterator<Item = T>,
    bytes: fn(T) -> [u8; 8],
) -> std::io::Result<()> {
    block.clear();
    for x in words {
        block.extend(bytes(x));
        if block.len() == 8 * 8192 {
            w.write_all(block)?;
            block.clear();
        }
    }
    w.write_all(block)
}

/// A signal frame's two columns, as stored: times without nulls (NaN values are data, a JSON
/// null reads as NaN, and are written as NaN).
fn frame_columns(frame: &DataFrame) -> Option<(&Int64Chunked, &Float64Chunked)> {
    let t = frame.column("t_ns").ok()?.i64().ok()?;
    let v = frame.column("value").ok()?.f64().ok()?;
    (t.null_count() == 0).then_some((t, v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::{DecodeError, MessageDecoder};
    use crate::write::{McapFileWriter, WriterOptions};

    fn log(path: &Path, n: u64, offset: f64) {
        let mut w = McapFileWriter::create(path, &WriterOptions::default()).unwrap();
        let ch = w
            .add_channel("/temp", "json", None, &Default::default())
            .unwrap();
        for i in 0..n {
            // Fixed width, so a rewrite with another offset has the same size.
            let body = format!("{{\"c\": {:>8.2}}}", i as f64 * 0.5 + offset);
            w.write(ch, i * 1_000_000_000, i * 1_000_000_000, body.as_bytes())
                .unwrap();
        }
        w.finish().unwrap();
    }

    /// A log of `n` one-second samples on `/temp`, a cache beside it, and the request.
    fn fixture(n: u64) -> (tempfile::TempDir, PathBuf, SignalCache, [SignalSpec; 1]) {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("chamber.mcap");
        log(&file, n, 0.0);
        let cache = SignalCache::new(dir.path().join("cache"));
        (dir, file, cache, [SignalSpec::new("T", "/temp", "c")])
    }

    fn refuse(_: &str, _: &[u8]) -> Result<Box<dyn MessageDecoder>, DecodeError> {
        Err(DecodeError::Schema("not this one".into()))
    }

    fn values(set: &SignalSet) -> Vec<f64> {
        set.signals[0]
            .frame
            .column("value")
            .unwrap()
            .f64()
            .unwrap()
            .into_no_null_iter()
            .collect()
    }

    #[test]
    fn a_second_read_is_a_hit_and_the_same_set() {
        let (_dir, file, cache, specs) = fixture(500);
        let opts = ReadOptions::default();
        let reg = DecoderRegistry::builtin();
        let (first, l1) = cache.read_signals(&file, &specs, &opts, &reg).unwrap();
        let (second, l2) = cache.read_signals(&file, &specs, &opts, &reg).unwrap();
        assert_eq!((l1, l2), (Lookup::Stored, Lookup::Hit));
        assert!(first.signals[0].frame.equals(&second.signals[0].frame));
        assert_eq!(first.signals[0].stats, second.signals[0].stats);
        assert_eq!(first.path, second.path);
        // Another request of the same file is another entry.
        let other = [SignalSpec::new("temp", "/temp", "c")];
        let (_, l3) = cache.read_signals(&file, &other, &opts, &reg).unwrap();
        assert_eq!(l3, Lookup::Stored);
    }

    #[test]
    fn a_changed_file_or_a_damaged_entry_is_decoded_again() {
        let (_dir, file, cache, specs) = fixture(200);
        let opts = ReadOptions::default();
        let reg = DecoderRegistry::builtin();
        cache.read_signals(&file, &specs, &opts, &reg).unwrap();
        // Rewritten in place with the same size and other values.
        std::thread::sleep(std::time::Duration::from_millis(20));
        log(&file, 200, 1.0);
        let (set, l) = cache.read_signals(&file, &specs, &opts, &reg).unwrap();
        assert_eq!(l, Lookup::Stored);
        assert_eq!(values(&set)[0], 1.0);
        // An entry cut short is a miss, then replaced.
        let entry = std::fs::read_dir(cache.dir())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|x| x == "signals"))
            .unwrap();
        let bytes = std::fs::read(&entry).unwrap();
        std::fs::write(&entry, &bytes[..bytes.len() - 8]).unwrap();
        let (again, l) = cache.read_signals(&file, &specs, &opts, &reg).unwrap();
        assert_eq!(l, Lookup::Stored);
        assert_eq!(values(&again), values(&set));
        assert_eq!(std::fs::read(&entry).unwrap(), bytes);
    }

    #[test]
    fn custom_decoders_bypass_the_cache() {
        let (dir, file, cache, specs) = fixture(500);
        let mut reg = DecoderRegistry::builtin();
        reg.register("cdr", "ros2msg", refuse);
        let (_, l) = cache
            .read_signals(&file, &specs, &ReadOptions::default(), &reg)
            .unwrap();
        assert!(matches!(l, Lookup::NotStored(_)), "{l:?}");
        assert!(!cache.dir().exists());
        // Nor is a set past the size bound stored (500 samples, 16 bytes each).
        let small = SignalCache::new(dir.path().join("small")).with_max_entry_bytes(16 * 499);
        let (_, l) = small
            .read_signals(
                &file,
                &specs,
                &ReadOptions::default(),
                &DecoderRegistry::builtin(),
            )
            .unwrap();
        assert!(
            matches!(l, Lookup::NotStored(ref why) if why.contains("over")),
            "{l:?}"
        );
        assert!(!small.dir().exists());
        let mut own = DecoderRegistry::empty();
        own.register("json", "", refuse);
        assert!(!own.is_builtin() && DecoderRegistry::builtin().is_builtin());
    }
}
