//! `driftfuse apply` end to end: a small pipeline is run, its fused model applied to the
//! held-out log; the output read back with driftfuse-mcap (every original record intact, the
//! new topics present, predictions equal to the pipeline's own, the compensated rate's B equal to
//! the report's held-out fused row), with Python's `mcap` reader where it can be installed, and
//! logs that do not match the model refused.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::sync::Arc;

use driftfuse_mcap::{read_messages, ChannelInfo, MessageSink, RawMessage, ReadOptions};

mod common;
use common::{driftfuse, TINY_PIPELINE, TINY_SPEC};

/// Every message of a file: (topic, sequence, log time, publish time, bytes), in log-time order.
type Msg = (String, u32, u64, u64, Vec<u8>);

#[derive(Default)]
struct All {
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    msgs: Vec<Msg>,
}

impl MessageSink for All {
    fn channel(&mut self, c: &Arc<ChannelInfo>) -> Result<(), driftfuse_mcap::IngestError> {
        self.channels.insert(c.id, c.clone());
        Ok(())
    }
    fn message(
        &mut self,
        c: Option<&Arc<ChannelInfo>>,
        m: &RawMessage<'_>,
    ) -> Result<(), driftfuse_mcap::IngestError> {
        let topic = c.map(|c| c.topic.clone()).unwrap_or_default();
        self.msgs.push((
            topic,
            m.sequence,
            m.log_time,
            m.publish_time,
            m.data.to_vec(),
        ));
        Ok(())
    }
}

fn read_all(path: &Path) -> All {
    let mut all = All::default();
    let opts = ReadOptions {
        strict: true,
        ..ReadOptions::default()
    };
    read_messages(path, &opts, &mut all).expect("read back");
    all
}

fn ok(o: &std::process::Output) -> String {
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The pipeline run once (datasets `train` seed 1, `rerun` seed 2) and the held-out log
/// simulated again beside it (the same bytes as the cached one).
fn setup(dir: &Path) {
    std::fs::write(dir.join("tiny.toml"), TINY_SPEC).expect("spec");
    std::fs::write(dir.join("p.toml"), TINY_PIPELINE).expect("pipeline");
    ok(&driftfuse(
        &["run", "p.toml", "--out", "run", "--cache", "cache", "-q"],
        dir,
    ));
    ok(&driftfuse(
        &[
            "sim",
            "tiny.toml",
            "--seed",
            "2",
            "--out",
            "rerun.mcap",
            "-q",
        ],
        dir,
    ));
}

#[test]
fn apply_copies_the_log_and_adds_the_models_bias_and_compensated_rate() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path();
    setup(dir);
    let o = driftfuse(
        &[
            "apply",
            "--model",
            "run/model.json",
            "--input",
            "rerun.mcap",
            "--out",
            "out/applied.mcap",
            "--chunk",
            "13min",
            "-q",
        ],
        dir,
    );
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("model `fused`"), "{stderr}");

    let input = read_all(&dir.join("rerun.mcap"));
    let output = read_all(&dir.join("out/applied.mcap"));
    originals_are_intact(dir, &input, &output);
    let comp = bias_topics(&output);
    predictions_are_the_runs(dir, &comp);
    compensated_b_is_the_reports(dir);

    // Same inputs, same bytes.
    ok(&driftfuse(
        &[
            "apply",
            "--model",
            "run/model.json",
            "--input",
            "rerun.mcap",
            "--out",
            "again.mcap",
            "--chunk",
            "13min",
            "-q",
        ],
        dir,
    ));
    assert!(
        std::fs::read(dir.join("again.mcap")).unwrap()
            == std::fs::read(dir.join("out/applied.mcap")).unwrap()
    );

    python_reader_sees_the_originals(dir, &input);
    mismatched_logs_are_refused(dir);
}

/// Every original message intact, in order; channels, schemas and metadata unchanged, and the
/// apply's own metadata record added (model hash, row, version).
fn originals_are_intact(dir: &Path, input: &All, output: &All) {
    let originals: Vec<&Msg> = output
        .msgs
        .iter()
        .filter(|m| !m.0.starts_with("/driftfuse/"))
        .collect();
    assert_eq!(originals.len(), input.msgs.len());
    for (a, b) in input.msgs.iter().zip(&originals) {
        assert_eq!(a, *b);
    }
    for (id, c) in &input.channels {
        let d = &output.channels[id];
        assert_eq!(
            (&c.topic, &c.message_encoding, &c.metadata),
            (&d.topic, &d.message_encoding, &d.metadata)
        );
        assert_eq!(
            c.schema.as_ref().map(|s| (&s.name, &s.encoding, &s.data)),
            d.schema.as_ref().map(|s| (&s.name, &s.encoding, &s.data))
        );
    }
    let meta_in = driftfuse_mcap::read_metadata(&dir.join("rerun.mcap")).expect("metadata");
    let meta_out = driftfuse_mcap::read_metadata(&dir.join("out/applied.mcap")).expect("metadata");
    assert_eq!(meta_out.len(), meta_in.len() + 1);
    for m in &meta_in {
        assert!(meta_out.contains(m), "{} lost", m.name);
    }
    let rec = meta_out
        .iter()
        .find(|m| m.name == "driftfuse.apply")
        .expect("driftfuse.apply record");
    let model_bytes = std::fs::read(dir.join("run/model.json")).expect("model.json");
    assert_eq!(rec.entries["model_sha256"], sha256_hex(&model_bytes));
    assert_eq!(rec.entries["row"], "fused");
    assert_eq!(rec.entries["driftfuse_version"], env!("CARGO_PKG_VERSION"));
}

/// The new topics: one bias message per 10 s bin, undefined ones marked, no value filled;
/// returns the compensated-rate messages as (log time, JSON).
fn bias_topics(output: &All) -> Vec<(u64, serde_json::Value)> {
    let bias: Vec<serde_json::Value> = output
        .msgs
        .iter()
        .filter(|m| m.0 == "/driftfuse/bias_dph")
        .map(|m| serde_json::from_slice(&m.4).expect("bias JSON"))
        .collect();
    let comp: Vec<(u64, serde_json::Value)> = output
        .msgs
        .iter()
        .filter(|m| m.0 == "/driftfuse/compensated_rate_dph")
        .map(|m| (m.2, serde_json::from_slice(&m.4).expect("compensated JSON")))
        .collect();
    assert!(bias.len() >= 350, "{}", bias.len());
    let undefined: Vec<&serde_json::Value> =
        bias.iter().filter(|b| b["defined"] == false).collect();
    assert!(!undefined.is_empty(), "the 5 min windows warm up");
    assert!(undefined.iter().all(|b| b.get("bias_dph").is_none()));
    assert_eq!(undefined[0]["reason"], "warm-up");
    assert_eq!(bias.len() - undefined.len(), comp.len());
    comp
}

/// The predictions are the pipeline's own for the held-out rows, bit for bit.
fn predictions_are_the_runs(dir: &Path, comp: &[(u64, serde_json::Value)]) {
    let csv = std::fs::read_dir(dir.join("run"))
        .expect("run dir")
        .map(|e| e.expect("entry").path())
        .find(|p| {
            let n = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            n.contains("cross_dataset") && n.ends_with("-predictions.csv")
        })
        .expect("held-out predictions CSV");
    let text = std::fs::read_to_string(&csv).expect("csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let fused = header
        .iter()
        .position(|h| *h == "fused_dph")
        .expect("fused_dph column");
    let by_end: BTreeMap<u64, f64> = comp
        .iter()
        .map(|(t, v)| (*t, v["bias_dph"].as_f64().expect("bias")))
        .collect();
    let mut compared = 0;
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let t: u64 = cells[0].parse().expect("t_ns");
        let want: f64 = cells[fused].parse().expect("fused");
        let got = by_end.get(&(t + 10_000_000_000)).copied();
        assert_eq!(got.map(f64::to_bits), Some(want.to_bits()), "t_ns {t}");
        compared += 1;
    }
    assert!(compared > 200, "{compared}");
}

/// The compensated rate's B, by `driftfuse allan`, is the report's held-out fused B.
fn compensated_b_is_the_reports(dir: &Path) {
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("run/report.json")).expect("report"))
            .expect("report JSON");
    let row = report["evaluations"]
        .as_array()
        .expect("evaluations")
        .iter()
        .flat_map(|e| e["rows"].as_array().cloned().unwrap_or_default())
        .find(|r| r["name"] == "fused" && r["segment"] == "test")
        .expect("held-out fused row");
    let want_b = row["b_deg_h"].as_f64().expect("B");
    let allan = ok(&driftfuse(
        &[
            "allan",
            "--input",
            "out/applied.mcap",
            "--topic",
            "/driftfuse/compensated_rate_dph",
            "--field",
            "rate_dph",
            "--rate",
            "0.1",
            "--gaps",
            "split",
            "--json",
        ],
        dir,
    ));
    let a: serde_json::Value = serde_json::from_str(&allan).expect("allan JSON");
    let got_b = a["coefficients_slope_line"]["b_deg_h"].as_f64().expect("B");
    assert!(
        (got_b - want_b).abs() <= 1e-9 * want_b.abs(),
        "B from apply's output {got_b} vs the report's {want_b}"
    );
}

/// Python's `mcap` reader (installed into the target folder with pip where possible).
fn python_reader_sees_the_originals(dir: &Path, input: &All) {
    let site = Path::new(env!("CARGO_TARGET_TMPDIR")).join("py-mcap");
    let probe = |site: &Path| {
        Command::new("python3")
            .args(["-c", "import mcap, zstandard"])
            .env("PYTHONPATH", site)
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false)
    };
    if !probe(&site) {
        let installed = Command::new("python3")
            .args(["-m", "pip", "install", "-q", "--target"])
            .arg(&site)
            .args(["mcap", "zstandard", "lz4"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if !installed || !probe(&site) {
            eprintln!("skipped the Python mcap check: `pip install mcap zstandard` failed here");
            return;
        }
    }
    let script = r#"
import hashlib, json, sys
from mcap.reader import make_reader
out = {}
with open(sys.argv[1], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
        h = out.setdefault(channel.topic, hashlib.sha256())
        h.update(message.sequence.to_bytes(4, "little"))
        h.update(message.log_time.to_bytes(8, "little"))
        h.update(message.publish_time.to_bytes(8, "little"))
        h.update(len(message.data).to_bytes(8, "little"))
        h.update(message.data)
print(json.dumps({k: v.hexdigest() for k, v in out.items()}))
"#;
    let o = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(dir.join("out/applied.mcap"))
        .env("PYTHONPATH", &site)
        .output()
        .expect("python3");
    let got: BTreeMap<String, String> = serde_json::from_str(&ok(&o)).expect("python JSON");
    let mut want: BTreeMap<String, sha2::Sha256> = BTreeMap::new();
    for (topic, seq, log, publish, data) in &input.msgs {
        use sha2::Digest;
        let h = want.entry(topic.clone()).or_default();
        h.update(seq.to_le_bytes());
        h.update(log.to_le_bytes());
        h.update(publish.to_le_bytes());
        h.update((data.len() as u64).to_le_bytes());
        h.update(data);
    }
    for (topic, h) in want {
        use sha2::Digest;
        let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            got.get(&topic),
            Some(&hex),
            "{topic} differs in Python's reading"
        );
    }
    assert!(got.contains_key("/driftfuse/bias_dph"));
    assert!(got.contains_key("/driftfuse/compensated_rate_dph"));
}

fn mismatched_logs_are_refused(dir: &Path) {
    let refuse = |args: &[&str], needles: &[&str]| {
        let o = driftfuse(args, dir);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(!o.status.success(), "{args:?} succeeded");
        for n in needles {
            assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    };
    // The gyro as a rate on /rlg/imu: the model's /rlg/gyro is missing.
    ok(&driftfuse(
        &[
            "sim",
            "tiny.toml",
            "--seed",
            "2",
            "--gyro",
            "imu",
            "--duration",
            "20min",
            "--out",
            "imu.mcap",
            "-q",
        ],
        dir,
    ));
    refuse(
        &[
            "apply",
            "--model",
            "run/model.json",
            "--input",
            "imu.mcap",
            "--out",
            "x.mcap",
        ],
        &["/rlg/gyro", "does not have", "/rlg/imu"],
    );
    // The gyro at 20 Hz where the model was trained at 10 Hz.
    let spec = TINY_SPEC.replace("gyro_hz = 10.0", "gyro_hz = 20.0");
    std::fs::write(dir.join("fast.toml"), spec).expect("spec");
    ok(&driftfuse(
        &[
            "sim",
            "fast.toml",
            "--duration",
            "90min",
            "--out",
            "fast.mcap",
            "-q",
        ],
        dir,
    ));
    refuse(
        &[
            "apply",
            "--model",
            "run/model.json",
            "--input",
            "fast.mcap",
            "--out",
            "x.mcap",
            "--chunk",
            "1h",
        ],
        &["sampled every 50ms (20 Hz)", "every 100ms (10 Hz)", "train"],
    );
    // Not a model file, not a log.
    refuse(
        &[
            "apply",
            "--model",
            "rerun.mcap",
            "--input",
            "rerun.mcap",
            "--out",
            "x.mcap",
        ],
        &["not a driftfuse run model file"],
    );
    refuse(
        &[
            "apply",
            "--model",
            "run/model.json",
            "--input",
            "run/model.json",
            "--out",
            "x.mcap",
        ],
        &["model.json"],
    );
    assert!(!dir.join("x.mcap").exists());
}
