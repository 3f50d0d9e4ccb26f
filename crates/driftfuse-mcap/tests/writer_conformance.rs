//! The writer's files, read by the mcap crate's own readers: every CRC (chunks, data section,
//! summary, attachments) checked, the summary's statistics and indexes against what was written,
//! each message found again through its chunk's message index, and the same messages as
//! `mcap::Writer` gives for the same calls. Also: the same calls give the same bytes, and a
//! refused record leaves the writer usable.

use std::collections::BTreeMap;
use std::io::Read;

use driftfuse_mcap::write::{
    ChunkCompression, McapFileWriter, SchemaDef, WriteError, WriterOptions,
};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// One message as both writers are given it.
#[derive(Debug, Clone, PartialEq)]
struct Msg {
    topic: String,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

const SCHEMA_A: &[u8] = b"float64 data\n";
const SCHEMA_B: &[u8] = b"{\"type\":\"object\"}";

fn units(u: &str) -> BTreeMap<String, String> {
    BTreeMap::from([("unit".to_string(), u.to_string())])
}

/// Messages on three channels, interleaved, log times not monotonic, sizes varying.
fn messages(n: u64) -> Vec<Msg> {
    let topics = ["/a", "/b", "/raw"];
    (0..n)
        .map(|i| {
            let topic = topics[(i % 3) as usize].to_string();
            let jitter = if i % 7 == 3 { 0 } else { 500 };
            Msg {
                topic,
                sequence: (i / 3) as u32,
                log_time: 1_000_000 + i * 1000 + jitter,
                publish_time: 1_000_000 + i * 1000,
                data: (0..(i % 41) as u8)
                    .map(|k| k.wrapping_mul(i as u8))
                    .collect(),
            }
        })
        .collect()
}

/// Writes `msgs` with this crate's writer: two schemas (one content registered twice under its
/// own ids), a schemaless channel, a metadata record before and after, one attachment.
fn write_ours(path: &std::path::Path, compression: ChunkCompression, msgs: &[Msg]) {
    let options = WriterOptions {
        compression,
        chunk_size_bytes: 2048,
        profile: "ros2".into(),
        ..WriterOptions::default()
    };
    let mut w = McapFileWriter::create(path, &options).unwrap();
    let a = SchemaDef {
        name: "std_msgs/msg/Float64",
        encoding: "ros2msg",
        data: SCHEMA_A,
    };
    let b = SchemaDef {
        name: "driftfuse/B",
        encoding: "jsonschema",
        data: SCHEMA_B,
    };
    w.write_metadata("before", &units("x")).unwrap();
    assert_eq!(w.add_schema_with_id(7, a).unwrap(), 7);
    assert_eq!(w.add_schema_with_id(9, a).unwrap(), 9);
    let ca = w
        .add_channel_with_id(4, 7, "/a", "cdr", &units("degC"))
        .unwrap();
    let cb = w.add_channel("/b", "json", Some(b), &units("V")).unwrap();
    let craw = w.add_channel("/raw", "", None, &BTreeMap::new()).unwrap();
    let ids = BTreeMap::from([("/a", ca), ("/b", cb), ("/raw", craw)]);
    for (i, m) in msgs.iter().enumerate() {
        if i == msgs.len() / 2 {
            w.write_attachment(5, 6, "spec.toml", "application/toml", b"seed = 3\n")
                .unwrap();
        }
        w.write_with_sequence(
            ids[m.topic.as_str()],
            m.sequence,
            m.log_time,
            m.publish_time,
            &m.data,
        )
        .unwrap();
    }
    w.write_metadata("after", &units("y")).unwrap();
    assert_eq!(w.finish().unwrap().message_count, msgs.len() as u64);
}

/// The same messages through `mcap::Writer`.
fn write_theirs(msgs: &[Msg]) -> Vec<u8> {
    let mut cursor = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .compression_threads(0)
        .create(&mut cursor)
        .unwrap();
    let a = w
        .add_schema("std_msgs/msg/Float64", "ros2msg", SCHEMA_A)
        .unwrap();
    let b = w.add_schema("driftfuse/B", "jsonschema", SCHEMA_B).unwrap();
    let ca = w.add_channel(a, "/a", "cdr", &units("degC")).unwrap();
    let cb = w.add_channel(b, "/b", "json", &units("V")).unwrap();
    let craw = w.add_channel(0, "/raw", "", &BTreeMap::new()).unwrap();
    let ids = BTreeMap::from([("/a", ca), ("/b", cb), ("/raw", craw)]);
    for m in msgs {
        let header = mcap::records::MessageHeader {
            channel_id: ids[m.topic.as_str()],
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    cursor.into_inner()
}

/// Every record of the file through mcap's linear reader with all CRC checks on.
fn validate_linearly(bytes: &[u8]) -> Vec<u8> {
    try_linearly(bytes).unwrap()
}

fn try_linearly(bytes: &[u8]) -> Result<Vec<u8>, mcap::McapError> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut cursor = std::io::Cursor::new(bytes);
    let mut opcodes = Vec::new();
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(n) => {
                let got = cursor.read(reader.insert(n))?;
                reader.notify_read(got);
            }
            LinearReadEvent::Record { data, opcode } => {
                mcap::parse_record(opcode, data)?;
                opcodes.push(opcode);
            }
        }
    }
    Ok(opcodes)
}

fn streamed(bytes: &[u8]) -> Vec<Msg> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            Msg {
                topic: m.channel.topic.clone(),
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
                data: m.data.to_vec(),
            }
        })
        .collect()
}

#[test]
fn every_compression_reads_back_through_the_mcap_crate() {
    let dir = tempfile::tempdir().unwrap();
    let msgs = messages(3000);
    let theirs = streamed(&write_theirs(&msgs));
    assert_eq!(theirs, msgs);
    for compression in [
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
        ChunkCompression::None,
    ] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        write_ours(&path, compression, &msgs);
        let bytes = std::fs::read(&path).unwrap();
        let opcodes = validate_linearly(&bytes);
        assert!(
            opcodes.contains(&mcap::records::op::ATTACHMENT),
            "{compression:?}"
        );
        assert_eq!(streamed(&bytes), msgs, "{compression:?}");
        check_summary(&bytes, &msgs);
    }
}

/// The summary: statistics, schemas and channels, and every message found through its chunk's
/// message index; the attachment and metadata through their indexes.
fn check_summary(bytes: &[u8], msgs: &[Msg]) {
    let s = mcap::Summary::read(bytes).unwrap().unwrap();
    let stats = s.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, msgs.len() as u64);
    assert_eq!(stats.schema_count, 3);
    assert_eq!(stats.channel_count, 3);
    assert_eq!((stats.attachment_count, stats.metadata_count), (1, 2));
    assert_eq!(stats.chunk_count as usize, s.chunk_indexes.len());
    assert!(s.chunk_indexes.len() > 10);
    assert_eq!(
        stats.message_start_time,
        msgs.iter().map(|m| m.log_time).min().unwrap()
    );
    assert_eq!(
        stats.message_end_time,
        msgs.iter().map(|m| m.log_time).max().unwrap()
    );
    assert_eq!(
        stats.channel_message_counts.values().sum::<u64>(),
        msgs.len() as u64
    );
    assert_eq!(s.schemas[&9].data.as_ref(), SCHEMA_A);
    assert_eq!(s.channels[&4].schema.as_ref().unwrap().id, 7);
    assert_eq!(s.channels[&4].metadata, units("degC"));
    let mut found = Vec::new();
    for ix in &s.chunk_indexes {
        for (channel, entries) in s.read_message_indexes(bytes, ix).unwrap() {
            for e in entries {
                let m = s.seek_message(bytes, ix, &e).unwrap();
                assert_eq!(m.channel.topic, channel.topic);
                assert_eq!(m.log_time, e.log_time);
                found.push((m.log_time, m.sequence, m.channel.topic.clone()));
            }
        }
    }
    let mut want: Vec<_> = msgs
        .iter()
        .map(|m| (m.log_time, m.sequence, m.topic.clone()))
        .collect();
    found.sort();
    want.sort();
    assert_eq!(found, want);
    let att = mcap::read::attachment(bytes, &s.attachment_indexes[0]).unwrap();
    assert_eq!(
        (att.name.as_str(), att.data.as_ref()),
        ("spec.toml", &b"seed = 3\n"[..])
    );
    let names: Vec<_> = s.metadata_indexes.iter().map(|i| i.name.clone()).collect();
    assert_eq!(names, ["before", "after"]);
    let after = mcap::read::metadata(bytes, &s.metadata_indexes[1]).unwrap();
    assert_eq!(after.metadata, units("y"));
}

#[test]
fn the_crcs_are_real_a_flipped_byte_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    let msgs = messages(300);
    write_ours(&path, ChunkCompression::None, &msgs);
    let bytes = std::fs::read(&path).unwrap();
    let s = mcap::Summary::read(&bytes).unwrap().unwrap();
    // A byte inside the first chunk's records (the chunk CRC), then one inside the summary
    // section (the summary CRC); a CRC written as 0 would skip either check.
    let ix = &s.chunk_indexes[0];
    let in_chunk = (ix.compressed_data_offset().unwrap() + ix.compressed_size / 2) as usize;
    let footer = mcap::read::footer(&bytes).unwrap();
    let in_summary = (footer.summary_start + 20) as usize;
    let end = footer.summary_start as usize - 13;
    assert_eq!(bytes[end], mcap::records::op::DATA_END);
    let data_crc = u32::from_le_bytes(bytes[end + 9..end + 13].try_into().unwrap());
    assert_ne!(data_crc, 0, "the data section CRC is written");
    assert_eq!(data_crc, crc32fast::hash(&bytes[..end]));
    for at in [in_chunk, in_summary] {
        let mut bad = bytes.clone();
        bad[at] ^= 0x20;
        assert!(try_linearly(&bad).is_err(), "a flip at {at} went unnoticed");
    }
}

#[test]
fn the_same_calls_write_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let msgs = messages(500);
    let (p, q) = (dir.path().join("p.mcap"), dir.path().join("q.mcap"));
    write_ours(&p, ChunkCompression::Zstd, &msgs);
    write_ours(&q, ChunkCompression::Zstd, &msgs);
    assert_eq!(std::fs::read(p).unwrap(), std::fs::read(q).unwrap());
}

#[test]
fn an_empty_file_is_valid() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.mcap");
    McapFileWriter::create(&path, &WriterOptions::default())
        .unwrap()
        .finish()
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    validate_linearly(&bytes);
    let s = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(s.stats.unwrap().message_count, 0);
    assert!(streamed(&bytes).is_empty());
}

#[test]
fn refused_records_say_why_and_leave_the_writer_usable() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let mut w = McapFileWriter::create(&path, &WriterOptions::default()).unwrap();
    let a = SchemaDef {
        name: "a",
        encoding: "ros2msg",
        data: SCHEMA_A,
    };
    let b = SchemaDef {
        data: SCHEMA_B,
        ..a
    };
    let e = w.add_schema_with_id(0, a).unwrap_err();
    assert!(matches!(e, WriteError::Refused { .. }), "{e}");
    w.add_schema_with_id(2, a).unwrap();
    let e = w.add_schema_with_id(2, b).unwrap_err();
    assert!(
        e.to_string().contains("schema id 2 is already registered"),
        "{e}"
    );
    let e = w
        .add_channel_with_id(1, 5, "/x", "cdr", &BTreeMap::new())
        .unwrap_err();
    assert!(
        e.to_string().contains("schema id 5 is not registered"),
        "{e}"
    );
    let ch = w
        .add_channel_with_id(1, 2, "/x", "cdr", &BTreeMap::new())
        .unwrap();
    w.write(ch, 10, 10, b"ok").unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    validate_linearly(&bytes);
    assert_eq!(streamed(&bytes).len(), 1);
}
