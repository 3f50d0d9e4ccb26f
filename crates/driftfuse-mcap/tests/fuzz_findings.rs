//! The fuzzing reproducers of issue 12 (`tests/data/fuzz/`, see its README), under an allocation
//! cap: each file goes through `read_messages` in every read mode (lenient and strict),
//! `read_signals` and `inspect`, and must give an error or a damage report, never a panic, and
//! never one allocation larger than [`CAP`].
//!
//! The cap is measured by this binary's global allocator, which records the largest single
//! request (and the peak net heap growth) per thread: tests run on parallel threads, so each
//! call is measured on the thread that makes it, and the largest request from any thread is
//! checked too. Requests are passed on to the system allocator unchanged, so a regression shows
//! up as a failed assertion naming the file and the call (with overcommit the 4 GiB
//! reservations of mcap 0.26 succeed virtually), not as an abort.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use driftfuse_mcap::{
    inspect, read_messages, read_signals, ChannelInfo, IngestError, InspectOptions, MessageSink,
    RawMessage, ReadMode, ReadOptions, SignalSpec,
};

const FUZZ: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/fuzz");

/// Largest single allocation allowed while reading a reproducer. The files are under 200 bytes
/// and the reads allocate about 2 KiB at most; 1 MiB leaves room for fixed costs (a zstd
/// context, polars' buffers) while staying three orders of magnitude under the gigabyte
/// reservations this guards against.
const CAP: usize = 1 << 20;

struct Counting;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}
static LARGEST_ANY_THREAD: AtomicUsize = AtomicUsize::new(0);

fn grew(size: usize) {
    LARGEST_ANY_THREAD.fetch_max(size, Ordering::Relaxed);
    let _ = LARGEST.try_with(|c| c.set(c.get().max(size)));
    let _ = LIVE.try_with(|live| {
        live.set(live.get().saturating_add_unsigned(size));
        let _ = PEAK.try_with(|p| p.set(p.get().max(live.get())));
    });
}

fn shrank(size: usize) {
    let _ = LIVE.try_with(|live| live.set(live.get().saturating_sub_unsigned(size)));
}

// SAFETY: every call is forwarded to `System` with the same arguments; the bookkeeping only
// touches atomics and const-initialised thread-locals without destructors (no allocation).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        shrank(layout.size());
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        shrank(layout.size());
        grew(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Largest single allocation and peak net heap growth of `f` on this thread, and its result.
fn measured<T>(f: impl FnOnce() -> T) -> (usize, usize, T) {
    LARGEST.with(|c| c.set(0));
    LIVE.with(|c| c.set(0));
    PEAK.with(|c| c.set(0));
    let out = f();
    let largest = LARGEST.with(Cell::get);
    let peak = PEAK.with(Cell::get).max(0) as usize;
    (largest, peak, out)
}

/// Copies every message (the conformance suite's sink) and records the topics seen.
#[derive(Default)]
struct Collect {
    topics: Vec<String>,
    messages: Vec<Vec<u8>>,
}

impl MessageSink for Collect {
    fn channel(&mut self, channel: &Arc<ChannelInfo>) -> Result<(), IngestError> {
        if !self.topics.contains(&channel.topic) {
            self.topics.push(channel.topic.clone());
        }
        Ok(())
    }
    fn message(
        &mut self,
        _: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), IngestError> {
        self.messages.push(m.data.to_vec());
        Ok(())
    }
}

/// One call's outcome, for the table printed with `--nocapture`.
struct Row {
    file: String,
    call: String,
    largest: usize,
    peak: usize,
    outcome: String,
}

/// Runs every entry point on `path`; returns the rows and the failures found.
fn exercise(path: &Path, rows: &mut Vec<Row>, failures: &mut Vec<String>) {
    let file = path.file_name().unwrap().to_string_lossy().into_owned();
    let size = std::fs::metadata(path).unwrap().len();
    let mut run = |call: String, f: &mut dyn FnMut() -> Result<String, String>| {
        let (largest, peak, result) = measured(|| catch_unwind(AssertUnwindSafe(&mut *f)));
        let outcome = match result {
            Ok(Ok(o)) => o,
            Ok(Err(bad)) => {
                failures.push(format!("{file}: {call}: {bad}"));
                bad
            }
            Err(_) => {
                failures.push(format!("{file}: {call}: panicked"));
                "PANIC".into()
            }
        };
        if largest > CAP {
            failures.push(format!(
                "{file}: {call}: one allocation of {largest} bytes (cap {CAP}, file {size} bytes)"
            ));
        }
        rows.push(Row {
            file: file.clone(),
            call,
            largest,
            peak,
            outcome,
        });
    };

    let mut topics = Vec::new();
    for mode in [ReadMode::Auto, ReadMode::Indexed, ReadMode::Streamed] {
        for strict in [false, true] {
            let options = ReadOptions {
                mode,
                strict,
                verify_crc: true,
                ..ReadOptions::default()
            };
            run(
                format!("read_messages({mode:?}, strict: {strict})"),
                &mut || {
                    let mut sink = Collect::default();
                    let r = read_messages(path, &options, &mut sink);
                    for t in &sink.topics {
                        if !topics.contains(t) {
                            topics.push(t.clone());
                        }
                    }
                    Ok(match r {
                        Ok(rep) => format!(
                            "ok: {} msgs, damage: {}",
                            sink.messages.len(),
                            rep.damage.map_or("none".into(), |d| d.reason)
                        ),
                        Err(e) => format!("error: {e}"),
                    })
                },
            );
        }
    }
    if topics.is_empty() {
        topics.push("/t".into());
    }
    for topic in &topics {
        run(format!("read_signals({topic})"), &mut || {
            let spec = SignalSpec::new("s", topic, "x");
            match read_signals(path, &[spec], &ReadOptions::default()) {
                Ok(_) => Err("read a signal from a crafted file".into()),
                Err(e) => Ok(format!("error: {e}")),
            }
        });
    }
    for strict in [false, true] {
        run(format!("inspect(strict: {strict})"), &mut || {
            let options = InspectOptions {
                strict,
                ..InspectOptions::default()
            };
            Ok(match inspect(path, &options) {
                Ok(r) => format!(
                    "ok: {} channels, damage: {}, summary: {}, notes: {:?}",
                    r.channels.len(),
                    r.damage.map_or("none".into(), |d| d.reason),
                    r.summary_note.unwrap_or_else(|| "ok".into()),
                    r.channels
                        .iter()
                        .filter_map(|c| c.fields_note.clone())
                        .collect::<Vec<_>>()
                ),
                Err(e) => format!("error: {e}"),
            })
        });
    }
}

fn reproducers() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(FUZZ)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

/// A chunk that claims 1 GiB of zstd output from 8 bytes (no frame content size): refused by the
/// ratio bound before the output buffer is reserved.
fn zstd_ratio_bomb(dir: &Path) -> PathBuf {
    let s = |x: &[u8]| [&(x.len() as u32).to_le_bytes()[..], x].concat();
    let mut body = Vec::new();
    body.extend(0u64.to_le_bytes());
    body.extend(0u64.to_le_bytes());
    body.extend(((1u64 << 30) - 1).to_le_bytes());
    body.extend(0u32.to_le_bytes());
    body.extend(s(b"zstd"));
    body.extend(8u64.to_le_bytes());
    body.extend([0x28, 0xb5, 0x2f, 0xfd, 0x00, 0x00, 0x00, 0x00]);
    let mut file = b"\x89MCAP0\r\n".to_vec();
    file.push(6);
    file.extend((body.len() as u64).to_le_bytes());
    file.extend(body);
    let path = dir.join("zstd-ratio-bomb.mcap");
    std::fs::write(&path, file).unwrap();
    path
}

#[test]
fn every_reproducer_fails_cleanly_under_the_allocation_cap() {
    // The counter counts: a 256 KiB request on this thread is seen.
    let (largest, _, v) = measured(|| vec![1u8; 256 << 10]);
    assert!(largest >= 256 << 10 && v.len() == 256 << 10, "{largest}");

    let files = reproducers();
    assert_eq!(files.len(), 6, "{files:?}");
    let dir = tempfile::tempdir().unwrap();
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for path in files.iter().cloned().chain([zstd_ratio_bomb(dir.path())]) {
        exercise(&path, &mut rows, &mut failures);
    }
    let mut per_file: Vec<(String, usize, usize)> = Vec::new();
    for r in &rows {
        eprintln!(
            "{:42} {:38} largest {:>8} B  peak {:>8} B  {}",
            r.file, r.call, r.largest, r.peak, r.outcome
        );
        match per_file.iter_mut().find(|(f, _, _)| *f == r.file) {
            Some(e) => {
                e.1 = e.1.max(r.largest);
                e.2 = e.2.max(r.peak);
            }
            None => per_file.push((r.file.clone(), r.largest, r.peak)),
        }
    }
    for (f, largest, peak) in &per_file {
        eprintln!("PEAK {f}: largest single allocation {largest} B, peak heap growth {peak} B");
    }
    let any = LARGEST_ANY_THREAD.load(Ordering::Relaxed);
    assert!(
        any <= CAP,
        "a thread allocated {any} bytes at once (cap {CAP})"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));

    // What each file is expected to give, beyond "no panic, no big allocation".
    let outcome = |file: &str, call: &str| {
        rows.iter()
            .find(|r| r.file == file && r.call == call)
            .map(|r| r.outcome.as_str())
            .unwrap_or_else(|| panic!("no row {file} {call}"))
    };
    for file in [
        "mcap-schema-strlen-4GiB.mcap",
        "mcap-channel-strlen-4GiB.mcap",
        "mcap-chunk-compression-strlen-4GiB.mcap",
    ] {
        let o = outcome(file, "read_messages(Streamed, strict: false)");
        assert!(o.contains("claims 4294967295 bytes"), "{file}: {o}");
        let o = outcome(file, "read_messages(Streamed, strict: true)");
        assert!(
            o.starts_with("error: ") && o.contains("damaged file"),
            "{file}: {o}"
        );
    }
    let o = outcome(
        "mcap-summary-schema-strlen-4GiB.mcap",
        "inspect(strict: false)",
    );
    assert!(
        o.contains("summary schema record at byte 38 is corrupt"),
        "{o}"
    );
    let o = outcome(
        "mcap-summary-schema-strlen-4GiB.mcap",
        "read_messages(Indexed, strict: false)",
    );
    assert!(o.contains("indexed reading is not possible"), "{o}");
    let o = outcome(
        "mcap-summary-sub-overflow.mcap",
        "read_messages(Indexed, strict: false)",
    );
    assert!(o.starts_with("error: "), "{o}");
    let o = outcome(
        "zstd-ratio-bomb.mcap",
        "read_messages(Streamed, strict: false)",
    );
    assert!(
        o.contains("cannot decompress to the 1073741823 bytes"),
        "{o}"
    );

    // The protobuf channel: an error naming the topic and the schema, never a panic.
    let file = "mcap-protobuf-unknown-syntax.mcap";
    let o = outcome(file, "read_signals(/t)");
    assert!(
        o.contains("schema `x` of topic /t cannot be parsed") && o.contains("syntax `x`"),
        "{o}"
    );
    let o = outcome(file, "inspect(strict: true)");
    assert!(o.contains("declares syntax `x`"), "{o}");
}
