//! A ROS 2 bag as Humble records it (tests/data/rosbag2/ardusub-humble: the real ArduSub IMU log
//! of tests/data/real as sensor_msgs/Imu + sensor_msgs/Temperature in two .db3 files, no
//! definitions in the bag) as a pipeline dataset and as the MCAP `driftfuse import` copies it
//! into; a custom type's definition given through `msg_paths`.

mod common;
use common::{driftfuse, report, rov_pipeline, run_pipeline as run, RovLog, ROV_BAG, ROV_TABLE};

use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn pipeline(path: &Path, log: &RovLog, dataset: &str) -> String {
    rov_pipeline(path, log, dataset, "")
}

#[test]
fn a_humble_bag_runs_as_a_dataset_and_as_its_mcap_copy_with_the_same_report() {
    let dir = tempfile::tempdir().unwrap();
    let bag = data("rosbag2/ardusub-humble");
    let (o, a) = run(dir.path(), "bag", &pipeline(&bag, &ROV_BAG, ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // The MCAP `driftfuse import` copies it into: the same report, byte for byte.
    let mcap = dir.path().join("rov.mcap");
    let o = driftfuse(
        &[
            "import",
            bag.to_str().unwrap(),
            "--out",
            mcap.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stderr);
    assert!(
        said.contains("left out /rosout (rcl_interfaces/msg/Log)"),
        "{said}"
    );
    let (o, b) = run(dir.path(), "copy", &pipeline(&mcap, &ROV_BAG, ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(a.join("report.json")).unwrap(),
        std::fs::read(b.join("report.json")).unwrap(),
        "the bag and its MCAP copy must give the same report"
    );

    // Without a truth topic the verdict is the residual against the measured bias; the raw
    // residual is the z axis's own spread on 10 s means (population std 7.47 mrad/s over all
    // rows, tests/data/real/README.md), as for the table it was made from (tests/real_logs.rs).
    let r = report(&a);
    assert_eq!(r["rank_by"], "residual_centred");
    let rows = r["evaluations"][0]["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["raw", "temp_ls", "temp_svr", "fused"]);
    let raw = rows[0]["residual_rmse_centred_dph"].as_f64().unwrap();
    let mrad_s_in_dph = 0.18 / std::f64::consts::PI * 3600.0;
    assert!(
        raw > 0.5 * mrad_s_in_dph && raw < 7.47 * 1.5 * mrad_s_in_dph,
        "raw centred residual {raw} deg/h"
    );
}

/// rosbag2's rewriter_a bag: test_msgs/msg/BasicTypes, a type nothing has built in.
const BASIC: RovLog = RovLog {
    gyro: ("b_basictypes", "float64_value", "rad/s"),
    temp: ("b_basictypes", "int32_value"),
};

#[test]
fn a_custom_type_needs_its_definition_and_the_pipeline_says_where_to_give_it() {
    let dir = tempfile::tempdir().unwrap();
    let bag = data("rosbag2/rosbag2-rewriter_a");
    let text = pipeline(&bag, &BASIC, "");
    let (o, _) = run(dir.path(), "custom", &text);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("test_msgs/BasicTypes") && err.contains("msg_paths"),
        "{err}"
    );

    // msg_paths on something that is not a bag, and one that is not a directory, are spec errors.
    let csv = data("real/ardusub_imu.csv");
    let text = pipeline(
        &csv,
        &ROV_TABLE,
        &format!(
            "msg_paths = [\"{}\"]\n[datasets.rov.table]\ntime = \"t_s\"",
            data("rosbag2/msg").display()
        ),
    );
    let (o, _) = run(dir.path(), "notbag", &text);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("msg_paths") && err.contains("applies to a ROS 2 bag"),
        "{err}"
    );
    let text = pipeline(&bag, &BASIC, "msg_paths = [\"nowhere\"]");
    let (o, _) = run(dir.path(), "nodir", &text);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("msg_paths[0]") && err.contains("not a directory"),
        "{err}"
    );
}

#[test]
fn the_readme_bag_example_runs_as_shipped_and_inspect_lists_the_bag() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let pipeline = root.join("pipelines/examples/ros2-humble-bag.toml");
    let out = dir.path().join("run");
    let o = driftfuse(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = report(&out);
    assert_eq!(r["evaluations"].as_array().unwrap().len(), 2);

    let bag = data("rosbag2/ardusub-humble");
    let o = driftfuse(&["inspect", bag.to_str().unwrap(), "--json"], dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["files"].as_array().unwrap().len(), 2);
    let topics = j["topics"].as_array().unwrap();
    assert_eq!(topics[0]["topic"], "/imu/data");
    assert_eq!(topics[0]["messages"], 528);
    assert_eq!(topics[0]["definition"], "built in");
    let fields: Vec<&str> = topics[0]["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert!(fields.contains(&"angular_velocity.z"), "{fields:?}");
    assert!(topics[2]["definition"].is_null());
    assert!(topics[2]["problem"]
        .as_str()
        .unwrap()
        .contains("rcl_interfaces/Log"));
}
