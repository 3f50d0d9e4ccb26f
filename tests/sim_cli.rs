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
            "[thermal]\nself_heating_celsius = nan\n",
            "thermal.self_heating_celsius",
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

/// `driftfuse sim --gyro imu` writes the same run as the default pulses, as a rate: ingested with
/// what the metadata record says (topic, field, unit) and resampled with the rate form of
/// `GyroSpec`, it gives the bin rates the pulse form gives on the default file.
#[test]
fn sim_gyro_imu_resamples_to_the_same_rates_as_pulses() {
    use driftfuse_features::{resample, GyroSpec, RateUnit, ResampleSpec, TimeSpan};
    use driftfuse_mcap::{read_metadata, read_signals, ReadOptions, SignalSpec, TimeBase};

    let dir = tempfile::tempdir().unwrap();
    for encoding in ["json", "cdr"] {
        let mut files = Vec::new();
        for gyro in ["pulses", "imu"] {
            let out = dir.path().join(format!("{encoding}-{gyro}.mcap"));
            let o = driftfuse(&[
                "sim",
                "default",
                "--out",
                out.to_str().unwrap(),
                "--seed",
                "9",
                "--duration",
                "5min",
                "--encoding",
                encoding,
                "--gyro",
                gyro,
                "--quiet",
            ]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            files.push(out);
        }
        let md = |p: &std::path::Path| {
            let records = read_metadata(p).unwrap();
            records
                .into_iter()
                .find(|r| r.name == "driftfuse.sim")
                .expect("the simulator's metadata record")
                .entries
        };
        let (mp, mi) = (md(&files[0]), md(&files[1]));
        assert_eq!(mp["gyro_topic"], "/rlg/gyro");
        assert!(
            !mp.contains_key("gyro_field"),
            "the default's record is unchanged"
        );
        assert_eq!(mi["gyro_topic"], "/rlg/imu");
        assert_eq!(mi["gyro_field"], "angular_velocity.z");
        assert_eq!(mi["gyro_unit"], "rad/s");
        let pe_deg: f64 = mp["pulse_equivalent_deg"].parse().unwrap();
        let reference: f64 = mp["reference_rate_dph"].parse().unwrap();
        let unit: RateUnit = mi["gyro_unit"].parse().unwrap();

        let read = |p: &std::path::Path, spec: SignalSpec| {
            let set = read_signals(p, &[spec], &ReadOptions::default()).unwrap();
            set.get("gyro").unwrap().frame.clone()
        };
        let pulses = read(&files[0], SignalSpec::new("gyro", "/rlg/gyro", "pulses"));
        let imu = read(
            &files[1],
            SignalSpec::new("gyro", &mi["gyro_topic"], &mi["gyro_field"]),
        );
        // The Imu header stamp is the log time.
        let stamped = read(
            &files[1],
            SignalSpec {
                time_base: TimeBase::Field("header.stamp".into()),
                ..SignalSpec::new("gyro", &mi["gyro_topic"], &mi["gyro_field"])
            },
        );
        assert!(stamped.equals(&imu), "{encoding}: header.stamp = log_time");
        assert_eq!(pulses.height(), 30_000);

        let bins = |frame: polars::prelude::DataFrame, gyro: GyroSpec| {
            let spec = ResampleSpec {
                period: TimeSpan::parse("10s").unwrap(),
                coverage_min_fraction: 0.9,
                max_gap: TimeSpan::parse("0s").unwrap(),
                fill: Default::default(),
                gyro,
            };
            let a = resample(&[("gyro".to_string(), frame)], &spec).unwrap();
            let col = |c: &str| -> Vec<f64> {
                let s = a
                    .frame
                    .column(c)
                    .unwrap()
                    .cast(&polars::prelude::DataType::Float64);
                s.unwrap().f64().unwrap().into_no_null_iter().collect()
            };
            (col("t_ns"), col("rate_dph"))
        };
        let (tp, rp) = bins(pulses, GyroSpec::pulses("gyro", pe_deg, reference));
        let (ti, ri) = bins(imu, GyroSpec::rate("gyro", unit, reference));
        assert_eq!(tp, ti, "{encoding}: the same bins");
        assert_eq!(rp.len(), 30);
        for (a, b) in rp.iter().zip(&ri) {
            assert!(((a - b) / a).abs() < 1e-12, "{encoding}: {a} vs {b} deg/h");
            assert!((a - reference).abs() < 1.0, "{encoding}: {a} deg/h");
        }
    }
}
