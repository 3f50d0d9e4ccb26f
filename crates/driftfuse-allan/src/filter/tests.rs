//! Tolerances stated here are the ones the module docs quote; the ranges behind them were
//! measured on seeds 1-12 (see each test).

use super::*;
use crate::synth::{gauss_markov, rate_dph, NoiseSpec};
use crate::{analyze, fit_ieee, AllanOptions, DataKind};

const RATE_HZ: f64 = 10.0;
/// rad/s per deg/h.
const DPH: f64 = DEG / 3600.0;

fn rel(got: f64, want: f64) -> f64 {
    (got / want - 1.0).abs()
}

/// OADEV, IEEE fit and filter parameters of deg/h samples at 10 Hz.
fn params_of(y: &[f64], opts: &FilterOptions) -> (AllanCurve, Coefficients, FilterParams) {
    let curve = analyze(y, DataKind::Rate, RATE_HZ, &AllanOptions::default()).unwrap();
    let c = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
    let f = filter_params(&curve, &c, RateUnit::DEG_PER_H, opts).unwrap();
    (curve, c, f)
}

/// White 0.05 deg/sqrt(h), random walk 0.3 deg/h^1.5 and a Gauss-Markov bias of sigma 1 deg/h,
/// tau_c 300 s, 2^20 samples (29 h) at 10 Hz: the hump peaks at 568 s, inside T / 10.
fn white_rw_gm(seed: u64) -> Vec<f64> {
    let n = 1 << 20;
    let spec = NoiseSpec {
        n_deg_rt_h: 0.05,
        k_deg_h_rt_h: 0.3,
        ..Default::default()
    };
    let mut y = rate_dph(&spec, RATE_HZ, n, seed);
    let g = gauss_markov(n, 1.0, 300.0, RATE_HZ, seed + 100);
    y.iter_mut().zip(&g).for_each(|(a, b)| *a += b);
    y
}

#[test]
fn the_gm_shape_has_its_limits_and_peak() {
    // Series and closed form agree where they meet.
    let (a, b) = (gm_shape(0.5 - 1e-12), gm_shape(0.5 + 1e-12));
    assert!(rel(a, b) < 1e-9, "{a} {b}");
    // tau << tau_c: 2 x / 3 (a rate random walk); tau >> tau_c: 2 / x (a white rate).
    for x in [1e-6, 1e-4, 1e-2] {
        assert!(rel(gm_shape(x), 2.0 * x / 3.0) < x, "{x}: {}", gm_shape(x));
    }
    for x in [1e3, 1e5] {
        assert!(rel(gm_shape(x), 2.0 / x) < 2.0 / x, "{x}");
    }
    // The peak, by golden section on the deviation: the constants to 1e-9.
    let dev = |x: f64| gm_shape(x).sqrt();
    let (mut a, mut b) = (1.0f64, 3.0f64);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..200 {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if dev(c) > dev(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let x = 0.5 * (a + b);
    assert!((x - GM_PEAK_TAU_RATIO).abs() < 1e-6, "{x}");
    assert!((dev(x) - GM_PEAK_DEV_RATIO).abs() < 1e-12, "{}", dev(x));
    assert!(
        (gauss_markov_avar(2.0 * GM_PEAK_TAU_RATIO, 3.0, 2.0).sqrt() - 3.0 * GM_PEAK_DEV_RATIO)
            .abs()
            < 1e-12
    );
    assert_eq!(gauss_markov_avar(0.0, 1.0, 1.0), 0.0);
}

#[test]
fn the_generator_has_the_gm_allan_variance() {
    // sigma 2, tau_c 30 s at 10 Hz, 2^19 samples (14.6 h): sample variance and lag-1
    // correlation of the process, then the OADEV against gauss_markov_avar at every octave
    // tau from 1 s (10 samples) up to T / 10. At tau = tau0 the point samples'
    // Allan variance is sigma^2 (1 - phi), 1.5 times the continuous process's (2/3) sigma^2
    // tau0 / tau_c (the average over tau0): checked too.
    let n = 1 << 19;
    let g = gauss_markov(n, 2.0, 30.0, RATE_HZ, 5);
    let m = g.iter().sum::<f64>() / n as f64;
    let v = g.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
    assert!(rel(v, 4.0) < 0.05, "{v}");
    let c1 = g.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>() / (n - 1) as f64 / v;
    assert!((c1 - (-1.0 / 300.0f64).exp()).abs() < 1e-3, "{c1}");
    let curve = analyze(&g, DataKind::Rate, RATE_HZ, &AllanOptions::default()).unwrap();
    let p0 = curve.points[0];
    let phi = (-1.0 / 300.0f64).exp();
    assert!(rel(p0.dev, (4.0 * (1.0 - phi)).sqrt()) < 0.02, "{p0:?}");
    for p in curve
        .points
        .iter()
        .filter(|p| p.tau_s >= 1.0 && p.tau_s <= 0.1 * curve.duration_s)
    {
        let want = gauss_markov_avar(p.tau_s, 2.0, 30.0).sqrt();
        // Within 6 % to 100 s, inside the point's 99 % interval (its EDF) beyond, where the
        // 14.6 h record holds few clusters.
        let (lo, hi) = chi2_bounds(p.dev, p.edf, 0.99);
        let ok = if p.tau_s <= 100.0 {
            rel(p.dev, want) < 0.06
        } else {
            lo <= want && want <= hi
        };
        assert!(ok, "tau {}: {} vs {want} (edf {})", p.tau_s, p.dev, p.edf);
    }
    assert!(gauss_markov(4, 0.0, 1.0, 1.0, 1).iter().all(|&v| v == 0.0));
}

#[test]
fn white_noise_density_and_its_units() {
    // White rate noise of per-sample sigma 0.002 rad/s at 100 Hz, analysed in rad/s: density
    // = sigma / sqrt(rate) = 2e-4 rad/s/sqrt(Hz) within 5 % (measured -0.4 %), the discrete
    // sigma back at 0.002, and N[deg/sqrt h] = 60 * density[deg/s/sqrt(Hz)].
    let (rate, sd) = (100.0, 0.002);
    let mut rng = Rng::new(11);
    let y: Vec<f64> = (0..1 << 18).map(|_| sd * rng.normal_polar()).collect();
    let curve = analyze(&y, DataKind::Rate, rate, &AllanOptions::default()).unwrap();
    let c = fit_ieee(&curve, RateUnit::RAD_PER_S, &FitOptions::default()).unwrap();
    let f = filter_params(&curve, &c, RateUnit::RAD_PER_S, &FilterOptions::default()).unwrap();
    let d = f.noise_density_rad_s_sqrt_hz;
    assert!(rel(d.value, sd / rate.sqrt()) < 0.05, "{d:?}");
    assert!(rel(f.noise_discrete_rad_s.value, sd) < 0.05, "{f:?}");
    assert!((f.noise_discrete_rad_s.value - d.value * 10.0).abs() < 1e-15);
    let deg_s_rt_hz = d.value / DEG;
    assert!(rel(c.n_deg_rt_h, 60.0 * deg_s_rt_hz) < 1e-12, "{c:?}");
    assert_eq!(f.rate_hz, rate);
    assert!(d.ci_low < d.value && d.value < d.ci_high, "{d:?}");
    // No hump in white noise: the GM falls back to the curve's minimum, at the window's end.
    let gm = &f.gauss_markov;
    assert_eq!(gm.method, GmMethod::FromBiasInstability, "{gm:?}");
    assert!(gm.fallback_reason.is_some() && gm.at_window_edge, "{gm:?}");
}

#[test]
fn white_noise_and_random_walk_are_recovered() {
    // Density within 5 % and bias random walk within 25 %: white 0.05 deg/sqrt(h), random
    // walk 5 deg/h^1.5 (crossing at 62 s), 2^19 samples (14.6 h). Seeds 1-12 gave density
    // -1.8..+0.2 % and random walk -18..+4 %; the 95 % interval held the truth of K on 10 of
    // 12 seeds (of the density on these two). With K = 1 (crossing at 310 s, few octaves
    // above it inside T / 10) K scattered -34..+2 %.
    let k_true = 5.0;
    let spec = NoiseSpec {
        n_deg_rt_h: 0.05,
        k_deg_h_rt_h: k_true,
        ..Default::default()
    };
    for seed in [1, 2] {
        let y = rate_dph(&spec, RATE_HZ, 1 << 19, seed);
        let (_, _, f) = params_of(&y, &FilterOptions::default());
        let n = 0.05 * 60.0 * DPH; // rad/s/sqrt(Hz)
        let k = k_true / 60.0 * DPH; // rad/s^2/sqrt(Hz)
        let (d, w) = (f.noise_density_rad_s_sqrt_hz, f.random_walk_rad_s2_sqrt_hz);
        assert!(rel(d.value, n) < 0.05, "{d:?} vs {n}");
        assert!(rel(w.value, k) < 0.25, "{w:?} vs {k}");
        assert!(d.ci_low <= n && n <= d.ci_high, "{d:?}");
        assert!(w.ci_low < w.value && w.value < w.ci_high, "{w:?}");
        assert!(rel(f.random_walk_discrete_rad_s.value, w.value / RATE_HZ.sqrt()) < 1e-12);
        assert!(!f.coefficients_fit_poor);
    }
}

#[test]
fn a_gauss_markov_bias_is_fitted() {
    // sigma within 20 % and tau_c within a factor 1.5; the joint white term within 5 %.
    // Seeds 1-12 gave sigma -10..+10 %, tau_c 236..364 s (truth 300), joint white within
    // 0.6 %, misfit under 4 %. The 95 % intervals held the truth on 11 of 12 seeds for sigma
    // and for tau_c with the draws correlated across tau (independent draws: 8 of 12 for
    // sigma; `examples/gm_coverage.rs` measures it).
    for seed in [1, 2, 3] {
        let (_, c, f) = params_of(&white_rw_gm(seed), &FilterOptions::default());
        let gm = &f.gauss_markov;
        assert_eq!(gm.method, GmMethod::Fitted, "{gm:?}");
        assert!(rel(gm.sigma_rad_s.value, DPH) < 0.2, "{gm:?}");
        let t = gm.tau_c_s.value;
        assert!(t > 300.0 / 1.5 && t < 300.0 * 1.5, "{gm:?}");
        assert!(
            rel(gm.white_rad_s_sqrt_hz, 0.05 * 60.0 * DPH) < 0.05,
            "{gm:?}"
        );
        assert!(
            !gm.fit_poor && gm.rms_relative_misfit.unwrap() < 0.1,
            "{gm:?}"
        );
        let s = gm.sigma_rad_s;
        assert!(s.ci_low <= s.value && s.value <= s.ci_high, "{s:?}");
        let tc = gm.tau_c_s;
        assert!(tc.ci_low <= tc.value && tc.value <= tc.ci_high && tc.conservative == tc.ci_low);
        // The window is the coefficients'.
        assert!(gm.tau_min_s >= c.window.tau_min_s && gm.tau_max_s <= c.window.tau_max_s);
        assert_eq!(gm.fallback_reason, None);
    }
}

#[test]
fn correlated_draws_widen_the_gauss_markov_interval_and_bad_correlations_are_refused() {
    let y = white_rw_gm(5);
    let (curve, c, f) = params_of(&y, &FilterOptions::default());
    let independent = FilterOptions {
        gm_ci_octave_correlation: 0.0,
        ..FilterOptions::default()
    };
    let f0 = filter_params(&curve, &c, RateUnit::DEG_PER_H, &independent).unwrap();
    let width = |f: &FilterParams| {
        let s = f.gauss_markov.sigma_rad_s;
        s.ci_high - s.ci_low
    };
    assert!(
        width(&f) > 1.2 * width(&f0),
        "{} vs {}",
        width(&f),
        width(&f0)
    );
    // The point estimate does not depend on the draws.
    assert_eq!(
        f.gauss_markov.sigma_rad_s.value,
        f0.gauss_markov.sigma_rad_s.value
    );
    for r in [-0.1, 1.0, f64::NAN] {
        let o = FilterOptions {
            gm_ci_octave_correlation: r,
            ..FilterOptions::default()
        };
        assert!(
            filter_params(&curve, &c, RateUnit::DEG_PER_H, &o).is_err(),
            "{r}"
        );
    }
}

#[test]
fn conservative_values_are_the_upper_bound_times_the_inflation() {
    let y = white_rw_gm(4);
    let (curve, c, f1) = params_of(&y, &FilterOptions::default());
    let opts = FilterOptions {
        inflation: 10.0,
        ..FilterOptions::default()
    };
    let f10 = filter_params(&curve, &c, RateUnit::DEG_PER_H, &opts).unwrap();
    for (a, b) in [
        (
            f1.noise_density_rad_s_sqrt_hz,
            f10.noise_density_rad_s_sqrt_hz,
        ),
        (
            f1.random_walk_rad_s2_sqrt_hz,
            f10.random_walk_rad_s2_sqrt_hz,
        ),
        (f1.noise_discrete_rad_s, f10.noise_discrete_rad_s),
        (f1.gauss_markov.sigma_rad_s, f10.gauss_markov.sigma_rad_s),
    ] {
        assert_eq!(a.conservative, a.ci_high);
        assert_eq!((a.value, a.ci_high), (b.value, b.ci_high));
        assert!(rel(b.conservative, 10.0 * a.ci_high) < 1e-12);
    }
    // tau_c: the lower bound, never inflated.
    assert_eq!(f10.gauss_markov.tau_c_s, f1.gauss_markov.tau_c_s);
    // A wider confidence level widens the interval.
    let opts = FilterOptions {
        confidence: 0.99,
        ..FilterOptions::default()
    };
    let f99 = filter_params(&curve, &c, RateUnit::DEG_PER_H, &opts).unwrap();
    assert!(f99.noise_density_rad_s_sqrt_hz.ci_high > f1.noise_density_rad_s_sqrt_hz.ci_high);
    // Refused: deflation, a level outside (0, 1), a deviation other than the Allan variance.
    for o in [
        FilterOptions {
            inflation: 0.5,
            ..FilterOptions::default()
        },
        FilterOptions {
            confidence: 1.0,
            ..FilterOptions::default()
        },
        FilterOptions {
            gm_tau_min_s: Some(f64::NAN),
            ..FilterOptions::default()
        },
    ] {
        assert!(matches!(
            filter_params(&curve, &c, RateUnit::DEG_PER_H, &o),
            Err(AllanError::BadOption { .. })
        ));
    }
    let mut mdev = curve.clone();
    mdev.deviation = Deviation::Mdev;
    assert!(filter_params(&mdev, &c, RateUnit::DEG_PER_H, &FilterOptions::default()).is_err());
    // An empty GM window is an error naming it.
    let o = FilterOptions {
        gm_tau_min_s: Some(1e9),
        gm_tau_max_s: Some(2e9),
        ..FilterOptions::default()
    };
    let e = filter_params(&curve, &c, RateUnit::DEG_PER_H, &o).unwrap_err();
    assert!(e.to_string().contains("Gauss-Markov window"), "{e}");
    // JSON: every figure by its SI name.
    let v = serde_json::to_value(&f1).unwrap();
    for k in [
        "noise_density_rad_s_sqrt_hz",
        "noise_discrete_rad_s",
        "random_walk_rad_s2_sqrt_hz",
        "random_walk_discrete_rad_s",
    ] {
        assert!(v[k]["conservative"].is_number(), "{k}: {v}");
    }
    assert_eq!(v["gauss_markov"]["method"], "fitted");
    assert!(v["gauss_markov"]["tau_c_s"]["value"].is_number());
    let back: FilterParams = serde_json::from_value(v).unwrap();
    assert_eq!(back, f1);
}

#[test]
fn a_short_window_falls_back_to_the_minimum() {
    // A window of 3 points cannot fit 4 parameters: sigma = min / 0.6174, tau_c = tau / 1.8926.
    let y = white_rw_gm(5);
    let curve = analyze(&y, DataKind::Rate, RATE_HZ, &AllanOptions::default()).unwrap();
    let c = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
    let opts = FilterOptions {
        gm_tau_min_s: Some(200.0),
        gm_tau_max_s: Some(1100.0),
        ..FilterOptions::default()
    };
    let f = filter_params(&curve, &c, RateUnit::DEG_PER_H, &opts).unwrap();
    let gm = &f.gauss_markov;
    assert_eq!(gm.method, GmMethod::FromBiasInstability, "{gm:?}");
    assert_eq!(gm.n_points, 3);
    assert!(
        gm.fallback_reason.as_deref().unwrap().contains("need 4"),
        "{gm:?}"
    );
    let p = curve
        .points
        .iter()
        .filter(|p| p.tau_s >= 200.0 && p.tau_s <= 1100.0)
        .min_by(|a, b| a.dev.total_cmp(&b.dev))
        .unwrap();
    assert!(rel(gm.sigma_rad_s.value, p.dev * DPH / GM_PEAK_DEV_RATIO) < 1e-12);
    assert!(rel(gm.tau_c_s.value, p.tau_s / GM_PEAK_TAU_RATIO) < 1e-12);
    // Here the floor is the GM peak (about 0.62 deg/h at 568 s, white 0.13): within 20 %.
    assert!(rel(gm.sigma_rad_s.value, DPH) < 0.2, "{gm:?}");
}

#[test]
fn a_fit_through_its_points_exactly_gives_no_bounds() {
    // A record so short the window holds no more points than non-zero terms: the fit passes
    // through them, its uncertainties are zero, and an upper bound of zero would tell a
    // filter the gyro is noiseless. It is refused, saying why.
    let spec = NoiseSpec {
        n_deg_rt_h: 0.05,
        ..Default::default()
    };
    let y = rate_dph(&spec, RATE_HZ, 1 << 16, 9);
    let curve = analyze(&y, DataKind::Rate, RATE_HZ, &AllanOptions::default()).unwrap();
    let mut c = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
    assert!(filter_params(&curve, &c, RateUnit::DEG_PER_H, &FilterOptions::default()).is_ok());
    let active = [
        c.q_urad,
        c.n_deg_rt_h,
        c.b_deg_h,
        c.k_deg_h_rt_h,
        c.r_deg_h2,
    ]
    .iter()
    .filter(|v| **v > 0.0)
    .count();
    c.n_points = active;
    let e = filter_params(&curve, &c, RateUnit::DEG_PER_H, &FilterOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no degrees of freedom"), "{e}");
}

// ---- YAML ----

fn est(v: f64, hi: f64, inflation: f64) -> Estimate {
    Estimate {
        value: v,
        ci_low: 0.5 * v,
        ci_high: hi,
        conservative: hi * inflation,
    }
}

/// Filter parameters with the given density and random walk (value, upper bound).
fn fake(density: (f64, f64), walk: (f64, f64)) -> FilterParams {
    let e = est(1.0, 1.0, 1.0);
    FilterParams {
        rate_hz: 200.0,
        confidence: 0.95,
        inflation: 10.0,
        noise_density_rad_s_sqrt_hz: est(density.0, density.1, 10.0),
        noise_discrete_rad_s: e,
        random_walk_rad_s2_sqrt_hz: est(walk.0, walk.1, 10.0),
        random_walk_discrete_rad_s: e,
        gauss_markov: GaussMarkov {
            sigma_rad_s: e,
            tau_c_s: e,
            method: GmMethod::Fitted,
            fallback_reason: None,
            tau_min_s: 1.0,
            tau_max_s: 2.0,
            n_points: 4,
            white_rad_s_sqrt_hz: 0.0,
            random_walk_rad_s2_sqrt_hz: 0.0,
            rms_relative_misfit: None,
            fit_poor: false,
            at_window_edge: false,
        },
        coefficients_fit_poor: false,
        deviation: Deviation::Oadev,
        convention: FitConvention::Ieee952,
    }
}

/// The (dotted key, scalar) pairs of the block mappings the writer emits: comments, the
/// `%YAML` directive and `---` skipped, two-space nesting, a float wherever the text reads as
/// one, as YAML 1.1 (a decimal point; a signed exponent).
fn parse_yaml(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut parent: Option<String> = None;
    for line in text.lines() {
        let body = line.split(" #").next().unwrap_or("");
        if body.trim().is_empty() || body.starts_with('#') || body.starts_with('%') || body == "---"
        {
            continue;
        }
        let indent = body.len() - body.trim_start().len();
        let (k, v) = body.trim().split_once(':').expect("key: value");
        let v = v.trim();
        if indent == 0 {
            parent = None;
        }
        if v.is_empty() {
            assert_eq!(indent, 0, "{line}");
            parent = Some(k.to_string());
            continue;
        }
        let key = match (&parent, indent) {
            (Some(p), 2) => format!("{p}.{k}"),
            (None, 0) => k.to_string(),
            _ => panic!("bad indent: {line}"),
        };
        out.push((key, v.to_string()));
    }
    out
}

fn yaml_1_1_float(v: &str) -> Option<f64> {
    // PyYAML's float: [-+]?([0-9][0-9_]*)?\.[0-9.]*([eE][-+][0-9]+)?
    let (m, e) = match v.split_once(['e', 'E']) {
        Some((m, e)) => (m, Some(e)),
        None => (v, None),
    };
    if !m.contains('.') || e.is_some_and(|e| !e.starts_with(['+', '-'])) {
        return None;
    }
    v.parse().ok()
}

#[test]
fn the_kalibr_yaml_has_exactly_kalibrs_keys() {
    let p = fake((1.7e-4, 2.0e-4), (2.0e-5, 3.0e-5));
    let g = GyroNoise::from(&p);
    let text = imu_yaml(&g, &ImuYamlOptions::default()).unwrap();
    let kv = parse_yaml(&text);
    let keys: Vec<&str> = kv.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        keys,
        [
            "gyroscope_noise_density",
            "gyroscope_random_walk",
            "rostopic",
            "update_rate"
        ],
        "{text}"
    );
    let num = |k: &str| yaml_1_1_float(&kv.iter().find(|(key, _)| key == k).unwrap().1).unwrap();
    // Conservative by default: upper bound x 10.
    assert!(rel(num("gyroscope_noise_density"), 2.0e-3) < 1e-6, "{text}");
    assert!(rel(num("gyroscope_random_walk"), 3.0e-4) < 1e-6, "{text}");
    assert_eq!(num("update_rate"), 200.0);
    assert_eq!(kv[2].1, "/imu0");
    assert!(
        text.contains("x inflation 10") && text.contains("95.0 %"),
        "{text}"
    );
    // Point values on request, accelerometer keys when given, rate and topic overridden.
    let opts = ImuYamlOptions {
        values: YamlValues::Point,
        rostopic: "/mavros/imu/data_raw".into(),
        update_rate_hz: Some(204.58),
        accel: Some(AccelNoise {
            noise_density_m_s2_sqrt_hz: 2.0e-3,
            random_walk_m_s3_sqrt_hz: 3.0e-3,
        }),
        ..ImuYamlOptions::default()
    };
    let text = imu_yaml(&g, &opts).unwrap();
    let kv = parse_yaml(&text);
    let mut keys: Vec<&str> = kv.iter().map(|(k, _)| k.as_str()).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "accelerometer_noise_density",
            "accelerometer_random_walk",
            "gyroscope_noise_density",
            "gyroscope_random_walk",
            "rostopic",
            "update_rate"
        ]
    );
    let num = |k: &str| yaml_1_1_float(&kv.iter().find(|(key, _)| key == k).unwrap().1).unwrap();
    assert!(rel(num("gyroscope_noise_density"), 1.7e-4) < 1e-6);
    assert!(rel(num("accelerometer_random_walk"), 3.0e-3) < 1e-6);
    assert_eq!(num("update_rate"), 204.58);
    assert!(text.contains("point estimates"), "{text}");
}

#[test]
fn the_openvins_yaml_nests_under_imu0_and_needs_the_accelerometer() {
    let g = GyroNoise::from(&fake((1.7e-4, 2.0e-4), (2.0e-5, 3.0e-5)));
    let opts = ImuYamlOptions {
        layout: YamlLayout::OpenVins,
        ..ImuYamlOptions::default()
    };
    let e = imu_yaml(&g, &opts).unwrap_err();
    assert!(e.to_string().contains("OpenVINS requires"), "{e}");
    let opts = ImuYamlOptions {
        accel: Some(AccelNoise {
            noise_density_m_s2_sqrt_hz: 2.0e-3,
            random_walk_m_s3_sqrt_hz: 3.0e-3,
        }),
        ..opts
    };
    let text = imu_yaml(&g, &opts).unwrap();
    assert!(text.starts_with("%YAML 1.0\n---\n"), "{text}");
    let kv = parse_yaml(&text);
    let keys: Vec<&str> = kv.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        keys,
        [
            "imu0.accelerometer_noise_density",
            "imu0.accelerometer_random_walk",
            "imu0.gyroscope_noise_density",
            "imu0.gyroscope_random_walk",
            "imu0.rostopic",
            "imu0.update_rate"
        ],
        "{text}"
    );
    assert!(
        kv.iter()
            .filter(|(k, _)| !k.ends_with("rostopic"))
            .all(|(_, v)| yaml_1_1_float(v).is_some()),
        "{text}"
    );
}

#[test]
fn yaml_numbers_read_as_floats_and_bad_input_is_refused() {
    for v in [1.0, 200.0, 1e-12, 1.234_567e5, 0.0] {
        let s = yaml::tests_float(v);
        assert!(
            yaml_1_1_float(&s).is_some_and(|x| rel(x, v) < 1e-6 || v == 0.0),
            "{s}"
        );
    }
    let g = GyroNoise::from(&fake((1.0e-4, 2.0e-4), (1.0e-5, 2.0e-5)));
    for opts in [
        ImuYamlOptions {
            rostopic: "/imu0\nupdate_rate: 1".into(),
            ..ImuYamlOptions::default()
        },
        ImuYamlOptions {
            update_rate_hz: Some(0.0),
            ..ImuYamlOptions::default()
        },
    ] {
        assert!(imu_yaml(&g, &opts).is_err());
    }
    let mut nan = g.clone();
    nan.noise_density_conservative_rad_s_sqrt_hz = f64::NAN;
    assert!(imu_yaml(&nan, &ImuYamlOptions::default()).is_err());
}

#[test]
fn the_worst_axis_goes_into_the_yaml() {
    let x = fake((1.0e-4, 1.5e-4), (3.0e-5, 4.0e-5));
    let y = fake((2.0e-4, 2.2e-4), (1.0e-5, 1.2e-5));
    let z = fake((1.5e-4, 2.5e-4), (2.0e-5, 2.5e-5));
    let w = worst_axis(&[("x", &x), ("y", &y), ("z", &z)]).unwrap();
    assert_eq!(w.noise_density_rad_s_sqrt_hz, 2.0e-4);
    assert_eq!(w.noise_density_conservative_rad_s_sqrt_hz, 2.5e-3);
    assert_eq!(w.random_walk_rad_s2_sqrt_hz, 3.0e-5);
    assert_eq!(w.random_walk_conservative_rad_s2_sqrt_hz, 4.0e-4);
    assert_eq!(w.from_axis, ["y", "z", "x", "x"].map(String::from));
    let text = imu_yaml(&w, &ImuYamlOptions::default()).unwrap();
    assert!(
        text.contains("density y (conservative z), random walk x (conservative x)"),
        "{text}"
    );
    assert!(worst_axis(&[]).is_err());
    let mut other = z.clone();
    other.rate_hz = 100.0;
    assert!(worst_axis(&[("x", &x), ("z", &other)]).is_err());
}
