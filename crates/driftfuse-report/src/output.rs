//! Atomic file output.

use crate::ReportError;
use std::path::Path;

/// Writes `bytes` to `path` atomically: a temp file in the same directory, flushed and synced,
/// then renamed over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    driftfuse_core::atomic::write(path, bytes).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(write_atomic(&dir.path().join("missing/x.txt"), b"x").is_err());
    }

    #[cfg(unix)]
    #[test]
    fn output_is_readable_by_others_like_a_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plot.svg");
        write_atomic(&p, b"<svg/>").unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode();
        // Same mode as a file created the ordinary way (0666 less the umask), not the temp
        // file's private 0600.
        let plain = dir.path().join("plain");
        std::fs::write(&plain, b"").unwrap();
        let plain_mode = std::fs::metadata(&plain).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, plain_mode & 0o777, "mode {mode:o}");
    }
}
