//! Property tests: invariants of the overlapping Allan deviation that hold for any input.
//!
//! OADEV is a norm of second differences of the integrated phase, so it is linear in the
//! input's scale and blind to a constant offset (the mean is removed before integrating).

use driftfuse_allan::synth::Rng;
use driftfuse_allan::{analyze, AllanCurve, AllanOptions, DataKind};
use proptest::prelude::*;
// A fixed seed: CI runs the same cases every time (a property that fails, fails reproducibly).
use proptest::test_runner::RngSeed;

/// White noise plus a random walk, from `seed`.
fn white_plus_walk(n: usize, seed: u64, white: f64, walk: f64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    let mut w = 0.0;
    (0..n)
        .map(|_| {
            w += walk * rng.normal_polar();
            white * rng.normal_polar() + w
        })
        .collect()
}

fn oadev(y: &[f64], rate_hz: f64) -> AllanCurve {
    analyze(y, DataKind::Rate, rate_hz, &AllanOptions::default()).expect("analyze")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: RngSeed::Fixed(0x5eed_d1f7), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn oadev_scales_linearly(
        n in 500usize..5000,
        seed in any::<u64>(),
        white in 0.01f64..10.0,
        walk in 0.0f64..1.0,
        log_k in -3.0f64..3.0,
        rate_hz in prop::sample::select(vec![1.0, 10.0, 100.0]),
    ) {
        let k = 10f64.powf(log_k);
        let y = white_plus_walk(n, seed, white, walk);
        let ky: Vec<f64> = y.iter().map(|v| k * v).collect();
        let a = oadev(&y, rate_hz);
        let b = oadev(&ky, rate_hz);
        prop_assert_eq!(a.points.len(), b.points.len());
        for (p, q) in a.points.iter().zip(&b.points) {
            prop_assert_eq!(p.m, q.m);
            prop_assert!(rel(q.dev, k * p.dev) < 1e-9, "m={} dev={} k*dev={}", p.m, q.dev, k * p.dev);
        }
    }

    #[test]
    fn oadev_ignores_constant_offset(
        n in 500usize..5000,
        seed in any::<u64>(),
        white in 0.01f64..10.0,
        walk in 0.0f64..1.0,
        c in -1.0e3f64..1.0e3,
    ) {
        let y = white_plus_walk(n, seed, white, walk);
        let yc: Vec<f64> = y.iter().map(|v| v + c).collect();
        let a = oadev(&y, 10.0);
        let b = oadev(&yc, 10.0);
        prop_assert_eq!(a.points.len(), b.points.len());
        for (p, q) in a.points.iter().zip(&b.points) {
            prop_assert_eq!(p.m, q.m);
            prop_assert!(rel(q.dev, p.dev) < 1e-9, "m={} dev={} offset dev={}", p.m, p.dev, q.dev);
        }
    }
}
