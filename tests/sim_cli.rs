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

#[test]
fn sim_duration_errors_are_precise() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mcap");
    let run = |d: &str| {
        let o = driftfuse(&[
            "sim",
            "default",
            "--out",
            out.to_str().unwrap(),
            &format!("--duration={d}"),
            "--quiet",
        ]);
        assert!(!o.status.success(), "--duration={d} was accepted");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let neg = run("-5s");
    assert!(neg.contains("must be positive"), "{neg}");
    let short = run("1ms");
    assert!(
        short.contains("duration") && short.contains("rates.gyro_hz"),
        "{short}"
    );
    let long = run("1000000000000d");
    assert!(long.contains("365 d"), "{long}");
    assert!(!out.exists(), "a failed run must not leave a file");
}

#[test]
fn sim_refuses_non_finite_and_non_physical_specs_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (text, key) in [
        ("[chamber]\nstart_celsius = inf\n", "chamber.start_celsius"),
        (
            "[thermal]\nself_heating_block_a_celsius = nan\n",
            "thermal.self_heating_block_a_celsius",
        ),
        ("[drift]\noffset_dph = nan\n", "drift.offset_dph"),
        (
            "[pzt]\nmodes_per_celsius = 1e300\n",
            "pzt.modes_per_celsius",
        ),
        ("[unit]\nspread = 1e300\n", "unit.spread"),
        ("[pzt]\nhalf_range_modes = 0.3\n", "pzt.half_range_modes"),
        (
            "[noise]\nflicker_per_decade = 1e18\n",
            "noise.flicker_per_decade",
        ),
        ("duration = \"1000000000000d\"\n", "duration"),
    ] {
        let path = dir.path().join("spec.toml");
        std::fs::write(&path, text).unwrap();
        let out = dir.path().join("x.mcap");
        let o = driftfuse(&[
            "sim",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{text} accepted");
        assert!(err.contains(&format!("`{key}`")), "{text}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
