//! Property tests: resampling conserves the gyro's pulses, and feature expressions survive
//! printing and parsing again.

use driftfuse_features::{
    expr::{BinOp, Node},
    resample, FeatureExpr, GapFill, GyroSpec, ResampleSpec, TimeSpan,
};
use polars::prelude::{Column, DataFrame};
use proptest::prelude::*;
// A fixed seed: CI runs the same cases every time (a property that fails, fails reproducibly).
use proptest::test_runner::RngSeed;

const MS: i64 = 1_000_000;
/// Degrees per pulse.
const PE: f64 = 1e-4;

fn frame(t: Vec<i64>, v: Vec<f64>) -> DataFrame {
    let n = t.len();
    DataFrame::new(
        n,
        vec![
            Column::new("t_ns".into(), t),
            Column::new("value".into(), v),
        ],
    )
    .expect("frame")
}

fn col_f64(frame: &DataFrame, name: &str) -> Vec<f64> {
    frame
        .column(name)
        .expect(name)
        .f64()
        .expect("f64")
        .into_no_null_iter()
        .collect()
}

fn col_i64(frame: &DataFrame, name: &str) -> Vec<i64> {
    frame
        .column(name)
        .expect(name)
        .i64()
        .expect("i64")
        .into_no_null_iter()
        .collect()
}

/// Pulse counts at a fixed interval, with an optional run of samples removed (a gap).
fn pulse_log() -> impl Strategy<Value = (i64, Vec<i64>, Vec<f64>, i64)> {
    (
        prop::sample::select(vec![50i64, 100, 200, 250]),
        prop::sample::select(vec![1i64, 2, 5]),
        prop::collection::vec(0u32..1000, 20..600),
        any::<bool>(),
        any::<prop::sample::Index>(),
        1usize..200,
    )
        .prop_map(|(dt_ms, period_s, pulses, gap, at, len)| {
            let n = pulses.len();
            let start = at.index(n);
            // At most a third of the samples go, so the median interval (the nominal one the
            // resampler assumes after a gap) stays the logging interval.
            let stop = if gap {
                (start + len.min(n / 3)).min(n - 1)
            } else {
                start
            };
            let (mut t, mut v) = (Vec::new(), Vec::new());
            for (i, p) in pulses.into_iter().enumerate() {
                // Keep the first and last samples so the log never vanishes.
                if i == 0 || i < start || i >= stop {
                    t.push(i as i64 * dt_ms * MS);
                    v.push(f64::from(p));
                }
            }
            (dt_ms * MS, t, v, period_s * 1_000_000_000)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: RngSeed::Fixed(0x5eed_d1f7), failure_persistence: None, ..ProptestConfig::default() })]

    /// Σ over bins of rate × covered duration is Σ pulses × pulse equivalent (in deg·h/h).
    #[test]
    fn resampling_conserves_pulses((dt_ns, t, pulses, period_ns) in pulse_log()) {
        let spec = ResampleSpec {
            period: TimeSpan::from_ns(period_ns).expect("period"),
            coverage_min_fraction: 1e-6,
            max_gap: TimeSpan::parse("0s").expect("0s"),
            fill: GapFill::Hold,
            gyro: GyroSpec::pulses("gyro_pulses", PE, 0.0),
        };
        let signals = vec![("gyro_pulses".to_string(), frame(t.clone(), pulses.clone()))];
        let aligned = resample(&signals, &spec).expect("resample");
        let bins = col_i64(&aligned.frame, "t_ns");
        let rate = col_f64(&aligned.frame, "rate_dph");
        // Every sample covers one interval (the time since the previous one, or one nominal
        // interval after a gap), so a bin covers its sample count × the interval.
        let covered_s = |bin: i64| {
            let count = t.iter().filter(|&&ti| ti.div_euclid(period_ns) * period_ns == bin).count();
            count as f64 * dt_ns as f64 * 1e-9
        };
        let got: f64 = bins.iter().zip(&rate).map(|(&b, &r)| r * covered_s(b)).sum();
        let want = pulses.iter().sum::<f64>() * PE * 3600.0;
        prop_assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1e-300),
            "Σ rate × covered = {got}, Σ pulses × PE × 3600 = {want}"
        );
    }
}

/// A source string from the grammar. Spaces between tokens are optional, never inside a
/// duration or a name.
fn expr_source() -> impl Strategy<Value = String> {
    let sp = || prop::sample::select(vec!["", " "]);
    let leaf = prop_oneof![
        prop::sample::select(vec!["T", "T_a", "T_b", "I", "dither_hz", "x.y"])
            .prop_map(String::from),
        (
            0u32..1000,
            prop::sample::select(vec!["", ".5", ".25", "e-3", "E2"])
        )
            .prop_map(|(i, f)| format!("{i}{f}")),
    ];
    let dur = prop::sample::select(vec!["10s", "1min", "5min", "2h", "500ms", "1.5s"]);
    leaf.prop_recursive(4, 32, 3, move |inner| {
        prop_oneof![
            (
                inner.clone(),
                prop::sample::select(vec!["+", "-", "*", "/"]),
                inner.clone(),
                sp()
            )
                .prop_map(|(a, op, b, s)| format!("({a}){s}{op}{s}({b})")),
            (inner.clone(), 1u32..4, sp()).prop_map(|(a, k, s)| format!("({a}){s}^{s}{k}")),
            (inner.clone(), sp()).prop_map(|(a, s)| format!("-{s}({a})")),
            prop::collection::vec(inner.clone(), 1..4)
                .prop_map(|args| format!("mean({})", args.join(", "))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("grad({a},{b})")),
            (inner.clone(), dur.clone(), sp()).prop_map(|(a, d, s)| format!("lag({a},{s}{d})")),
            (inner.clone(), dur.clone(), sp()).prop_map(|(a, d, s)| format!("d/dt({a}){s}@{s}{d}")),
            (inner.clone(), sp()).prop_map(|(a, s)| format!("from_start({s}{a}{s})")),
            (inner, 1u32..4).prop_map(|(a, k)| format!("pow({a}, {k})")),
        ]
    })
}

/// The tree in a canonical, fully parenthesised form without positions; it is itself a valid
/// source string.
fn canon(n: &Node) -> String {
    match n {
        Node::Number(v) => format!("{v}"),
        Node::Signal { name, .. } => name.clone(),
        Node::Neg(a) => format!("(-{})", canon(a)),
        Node::Binary(op, a, b) => {
            let op = match op {
                BinOp::Add => "+",
                BinOp::Sub => "-",
                BinOp::Mul => "*",
                BinOp::Div => "/",
            };
            format!("({}{op}{})", canon(a), canon(b))
        }
        Node::Pow(a, p) => format!("({})^{p}", canon(a)),
        Node::Mean(args) => format!(
            "mean({})",
            args.iter().map(canon).collect::<Vec<_>>().join(",")
        ),
        Node::Grad(a, b) => format!("grad({},{})", canon(a), canon(b)),
        Node::Lag { arg, by, .. } => format!("lag({},{}ns)", canon(arg), by.as_ns()),
        Node::FromStart(a) => format!("from_start({})", canon(a)),
        Node::Slope { arg, window, .. } => format!("d/dt({})@{}ns", canon(arg), window.as_ns()),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, rng_seed: RngSeed::Fixed(0x5eed_d1f7), failure_persistence: None, ..ProptestConfig::default() })]

    /// Any grammar string parses; printing it and parsing again gives the same expression; the
    /// tree printed canonically parses to the same tree; spacing does not change the tree.
    #[test]
    fn expressions_round_trip(src in expr_source()) {
        let e = FeatureExpr::parse(&src).map_err(|err| TestCaseError::fail(format!("{src}: {err}")))?;
        let again = FeatureExpr::parse(&e.to_string()).expect("reparse of to_string");
        prop_assert_eq!(&again, &e);
        prop_assert_eq!(again.name(), e.name());
        let c = canon(e.root());
        let from_canon = FeatureExpr::parse(&c).map_err(|err| TestCaseError::fail(format!("{c}: {err}")))?;
        prop_assert_eq!(canon(from_canon.root()), c.clone());
        let compact = src.replace(' ', "");
        let e2 = FeatureExpr::parse(&compact).expect("compact form parses");
        prop_assert_eq!(canon(e2.root()), c);
    }
}
