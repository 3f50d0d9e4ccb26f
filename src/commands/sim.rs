//! `driftfuse sim SPEC.toml --out FILE.mcap [--seed N] [--duration 2h] [--encoding json|cdr]
//! [--gyro pulses|imu]`: simulate an MDRLG chamber test and write it as MCAP.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use driftfuse_sim::spec::parse_duration_s;
use driftfuse_sim::{simulate, DatasetSpec, Encoding, GyroFormat, SimOptions};

/// Flags of `driftfuse sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset spec (TOML, e.g. pipelines/datasets/paper-default.toml); `default` = the embedded
    /// paper-like spec.
    pub spec: String,
    /// Output MCAP file (written to a temporary file, renamed when complete).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Noise seed (default: the spec's `seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Duration override, e.g. `90s`, `30min`, `2h`, `1.5d` (at most 365 d; default: the spec's
    /// `duration`, else its chamber profile's length, else 1 h when the spec has no chamber
    /// segments). Must cover at least one gyro period (1 / `rates.gyro_hz`).
    #[arg(long)]
    pub duration: Option<String>,
    /// Message encoding: `json` (jsonschema) or `cdr` (ROS 2).
    #[arg(long, default_value = "json", value_parser = ["json", "cdr"])]
    pub encoding: String,
    /// How the gyro is written: `pulses` (integer counts per interval on /rlg/gyro, the default)
    /// or `imu` (sensor_msgs/msg/Imu on /rlg/imu, angular_velocity.z in rad/s = the same counts
    /// times the pulse equivalent over the interval). The metadata record `driftfuse.sim` names
    /// the topic, field and unit (`gyro_topic`, `gyro_field`, `gyro_unit`).
    #[arg(long, default_value = "pulses", value_parser = ["pulses", "imu"])]
    pub gyro: String,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = if args.spec == "default" {
        DatasetSpec::paper_default()
    } else {
        DatasetSpec::from_path(std::path::Path::new(&args.spec))?
    };
    let duration_s = match &args.duration {
        Some(d) => Some(parse_duration_s(d).map_err(|m| anyhow::anyhow!("--duration: {m}"))?),
        None => None,
    };
    let encoding = match args.encoding.as_str() {
        "cdr" => Encoding::Cdr,
        _ => Encoding::Json,
    };
    let gyro_format = match args.gyro.as_str() {
        "imu" => GyroFormat::Imu,
        _ => GyroFormat::Pulses,
    };
    let seed = args.seed.unwrap_or(spec.seed);
    let options = SimOptions {
        duration_s,
        encoding,
        gyro_format,
    };

    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} simulating {msg} [{bar:40}] {percent:>3}% eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_message(spec.name.clone());
        b
    };
    super::ensure_parent_dir(&args.out)?;
    let start = std::time::Instant::now();
    let summary = simulate(&spec, seed, &options, &args.out, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .with_context(|| format!("simulating {} into {}", spec.name, args.out.display()))?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {}: {} ({}, gyro as {} on {}), seed {seed}, unit {}, {:.2} h, {} messages ({} gyro), {} mode hops, reference rate {:.4} deg/h, {:.1} s",
        args.out.display(),
        spec.name,
        encoding.as_str(),
        gyro_format.as_str(),
        gyro_format.topic(),
        spec.unit.seed,
        summary.run.duration_s / 3600.0,
        summary.messages,
        summary.run.gyro_samples,
        summary.run.mode_hops,
        summary.run.reference_rate_dph,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
