//! Crafted files a writer would not produce, built byte by byte: messages outside chunks beside an
//! indexed chunk, a chunk listed twice, a summary claiming absurd counts and sizes, CDR schemas
//! with huge fixed arrays and exponential field listings, bounded sequences overrun.

use std::path::Path;
use std::sync::Arc;

use driftfuse_mcap::{
    inspect, read_messages, read_signals, ChannelInfo, IngestError, InspectOptions, MessageSink,
    RawMessage, ReadMode, ReadOptions, ReadPath, SignalSpec, EXPECT_MAX,
};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SEC: u64 = 1_000_000_000;

fn s(x: &[u8]) -> Vec<u8> {
    let mut v = (x.len() as u32).to_le_bytes().to_vec();
    v.extend_from_slice(x);
    v
}

fn rec(op: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![op];
    v.extend_from_slice(&(body.len() as u64).to_le_bytes());
    v.extend_from_slice(body);
    v
}

fn cat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

fn header() -> Vec<u8> {
    rec(1, &cat(&[&s(b""), &s(b"x")]))
}

fn schema(name: &str, encoding: &str, data: &[u8]) -> Vec<u8> {
    rec(
        3,
        &cat(&[
            &1u16.to_le_bytes(),
            &s(name.as_bytes()),
            &s(encoding.as_bytes()),
            &s(data),
        ]),
    )
}

fn channel(topic: &str, encoding: &str) -> Vec<u8> {
    rec(
        4,
        &cat(&[
            &1u16.to_le_bytes(),
            &1u16.to_le_bytes(),
            &s(topic.as_bytes()),
            &s(encoding.as_bytes()),
            &0u32.to_le_bytes(),
        ]),
    )
}

fn message(seq: u32, t: u64, data: &[u8]) -> Vec<u8> {
    rec(
        5,
        &cat(&[
            &1u16.to_le_bytes(),
            &seq.to_le_bytes(),
            &t.to_le_bytes(),
            &t.to_le_bytes(),
            data,
        ]),
    )
}

fn json(v: u64) -> Vec<u8> {
    format!("{{\"v\":{v}}}").into_bytes()
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    /// One indexed chunk of 20 messages.
    Plain,
    /// 20 messages outside chunks, then the indexed chunk of 20.
    Mixed,
    /// The chunk listed twice in the chunk indexes.
    Dup,
    /// 3000 chunk indexes claiming 1 GiB each, statistics claiming 1e15 messages.
    Bomb,
}

/// The reviewer's `mk.py`, in Rust.
fn indexed_file(mode: Mode) -> Vec<u8> {
    const N: u64 = 20;
    let mut out = MAGIC.to_vec();
    out.extend(header());
    out.extend(schema("S", "jsonschema", b"{}"));
    out.extend(channel("/a", "json"));
    let top = mode == Mode::Mixed;
    if top {
        for i in 0..N {
            out.extend(message(i as u32, i * SEC, &json(i)));
        }
    }
    let first = if top { N } else { 0 };
    let t0 = first * SEC;
    let t1 = t0 + (N - 1) * SEC;
    let mut inner = Vec::new();
    let mut entries = Vec::new();
    for i in 0..N {
        entries.extend(cat(&[
            &(t0 + i * SEC).to_le_bytes(),
            &(inner.len() as u64).to_le_bytes(),
        ]));
        inner.extend(message((first + i) as u32, t0 + i * SEC, &json(i)));
    }
    let chunk_offset = out.len() as u64;
    let chunk = rec(
        6,
        &cat(&[
            &t0.to_le_bytes(),
            &t1.to_le_bytes(),
            &(inner.len() as u64).to_le_bytes(),
            &0u32.to_le_bytes(), // no CRC stored
            &s(b""),
            &(inner.len() as u64).to_le_bytes(),
            &inner,
        ]),
    );
    out.extend(&chunk);
    let index_offset = out.len() as u64;
    let index = rec(7, &cat(&[&1u16.to_le_bytes(), &s(&entries)]));
    out.extend(&index);
    out.extend(rec(15, &0u32.to_le_bytes()));
    let summary_start = out.len() as u64;
    out.extend(schema("S", "jsonschema", b"{}"));
    out.extend(channel("/a", "json"));
    let (n_indexes, claimed) = match mode {
        Mode::Dup => (2, inner.len() as u64),
        Mode::Bomb => (3000, 1 << 30),
        _ => (1, inner.len() as u64),
    };
    for _ in 0..n_indexes {
        out.extend(rec(
            8,
            &cat(&[
                &t0.to_le_bytes(),
                &t1.to_le_bytes(),
                &chunk_offset.to_le_bytes(),
                &(chunk.len() as u64).to_le_bytes(),
                &s(&cat(&[&1u16.to_le_bytes(), &index_offset.to_le_bytes()])),
                &(index.len() as u64).to_le_bytes(),
                &s(b""),
                &(inner.len() as u64).to_le_bytes(),
                &claimed.to_le_bytes(),
            ]),
        ));
    }
    let count = match mode {
        Mode::Mixed => 2 * N,
        Mode::Bomb => 1_000_000_000_000_000,
        _ => N,
    };
    out.extend(rec(
        11,
        &cat(&[
            &count.to_le_bytes(),
            &1u16.to_le_bytes(),
            &1u32.to_le_bytes(),
            &0u32.to_le_bytes(),
            &0u32.to_le_bytes(),
            &(n_indexes as u32).to_le_bytes(),
            &0u64.to_le_bytes(),
            &t1.to_le_bytes(),
            &s(&cat(&[&1u16.to_le_bytes(), &count.to_le_bytes()])),
        ]),
    ));
    out.extend(rec(
        2,
        &cat(&[
            &summary_start.to_le_bytes(),
            &0u64.to_le_bytes(),
            &0u32.to_le_bytes(),
        ]),
    ));
    out.extend(MAGIC);
    out
}

/// The reviewer's `mk2.py`: an unchunked, summary-less cdr file with schema `p/Root`.
fn cdr_file(schema_text: &str, payload: &[u8], n: u32) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    out.extend(rec(1, &cat(&[&s(b"ros2"), &s(b"x")])));
    out.extend(schema("p/Root", "ros2msg", schema_text.as_bytes()));
    out.extend(channel("/c", "cdr"));
    for i in 0..n {
        out.extend(message(i, u64::from(i) * SEC, payload));
    }
    out.extend(rec(15, &0u32.to_le_bytes()));
    out.extend(rec(
        2,
        &cat(&[
            &0u64.to_le_bytes(),
            &0u64.to_le_bytes(),
            &0u32.to_le_bytes(),
        ]),
    ));
    out.extend(MAGIC);
    out
}

fn save(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

#[derive(Default)]
struct Collect {
    log_times: Vec<u64>,
    expected: Vec<u64>,
}

impl MessageSink for Collect {
    fn message(
        &mut self,
        _: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        self.log_times.push(m.log_time);
        Ok(())
    }
    fn expect_messages(&mut self, _: u16, count: u64) {
        self.expected.push(count);
    }
}

fn read(path: &Path, mode: ReadMode) -> Result<(Collect, driftfuse_mcap::ReadReport), IngestError> {
    let mut sink = Collect::default();
    let opts = ReadOptions {
        mode,
        ..ReadOptions::default()
    };
    let report = read_messages(path, &opts, &mut sink)?;
    Ok((sink, report))
}

fn v_signal() -> SignalSpec {
    SignalSpec::new("v", "/a", "v")
}

#[test]
fn messages_outside_chunks_are_never_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let plain = save(&dir, "plain.mcap", &indexed_file(Mode::Plain));
    let mixed = save(&dir, "mixed.mcap", &indexed_file(Mode::Mixed));

    // Control: a file with every message in its indexed chunk still reads indexed.
    let (got, report) = read(&plain, ReadMode::Auto).unwrap();
    assert_eq!(report.path, ReadPath::Indexed);
    assert_eq!(got.log_times.len(), 20);

    // Auto falls back to streaming and reads all 40, saying why.
    let (got, report) = read(&mixed, ReadMode::Auto).unwrap();
    assert_eq!(report.path, ReadPath::Streamed);
    assert_eq!(got.log_times, (0..40).map(|i| i * SEC).collect::<Vec<_>>());
    let reason = report.fallback_reason.unwrap();
    assert!(reason.contains("outside chunks"), "{reason}");
    let set = read_signals(&mixed, &[v_signal()], &ReadOptions::default()).unwrap();
    assert_eq!(set.get("v").unwrap().frame.height(), 40);

    // Forced indexed reading refuses rather than dropping half the messages.
    match read(&mixed, ReadMode::Indexed) {
        Err(IngestError::IndexUnavailable { reason, .. }) => {
            assert!(reason.contains("outside chunks"), "{reason}")
        }
        Err(e) => panic!("unexpected error: {e}"),
        Ok((got, _)) => panic!("indexed read returned {} messages", got.log_times.len()),
    }
}

#[test]
fn damaged_data_section_framing_streams_instead() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = indexed_file(Mode::Plain);
    // Corrupt the channel record's length (it sits between the header and the chunk).
    let at = MAGIC.len() + header().len() + schema("S", "jsonschema", b"{}").len();
    assert_eq!(bytes[at], 4);
    bytes[at + 1..at + 9].copy_from_slice(&u64::MAX.to_le_bytes());
    let path = save(&dir, "bad.mcap", &bytes);
    let (_, report) = read(&path, ReadMode::Auto).unwrap();
    assert_eq!(report.path, ReadPath::Streamed);
    assert!(report.fallback_reason.unwrap().contains("cannot be walked"));
}

#[test]
fn a_chunk_listed_twice_is_read_once() {
    let dir = tempfile::tempdir().unwrap();
    let dup = save(&dir, "dup.mcap", &indexed_file(Mode::Dup));
    for mode in [ReadMode::Auto, ReadMode::Indexed] {
        let (got, report) = read(&dup, mode).unwrap();
        assert_eq!(report.path, ReadPath::Indexed);
        assert_eq!(report.chunks, 1);
        assert_eq!(got.log_times, (0..20).map(|i| i * SEC).collect::<Vec<_>>());
    }
    let set = read_signals(&dup, &[v_signal()], &ReadOptions::default()).unwrap();
    let v = set.get("v").unwrap();
    assert_eq!(v.frame.height(), 20);
    assert_eq!(v.stats.duplicate_timestamps, 0);
}

#[test]
fn absurd_summary_claims_do_not_size_allocations() {
    let dir = tempfile::tempdir().unwrap();
    let bomb = save(&dir, "bomb.mcap", &indexed_file(Mode::Bomb));
    let (got, report) = read(&bomb, ReadMode::Auto).unwrap();
    assert_eq!(report.path, ReadPath::Indexed);
    assert_eq!(got.log_times.len(), 20);
    assert!(!got.expected.is_empty());
    assert!(
        got.expected.iter().all(|&n| n <= EXPECT_MAX),
        "{:?}",
        got.expected
    );
    // Before the cap this aborted the process ("memory allocation of 831283992000 bytes failed").
    let set = read_signals(&bomb, &[v_signal()], &ReadOptions::default()).unwrap();
    assert_eq!(set.get("v").unwrap().frame.height(), 20);
}

fn cdr_f64_after_empty() -> Vec<u8> {
    let mut m = vec![0, 1, 0, 0];
    m.extend_from_slice(&1.5f64.to_le_bytes());
    m
}

#[test]
fn huge_fixed_array_of_an_empty_type_decodes_at_once() {
    // `p/E` holds only a zero-length array: a billion billion of them take no bytes. (A type
    // with no fields at all is not empty on the wire: rosidl gives it a one-byte member.)
    let dir = tempfile::tempdir().unwrap();
    let text = "p/E[1000000000000000] e\nfloat64 x\n===\nMSG: p/E\nfloat32[0] z\n";
    let path = save(
        &dir,
        "empty.mcap",
        &cdr_file(text, &cdr_f64_after_empty(), 30),
    );
    let spec = SignalSpec::new("x", "/c", "x");
    // Above the schema's bound on fixed arrays: a clear schema error, before any message.
    let err =
        read_signals(&path, std::slice::from_ref(&spec), &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, IngestError::BadSchema { .. }), "{err}");
    assert!(err.to_string().contains("fixed array"), "{err}");
    // Within the bound, zero-size elements are skipped in O(1).
    let text = "p/E[16000000] e\nfloat64 x\n===\nMSG: p/E\nfloat32[0] z\n";
    let path = save(
        &dir,
        "empty2.mcap",
        &cdr_file(text, &cdr_f64_after_empty(), 30),
    );
    let set = read_signals(&path, &[spec], &ReadOptions::default()).unwrap();
    let x = set.get("x").unwrap();
    assert_eq!(x.frame.height(), 30);
    let values = x.frame.column("value").unwrap().f64().unwrap();
    assert_eq!(values.get(0), Some(1.5));
    let report = inspect(&path, &InspectOptions::default()).unwrap();
    assert_eq!(report.channels[0].fields, vec!["x"]);
}

#[test]
fn exponential_field_listings_are_capped() {
    // 5 levels of [64]: 64^5 (about 1e9) numeric paths.
    let dir = tempfile::tempdir().unwrap();
    let text = "p/A[64] a\n===\nMSG: p/A\np/B[64] b\n===\nMSG: p/B\np/C[64] c\n===\nMSG: p/C\n\
p/D[64] d\n===\nMSG: p/D\np/E[64] e\n===\nMSG: p/E\nfloat64 x\n";
    let path = save(&dir, "deep.mcap", &cdr_file(text, b"", 0));
    let report = inspect(&path, &InspectOptions::default()).unwrap();
    let fields = &report.channels[0].fields;
    assert_eq!(fields.len(), 10_001);
    assert_eq!(fields[0], "a[0].b[0].c[0].d[0].e[0].x");
    let more = 64u64.pow(5) - 10_000;
    assert_eq!(fields[10_000], format!("… ({more} more)"));
    // The same cap holds in a FieldNotFound message.
    let path = save(&dir, "deep1.mcap", &cdr_file(text, &[0, 1, 0, 0], 1));
    let err = read_signals(
        &path,
        &[SignalSpec::new("n", "/c", "nope")],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, IngestError::FieldNotFound { .. }), "{err}");
    let text = err.to_string();
    // An error message shows the first 40 paths and counts the rest.
    assert!(text.len() < 4_000, "{} bytes", text.len());
    assert!(
        text.contains(&format!("... and 9960 more … ({more} more)")),
        "{}",
        &text[text.len().saturating_sub(160)..]
    );
}

#[test]
fn bounded_sequence_longer_than_its_bound_is_a_decode_error() {
    let dir = tempfile::tempdir().unwrap();
    let text = "float64[<=2] v\nfloat64 tail\n";
    let payload = |n: u32| {
        let mut m = vec![0, 1, 0, 0];
        m.extend_from_slice(&n.to_le_bytes());
        m.extend_from_slice(&[0; 4]); // pad to 8
        for i in 0..=n {
            m.extend_from_slice(&f64::from(i).to_le_bytes());
        }
        m
    };
    let spec = SignalSpec::new("tail", "/c", "tail");
    let ok = save(&dir, "ok.mcap", &cdr_file(text, &payload(2), 3));
    let set = read_signals(&ok, std::slice::from_ref(&spec), &ReadOptions::default()).unwrap();
    assert_eq!(set.get("tail").unwrap().frame.height(), 3);
    let bad = save(&dir, "bad.mcap", &cdr_file(text, &payload(3), 3));
    let err = read_signals(&bad, &[spec], &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, IngestError::Decode { .. }), "{err}");
    assert!(err.to_string().contains("<=2"), "{err}");
}

#[test]
fn record_too_long_says_where_the_limit_is_set() {
    let dir = tempfile::tempdir().unwrap();
    let path = save(&dir, "plain.mcap", &indexed_file(Mode::Plain));
    let opts = InspectOptions {
        record_length_limit: 100,
        ..InspectOptions::default()
    };
    let err = inspect(&path, &opts).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, IngestError::RecordTooLong { .. }), "{text}");
    assert!(text.contains("ReadOptions::record_length_limit"), "{text}");
    assert!(text.contains("--record-length-limit"), "{text}");
}
