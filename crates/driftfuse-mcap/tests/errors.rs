//! Bad input gets a clear error (or a damage report), never a panic: schema/data mismatch, bad
//! JSON, unknown compression, CRC mismatch, forced indexed reading without an index.

use std::path::Path;

use driftfuse_mcap::{read_signals, IngestError, ReadMode, ReadOptions, SignalSpec};

/// A one-channel file; `compression` for its chunks.
fn write(
    path: &Path,
    schema: (&str, &str, &[u8]),
    encoding: &str,
    messages: &[Vec<u8>],
    compression: Option<mcap::Compression>,
) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .compression_threads(0)
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let s = w.add_schema(schema.0, schema.1, schema.2).unwrap();
    let c = w
        .add_channel(s, "/x", encoding, &Default::default())
        .unwrap();
    for (i, data) in messages.iter().enumerate() {
        let h = mcap::records::MessageHeader {
            channel_id: c,
            sequence: i as u32,
            log_time: 10 + i as u64,
            publish_time: 10 + i as u64,
        };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
}

fn cdr_f64(v: f64) -> Vec<u8> {
    let mut m = vec![0, 1, 0, 0];
    m.extend_from_slice(&v.to_le_bytes());
    m
}

#[test]
fn schema_that_does_not_match_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.mcap");
    write(
        &p,
        ("t/msg/Two", "ros2msg", b"float64 a\nfloat64 b\n"),
        "cdr",
        &[cdr_f64(1.0)],
        Some(mcap::Compression::Zstd),
    );
    let err = read_signals(
        &p,
        &[SignalSpec::new("b", "/x", "b")],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, IngestError::Decode { sequence: 0, .. }),
        "{err}"
    );
    let text = err.to_string();
    assert!(
        text.contains("/x") && text.contains("t/msg/Two") && text.contains("at byte"),
        "{text}"
    );
    // The field before the end still reads.
    let set = read_signals(
        &p,
        &[SignalSpec::new("a", "/x", "a")],
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(set.signals[0].frame.height(), 1);
}

#[test]
fn json_that_is_not_json_and_integer_fields() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("j.mcap");
    let msgs = vec![
        br#"{"count": 4294967295, "t": 3}"#.to_vec(),
        br#"{"count": 7, "t": 1}"#.to_vec(),
        br#"{"count": 9, "t": 1}"#.to_vec(),
    ];
    write(&p, ("c", "jsonschema", b""), "json", &msgs, None);
    let spec = SignalSpec {
        time_base: driftfuse_mcap::TimeBase::Field("t".into()),
        ..SignalSpec::new("c", "/x", "count")
    };
    let set = read_signals(&p, &[spec], &ReadOptions::default()).unwrap();
    let s = &set.signals[0];
    let v: Vec<f64> = s
        .frame
        .column("value")
        .unwrap()
        .f64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    let t: Vec<i64> = s
        .frame
        .column("t_ns")
        .unwrap()
        .i64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    // Sorted by time, stable for the tie; counted, not dropped.
    assert_eq!(t, [1, 1, 3]);
    assert_eq!(v, [7.0, 9.0, 4294967295.0]);
    assert_eq!((s.stats.out_of_order, s.stats.duplicate_timestamps), (1, 1));

    let bad = dir.path().join("bad.mcap");
    write(
        &bad,
        ("c", "jsonschema", b""),
        "json",
        &[b"{\"count\": ".to_vec()],
        None,
    );
    let err = read_signals(
        &bad,
        &[SignalSpec::new("c", "/x", "count")],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("not valid JSON"), "{err}");

    let unknown = dir.path().join("u.mcap");
    write(
        &unknown,
        ("c", "flatbuffer", b"x"),
        "flatbuffer",
        &[b"x".to_vec()],
        None,
    );
    let err = read_signals(
        &unknown,
        &[SignalSpec::new("c", "/x", "count")],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, IngestError::UnknownEncoding { .. }), "{err}");
    assert!(err.to_string().contains("cdr+ros2msg"), "{err}");
}

#[test]
fn unknown_compression_and_crc_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("z.mcap");
    let msgs: Vec<Vec<u8>> = (0..50).map(|i| cdr_f64(f64::from(i))).collect();
    write(
        &p,
        ("std_msgs/msg/Float64", "ros2msg", b"float64 data\n"),
        "cdr",
        &msgs,
        Some(mcap::Compression::Zstd),
    );
    let bytes = std::fs::read(&p).unwrap();
    let spec = [SignalSpec::new("d", "/x", "data")];

    // Rename the chunk's compression: a clear error naming the chunk.
    let at = bytes.windows(4).position(|w| w == b"zstd").unwrap();
    let mut renamed = bytes.clone();
    renamed[at + 3] = b'x';
    let q = dir.path().join("renamed.mcap");
    std::fs::write(&q, &renamed).unwrap();
    let err = read_signals(&q, &spec, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(err, IngestError::UnknownCompression { ref compression, .. } if compression == "zstx"),
        "{err}"
    );

    // Corrupt the stored CRC: with verify_crc the chunk is skipped and reported; strict fails.
    let chunk = bytes.iter().position(|&b| b == 0x06).unwrap();
    let mut flipped = bytes.clone();
    flipped[chunk + 9 + 24] ^= 0xff; // uncompressed_crc follows start, end, uncompressed_size
    let q = dir.path().join("crc.mcap");
    std::fs::write(&q, &flipped).unwrap();
    let verify = ReadOptions {
        verify_crc: true,
        mode: ReadMode::Streamed,
        ..ReadOptions::default()
    };
    // Streamed, the channel record was in the lost chunk: the error says so.
    let err = read_signals(&q, &spec, &verify).unwrap_err().to_string();
    assert!(
        err.contains("CRC mismatch") && err.contains("lost part"),
        "{err}"
    );
    // Indexed, the summary knows the channel: no rows, and the damage is reported.
    let auto = ReadOptions {
        mode: ReadMode::Auto,
        ..verify.clone()
    };
    let set = read_signals(&q, &spec, &auto).unwrap();
    let damage = set.damage.expect("damage");
    assert!(
        damage.reason.contains("CRC mismatch") && damage.chunks_lost == 1,
        "{damage:?}"
    );
    assert_eq!(damage.messages_lost, Some(50));
    assert_eq!(set.signals[0].frame.height(), 0);
    let strict = ReadOptions {
        strict: true,
        ..verify
    };
    assert!(matches!(
        read_signals(&q, &spec, &strict),
        Err(IngestError::Damaged { .. })
    ));
    // Without verification the (intact) data reads.
    let set = read_signals(&q, &spec, &ReadOptions::default()).unwrap();
    assert_eq!(set.signals[0].frame.height(), 50);
}
