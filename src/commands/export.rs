//! `driftfuse export --model RUN/model.json [--training-set LABEL] [--row NAME] --lang c|rust
//! --out FILE`: one fitted model (and the feature derivation it needs) as a dependency-free C99
//! or Rust source file for the navigation computer.

use std::path::PathBuf;

use anyhow::Context;
use driftfuse_export::{export, write_atomic, ExportOptions, Grid, Lang, RunModels};

/// Output language.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum LangArg {
    /// C99 (no libm function: the kernel's exp is written out).
    C,
    /// Rust (no crates).
    Rust,
}

/// Grid the feature state machine runs on.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum GridArg {
    /// The run's evaluation grid (where it applied its models).
    Evaluation,
    /// The run's fit grid.
    Fit,
}

/// Flags of `driftfuse export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run's model file (RUN/model.json, written by `driftfuse run`).
    #[arg(long)]
    pub model: PathBuf,
    /// Training set (default: the only one in the file).
    #[arg(long)]
    pub training_set: Option<String>,
    /// Model row (default: the only fusion).
    #[arg(long)]
    pub row: Option<String>,
    /// Output language.
    #[arg(long, value_enum)]
    pub lang: LangArg,
    /// Output file (written atomically).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Grid of the feature state machine.
    #[arg(long, value_enum, default_value = "evaluation")]
    pub grid: GridArg,
    /// Only the model evaluation, without the feature state machine.
    #[arg(long)]
    pub model_only: bool,
}

/// Runs `driftfuse export`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let run = RunModels::load(&args.model)?;
    let model = run.select(args.training_set.as_deref(), args.row.as_deref())?;
    let opts = ExportOptions {
        lang: match args.lang {
            LangArg::C => Lang::C,
            LangArg::Rust => Lang::Rust,
        },
        grid: match args.grid {
            GridArg::Evaluation => Grid::Evaluation,
            GridArg::Fit => Grid::Fit,
        },
        model_only: args.model_only,
    };
    let out = export(&run, &model, &opts).with_context(|| {
        format!(
            "exporting model `{}` of training set `{}` from {}",
            model.row,
            model.training_set,
            args.model.display()
        )
    })?;
    super::ensure_parent_dir(&args.out)?;
    write_atomic(&args.out, out.source.as_bytes())?;
    println!(
        "wrote {} ({}, {} lines, {} bytes): model `{}` of training set `{}`, {} features",
        args.out.display(),
        opts.lang.name(),
        out.lines(),
        out.source.len(),
        model.row,
        model.training_set,
        out.ir.entry().inputs.len()
    );
    println!(
        "  per prediction: {} ({} operations); {}",
        out.predict_ops,
        out.predict_ops.total(),
        out.formula
    );
    match &out.features {
        Some(d) => println!(
            "  feature derivation: {} signals ({}) on a {} grid, per bin about {}, {} doubles of state",
            d.signals.len(),
            d.signals.join(", "),
            d.period,
            d.ops_per_bin(),
            d.state_doubles()
        ),
        None => println!("  feature derivation: not exported (--model-only)"),
    }
    Ok(())
}
