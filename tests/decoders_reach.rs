//! A custom `DecoderRegistry` reaches the pipeline's ingest and apply: a registry without the
//! encoding a log uses is refused there, naming the channel's encodings, so one with a decoder
//! of one's own is what reads the log.

use driftfuse_mcap::decode::DecoderRegistry;
use driftfuse_pipeline::{Pipeline, RunOptions};

mod common;
use common::SPEC;

const PIPELINE: &str = r#"name = "reach"
[datasets.train]
sim = "short.toml"
seed = 1

[gyro]
topic = "/rlg/gyro"
field = "pulses"

[signals]
T_a = { topic = "/rlg/temperature/cavity_a", field = "temperature" }

[grid]
fit = "60s"
evaluation = "10s"

[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T_a"]
terms = ["1", "T_a"]

[evaluation]
bootstrap = { replicates = 20, block = "20min", seed = 7 }
protocols = [{ kind = "in_sample", datasets = ["train"] }]
"#;

fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

#[test]
fn the_run_reads_with_the_callers_decoders() {
    let tmp = tempfile::tempdir().expect("tmp");
    let dir = tmp.path();
    std::fs::write(dir.join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.join("p.toml"), PIPELINE).expect("pipeline");
    let p = Pipeline::load(&dir.join("p.toml")).expect("load");
    let opts = RunOptions {
        cache_dir: dir.join("cache"),
        decoders: DecoderRegistry::empty(),
        ..Default::default()
    };
    let Err(e) = driftfuse_pipeline::run(&p, &opts, &mut |_| {}) else {
        panic!("a run without decoders read the log");
    };
    let text = chain(&e);
    assert!(text.contains("/rlg/gyro"), "{text}");
    assert!(text.contains("json"), "names the encoding: {text}");
    // The default registry reads the same files.
    let opts = RunOptions {
        cache_dir: dir.join("cache"),
        ..Default::default()
    };
    let outcome = driftfuse_pipeline::run(&p, &opts, &mut |_| {}).expect("run");
    assert!(outcome.failures().is_empty());
}
