//! `driftfuse run` and `driftfuse check` end to end: a short simulated campaign (4 h from 20 to
//! 60 to -10 degC, gyro at 10 Hz so the dev-profile test stays quick) through LS, SVR and a
//! fusion, twice.

use std::path::Path;
use std::process::Command;

const SPEC: &str = r#"name = "short"
seed = 3
duration = "4h"
[rates]
gyro_hz = 10.0
[[chamber.segment]]
hold = "20min"
[[chamber.segment]]
ramp_to_celsius = 60.0
rate_celsius_per_min = 1.0
[[chamber.segment]]
hold = "40min"
[[chamber.segment]]
ramp_to_celsius = -10.0
rate_celsius_per_min = 1.0
[[chamber.segment]]
hold = "20min"
"#;

const PIPELINE: &str = r#"name = "short"
[datasets.train]
sim = "short.toml"
seed = 1
[datasets.rerun]
sim = "short.toml"
seed = 2

[gyro]
topic = "/rlg/gyro"
field = "pulses"

[truth]
topic = "/truth/drift_dph"
field = "data"

[signals]
T_a = { topic = "/rlg/temperature/cavity_a", field = "temperature" }
T_b = { topic = "/rlg/temperature/cavity_b", field = "temperature" }
I = { topic = "/rlg/photodiode", field = "data" }

[grid]
fit = "60s"
evaluation = "10s"

[define]
T = "mean(T_a, T_b)"

[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T", "d/dt(T)@10min"]
terms = ["1", "T", "T^2", "d/dt(T)@10min"]

[models.optical]
role = "submodel"
kind = "svr"
features = ["I", "d/dt(I)@10min", "T"]
c = 10.0
gamma = 0.3
solver = "smo"

[models.fused]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "inverse_variance"
cv = { folds = 4, guard = "20min" }

[evaluation]
bootstrap = { replicates = 50, block = "20min", seed = 7 }
protocols = [
  { kind = "in_sample", datasets = ["train"] },
  { kind = "cross_dataset", train = ["train"], test = ["rerun"] },
]
"#;

fn driftfuse(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run driftfuse")
}

#[test]
fn run_writes_a_reproducible_report_and_loadable_models() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.path().join("p.toml"), PIPELINE).expect("pipeline");

    let check = driftfuse(&["check", "p.toml"], dir.path());
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(String::from_utf8_lossy(&check.stdout)
        .contains("ok (2 datasets, 3 signals, 3 models, 2 protocols)"));

    let first = driftfuse(
        &["run", "p.toml", "--out", "out1", "--cache", "cache"],
        dir.path(),
    );
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let table = String::from_utf8_lossy(&first.stdout);
    assert!(table.contains("cross_dataset on rerun"), "{table}");
    let second = driftfuse(
        &["run", "p.toml", "--out", "out2", "--cache", "cache", "-q"],
        dir.path(),
    );
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );

    let a = std::fs::read(dir.path().join("out1/report.json")).expect("report 1");
    let b = std::fs::read(dir.path().join("out2/report.json")).expect("report 2");
    assert!(
        a == b,
        "the same inputs must give a byte-identical report.json"
    );
    let m1 = std::fs::read(dir.path().join("out1/model.json")).expect("model 1");
    let m2 = std::fs::read(dir.path().join("out2/model.json")).expect("model 2");
    assert!(m1 == m2, "model.json must be reproducible too");
    for f in [
        "report.md",
        "manifest.json",
        "e01-in_sample-train-predictions.csv",
        "e02-cross_dataset-rerun-allan.csv",
    ] {
        assert!(dir.path().join("out1").join(f).is_file(), "{f} missing");
    }
    // No temporary folders are left beside the run directory.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .expect("list")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".driftfuse"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    let report: serde_json::Value = serde_json::from_slice(&a).expect("json");
    let evals = report["evaluations"].as_array().expect("evaluations");
    assert_eq!(evals.len(), 2);
    for e in evals {
        let rows = e["rows"].as_array().expect("rows");
        let names: Vec<&str> = rows.iter().filter_map(|r| r["name"].as_str()).collect();
        assert_eq!(names, ["raw", "oracle", "eq1", "optical", "fused"]);
        let b = |name: &str| {
            rows.iter()
                .find(|r| r["name"] == name)
                .and_then(|r| r["b_deg_h"].as_f64())
                .expect("a B for every row")
        };
        // Compensation must beat raw on a run with a thermal swing.
        assert!(
            b("eq1") < 0.8 * b("raw"),
            "eq1 {} raw {}",
            b("eq1"),
            b("raw")
        );
        assert!(
            b("fused") < 0.8 * b("raw"),
            "fused {} raw {}",
            b("fused"),
            b("raw")
        );
        let rmse = |name: &str| {
            rows.iter()
                .find(|r| r["name"] == name)
                .and_then(|r| r["rmse_dph"].as_f64())
                .expect("rmse")
        };
        assert_eq!(rmse("oracle"), 0.0);
        assert!(
            rmse("eq1") < rmse("raw"),
            "{} vs {}",
            rmse("eq1"),
            rmse("raw")
        );
        let fused = rows.iter().find(|r| r["name"] == "fused").expect("fused");
        let w = fused["weights"].as_object().expect("weights");
        let total: f64 = w.values().filter_map(|v| v.as_f64()).sum();
        assert!((total - 1.0).abs() < 1e-9, "weights sum to 1: {w:?}");
        if e["segment"] == "test" {
            assert!(fused["outside_training_range"]
                .as_object()
                .is_some_and(|m| !m.is_empty()));
        }
    }

    // Every fitted model in model.json loads on its own and predicts.
    let models: serde_json::Value = serde_json::from_slice(&m1).expect("json");
    let set = &models["training_sets"]["train"];
    for name in ["eq1", "optical", "fused"] {
        let art = serde_json::to_string(&set[name]["artifact"]).expect("artifact");
        let m = driftfuse_models::FittedModel::from_json(&art).expect("loads");
        let cols = set[name]["features"].as_array().expect("features").len();
        assert_eq!(m.feature_names().len(), cols);
    }
}

#[test]
fn run_refuses_an_unknown_dataset_override_and_a_bad_pipeline() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.path().join("p.toml"), PIPELINE).expect("pipeline");
    let out = driftfuse(
        &[
            "run",
            "p.toml",
            "--dataset",
            "rerum=x.mcap",
            "--cache",
            "cache",
        ],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("did you mean `rerun`?"), "{err}");

    std::fs::write(
        dir.path().join("bad.toml"),
        PIPELINE.replace("rule = \"inverse_variance\"", "rule = \"inverse\""),
    )
    .expect("bad");
    let out = driftfuse(&["check", "bad.toml"], dir.path());
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml:47:1 (key `models.fused.rule`)"),
        "{err}"
    );
    assert!(err.contains("did you mean `inverse_variance`?"), "{err}");
}
