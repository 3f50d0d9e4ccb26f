//! Ingest throughput: raw `mcap::MessageStream` iteration against `read_signals` into frames.
//!
//! `cargo run --release -p driftfuse-mcap --example bench_ingest [-- MESSAGES]` (default 10 000 000).
//! Writes a zstd file of small messages (half `std_msgs/msg/Float64` CDR, half JSON `{"v": x}`)
//! into a temporary folder, then times each reader in its own child process so that each peak
//! memory (VmHWM, which includes the file's mapped pages that were touched) is its own. The
//! decode runs twice: automatic mode (indexed on this file) and forced streamed.

use std::io::BufWriter;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use driftfuse_mcap::{read_signals, ReadMode, ReadOptions, SignalSpec};

const FLOAT64: &str = "float64 data\n";

fn status_kib(key: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

/// Peak resident set, and the anonymous (heap) and file-backed parts now, in KiB.
fn memory() -> String {
    format!(
        "{} {} {}",
        status_kib("VmHWM:"),
        status_kib("RssAnon:"),
        status_kib("RssFile:")
    )
}

fn generate(path: &Path, n: u64) -> Result<(), Box<dyn std::error::Error>> {
    let file = BufWriter::new(std::fs::File::create(path)?);
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .profile("ros2")
        .create(file)?;
    let cdr_schema = w.add_schema("std_msgs/msg/Float64", "ros2msg", FLOAT64.as_bytes())?;
    let json_schema = w.add_schema(
        "bench.Value",
        "jsonschema",
        br#"{"type":"object","properties":{"v":{"type":"number"}}}"#,
    )?;
    let cdr = w.add_channel(cdr_schema, "/cdr", "cdr", &Default::default())?;
    let json = w.add_channel(json_schema, "/json", "json", &Default::default())?;
    let mut payload = Vec::with_capacity(64);
    for i in 0..n {
        let x = (i as f64 * 1e-3).sin();
        payload.clear();
        let channel_id = if i % 2 == 0 {
            payload.extend_from_slice(&[0, 1, 0, 0]);
            payload.extend_from_slice(&x.to_le_bytes());
            cdr
        } else {
            use std::io::Write;
            write!(payload, "{{\"v\":{x}}}")?;
            json
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: i as u32,
            log_time: 1_000_000_000 + i * 1_000_000,
            publish_time: 1_000_000_000 + i * 1_000_000,
        };
        w.write_to_known_channel(&header, &payload)?;
    }
    w.finish()?;
    Ok(())
}

fn raw(path: &Path) -> Result<String, Box<dyn std::error::Error>> {
    let file = std::fs::File::open(path)?;
    // SAFETY: read-only map of a file this process owns for the run.
    let map = unsafe { memmap2::Mmap::map(&file)? };
    let start = Instant::now();
    let (mut n, mut bytes) = (0u64, 0u64);
    for m in mcap::MessageStream::new(&map)? {
        let m = m?;
        n += 1;
        bytes += m.data.len() as u64;
    }
    let s = start.elapsed().as_secs_f64();
    Ok(format!("{n} {bytes} {s} {} Streamed", memory()))
}

fn decode(path: &Path, mode: ReadMode) -> Result<String, Box<dyn std::error::Error>> {
    let specs = [
        SignalSpec::new("cdr", "/cdr", "data"),
        SignalSpec::new("json", "/json", "v"),
    ];
    let start = Instant::now();
    let options = ReadOptions {
        mode,
        ..ReadOptions::default()
    };
    let set = read_signals(path, &specs, &options)?;
    let s = start.elapsed().as_secs_f64();
    let rows: usize = set.signals.iter().map(|s| s.frame.height()).sum();
    Ok(format!("{rows} 0 {s} {} {:?}", memory(), set.path))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 4 && args[1] == "--child" {
        let path = Path::new(&args[3]);
        let line = match args[2].as_str() {
            "raw" => raw(path)?,
            "streamed" => decode(path, ReadMode::Streamed)?,
            _ => decode(path, ReadMode::Auto)?,
        };
        println!("{line}");
        return Ok(());
    }
    let n: u64 = args
        .get(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(10_000_000);
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bench.mcap");
    let t = Instant::now();
    generate(&path, n)?;
    let size = std::fs::metadata(&path)?.len();
    println!(
        "generated {n} messages (half CDR Float64, half JSON), zstd, {:.1} MB, in {:.2} s",
        size as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let exe = std::env::current_exe()?;
    let mut raw_rate = 0.0;
    for kind in ["raw", "decode", "streamed"] {
        let out = Command::new(&exe)
            .args(["--child", kind])
            .arg(&path)
            .output()?;
        if !out.status.success() {
            return Err(format!(
                "{kind} child failed: {}",
                String::from_utf8_lossy(&out.stderr)
            )
            .into());
        }
        let line = String::from_utf8(out.stdout)?;
        let f: Vec<&str> = line.split_whitespace().collect();
        let count: f64 = f[0].parse()?;
        let secs: f64 = f[2].parse()?;
        let mib = |i: usize| -> Result<f64, Box<dyn std::error::Error>> {
            Ok(f[i].parse::<f64>()? / 1024.0)
        };
        let (hwm_mib, anon_mib, file_mib) = (mib(3)?, mib(4)?, mib(5)?);
        let rate = count / secs;
        let label = match kind {
            "raw" => "raw mcap::MessageStream".to_string(),
            _ => format!(
                "read_signals -> 2 DataFrames ({} path)",
                f.get(6).unwrap_or(&"?")
            ),
        };
        println!(
            "{label:<45} {count:>10.0} msgs  {secs:>7.3} s  {:>6.2} M msg/s  {:>7.1} MB/s (file)  peak RSS {hwm_mib:.0} MiB (at end: heap {anon_mib:.0}, mapped file {file_mib:.0})",
            rate / 1e6,
            size as f64 / secs / 1e6,
        );
        if kind == "raw" {
            raw_rate = rate;
        } else {
            let columns_mib = count * 16.0 / (1024.0 * 1024.0);
            println!(
                "decode / raw throughput: {:.0} %; output columns {columns_mib:.0} MiB (t_ns + value, 16 B/row); file {:.0} MiB",
                100.0 * rate / raw_rate,
                size as f64 / (1024.0 * 1024.0)
            );
        }
    }
    Ok(())
}
