//! The upstream MCAP conformance suite (tests/data/mcap/data): every file read streamed, automatic
//! and (where the summary allows) indexed yields exactly the messages its `.json` lists.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use driftfuse_mcap::{
    read_messages, ChannelInfo, IngestError, MessageSink, RawMessage, ReadMode, ReadOptions,
    ReadPath,
};
use serde_json::Value;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/mcap/data");

#[derive(Debug, Clone, PartialEq, Eq)]
struct Msg {
    channel_id: u16,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

#[derive(Default)]
struct Collect(Vec<Msg>);

impl MessageSink for Collect {
    fn message(
        &mut self,
        _: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        self.0.push(Msg {
            channel_id: m.channel_id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.to_vec(),
        });
        Ok(())
    }
}

fn num(v: &Value) -> u64 {
    v.as_str()
        .and_then(|s| s.parse().ok())
        .expect("decimal string")
}

fn expected(json: &Path) -> (Vec<Msg>, Vec<String>) {
    let v: Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
    let mut out = Vec::new();
    for rec in v["records"].as_array().unwrap() {
        if rec["type"] != "Message" {
            continue;
        }
        let mut m = Msg {
            channel_id: 0,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
            data: Vec::new(),
        };
        for pair in rec["fields"].as_array().unwrap() {
            let (k, val) = (pair[0].as_str().unwrap(), &pair[1]);
            match k {
                "channel_id" => m.channel_id = num(val) as u16,
                "sequence" => m.sequence = num(val) as u32,
                "log_time" => m.log_time = num(val),
                "publish_time" => m.publish_time = num(val),
                "data" => {
                    m.data = val
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|b| num(b) as u8)
                        .collect()
                }
                _ => {}
            }
        }
        out.push(m);
    }
    let features = v["meta"]["variant"]["features"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|f| f.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    (out, features)
}

fn files() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in std::fs::read_dir(DATA).unwrap() {
        for f in std::fs::read_dir(dir.unwrap().path()).unwrap() {
            let p = f.unwrap().path();
            if p.extension().is_some_and(|e| e == "mcap") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

fn read(path: &Path, mode: ReadMode) -> Result<(Vec<Msg>, ReadPath), IngestError> {
    let mut sink = Collect::default();
    let opts = ReadOptions {
        mode,
        strict: true,
        verify_crc: true,
        ..ReadOptions::default()
    };
    let report = read_messages(path, &opts, &mut sink)?;
    Ok((sink.0, report.path))
}

#[test]
fn every_conformance_file_reads_exactly() {
    let files = files();
    assert_eq!(files.len(), 416, "the suite has 416 inputs");
    let (mut indexed_ok, mut indexed_required, mut auto_indexed) = (0, 0, 0);
    for path in &files {
        let (want, features) = expected(&path.with_extension("json"));
        let mut by_time = want.clone();
        by_time.sort_by_key(|m| m.log_time); // stable: ties keep file order
        let name = path.display();

        let (got, p) =
            read(path, ReadMode::Streamed).unwrap_or_else(|e| panic!("{name}: streamed: {e}"));
        assert_eq!(p, ReadPath::Streamed);
        assert_eq!(got, want, "{name}: streamed");

        let (got, p) = read(path, ReadMode::Auto).unwrap_or_else(|e| panic!("{name}: auto: {e}"));
        match p {
            ReadPath::Indexed => {
                auto_indexed += 1;
                assert_eq!(got, by_time, "{name}: auto (indexed)");
            }
            ReadPath::Streamed => assert_eq!(got, want, "{name}: auto (streamed)"),
        }

        let has = |f: &str| features.iter().any(|x| x == f);
        let required = !want.is_empty() && has("ch") && has("chx") && has("rch") && has("rsh");
        match read(path, ReadMode::Indexed) {
            Ok((got, p)) => {
                assert_eq!(p, ReadPath::Indexed);
                assert_eq!(got, by_time, "{name}: indexed");
                indexed_ok += 1;
            }
            Err(IngestError::IndexUnavailable { .. }) => {
                assert!(!required, "{name}: indexed reading refused");
            }
            Err(e) => panic!("{name}: indexed: {e}"),
        }
        indexed_required += usize::from(required);
    }
    assert_eq!(
        indexed_required, 32,
        "upstream's indexed runner takes 32 variants"
    );
    assert!(indexed_ok >= indexed_required, "{indexed_ok} indexed reads");
    assert_eq!(auto_indexed, indexed_ok);
    eprintln!(
        "indexed reads: {indexed_ok} of {} files ({indexed_required} required)",
        files.len()
    );
}
