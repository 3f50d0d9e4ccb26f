//! The crate on its own, on a ROS 2 recording: list what the file holds (topics, schemas,
//! encodings, rates, numeric fields), then read chosen fields as time-stamped signals in one
//! pass.
//!
//! ```text
//! cargo run --release -p driftfuse-mcap --example ros2_signals -- FILE [TOPIC:FIELD ...]
//! cargo run --release -p driftfuse-mcap --example ros2_signals -- \
//!     tests/data/mcap/rlg-fixtures/rlg_ros2_cdr.mcap /rlg/imu:angular_velocity.z /rlg/photodiode:data
//! ```
//!
//! Without TOPIC:FIELD arguments it reads the first numeric field of every channel that is not
//! part of a ROS 2 `header`.

use std::process::ExitCode;

use driftfuse_mcap::{inspect, read_signals, InspectOptions, ReadOptions, SignalSpec};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .ok_or("usage: ros2_signals FILE [TOPIC:FIELD ...]")?;
    let report = inspect(path.as_ref(), &InspectOptions::default()).map_err(|e| e.to_string())?;
    println!(
        "{path}: {} messages, {} chunks ({}), summary: {}",
        report.messages, report.chunks, report.compression, report.has_summary
    );
    for c in &report.channels {
        println!(
            "  {:<32} {:<36} {:>4}/{:<10} {:>8} msgs {:>9} Hz  fields: {}",
            c.topic,
            c.schema_name,
            c.message_encoding,
            c.schema_encoding,
            c.message_count,
            c.rate_hz.map_or("-".into(), |r| format!("{r:.3}")),
            c.fields.join(", ")
        );
    }
    let specs: Vec<SignalSpec> = if args.len() > 1 {
        args[1..]
            .iter()
            .map(|a| {
                let (topic, field) = a
                    .rsplit_once(':')
                    .ok_or_else(|| format!("{a:?}: write TOPIC:FIELD, e.g. /rlg/gyro:pulses"))?;
                Ok(SignalSpec::new(a, topic, field))
            })
            .collect::<Result<_, String>>()?
    } else {
        report
            .channels
            .iter()
            .filter_map(|c| {
                c.fields
                    .iter()
                    .find(|f| !f.starts_with("header."))
                    .map(|f| SignalSpec::new(&format!("{}:{f}", c.topic), &c.topic, f))
            })
            .collect()
    };
    let set =
        read_signals(path.as_ref(), &specs, &ReadOptions::default()).map_err(|e| e.to_string())?;
    for s in &set.signals {
        let v: Vec<f64> = s
            .frame
            .column("value")
            .and_then(|c| c.f64().cloned())
            .map_err(|e| e.to_string())?
            .iter()
            .flatten()
            .collect();
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(*x), hi.max(*x))
            });
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "  {:<40} {:>8} rows  min {lo:>12.6}  max {hi:>12.6}  mean {mean:>12.6}",
            s.spec.name, s.stats.rows
        );
    }
    Ok(())
}
