//! Property test: any truncation of a valid MCAP reads, streamed, as a prefix of its messages.
//!
//! A log cut off by a crash or a full disk must give back the messages before the cut, in order
//! and byte for byte, with the damage reported as data: never a panic, never an error or a gap
//! that loses complete chunks before the cut.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use driftfuse_mcap::write::{ChunkCompression, McapFileWriter, SchemaDef, WriterOptions};
use driftfuse_mcap::{
    read_messages, ChannelInfo, IngestError, MessageSink, RawMessage, ReadMode, ReadOptions,
};
use proptest::prelude::*;
// A fixed seed: CI runs the same cases every time (a property that fails, fails reproducibly).
use proptest::test_runner::RngSeed;

#[derive(Debug, Clone, PartialEq, Eq)]
struct Msg {
    topic: String,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

#[derive(Default)]
struct Collect {
    msgs: Vec<Msg>,
    /// Offset of the top-level record (chunk) each message came from.
    offsets: Vec<u64>,
}

impl MessageSink for Collect {
    fn message(
        &mut self,
        channel: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        self.msgs.push(Msg {
            topic: channel.map_or_else(String::new, |c| c.topic.clone()),
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.to_vec(),
        });
        self.offsets.push(m.record_offset);
        Ok(())
    }
}

fn streamed() -> ReadOptions {
    ReadOptions {
        mode: ReadMode::Streamed,
        ..ReadOptions::default()
    }
}

fn read(path: &Path) -> Result<Collect, IngestError> {
    let mut sink = Collect::default();
    read_messages(path, &streamed(), &mut sink)?;
    Ok(sink)
}

/// Messages: (channel index, payload).
type Plan = Vec<(usize, Vec<u8>)>;

fn write_file(path: &Path, compression: ChunkCompression, chunk: u64, plan: &Plan) {
    let options = WriterOptions {
        compression,
        chunk_size_bytes: chunk,
        ..WriterOptions::default()
    };
    let mut w = McapFileWriter::create(path, &options).expect("create");
    let schema = SchemaDef {
        name: "blob",
        encoding: "jsonschema",
        data: br#"{"type":"object"}"#,
    };
    let channels: Vec<_> = ["/gyro", "/temp", "/intensity"]
        .iter()
        .map(|t| {
            w.add_channel(t, "json", Some(schema), &BTreeMap::new())
                .expect("channel")
        })
        .collect();
    for (i, (c, data)) in plan.iter().enumerate() {
        let t = 1_000 + i as u64 * 100;
        w.write(channels[*c], t, t + 1, data).expect("write");
    }
    w.finish().expect("finish");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, rng_seed: RngSeed::Fixed(0x5eed_d1f7), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn truncation_reads_a_prefix(
        plan in prop::collection::vec((0usize..3, prop::collection::vec(any::<u8>(), 0..64)), 1..120),
        compression in prop::sample::select(vec![ChunkCompression::None, ChunkCompression::Zstd, ChunkCompression::Lz4]),
        chunk in 64u64..2048,
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 8),
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let full_path = dir.path().join("full.mcap");
        write_file(&full_path, compression, chunk, &plan);
        let bytes = std::fs::read(&full_path).expect("read back");
        let full = read(&full_path).expect("full file reads");
        prop_assert_eq!(full.msgs.len(), plan.len());
        // Distinct chunk offsets in file order: chunk i ends at or before chunk i + 1 starts.
        let mut chunk_starts: Vec<u64> = full.offsets.clone();
        chunk_starts.dedup();
        let cut_path = dir.path().join("cut.mcap");
        for cut in cuts {
            let len = cut.index(bytes.len());
            std::fs::write(&cut_path, &bytes[..len]).expect("write cut");
            // Messages of a chunk followed by another chunk starting before the cut are complete.
            let must: usize = full
                .offsets
                .iter()
                .filter(|&&o| chunk_starts.iter().any(|&s| s > o && s <= len as u64))
                .count();
            match read(&cut_path) {
                Ok(got) => {
                    let k = got.msgs.len();
                    prop_assert!(k <= full.msgs.len());
                    prop_assert_eq!(&got.msgs[..], &full.msgs[..k], "cut at {} of {}", len, bytes.len());
                    prop_assert!(k >= must, "cut at {}: read {} messages, {} were complete before it", len, k, must);
                }
                Err(e) => prop_assert!(must == 0, "cut at {}: error {} loses {} messages", len, e, must),
            }
        }
    }
}
