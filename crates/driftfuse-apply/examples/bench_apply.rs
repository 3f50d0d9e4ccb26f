//! Apply benchmark: `cargo run --release -p driftfuse-apply --example bench_apply -- MODEL.json
//! LOG.mcap [OUT.mcap]` (what `just bench-apply` runs on a 24 h, 100 Hz simulated log with the
//! paper's fused model).
//!
//! Times `driftfuse_apply::apply` and prints messages per second and the peak memory of this
//! process right after it (VmHWM; also RssAnon, the heap, and RssFile, the mapped pages of the
//! log that were touched, which the kernel reclaims under pressure). Then, for comparison, the
//! ingest of the same file (`read_signals` of the model's signals) plus writing every message
//! to a new MCAP, the two steps apply does in one pass; their peak comes after apply's and is not
//! mixed into it.

use std::path::PathBuf;
use std::time::Instant;

use driftfuse_apply::{apply, ApplyOptions};
use driftfuse_mcap::write::{McapFileWriter, WriterOptions};
use driftfuse_mcap::{read_messages, read_signals, MessageSink, ReadOptions, SignalSpec};

fn status_kib(key: &str) -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .map(|l| l.trim_start_matches(key).trim().to_string())
        })
        .unwrap_or_else(|| "?".into())
}

fn memory() -> String {
    format!(
        "VmHWM {}, RssAnon {}, RssFile {}",
        status_kib("VmHWM:"),
        status_kib("RssAnon:"),
        status_kib("RssFile:")
    )
}

struct Copy {
    w: McapFileWriter,
    ids: std::collections::HashMap<u16, driftfuse_mcap::write::ChannelId>,
}

impl MessageSink for Copy {
    fn channel(
        &mut self,
        c: &std::sync::Arc<driftfuse_mcap::ChannelInfo>,
    ) -> Result<(), driftfuse_mcap::IngestError> {
        let schema = match &c.schema {
            Some(s) => self
                .w
                .add_schema_with_id(
                    s.id,
                    driftfuse_mcap::write::SchemaDef {
                        name: &s.name,
                        encoding: &s.encoding,
                        data: &s.data,
                    },
                )
                .map_err(|e| driftfuse_mcap::IngestError::InvalidSpec(e.to_string()))?,
            None => 0,
        };
        let id = self
            .w
            .add_channel_with_id(c.id, schema, &c.topic, &c.message_encoding, &c.metadata)
            .map_err(|e| driftfuse_mcap::IngestError::InvalidSpec(e.to_string()))?;
        self.ids.insert(c.id, id);
        Ok(())
    }
    fn message(
        &mut self,
        _c: Option<&std::sync::Arc<driftfuse_mcap::ChannelInfo>>,
        m: &driftfuse_mcap::RawMessage<'_>,
    ) -> Result<(), driftfuse_mcap::IngestError> {
        if let Some(id) = self.ids.get(&m.channel_id) {
            self.w
                .write_with_sequence(*id, m.sequence, m.log_time, m.publish_time, m.data)
                .map_err(|e| driftfuse_mcap::IngestError::InvalidSpec(e.to_string()))?;
        }
        Ok(())
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(model), Some(log)) = (args.first(), args.get(1)) else {
        eprintln!("usage: bench_apply MODEL.json LOG.mcap [OUT.mcap]");
        std::process::exit(2);
    };
    let log = PathBuf::from(log);
    let out = args
        .get(2)
        .map(PathBuf::from)
        .unwrap_or_else(|| log.with_extension("applied.mcap"));
    let size_mb = std::fs::metadata(&log)?.len() as f64 / 1e6;
    let opts = ApplyOptions::new(PathBuf::from(model), log.clone(), out.clone());
    let kib = |key: &str| -> u64 {
        status_kib(key)
            .trim_end_matches("kB")
            .trim()
            .parse()
            .unwrap_or(0)
    };
    // Largest heap (RssAnon) and mapped-file (RssFile) residency seen along the way.
    let (mut anon, mut file) = (0u64, 0u64);
    let start = Instant::now();
    let s = apply(&opts, &mut |_| {
        anon = anon.max(kib("RssAnon:"));
        file = file.max(kib("RssFile:"));
    })?;
    let secs = start.elapsed().as_secs_f64();
    let mem = memory();
    let total = s.copied_messages + s.bins + s.defined_bins;
    println!(
        "apply: {} ({size_mb:.0} MB), row `{}`: {} messages copied + {} bias + {} compensated in {secs:.1} s = {:.2} M input messages/s ({:.2} M written/s); {} of {} bins defined",
        log.display(),
        s.row,
        s.copied_messages,
        s.bins,
        s.defined_bins,
        s.copied_messages as f64 / secs / 1e6,
        total as f64 / secs / 1e6,
        s.defined_bins,
        s.bins
    );
    println!(
        "apply peak memory: {mem}; largest seen during the run: RssAnon {anon} kB, RssFile {file} kB"
    );

    // Baseline: the ingest of the model's signals, then copying every message to a new file.
    let run = driftfuse_runfile::RunModels::load(&opts.model)?;
    let inputs = run.inputs.ok_or("model.json has no inputs")?;
    let mut specs = vec![SignalSpec::new(
        "gyro",
        &inputs.gyro.topic,
        &inputs.gyro.field,
    )];
    for (n, c) in &inputs.signals {
        specs.push(SignalSpec::new(n, &c.topic, &c.field));
    }
    let t = Instant::now();
    let set = read_signals(&log, &specs, &ReadOptions::default())?;
    let ingest = t.elapsed().as_secs_f64();
    let rows: u64 = set.signals.iter().map(|s| s.stats.rows).sum();
    drop(set);
    let t = Instant::now();
    let copy_path = log.with_extension("copy.mcap");
    let mut sink = Copy {
        w: McapFileWriter::create(&copy_path, &WriterOptions::default())?,
        ids: Default::default(),
    };
    read_messages(&log, &ReadOptions::default(), &mut sink)?;
    sink.w.finish()?;
    let copy = t.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&copy_path);
    println!(
        "baseline: ingest of {} signals ({rows} samples) {ingest:.1} s + copy of every message {copy:.1} s = {:.1} s (apply {secs:.1} s, {:.2}x)",
        specs.len(),
        ingest + copy,
        (ingest + copy) / secs
    );
    println!("peak memory after the baseline: {}", memory());
    Ok(())
}
