//! Keys for the caches a run keeps beside its inputs: a file's [`FileStamp`] (what changes
//! whenever its content can have changed) and [`key_hash`], the stable 64-bit hash cache file
//! names are made of.
//!
//! A cache entry stores the full key it was made for and the stamp of the file it was read
//! from, and a reader checks both: the hash only names the entry, so a collision or a stale
//! entry is a miss, never a wrong answer.

use std::path::Path;

/// What identifies a file's content on disk without reading it: its size, its modification
/// and status-change times (to the nanosecond) and, on Unix, its device and inode. Rewriting
/// a file, replacing it by another or touching it changes the stamp; the status-change time
/// cannot be set back by a user (unlike the modification time), so a file edited and then
/// given its old modification time still reads as changed. The same rule as git's index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FileStamp {
    /// Size, bytes.
    pub len: u64,
    /// Modification time, ns since the Unix epoch (0 where the platform has none).
    pub modified_ns: i128,
    /// Status-change time, ns since the Unix epoch (0 off Unix).
    pub changed_ns: i128,
    /// Device number (0 off Unix).
    pub dev: u64,
    /// Inode number (0 off Unix).
    pub ino: u64,
}

impl FileStamp {
    /// The stamp of the file at `path` (following links).
    ///
    /// # Errors
    /// The file's metadata cannot be read.
    pub fn of(path: &Path) -> std::io::Result<FileStamp> {
        let m = std::fs::metadata(path)?;
        let modified_ns = m
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos() as i128);
        #[cfg(unix)]
        {
            use std::os::unix::fs::MetadataExt;
            Ok(FileStamp {
                len: m.len(),
                modified_ns,
                changed_ns: i128::from(m.ctime()) * 1_000_000_000 + i128::from(m.ctime_nsec()),
                dev: m.dev(),
                ino: m.ino(),
            })
        }
        #[cfg(not(unix))]
        {
            Ok(FileStamp {
                len: m.len(),
                modified_ns,
                changed_ns: 0,
                dev: 0,
                ino: 0,
            })
        }
    }
}

/// `text` fit for a file name on any platform: ASCII letters, digits, `-` and `_` kept, every
/// other character `_` (the readable part of a cache file's or run file's name).
pub fn file_name_part(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// FNV-1a over `bytes`: a 64-bit hash that this source alone fixes (unlike `std`'s hashers),
/// so a cache file name made of it is the same on every build and platform.
pub fn key_hash(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_hash_is_fnv1a() {
        // The published FNV-1a 64 test vectors.
        assert_eq!(key_hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(key_hash(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(key_hash(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn file_name_parts_keep_only_portable_characters() {
        assert_eq!(
            file_name_part("train[0.6..]/ü x-y_z"),
            "train_0_6______x-y_z"
        );
    }

    #[test]
    fn a_rewritten_file_has_another_stamp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.mcap");
        std::fs::write(&p, b"one").unwrap();
        let first = FileStamp::of(&p).unwrap();
        assert_eq!(first, FileStamp::of(&p).unwrap());
        assert_eq!(first.len, 3);
        // Same size, new content: the times (or, on a coarse clock, the inode of a replaced
        // file) move.
        std::thread::sleep(std::time::Duration::from_millis(20));
        let other = dir.path().join("other");
        std::fs::write(&other, b"two").unwrap();
        std::fs::rename(&other, &p).unwrap();
        assert_ne!(first, FileStamp::of(&p).unwrap());
        assert!(FileStamp::of(&dir.path().join("missing")).is_err());
    }
}
