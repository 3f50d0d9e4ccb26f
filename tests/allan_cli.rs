//! End-to-end tests of `driftfuse allan`: CSV, Parquet and MCAP input, rate and angle kinds,
//! the JSON contract, the plot, gap policy and error messages.

use std::path::Path;
use std::process::Command;

mod common;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");

fn driftfuse(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .arg("allan")
        .args(args)
        .output()
        .expect("run driftfuse")
}

fn json_of(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn point(v: &serde_json::Value, m: u64) -> &serde_json::Value {
    v["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["m"].as_u64() == Some(m))
        .unwrap_or_else(|| panic!("no point m={m}"))
}

/// The top-level keys of a YAML file as PyYAML's `safe_load` reads them, each with its Python
/// type (`key:float ...`, sorted); `None` where python3 or its yaml module is missing.
fn pyyaml_types(path: &std::path::Path) -> Option<String> {
    let script = "import sys, yaml\nd = yaml.safe_load(open(sys.argv[1]))\nprint(' '.join(f'{k}:{type(v).__name__}' for k, v in sorted(d.items())))";
    let out = std::process::Command::new("python3")
        .args(["-c", script])
        .arg(path)
        .output()
        .ok()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() && stderr.contains("No module named") {
        return None;
    }
    assert!(out.status.success(), "PyYAML refused the file: {stderr}");
    Some(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn csv_rate_input_matches_nbs14_and_keeps_the_contract() {
    let input = format!("{DATA}/allan/nbs14/nbs14_1000pt_freq.txt");
    let v = json_of(&driftfuse(&["--input", &input, "--rate", "1", "--json"]));
    assert_eq!(v["deviation"], "oadev");
    assert_eq!(v["rate_hz"], 1.0);
    assert_eq!(v["n_samples"], 1000);
    // NIST SP 1065 published OADEV at tau = 1 s (m = 1).
    let p = point(&v, 1);
    assert!(rel(p["dev"].as_f64().unwrap(), 2.922319e-1) < 1e-4, "{p}");
    assert_eq!(p["n"], 999);
    for key in ["tau_s", "m", "n", "dev", "ci_low", "ci_high"] {
        assert!(p.get(key).is_some(), "point lacks {key}");
    }
    assert!(p["ci_low"].as_f64().unwrap() < p["dev"].as_f64().unwrap());
    let c = &v["coefficients"];
    assert_eq!(c["method"], "ieee");
    for key in [
        "q_urad",
        "n_deg_rt_h",
        "b_deg_h",
        "k_deg_h_rt_h",
        "r_deg_h2",
    ] {
        assert!(c[key].as_f64().is_some(), "coefficients lack {key}: {c}");
    }
    // The B that ranks: the slope-line reading at the flat bottom, inside tau <= T/10, with
    // the tau, EDF and interval of the point it was read at.
    assert_eq!(v["primary_method"], "slope_line");
    assert_eq!(v["confidence"], 0.683);
    let s = &v["coefficients_slope_line"];
    assert_eq!(s["method"], "slope_line");
    assert_eq!(s["window_tau_max_s"], 100.0);
    let b = s["b_deg_h"].as_f64().expect("a slope-line B");
    let tau_b = s["tau_read_s"][2].as_f64().expect("the tau B was read at");
    assert!(tau_b <= 100.0, "{s}");
    let at = v["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["tau_s"].as_f64() == Some(tau_b))
        .expect("B is read at a curve point");
    let ff = driftfuse_allan::FLICKER_FACTOR;
    assert!(rel(b, at["dev"].as_f64().unwrap() / ff) < 1e-12, "{s}");
    // It is the window's minimum.
    for p in v["points"].as_array().unwrap() {
        if p["tau_s"].as_f64().unwrap() <= 100.0 {
            assert!(p["dev"].as_f64().unwrap() >= at["dev"].as_f64().unwrap());
        }
    }
    let ci = s["b_ci_deg_h"].as_array().expect("B's interval");
    assert!(rel(ci[0].as_f64().unwrap(), at["ci_low"].as_f64().unwrap() / ff) < 1e-12);
    assert!(
        rel(
            ci[1].as_f64().unwrap(),
            at["ci_high"].as_f64().unwrap() / ff
        ) < 1e-12
    );
    assert_eq!(s["b_edf"], at["edf"]);
    assert!(s["b_at_window_edge"].is_boolean(), "{s}");
    // Deterministic: same input, same bytes.
    let first = driftfuse(&["--input", &input, "--rate", "1", "--json"]);
    let again = driftfuse(&["--input", &input, "--rate", "1", "--json"]);
    assert_eq!(first.stdout, again.stdout);
}

#[test]
fn angle_input_and_other_deviations() {
    let input = format!("{DATA}/allan/phasedat/PHASE.DAT");
    let v = json_of(&driftfuse(&[
        "--input",
        &input,
        "--rate",
        "1",
        "--kind",
        "angle",
        "--unit",
        "deg/s",
        "--deviation",
        "mdev",
        "--taus",
        "decade",
        "--json",
    ]));
    assert_eq!(v["deviation"], "mdev");
    // NBS14-1000 published MDEV at tau = 10 s.
    assert!(rel(point(&v, 10)["dev"].as_f64().unwrap(), 6.172376e-2) < 1e-4);
    let ms: Vec<u64> = v["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["m"].as_u64().unwrap())
        .collect();
    assert_eq!(ms, vec![1, 2, 4, 10, 20, 40, 100, 200]);
}

#[test]
fn ci_and_fit_window_options() {
    let input = format!("{DATA}/allan/nbs14/nbs14_1000pt_freq.txt");
    let g = json_of(&driftfuse(&["--input", &input, "--rate", "1", "--json"]));
    let s = json_of(&driftfuse(&[
        "--input",
        &input,
        "--rate",
        "1",
        "--edf",
        "simple",
        "--confidence",
        "0.95",
        "--fit-tau-max",
        "16",
        "--json",
    ]));
    assert_eq!(point(&g, 1)["dev"], point(&s, 1)["dev"]);
    let width = |v: &serde_json::Value| {
        let p = point(v, 4);
        p["ci_high"].as_f64().unwrap() - p["ci_low"].as_f64().unwrap()
    };
    assert!(
        width(&s) > 1.5 * width(&g),
        "95 % intervals are wider than 68 %"
    );
    assert_eq!(s["coefficients"]["tau_max_s"], 16.0);
    // The slope-line reading uses the same window.
    let sl = &s["coefficients_slope_line"];
    assert_eq!(sl["window_tau_max_s"], 16.0);
    assert!(sl["tau_read_s"][2].as_f64().unwrap() <= 16.0, "{sl}");
    assert_eq!(s["confidence"], 0.95);
}

#[test]
fn plot_is_written_atomically() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("allan.svg");
    let input = format!("{DATA}/allan/nbs14/nbs14_1000pt_freq.txt");
    let out = driftfuse(&[
        "--input",
        &input,
        "--rate",
        "1",
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("</svg>"));
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no temp file left"
    );
    // The table leads with the B that ranks (slope line, flat bottom), says why, then the
    // IEEE fit.
    let table = String::from_utf8_lossy(&out.stdout);
    let b = table
        .find("B (ranks; flat bottom")
        .expect("slope-line B line");
    let why = table.find("why this B").expect("the reason line");
    let ieee = table.find("IEEE fit (OADEV").expect("IEEE fit block");
    assert!(b < why && why < ieee, "{table}");
    assert!(!table.contains("primary"), "{table}");
}

#[test]
fn gaps_are_an_error_or_split() {
    let input = format!("{DATA}/allan/gradev/y_gap.dat");
    let out = driftfuse(&[
        "--input", &input, "--rate", "1", "--kind", "angle", "--json",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sample 400") && err.contains("split"), "{err}");
    let v = json_of(&driftfuse(&[
        "--input", &input, "--rate", "1", "--kind", "angle", "--gaps", "split", "--json",
    ]));
    assert_eq!(v["segments"], 2);
    assert_eq!(v["n_used"], 800);
    assert!(!String::from_utf8_lossy(
        &driftfuse(&[
            "--input", &input, "--rate", "1", "--kind", "angle", "--gaps", "split", "--json"
        ])
        .stdout
    )
    .contains("NaN"));
}

#[test]
fn csv_header_and_column_choice() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("gyro.csv");
    let mut text = String::from("t_s,rate_dph,temp_c\n");
    let y = driftfuse_allan::synth::rate_dph(
        &driftfuse_allan::synth::NoiseSpec {
            n_deg_rt_h: 0.01,
            ..Default::default()
        },
        10.0,
        5000,
        1,
    );
    for (i, v) in y.iter().enumerate() {
        text.push_str(&format!("{},{v:?},25.0\n", i as f64 / 10.0));
    }
    std::fs::write(&csv, text).unwrap();
    let p = csv.to_str().unwrap();
    let out = driftfuse(&["--input", p, "--rate", "10"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("rate_dph") && err.contains("--column"),
        "{err}"
    );
    let v = json_of(&driftfuse(&[
        "--input", p, "--rate", "10", "--column", "rate_dph", "--json",
    ]));
    assert_eq!(v["n_samples"], 5000);
    // The same numbers in rad/s give the same coefficients.
    let v2 = json_of(&driftfuse(&[
        "--input", p, "--rate", "10", "--column", "1", "--unit", "deg/h", "--json",
    ]));
    assert_eq!(v["coefficients"], v2["coefficients"]);
}

#[test]
fn parquet_input() {
    // polars-io's writer: the same crate the CLI reads Parquet with.
    use polars::prelude::{Column, DataFrame};
    use polars_io::parquet::write::ParquetWriter;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rate.parquet");
    let freq: Vec<f64> =
        std::fs::read_to_string(format!("{DATA}/allan/nbs14/nbs14_1000pt_freq.txt"))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(|l| l.trim().parse().unwrap())
            .collect();
    let mut df = DataFrame::new(freq.len(), vec![Column::new("rate".into(), freq)]).unwrap();
    let f = std::fs::File::create(&path).unwrap();
    ParquetWriter::new(f).finish(&mut df).unwrap();
    let v = json_of(&driftfuse(&[
        "--input",
        path.to_str().unwrap(),
        "--rate",
        "1",
        "--column",
        "rate",
        "--json",
    ]));
    assert!(rel(point(&v, 1)["dev"].as_f64().unwrap(), 2.922319e-1) < 1e-4);
}

/// A (time, value) Parquet file: the value column is picked without `--column`, only it is
/// read, a null is a gap (an error by default, a segment boundary with `--gaps split`), and an
/// integer column is read as f64.
#[test]
fn parquet_time_value_columns_nulls_and_integers() {
    use polars::prelude::{Column, DataFrame};
    use polars_io::parquet::write::ParquetWriter;
    let dir = tempfile::tempdir().unwrap();
    let n = 2000usize;
    let y = driftfuse_allan::synth::rate_dph(
        &driftfuse_allan::synth::NoiseSpec {
            n_deg_rt_h: 0.01,
            ..Default::default()
        },
        10.0,
        n,
        3,
    );
    let t_ns: Vec<i64> = (0..n as i64).map(|i| i * 100_000_000).collect();
    let mut value: Vec<Option<f64>> = y.iter().copied().map(Some).collect();
    value[1000] = None;
    let path = dir.path().join("tv.parquet");
    let mut df = DataFrame::new(
        n,
        vec![
            Column::new("t_ns".into(), t_ns),
            Column::new("value".into(), value),
        ],
    )
    .unwrap();
    ParquetWriter::new(std::fs::File::create(&path).unwrap())
        .finish(&mut df)
        .unwrap();
    let p = path.to_str().unwrap();
    let out = driftfuse(&["--input", p, "--rate", "10", "--json"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sample 1000") && err.contains("split"),
        "{err}"
    );
    let v = json_of(&driftfuse(&[
        "--input", p, "--rate", "10", "--gaps", "split", "--json",
    ]));
    assert_eq!(v["segments"], 2);
    assert_eq!(v["n_used"], n - 1);

    // Integer pulse counts in a column of their own are cast to f64.
    let counts: Vec<i64> = (0..n as i64).map(|i| 1000 + (i * 7919) % 13).collect();
    let path = dir.path().join("counts.parquet");
    let mut df = DataFrame::new(n, vec![Column::new("pulses".into(), counts.clone())]).unwrap();
    ParquetWriter::new(std::fs::File::create(&path).unwrap())
        .finish(&mut df)
        .unwrap();
    let csv = dir.path().join("counts.csv");
    let text: String = counts.iter().map(|c| format!("{c}\n")).collect();
    std::fs::write(&csv, text).unwrap();
    let from_pq = json_of(&driftfuse(&[
        "--input",
        path.to_str().unwrap(),
        "--rate",
        "10",
        "--json",
    ]));
    let from_csv = json_of(&driftfuse(&[
        "--input",
        csv.to_str().unwrap(),
        "--rate",
        "10",
        "--json",
    ]));
    assert_eq!(from_pq["n_samples"], n);
    assert_eq!(from_pq["points"], from_csv["points"]);
}

#[test]
fn mcap_input() {
    let path = format!("{DATA}/mcap/rlg-fixtures/rlg_ros2_cdr.mcap");
    if !Path::new(&path).exists() {
        panic!("fixture {path} missing");
    }
    let v = json_of(&driftfuse(&[
        "--input",
        &path,
        "--rate",
        "100",
        "--topic",
        "/rlg/imu",
        "--field",
        "angular_velocity.z",
        "--unit",
        "rad/s",
        "--json",
    ]));
    assert_eq!(v["n_samples"], 1000);
    assert_eq!(v["unit"], "rad/s");
    let out = driftfuse(&["--input", &path, "--rate", "100"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--topic"));
}

/// Several fields of one MCAP topic are read in one pass; each axis gives what the same field
/// alone gives.
#[test]
fn mcap_axes_read_together_match_each_field_alone() {
    let path = format!("{DATA}/mcap/rlg-fixtures/rlg_ros2_cdr.mcap");
    let base = [
        "--input", &path, "--rate", "100", "--topic", "/rlg/imu", "--unit", "rad/s", "--json",
    ];
    let with = |field: &str| {
        let mut a = base.to_vec();
        a.extend(["--field", field]);
        json_of(&driftfuse(&a))
    };
    let all = with("angular_velocity.x,angular_velocity.z");
    assert_eq!(
        all["axis_order"],
        serde_json::json!(["angular_velocity.x", "angular_velocity.z"])
    );
    for f in ["angular_velocity.x", "angular_velocity.z"] {
        let one = with(f);
        assert_eq!(all["axes"][f]["n_samples"], one["n_samples"], "{f}");
        assert_eq!(all["axes"][f]["points"], one["points"], "{f}");
    }
}

#[test]
fn a_pulse_equivalent_turns_counts_into_deg_per_h() {
    let input = format!("{DATA}/allan/nbs14/nbs14_1000pt_freq.txt");
    // One pulse per sample at 1 Hz with q = 0.09 arcsec is 0.09 deg/h (1 deg/h = 1 arcsec/s), and
    // OADEV is linear in the samples: 0.09 x the NIST SP 1065 value at tau = 1 s.
    let v = json_of(&driftfuse(&[
        "--input",
        &input,
        "--rate",
        "1",
        "--pulse-equivalent-arcsec",
        "0.09",
        "--json",
    ]));
    assert!(rel(point(&v, 1)["dev"].as_f64().unwrap(), 0.09 * 2.922319e-1) < 1e-4);
    assert_eq!(v["pulse_equivalent_arcsec"], 0.09);
    assert_eq!(v["unit"], "deg/h");
    for (args, says) in [
        (
            vec!["--pulse-equivalent-arcsec", "0"],
            "--pulse-equivalent-arcsec",
        ),
        (
            vec!["--pulse-equivalent-arcsec", "0.09", "--unit", "rad/s"],
            "deg/h",
        ),
        (vec!["--unit", "furlong/fortnight"], "unknown rate unit"),
    ] {
        let mut all = vec!["--input", input.as_str(), "--rate", "1"];
        all.extend(args);
        let out = driftfuse(&all);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{says}: {err}");
    }
}

#[test]
fn a_simulator_log_supplies_its_rate_and_pulse_equivalent() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("tiny.toml");
    std::fs::write(&spec, common::TINY_SPEC).unwrap();
    let log = dir.path().join("tiny.mcap");
    let sim = Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .args([
            "sim",
            spec.to_str().unwrap(),
            "--duration",
            "20min",
            "-q",
            "--out",
        ])
        .arg(&log)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let log = log.to_str().unwrap();
    let base = [
        "--input",
        log,
        "--topic",
        "/rlg/gyro",
        "--field",
        "pulses",
        "--json",
    ];
    let out = driftfuse(&base);
    let from_file = json_of(&out);
    let notes = String::from_utf8_lossy(&out.stderr);
    assert!(notes.contains("driftfuse.sim metadata"), "{notes}");
    assert_eq!(from_file["rate_hz"], 10.0);
    assert_eq!(from_file["pulse_equivalent_arcsec"], 0.09);
    let mut explicit = base.to_vec();
    explicit.extend(["--rate", "10", "--pulse-equivalent-arcsec", "0.09"]);
    let given = json_of(&driftfuse(&explicit));
    assert_eq!(from_file["points"], given["points"]);
    // Another topic of the same file gets no defaults.
    let out = driftfuse(&["--input", log, "--topic", "/rlg/dither", "--field", "data"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rate"));
}

/// A minimal unchunked MCAP (header, one jsonschema channel `/a`, messages `{"v":k}` at `t_ns`,
/// data end, footer), written byte by byte so the test needs no writer.
fn tiny_mcap(stamps_ns: &[u64]) -> Vec<u8> {
    fn s(x: &[u8]) -> Vec<u8> {
        let mut o = (x.len() as u32).to_le_bytes().to_vec();
        o.extend_from_slice(x);
        o
    }
    fn rec(op: u8, body: &[u8]) -> Vec<u8> {
        let mut o = vec![op];
        o.extend_from_slice(&(body.len() as u64).to_le_bytes());
        o.extend_from_slice(body);
        o
    }
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let mut out = MAGIC.to_vec();
    out.extend(rec(1, &[s(b""), s(b"x")].concat()));
    let schema = [
        1u16.to_le_bytes().to_vec(),
        s(b"S"),
        s(b"jsonschema"),
        s(b"{}"),
    ]
    .concat();
    out.extend(rec(3, &schema));
    let channel = [
        1u16.to_le_bytes().to_vec(),
        1u16.to_le_bytes().to_vec(),
        s(b"/a"),
        s(b"json"),
        0u32.to_le_bytes().to_vec(),
    ]
    .concat();
    out.extend(rec(4, &channel));
    for (i, &t) in stamps_ns.iter().enumerate() {
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend_from_slice(&(i as u32).to_le_bytes());
        body.extend_from_slice(&t.to_le_bytes());
        body.extend_from_slice(&t.to_le_bytes());
        body.extend_from_slice(format!("{{\"v\":{}}}", (i * 7919) % 13).as_bytes());
        out.extend(rec(5, &body));
    }
    out.extend(rec(15, &0u32.to_le_bytes()));
    let footer = [
        0u64.to_le_bytes().to_vec(),
        0u64.to_le_bytes().to_vec(),
        0u32.to_le_bytes().to_vec(),
    ]
    .concat();
    out.extend(rec(2, &footer));
    out.extend_from_slice(MAGIC);
    out
}

#[test]
fn mcap_with_huge_timestamp_gaps_is_refused_not_allocated() {
    let dir = tempfile::tempdir().unwrap();
    // Six messages 9e8 s apart at 1 Hz: the NaN fill would be 4.5e9 samples (36 GB).
    let far = dir.path().join("far.mcap");
    let stamps: Vec<u64> = (0..6).map(|i| i * 900_000_000 * 1_000_000_000).collect();
    std::fs::write(&far, tiny_mcap(&stamps)).unwrap();
    let out = driftfuse(&[
        "--input",
        far.to_str().unwrap(),
        "--rate",
        "1",
        "--topic",
        "/a",
        "--field",
        "v",
        "--gaps",
        "split",
        "--json",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("huge gaps") && err.contains("--rate"), "{err}");

    // Small gaps are still filled and split: 3 x 400 messages at 1 Hz with two 10 s holes.
    let near = dir.path().join("near.mcap");
    let stamps: Vec<u64> = (0..1200u64)
        .map(|i| (i + 10 * (i / 400)) * 1_000_000_000)
        .collect();
    std::fs::write(&near, tiny_mcap(&stamps)).unwrap();
    let v = json_of(&driftfuse(&[
        "--input",
        near.to_str().unwrap(),
        "--rate",
        "1",
        "--topic",
        "/a",
        "--field",
        "v",
        "--gaps",
        "split",
        "--json",
    ]));
    assert_eq!(v["segments"], 3);
    assert_eq!(v["n_used"], 1200);
}

#[test]
fn fit_window_weighting_and_tau_stop_flags() {
    let input = format!("{DATA}/allan/nbs14/nbs14_1000pt_freq.txt");
    let d = json_of(&driftfuse(&["--input", &input, "--rate", "1", "--json"]));
    let c = &d["coefficients"];
    // Defaults: relative weighting, the window from the smallest tau to T/10, both ends the
    // default's, octave taus up to T/4.
    assert_eq!(c["weighting"], "relative");
    assert_eq!(c["convention"], "ieee952");
    assert_eq!(c["deviation"], "oadev");
    assert_eq!(c["window"]["tau_min_source"], "default");
    assert_eq!(c["window"]["tau_max_source"], "default");
    assert_eq!(c["window"]["tau_max_s"], 100.0);
    assert!(c["reduced_chi2"].as_f64().is_some(), "{c}");
    assert!(c["rms_relative_misfit"].as_f64().is_some(), "{c}");
    assert!(c["fit_poor"].is_boolean(), "{c}");
    assert_eq!(d["tau_stop"], "quarter");
    let max_m = |v: &serde_json::Value| {
        v["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["m"].as_u64().unwrap())
            .max()
            .unwrap()
    };
    assert_eq!(max_m(&d), 128);
    // Both ends given, the upper one past T/10 and used as given; EDF weighting; taus to N/2.
    let v = json_of(&driftfuse(&[
        "--input",
        &input,
        "--rate",
        "1",
        "--fit-tau-min",
        "4",
        "--fit-tau-max",
        "300",
        "--fit-weighting",
        "edf",
        "--tau-stop",
        "half",
        "--json",
    ]));
    assert_eq!(v["tau_stop"], "half");
    assert_eq!(
        max_m(&v),
        256,
        "half-length octaves reach floor(N/2)'s octave"
    );
    let c = &v["coefficients"];
    assert_eq!(c["weighting"], "edf");
    assert_eq!(c["window"]["tau_min_s"], 4.0);
    assert_eq!(c["window"]["tau_max_s"], 300.0);
    assert_eq!(c["window"]["tau_min_source"], "user");
    assert_eq!(c["window"]["tau_max_source"], "user");
    assert!(c["tau_min_s"].as_f64().unwrap() >= 4.0, "{c}");
    let hi = c["tau_max_s"].as_f64().unwrap();
    assert!(hi > 100.0 && hi <= 300.0, "past T/10: {c}");
    let s = &v["coefficients_slope_line"];
    assert_eq!(s["window"], c["window"]);
    assert_eq!(s["window_tau_max_s"], 300.0);
    // The table says the same.
    let out = driftfuse(&["--input", &input, "--rate", "1", "--fit-tau-min", "4"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("reduced chi2") && text.contains("fit_poor"),
        "{text}"
    );
    assert!(
        text.contains("tau 4.000e0 (given)..1.000e2 s (default)"),
        "{text}"
    );
    assert!(text.contains("relative weighting"), "{text}");
    // An empty window is refused up front.
    let out = driftfuse(&[
        "--input",
        &input,
        "--rate",
        "1",
        "--fit-tau-min",
        "50",
        "--fit-tau-max",
        "10",
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("--fit-tau-min 50 s is above --fit-tau-max 10 s"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Issue 22: the navigation-filter parameters in `--json` and the Kalibr YAML of
/// `--filter-yaml`, on white noise + rate random walk of known density (N = 0.01 deg/sqrt(h),
/// K = 0.05 deg/h^1.5, 100 Hz, 1 h).
#[test]
fn filter_parameters_in_json_and_kalibr_yaml() {
    use driftfuse_allan::synth::{rate_dph, NoiseSpec};
    let spec = NoiseSpec {
        n_deg_rt_h: 0.01,
        k_deg_h_rt_h: 0.05,
        ..NoiseSpec::default()
    };
    let y = rate_dph(&spec, 100.0, 360_000, 7);
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("white.csv");
    let text: String = y.iter().map(|v| format!("{v:e}\n")).collect();
    std::fs::write(&csv, text).unwrap();
    let yaml = dir.path().join("cfg/imu.yaml");
    let args = [
        "--input",
        csv.to_str().unwrap(),
        "--rate",
        "100",
        "--unit",
        "deg/h",
        "--json",
        "--filter-yaml",
        yaml.to_str().unwrap(),
        "--filter-inflation",
        "2",
        "--rostopic",
        "/imu/data",
    ];
    let v = json_of(&driftfuse(&args));
    let f = &v["filter"];
    let truth = 0.01 / 60.0 * std::f64::consts::PI / 180.0; // rad/s/sqrt(Hz)
    let d = &f["noise_density_rad_s_sqrt_hz"];
    let value = d["value"].as_f64().unwrap();
    assert!(rel(value, truth) < 0.05, "density {value} vs {truth}");
    let hi = d["ci_high"].as_f64().unwrap();
    assert!(d["ci_low"].as_f64().unwrap() <= value && value <= hi);
    assert_eq!(d["conservative"].as_f64().unwrap(), 2.0 * hi);
    let sd = f["noise_discrete_rad_s"]["value"].as_f64().unwrap();
    assert!(
        rel(sd, value * 10.0) < 1e-12,
        "per-sample sigma = density * sqrt(100 Hz)"
    );
    assert_eq!(f["inflation"].as_f64(), Some(2.0));
    assert!(v["filter_note"].is_null());

    let text = std::fs::read_to_string(&yaml).unwrap();
    // What Kalibr and OpenVINS do with it: PyYAML's safe_load, every figure a float.
    match pyyaml_types(&yaml) {
        Some(types) => assert_eq!(
            types,
            "gyroscope_noise_density:float gyroscope_random_walk:float rostopic:str update_rate:float"
        ),
        None => eprintln!("skipped the PyYAML check: no python3 with yaml"),
    }
    let mut keys = std::collections::BTreeMap::new();
    for line in text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && l.contains(':'))
    {
        let (k, val) = line.split_once(':').unwrap();
        let val = val.split('#').next().unwrap_or_default();
        keys.insert(k.trim().to_string(), val.trim().to_string());
    }
    let names: Vec<&str> = keys.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "gyroscope_noise_density",
            "gyroscope_random_walk",
            "rostopic",
            "update_rate"
        ]
    );
    let written: f64 = keys["gyroscope_noise_density"].parse().unwrap();
    assert!(rel(written, 2.0 * hi) < 1e-6, "{written} vs {}", 2.0 * hi);
    assert!(keys["rostopic"].contains("/imu/data"));
    assert_eq!(keys["update_rate"].parse::<f64>().unwrap(), 100.0);

    // An inflation below 1 is refused before anything is written.
    let bad = dir.path().join("bad.yaml");
    let mut a = args.to_vec();
    a[8] = bad.to_str().unwrap();
    a[10] = "0.5";
    let out = driftfuse(&a);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--filter-inflation"));
    assert!(!bad.exists());
}

/// Issue 22: several axes of one gyro (`--column gx,gy,gz`) give per-axis figures under `axes`,
/// the worst of each filter figure under `filter_worst_axis`, and the YAML carries the worst.
#[test]
fn several_axes_give_per_axis_figures_and_the_worst_in_the_yaml() {
    use driftfuse_allan::synth::{rate_dph, NoiseSpec};
    let axis = |n: f64, seed: u64| {
        let spec = NoiseSpec {
            n_deg_rt_h: n,
            k_deg_h_rt_h: 0.05,
            ..NoiseSpec::default()
        };
        rate_dph(&spec, 50.0, 90_000, seed)
    };
    let (x, y, z) = (axis(0.01, 1), axis(0.03, 2), axis(0.02, 3));
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("imu.csv");
    let mut text = String::from("gx,gy,gz\n");
    for i in 0..x.len() {
        text.push_str(&format!("{:e},{:e},{:e}\n", x[i], y[i], z[i]));
    }
    std::fs::write(&csv, text).unwrap();
    let yaml = dir.path().join("imu.yaml");
    let v = json_of(&driftfuse(&[
        "--input",
        csv.to_str().unwrap(),
        "--rate",
        "50",
        "--column",
        "gx,gy,gz",
        "--json",
        "--filter-yaml",
        yaml.to_str().unwrap(),
    ]));
    assert_eq!(v["axis_order"], serde_json::json!(["gx", "gy", "gz"]));
    let density = |a: &str| {
        v["axes"][a]["filter"]["noise_density_rad_s_sqrt_hz"]["value"]
            .as_f64()
            .unwrap()
    };
    let rad = std::f64::consts::PI / 180.0 / 60.0;
    for (a, n) in [("gx", 0.01), ("gy", 0.03), ("gz", 0.02)] {
        assert!(
            rel(density(a), n * rad) < 0.05,
            "{a}: {} vs {}",
            density(a),
            n * rad
        );
    }
    let w = &v["filter_worst_axis"];
    assert_eq!(w["from_axis"][1], "gy");
    let worst = w["noise_density_conservative_rad_s_sqrt_hz"]
        .as_f64()
        .unwrap();
    let gy_hi = v["axes"]["gy"]["filter"]["noise_density_rad_s_sqrt_hz"]["conservative"]
        .as_f64()
        .unwrap();
    assert_eq!(worst, gy_hi);
    let written = std::fs::read_to_string(&yaml).unwrap();
    let line = written
        .lines()
        .find(|l| l.starts_with("gyroscope_noise_density:"))
        .unwrap();
    let value: f64 = line
        .split(':')
        .nth(1)
        .unwrap()
        .split('#')
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(rel(value, worst) < 1e-6, "{value} vs {worst}");
}
