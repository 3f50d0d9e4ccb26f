//! Gap policy on allantools' gradev pair (samples 401-600 of `y.dat` set to NaN in `y_gap.dat`).

use driftfuse_allan::{analyze, AllanError, AllanOptions, DataKind, Deviation, GapPolicy, TauSet};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/allan/gradev");

fn values(name: &str) -> Vec<f64> {
    std::fs::read_to_string(format!("{DATA}/{name}"))
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| l.trim().parse::<f64>().unwrap())
        .collect()
}

#[test]
fn gaps_error_by_default_with_the_index() {
    let y = values("y_gap.dat");
    let err = analyze(&y, DataKind::Angle, 1.0, &AllanOptions::default()).unwrap_err();
    assert!(
        matches!(err, AllanError::NonFinite { index: 400, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("split"));
}

#[test]
fn split_segments_pool_and_never_emit_nan() {
    let full = values("y.dat");
    let gap = values("y_gap.dat");
    assert_eq!(gap.iter().filter(|v| v.is_nan()).count(), 200);
    for dev in Deviation::ALL {
        for kind in [DataKind::Angle, DataKind::Rate] {
            let opts = AllanOptions {
                deviation: dev,
                taus: TauSet::All,
                gaps: GapPolicy::Split,
                ..Default::default()
            };
            let a = analyze(&full, kind, 1.0, &opts).unwrap();
            let b = analyze(&gap, kind, 1.0, &opts).unwrap();
            assert_eq!(b.segments, 2);
            assert_eq!(b.n_used, 800);
            for p in &b.points {
                assert!(p.dev.is_finite() && p.ci_low.is_finite() && p.ci_high.is_finite());
                assert!(p.ci_low <= p.dev && p.dev <= p.ci_high);
            }
            // allantools' gradev check: |log(dev / dev_gap)| < 1 wherever both exist (here where
            // the gapped estimate has at least 20 terms; non-overlapping ones have very few).
            let mut common = 0;
            for p in b.points.iter().filter(|p| p.n >= 20) {
                if let Some(q) = a.points.iter().find(|q| q.m == p.m) {
                    assert!((q.dev / p.dev).ln().abs() < 1.0, "{dev:?} m={}", p.m);
                    common += 1;
                }
            }
            assert!(common > 10, "{dev:?}");
            // Pooled n is the sum of the segments' n.
            let p1 = &b.points[0];
            let seg = |len: usize| dev.n_terms(len, p1.m);
            let extra = if kind == DataKind::Rate { 1 } else { 0 };
            assert_eq!(p1.n, seg(400 + extra) + seg(400 + extra), "{dev:?}");
        }
    }
}

#[test]
fn segments_built_once_serve_several_deviations() {
    use driftfuse_allan::Segments;
    let full = values("y.dat");
    let gap = values("y_gap.dat");
    for (data, gaps) in [(&full, GapPolicy::Error), (&gap, GapPolicy::Split)] {
        let segs = Segments::new(data.clone(), DataKind::Rate, 1.0, gaps).unwrap();
        for dev in [Deviation::Oadev, Deviation::Mdev] {
            let opts = AllanOptions {
                deviation: dev,
                gaps,
                ..Default::default()
            };
            let a = segs.analyze(&opts).unwrap();
            let b = analyze(data, DataKind::Rate, 1.0, &opts).unwrap();
            assert_eq!(a, b, "{dev:?} {gaps:?}");
        }
    }
    assert!(Segments::new(gap, DataKind::Rate, 1.0, GapPolicy::Error).is_err());
}
