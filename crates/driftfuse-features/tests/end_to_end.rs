//! From pulses and a thermometer to a feature matrix whose least-squares fit recovers the drift law
//! the pulses were generated from: checks the rate conversion, the grid and the slope together.

use driftfuse_features::{
    derive, resample, DeriveOptions, FeatureExpr, GapFill, GyroSpec, ResampleSpec, SlopeWindow,
    TimeSpan,
};
use polars::prelude::{Column, DataFrame};

const PE_DEG: f64 = 1e-6;
const REF_DPH: f64 = 9.7;
const A_PER_C: f64 = 0.02;
const B_PER_C_PER_S: f64 = 3.0;

fn temperature(t_s: f64) -> f64 {
    20.0 + 10.0 * (2.0 * std::f64::consts::PI * t_s / 3600.0).sin()
}

fn temperature_rate(t_s: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI / 3600.0;
    10.0 * w * (w * t_s).cos()
}

/// Solve the 3x3 system `m x = v` by Gaussian elimination with partial pivoting.
fn solve3(mut m: [[f64; 3]; 3], mut v: [f64; 3]) -> [f64; 3] {
    for c in 0..3 {
        let p = (c..3)
            .max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))
            .unwrap_or(c);
        m.swap(c, p);
        v.swap(c, p);
        for r in c + 1..3 {
            let f = m[r][c] / m[c][c];
            let pivot = m[c];
            for (dst, src) in m[r].iter_mut().zip(pivot).skip(c) {
                *dst -= f * src;
            }
            v[r] -= f * v[c];
        }
    }
    let mut x = [0.0; 3];
    for r in (0..3).rev() {
        let s: f64 = (r + 1..3).map(|k| m[r][k] * x[k]).sum();
        x[r] = (v[r] - s) / m[r][r];
    }
    x
}

#[test]
fn least_squares_on_the_features_recovers_the_drift_law() {
    // 10 Hz for 2 h; the gyro's true rate follows rate = REF + A*T + B*dT/dt, quantised to pulses
    // with the remainder carried, as a real counter does.
    let dt_s = 0.1;
    let n = 72_000;
    let t_ns: Vec<i64> = (0..n).map(|i| i * 100_000_000).collect();
    let mut carry = 0.0;
    let mut pulses = Vec::with_capacity(n as usize);
    let mut temp = Vec::with_capacity(n as usize);
    for i in 0..n {
        // The sample at t covers (t - dt, t]: use the rate at the interval's middle.
        let mid = (i as f64 - 0.5) * dt_s;
        let rate_dph = REF_DPH + A_PER_C * temperature(mid) + B_PER_C_PER_S * temperature_rate(mid);
        carry += rate_dph / 3600.0 * dt_s / PE_DEG;
        let whole = carry.floor();
        carry -= whole;
        pulses.push(whole);
        temp.push(temperature(i as f64 * dt_s));
    }
    let frame = |v: Vec<f64>| {
        DataFrame::new(
            n as usize,
            vec![
                Column::new("t_ns".into(), t_ns.clone()),
                Column::new("value".into(), v),
            ],
        )
        .expect("frame")
    };
    let signals = vec![
        ("gyro_pulses".to_string(), frame(pulses)),
        ("T_housing".to_string(), frame(temp)),
    ];
    let spec = ResampleSpec {
        period: TimeSpan::parse("10s").expect("period"),
        coverage_min_fraction: 0.95,
        max_gap: TimeSpan::parse("30s").expect("gap"),
        fill: GapFill::Hold,
        gyro: GyroSpec::pulses("gyro_pulses", PE_DEG, REF_DPH),
    };
    let aligned = resample(&signals, &spec).expect("resample");
    assert_eq!(aligned.gap_report.kept_bins, 720);
    let names = ["T_housing", "d/dt(T_housing)@1min"];
    let features: Vec<FeatureExpr> = names
        .iter()
        .map(|s| FeatureExpr::parse(s).expect("expr"))
        .collect();
    let options = DeriveOptions {
        slope: SlopeWindow::Centred,
        ..DeriveOptions::default()
    };
    let table = derive(&aligned, &features, &options).expect("derive");
    let (x, _) = table.to_matrix(&names).expect("matrix");
    let y = table.target_dph().expect("target");
    assert_eq!(x.nrows(), 714); // 3 bins either side lack a full centred window

    // Normal equations for y = c0 + c1*T + c2*dT/dt.
    let mut m = [[0.0; 3]; 3];
    let mut v = [0.0; 3];
    for (row, yi) in x.rows().into_iter().zip(y.iter()) {
        let r = [1.0, row[0], row[1]];
        for i in 0..3 {
            v[i] += r[i] * yi;
            for j in 0..3 {
                m[i][j] += r[i] * r[j];
            }
        }
    }
    let c = solve3(m, v);
    assert!(c[0].abs() < 2e-3, "intercept {}", c[0]);
    assert!((c[1] - A_PER_C).abs() < 1e-4, "T coefficient {}", c[1]);
    assert!(
        (c[2] - B_PER_C_PER_S).abs() < 0.03,
        "dT/dt coefficient {}",
        c[2]
    );
}
