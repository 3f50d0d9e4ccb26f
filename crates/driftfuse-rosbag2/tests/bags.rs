//! Bags written by other tools: rosbag2 itself (its test resources) and a Humble-layout bag of a
//! real ArduSub IMU log serialized by rosbags (see tests/data/rosbag2/README.md).

use std::path::{Path, PathBuf};

use driftfuse_mcap::decode::DecoderRegistry;
use driftfuse_mcap::{ReadOptions, SignalSpec, TimeBase};
use driftfuse_rosbag2::{import_to_mcap, read_signals, Bag, BagError, DefinitionSource};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name)
}

fn column_f64(set: &driftfuse_mcap::SignalSet, name: &str) -> (Vec<i64>, Vec<f64>) {
    let f = &set.get(name).expect("requested").frame;
    let t = f
        .column("t_ns")
        .unwrap()
        .i64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    let v = f
        .column("value")
        .unwrap()
        .f64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    (t, v)
}

/// The CSV the Humble bag was made from: (t_s, gyro z mrad/s, temp °C) per row.
fn ardusub_rows() -> Vec<(f64, i64, f64)> {
    let text = std::fs::read_to_string(data("real/ardusub_imu.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[1].parse().unwrap(),
                c[4].parse().unwrap(),
                c[5].parse().unwrap(),
            )
        })
        .collect()
}

const T0_NS: i64 = 1_683_220_541_055_000_000;

#[test]
fn a_humble_bag_of_a_real_imu_log_reads_as_the_log_it_was_made_from() {
    let bag = Bag::open(&data("rosbag2/ardusub-humble"), &[]).unwrap();
    let names: Vec<String> = bag
        .files()
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["ardusub-humble_0.db3", "ardusub-humble_1.db3"]);
    let counts: Vec<(&str, u64)> = bag
        .topics()
        .iter()
        .map(|t| (t.name.as_str(), t.messages))
        .collect();
    assert_eq!(
        counts,
        [
            ("/imu/data", 528),
            ("/imu/temperature", 264),
            ("/rosout", 6)
        ]
    );
    assert_eq!(bag.ros_distro(), None, "Humble writes no schema table");
    let imu = bag.definition(&bag.topics()[0]).unwrap();
    assert_eq!(imu.source, DefinitionSource::BuiltIn);

    let signals = [
        SignalSpec {
            time_base: TimeBase::Field("header.stamp".into()),
            ..SignalSpec::new("gyro", "/imu/data", "angular_velocity.z")
        },
        SignalSpec::new("gyro_recv", "/imu/data", "angular_velocity.z"),
        SignalSpec {
            time_base: TimeBase::Field("header.stamp".into()),
            ..SignalSpec::new("T", "/imu/temperature", "temperature")
        },
    ];
    let set = read_signals(&bag, &signals, &DecoderRegistry::builtin()).unwrap();
    let rows = ardusub_rows();
    let (t, gyro) = column_f64(&set, "gyro");
    assert_eq!(gyro.len(), rows.len());
    for (k, (row, (t, g))) in rows.iter().zip(t.iter().zip(&gyro)).enumerate() {
        assert_eq!(*t, T0_NS + (row.0 * 1e9).round() as i64, "row {k}");
        assert_eq!(*g, row.1 as f64 * 1e-3, "row {k}: rad/s as written");
    }
    // Log time is the receive time, after the stamp.
    let (recv, _) = column_f64(&set, "gyro_recv");
    assert!(recv
        .iter()
        .zip(&t)
        .all(|(r, s)| r - s >= 1_500_000 && r - s <= 2_300_000));
    let (tt, temp) = column_f64(&set, "T");
    assert_eq!(temp.len(), 264);
    for (k, (tt, v)) in tt.iter().zip(&temp).enumerate() {
        assert_eq!(*tt, T0_NS + (rows[2 * k].0 * 1e9).round() as i64);
        assert_eq!(*v, rows[2 * k].2);
    }
}

#[test]
fn a_topic_without_a_definition_names_its_type_and_where_to_supply_it() {
    let bag = Bag::open(&data("rosbag2/ardusub-humble"), &[]).unwrap();
    let err = read_signals(
        &bag,
        &[SignalSpec::new("level", "/rosout", "level")],
        &DecoderRegistry::builtin(),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, BagError::MissingDefinition { .. }), "{text}");
    assert!(
        text.contains("rcl_interfaces/Log") && text.contains("--msg-path"),
        "{text}"
    );
    // A field the type lacks is named with the fields it has.
    let err = read_signals(
        &bag,
        &[SignalSpec::new("g", "/imu/data", "angular_velocity.w")],
        &DecoderRegistry::builtin(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("angular_velocity.w") && err.contains("angular_velocity.z"),
        "{err}"
    );
}

#[test]
fn the_mcap_copy_reads_the_same_samples_and_leaves_out_what_it_cannot_describe() {
    let bag = Bag::open(&data("rosbag2/ardusub-humble/metadata.yaml"), &[]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("copy.mcap");
    let summary = import_to_mcap(&bag, &out, false).unwrap();
    assert_eq!(summary.topics.len(), 2);
    assert_eq!(summary.topics[0].2, 528);
    assert_eq!(summary.skipped.len(), 1);
    assert_eq!(summary.skipped[0].topic, "/rosout");
    let signals = [
        SignalSpec {
            time_base: TimeBase::Field("header.stamp".into()),
            ..SignalSpec::new("gyro", "/imu/data", "angular_velocity.x")
        },
        SignalSpec::new("T", "/imu/temperature", "temperature"),
    ];
    let from_bag = read_signals(&bag, &signals, &DecoderRegistry::builtin()).unwrap();
    let from_mcap = driftfuse_mcap::read_signals(&out, &signals, &ReadOptions::default()).unwrap();
    for s in &signals {
        let a = &from_bag.get(&s.name).unwrap().frame;
        let b = &from_mcap.get(&s.name).unwrap().frame;
        assert!(a.equals(b), "{}", s.name);
    }
    // Strict refuses the topic it cannot describe; nothing is left at `out`.
    let strict = dir.path().join("strict.mcap");
    assert!(matches!(
        import_to_mcap(&bag, &strict, true),
        Err(BagError::MissingDefinition { .. })
    ));
    assert!(!strict.exists());
}

#[test]
fn a_rosbag2_written_bag_reads_with_a_supplied_definition() {
    let path = data("rosbag2/rosbag2-rewriter_a");
    let spec = [SignalSpec::new("f", "b_basictypes", "float64_value")];
    let bag = Bag::open(&path, &[]).unwrap();
    let err = read_signals(&bag, &spec, &DecoderRegistry::builtin()).unwrap_err();
    assert!(err.to_string().contains("test_msgs/BasicTypes"), "{err}");
    let bag = Bag::open(&path, &[data("rosbag2/msg")]).unwrap();
    let set = read_signals(&bag, &spec, &DecoderRegistry::builtin()).unwrap();
    let (t, v) = column_f64(&set, "f");
    assert_eq!(
        t,
        (0..50)
            .map(|k| 1_000_000 + 2_000_000 * k)
            .collect::<Vec<i64>>()
    );
    assert!(v.iter().all(|&x| x == 0.0));
    let def = bag.definition(&bag.topics()[1]).unwrap();
    assert!(matches!(def.source, DefinitionSource::File(_)));
}

#[test]
fn a_newer_bag_brings_its_own_definitions() {
    let bag = Bag::open(&data("rosbag2/rosbag2-cdr_test"), &[]).unwrap();
    assert_eq!(bag.ros_distro(), Some("rolling"));
    let set = read_signals(
        &bag,
        &[SignalSpec::new("i", "/test_topic", "int32_value")],
        &DecoderRegistry::builtin(),
    )
    .unwrap();
    let (t, v) = column_f64(&set, "i");
    assert_eq!(v, [123.0; 3]);
    assert_eq!(t[0], 1_586_406_456_763_032_325);
    assert_eq!(
        bag.definition(&bag.topics()[0]).unwrap().source,
        DefinitionSource::Bag
    );
    // test_msgs/Arrays holds test_msgs/Constants, a type without fields: rosidl serializes it
    // as one byte, so the fields after it decode only if that byte is read. The values are
    // what rosbags 0.10.9 decodes from the same rows with the same definition.
    let set = read_signals(
        &bag,
        &[
            SignalSpec::new("f", "/array_topic", "float64_values_default[2]"),
            SignalSpec::new("i", "/array_topic", "int32_values_default[2]"),
            SignalSpec::new("d", "/array_topic", "defaults_values[2].int64_value"),
            SignalSpec::new("a", "/array_topic", "alignment_check"),
        ],
        &DecoderRegistry::builtin(),
    )
    .unwrap();
    // test_msgs' default is the literal -3.1415, not π.
    #[allow(clippy::approx_constant)]
    let minus_pi_ish = -3.1415;
    assert_eq!(column_f64(&set, "f").1, [minus_pi_ish; 4]);
    assert_eq!(column_f64(&set, "i").1, [-2147483648.0; 4]);
    assert_eq!(column_f64(&set, "d").1, [-40000000.0; 4]);
    assert_eq!(column_f64(&set, "a").1, [0.0; 4]);
}

#[test]
fn what_is_not_a_readable_bag_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let err = Bag::open(dir.path(), &[]).unwrap_err().to_string();
    assert!(err.contains("no .db3 file"), "{err}");
    let fake = dir.path().join("x.db3");
    std::fs::write(&fake, "not sqlite").unwrap();
    let err = Bag::open(&fake, &[]).unwrap_err();
    assert!(
        matches!(err, BagError::Sqlite { .. } | BagError::NotABag { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("x.db3"), "{err}");
    let bag = dir.path().join("zbag");
    std::fs::create_dir(&bag).unwrap();
    std::fs::copy(
        data("rosbag2/rosbag2-rewriter_a/rewriter_a_0.db3"),
        bag.join("zbag_0.db3"),
    )
    .unwrap();
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  compression_mode: MESSAGE\n",
    )
    .unwrap();
    assert!(matches!(
        Bag::open(&bag, &[]),
        Err(BagError::Compressed { .. })
    ));
    let err = Bag::open(&bag, &[dir.path().join("nowhere")])
        .unwrap_err()
        .to_string();
    assert!(err.contains("message path"), "{err}");
}
