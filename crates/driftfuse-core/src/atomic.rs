//! Output that appears whole or not at all: written to a temporary file in the destination's
//! folder (same file system, so the rename is atomic), synced, then renamed over the
//! destination. A failed or killed write leaves the destination as it was and, at worst, a
//! hidden `.driftfuse-*` temporary file (removed when its handle drops, unless the process is
//! killed).

use std::io::Write;
use std::path::Path;

use tempfile::NamedTempFile;

/// A temporary file beside `path` (in its folder, `.` for a bare name), named
/// `.driftfuse-{prefix}XXXXXX{suffix}`, with the mode an ordinary new file gets (0666 less the
/// umask) rather than tempfile's private 0600. Stream into it, then `persist(path)`.
///
/// # Errors
/// The folder does not exist or is not writable.
pub fn temp_beside(path: &Path, prefix: &str, suffix: &str) -> std::io::Result<NamedTempFile> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let prefix = format!(".driftfuse-{prefix}");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(suffix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir)
}

/// Writes `bytes` to `path` atomically (see the module notes).
///
/// # Errors
/// Creating, writing, syncing or renaming the temporary file failed; `path` is unchanged then.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = temp_beside(path, "", ".tmp")?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_replaces_and_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write(&p, b"one").unwrap();
        write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let missing = dir.path().join("no/such/folder/x");
        assert!(write(&missing, b"x").is_err());
        assert!(!missing.exists());
    }

    #[test]
    fn a_dropped_temporary_file_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.mcap");
        {
            let mut t = temp_beside(&p, "mcap-", ".tmp").unwrap();
            t.write_all(b"partial").unwrap();
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
