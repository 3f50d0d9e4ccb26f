//! Crash safety: `driftfuse sim`, `driftfuse run` and `driftfuse apply` killed with SIGKILL at
//! random moments never leave a partial output at the output path, and a killed run never poisons
//! the dataset cache.
//!
//! Both write to a temporary sibling (a `.driftfuse-*.mcap.tmp` file, a `.driftfuse-run-*`
//! folder) and rename it into place, so after a kill the output either does not exist or is
//! complete. Delays come from a fixed seed, so a failure reproduces.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{TINY_PIPELINE as PIPELINE, TINY_SPEC as SPEC};

/// A seeded sequence of kill delays (the foundation crate's SplitMix64).
struct Rng(driftfuse_core::rng::SplitMix64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(driftfuse_core::rng::SplitMix64::new(seed))
    }
    /// Uniform in `[lo, hi]` milliseconds.
    fn millis(&mut self, lo: u64, hi: u64) -> Duration {
        Duration::from_millis(self.0.below(lo, hi + 1))
    }
}

fn driftfuse(args: &[&str], cwd: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_driftfuse"));
    c.args(args)
        .current_dir(cwd)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn run_to_end(args: &[&str], cwd: &Path) {
    let o = driftfuse(args, cwd).output().expect("run driftfuse");
    assert!(
        o.status.success(),
        "driftfuse {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Starts `args`, kills it with SIGKILL after `delay` (unless it finished), reaps it.
/// Returns whether it had finished on its own (successfully).
fn kill_after(args: &[&str], cwd: &Path, delay: Duration) -> bool {
    let mut child = driftfuse(args, cwd)
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn driftfuse");
    let start = Instant::now();
    while start.elapsed() < delay {
        if let Some(status) = child.try_wait().expect("try_wait") {
            assert!(status.success(), "driftfuse {args:?} failed: {status}");
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("wait");
    status.success()
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("read_dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Whether a decoded-signal cache entry is whole: a `.sha256.json` parses, and a `.signals`
/// file is as long as its header says (`DFSIGNAL`, the header's length, the JSON header, then
/// 16 bytes per row of every signal; see driftfuse-mcap's `signal_cache`).
fn signal_entry_is_whole(path: &Path) -> bool {
    let bytes = std::fs::read(path).expect("signal cache entry");
    let name = path.to_string_lossy();
    if name.ends_with(".sha256.json") {
        return serde_json::from_slice::<serde_json::Value>(&bytes).is_ok();
    }
    if bytes.len() < 16 || &bytes[..8] != b"DFSIGNAL" {
        return false;
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[8..16]);
    let header_len = u64::from_le_bytes(len) as usize;
    let Some(header) = bytes.get(16..16 + header_len) else {
        return false;
    };
    let Ok(h) = serde_json::from_slice::<serde_json::Value>(header) else {
        return false;
    };
    let rows: u64 = h["signals"].as_array().map_or(0, |a| {
        a.iter().map(|s| s["rows"].as_u64().unwrap_or(0)).sum()
    });
    bytes.len() as u64 == 16 + header_len as u64 + 16 * rows
}

#[test]
fn killed_sim_leaves_no_partial_output() {
    let spec = format!(
        "{}/pipelines/datasets/paper-default.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let args = |out: &str| {
        [
            "sim",
            spec.as_str(),
            "--out",
            out,
            "--duration",
            "1h",
            "--seed",
            "5",
            "-q",
        ]
        .map(String::from)
    };
    let reference_path = dir.path().join("reference.mcap");
    let a = args(reference_path.to_str().expect("utf-8 path"));
    run_to_end(&a.each_ref().map(String::as_str), dir.path());
    let reference = std::fs::read(&reference_path).expect("reference");

    let work = dir.path().join("killed");
    std::fs::create_dir(&work).expect("mkdir");
    let out = work.join("x.mcap");
    let a = args(out.to_str().expect("utf-8 path"));
    let a = a.each_ref().map(String::as_str);
    let mut rng = Rng::new(0x5eed_0001);
    let (mut killed, mut finished) = (0, 0);
    for i in 0..20 {
        let delay = rng.millis(5, 300);
        let done = kill_after(&a, &work, delay);
        if done {
            finished += 1;
        } else {
            killed += 1;
        }
        // The output is absent or complete, never a partial file; whatever else is left is a
        // temp file with the writer's name, never the output's.
        if out.exists() {
            let bytes = std::fs::read(&out).expect("read output");
            assert!(
                bytes == reference,
                "kill {i} after {delay:?}: {} holds {} bytes, not the complete {} byte file",
                out.display(),
                bytes.len(),
                reference.len()
            );
            std::fs::remove_file(&out).expect("remove output");
        }
        for name in names(&work) {
            assert!(
                name.starts_with(".driftfuse-") && name.ends_with(".mcap.tmp"),
                "kill {i}: unexpected leftover {name}"
            );
        }
    }
    assert!(killed >= 10, "only {killed} of 20 runs were killed mid-way");
    // Leftover temp files do not stop or change a later run.
    run_to_end(&a, &work);
    assert!(std::fs::read(&out).expect("output") == reference);
    eprintln!("sim: {killed} killed, {finished} finished before the kill");
}

fn parses(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str::<serde_json::Value>(&text)
        .unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()));
}

#[test]
fn killed_run_leaves_no_partial_run_and_no_poisoned_cache() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("tiny.toml"), SPEC).expect("spec");
    std::fs::write(dir.path().join("p.toml"), PIPELINE).expect("pipeline");

    // The uninterrupted run, with its own cache: once cold (simulating the datasets), once warm.
    let clean = |out: &str| {
        let start = Instant::now();
        run_to_end(
            &[
                "run",
                "p.toml",
                "--out",
                out,
                "--cache",
                "clean-cache",
                "-q",
            ],
            dir.path(),
        );
        start.elapsed().as_millis() as u64
    };
    let (cold, warm) = (clean("clean"), clean("clean-warm"));
    let reference = std::fs::read(dir.path().join("clean/report.json")).expect("report");
    let clean_cache = dir.path().join("clean-cache");
    let cache = dir.path().join("cache");

    let mut rng = Rng::new(0x5eed_0002);
    let (mut killed, mut finished) = (0, 0);
    for i in 0..16 {
        // Even rounds start cold and are killed anywhere in the run (simulation, fitting,
        // evaluation, writing); odd rounds reuse what the cache holds.
        let delay = if i % 2 == 0 {
            rng.millis(5, cold + 50)
        } else {
            rng.millis(5, warm + 20)
        };
        let out = format!("out{i}");
        let done = kill_after(
            &["run", "p.toml", "--out", &out, "--cache", "cache", "-q"],
            dir.path(),
            delay,
        );
        if done {
            finished += 1;
        } else {
            killed += 1;
        }
        let out = dir.path().join(&out);
        if out.exists() {
            for f in ["report.json", "model.json", "manifest.json"] {
                parses(&out.join(f));
            }
            let report = std::fs::read(out.join("report.json")).expect("report");
            assert!(
                report == reference,
                "kill {i} after {delay:?}: report differs"
            );
        }
        // A dataset in the cache under its final name is the complete one, byte for byte; so
        // is every entry of the decoded-signal cache beside it (CACHE/signals).
        if cache.join("signals").exists() {
            for name in names(&cache.join("signals")) {
                let entry = cache.join("signals").join(&name);
                assert!(
                    name.starts_with('.') || signal_entry_is_whole(&entry),
                    "kill {i} after {delay:?}: signal cache entry {name} is cut short"
                );
            }
        }
        if cache.exists() {
            for name in names(&cache).into_iter().filter(|n| n != "signals") {
                let good = clean_cache.join(&name);
                if good.exists() {
                    let bytes = std::fs::read(cache.join(&name)).expect("cached");
                    assert!(
                        bytes == std::fs::read(&good).expect("clean cached"),
                        "kill {i} after {delay:?}: cache entry {name} is not the complete dataset"
                    );
                    if i % 2 == 1 {
                        // Next round starts cold again; temp leftovers stay.
                        std::fs::remove_file(cache.join(&name)).expect("remove");
                    }
                }
            }
        }
    }
    assert!(killed >= 8, "only {killed} of 15 runs were killed mid-way");
    // The cache the killed runs shared serves a good dataset: the report is the clean one's.
    run_to_end(
        &["run", "p.toml", "--out", "after", "--cache", "cache", "-q"],
        dir.path(),
    );
    let after = std::fs::read(dir.path().join("after/report.json")).expect("report");
    assert!(
        after == reference,
        "report after the kills differs from the clean run's"
    );
    eprintln!(
        "run: {killed} killed, {finished} finished; uninterrupted: {cold} ms cold, {warm} ms warm"
    );
}

#[test]
fn killed_apply_leaves_no_partial_output() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("tiny.toml"), SPEC).expect("spec");
    std::fs::write(dir.path().join("p.toml"), PIPELINE).expect("pipeline");
    run_to_end(
        &["run", "p.toml", "--out", "run", "--cache", "cache", "-q"],
        dir.path(),
    );
    run_to_end(
        &["sim", "tiny.toml", "--seed", "2", "--out", "log.mcap", "-q"],
        dir.path(),
    );
    let args = |out: &str| {
        [
            "apply",
            "--model",
            "run/model.json",
            "--input",
            "log.mcap",
            "--out",
            out,
            "--chunk",
            "10min",
            "-q",
        ]
        .map(String::from)
    };
    let start = Instant::now();
    let a = args("reference.mcap");
    run_to_end(&a.each_ref().map(String::as_str), dir.path());
    let full = start.elapsed().as_millis() as u64;
    let reference = std::fs::read(dir.path().join("reference.mcap")).expect("reference");

    let work = dir.path().join("killed");
    std::fs::create_dir(&work).expect("mkdir");
    std::fs::copy(dir.path().join("log.mcap"), work.join("log.mcap")).expect("copy log");
    std::fs::create_dir(work.join("run")).expect("mkdir");
    std::fs::copy(
        dir.path().join("run/model.json"),
        work.join("run/model.json"),
    )
    .expect("copy model");
    let out = work.join("x.mcap");
    let a = args("x.mcap");
    let a = a.each_ref().map(String::as_str);
    let mut rng = Rng::new(0x5eed_0003);
    let (mut killed, mut finished) = (0, 0);
    for i in 0..16 {
        let delay = rng.millis(5, full + 30);
        if kill_after(&a, &work, delay) {
            finished += 1;
        } else {
            killed += 1;
        }
        if out.exists() {
            let bytes = std::fs::read(&out).expect("read output");
            assert!(
                bytes == reference,
                "kill {i} after {delay:?}: x.mcap holds {} bytes, not the complete {} byte file",
                bytes.len(),
                reference.len()
            );
            std::fs::remove_file(&out).expect("remove output");
        }
        for name in names(&work) {
            assert!(
                ["log.mcap", "run"].contains(&name.as_str())
                    || (name.starts_with(".driftfuse-") && name.ends_with(".mcap.tmp")),
                "kill {i}: unexpected leftover {name}"
            );
        }
    }
    assert!(
        killed >= 8,
        "only {killed} of 16 applies were killed mid-way"
    );
    run_to_end(&a, &work);
    assert!(std::fs::read(&out).expect("output") == reference);
    eprintln!("apply: {killed} killed, {finished} finished; uninterrupted {full} ms");
}
