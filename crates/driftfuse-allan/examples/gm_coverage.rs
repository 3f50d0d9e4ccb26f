//! How often the Gauss-Markov confidence intervals hold the truth, on synthetic gyros with a
//! known bias: white 0.05 deg/sqrt(h), random walk 0.3 deg/h^1.5 and a Gauss-Markov bias of
//! sigma 1 deg/h, tau_c 300 s (`--tau-c`), 2^20 samples at 10 Hz (the unit tests' series), for
//! each seed and each octave correlation of the draws.
//!
//! `cargo run --release -p driftfuse-allan --example gm_coverage -- --seeds 1-12 --r 0,0.5,0.7`
//! prints, per r, how many seeds' 95 % intervals held sigma and tau_c, and the median width.

use driftfuse_allan::synth::{gauss_markov, rate_dph, NoiseSpec};
use driftfuse_allan::{
    analyze, filter_params, fit_ieee, AllanOptions, DataKind, FilterOptions, FitOptions, RateUnit,
};

const RATE_HZ: f64 = 10.0;

fn series(seed: u64, tau_c_s: f64) -> Vec<f64> {
    let n = 1 << 20;
    let spec = NoiseSpec {
        n_deg_rt_h: 0.05,
        k_deg_h_rt_h: 0.3,
        ..Default::default()
    };
    let mut y = rate_dph(&spec, RATE_HZ, n, seed);
    let g = gauss_markov(n, 1.0, tau_c_s, RATE_HZ, seed + 100);
    y.iter_mut().zip(&g).for_each(|(a, b)| *a += b);
    y
}

fn range(s: &str) -> Vec<u64> {
    match s.split_once('-') {
        Some((a, b)) => (a.parse().unwrap_or(1)..=b.parse().unwrap_or(12)).collect(),
        None => s.split(',').filter_map(|v| v.parse().ok()).collect(),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let get = |flag: &str, default: &str| -> String {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
            .unwrap_or_else(|| default.to_string())
    };
    let seeds = range(&get("--seeds", "1-12"));
    let tau_c: f64 = get("--tau-c", "300").parse()?;
    let rs: Vec<f64> = get("--r", "0,0.5,0.7,0.8")
        .split(',')
        .filter_map(|v| v.parse().ok())
        .collect();
    let dph = std::f64::consts::PI / 180.0 / 3600.0; // rad/s per deg/h
    let curves: Vec<_> = seeds
        .iter()
        .map(|&s| {
            let c = analyze(
                &series(s, tau_c),
                DataKind::Rate,
                RATE_HZ,
                &AllanOptions::default(),
            )?;
            let k = fit_ieee(&c, RateUnit::DEG_PER_H, &FitOptions::default())?;
            Ok((c, k))
        })
        .collect::<Result<_, driftfuse_allan::AllanError>>()?;
    println!("seeds {seeds:?}, tau_c {tau_c} s");
    for r in rs {
        let opts = FilterOptions {
            gm_ci_octave_correlation: r,
            ..FilterOptions::default()
        };
        let (mut hs, mut ht) = (0, 0);
        let mut widths = Vec::new();
        for (c, k) in &curves {
            let f = filter_params(c, k, RateUnit::DEG_PER_H, &opts)?;
            let gm = f.gauss_markov;
            let (s, t) = (gm.sigma_rad_s, gm.tau_c_s);
            if s.ci_low <= dph && dph <= s.ci_high {
                hs += 1;
            }
            if t.ci_low <= tau_c && tau_c <= t.ci_high {
                ht += 1;
            }
            widths.push((s.ci_high - s.ci_low) / s.value);
        }
        widths.sort_by(f64::total_cmp);
        println!(
            "r = {r:.2}: sigma held on {hs} of {n}, tau_c on {ht} of {n}; median relative sigma width {:.3}",
            widths[widths.len() / 2],
            n = curves.len()
        );
    }
    Ok(())
}
