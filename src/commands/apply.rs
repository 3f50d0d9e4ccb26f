//! `driftfuse apply --model RUN/model.json [--training-set NAME] [--row NAME] --input LOG.mcap
//! --out OUT.mcap [--bias-topic T] [--compensated-topic T] [--chunk 1h]`: apply a fitted model to
//! a log; the output is the log unchanged plus the predicted bias and the compensated rate.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use driftfuse_apply::{apply, ApplyOptions, DEFAULT_BIAS_TOPIC, DEFAULT_COMPENSATED_TOPIC};
use driftfuse_features::TimeSpan;

/// Flags of `driftfuse apply`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run's model.json (`driftfuse run` writes runs/NAME/model.json).
    #[arg(long)]
    pub model: PathBuf,
    /// Training set (default: the only one).
    #[arg(long)]
    pub training_set: Option<String>,
    /// Model row (default: the only fusion).
    #[arg(long)]
    pub row: Option<String>,
    /// The log to compensate (MCAP).
    #[arg(long, short)]
    pub input: PathBuf,
    /// Output MCAP (written to a temporary file, renamed when complete).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Topic of the predicted bias (default /driftfuse/bias_dph; for one axis of a
    /// multi-axis run, `--training-set rov@x`, /driftfuse/x/bias_dph).
    #[arg(long)]
    pub bias_topic: Option<String>,
    /// Topic of the compensated rate (default /driftfuse/compensated_rate_dph, or
    /// /driftfuse/x/compensated_rate_dph for axis x).
    #[arg(long)]
    pub compensated_topic: Option<String>,
    /// Span of log resampled at once, a whole number of grid periods (bounds memory).
    #[arg(long, default_value = "1h")]
    pub chunk: String,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let chunk = TimeSpan::parse(&args.chunk).map_err(|e| anyhow::anyhow!("--chunk: {e}"))?;
    if driftfuse_rosbag2::is_bag_path(&args.input) {
        anyhow::bail!(
            "{} is a ROS 2 bag: apply copies an MCAP log record for record; copy the bag first with `driftfuse import {} --out LOG.mcap`, then apply to LOG.mcap",
            args.input.display(),
            args.input.display()
        );
    }
    if args.out == args.input {
        anyhow::bail!(
            "--out is the input file {}; write the compensated log to another path",
            args.input.display()
        );
    }
    // One axis of a multi-axis run publishes under its own namespace, so the axes of one log
    // can be applied one after the other into one file.
    let axis = args
        .training_set
        .as_deref()
        .and_then(|t| driftfuse_runfile::split_axis(t).1)
        .map(str::to_string);
    let topic = |given: Option<String>, default: &str| {
        given.unwrap_or_else(|| match &axis {
            Some(a) => default.replacen("/driftfuse/", &format!("/driftfuse/{a}/"), 1),
            None => default.to_string(),
        })
    };
    let opts = ApplyOptions {
        bias_topic: topic(args.bias_topic, DEFAULT_BIAS_TOPIC),
        compensated_topic: topic(args.compensated_topic, DEFAULT_COMPENSATED_TOPIC),
        training_set: args.training_set,
        row: args.row,
        chunk,
        ..ApplyOptions::new(args.model, args.input, args.out)
    };
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} applying [{bar:40}] {percent:>3}% eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b
    };
    super::ensure_parent_dir(&opts.out)?;
    let start = std::time::Instant::now();
    let s = apply(&opts, &mut |f| bar.set_position((f * 1000.0) as u64)).with_context(|| {
        format!(
            "applying {} to {}",
            opts.model.display(),
            opts.input.display()
        )
    })?;
    bar.finish_and_clear();
    for n in &s.notes {
        eprintln!("note: {n}");
    }
    eprintln!(
        "wrote {}: model `{}` (training set `{}`, model.json sha256 {}), {} messages copied, {} bins on {} ({} defined, compensated on {}), {:.1} s",
        s.out.display(),
        s.row,
        s.training_set,
        &s.model_sha256[..12.min(s.model_sha256.len())],
        s.copied_messages,
        s.bins,
        opts.bias_topic,
        s.defined_bins,
        opts.compensated_topic,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
