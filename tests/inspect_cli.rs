//! `driftfuse inspect` end to end: the built binary on shipped fixtures.

use std::process::Command;

fn fixture(name: &str) -> String {
    format!("{}/tests/data/mcap/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn driftfuse(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .args(args)
        .output()
        .expect("run driftfuse")
}

#[test]
fn inspect_json_follows_the_contract() {
    let out = driftfuse(&[
        "inspect",
        &fixture("rlg-fixtures/rlg_ros2_cdr.mcap"),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(v["compression"], "zstd");
    assert_eq!(v["chunks"], 1);
    assert_eq!(v["has_summary"], true);
    assert_eq!(v["messages"], 5000);
    assert!(v["damage"].is_null());
    let channels = v["channels"].as_array().expect("channels");
    assert_eq!(channels.len(), 5);
    let imu = channels
        .iter()
        .find(|c| c["topic"] == "/rlg/imu")
        .expect("/rlg/imu");
    assert_eq!(imu["schema_name"], "sensor_msgs/msg/Imu");
    assert_eq!(imu["message_encoding"], "cdr");
    assert_eq!(imu["schema_encoding"], "ros2msg");
    assert_eq!(imu["message_count"], 1000);
    assert_eq!(imu["start_ns"], 1_700_000_000_000_000_000u64);
    assert_eq!(imu["end_ns"], 1_700_000_009_990_000_000u64);
    assert!((imu["rate_hz"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert!(imu["fields"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f == "angular_velocity.z"));
}

#[test]
fn inspect_reports_damage_and_strict_fails() {
    let cut = fixture("rlg-fixtures/rlg_json_truncated.mcap");
    let out = driftfuse(&["inspect", &cut]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("570 msgs") && text.contains("cut off"),
        "{text}"
    );
    let out = driftfuse(&["inspect", &cut, "--strict"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("damaged file") && err.contains("--strict"),
        "{err}"
    );
    let out = driftfuse(&["inspect", &fixture("README.md")]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
}
