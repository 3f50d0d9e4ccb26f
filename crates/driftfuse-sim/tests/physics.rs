//! Physics checks: thermal step responses with the configured time constants, the thermometers
//! lagging the optical path, intensity and dither frequency moving with temperature in the
//! documented directions, dither scatter growing when hot, unit seeds giving other gyros.

use driftfuse_sim::spec::{DatasetSpec, SegmentSpec, ThermometerSpec};
use driftfuse_sim::{simulate_in_memory, TruthSample};

/// A 20 → 30 °C chamber step at t ≈ 0 with no self-heating, noise or unit spread.
fn step_spec() -> DatasetSpec {
    let mut s = DatasetSpec {
        unit: driftfuse_sim::spec::UnitSpec {
            seed: 1,
            spread: 0.0,
        },
        ..DatasetSpec::default()
    };
    s.rates.gyro_hz = 10.0;
    s.rates.physics_hz = 10.0;
    s.chamber.air_tau_s = 0.5;
    s.chamber.control_noise_celsius = 0.0;
    s.chamber.segments = vec![
        SegmentSpec {
            ramp_to_celsius: Some(30.0),
            rate_celsius_per_min: Some(6000.0),
            ..SegmentSpec::default()
        },
        SegmentSpec {
            hold: Some("4h".into()),
            ..SegmentSpec::default()
        },
    ];
    s.thermal.self_heating_celsius = 0.0;
    s.thermal.self_heating_optical_path_celsius = 0.0;
    let exact = ThermometerSpec {
        tau_s: 180.0,
        noise_celsius: 0.0,
        resolution_celsius: 0.0,
        offset_celsius: 0.0,
    };
    s.thermometers.cavity_a = exact.clone();
    s.thermometers.housing = ThermometerSpec {
        tau_s: 120.0,
        ..exact
    };
    s
}

fn at(truth: &[TruthSample], t_s: f64) -> &TruthSample {
    let i = truth
        .iter()
        .position(|s| s.t_ns as f64 * 1e-9 >= t_s)
        .unwrap_or(truth.len() - 1);
    &truth[i]
}

/// Response of two cascaded first-order lags to a unit step.
fn two_lags(t: f64, a: f64, b: f64) -> f64 {
    1.0 - (a * (-t / a).exp() - b * (-t / b).exp()) / (a - b)
}

#[test]
fn thermal_nodes_follow_their_time_constants() {
    let spec = step_spec();
    let (rec, _) = simulate_in_memory(&spec, 1, Some(3.0 * 3600.0), false).unwrap();
    let tau_case = spec.thermal.case_tau_s;
    let mut last = (0.0, 0.0);
    for t in [0.5 * tau_case, tau_case, 2.0 * tau_case, 4.0 * tau_case] {
        let s = at(&rec.truth, t);
        let case_frac = (s.case_celsius - 20.0) / 10.0;
        let want = 1.0 - (-t / tau_case).exp();
        assert!(
            (case_frac - want).abs() < 0.01,
            "case at {t} s: {case_frac} vs {want}"
        );
        // Heat reaches the block through its faces and the inside last: case > face > optical
        // path, each still rising.
        let face = (s.block_a_celsius - 20.0) / 10.0;
        let op = (s.optical_path_celsius - 20.0) / 10.0;
        assert!(
            case_frac > face && face > op && op > 0.0,
            "at {t} s: case {case_frac}, face A {face}, optical path {op}"
        );
        assert!(
            face > last.0 && op > last.1,
            "at {t} s the block should still warm"
        );
        last = (face, op);
    }
    // After 3 h the whole block has followed the step to within a few percent.
    let end = rec.truth.last().unwrap();
    assert!(
        (end.optical_path_celsius - 30.0).abs() < 0.5,
        "{}",
        end.optical_path_celsius
    );
    // The housing thermometer is one more lag (120 s) on the case.
    let (t_ns, v) = rec.thermometers[2][1800];
    let t = t_ns as f64 * 1e-9;
    let frac = (v - 20.0) / 10.0;
    let want = two_lags(t, tau_case, 120.0);
    assert!(
        (frac - want).abs() < 0.01,
        "housing thermometer {frac} vs {want}"
    );
}

#[test]
fn no_thermometer_reads_the_optical_path() {
    // Through diffusion, the optical path (inside the block) trails even the lagged surface
    // thermometer after an outside step, by more than a degree while the block warms.
    let spec = step_spec();
    let (rec, _) = simulate_in_memory(&spec, 1, Some(2.0 * 3600.0), false).unwrap();
    for i in [600usize, 1200, 1800, 3600] {
        let (t_ns, v) = rec.thermometers[0][i];
        let s = at(&rec.truth, t_ns as f64 * 1e-9);
        assert!(
            v - s.optical_path_celsius > 0.2,
            "at {i} s the optical path ({}) should trail the face-A thermometer ({v})",
            s.optical_path_celsius
        );
    }
}

#[test]
fn the_internal_gradient_is_not_the_surface_gradient() {
    // On the paper's profile, the gradient along the gain bores (which drives the gradient
    // bias and bends the mirror mounts) and the difference of the two face thermometers are
    // different signals: correlated, but far from one another's copy.
    let mut spec = DatasetSpec::paper_default();
    spec.rates.gyro_hz = 10.0;
    let (rec, _) = simulate_in_memory(&spec, 1, None, false).unwrap();
    let inner: Vec<f64> = rec.truth.iter().map(|s| s.block_gradient_celsius).collect();
    let surface: Vec<f64> = rec
        .truth
        .iter()
        .map(|s| s.block_a_celsius - s.block_b_celsius)
        .collect();
    let (mi, ms) = (mean(&inner), mean(&surface));
    let cov: f64 = inner
        .iter()
        .zip(&surface)
        .map(|(a, b)| (a - mi) * (b - ms))
        .sum();
    let vi: f64 = inner.iter().map(|a| (a - mi) * (a - mi)).sum();
    let vs: f64 = surface.iter().map(|b| (b - ms) * (b - ms)).sum();
    let r = cov / (vi * vs).sqrt();
    assert!(r < 0.98, "internal and surface gradients correlate at {r}");
    let tilt: Vec<f64> = rec.truth.iter().map(|s| s.mirror_tilt_urad).collect();
    let spread = tilt.iter().fold(f64::NEG_INFINITY, |m, x| m.max(*x))
        - tilt.iter().fold(f64::INFINITY, |m, x| m.min(*x));
    assert!(
        spread > 0.5,
        "mirror tilt moves by {spread} urad over the run"
    );
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn window(samples: &[(u64, f64)], from_h: f64, to_h: f64) -> Vec<f64> {
    samples
        .iter()
        .filter(|(t, _)| {
            let h = *t as f64 * 1e-9 / 3600.0;
            h >= from_h && h < to_h
        })
        .map(|&(_, v)| v)
        .collect()
}

fn diff_std(v: &[f64]) -> f64 {
    let d: Vec<f64> = v.windows(2).map(|w| w[1] - w[0]).collect();
    let m = mean(&d);
    (d.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / d.len() as f64).sqrt()
}

#[test]
fn intensity_and_dither_fall_with_temperature_and_scatter_grows_hot() {
    let mut spec = DatasetSpec::paper_default();
    spec.rates.gyro_hz = 10.0;
    let (rec, run) = simulate_in_memory(&spec, 3, None, false).unwrap();
    // Profile: cold soak 1.5–4.5 h, hot soak ≈ 6.17–9.17 h. Take each soak's second half.
    let (cold, hot) = ((3.0, 4.5), (7.7, 9.1));
    let op_cold = mean(&window(
        &rec.truth
            .iter()
            .map(|s| (s.t_ns, s.optical_path_celsius))
            .collect::<Vec<_>>(),
        cold.0,
        cold.1,
    ));
    let op_hot = mean(&window(
        &rec.truth
            .iter()
            .map(|s| (s.t_ns, s.optical_path_celsius))
            .collect::<Vec<_>>(),
        hot.0,
        hot.1,
    ));
    assert!(
        op_cold < -30.0 && op_hot > 55.0,
        "soaks at {op_cold} / {op_hot} °C"
    );
    let i_cold = mean(&window(&rec.photodiode, cold.0, cold.1));
    let i_hot = mean(&window(&rec.photodiode, hot.0, hot.1));
    assert!(
        i_hot < i_cold,
        "intensity should fall when hot: {i_cold} V cold, {i_hot} V hot"
    );
    let d_cold = window(&rec.dither, cold.0, cold.1);
    let d_hot = window(&rec.dither, hot.0, hot.1);
    assert!(
        mean(&d_hot) < mean(&d_cold),
        "dither frequency should fall when hot: {} Hz cold, {} Hz hot",
        mean(&d_cold),
        mean(&d_hot)
    );
    let (s_cold, s_hot) = (diff_std(&d_cold), diff_std(&d_hot));
    assert!(
        s_hot > 3.0 * s_cold,
        "dither scatter: {s_cold} Hz cold, {s_hot} Hz hot"
    );
    assert!(run.mode_hops >= 1, "a full-range run should see a mode hop");
}

#[test]
fn another_unit_is_another_gyro_but_noise_seed_keeps_physics() {
    let mut a = DatasetSpec::paper_default();
    a.rates.gyro_hz = 10.0;
    let mut b = a.clone();
    b.unit.seed = 2;
    let (ra, _) = simulate_in_memory(&a, 1, Some(7200.0), false).unwrap();
    let (rb, _) = simulate_in_memory(&b, 1, Some(7200.0), false).unwrap();
    let last = ra.truth.len() - 1;
    assert_ne!(ra.truth[last].drift_dph, rb.truth[last].drift_dph);
    // Same unit, other noise seed: the same thermal path within the chamber control noise.
    let (rc, _) = simulate_in_memory(&a, 2, Some(7200.0), false).unwrap();
    let d = (ra.truth[last].optical_path_celsius - rc.truth[last].optical_path_celsius).abs();
    assert!(
        d < 0.1,
        "optical path differs by {d} °C between noise seeds"
    );
    assert_ne!(ra.pulses, rc.pulses);
}

#[test]
fn hysteresis_puts_heating_above_cooling() {
    let mut spec = DatasetSpec::paper_default();
    spec.rates.gyro_hz = 10.0;
    spec.unit.spread = 0.0;
    spec.drift = driftfuse_sim::spec::DriftSpec {
        hysteresis_dph: 0.01,
        ..driftfuse_sim::spec::DriftSpec::none()
    };
    let (rec, _) = simulate_in_memory(&spec, 1, None, false).unwrap();
    // Cooling ramp (~1 h) and heating ramp (~5.5 h): the play operator is saturated on each.
    let cooling = at(&rec.truth, 1.2 * 3600.0).drift_dph;
    let heating = at(&rec.truth, 5.5 * 3600.0).drift_dph;
    assert!((cooling + 0.01).abs() < 1e-9, "cooling branch {cooling}");
    assert!((heating - 0.01).abs() < 1e-9, "heating branch {heating}");
}
