//! Filter parameters from a curve another tool computed, against the figures two other tools
//! got from it and the parameters the series was made with.
//!
//! The curve (`tests/data/allan_variance_ros/sim_gyro_oadev.txt`, provenance in that folder's
//! README) is the gyro part of the `allan_variance.csv` that allan_variance_ros (ori-drs, C++)
//! wrote for an 11 000 s, 400 Hz simulated IMU, shipped as a test fixture of
//! allan_variance_analyzer (BSD-3). Three sets of figures exist for it, none computed here:
//! - the simulator's parameters, in that repository's `simulator/imu_simulator_config.yaml`:
//!   gyroscope noise density 1.888e-4 rad/s/sqrt(Hz), random walk 2.557e-6 rad/s^2/sqrt(Hz);
//! - allan_variance_analyzer's analysis of the curve (its `tests/test_analysis.py` regression
//!   values): white noise 0.010742 / 0.010936 / 0.010785 deg/s/sqrt(Hz) per axis (the -1/2 line
//!   fitted over tau < 10 s, read at 1 s), and its `imu.yaml` fixture: worst-axis
//!   `gyroscope_noise_density` 1.9087e-4 rad/s/sqrt(Hz), `gyroscope_random_walk` 4.118e-6
//!   (a +1/2 line fitted over *every* tau, read at 3 s, which the white region pulls up).
//!
//! driftfuse reads the same curve with its own method (the IEEE 952 fit with relative weights,
//! then `filter_params`); the fixture gives taus and deviations only, so each point's EDF is the
//! NIST overlapping-ADEV one for white noise on 11 000 s at 400 Hz (stated, not measured).

use driftfuse_allan::ci::{chi2_bounds, edf_simple};
use driftfuse_allan::{
    filter_params, fit_ieee, AllanCurve, Deviation, FilterOptions, FitOptions, Point, RateUnit,
};

const RATE_HZ: f64 = 400.0;
const DURATION_S: f64 = 11_000.0;
const DEG: f64 = std::f64::consts::PI / 180.0;

/// The simulator's parameters (imu_simulator_config.yaml).
const SIM_NOISE_DENSITY: f64 = 1.888_339_269_965_301e-4;
const SIM_RANDOM_WALK: f64 = 2.556_531_332_205_252_3e-6;
/// allan_variance_analyzer's white noise per axis, deg/s/sqrt(Hz), and its worst-axis YAML.
const AVA_WHITE_DEG: [f64; 3] = [
    0.010_742_013_458_498_411,
    0.010_936_249_927_095_876,
    0.010_784_944_419_707_091,
];
const AVA_YAML_NOISE_DENSITY: f64 = 1.908_735_690_488_128_6e-4;
const AVA_YAML_RANDOM_WALK: f64 = 4.118_240_612_064_778e-6;

/// One axis of the fixture as an overlapping-ADEV curve in deg/s.
fn curve(axis: usize) -> AllanCurve {
    let text = include_str!("data/allan_variance_ros/sim_gyro_oadev.txt");
    let n_samples = (DURATION_S * RATE_HZ) as usize;
    let points = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse().expect("number"))
                .collect();
            let (tau_s, dev) = (v[0], v[1 + axis]);
            let m = (tau_s * RATE_HZ).round() as usize;
            let edf = edf_simple(n_samples + 1, m, 0);
            let (ci_low, ci_high) = chi2_bounds(dev, edf, 0.683);
            Point {
                tau_s,
                m,
                n: n_samples + 1 - 2 * m,
                dev,
                ci_low,
                ci_high,
                edf,
                alpha: 0,
            }
        })
        .collect();
    AllanCurve {
        deviation: Deviation::Oadev,
        rate_hz: RATE_HZ,
        n_samples,
        n_used: n_samples,
        segments: 1,
        duration_s: DURATION_S,
        points,
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b
}

#[test]
fn the_fixture_is_the_curve_the_figures_were_computed_from() {
    // allan_variance_analyzer's white noise is the -1/2 line through tau < 10 s read at 1 s;
    // on a white region that is the deviation at 1 s itself, so the fixture's 1 s point must
    // sit on each axis's figure.
    for (axis, ava) in AVA_WHITE_DEG.iter().enumerate() {
        let c = curve(axis);
        let at_1s = c
            .points
            .iter()
            .find(|p| p.tau_s == 1.0)
            .expect("tau 1 s")
            .dev;
        assert!(rel(at_1s, *ava) < 0.02, "axis {axis}: {at_1s} vs {ava}");
    }
    assert!(rel(AVA_WHITE_DEG[1] * DEG, AVA_YAML_NOISE_DENSITY) < 1e-12);
}

#[test]
fn noise_density_matches_both_tools_and_the_simulator() {
    let opts = FilterOptions::default();
    let mut worst = 0.0f64;
    for (axis, ava) in AVA_WHITE_DEG.iter().enumerate() {
        let c = curve(axis);
        let coeffs = fit_ieee(&c, RateUnit::DEG_PER_S, &FitOptions::default()).expect("fit");
        assert!(
            !coeffs.fit_poor,
            "axis {axis}: white + random walk is the model's own shape"
        );
        let f = filter_params(&c, &coeffs, RateUnit::DEG_PER_S, &opts).expect("filter");
        let n = f.noise_density_rad_s_sqrt_hz;
        // Within 2 % of the other tool's per-axis figure (it reads one point at 1 s) and 1 % of
        // the simulated truth, which lies inside the interval (measured: 1.8803e-4, 1.8808e-4,
        // 1.8818e-4 against 1.8883e-4).
        assert!(
            rel(n.value, ava * DEG) < 0.02,
            "axis {axis}: N {} vs ava {}",
            n.value,
            ava * DEG
        );
        assert!(
            rel(n.value, SIM_NOISE_DENSITY) < 0.01,
            "axis {axis}: N {}",
            n.value
        );
        assert!(
            n.ci_low <= SIM_NOISE_DENSITY && SIM_NOISE_DENSITY <= n.ci_high,
            "axis {axis}: truth outside [{}, {}]",
            n.ci_low,
            n.ci_high
        );
        assert!(n.conservative >= n.ci_high);
        worst = worst.max(n.value);
    }
    assert!(
        rel(worst, AVA_YAML_NOISE_DENSITY) < 0.02,
        "worst axis {worst} vs imu.yaml {AVA_YAML_NOISE_DENSITY}"
    );
}

#[test]
fn random_walk_is_nearer_the_simulated_truth_than_the_all_tau_line() {
    let opts = FilterOptions::default();
    for axis in 0..3 {
        let c = curve(axis);
        let coeffs = fit_ieee(&c, RateUnit::DEG_PER_S, &FitOptions::default()).expect("fit");
        let f = filter_params(&c, &coeffs, RateUnit::DEG_PER_S, &opts).expect("filter");
        let k = f.random_walk_rad_s2_sqrt_hz;
        // One realisation of a random walk over 11 000 s: its curve above 100 s rests on a
        // handful of degrees of freedom (the axes end 0.0025 to 0.0040 deg/s at 1000 s), so
        // the truth is asked of the interval and a 15 % band (measured: 2.304e-6, 2.423e-6,
        // 2.751e-6 against 2.557e-6).
        assert!(
            rel(k.value, SIM_RANDOM_WALK) < 0.15,
            "axis {axis}: K {} vs simulated {SIM_RANDOM_WALK}",
            k.value
        );
        assert!(
            k.ci_low <= SIM_RANDOM_WALK && SIM_RANDOM_WALK <= k.ci_high,
            "axis {axis}: truth outside [{}, {}]",
            k.ci_low,
            k.ci_high
        );
        assert!(
            (k.value - SIM_RANDOM_WALK).abs() < (AVA_YAML_RANDOM_WALK - SIM_RANDOM_WALK).abs(),
            "axis {axis}: K {} no nearer the truth than the all-tau line's {AVA_YAML_RANDOM_WALK}",
            k.value
        );
    }
}
