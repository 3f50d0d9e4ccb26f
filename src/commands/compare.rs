//! `driftfuse compare RUN_DIR... [--out DIR]`: gather the held-out rows of several runs into one
//! matrix (strategies × datasets) with tie-aware ranks and a summary across datasets.

use std::path::PathBuf;

use anyhow::Context;
use driftfuse_report::{compare, render_compare_csv, render_compare_markdown, RunReport};

/// Flags of `driftfuse compare`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run directories written by `driftfuse run` (each holds a report.json).
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Folder for compare.md, compare.csv and compare.json.
    #[arg(long, short, default_value = "runs/compare")]
    pub out: PathBuf,
}

/// Runs `driftfuse compare`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut reports = Vec::new();
    let mut ids = Vec::new();
    for dir in &args.runs {
        // Dataset identity by content: the manifest's SHA-256 of each dataset file.
        let mut m = std::collections::BTreeMap::new();
        if let Ok(text) = std::fs::read_to_string(dir.join("manifest.json")) {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
                for d in v["datasets"].as_array().into_iter().flatten() {
                    if let (Some(n), Some(h)) = (d["name"].as_str(), d["sha256"].as_str()) {
                        m.insert(n.to_string(), h.chars().take(12).collect::<String>());
                    }
                }
            }
        }
        ids.push(m);
        let path = dir.join("report.json");
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "cannot read {}: give run directories written by `driftfuse run`",
                path.display()
            )
        })?;
        let r: RunReport = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a driftfuse report.json of this version; rerun `driftfuse run`",
                path.display()
            )
        })?;
        if r.format != driftfuse_report::REPORT_FORMAT
            || r.format_version != driftfuse_report::REPORT_FORMAT_VERSION
        {
            anyhow::bail!(
                "{} has format {} version {}, this build reads {} version {}; rerun `driftfuse run`",
                path.display(),
                r.format,
                r.format_version,
                driftfuse_report::REPORT_FORMAT,
                driftfuse_report::REPORT_FORMAT_VERSION
            );
        }
        reports.push(r);
    }
    let c = compare(&reports, &ids);
    if c.datasets.is_empty() {
        anyhow::bail!(
            "none of the runs has a held-out evaluation; compare judges held-out rows only (add a cross_dataset, chronological or leave_one_dataset_out protocol)"
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let md = render_compare_markdown(&c);
    let mut json = serde_json::to_string_pretty(&c)?;
    json.push('\n');
    for (name, bytes) in [
        ("compare.md", md.as_bytes()),
        ("compare.csv", render_compare_csv(&c).as_bytes()),
        ("compare.json", json.as_bytes()),
    ] {
        driftfuse_report::write_atomic(&args.out.join(name), bytes)?;
    }
    print!("{md}");
    eprintln!(
        "wrote {} (compare.md, compare.csv, compare.json): {} strategies over {} held-out datasets",
        args.out.display(),
        c.summary.len(),
        c.datasets.len()
    );
    Ok(())
}
