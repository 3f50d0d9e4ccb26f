//! A gyro's three axes in one run (`[gyro] axes`): on the real ArduSub IMU table
//! (tests/data/real), each axis is the run a one-axis pipeline on that axis gives, row for row,
//! and one model.json serves every axis in `apply` and `export`.

mod common;
use common::{driftfuse, report, rov_pipeline, run_pipeline as run, RovLog, ROV_TABLE};

use serde_json::Value;
use std::path::{Path, PathBuf};

use driftfuse_mcap::{read_signals, ReadOptions, SignalSpec};

fn csv() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/real/ardusub_imu.csv")
}

const TABLE: &str = "[datasets.rov.table]\ntime = \"t_s\"";

const AXES: RovLog = RovLog {
    gyro: ("/table", "gyro_{axis}_mrad_s", "mrad/s"),
    ..ROV_TABLE
};

fn with_axes(text: &str) -> String {
    text.replace(
        "field = \"gyro_{axis}_mrad_s\"",
        "field = \"gyro_{axis}_mrad_s\"\naxes = [\"x\", \"y\", \"z\"]",
    )
}

/// The values of `topic`.`field` in an MCAP file.
fn values(file: &Path, topic: &str, field: &str) -> Vec<f64> {
    let set = read_signals(
        file,
        &[SignalSpec::new("v", topic, field)],
        &ReadOptions::default(),
    )
    .unwrap();
    let f = &set.get("v").unwrap().frame;
    f.column("value")
        .unwrap()
        .f64()
        .unwrap()
        .into_no_null_iter()
        .collect()
}

#[test]
fn each_axis_is_the_run_its_one_axis_pipeline_gives_and_one_model_file_serves_all() {
    let dir = tempfile::tempdir().unwrap();
    let (o, all) = run(
        dir.path(),
        "axes",
        &with_axes(&rov_pipeline(&csv(), &AXES, TABLE, "")),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = report(&all);
    let evals = r["evaluations"].as_array().unwrap();
    let labels: Vec<(&str, &str)> = evals
        .iter()
        .map(|e| (e["axis"].as_str().unwrap(), e["dataset"].as_str().unwrap()))
        .collect();
    assert_eq!(
        labels,
        [
            ("x", "rov[0.6..]@x"),
            ("y", "rov[0.6..]@y"),
            ("z", "rov[0.6..]@z")
        ]
    );
    assert_eq!(evals[1]["train"][0], "rov[..0.6]@y");

    let one = axis_y_alone_gives_the_same_rows(dir.path(), evals);
    applied_axes_match_the_one_axis_model(dir.path(), &all, &one);
    export_serves_one_axis(dir.path(), &all);
}

/// Axis y alone, as a one-axis pipeline: the same rows, figure for figure (`evals`: the
/// three-axis run's evaluations); returns that run's directory.
fn axis_y_alone_gives_the_same_rows(dir: &Path, evals: &[Value]) -> PathBuf {
    let y = RovLog {
        gyro: ("/table", "gyro_y_mrad_s", "mrad/s"),
        ..ROV_TABLE
    };
    let (o, one) = run(dir, "y", &rov_pipeline(&csv(), &y, TABLE, ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let single = report(&one);
    assert!(
        single["evaluations"][0].get("axis").is_none(),
        "one axis: no axis key"
    );
    let figures = |rows: &Value| -> Vec<Value> {
        let mut rows = rows.as_array().cloned().unwrap_or_default();
        for row in &mut rows {
            if let Some(row) = row.as_object_mut() {
                row.remove("dataset");
            }
        }
        rows
    };
    assert_eq!(evals[1]["rows"][0]["dataset"], "rov[0.6..]@y");
    let (axis_y, alone) = (
        figures(&evals[1]["rows"]),
        figures(&single["evaluations"][0]["rows"]),
    );
    assert!(!axis_y.is_empty());
    assert!(axis_y == alone, "axis y differs from the one-axis run of y");
    assert!(
        figures(&evals[0]["rows"]) != axis_y,
        "x and y are different gyros"
    );
    one
}

/// One model.json: axis y applied to the log gives what the one-axis run's model gives, under
/// the axis's own topics, so the axes of one log can be applied one after another.
fn applied_axes_match_the_one_axis_model(dir: &Path, all: &Path, one: &Path) {
    let mcap = dir.join("rov.mcap");
    let table = csv();
    let args = [
        "import",
        table.to_str().unwrap(),
        "--time",
        "t_s",
        "--out",
        mcap.to_str().unwrap(),
    ];
    assert!(driftfuse(&args, dir).status.success());
    let apply = |model: &Path, set: &str, input: &Path, out: &Path| {
        let o = driftfuse(
            &[
                "apply",
                "--model",
                model.join("model.json").to_str().unwrap(),
                "--training-set",
                set,
                "--input",
                input.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "-q",
            ],
            dir,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let ax = dir.join("x.mcap");
    let axy = dir.join("xy.mcap");
    let ys = dir.join("y-alone.mcap");
    apply(all, "rov[..0.6]@x", &mcap, &ax);
    apply(all, "rov[..0.6]@y", &ax, &axy);
    apply(one, "rov[..0.6]", &mcap, &ys);
    let from_axes = values(&axy, "/driftfuse/y/compensated_rate_dph", "rate_dph");
    let alone = values(&ys, "/driftfuse/compensated_rate_dph", "rate_dph");
    assert!(!alone.is_empty());
    assert_eq!(from_axes, alone);
    assert_ne!(
        values(&axy, "/driftfuse/x/compensated_rate_dph", "rate_dph"),
        alone
    );
}

/// export serves one axis's models like any training set.
fn export_serves_one_axis(dir: &Path, all: &Path) {
    let c = dir.join("y.c");
    let o = driftfuse(
        &[
            "export",
            "--model",
            all.join("model.json").to_str().unwrap(),
            "--training-set",
            "rov[..0.6]@y",
            "--lang",
            "c",
            "--out",
            c.to_str().unwrap(),
        ],
        dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn axes_and_the_field_pattern_go_together() {
    let dir = tempfile::tempdir().unwrap();
    let (o, _) = run(
        dir.path(),
        "noaxes",
        &rov_pipeline(&csv(), &AXES, TABLE, ""),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("{axis}") && err.contains("axes"),
        "{err}"
    );
    let text = rov_pipeline(&csv(), &ROV_TABLE, TABLE, "").replace(
        "field = \"gyro_z_mrad_s\"",
        "field = \"gyro_z_mrad_s\"\naxes = [\"x\"]",
    );
    let (o, _) = run(dir.path(), "nopattern", &text);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no {axis}"), "{err}");
    let text =
        with_axes(&rov_pipeline(&csv(), &AXES, TABLE, "")).replace("\"y\", \"z\"", "\"x\", \"z\"");
    let (o, _) = run(dir.path(), "twice", &text);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("named twice"), "{err}");
}
