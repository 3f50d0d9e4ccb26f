//! Training-time and apply-time features are the same bits on the same data.
//!
//! Training: the pipeline's path, `read_signals` then one `resample` and one `derive` over the
//! whole log. Apply: the same samples through [`Engine`], in log-time order, chunk by chunk
//! (chunks of 7 min, which no window divides), with one `FeatureStream` across them. The log is
//! a simulated chamber run with two holes cut into it (the gyro for a minute, a thermometer for
//! two), so warm-up, gap-dropped bins and windows across holes are all exercised.

use driftfuse_apply::{Engine, EngineSpec, Row};
use driftfuse_features::{
    derive, resample, DeriveOptions, FeatureExpr, GapFill, GyroSpec, ResampleSpec, TimeSpan,
};
use driftfuse_mcap::{read_signals, ReadOptions, SignalSpec};
use polars::prelude::{BooleanChunked, DataFrame};

const SPEC: &str = r#"name = "bits"
seed = 5
duration = "90min"
[rates]
gyro_hz = 10.0
[[chamber.segment]]
hold = "10min"
[[chamber.segment]]
ramp_to_celsius = 45.0
rate_celsius_per_min = 1.0
[[chamber.segment]]
hold = "55min"
"#;

const MIN: i64 = 60_000_000_000;

fn cut(frame: &DataFrame, from: i64, to: i64) -> DataFrame {
    let t = frame.column("t_ns").unwrap().i64().unwrap();
    let mask: BooleanChunked = t.iter().map(|v| v.map(|v| v < from || v >= to)).collect();
    frame.filter(&mask).unwrap()
}

fn col_i64(f: &DataFrame, c: &str) -> Vec<i64> {
    f.column(c)
        .unwrap()
        .i64()
        .unwrap()
        .into_no_null_iter()
        .collect()
}

fn col_f64(f: &DataFrame, c: &str) -> Vec<f64> {
    f.column(c)
        .unwrap()
        .f64()
        .unwrap()
        .into_no_null_iter()
        .collect()
}

/// A simulated log's (seed 5) gyro, T_a, T_b and I as frames, with a gap cut into the gyro
/// (30-31 min) and into T_a (50-52 min).
fn simulated_frames(dir: &std::path::Path) -> Vec<(String, DataFrame)> {
    let log = dir.join("bits.mcap");
    let spec = driftfuse_sim::DatasetSpec::from_toml_str(SPEC).unwrap();
    driftfuse_sim::simulate(
        &spec,
        5,
        &driftfuse_sim::SimOptions::default(),
        &log,
        &mut |_| {},
    )
    .unwrap();
    let specs = vec![
        SignalSpec::new("gyro", "/rlg/gyro", "pulses"),
        SignalSpec::new("T_a", "/rlg/temperature/cavity_a", "temperature"),
        SignalSpec::new("T_b", "/rlg/temperature/cavity_b", "temperature"),
        SignalSpec::new("I", "/rlg/photodiode", "data"),
    ];
    let set = read_signals(&log, &specs, &ReadOptions::default()).unwrap();
    let mut frames: Vec<(String, DataFrame)> = set
        .signals
        .iter()
        .map(|s| (s.spec.name.clone(), s.frame.clone()))
        .collect();
    frames[0].1 = cut(&frames[0].1, 30 * MIN, 31 * MIN);
    frames[1].1 = cut(&frames[1].1, 50 * MIN, 52 * MIN);

    frames
}

/// Apply's path: the frames' samples in log-time order through the engine, 7-minute chunks.
fn streamed(
    frames: &[(String, DataFrame)],
    rs: &ResampleSpec,
    features: &[FeatureExpr],
    options: &DeriveOptions,
) -> Vec<Row> {
    let mut engine = Engine::new(EngineSpec {
        resample: rs.clone(),
        signals: vec!["T_a".into(), "T_b".into(), "I".into()],
        features: features.to_vec(),
        derive: options.clone(),
        chunk: TimeSpan::parse("7min").unwrap(),
    })
    .unwrap();
    let mut samples: Vec<(i64, usize, f64)> = Vec::new();
    for (j, (_, f)) in frames.iter().enumerate() {
        for (t, v) in col_i64(f, "t_ns").into_iter().zip(col_f64(f, "value")) {
            samples.push((t, j, v));
        }
    }
    samples.sort_by_key(|s| (s.0, s.1));
    let mut rows: Vec<Row> = Vec::new();
    for (t, j, v) in samples {
        engine.advance(t, &mut rows).unwrap();
        engine.push(j, t, v);
    }
    engine.finish(&mut rows).unwrap();

    rows
}

#[test]
fn chunked_streaming_features_are_the_whole_log_bits() {
    let dir = tempfile::tempdir().unwrap();
    let frames = simulated_frames(dir.path());
    let rs = ResampleSpec {
        period: TimeSpan::parse("1s").unwrap(),
        coverage_min_fraction: 0.5,
        max_gap: TimeSpan::parse("30s").unwrap(),
        fill: GapFill::Hold,
        gyro: GyroSpec::pulses("gyro", 0.09 / 3600.0, 7.0),
    };
    let mut options = DeriveOptions::default();
    options
        .define
        .insert("T".into(), FeatureExpr::parse("mean(T_a, T_b)").unwrap());
    let features: Vec<FeatureExpr> = [
        "T",
        "T^2",
        "d/dt(T)@5min",
        "d/dt(T)@10min",
        "grad(T_a,T_b)",
        "I",
        "d/dt(I)@10min",
        "lag(T, 1min)",
    ]
    .iter()
    .map(|f| FeatureExpr::parse(f).unwrap())
    .collect();

    // Training's path: the whole log at once.
    let aligned = resample(&frames, &rs).unwrap();
    let table = derive(&aligned, &features, &options).unwrap();
    let kept_t = table.times_ns().unwrap();
    let want: Vec<Vec<f64>> = table
        .features
        .iter()
        .map(|f| col_f64(&table.frame, f))
        .collect();
    let want_rate = table.rate_dph().unwrap();
    assert!(table.report.output_rows > 3000, "{:?}", table.report);
    assert!(aligned.gap_report.dropped_low_coverage + aligned.gap_report.dropped_gap > 100);

    let rows = streamed(&frames, &rs, &features, &options);

    let defined: Vec<&Row> = rows.iter().filter(|r| r.defined()).collect();
    assert_eq!(defined.len(), kept_t.len(), "defined rows");
    for (i, r) in defined.iter().enumerate() {
        assert_eq!(r.t_ns, kept_t[i]);
        assert_eq!(
            r.rate_dph.map(f64::to_bits),
            Some(want_rate[i].to_bits()),
            "rate at {}",
            r.t_ns
        );
        for (j, w) in want.iter().enumerate() {
            assert_eq!(
                r.features[j].to_bits(),
                w[i].to_bits(),
                "{} at t = {}: apply {} vs training {}",
                table.features[j],
                r.t_ns,
                r.features[j],
                w[i]
            );
        }
    }
    // Every bin from the first row on is reported once, dropped ones as holes.
    let all_t = col_i64(&aligned.frame, "t_ns");
    assert_eq!(rows.first().map(|r| r.t_ns), all_t.first().copied());
    assert!(rows
        .windows(2)
        .all(|w| w[1].t_ns - w[0].t_ns == 1_000_000_000));
    let present: Vec<i64> = rows
        .iter()
        .filter(|r| r.rate_dph.is_some())
        .map(|r| r.t_ns)
        .collect();
    assert_eq!(present, all_t);
}
