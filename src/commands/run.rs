//! `driftfuse run PIPELINE.toml [--out DIR] [--dataset NAME=PATH] [--cache DIR]`: run a
//! declarative pipeline and write its run directory; `driftfuse check PIPELINE.toml` validates
//! one without running it.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use driftfuse_pipeline::{
    parse_named_override, run, write_run_dir, DatasetOverride, Pipeline, RunOptions, Stage,
};

/// Flags of `driftfuse run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Pipeline file (TOML), e.g. pipelines/paper.toml.
    pub pipeline: PathBuf,
    /// Run directory (default `runs/<pipeline name>`); replaced only once the new run is complete.
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Replace a dataset's source: NAME=FILE.mcap, or NAME=SPEC.toml (optionally @SEED) to simulate it from a
    /// dataset spec (keeping the replaced dataset's encoding, gyro format and duration); repeatable.
    #[arg(long = "dataset", value_name = "NAME=PATH|SPEC.toml[@SEED]")]
    pub datasets: Vec<String>,
    /// Folder simulated datasets are cached in; `CACHE/signals` keeps the signals decoded
    /// from each unchanged MCAP file and its hash, so the next run skips the decode.
    #[arg(long, default_value = ".cache/datasets")]
    pub cache: PathBuf,
    /// Decode and hash every input again rather than reusing `CACHE/signals`.
    #[arg(long)]
    pub no_signal_cache: bool,
    /// No progress display and no table on stdout.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Flags of `driftfuse check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Pipeline file (TOML).
    pub pipeline: PathBuf,
}

fn overrides(list: &[String]) -> anyhow::Result<BTreeMap<String, DatasetOverride>> {
    let mut out = BTreeMap::new();
    for d in list {
        let (name, src) = parse_named_override(d).with_context(|| format!("--dataset {d}"))?;
        out.insert(name, src);
    }
    Ok(out)
}

/// Runs `driftfuse check`.
pub fn check(args: CheckArgs) -> anyhow::Result<()> {
    let p = Pipeline::load(&args.pipeline)?;
    println!(
        "{}: ok ({} datasets, {} signals, {} models, {} protocols)",
        args.pipeline.display(),
        p.spec.datasets.len(),
        p.spec.signals.len(),
        p.models.len(),
        p.spec.evaluation.protocols.len()
    );
    Ok(())
}

/// "searching temperature on train: 240/675 candidate x fold solves, ~6 s left".
fn search_message(
    model: &str,
    training_set: &str,
    done: usize,
    total: usize,
    elapsed: std::time::Duration,
) -> String {
    let left = if done > 0 && total > done {
        let s = elapsed.as_secs_f64() * (total - done) as f64 / done as f64;
        format!(", ~{s:.0} s left")
    } else {
        String::new()
    };
    format!("searching {model} on {training_set}: {done}/{total} candidate x fold solves{left}")
}

/// Runs `driftfuse run`.
pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    let p = Pipeline::load(&args.pipeline)?;
    let opts = RunOptions {
        cache_dir: args.cache.clone(),
        dataset_overrides: overrides(&args.datasets)?,
        signal_cache: (!args.no_signal_cache).then(|| args.cache.join("signals")),
        ..Default::default()
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&p.spec.name));
    let tty = !args.quiet && std::io::stderr().is_terminal();
    let bar = if tty {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b.enable_steady_tick(std::time::Duration::from_millis(200));
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let start = std::time::Instant::now();
    let mut search_start = (String::new(), start);
    let outcome = run(&p, &opts, &mut |s| match s {
        Stage::Simulating { dataset, fraction } => {
            bar.set_message(format!("simulating {dataset} into the cache"));
            bar.set_position((fraction * 1000.0) as u64);
        }
        Stage::Searching {
            model,
            training_set,
            done,
            total,
        } => {
            let id = format!("{model}@{training_set}");
            if search_start.0 != id {
                search_start = (id, std::time::Instant::now());
            }
            bar.set_message(search_message(
                &model,
                &training_set,
                done,
                total,
                search_start.1.elapsed(),
            ));
            bar.set_position((1000 * done / total.max(1)) as u64);
        }
        Stage::Step(what) => {
            bar.set_message(what);
            bar.set_position(0);
        }
        _ => {}
    })?;
    bar.set_message("writing the run directory");
    let files = write_run_dir(&p, &outcome, &out)?;
    bar.finish_and_clear();
    if !args.quiet {
        print!("{}", summary_table(&outcome.report));
    }
    eprintln!(
        "wrote {} ({} files) in {:.1} s: {}",
        out.display(),
        files.len(),
        start.elapsed().as_secs_f64(),
        outcome
            .timings_s
            .iter()
            .map(|(k, v)| format!("{k} {v:.1} s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let failures = outcome.failures();
    if !failures.is_empty() {
        for (dataset, model, why) in &failures {
            eprintln!("  {model} on {dataset}: {why}");
        }
        return Err(PartialRun {
            failed: failures.len(),
            out: out.clone(),
        }
        .into());
    }
    Ok(())
}

/// A run that wrote everything it could, with rows that failed: `driftfuse` exits 3.
#[derive(Debug)]
pub struct PartialRun {
    /// Rows with an error.
    pub failed: usize,
    /// The run directory written.
    pub out: PathBuf,
}

impl std::fmt::Display for PartialRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the run is partial: {} row(s) failed (listed above and in {}/report.md, `error` in report.json); everything else was written",
            self.failed,
            self.out.display()
        )
    }
}

impl std::error::Error for PartialRun {}

fn g(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.4e}"),
        _ => "-".into(),
    }
}

/// The Table-1-style summary printed after a run.
fn summary_table(r: &driftfuse_report::RunReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    for e in &r.evaluations {
        let _ = writeln!(
            s,
            "\n{} on {} ({}; trained on {}), {} rows:",
            e.protocol,
            e.dataset,
            e.segment,
            e.train.join(", "),
            e.rows_evaluated
        );
        let _ = writeln!(
            s,
            "  {:<4} {:<18} {:<9} {:>11} {:>25} {:>9} {:>11} {:>11} {:>11}  flags",
            "rank", "row", "kind", "B deg/h", "B CI", "raw/B", "RMSE", "RMSE ctr", "resid ctr"
        );
        for row in &e.rows {
            if let Some(why) = &row.error {
                let _ = writeln!(
                    s,
                    "  {:<4} {:<18} {:<9} failed: {why}",
                    "-", row.name, row.kind
                );
                continue;
            }
            let ci = row
                .b_ci_deg_h
                .map(|[a, b]| format!("[{a:.3e}, {b:.3e}]"))
                .unwrap_or_default();
            let _ = writeln!(
                s,
                "  {:<4} {:<18} {:<9} {:>11} {:>25} {:>9} {:>11} {:>11} {:>11}  {}",
                row.rank.map_or("-".into(), |r| r.to_string()),
                row.name,
                row.kind,
                g(row.b_deg_h),
                ci,
                row.b_improvement.map_or("-".into(), |v| format!("{v:.2}")),
                g(row.rmse_dph),
                g(row.rmse_centred_dph),
                g(row.residual_rmse_centred_dph),
                row.flags.join(",")
            );
        }
    }
    s
}

/// Flags of `driftfuse schema`.
#[derive(Debug, clap::Args)]
pub struct SchemaArgs {
    /// Which schema: `pipeline` (the pipeline TOML), `report` (report.json) or `compare`
    /// (compare.json).
    #[arg(value_parser = ["pipeline", "report", "compare"])]
    pub which: String,
}

/// Runs `driftfuse schema`: prints the JSON Schema (the files in `schemas/` are its output).
pub fn schema(args: SchemaArgs) -> anyhow::Result<()> {
    let text = match args.which.as_str() {
        "report" => driftfuse_report::report_schema(),
        "compare" => driftfuse_report::compare_schema(),
        _ => driftfuse_pipeline::pipeline_schema(),
    };
    print!("{text}");
    Ok(())
}
