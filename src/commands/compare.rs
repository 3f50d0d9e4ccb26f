//! `driftfuse compare`: strategies × datasets as one rank matrix with a summary across datasets.
//!
//! Three ways in, one output (compare.md, compare.csv, compare.json, compare.svg, compare.html):
//! * `compare RUN_DIR...` gathers existing run directories;
//! * `compare --pipelines A.toml B.toml [--datasets NAME=PATH|SPEC.toml[@SEED] ...]` runs the
//!   matrix (cells cached by content in `--cache`, `-j` at a time) and gathers it;
//! * `--plan DIR` writes the same matrix as jobs for other engines (with each job's CPUs,
//!   memory, time limit and the number at once), `--prepare DIR` simulates its datasets (what
//!   the plan's datasets job and each task, under a lock, run), `--gather DIR` assembles the
//!   cells that have finished.
//!
//! The matrix logic is `driftfuse_pipeline::matrix`; this file parses flags and prints.

use std::path::{Path, PathBuf};

use anyhow::Context;
use driftfuse_pipeline::matrix::{self, CellStatus, MatrixDataset, MatrixEvent, MatrixSpec};
use driftfuse_report::{compare, render_compare_csv, render_compare_markdown, CompareReport};

/// Flags of `driftfuse compare`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run directories written by `driftfuse run` (each holds a report.json).
    #[arg(conflicts_with_all = ["pipelines", "gather"])]
    pub runs: Vec<PathBuf>,
    /// Pipelines of the matrix (rows: their strategies).
    #[arg(long, num_args = 1.., value_name = "PIPELINE.toml")]
    pub pipelines: Vec<PathBuf>,
    /// Datasets of the matrix (columns), each replacing every held-out dataset of every
    /// pipeline: NAME=FILE.mcap or NAME=SPEC.toml, optionally with @SEED. Without it, each pipeline's own.
    #[arg(long, num_args = 1.., value_name = "NAME=PATH|SPEC.toml[@SEED]", requires = "pipelines")]
    pub datasets: Vec<String>,
    /// Cache folder: cells in CACHE/cells/KEY, simulated datasets in CACHE/datasets.
    #[arg(long, default_value = ".cache")]
    pub cache: PathBuf,
    /// Cells computed at once (default: the number of CPUs).
    #[arg(long, short)]
    pub jobs: Option<usize>,
    /// Write the matrix as jobs into DIR (jobs.jsonl, jobs.txt, slurm.sh,
    /// k8s-indexed-job.yaml, plan.json) instead of running it.
    #[arg(long, value_name = "DIR", requires = "pipelines")]
    pub plan: Option<PathBuf>,
    /// The command that runs driftfuse on the workers of a plan.
    #[arg(long, default_value = "driftfuse", requires = "plan")]
    pub exe: String,
    /// CPUs of each job of a plan (Slurm --cpus-per-task, Kubernetes requests.cpu).
    #[arg(long, default_value_t = 2, value_name = "N", requires = "plan")]
    pub cpus_per_task: u32,
    /// Memory of each job of a plan: 8G, 512M, 1T (a bare number is MiB).
    #[arg(long, default_value = "8G", value_name = "MEM", requires = "plan")]
    pub mem: String,
    /// Wall-time limit of each job of a plan: [D-]HH:MM:SS or a duration (90min, 2h).
    #[arg(
        long,
        default_value = "02:00:00",
        value_name = "TIME",
        requires = "plan"
    )]
    pub time: String,
    /// Slurm partition(s) of a plan's jobs (default: the cluster's default partition).
    #[arg(long, value_name = "NAME", requires = "plan")]
    pub partition: Option<String>,
    /// Jobs of a plan running at once (the Slurm array throttle %N, Kubernetes parallelism).
    #[arg(long, default_value_t = 64, value_name = "N", requires = "plan")]
    pub max_parallel: usize,
    /// Container image of a plan's Kubernetes Job (pin it: NAME@sha256:DIGEST).
    #[arg(long, default_value = "driftfuse:latest", requires = "plan")]
    pub image: String,
    /// Assemble the finished cells of a plan folder (naming the missing ones).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["pipelines", "plan"])]
    pub gather: Option<PathBuf>,
    /// Simulate the datasets of a plan folder into DIR/datasets (what its datasets job and each
    /// task, under a lock, run); with --index, only those job N reads.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["pipelines", "plan", "gather", "runs"])]
    pub prepare: Option<PathBuf>,
    /// The job (0-based, the Slurm array index) whose datasets --prepare makes.
    #[arg(long, value_name = "N", requires = "prepare")]
    pub index: Option<usize>,
    /// Folder for compare.md, compare.csv, compare.json, compare.svg and compare.html.
    #[arg(long, short, default_value = "runs/compare")]
    pub out: PathBuf,
}

/// This binary's identity for cell keys: the version and the executable's SHA-256, so a
/// rebuilt driftfuse (other physics, other models) never reuses a cell of an older build.
fn tool_id() -> anyhow::Result<String> {
    let exe = std::env::current_exe().context("cannot find this executable to hash it")?;
    let bytes =
        std::fs::read(&exe).with_context(|| format!("cannot read {} to hash it", exe.display()))?;
    Ok(format!(
        "driftfuse {} exe-sha256:{}",
        env!("CARGO_PKG_VERSION"),
        &matrix::sha256_hex(&bytes)[..16]
    ))
}

fn write_outputs(c: &CompareReport, out: &Path) -> anyhow::Result<()> {
    if c.datasets.is_empty() {
        anyhow::bail!(
            "none of the runs has a held-out evaluation; compare judges held-out rows only (add a cross_dataset, chronological or leave_one_dataset_out protocol){}",
            if c.missing.is_empty() {
                String::new()
            } else {
                format!("; missing cells: {}", c.missing.join(", "))
            }
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let md = render_compare_markdown(c);
    let mut json = serde_json::to_string_pretty(c)?;
    json.push('\n');
    let svg = driftfuse_report::compare_svg(c)?;
    let html = driftfuse_report::render_compare_html(c, &svg);
    for (name, bytes) in [
        ("compare.md", md.as_bytes()),
        ("compare.csv", render_compare_csv(c).as_bytes()),
        ("compare.json", json.as_bytes()),
        ("compare.svg", svg.as_bytes()),
        ("compare.html", html.as_bytes()),
    ] {
        driftfuse_report::write_atomic(&out.join(name), bytes)?;
    }
    print!("{md}");
    eprintln!(
        "wrote {} (compare.md, .csv, .json, .svg, .html): {} strategies over {} held-out datasets",
        out.display(),
        c.summary.len(),
        c.datasets.len()
    );
    Ok(())
}

fn jobs_or_cpus(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
}

/// `--prepare DIR [--index N]`: the plan's simulated datasets into DIR/datasets.
fn prepare(dir: &Path, index: Option<usize>, jobs: Option<usize>) -> anyhow::Result<()> {
    let pf = matrix::read_plan(dir)?;
    let all = matrix::job_cells(&pf.cells);
    let cells = match index {
        None => all,
        Some(i) => match all.get(i) {
            Some(c) => vec![*c],
            None => anyhow::bail!(
                "--index {i}: the plan in {} has {} jobs (0 to {})",
                dir.display(),
                all.len(),
                all.len().saturating_sub(1)
            ),
        },
    };
    let ds = dir.join("datasets");
    let p = matrix::prepare(&cells, &ds, jobs_or_cpus(jobs), &|e| {
        if let MatrixEvent::Simulating(f) = e {
            eprintln!("simulating {f}");
        }
    })?;
    eprintln!(
        "datasets: {} simulated, {} already in {}",
        p.simulated.len(),
        p.cached.len(),
        ds.display()
    );
    Ok(())
}

/// Runs `driftfuse compare`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.prepare {
        return prepare(dir, args.index, args.jobs);
    }
    if let Some(dir) = &args.gather {
        let pf = matrix::read_plan(dir)?;
        let c = matrix::gather(&pf.cells, &dir.join("cells"))?;
        for m in &c.missing {
            eprintln!("missing: {m}");
        }
        return write_outputs(&c, &args.out);
    }
    if args.pipelines.is_empty() {
        if args.runs.is_empty() {
            anyhow::bail!(
                "give run directories, --pipelines A.toml B.toml ... [--datasets NAME=SOURCE ...], or --gather PLAN_DIR"
            );
        }
        let mut reports = Vec::new();
        let mut ids = Vec::new();
        for dir in &args.runs {
            let (r, m) = matrix::load_run_dir(dir)?;
            reports.push(r);
            ids.push(m);
        }
        return write_outputs(&compare(&reports, &ids), &args.out);
    }
    let mut datasets = Vec::new();
    for d in &args.datasets {
        let (label, source) = driftfuse_pipeline::parse_named_override(d)
            .with_context(|| format!("--datasets {d}"))?;
        datasets.push(MatrixDataset { label, source });
    }
    let spec = MatrixSpec {
        pipelines: args.pipelines.clone(),
        datasets,
        tool: tool_id()?,
    };
    let plan = matrix::plan(&spec)?;
    match &args.plan {
        Some(dir) => write_cluster_plan(&args, &plan, dir),
        None => run_matrix(&args, &plan),
    }
}

/// Writes the plan's job files for a cluster into `dir` and says how to run them.
fn write_cluster_plan(args: &Args, plan: &matrix::MatrixPlan, dir: &Path) -> anyhow::Result<()> {
    let cluster = matrix::ClusterSpec {
        cpus_per_task: args.cpus_per_task,
        mem: args.mem.clone(),
        time: args.time.clone(),
        partition: args.partition.clone(),
        max_parallel: args.max_parallel,
        image: args.image.clone(),
    }
    .check()?;
    let files = matrix::write_plan(plan, dir, &args.exe, &cluster)?;
    let d = dir.display();
    eprintln!(
        "wrote {d} ({}): {} jobs for {} cells; run them (`bash {d}/submit.sh` on Slurm: the datasets job, then the array; or `driftfuse compare --prepare {d}` and then `tr '\\n' '\\0' < {d}/jobs.txt | xargs -0 -n 1 -P 4 sh -c`), then `driftfuse compare --gather {d}`",
        files.join(", "),
        plan.jobs().len(),
        plan.cells.len(),
    );
    Ok(())
}

/// Computes the plan's cells here (`-j` at a time), then gathers and writes the comparison.
fn run_matrix(args: &Args, plan: &matrix::MatrixPlan) -> anyhow::Result<()> {
    let jobs = jobs_or_cpus(args.jobs);
    let start = std::time::Instant::now();
    let statuses = matrix::run_cells(plan, &args.cache, jobs, &|e| match e {
        MatrixEvent::Simulating(f) => eprintln!("simulating {f}"),
        MatrixEvent::Started(c) => eprintln!("computing {} [{}]", c.title(), &c.key[..12]),
        MatrixEvent::Done(c, CellStatus::Computed(s)) => {
            eprintln!("done      {} in {s:.1} s", c.title())
        }
        MatrixEvent::Done(c, CellStatus::Failed(e)) => eprintln!("FAILED    {}: {e}", c.title()),
        MatrixEvent::Done(_, CellStatus::Hit) => {}
        _ => {}
    });
    let mut hits = 0;
    let mut computed = 0;
    let mut failed = Vec::new();
    for (c, s) in plan.cells.iter().zip(&statuses) {
        match s {
            CellStatus::Hit => {
                hits += 1;
                eprintln!("cache hit {} [{}]", c.title(), &c.key[..12]);
            }
            CellStatus::Computed(_) => computed += 1,
            CellStatus::Failed(e) => failed.push(format!("{}: {e}", c.title())),
        }
    }
    eprintln!(
        "cells: {} ({hits} cache hits, {computed} computed, {} failed) in {:.1} s with -j {jobs}; cache {}",
        plan.cells.len(),
        failed.len(),
        start.elapsed().as_secs_f64(),
        args.cache.display()
    );
    let c = matrix::gather(&plan.cells, &args.cache.join("cells"))?;
    write_outputs(&c, &args.out)?;
    if !failed.is_empty() {
        anyhow::bail!(
            "{} cells failed (the others are in the comparison; fix and rerun, only these are computed):\n  {}",
            failed.len(),
            failed.join("\n  ")
        );
    }
    Ok(())
}
