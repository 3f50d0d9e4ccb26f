//! `driftfuse inspect FILE [--json] [--strict] [--verify] [--record-length-limit BYTES]`: what an MCAP file holds, field-aware.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use driftfuse_mcap::{inspect, InspectOptions, InspectReport};

/// Flags of `driftfuse inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP file.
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
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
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
