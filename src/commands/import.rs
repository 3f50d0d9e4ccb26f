//! `driftfuse import TABLE --out LOG.mcap --time COLUMN [--time-format seconds|...] [--zone UTC]
//! [--delimiter C] [--decimal C] [--topic /table] [--backwards error|drop]`: a CSV/TSV log
//! written as a self-describing MCAP (one JSON channel, a field per numeric column), so
//! `inspect`, `apply`, Foxglove and pipelines read it like any other log.
//!
//! `driftfuse import BAG --out LOG.mcap [--msg-path DIR]... [--strict]`: a ROS 2 SQLite3 bag
//! (Humble's default; its directory, a `.db3` or its `metadata.yaml`) copied into an MCAP with
//! a `ros2msg` schema per topic, the definitions resolved from the bag, `--msg-path` and the
//! built-in common interfaces; topics without a definition are left out and listed.

use std::path::PathBuf;

use anyhow::{bail, Context};
use driftfuse_table::{import_to_mcap, Backwards, TableOptions, TimeFormat};

/// Flags of `driftfuse import`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The table: CSV, TSV or a semicolon export (`#` comment lines, a BOM, quoting and decimal
    /// commas are read as such); or a ROS 2 SQLite3 bag (directory, `.db3` or `metadata.yaml`).
    pub input: PathBuf,
    /// Output MCAP file (written to a temporary file, renamed when complete).
    #[arg(long, short)]
    pub out: PathBuf,
    /// The time column's header (tables).
    #[arg(long)]
    pub time: Option<String>,
    /// How the time is written: seconds (float), milliseconds, microseconds, nanoseconds
    /// (integers) or iso8601.
    #[arg(long, default_value = "seconds")]
    pub time_format: String,
    /// Zone of ISO-8601 times written without an offset: UTC or ±HH:MM.
    #[arg(long)]
    pub zone: Option<String>,
    /// Cell delimiter (default: sniffed; `\t` for a tab).
    #[arg(long)]
    pub delimiter: Option<String>,
    /// Decimal separator, `.` or `,` (default: sniffed).
    #[arg(long)]
    pub decimal: Option<String>,
    /// Topic of the channel (the pipeline's `topic` for every column).
    #[arg(long, default_value = driftfuse_table::DEFAULT_TOPIC)]
    pub topic: String,
    /// Rows whose time goes backwards: `error` (default) or `drop` (counted).
    #[arg(long, default_value = "error", value_parser = ["error", "drop"])]
    pub backwards: String,
    /// Bags: a directory holding `PKG/msg/TYPE.msg` definitions of custom types (repeatable),
    /// e.g. /opt/ros/humble/share or a workspace's install/PKG/share.
    #[arg(long = "msg-path")]
    pub msg_paths: Vec<PathBuf>,
    /// Bags: a topic without a definition is an error instead of being left out.
    #[arg(long)]
    pub strict: bool,
}

/// Copies a ROS 2 bag into MCAP.
fn import_bag(args: &Args) -> anyhow::Result<()> {
    let bag = driftfuse_rosbag2::Bag::open(&args.input, &args.msg_paths)
        .with_context(|| format!("opening the bag {}", args.input.display()))?;
    let s = driftfuse_rosbag2::import_to_mcap(&bag, &args.out, args.strict)
        .with_context(|| format!("importing {}", args.input.display()))?;
    eprintln!(
        "wrote {}: {} topic(s) from {} file(s)",
        s.out.display(),
        s.topics.len(),
        bag.files().len()
    );
    for (topic, ty, n) in &s.topics {
        eprintln!("  {topic} ({ty}): {n} messages");
    }
    for t in &s.skipped {
        eprintln!(
            "  left out {} ({}): no definition; give --msg-path DIR holding its .msg",
            t.topic, t.type_name
        );
    }
    Ok(())
}

fn one_char(flag: &str, v: &Option<String>) -> anyhow::Result<Option<u8>> {
    match v.as_deref() {
        None => Ok(None),
        Some("\\t") | Some("tab") => Ok(Some(b'\t')),
        Some(s) if s.len() == 1 && s.is_ascii() && s != "\"" => Ok(Some(s.as_bytes()[0])),
        Some(s) => bail!("--{flag} `{s}`: give one ASCII character other than a quote (or \\t)"),
    }
}

/// Runs `driftfuse import`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::ensure_parent_dir(&args.out)?;
    if driftfuse_rosbag2::is_bag_path(&args.input) {
        return import_bag(&args);
    }
    let Some(time) = args.time.as_deref() else {
        bail!(
            "{} is a table: give --time COLUMN (the time column's header)",
            args.input.display()
        );
    };
    let format: TimeFormat = args
        .time_format
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--time-format: {e}"))?;
    let mut opts = TableOptions::new(time, format);
    opts.zone = args.zone.clone();
    opts.delimiter = one_char("delimiter", &args.delimiter)?;
    opts.decimal = one_char("decimal", &args.decimal)?;
    opts.backwards = if args.backwards == "drop" {
        Backwards::Drop
    } else {
        Backwards::Error
    };
    let s = import_to_mcap(&args.input, &opts, &args.out, &args.topic)
        .with_context(|| format!("importing {}", args.input.display()))?;
    eprintln!(
        "wrote {}: {} messages on {} with fields {}",
        s.out.display(),
        s.messages,
        s.topic,
        s.columns.join(", ")
    );
    if !s.skipped_columns.is_empty() {
        eprintln!("  left out (not numbers): {}", s.skipped_columns.join(", "));
    }
    if s.dropped_backwards > 0 {
        eprintln!(
            "  dropped {} row(s) whose time went backwards",
            s.dropped_backwards
        );
    }
    Ok(())
}
