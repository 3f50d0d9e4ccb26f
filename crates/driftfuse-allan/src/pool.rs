//! Allan variance pooled over several runs of the same unit.
//!
//! One 12 h run cannot resolve bias instability: around the flat bottom only a few tens of
//! clusters fit in the record, so B scatters by tens of percent between seeds of the same unit.
//! Several held-out runs of the same unit are independent estimates of the same variance, so
//! [`pool_curves`] combines them per tau:
//!
//! * **Which taus:** only those present in **every** curve (matched by `tau_s` within a relative
//!   1e-9, and on the same averaging factor `m`). A tau only the longer runs reach would
//!   otherwise be "pooled" from a subset and look as well determined as the rest.
//! * **Variance:** the EDF-weighted mean, `sigma^2 = sum(edf_i sigma_i^2) / sum(edf_i)`. Each
//!   `edf_i sigma_i^2 / sigma^2` is chi-square with `edf_i` degrees of freedom, so the sum is
//!   chi-square with `sum(edf_i)`: the pooled point's **EDF is the sum of the EDFs** and its
//!   interval is recomputed from that EDF with [`crate::ci::chi2_bounds`], as [`crate::analyze`]
//!   does. `n` is the sum of the terms, `alpha` that of the curve with the largest EDF at that
//!   tau.
//! * **Record length:** `duration_s` of the pooled curve is the **shortest run's**, not the sum.
//!   The fit and slope-line window `tau <= T / 10` exists because no run has more than
//!   `T_run / tau` clusters at tau: pooling adds degrees of freedom, it does not make any run
//!   longer, so the window must stay that of a single run (the shortest, where it is tightest).
//!   `n_samples`, `n_used` and `segments` are sums (all the data that went in).
//! * **Confidence level:** an [`AllanCurve`] does not record the level its intervals were
//!   computed at; [`pool_curves`] uses the crate default (0.683, [`crate::CiOptions`]) and
//!   [`pool_curves_at`] takes it.
//!
//! All curves must be the same deviation at the same sample rate (relative 1e-9).

use crate::analyze::{AllanCurve, CiOptions, Point};
use crate::ci::chi2_bounds;
use crate::error::{AllanError, Result};

const REL_TOL: f64 = 1e-9;

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL_TOL * a.abs().max(b.abs())
}

/// Allan variance pooled over `curves` (runs of the same unit, same deviation and rate), with
/// intervals at the default confidence (0.683). See the module docs for the rules.
pub fn pool_curves(curves: &[AllanCurve]) -> Result<AllanCurve> {
    pool_curves_at(curves, CiOptions::default().confidence)
}

/// [`pool_curves`] with the pooled intervals at two-sided `confidence` (in (0, 1)).
pub fn pool_curves_at(curves: &[AllanCurve], confidence: f64) -> Result<AllanCurve> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(AllanError::BadOption {
            name: "confidence",
            reason: format!("{confidence} is not inside (0, 1)"),
        });
    }
    let Some(first) = curves.first() else {
        return Err(AllanError::Pool {
            reason: "no curves given".into(),
        });
    };
    for (i, c) in curves.iter().enumerate().skip(1) {
        if c.deviation != first.deviation {
            return Err(AllanError::Pool {
                reason: format!(
                    "curve {i} is {} but curve 0 is {}; analyse every run with the same deviation",
                    c.deviation.name(),
                    first.deviation.name()
                ),
            });
        }
        if !same(c.rate_hz, first.rate_hz) {
            return Err(AllanError::Pool {
                reason: format!(
                    "curve {i} is at {} Hz but curve 0 at {} Hz; resample the runs to one rate",
                    c.rate_hz, first.rate_hz
                ),
            });
        }
    }
    let mut points = Vec::with_capacity(first.points.len());
    for p0 in &first.points {
        let mut matched: Vec<&Point> = Vec::with_capacity(curves.len());
        for c in curves {
            match c
                .points
                .iter()
                .find(|p| p.m == p0.m && same(p.tau_s, p0.tau_s))
            {
                Some(p) => matched.push(p),
                None => break,
            }
        }
        if matched.len() < curves.len() {
            continue;
        }
        let edf: f64 = matched.iter().map(|p| p.edf).sum();
        let var = if edf > 0.0 && edf.is_finite() {
            matched.iter().map(|p| p.edf * p.dev * p.dev).sum::<f64>() / edf
        } else {
            matched.iter().map(|p| p.dev * p.dev).sum::<f64>() / matched.len() as f64
        };
        let dev = var.sqrt();
        if !dev.is_finite() {
            continue;
        }
        let (ci_low, ci_high) = chi2_bounds(dev, edf, confidence);
        let alpha = matched
            .iter()
            .max_by(|a, b| a.edf.total_cmp(&b.edf))
            .map_or(p0.alpha, |p| p.alpha);
        points.push(Point {
            tau_s: p0.tau_s,
            m: p0.m,
            n: matched.iter().map(|p| p.n).sum(),
            dev,
            ci_low,
            ci_high,
            edf,
            alpha,
        });
    }
    if points.is_empty() {
        return Err(AllanError::Pool {
            reason: "no tau is present in every curve; analyse the runs with the same tau set"
                .into(),
        });
    }
    Ok(AllanCurve {
        deviation: first.deviation,
        rate_hz: first.rate_hz,
        n_samples: curves.iter().map(|c| c.n_samples).sum(),
        n_used: curves.iter().map(|c| c.n_used).sum(),
        segments: curves.iter().map(|c| c.segments).sum(),
        duration_s: curves
            .iter()
            .map(|c| c.duration_s)
            .fold(f64::INFINITY, f64::min),
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{rate_dph, NoiseSpec};
    use crate::{analyze, AllanOptions, DataKind, Deviation};

    const RATE_HZ: f64 = 10.0;
    const N: usize = 200_000;
    const ARW_DEG_RT_H: f64 = 0.01;

    fn white(seed: u64, opts: &AllanOptions) -> AllanCurve {
        let spec = NoiseSpec {
            n_deg_rt_h: ARW_DEG_RT_H,
            ..Default::default()
        };
        analyze(
            &rate_dph(&spec, RATE_HZ, N, seed),
            DataKind::Rate,
            RATE_HZ,
            opts,
        )
        .unwrap()
    }

    #[test]
    fn two_white_runs_pool_to_the_truth_with_summed_edf() {
        let conf = 0.99;
        let opts = AllanOptions {
            ci: CiOptions {
                confidence: conf,
                ..CiOptions::default()
            },
            ..AllanOptions::default()
        };
        let (a, b) = (white(11, &opts), white(12, &opts));
        let pooled = pool_curves_at(&[a.clone(), b.clone()], conf).unwrap();
        assert_eq!(pooled.points.len(), a.points.len());
        assert_eq!(pooled.duration_s, a.duration_s);
        assert_eq!(pooled.n_samples, 2 * N);
        for ((p, pa), pb) in pooled.points.iter().zip(&a.points).zip(&b.points) {
            assert!((p.edf - (pa.edf + pb.edf)).abs() <= 1e-9 * p.edf, "{p:?}");
            assert_eq!(p.n, pa.n + pb.n);
            // A weighted mean lies between its parts...
            assert!(p.dev >= pa.dev.min(pb.dev) && p.dev <= pa.dev.max(pb.dev));
            // ...its interval is narrower than either run's...
            assert!(p.ci_high - p.ci_low < (pa.ci_high - pa.ci_low).min(pb.ci_high - pb.ci_low));
            // ...and covers the true white-noise deviation N / sqrt(tau) (deg/h, N in
            // deg/h * sqrt(s)) inside the fit window.
            if p.tau_s <= pooled.duration_s / 10.0 {
                let truth = ARW_DEG_RT_H * 60.0 / p.tau_s.sqrt();
                assert!(
                    p.ci_low <= truth && truth <= p.ci_high,
                    "tau {} s: {} .. {} does not cover {truth}",
                    p.tau_s,
                    p.ci_low,
                    p.ci_high
                );
            }
        }
    }

    #[test]
    fn pooling_one_curve_returns_it() {
        let a = white(3, &AllanOptions::default());
        let p = pool_curves(std::slice::from_ref(&a)).unwrap();
        assert_eq!(p.points.len(), a.points.len());
        assert_eq!(
            (p.deviation, p.rate_hz, p.n_samples, p.duration_s),
            (a.deviation, a.rate_hz, a.n_samples, a.duration_s)
        );
        for (x, y) in p.points.iter().zip(&a.points) {
            assert_eq!((x.tau_s, x.m, x.n, x.alpha), (y.tau_s, y.m, y.n, y.alpha));
            assert_eq!(x.edf, y.edf);
            for (u, v) in [(x.dev, y.dev), (x.ci_low, y.ci_low), (x.ci_high, y.ci_high)] {
                assert!((u - v).abs() <= 1e-12 * v, "{x:?} vs {y:?}");
            }
        }
    }

    #[test]
    fn only_common_taus_and_the_shortest_run_are_kept() {
        let opts = AllanOptions::default();
        let long = white(5, &opts);
        let spec = NoiseSpec {
            n_deg_rt_h: ARW_DEG_RT_H,
            ..Default::default()
        };
        let short = analyze(
            &rate_dph(&spec, RATE_HZ, N / 8, 6),
            DataKind::Rate,
            RATE_HZ,
            &opts,
        )
        .unwrap();
        assert!(short.points.len() < long.points.len());
        let p = pool_curves(&[long.clone(), short.clone()]).unwrap();
        assert_eq!(p.points.len(), short.points.len());
        assert_eq!(p.duration_s, short.duration_s);
        assert_eq!(p.n_used, long.n_used + short.n_used);
    }

    #[test]
    fn mismatched_curves_are_refused() {
        let opts = AllanOptions::default();
        let a = white(1, &opts);
        let mut b = white(2, &opts);
        b.rate_hz = 100.0;
        let e = pool_curves(&[a.clone(), b]).unwrap_err();
        assert!(matches!(e, AllanError::Pool { .. }), "{e}");
        assert!(e.to_string().contains("Hz"), "{e}");
        let mut c = white(2, &opts);
        c.deviation = Deviation::Mdev;
        assert!(pool_curves(&[a.clone(), c]).is_err());
        assert!(matches!(pool_curves(&[]), Err(AllanError::Pool { .. })));
        assert!(matches!(
            pool_curves_at(&[a], 1.5),
            Err(AllanError::BadOption { .. })
        ));
    }
}
