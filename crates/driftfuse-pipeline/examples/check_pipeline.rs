//! driftfuse-pipeline alone on a pipeline TOML: parses and validates it (what `driftfuse check`
//! does, nothing runs) and lists its models with their kinds.
//!
//! `cargo run -p driftfuse-pipeline --example check_pipeline -- pipelines/paper.toml`

use driftfuse_pipeline::ModelEntry;
use driftfuse_pipeline::Pipeline;

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: check_pipeline PIPELINE.toml");
        std::process::exit(2);
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("cannot read {path}: {e}");
            std::process::exit(1);
        }
    };
    match Pipeline::parse(path.as_ref(), text) {
        Ok(p) => {
            println!("{path}: valid pipeline `{}`", p.spec.name);
            for (name, entry) in &p.models {
                let what = match entry {
                    ModelEntry::Single { features, .. } => {
                        let f: Vec<String> = features.iter().map(|e| e.to_string()).collect();
                        format!("on [{}]", f.join(", "))
                    }
                    ModelEntry::Fusion { members, rule, .. } => {
                        format!("fusion of [{}] by {rule:?}", members.join(", "))
                    }
                };
                println!("  {name} ({:?}): {what}", entry.role());
            }
        }
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
