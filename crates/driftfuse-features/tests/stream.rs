//! `FeatureStream` (one row at a time, bounded memory) gives the bits of `derive` (the whole
//! grid at once) on the same aligned rows: warm-up, holes, defines, lags, nested slopes.

use std::collections::BTreeMap;

use driftfuse_features::expr::BinOp;
use driftfuse_features::{
    derive, Aligned, DeriveOptions, FeatureExpr, FeatureGraph, FeatureStream, GapReport, GraphNode,
    SlopeWindow, TimeSpan,
};
use polars::prelude::{Column, DataFrame};

const S: i64 = 1_000_000_000;

/// A deterministic pseudo-random sequence in [0, 1).
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

/// An aligned table on a 1 s grid starting at `start` s, with holes, three signals.
fn aligned(start: i64, n: i64, seed: u64) -> Aligned {
    let mut s = seed;
    let ks: Vec<i64> = (start..start + n)
        .filter(|k| !(k % 997 < 40 || (k % 131 == 7) || (3000..3400).contains(k)))
        .collect();
    let mut cols = vec![Column::new(
        "t_ns".into(),
        ks.iter().map(|k| k * S).collect::<Vec<_>>(),
    )];
    for (name, base, amp) in [("T_a", 20.0, 30.0), ("T_b", 21.0, 29.0), ("I", 2.5, 0.1)] {
        let v: Vec<f64> = ks
            .iter()
            .map(|&k| base + amp * (k as f64 / 2000.0).sin() + 0.01 * lcg(&mut s))
            .collect();
        cols.push(Column::new(name.into(), v));
    }
    let rate: Vec<f64> = ks.iter().map(|_| 7.0 + lcg(&mut s)).collect();
    let bias: Vec<f64> = rate.iter().map(|r| r - 7.0).collect();
    cols.push(Column::new("rate_dph".into(), rate));
    cols.push(Column::new("bias_dph".into(), bias));
    Aligned {
        frame: DataFrame::new(ks.len(), cols).expect("frame"),
        gap_report: GapReport::default(),
        period: TimeSpan::parse("1s").expect("1s"),
        signals: vec!["T_a".into(), "T_b".into(), "I".into()],
    }
}

fn col(frame: &DataFrame, name: &str) -> Vec<f64> {
    frame
        .column(name)
        .expect("column")
        .f64()
        .expect("f64")
        .into_no_null_iter()
        .collect()
}

/// Features holding every kind of graph node (checked by `every_node_kind_is_walked`).
fn every_kind() -> Vec<FeatureExpr> {
    [
        "T",
        "T^2",
        "d/dt(T)@5min",
        "d/dt(T)@20min",
        "grad(T_a,T_b)",
        "I",
        "d/dt(I)@10min",
        "lag(T, 2min)",
        "d/dt(lag(I, 30s))@1min * 2 + T / I",
        "mean(T_a, T_b, I) - -T",
        "I^0.5",
        "from_start(I)",
        "from_start(lag(T, 2min)) * 2",
        "3.5",
    ]
    .iter()
    .map(|s| FeatureExpr::parse(s).expect("parse"))
    .collect()
}

fn define_t() -> BTreeMap<String, FeatureExpr> {
    let mut define = BTreeMap::new();
    define.insert(
        "T".to_string(),
        FeatureExpr::parse("mean(T_a, T_b)").expect("T"),
    );
    define
}

/// The kind of a node, matched without a wildcard: a new kind of node does not compile here
/// until this test (and so every walker it runs) knows it.
fn kind(n: &GraphNode) -> &'static str {
    match n {
        GraphNode::Const(_) => "const",
        GraphNode::Signal(_) => "signal",
        GraphNode::Neg(_) => "neg",
        GraphNode::Bin(BinOp::Add, ..) => "add",
        GraphNode::Bin(BinOp::Sub, ..) => "sub",
        GraphNode::Bin(BinOp::Mul, ..) => "mul",
        GraphNode::Bin(BinOp::Div, ..) => "div",
        GraphNode::Powi(..) => "powi",
        GraphNode::Powf(..) => "powf",
        GraphNode::Mean(_) => "mean",
        GraphNode::Lag { .. } => "lag",
        GraphNode::FromStart(_) => "from_start",
        GraphNode::Slope { .. } => "slope",
    }
}

/// The graph of `every_kind` holds every node kind, so the bit-for-bit comparison below walks
/// each kind through both walkers (batch and stream).
#[test]
fn every_node_kind_is_walked() {
    let options = DeriveOptions {
        define: define_t(),
        ..DeriveOptions::default()
    };
    let signals = ["T_a".to_string(), "T_b".to_string(), "I".to_string()];
    let period = TimeSpan::parse("1s").expect("1s");
    let graph =
        FeatureGraph::lower(&every_kind(), &options.define, period, &signals).expect("lower");
    let kinds: std::collections::BTreeSet<&str> = graph.nodes().iter().map(kind).collect();
    let all = [
        "add",
        "const",
        "div",
        "from_start",
        "lag",
        "mean",
        "mul",
        "neg",
        "powf",
        "powi",
        "signal",
        "slope",
        "sub",
    ];
    assert_eq!(kinds.into_iter().collect::<Vec<_>>(), all);
    // Identical subexpressions are one node: `T` (the definition) and `lag(T, 2min)` appear in
    // several features, each once in the graph.
    let lags = graph
        .nodes()
        .iter()
        .filter(|n| matches!(n, GraphNode::Lag { bins: 120, .. }))
        .count();
    assert_eq!(lags, 1);
    assert_eq!(graph.outputs().len(), every_kind().len());
}

#[test]
fn stream_gives_derives_bits_row_for_row() {
    let features = every_kind();
    let define = define_t();
    for (start, min_window_fraction) in [(0, 0.75), (123_457, 0.5), (-5000, 0.9)] {
        let options = DeriveOptions {
            slope: SlopeWindow::Causal,
            min_window_fraction,
            define: define.clone(),
        };
        let a = aligned(start, 12_000, 7 + start as u64);
        let table = derive(&a, &features, &options).expect("derive");
        let mut stream =
            FeatureStream::new(&features, &options, a.period, &a.signals).expect("stream");
        assert_eq!(stream.history_bins(), 1199); // d/dt(T)@20min: the row and 1199 bins before
        let t: Vec<i64> = a
            .frame
            .column("t_ns")
            .unwrap()
            .i64()
            .unwrap()
            .into_no_null_iter()
            .collect();
        let sig: Vec<Vec<f64>> = a.signals.iter().map(|s| col(&a.frame, s)).collect();
        let kept: Vec<i64> = table.times_ns().unwrap();
        let want: Vec<Vec<f64>> = table
            .features
            .iter()
            .map(|f| col(&table.frame, f))
            .collect();
        let mut out = vec![0.0; features.len()];
        let mut row = 0;
        let mut defined = 0;
        for (i, &ti) in t.iter().enumerate() {
            let values: Vec<f64> = sig.iter().map(|c| c[i]).collect();
            stream.push(ti, &values, &mut out).expect("push");
            let all = out.iter().all(|v| v.is_finite());
            if row < kept.len() && kept[row] == ti {
                assert!(
                    all,
                    "row at {ti} is defined in derive, not in the stream: {out:?}"
                );
                for (j, w) in want.iter().enumerate() {
                    assert_eq!(
                        out[j].to_bits(),
                        w[row].to_bits(),
                        "{} at t = {ti}: stream {} vs derive {}",
                        table.features[j],
                        out[j],
                        w[row]
                    );
                }
                row += 1;
                defined += 1;
            } else {
                assert!(
                    !all,
                    "row at {ti} is dropped by derive, defined in the stream"
                );
            }
        }
        assert_eq!(row, kept.len());
        assert!(defined > 2000, "{defined}");
    }
}

#[test]
fn centred_slopes_and_misordered_rows_are_refused() {
    let f = vec![FeatureExpr::parse("d/dt(x)@10s").unwrap()];
    let options = DeriveOptions {
        slope: SlopeWindow::Centred,
        ..DeriveOptions::default()
    };
    let period = TimeSpan::parse("1s").unwrap();
    let e = FeatureStream::new(&f, &options, period, &["x".into()]).unwrap_err();
    assert!(e.to_string().contains("causal"), "{e}");
    let mut s = FeatureStream::new(&f, &DeriveOptions::default(), period, &["x".into()]).unwrap();
    let mut out = [0.0];
    s.push(10 * S, &[1.0], &mut out).unwrap();
    assert!(s.push(10 * S, &[1.0], &mut out).is_err());
    assert!(s.push(11 * S + 1, &[1.0], &mut out).is_err());
    assert!(s.push(12 * S, &[1.0, 2.0], &mut out).is_err());
    let e = FeatureStream::new(&f, &DeriveOptions::default(), period, &["y".into()]).unwrap_err();
    assert!(e.to_string().contains("unknown signal"), "{e}");
}
