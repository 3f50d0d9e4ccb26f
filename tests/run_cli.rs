//! `driftfuse run` and `driftfuse check` end to end: a short simulated campaign (4 h from 20 to
//! 60 to -10 degC, gyro at 10 Hz so the dev-profile test stays quick) through LS, SVR and a
//! fusion, twice.

mod common;
use common::{driftfuse, SPEC};
use std::path::Path;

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
    signal_cache_agrees(dir.path(), &a);
    outputs_are_whole(dir.path());
    report_rows_compensate(&a);
    compare_gathers_the_two_runs(dir.path());
    models_load_on_their_own(&m1);
}

/// The first run kept each dataset's decoded signals and hash in cache/signals; the second read
/// them from there, and a run that decodes and hashes afresh agrees with both (`a`: the first
/// run's report.json).
fn signal_cache_agrees(dir: &Path, a: &[u8]) {
    let kept = |ext: &str| {
        std::fs::read_dir(dir.join("cache/signals"))
            .expect("cache/signals")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(ext))
            .count()
    };
    assert_eq!((kept(".signals"), kept(".sha256.json")), (2, 2));
    let fresh = driftfuse(
        &[
            "run",
            "p.toml",
            "--out",
            "out3",
            "--cache",
            "cache",
            "-q",
            "--no-signal-cache",
        ],
        dir,
    );
    assert!(
        fresh.status.success(),
        "{}",
        String::from_utf8_lossy(&fresh.stderr)
    );
    let c = std::fs::read(dir.join("out3/report.json")).expect("report 3");
    assert!(
        a == c.as_slice(),
        "a cached decode must give the report a fresh one does"
    );
    let hashes = |run: &str| {
        let m: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.join(run).join("manifest.json")).expect("manifest"),
        )
        .expect("manifest json");
        m["datasets"]
            .as_array()
            .expect("datasets")
            .iter()
            .map(|d| d["sha256"].as_str().unwrap_or_default().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(hashes("out2"), hashes("out3"));
    assert_eq!(hashes("out1"), hashes("out3"));
}

/// The run directory has its files and no temporary folder is left beside it.
fn outputs_are_whole(dir: &Path) {
    for f in [
        "report.md",
        "manifest.json",
        "e01-in_sample-train-predictions.csv",
        "e02-cross_dataset-rerun-allan.csv",
    ] {
        assert!(dir.join("out1").join(f).is_file(), "{f} missing");
    }
    // No temporary folders are left beside the run directory.
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .expect("list")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".driftfuse"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// Every evaluation lists its rows; the compensations beat raw in B and RMSE, the fusion's
/// weights sum to 1, and a held-out segment reports what lies outside the training range.
fn report_rows_compensate(a: &[u8]) {
    let report: serde_json::Value = serde_json::from_slice(a).expect("json");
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
}

/// The two runs gathered: one held-out dataset (same name, same bytes), strategies ranked.
fn compare_gathers_the_two_runs(dir: &Path) {
    let cmp = driftfuse(&["compare", "out1", "out2", "--out", "cmp"], dir);
    assert!(
        cmp.status.success(),
        "{}",
        String::from_utf8_lossy(&cmp.stderr)
    );
    let c: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("cmp/compare.json")).expect("compare"))
            .expect("json");
    assert_eq!(
        c["datasets"].as_array().map(Vec::len),
        Some(1),
        "{}",
        c["datasets"]
    );
    assert!(
        c["summary"].as_array().is_some_and(|s| s.len() == 5),
        "{}",
        c["summary"]
    );
    assert!(dir.join("cmp/compare.md").is_file() && dir.join("cmp/compare.csv").is_file());
}

/// Every fitted model in model.json loads on its own and predicts.
fn models_load_on_their_own(m1: &[u8]) {
    let models: serde_json::Value = serde_json::from_slice(m1).expect("json");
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

fn rows_b(report: &[u8]) -> Vec<(String, f64)> {
    let r: serde_json::Value = serde_json::from_slice(report).expect("json");
    let mut out = Vec::new();
    for e in r["evaluations"].as_array().expect("evaluations") {
        for row in e["rows"].as_array().expect("rows") {
            out.push((
                format!("{}/{}", e["dataset"], row["name"]),
                row["b_deg_h"].as_f64().expect("B"),
            ));
        }
    }
    out
}

#[test]
fn a_simulator_file_given_on_the_command_line_is_read_with_its_metadata() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.path().join("p.toml"), PIPELINE).expect("pipeline");
    let a = driftfuse(
        &["run", "p.toml", "--out", "a", "--cache", "cache", "-q"],
        dir.path(),
    );
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    // The same run written by `driftfuse sim` and passed as a file: the pulse equivalent and the
    // reference rate come from its driftfuse.sim metadata, so the report is the same bytes.
    let sim = driftfuse(
        &[
            "sim",
            "short.toml",
            "--seed",
            "2",
            "--out",
            "rerun.mcap",
            "-q",
        ],
        dir.path(),
    );
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let b = driftfuse(
        &[
            "run",
            "p.toml",
            "--out",
            "b",
            "--cache",
            "cache",
            "-q",
            "--dataset",
            "rerun=rerun.mcap",
        ],
        dir.path(),
    );
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let ra = std::fs::read(dir.path().join("a/report.json")).expect("a");
    let rb = std::fs::read(dir.path().join("b/report.json")).expect("b");
    assert!(
        ra == rb,
        "a file from `driftfuse sim` must give the cached run's report"
    );

    // A contradicting pulse equivalent is refused with what differs.
    std::fs::write(
        dir.path().join("q.toml"),
        PIPELINE.replace(
            "field = \"pulses\"",
            "field = \"pulses\"\npulse_equivalent_arcsec = 1.0",
        ),
    )
    .expect("q");
    let c = driftfuse(
        &["run", "q.toml", "--out", "c", "--cache", "cache", "-q"],
        dir.path(),
    );
    assert_eq!(c.status.code(), Some(1));
    let err = String::from_utf8_lossy(&c.stderr);
    assert!(err.contains("contradicts dataset `train`"), "{err}");
}

#[test]
fn the_gyro_as_a_ros2_imu_rate_gives_the_same_verdict_as_pulse_counts() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.path().join("p.toml"), PIPELINE).expect("pipeline");
    let imu = PIPELINE
        .replace(
            "seed = 1\n",
            "seed = 1\nencoding = \"cdr\"\ngyro = \"imu\"\n",
        )
        .replace(
            "seed = 2\n",
            "seed = 2\nencoding = \"cdr\"\ngyro = \"imu\"\n",
        )
        .replace(
            "topic = \"/rlg/gyro\"\nfield = \"pulses\"",
            "topic = \"/rlg/imu\"\nfield = \"angular_velocity.z\"\nunit = \"rad/s\"",
        );
    std::fs::write(dir.path().join("imu.toml"), imu).expect("imu");
    let a = driftfuse(
        &["run", "p.toml", "--out", "a", "--cache", "cache", "-q"],
        dir.path(),
    );
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = driftfuse(
        &["run", "imu.toml", "--out", "b", "--cache", "cache", "-q"],
        dir.path(),
    );
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let pa = rows_b(&std::fs::read(dir.path().join("a/report.json")).expect("a"));
    let pb = rows_b(&std::fs::read(dir.path().join("b/report.json")).expect("b"));
    assert_eq!(pa.len(), pb.len());
    for ((na, ba), (nb, bb)) in pa.iter().zip(&pb) {
        assert_eq!(na, nb);
        // The bias is the same to rounding (1e-12); least squares keeps that, while an SVR's
        // SMO path can take another step on a 1e-12 change, so its B agrees to a percent.
        let exact = ["raw", "oracle", "eq1"]
            .iter()
            .any(|r| na.ends_with(&format!("\"{r}\"")));
        let tol = if exact { 1e-6 } else { 1e-2 };
        assert!(
            (ba - bb).abs() <= tol * ba.abs(),
            "{na}: B {ba} from pulses, {bb} from the Imu rate"
        );
    }
}

#[test]
fn leave_one_dataset_out_stacks_runs_and_pools_the_held_out_curves() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("short.toml"), SPEC).expect("spec");
    let lodo = PIPELINE
        .replace(
            "[gyro]",
            "[datasets.third]\nsim = \"short.toml\"\nseed = 3\n\n[gyro]",
        )
        .replace(
            "protocols = [\n  { kind = \"in_sample\", datasets = [\"train\"] },\n  { kind = \"cross_dataset\", train = [\"train\"], test = [\"rerun\"] },\n]",
            "protocols = [\n  { kind = \"leave_one_dataset_out\", datasets = [\"train\", \"rerun\", \"third\"] },\n]",
        );
    assert!(lodo.contains("leave_one_dataset_out"));
    std::fs::write(dir.path().join("lodo.toml"), lodo).expect("pipeline");
    let out = driftfuse(
        &["run", "lodo.toml", "--out", "o", "--cache", "cache", "-q"],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("o/report.json")).expect("report"))
            .expect("json");
    let evals = r["evaluations"].as_array().expect("evaluations");
    assert_eq!(evals.len(), 3);
    for e in evals {
        assert_eq!(
            e["train"].as_array().map(Vec::len),
            Some(2),
            "{}",
            e["train"]
        );
        assert!(
            e["tests"].as_str().is_some_and(|t| t.contains("same unit")),
            "{}",
            e["tests"]
        );
    }
    // Two training runs stacked: each model was fitted on both runs' rows, and the fusion's
    // weights on the rows where both members are defined in both runs.
    let set = &r["models"]["rerun+third"];
    let eq1 = set["eq1"]["training_rows"].as_u64().expect("rows");
    let fused_oof = set["fused"]["metrics"]["n_rows"]
        .as_f64()
        .expect("oof rows") as u64;
    assert!(
        eq1 > 400 && fused_oof <= eq1 && fused_oof > eq1 * 9 / 10,
        "{eq1} {fused_oof}"
    );
    let pooled = r["pooled"].as_array().expect("pooled");
    assert_eq!(pooled.len(), 1);
    assert_eq!(pooled[0]["datasets"].as_array().map(Vec::len), Some(3));
    let rows = pooled[0]["rows"].as_array().expect("rows");
    let raw = rows.iter().find(|x| x["name"] == "raw").expect("raw");
    let single = evals[0]["rows"]
        .as_array()
        .and_then(|rs| rs.iter().find(|x| x["name"] == "raw"))
        .expect("raw row");
    let width = |v: &serde_json::Value| {
        let ci = v["b_ci_deg_h"].as_array().expect("ci");
        ci[1].as_f64().unwrap_or(0.0) - ci[0].as_f64().unwrap_or(0.0)
    };
    assert!(
        width(raw) < width(single),
        "pooling three runs narrows B's interval: {} vs {}",
        width(raw),
        width(single)
    );
}
