//! The written MCAP: byte-identical for the same spec and seed, every topic present with its
//! schema, JSON bodies matching the schemas' fields, CDR bodies decodable, metadata complete.

use std::collections::BTreeMap;

use driftfuse_sim::{simulate, topics, DatasetSpec, Encoding, GyroFormat, SimOptions};

fn write(spec: &DatasetSpec, seed: u64, enc: Encoding, secs: f64) -> Vec<u8> {
    write_gyro(spec, seed, enc, GyroFormat::Pulses, secs)
}

fn write_gyro(
    spec: &DatasetSpec,
    seed: u64,
    enc: Encoding,
    gyro_format: GyroFormat,
    secs: f64,
) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.mcap");
    let opts = SimOptions {
        duration_s: Some(secs),
        encoding: enc,
        gyro_format,
    };
    let mut last = 0.0;
    let summary = simulate(spec, seed, &opts, &out, &mut |f| {
        assert!(f >= last && f <= 1.0);
        last = f;
    })
    .unwrap();
    assert_eq!(last, 1.0);
    let bytes = std::fs::read(&out).unwrap();
    let n = mcap::MessageStream::new(&bytes).unwrap().count() as u64;
    assert_eq!(n, summary.messages);
    // Only the finished file is left in the folder.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    bytes
}

#[test]
fn same_spec_and_seed_same_bytes() {
    let spec = DatasetSpec::paper_default();
    let a = write(&spec, 7, Encoding::Json, 600.0);
    let b = write(&spec, 7, Encoding::Json, 600.0);
    assert!(a == b, "two runs differ");
    let c = write(&spec, 8, Encoding::Json, 600.0);
    assert!(a != c, "another seed should give another file");
}

#[test]
fn json_topics_fields_and_metadata() {
    let spec = DatasetSpec::paper_default();
    let bytes = write(&spec, 1, Encoding::Json, 120.0);
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut pulses_sum = 0i64;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        // Every field in the body is a declared property, and every required one is there.
        let props = s["properties"].as_object().unwrap();
        for k in v.as_object().unwrap().keys() {
            assert!(props.contains_key(k), "{topic}: field {k} not in schema");
        }
        for r in s["required"].as_array().unwrap() {
            assert!(v.get(r.as_str().unwrap()).is_some(), "{topic}: missing {r}");
        }
        if topic == topics::GYRO {
            pulses_sum += v["pulses"].as_i64().unwrap();
            assert_eq!(v["interval_ns"].as_u64(), Some(10_000_000));
        }
        *counts.entry(topic).or_default() += 1;
    }
    assert_eq!(counts[topics::GYRO], 12_000);
    assert_eq!(counts[topics::TEMPERATURE_CAVITY_A], 121);
    assert_eq!(counts[topics::TEMPERATURE_HOUSING], 121);
    assert_eq!(counts[topics::PHOTODIODE], 1201);
    assert_eq!(counts[topics::DITHER], 121);
    assert_eq!(counts[topics::TRUTH_DRIFT], 1201);
    assert_eq!(counts[topics::TRUTH_OPTICAL_PATH], 1201);
    // 120 s at ~7.1 deg/h over 0.09 arcsec pulses: about 9.5k pulses.
    let expected = 7.1077 * 120.0 / 0.09;
    assert!(
        (pulses_sum as f64 / expected - 1.0).abs() < 0.05,
        "{pulses_sum} pulses"
    );

    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.metadata_indexes.len(), 1);
    let idx = &summary.metadata_indexes[0];
    assert_eq!(idx.name, "driftfuse.sim");
    let md = mcap::read::metadata(&bytes, idx).unwrap();
    for key in [
        "spec_toml",
        "seed",
        "unit_seed",
        "reference_rate_dph",
        "pulse_equivalent_arcsec",
        "gyro_topic",
    ] {
        assert!(md.metadata.contains_key(key), "metadata lacks {key}");
    }
    let back = DatasetSpec::from_toml_str(&md.metadata["spec_toml"]).unwrap();
    assert_eq!(back, spec);
    assert_eq!(md.metadata["seed"], "1");
}

#[test]
fn cdr_encoding_decodes() {
    let spec = DatasetSpec::paper_default();
    let bytes = write(&spec, 1, Encoding::Cdr, 30.0);
    let mut seen = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "cdr");
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(&m.data[..4], &[0, 1, 0, 0]);
        let f64_at = |o: usize| f64::from_le_bytes(m.data[o..o + 8].try_into().unwrap());
        match schema.name.as_str() {
            "sensor_msgs/msg/Temperature" => {
                let sec = i32::from_le_bytes(m.data[4..8].try_into().unwrap());
                assert_eq!(sec as u64, m.log_time / 1_000_000_000);
                let len = u32::from_le_bytes(m.data[12..16].try_into().unwrap()) as usize;
                let end = 16 + len;
                let body = 4 + (end - 4).div_ceil(8) * 8;
                let t = f64_at(body);
                assert!((15.0..40.0).contains(&t), "temperature {t}");
                seen += 1;
            }
            "std_msgs/msg/Float64" => {
                assert_eq!(m.data.len(), 12);
                assert!(f64_at(4).is_finite());
            }
            "driftfuse_msgs/msg/GyroPulses" => {
                assert_eq!(m.data.len(), 4 + 16);
                let interval = u64::from_le_bytes(m.data[12..20].try_into().unwrap());
                assert_eq!(interval, 10_000_000);
            }
            other => panic!("unexpected schema {other}"),
        }
    }
    assert!(seen > 0);
}

#[test]
fn ensure_cached_makes_the_file_once() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let spec = DatasetSpec::paper_default();
    let opts = SimOptions {
        duration_s: Some(5.0),
        encoding: Encoding::Json,
        ..SimOptions::default()
    };
    let mut calls = 0;
    let a = driftfuse_sim::ensure_cached(&cache, &spec, 1, &opts, &mut |_| calls += 1).unwrap();
    assert!(a.is_file());
    assert!(a
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .starts_with("paper-default-"));
    let made = calls;
    let b = driftfuse_sim::ensure_cached(&cache, &spec, 1, &opts, &mut |_| calls += 1).unwrap();
    assert_eq!(a, b);
    assert_eq!(calls, made, "second call must reuse the file");
    let c = driftfuse_sim::ensure_cached(&cache, &spec, 2, &opts, &mut |_| {}).unwrap();
    assert_ne!(a, c);
}

/// Gyro samples of a file: (log_time, value) of `pulses` on /rlg/gyro or of `angular_velocity.z`
/// on /rlg/imu, decoded by hand from the bytes (JSON or CDR), plus the channel's schema name.
fn gyro_values(bytes: &[u8]) -> (Vec<(u64, f64)>, String) {
    let mut out = Vec::new();
    let mut schema_name = String::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.as_str();
        if topic != topics::GYRO && topic != topics::IMU {
            continue;
        }
        let schema = m.channel.schema.as_ref().unwrap();
        schema_name = schema.name.clone();
        let v = match (m.channel.message_encoding.as_str(), topic) {
            ("json", t) => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                if t == topics::GYRO {
                    v["pulses"].as_f64().unwrap()
                } else {
                    assert_eq!(v["orientation_covariance"][0], -1);
                    assert_eq!(v["orientation"]["w"], 1);
                    assert_eq!(v["header"]["frame_id"], "rlg");
                    assert_eq!(
                        v["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                            + v["header"]["stamp"]["nanosec"].as_u64().unwrap(),
                        m.log_time
                    );
                    v["angular_velocity"]["z"].as_f64().unwrap()
                }
            }
            ("cdr", t) => {
                let f64_at = |o: usize| f64::from_le_bytes(m.data[o..o + 8].try_into().unwrap());
                if t == topics::GYRO {
                    i64::from_le_bytes(m.data[4..12].try_into().unwrap()) as f64
                } else {
                    // header: sec, nanosec, frame_id "rlg\0" (4 + 4 + 4 + 4 = 16 body bytes),
                    // then 8-byte-aligned f64s: quaternion (4), covariance (9), x, y, z.
                    assert_eq!(&m.data[12..20], b"\x04\0\0\0rlg\0");
                    let base = 4 + 16;
                    assert_eq!(f64_at(base + 24), 1.0, "quaternion w");
                    assert_eq!(f64_at(base + 32), -1.0, "orientation_covariance[0]");
                    assert_eq!(m.data.len(), base + 8 * (4 + 9 + 3 + 9 + 3 + 9));
                    f64_at(base + 8 * (4 + 9 + 2))
                }
            }
            other => panic!("unexpected {other:?}"),
        };
        out.push((m.log_time, v));
    }
    (out, schema_name)
}

#[test]
fn imu_form_carries_the_same_counts_as_a_rate_in_rad_s() {
    let spec = DatasetSpec::paper_default();
    let pe_rad = spec.noise.pulse_equivalent_arcsec / 3600.0 * std::f64::consts::PI / 180.0;
    for enc in [Encoding::Json, Encoding::Cdr] {
        let pulses = write_gyro(&spec, 5, enc, GyroFormat::Pulses, 20.0);
        let imu = write_gyro(&spec, 5, enc, GyroFormat::Imu, 20.0);
        let (p, p_schema) = gyro_values(&pulses);
        let (r, r_schema) = gyro_values(&imu);
        assert!(p_schema.ends_with("GyroPulses"), "{p_schema}");
        assert_eq!(r_schema, "sensor_msgs/msg/Imu");
        assert_eq!(p.len(), 2000);
        assert_eq!(p.len(), r.len());
        for ((tp, n), (tr, z)) in p.iter().zip(&r) {
            assert_eq!(tp, tr);
            // Exactly the expression the writer uses.
            assert_eq!(*z, n * pe_rad / (10_000_000f64 * 1e-9), "{enc:?} at {tp}");
        }
        // The other topics are byte-for-byte the same messages.
        let others = |b: &[u8]| -> Vec<(String, u64, Vec<u8>)> {
            mcap::MessageStream::new(b)
                .unwrap()
                .map(|m| m.unwrap())
                .filter(|m| m.channel.topic != topics::GYRO && m.channel.topic != topics::IMU)
                .map(|m| (m.channel.topic.clone(), m.log_time, m.data.to_vec()))
                .collect()
        };
        assert!(others(&pulses) == others(&imu), "{enc:?}");

        // The metadata record says where the gyro is and in what unit.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("imu.mcap");
        std::fs::write(&path, &imu).unwrap();
        let md = driftfuse_mcap::read_metadata(&path).unwrap();
        assert_eq!(md.len(), 1);
        assert_eq!(md[0].name, "driftfuse.sim");
        let e = &md[0].entries;
        assert_eq!(e["gyro_topic"], topics::IMU);
        assert_eq!(e["gyro_format"], "imu");
        assert_eq!(e["gyro_field"], "angular_velocity.z");
        assert_eq!(e["gyro_unit"], "rad/s");
        assert_eq!(e["gyro_interval_ns"], "10000000");
        std::fs::write(&path, &pulses).unwrap();
        let md = driftfuse_mcap::read_metadata(&path).unwrap();
        let e = &md[0].entries;
        assert_eq!(e["gyro_topic"], topics::GYRO);
        assert!(!e.contains_key("gyro_format"), "the default keeps its keys");
    }
}

#[test]
fn the_sim_metadata_record_reads_back_and_a_cut_file_is_an_error() {
    let spec = DatasetSpec::paper_default();
    let bytes = write(&spec, 3, Encoding::Json, 30.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let md = driftfuse_mcap::read_metadata(&path).unwrap();
    assert_eq!(md.len(), 1);
    // The duration the run reports: 3000 gyro periods of 10 ms, in ns, times 1e-9.
    let duration_s = 30_000_000_000_f64 * 1e-9;
    let want = driftfuse_sim::metadata_entries(&spec, 3, &SimOptions::default(), duration_s);
    assert_eq!(md[0].name, "driftfuse.sim");
    assert_eq!(md[0].entries, want);
    // The summary cut off: the data section is whole, so the walk still finds the record.
    let summary_start = {
        // The footer's summary_start: footer opcode and length, then the u64, then 20 bytes.
        let n = bytes.len();
        u64::from_le_bytes(bytes[n - 8 - 20..n - 8 - 12].try_into().unwrap()) as usize
    };
    std::fs::write(&path, &bytes[..summary_start + 5]).unwrap();
    assert_eq!(
        driftfuse_mcap::read_metadata(&path).unwrap()[0].entries,
        want
    );
    // Cut inside the data section (the record is written last): an error naming the offset.
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = driftfuse_mcap::read_metadata(&path).unwrap_err();
    assert!(
        matches!(e, driftfuse_mcap::IngestError::MetadataUnreadable { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("cut off"), "{e}");
}
