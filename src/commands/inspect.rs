//! `driftfuse inspect FILE [--json] [--strict] [--verify] [--record-length-limit BYTES]`: what an MCAP file holds, field-aware.
//! `driftfuse inspect BAG [--json] [--msg-path DIR]...`: the same for a ROS 2 SQLite3 bag, with
//! where each topic's definition comes from.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use driftfuse_mcap::{inspect, InspectOptions, InspectReport};

/// Flags of `driftfuse inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP file, or a ROS 2 bag (its directory, a `.db3` or its `metadata.yaml`).
    pub file: PathBuf,
    /// Print the stable JSON contract instead of text.
    #[arg(long)]
    pub json: bool,
    /// Fail on a damaged (truncated, corrupt) file instead of reporting what was lost.
    #[arg(long)]
    pub strict: bool,
    /// Check chunk CRCs.
    #[arg(long)]
    pub verify: bool,
    /// Largest record or decompressed chunk accepted, in bytes (default 1 GiB): the guard
    /// against corrupt length fields. Raise it only for a genuine file with huge records.
    #[arg(long, value_name = "BYTES", value_parser = clap::value_parser!(u64).range(1..))]
    pub record_length_limit: Option<u64>,
    /// Bags: a directory holding `PKG/msg/TYPE.msg` definitions of custom types (repeatable).
    #[arg(long = "msg-path")]
    pub msg_paths: Vec<PathBuf>,
}

/// `inspect` of a ROS 2 bag.
fn run_bag(args: &Args) -> anyhow::Result<()> {
    let bag = driftfuse_rosbag2::Bag::open(&args.file, &args.msg_paths)
        .with_context(|| format!("cannot inspect {}", args.file.display()))?;
    let report =
        driftfuse_rosbag2::inspect(&bag, &driftfuse_mcap::decode::DecoderRegistry::builtin())
            .with_context(|| format!("cannot inspect {}", args.file.display()))?;
    if args.json {
        let text = serde_json::to_string_pretty(&report).context("serialising the report")?;
        println!("{text}");
        return Ok(());
    }
    let mut s = String::new();
    let _ = writeln!(s, "bag:         {} (ROS 2, sqlite3)", report.path);
    let _ = writeln!(s, "files:       {}", report.files.len());
    for f in &report.files {
        let _ = writeln!(s, "  {f}");
    }
    if let Some(d) = &report.ros_distro {
        let _ = writeln!(s, "ros_distro:  {d}");
    }
    let _ = writeln!(s, "topics:      {}", report.topics.len());
    for t in &report.topics {
        let span = match (t.start_ns, t.end_ns) {
            (Some(a), Some(b)) => format!(
                "{} .. {} s ({} s)",
                seconds(a.max(0) as u64),
                seconds(b.max(0) as u64),
                seconds((b - a).max(0) as u64)
            ),
            _ => "no messages".into(),
        };
        let rate = t
            .rate_hz
            .map_or_else(|| "-".into(), |h| format!("{h:.3} Hz"));
        let def = t.definition.as_deref().unwrap_or("no definition");
        let _ = writeln!(
            s,
            "  {}  [{}]  {}  {} msgs  {}  {}  definition: {}",
            t.topic, t.type_name, t.serialization_format, t.messages, span, rate, def
        );
        if let Some(p) = &t.problem {
            let _ = writeln!(s, "      problem: {p}");
        }
        if !t.fields.is_empty() {
            let _ = writeln!(s, "      fields: {}", t.fields.join(", "));
        }
    }
    print!("{s}");
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if driftfuse_rosbag2::is_bag_path(&args.file) {
        return run_bag(&args);
    }
    let options = InspectOptions {
        strict: args.strict,
        verify_crc: args.verify,
        record_length_limit: args.record_length_limit.unwrap_or(0),
    };
    let report = inspect(&args.file, &options)
        .with_context(|| format!("cannot inspect {}", args.file.display()))?;
    if args.json {
        let text = serde_json::to_string_pretty(&report).context("serialising the report")?;
        println!("{text}");
    } else {
        print!("{}", render(&report));
    }
    Ok(())
}

fn seconds(ns: u64) -> String {
    format!("{:.3}", ns as f64 * 1e-9)
}

/// The text form, like `mcap info` plus the numeric field paths.
fn render(r: &InspectReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "file:        {}", r.file);
    let _ = writeln!(
        s,
        "compression: {}   chunks: {}   summary: {}",
        r.compression,
        r.chunks,
        if r.has_summary { "yes" } else { "no" }
    );
    if let Some(note) = &r.summary_note {
        let _ = writeln!(s, "             (summary unreadable: {note})");
    }
    let _ = writeln!(s, "messages:    {}", r.messages);
    match &r.damage {
        None => {
            let _ = writeln!(s, "damage:      none");
        }
        Some(d) => {
            let _ = writeln!(s, "damage:      {d}");
        }
    }
    let _ = writeln!(s, "channels:    {}", r.channels.len());
    for c in &r.channels {
        let enc = if c.schema_encoding.is_empty() {
            c.message_encoding.clone()
        } else {
            format!("{}/{}", c.message_encoding, c.schema_encoding)
        };
        let span = match (c.start_ns, c.end_ns) {
            (Some(a), Some(b)) => {
                format!("{} .. {} s ({} s)", seconds(a), seconds(b), seconds(b - a))
            }
            _ => "no messages".into(),
        };
        let rate = c
            .rate_hz
            .map_or_else(|| "-".into(), |h| format!("{h:.3} Hz"));
        let _ = writeln!(
            s,
            "  {}  [{}]  {}  {} msgs  {}  {}",
            c.topic,
            if c.schema_name.is_empty() {
                "no schema"
            } else {
                &c.schema_name
            },
            enc,
            c.message_count,
            span,
            rate
        );
        if c.fields.is_empty() {
            let _ = writeln!(
                s,
                "      fields: (none{})",
                c.fields_note
                    .as_ref()
                    .map_or(String::new(), |n| format!(": {n}"))
            );
        } else {
            let _ = writeln!(s, "      fields: {}", c.fields.join(", "));
        }
    }
    s
}
