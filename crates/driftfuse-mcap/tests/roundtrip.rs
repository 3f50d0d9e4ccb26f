//! What `write` produces, `read_signals` reads back: ROS 2 Temperature via the CDR writer, every
//! chunk compression, indexed and streamed.

use std::collections::BTreeMap;

use driftfuse_mcap::write::{
    CdrWriter, ChunkCompression, McapFileWriter, SchemaDef, WriterOptions,
};
use driftfuse_mcap::{read_signals, ReadMode, ReadOptions, ReadPath, SignalSpec, TimeBase};

const TEMPERATURE: &str = "std_msgs/Header header\nfloat64 temperature\nfloat64 variance\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

#[test]
fn written_temperature_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
        ChunkCompression::None,
    ] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        let options = WriterOptions {
            compression,
            chunk_size_bytes: 4096,
            profile: "ros2".into(),
            ..WriterOptions::default()
        };
        let mut w = McapFileWriter::create(&path, &options).unwrap();
        let schema = SchemaDef {
            name: "sensor_msgs/msg/Temperature",
            encoding: "ros2msg",
            data: TEMPERATURE.as_bytes(),
        };
        let ch = w
            .add_channel("/t", "cdr", Some(schema), &BTreeMap::new())
            .unwrap();
        let mut cdr = CdrWriter::new();
        for i in 0..2000u64 {
            let stamp = 5_000_000_000 + i * 100_000_000;
            cdr.start()
                .header(stamp, "chamber")
                .f64(20.0 + i as f64 * 0.25)
                .f64(0.01);
            // log time lags the stamp by 3 ms, as a recorder would.
            w.write(ch, stamp + 3_000_000, stamp, cdr.as_bytes())
                .unwrap();
        }
        w.finish().unwrap();
        for mode in [ReadMode::Indexed, ReadMode::Streamed] {
            let spec = SignalSpec {
                time_base: TimeBase::Field("header.stamp".into()),
                ..SignalSpec::new("t", "/t", "temperature")
            };
            let set = read_signals(
                &path,
                &[spec],
                &ReadOptions {
                    mode,
                    verify_crc: true,
                    ..ReadOptions::default()
                },
            )
            .unwrap_or_else(|e| panic!("{compression:?} {mode:?}: {e}"));
            assert_eq!(
                set.path,
                if mode == ReadMode::Indexed {
                    ReadPath::Indexed
                } else {
                    ReadPath::Streamed
                }
            );
            let s = &set.signals[0];
            let t: Vec<i64> = s
                .frame
                .column("t_ns")
                .unwrap()
                .i64()
                .unwrap()
                .into_no_null_iter()
                .collect();
            let v: Vec<f64> = s
                .frame
                .column("value")
                .unwrap()
                .f64()
                .unwrap()
                .into_no_null_iter()
                .collect();
            assert_eq!(t.len(), 2000);
            assert_eq!(t[7], 5_000_000_000 + 7 * 100_000_000);
            assert_eq!(v[1999], 20.0 + 1999.0 * 0.25);
        }
    }
}
