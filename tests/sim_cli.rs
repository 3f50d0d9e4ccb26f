//! `driftfuse sim` end to end: the built binary writes a deterministic MCAP from a shipped spec,
//! and a bad spec fails with the file, line and key.

use std::process::Command;

fn spec(name: &str) -> String {
    format!("{}/pipelines/datasets/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn driftfuse(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .args(args)
        .output()
        .expect("run driftfuse")
}

#[test]
fn sim_writes_the_same_bytes_twice() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for (name, seed) in [("a.mcap", "3"), ("b.mcap", "3"), ("c.mcap", "4")] {
        let out = dir.path().join(name);
        let o = driftfuse(&[
            "sim",
            &spec("paper-default.toml"),
            "--out",
            out.to_str().unwrap(),
            "--seed",
            seed,
            "--duration",
            "90s",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains("messages"));
        files.push(std::fs::read(&out).unwrap());
    }
    assert!(
        files[0] == files[1],
        "same spec and seed must give the same bytes"
    );
    assert!(files[0] != files[2], "another seed must give another file");
    assert_eq!(&files[0][..8], b"\x89MCAP0\r\n");
}

#[test]
fn sim_cdr_and_every_shipped_spec_parses() {
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "paper-default.toml",
        "fast-cycles.toml",
        "room-warmup.toml",
        "unit-2.toml",
    ] {
        let out = dir.path().join(format!("{name}.mcap"));
        let o = driftfuse(&[
            "sim",
            &spec(name),
            "--out",
            out.to_str().unwrap(),
            "--duration",
            "10s",
            "--encoding",
            "cdr",
        ]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(out.exists());
    }
}

#[test]
fn sim_bad_spec_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n\n[noise]\npulse_equivalent = 0.1\n").unwrap();
    let out = dir.path().join("x.mcap");
    let o = driftfuse(&["sim", bad.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("pulse_equivalent"), "{err}");
    assert!(err.contains("bad.toml:4"), "{err}");
    assert!(!out.exists(), "no output on error");
}

#[test]
fn sim_creates_the_output_folder() {
    // The README's first command writes into `runs/`, which a fresh checkout does not have.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("runs").join("nested").join("x.mcap");
    let o = driftfuse(&[
        "sim",
        &spec("paper-default.toml"),
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "10s",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.is_file());
}
