//! Benchmark: simulate and write a 24 h run (100 Hz gyro) of the default spec, print messages/s
//! and total time. Run with `cargo run --release -p driftfuse-sim --example bench_sim [-- HOURS [json|cdr] [OUT.mcap]]`.

use std::time::Instant;

use driftfuse_sim::{simulate, DatasetSpec, Encoding, SimOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let hours: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(24.0);
    let encoding = match args.next().as_deref() {
        Some("cdr") => Encoding::Cdr,
        _ => Encoding::Json,
    };
    let spec = DatasetSpec::paper_default();
    let dir = tempfile::tempdir()?;
    let out = match args.next() {
        Some(p) => std::path::PathBuf::from(p),
        None => dir.path().join("bench.mcap"),
    };
    let options = SimOptions {
        duration_s: Some(hours * 3600.0),
        encoding,
        ..SimOptions::default()
    };
    let start = Instant::now();
    let summary = simulate(&spec, 1, &options, &out, &mut |_| {})?;
    let secs = start.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&out)?.len();
    println!(
        "bench-sim: {hours} h of {} ({}), {} messages ({} gyro) in {secs:.2} s = {:.0} messages/s, file {:.1} MB",
        spec.name,
        encoding.as_str(),
        summary.messages,
        summary.run.gyro_samples,
        summary.messages as f64 / secs,
        bytes as f64 / 1e6
    );
    Ok(())
}
