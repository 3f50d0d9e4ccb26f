//! Helpers shared by the fuzz targets (not part of driftfuse's API).

use std::path::PathBuf;
use std::sync::Arc;

use driftfuse_mcap::{ChannelInfo, IngestError, MessageSink, RawMessage, SignalSpec, TimeBase};

/// Writes one input to this process's scratch file and returns its path.
///
/// The reader's public entry points take a path (it memory-maps the file), and driftfuse has no
/// in-memory entry point; a file in `/dev/shm` (RAM) costs a few microseconds per input. One
/// file per process, so several fuzzers (or `-fork`/`-jobs` workers) never share one.
pub fn write_input(data: &[u8]) -> PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("driftfuse-fuzz-{}.mcap", std::process::id()));
    std::fs::write(&path, data).expect("write the fuzz input file");
    path
}

/// Read options picked from the input's length, so that plain MCAP seeds (no option prefix)
/// reach every combination of `verify_crc` and `strict`.
pub fn flags(data: &[u8]) -> (bool, bool) {
    (data.len() % 2 == 1, data.len() % 4 >= 2)
}

/// A sink that touches every message (so a bad slice would be read) and keeps nothing.
#[derive(Default)]
pub struct Touch {
    /// Bytes seen.
    pub bytes: u64,
    /// Channels seen.
    pub channels: u64,
}

impl MessageSink for Touch {
    fn channel(&mut self, _channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        self.channels += 1;
        Ok(())
    }
    fn message(
        &mut self,
        _channel: Option<&Arc<ChannelInfo>>,
        message: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        self.bytes += message.data.iter().map(|&b| u64::from(b)).sum::<u64>() & 1;
        Ok(())
    }
}

/// At most four signals, one per channel: each channel's first numeric field (as `inspect`
/// or the decoder lists them), timed by `header.stamp` where the message has one.
pub fn signal_specs<'a>(
    channels: impl Iterator<Item = (&'a str, &'a [String])>,
    len: usize,
) -> Vec<SignalSpec> {
    let mut out = Vec::new();
    for (i, (topic, fields)) in channels.enumerate().take(4) {
        let Some(field) = fields.iter().find(|f| !f.starts_with('…')) else {
            continue;
        };
        let mut spec = SignalSpec::new(&format!("s{i}"), topic, field);
        if fields.iter().any(|f| f.starts_with("header.stamp.")) {
            spec.time_base = TimeBase::Field("header.stamp".into());
        } else if len % 3 == 0 {
            spec.time_base = TimeBase::PublishTime;
        }
        out.push(spec);
    }
    out
}
