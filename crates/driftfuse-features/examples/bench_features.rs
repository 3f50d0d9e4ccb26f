//! Resampling benchmark: 100 Hz rows of 4 signals (gyro pulses, two thermometers, a current)
//! resampled to 1 s means, then 10 features derived and turned into a matrix. Prints wall time per
//! stage and peak resident memory (VmHWM, Linux).
//!
//! Run: `cargo run --release -p driftfuse-features --example bench_features [ROWS] [pulses|rate]`
//! (default 10 000 000 rows, the gyro as pulse counts; `rate` gives it as rad/s samples instead, the
//! `sensor_msgs/msg/Imu` form, resampled as a time-weighted mean).

use std::time::Instant;

use driftfuse_features::{
    derive, resample, DeriveOptions, FeatureExpr, GapFill, GyroSpec, RateUnit, ResampleSpec,
    TimeSpan,
};
use polars::prelude::{Column, DataFrame, NamedFrom, Series};

const FEATURES: [&str; 10] = [
    "T_a",
    "T_b",
    "I",
    "mean(T_a,T_b)",
    "mean(T_a,T_b)^2",
    "grad(T_a,T_b)",
    "d/dt(T_a)@10min",
    "d/dt(mean(T_a,T_b))@10min",
    "d/dt(I)@10min",
    "lag(T_a, 1min)",
];

/// A line of /proc/self/status in MiB (`VmHWM`, `VmRSS`), if readable.
fn status_mib(key: &str) -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn show(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_string(), |m| format!("{m:.0} MiB"))
}

/// Named signal frames, as `resample` takes them.
type Signals = Vec<(String, DataFrame)>;
type BoxError = Box<dyn std::error::Error>;

/// The four signals, 100 Hz, deterministic: gyro pulses (or, with `as_rate`, the same motion
/// as rad/s samples), two thermometers on a slow sine and a current; and the gyro's spec.
fn synthetic_signals(rows: usize, as_rate: bool) -> Result<(Signals, GyroSpec), BoxError> {
    // Deterministic synthetic data: 100 Hz, one shared time column (polars columns are shared, not
    // copied, between the four frames).
    let t: Vec<i64> = (0..rows as i64).map(|i| i * 10_000_000).collect();
    let mut rng = driftfuse_core::rng::SplitMix64::new(0x9E37_79B9_7F4A_7C15);
    let mut noise = move || rng.uniform() - 0.5;
    let mut pulses = Vec::with_capacity(rows);
    let mut t_a = Vec::with_capacity(rows);
    let mut t_b = Vec::with_capacity(rows);
    let mut current = Vec::with_capacity(rows);
    let mut carry = 0.0;
    for (i, _) in t.iter().enumerate() {
        let s = i as f64 * 0.01;
        let temp = 20.0 + 15.0 * (s / 20_000.0).sin();
        // 10 deg/h plus thermal drift, 1e-4 deg per pulse, 10 ms per sample.
        carry += (10.0 + 0.05 * temp) / 3600.0 * 0.01 / 1e-4 + noise() * 0.5;
        let whole = carry.floor();
        carry -= whole;
        pulses.push(whole);
        t_a.push(temp + noise() * 0.01);
        t_b.push(temp - 0.5 + noise() * 0.01);
        current.push(1.0 + 0.001 * temp + noise() * 1e-4);
    }
    let time = Column::from(Series::new("t_ns".into(), t));
    let signal =
        |name: &str, v: Vec<f64>| -> Result<(String, DataFrame), Box<dyn std::error::Error>> {
            let df = DataFrame::new(rows, vec![time.clone(), Column::new("value".into(), v)])?;
            Ok((name.to_string(), df))
        };
    let pe_deg = 1e-4;
    let gyro = if as_rate {
        // pulses × pulse equivalent (rad) / 10 ms.
        let k = pe_deg * std::f64::consts::PI / 180.0 / 0.01;
        pulses.iter_mut().for_each(|p| *p *= k);
        GyroSpec::rate("gyro_pulses", RateUnit::RAD_PER_S, 10.0)
    } else {
        GyroSpec::pulses("gyro_pulses", pe_deg, 10.0)
    };
    let signals = vec![
        signal("gyro_pulses", pulses)?,
        signal("T_a", t_a)?,
        signal("T_b", t_b)?,
        signal("I", current)?,
    ];
    Ok((signals, gyro))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rows: usize = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 10_000_000,
    };
    let as_rate = match std::env::args().nth(2).as_deref() {
        None | Some("pulses") => false,
        Some("rate") => true,
        Some(other) => return Err(format!("gyro form `{other}`: use pulses or rate").into()),
    };
    let t0 = Instant::now();
    let (signals, gyro) = synthetic_signals(rows, as_rate)?;
    let build_s = t0.elapsed().as_secs_f64();
    let input_hwm = status_mib("VmHWM");
    // Reset the peak so the figure below is the pipeline's own peak on top of its input.
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();

    let spec = ResampleSpec {
        period: TimeSpan::parse("1s")?,
        coverage_min_fraction: 0.9,
        max_gap: TimeSpan::parse("5s")?,
        fill: GapFill::Hold,
        gyro,
    };
    let features: Vec<FeatureExpr> = FEATURES
        .iter()
        .map(|f| FeatureExpr::parse(f))
        .collect::<Result<_, _>>()?;

    let t1 = Instant::now();
    let aligned = resample(&signals, &spec)?;
    let resample_s = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let table = derive(&aligned, &features, &DeriveOptions::default())?;
    let derive_s = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    let (x, _t_ns) = table.to_matrix(&FEATURES)?;
    let y = table.target_dph()?;
    let matrix_s = t3.elapsed().as_secs_f64();
    let total = resample_s + derive_s + matrix_s;

    println!(
        "bench_features: {rows} rows x 4 signals at 100 Hz -> 1 s grid, {} features, gyro as {}",
        FEATURES.len(),
        if as_rate { "rad/s" } else { "pulses" }
    );
    println!(
        "  input build (not timed below): {build_s:.3} s, VmHWM {}",
        show(input_hwm)
    );
    println!(
        "  resample: {resample_s:.3} s ({:.1} M rows/s over 4 signals), {} bins kept of {}",
        4.0 * rows as f64 / resample_s / 1e6,
        aligned.gap_report.kept_bins,
        aligned.gap_report.grid_bins
    );
    println!(
        "  derive:   {derive_s:.3} s, {} rows kept of {}",
        table.report.output_rows, table.report.input_rows
    );
    println!(
        "  matrix:   {matrix_s:.3} s, {} x {}, target mean {:.4} deg/h",
        x.nrows(),
        x.ncols(),
        y.mean().unwrap_or(f64::NAN)
    );
    println!("  total:    {total:.3} s");
    if reset {
        println!(
            "  peak resident during resample+derive (VmHWM after reset): {}; VmRSS now {}",
            show(status_mib("VmHWM")),
            show(status_mib("VmRSS"))
        );
    } else {
        println!(
            "  peak resident (VmHWM, includes input): {}",
            show(status_mib("VmHWM"))
        );
    }
    Ok(())
}
