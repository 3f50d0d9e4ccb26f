//! The rlg fixtures and the mcap crate's test files: decoded values, both read paths, damage and
//! the errors a wrong signal selection gets.

use std::path::PathBuf;
use std::sync::Arc;

use driftfuse_mcap::{
    inspect, read_messages, read_signals, ChannelInfo, IngestError, InspectOptions, MessageSink,
    RawMessage, ReadMode, ReadOptions, ReadPath, SignalSet, SignalSpec, TimeBase,
};

const T0: i64 = 1_700_000_000_000_000_000;
const DT: i64 = 10_000_000;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/mcap/"
    ))
    .join(name)
}

fn gyro(i: usize) -> f64 {
    7.2921159e-5 * 0.5 + 1e-6 * (i as f64 / 50.0).sin()
}
fn temp_block(i: usize) -> f64 {
    25.0 + 0.01 * i as f64
}
fn temp_case(i: usize) -> f64 {
    24.0 + 0.008 * i as f64
}
fn pd(i: usize) -> f64 {
    1.2 + 0.01 * (i as f64 / 100.0).cos()
}
fn dither(i: usize) -> f64 {
    400.0 + 0.5 * (i as f64 / 200.0).sin()
}

fn columns(set: &SignalSet, name: &str) -> (Vec<i64>, Vec<f64>) {
    let s = set.get(name).unwrap_or_else(|| panic!("signal {name}"));
    let t = s
        .frame
        .column("t_ns")
        .unwrap()
        .i64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    let v = s
        .frame
        .column("value")
        .unwrap()
        .f64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    (t, v)
}

fn check(set: &SignalSet, name: &str, n: usize, f: fn(usize) -> f64) {
    let (t, v) = columns(set, name);
    assert_eq!(t.len(), n, "{name}: rows");
    for i in 0..n {
        assert_eq!(t[i], T0 + i as i64 * DT, "{name}: t[{i}]");
        assert!(
            (v[i] - f(i)).abs() < 1e-12,
            "{name}: v[{i}] = {} want {}",
            v[i],
            f(i)
        );
    }
    let stats = &set.get(name).unwrap().stats;
    assert_eq!(
        (stats.rows, stats.duplicate_timestamps, stats.out_of_order),
        (n as u64, 0, 0)
    );
}

fn opts(mode: ReadMode) -> ReadOptions {
    ReadOptions {
        mode,
        verify_crc: true,
        ..ReadOptions::default()
    }
}

#[test]
fn ros2_cdr_imu_temperature_float64() {
    let stamp = |name: &str, topic: &str, field: &str| SignalSpec {
        time_base: TimeBase::Field("header.stamp".into()),
        ..SignalSpec::new(name, topic, field)
    };
    let specs = vec![
        stamp("gyro", "/rlg/imu", "angular_velocity.z"),
        SignalSpec::new("ocov", "/rlg/imu", "orientation_covariance[0]"),
        SignalSpec::new("lcov", "/rlg/imu", "linear_acceleration_covariance[0]"),
        stamp("t_block", "/rlg/temperature/block", "temperature"),
        SignalSpec::new("var_case", "/rlg/temperature/case", "variance"),
        SignalSpec::new("t_case", "/rlg/temperature/case", "temperature"),
        SignalSpec::new("pd", "/rlg/photodiode", "data"),
        SignalSpec {
            time_base: TimeBase::PublishTime,
            ..SignalSpec::new("dither", "/rlg/dither_hz", "data")
        },
        SignalSpec::new("stamp_sec", "/rlg/imu", "header.stamp.sec"),
    ];
    for mode in [ReadMode::Indexed, ReadMode::Streamed, ReadMode::Auto] {
        let set = read_signals(
            &fixture("rlg-fixtures/rlg_ros2_cdr.mcap"),
            &specs,
            &opts(mode),
        )
        .unwrap();
        assert_eq!(
            set.path,
            if mode == ReadMode::Streamed {
                ReadPath::Streamed
            } else {
                ReadPath::Indexed
            }
        );
        assert!(set.damage.is_none());
        check(&set, "gyro", 1000, gyro);
        check(&set, "ocov", 1000, |_| -1.0);
        check(&set, "lcov", 1000, |_| -1.0);
        check(&set, "t_block", 1000, temp_block);
        check(&set, "t_case", 1000, temp_case);
        check(&set, "var_case", 1000, |_| 0.0);
        check(&set, "pd", 1000, pd);
        check(&set, "dither", 1000, dither);
        // An integer field comes out as f64.
        let (t, v) = columns(&set, "stamp_sec");
        assert_eq!(v[5], ((t[5]) / 1_000_000_000) as f64);
    }
}

#[test]
fn json_variants_all_read_the_same() {
    let specs = vec![
        SignalSpec {
            time_base: TimeBase::Field("timestamp".into()),
            ..SignalSpec::new("gyro", "/rlg/sample", "gyro_rate_rad_s")
        },
        SignalSpec::new("t_block", "/rlg/sample", "temp_block_c"),
        SignalSpec::new("t_case", "/rlg/sample", "temp_case_c"),
        SignalSpec::new("pd", "/rlg/sample", "pd_intensity_v"),
        SignalSpec::new("dither", "/rlg/sample", "dither_hz"),
    ];
    for (file, path) in [
        ("rlg_json.mcap", ReadPath::Indexed),
        ("rlg_json_lz4.mcap", ReadPath::Indexed),
        ("rlg_json_chunked_uncompressed.mcap", ReadPath::Indexed),
        ("rlg_json_unchunked.mcap", ReadPath::Streamed),
        ("rlg_json_no_summary.mcap", ReadPath::Streamed),
    ] {
        let set = read_signals(
            &fixture(&format!("rlg-fixtures/{file}")),
            &specs,
            &opts(ReadMode::Auto),
        )
        .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(set.path, path, "{file}");
        assert_eq!(
            set.fallback_reason.is_some(),
            path == ReadPath::Streamed,
            "{file}"
        );
        assert!(set.damage.is_none(), "{file}");
        check(&set, "gyro", 1000, gyro);
        check(&set, "t_block", 1000, temp_block);
        check(&set, "t_case", 1000, temp_case);
        check(&set, "pd", 1000, pd);
        check(&set, "dither", 1000, dither);
    }
    // Protobuf, with the message's own fixed64 time field as the time base.
    let mut specs = specs;
    specs[0].time_base = TimeBase::Field("t_ns".into());
    for mode in [ReadMode::Indexed, ReadMode::Streamed] {
        let set = read_signals(
            &fixture("rlg-fixtures/rlg_protobuf.mcap"),
            &specs,
            &opts(mode),
        )
        .unwrap();
        check(&set, "gyro", 1000, gyro);
        check(&set, "t_block", 1000, temp_block);
        check(&set, "t_case", 1000, temp_case);
        check(&set, "pd", 1000, pd);
        check(&set, "dither", 1000, dither);
    }
}

#[test]
fn truncated_file_reads_the_intact_prefix() {
    let path = fixture("rlg-fixtures/rlg_json_truncated.mcap");
    let specs = vec![SignalSpec::new("gyro", "/rlg/sample", "gyro_rate_rad_s")];
    let set = read_signals(&path, &specs, &ReadOptions::default()).unwrap();
    assert_eq!(set.path, ReadPath::Streamed);
    check(&set, "gyro", 570, gyro);
    let damage = set.damage.expect("damage reported");
    assert_eq!((damage.messages_read, damage.chunks_lost), (570, 1));
    assert!(damage.reason.contains("cut off"), "{}", damage.reason);
    let strict = ReadOptions {
        strict: true,
        ..ReadOptions::default()
    };
    match read_signals(&path, &specs, &strict) {
        Err(IngestError::Damaged { damage, .. }) => assert_eq!(damage.offset, 278),
        other => panic!("strict read of a cut file: {other:?}"),
    }
    assert!(matches!(
        read_signals(&path, &specs, &opts(ReadMode::Indexed)),
        Err(IngestError::IndexUnavailable { .. })
    ));
}

#[derive(Default)]
struct Count {
    n: u64,
    unknown_channel: u64,
    bytes: u64,
}

impl MessageSink for Count {
    fn message(
        &mut self,
        ch: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        self.n += 1;
        self.unknown_channel += u64::from(ch.is_none());
        self.bytes += m.data.len() as u64;
        Ok(())
    }
}

#[test]
fn crate_testdata() {
    for file in ["compressed.mcap", "uncompressed.mcap"] {
        let mut counts = Vec::new();
        for mode in [ReadMode::Indexed, ReadMode::Streamed] {
            let mut c = Count::default();
            let r = read_messages(
                &fixture(&format!("crate-testdata/{file}")),
                &opts(mode),
                &mut c,
            )
            .unwrap();
            assert!(r.damage.is_none());
            assert_eq!(r.chunks, 413);
            counts.push((c.n, c.bytes));
        }
        assert_eq!(counts[0], counts[1], "{file}");
        assert_eq!(counts[0].0, 826, "{file}");
    }
    // Indexed reading decompresses only the chunks that hold a wanted channel.
    struct Only(Count);
    impl MessageSink for Only {
        fn message(
            &mut self,
            ch: Option<&Arc<ChannelInfo>>,
            m: &RawMessage<'_>,
        ) -> Result<(), IngestError> {
            if ch.is_some_and(|c| c.topic == "/diagnostics") {
                self.0.message(ch, m)?;
            }
            Ok(())
        }
        fn wants(&self, channel: &ChannelInfo) -> bool {
            channel.topic == "/diagnostics"
        }
    }
    let mut only = Only(Count::default());
    let r = read_messages(
        &fixture("crate-testdata/compressed.mcap"),
        &opts(ReadMode::Indexed),
        &mut only,
    )
    .unwrap();
    assert_eq!(only.0.n, 52);
    assert!(
        r.chunks <= 52,
        "{} chunks decompressed for 52 messages",
        r.chunks
    );
    // Messages referencing a channel that no record defines are still delivered, raw.
    let mut c = Count::default();
    read_messages(
        &fixture("crate-testdata/zstd_chunk_with_padding.mcap"),
        &opts(ReadMode::Auto),
        &mut c,
    )
    .unwrap();
    assert_eq!((c.n, c.unknown_channel), (12, 12));
    // A chunk left open by a crash: damage, no panic.
    let mut c = Count::default();
    let r = read_messages(
        &fixture("crate-testdata/chunk_not_closed.mcap"),
        &ReadOptions::default(),
        &mut c,
    )
    .unwrap();
    assert_eq!(r.damage.map(|d| d.chunks_lost), Some(1));
    // ros1 is not decoded: a clear error when a signal asks for it.
    let err = read_signals(
        &fixture("crate-testdata/compressed.mcap"),
        &[SignalSpec::new("x", "/tf", "transforms")],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, IngestError::UnknownEncoding { .. }), "{err}");
    assert!(err.to_string().contains("ros1"), "{err}");
}

#[test]
fn selection_errors_name_topic_field_and_alternatives() {
    let path = fixture("rlg-fixtures/rlg_ros2_cdr.mcap");
    let read = |topic: &str, field: &str| {
        read_signals(
            &path,
            &[SignalSpec::new("s", topic, field)],
            &ReadOptions::default(),
        )
    };
    let err = read("/rlg/imu", "angular_velocity.q")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("field `angular_velocity.q` not found on topic /rlg/imu"),
        "{err}"
    );
    assert!(err.contains("angular_velocity.z"), "{err}");
    let err = read("/rlg/gyro", "data").unwrap_err().to_string();
    assert!(
        err.contains("topic `/rlg/gyro` not found") && err.contains("/rlg/imu"),
        "{err}"
    );
    let err = read("/rlg/imu", "header.frame_id").unwrap_err().to_string();
    assert!(err.contains("is a string, not a number"), "{err}");
    let err = read("/rlg/imu", "angular_velocity")
        .unwrap_err()
        .to_string();
    assert!(err.contains("geometry_msgs/Vector3"), "{err}");
    let err = read("/rlg/imu", "orientation_covariance")
        .unwrap_err()
        .to_string();
    assert!(err.contains("orientation_covariance[0]"), "{err}");
    let err = read_signals(
        &path,
        &[
            SignalSpec::new("a", "/rlg/imu", "angular_velocity.z"),
            SignalSpec::new("a", "/rlg/imu", "angular_velocity.x"),
        ],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, IngestError::InvalidSpec(_)));
    let json = fixture("rlg-fixtures/rlg_json.mcap");
    let err = read_signals(
        &json,
        &[SignalSpec::new("s", "/rlg/sample", "gyro")],
        &ReadOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("gyro_rate_rad_s"), "{err}");
    // Record length guard.
    let tight = ReadOptions {
        record_length_limit: 1000,
        mode: ReadMode::Streamed,
        ..ReadOptions::default()
    };
    let err = read_signals(
        &json,
        &[SignalSpec::new("s", "/rlg/sample", "dither_hz")],
        &tight,
    )
    .unwrap_err();
    assert!(matches!(err, IngestError::RecordTooLong { .. }), "{err}");
    // Not an MCAP file.
    let err = read_signals(&fixture("README.md"), &[], &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, IngestError::BadMagic { .. }), "{err}");
}

#[test]
fn time_window_prunes_and_filters() {
    let path = fixture("rlg-fixtures/rlg_json.mcap");
    for mode in [ReadMode::Indexed, ReadMode::Streamed] {
        let o = ReadOptions {
            start_ns: Some(T0 + 100 * DT),
            end_ns: Some(T0 + 200 * DT),
            ..opts(mode)
        };
        let set = read_signals(
            &path,
            &[SignalSpec::new("g", "/rlg/sample", "gyro_rate_rad_s")],
            &o,
        )
        .unwrap();
        let (t, v) = columns(&set, "g");
        assert_eq!(t.len(), 100);
        assert_eq!(t[0], T0 + 100 * DT);
        assert!((v[0] - gyro(100)).abs() < 1e-12);
    }
}

#[test]
fn inspect_reports_channels_and_fields() {
    let r = inspect(
        &fixture("rlg-fixtures/rlg_ros2_cdr.mcap"),
        &InspectOptions::default(),
    )
    .unwrap();
    assert_eq!(
        (r.messages, r.chunks, r.has_summary, r.compression.as_str()),
        (5000, 1, true, "zstd")
    );
    assert_eq!(r.channels.len(), 5);
    let imu = r.channels.iter().find(|c| c.topic == "/rlg/imu").unwrap();
    assert_eq!(imu.schema_name, "sensor_msgs/msg/Imu");
    assert_eq!(imu.message_count, 1000);
    assert_eq!(imu.start_ns, Some(T0 as u64));
    assert!((imu.rate_hz.unwrap() - 100.0).abs() < 1e-9);
    assert!(imu.fields.iter().any(|f| f == "angular_velocity.z"));
    let v = serde_json::to_value(&r).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        [
            "channels",
            "chunks",
            "compression",
            "damage",
            "file",
            "has_summary",
            "messages"
        ]
    );
    let ch: Vec<&str> = v["channels"][0]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        ch,
        [
            "end_ns",
            "fields",
            "message_count",
            "message_encoding",
            "rate_hz",
            "schema_encoding",
            "schema_name",
            "start_ns",
            "topic"
        ]
    );
    let cut = inspect(
        &fixture("rlg-fixtures/rlg_json_truncated.mcap"),
        &InspectOptions::default(),
    )
    .unwrap();
    assert_eq!(cut.messages, 570);
    assert!(cut.damage.is_some());
}

/// The first message of each channel of a file, with its channel.
#[derive(Default)]
struct FirstOf(Vec<(Arc<ChannelInfo>, Vec<u8>)>);

impl MessageSink for FirstOf {
    fn message(
        &mut self,
        ch: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        if let Some(ch) = ch {
            if !self.0.iter().any(|(c, _)| c.id == ch.id) {
                self.0.push((ch.clone(), m.data.to_vec()));
            }
        }
        Ok(())
    }
}

#[test]
fn decoders_survive_mangled_messages() {
    let registry = driftfuse_mcap::decode::DecoderRegistry::builtin();
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for file in ["rlg_ros2_cdr.mcap", "rlg_json.mcap", "rlg_protobuf.mcap"] {
        let mut first = FirstOf::default();
        read_messages(
            &fixture(&format!("rlg-fixtures/{file}")),
            &ReadOptions::default(),
            &mut first,
        )
        .unwrap();
        for (ch, data) in &first.0 {
            let dec = registry
                .decoder_for(ch)
                .expect("decoder")
                .expect("schema parses");
            let fields = dec.numeric_fields(Some(data)).unwrap();
            let mut ex = dec.compile(&fields).unwrap();
            let mut out = vec![driftfuse_mcap::decode::Num::F64(0.0); fields.len()];
            ex.extract(data, &mut out).unwrap();
            for round in 0..3000 {
                let mut bad = data.clone();
                match round % 3 {
                    0 => bad.truncate((next() as usize) % (data.len() + 1)),
                    1 => {
                        let i = (next() as usize) % data.len();
                        bad[i] ^= (next() as u8) | 1;
                    }
                    _ => bad.iter_mut().for_each(|b| *b = next() as u8),
                }
                // Any outcome but a panic: an error, or numbers.
                let _ = ex.extract(&bad, &mut out);
                let _ = dec.numeric_fields(Some(&bad));
            }
        }
    }
}
