//! Feature derivation against hand-computed values, causality, holes, errors, determinism.

use driftfuse_features::{
    derive, Aligned, DeriveOptions, FeatureError, FeatureExpr, FeatureTable, GapReport,
    SlopeWindow, TimeSpan,
};
use polars::prelude::{Column, DataFrame};

const S: i64 = 1_000_000_000;

/// An aligned table on a 1 s grid at bins `ks`, with signal columns given as functions of the bin.
fn aligned(ks: &[i64], signals: &[(&str, &dyn Fn(i64) -> f64)]) -> Aligned {
    let n = ks.len();
    let mut cols = vec![Column::new(
        "t_ns".into(),
        ks.iter().map(|k| k * S).collect::<Vec<_>>(),
    )];
    for (name, f) in signals {
        cols.push(Column::new(
            (*name).into(),
            ks.iter().map(|&k| f(k)).collect::<Vec<f64>>(),
        ));
    }
    let rate: Vec<f64> = ks.iter().map(|&k| 100.0 + k as f64).collect();
    let bias: Vec<f64> = rate.iter().map(|r| r - 100.0).collect();
    cols.push(Column::new("rate_dph".into(), rate));
    cols.push(Column::new("bias_dph".into(), bias));
    Aligned {
        frame: DataFrame::new(n, cols).expect("frame"),
        gap_report: GapReport::default(),
        period: TimeSpan::parse("1s").expect("1s"),
        signals: signals.iter().map(|(n, _)| n.to_string()).collect(),
    }
}

fn exprs(list: &[&str]) -> Vec<FeatureExpr> {
    list.iter()
        .map(|s| FeatureExpr::parse(s).expect("valid expression"))
        .collect()
}

fn column(table: &FeatureTable, name: &str) -> Vec<f64> {
    table
        .frame
        .column(name)
        .expect("column")
        .f64()
        .expect("f64")
        .into_no_null_iter()
        .collect()
}

fn times(table: &FeatureTable) -> Vec<i64> {
    table
        .times_ns()
        .expect("t_ns")
        .iter()
        .map(|t| t / S)
        .collect()
}

fn t_a(k: i64) -> f64 {
    20.0 + 0.5 * k as f64
}
fn t_b(k: i64) -> f64 {
    18.0 + (k * k) as f64 * 0.1
}
fn current(k: i64) -> f64 {
    1.0 + (k % 3) as f64
}

#[test]
fn each_derivation_matches_a_hand_computed_value() {
    let ks: Vec<i64> = (0..10).collect();
    let a = aligned(&ks, &[("T_a", &t_a), ("T_b", &t_b), ("I", &current)]);
    let list = [
        "T_a",
        "mean(T_a,T_b)",
        "T_a^2",
        "pow(T_b, 3)",
        "grad(T_a,T_b)",
        "lag(T_a, 2s)",
        "T_a*I",
        "-T_a/I + 1",
        "d/dt(T_b)@5s",
        "d/dt(2*T_a)@3s",
        "from_start(T_a)",
        "from_start(lag(T_a, 2s))",
    ];
    let table = derive(&a, &exprs(&list), &DeriveOptions::default()).expect("derive");
    // lag 2 s drops bins 0-1; the 5 s causal window drops bins 0-3.
    assert_eq!(times(&table), vec![4, 5, 6, 7, 8, 9]);
    assert_eq!(table.report.input_rows, 10);
    assert_eq!(table.report.output_rows, 6);
    assert_eq!(
        table.report.undefined_rows[5],
        ("lag(T_a, 2s)".to_string(), 2)
    );
    assert_eq!(
        table.report.undefined_rows[8],
        ("d/dt(T_b)@5s".to_string(), 4)
    );
    assert_eq!(
        table.report.undefined_rows[9],
        ("d/dt(2*T_a)@3s".to_string(), 2)
    );
    let k = 6; // row index 2
    let row = 2;
    let close = |name: &str, want: f64| {
        let got = column(&table, name)[row];
        assert!((got - want).abs() < 1e-12, "{name}: {got} vs {want}");
    };
    close("T_a", 23.0);
    close("mean(T_a,T_b)", (23.0 + 21.6) / 2.0);
    close("T_a^2", 529.0);
    close("pow(T_b, 3)", 21.6_f64.powi(3));
    close("grad(T_a,T_b)", 23.0 - 21.6);
    close("lag(T_a, 2s)", t_a(k - 2));
    close("T_a*I", 23.0 * current(k));
    close("-T_a/I + 1", -23.0 / current(k) + 1.0);
    // LS slope of 0.1 k^2 over k-4..=k: 0.1 * 2 * (k - 2) per bin, bins are 1 s.
    close("d/dt(T_b)@5s", 0.2 * (k - 2) as f64);
    close("d/dt(2*T_a)@3s", 1.0);
    // Relative to the first defined row: bin 0 for T_a, bin 2 for its 2 s lag (whose value
    // there is T_a at bin 0).
    close("from_start(T_a)", t_a(k) - t_a(0));
    close("from_start(lag(T_a, 2s))", t_a(k - 2) - t_a(0));
    let target = table.target_dph().expect("target");
    assert_eq!(target.to_vec(), vec![4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
}

#[test]
fn causal_slope_uses_no_future_samples() {
    let ks: Vec<i64> = (0..40).collect();
    let base = |k: i64| (k as f64 * 0.3).sin();
    let perturbed = |k: i64| {
        if k > 25 {
            base(k) + 100.0 * k as f64
        } else {
            base(k)
        }
    };
    let list = exprs(&["d/dt(T)@6s", "lag(d/dt(T)@4s, 3s)"]);
    let causal = DeriveOptions::default();
    let one = derive(&aligned(&ks, &[("T", &base)]), &list, &causal).expect("derive");
    let two = derive(&aligned(&ks, &[("T", &perturbed)]), &list, &causal).expect("derive");
    for name in ["d/dt(T)@6s", "lag(d/dt(T)@4s, 3s)"] {
        let (a, b) = (column(&one, name), column(&two, name));
        for (i, t) in times(&one).iter().enumerate() {
            if *t <= 25 {
                assert_eq!(
                    a[i].to_bits(),
                    b[i].to_bits(),
                    "{name} at {t} saw the future"
                );
            }
        }
        assert_ne!(a.last(), b.last());
    }
    // A centred window does look ahead: the row at 24 changes.
    let centred = DeriveOptions {
        slope: SlopeWindow::Centred,
        ..DeriveOptions::default()
    };
    let list = exprs(&["d/dt(T)@6s"]);
    let one = derive(&aligned(&ks, &[("T", &base)]), &list, &centred).expect("derive");
    let two = derive(&aligned(&ks, &[("T", &perturbed)]), &list, &centred).expect("derive");
    let at = |t: &FeatureTable, k: i64| {
        let i = times(t).iter().position(|x| *x == k).expect("row present");
        column(t, "d/dt(T)@6s")[i]
    };
    assert_ne!(at(&one, 24), at(&two, 24));
    // Centred 6 s = 3 bins either side: rows 0-2 and 37-39 are undefined.
    assert_eq!(times(&one).first(), Some(&3));
    assert_eq!(times(&one).last(), Some(&36));
    // On a ramp the centred slope is exact.
    let ramp = derive(&aligned(&ks, &[("T", &t_a)]), &list, &centred).expect("derive");
    assert!(column(&ramp, "d/dt(T)@6s")
        .iter()
        .all(|s| (s - 0.5).abs() < 1e-12));
}

#[test]
fn windows_and_lags_count_time_across_holes() {
    // Bins 5 and 6 were dropped by the gap policy.
    let ks: Vec<i64> = (0..12).filter(|k| *k != 5 && *k != 6).collect();
    let a = aligned(&ks, &[("T_a", &t_a)]);
    let lag = derive(&a, &exprs(&["lag(T_a, 2s)"]), &DeriveOptions::default()).expect("lag");
    // Rows 7 and 8 would lag into the hole; rows 0 and 1 into the warm-up.
    assert_eq!(times(&lag), vec![2, 3, 4, 9, 10, 11]);
    assert_eq!(column(&lag, "lag(T_a, 2s)")[3], t_a(7));
    assert_eq!(lag.report.undefined_rows[0].1, 4);
    // A 4-bin window needs 3 present bins at the default 0.75; around the hole it has fewer.
    let slope = derive(&a, &exprs(&["d/dt(T_a)@4s"]), &DeriveOptions::default()).expect("slope");
    assert_eq!(times(&slope), vec![3, 4, 9, 10, 11]);
    assert!(column(&slope, "d/dt(T_a)@4s")
        .iter()
        .all(|s| (s - 0.5).abs() < 1e-12));
    let strict = DeriveOptions {
        min_window_fraction: 1.0,
        ..DeriveOptions::default()
    };
    let slope = derive(&a, &exprs(&["d/dt(T_a)@4s"]), &strict).expect("slope");
    assert_eq!(times(&slope), vec![3, 4, 10, 11]);
}

#[test]
fn errors_name_the_feature_and_position() {
    let ks: Vec<i64> = (0..10).collect();
    let a = aligned(&ks, &[("T_a", &t_a), ("T_b", &t_b)]);
    let msg = |list: &[&str]| {
        derive(&a, &exprs(list), &DeriveOptions::default())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let m = msg(&["mean(T_a, T_c)"]);
    assert!(
        m.contains("column 11") && m.contains("unknown signal `T_c`"),
        "{m}"
    );
    assert!(
        m.contains("did you mean `T_a`?") || m.contains("did you mean `T_b`?"),
        "{m}"
    );
    let m = msg(&["bias_dph * 2"]);
    assert!(m.contains("target"), "{m}");
    let m = msg(&["d/dt(T_a)@1500ms"]);
    assert!(
        m.contains("window 1500ms") && m.contains("period 1s"),
        "{m}"
    );
    let m = msg(&["lag(T_a, 1500ms)"]);
    assert!(m.contains("lag 1500ms is not a whole multiple"), "{m}");
    let m = msg(&["d/dt(T_a)@1s"]);
    assert!(m.contains(">= 2"), "{m}");
    let m = msg(&["T_a", " T_a "]);
    assert!(m.contains("given twice"), "{m}");
    let m = msg(&["lag(T_a, 1min)"]);
    assert!(m.contains("no row"), "{m}");
    let m = msg(&["T_a / 0"]);
    assert!(m.contains("`T_a / 0` undefined on 10"), "{m}");
    let mut off_grid = aligned(&[0, 2, 3], &[("T_a", &t_a)]);
    off_grid.period = TimeSpan::parse("2s").expect("2s");
    let m = derive(&off_grid, &exprs(&["T_a"]), &DeriveOptions::default())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        m.contains("row 2") && m.contains("not on the 2s grid"),
        "{m}"
    );
}

#[test]
fn matrix_follows_the_requested_order() {
    let ks: Vec<i64> = (0..6).collect();
    let a = aligned(&ks, &[("T_a", &t_a), ("T_b", &t_b)]);
    let table = derive(&a, &exprs(&["T_a", "T_b"]), &DeriveOptions::default()).expect("derive");
    let (x, t) = table.to_matrix(&["T_b", "T_a"]).expect("matrix");
    assert_eq!(x.dim(), (6, 2));
    assert_eq!(x[[3, 0]], t_b(3));
    assert_eq!(x[[3, 1]], t_a(3));
    assert_eq!(t[3], 3 * S);
    let err = table.to_matrix(&["T_c"]).err();
    assert!(
        matches!(
            &err,
            Some(FeatureError::UnknownFeature {
                suggestion: Some(_),
                ..
            })
        ),
        "{err:?}"
    );
}

#[test]
fn features_and_options_read_from_toml() {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Sub {
        features: Vec<FeatureExpr>,
        derive: DeriveOptions,
    }
    let sub: Sub = toml::from_str(
        r#"
        features = ["mean(T_a,T_b)", "d/dt(T_a)@10min"]
        [derive]
        slope = "centred"
    "#,
    )
    .expect("valid");
    assert_eq!(sub.features[1].name(), "d/dt(T_a)@10min");
    assert_eq!(sub.derive.slope, SlopeWindow::Centred);
    assert_eq!(sub.derive.min_window_fraction, 0.75);
    let err = toml::from_str::<Sub>("features = [\"maen(T_a)\"]\n[derive]\n")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("did you mean `mean`"), "{err}");
    let err = toml::from_str::<Sub>("features = []\n[derive]\nslopes = \"causal\"\n")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("slopes"), "{err}");
}

#[test]
fn derivation_is_deterministic() {
    let ks: Vec<i64> = (0..200).filter(|k| k % 17 != 3).collect();
    let wobble = |k: i64| (k as f64 * 0.731).sin() * 3.0 + k as f64 * 0.01;
    let a = aligned(&ks, &[("T_a", &wobble), ("T_b", &t_b)]);
    let list = exprs(&["d/dt(T_a)@10s", "grad(T_a,T_b)^2", "lag(T_a*T_b, 5s)"]);
    let one = derive(&a, &list, &DeriveOptions::default()).expect("one");
    let two = derive(&a, &list, &DeriveOptions::default()).expect("two");
    let names = ["d/dt(T_a)@10s", "grad(T_a,T_b)^2", "lag(T_a*T_b, 5s)"];
    let (x1, _) = one.to_matrix(&names).expect("x1");
    let (x2, _) = two.to_matrix(&names).expect("x2");
    let bits = |x: &ndarray::Array2<f64>| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&x1), bits(&x2));
    assert!(one.frame.equals(&two.frame));
}

#[test]
fn defined_names_compose_like_signals() {
    let ks: Vec<i64> = (0..8).collect();
    let a = aligned(&ks, &[("T_a", &t_a), ("T_b", &t_b)]);
    let options: DeriveOptions = toml::from_str(
        r#"
        [define]
        T = "mean(T_a,T_b)"
        T2 = "T^2"
    "#,
    )
    .expect("options");
    let list = exprs(&["T", "T2", "d/dt(T)@3s"]);
    assert_eq!(
        options.signals_of(&list),
        vec!["T_a".to_string(), "T_b".to_string()]
    );
    let table = derive(&a, &list, &options).expect("derive");
    let t = |k: i64| (t_a(k) + t_b(k)) / 2.0;
    let row = 3; // k = 5
    assert_eq!(column(&table, "T")[row], t(5));
    assert_eq!(column(&table, "T2")[row], t(5).powi(2));
    // LS slope over k = 3, 4, 5 is (t(5) - t(3)) / 2 for three equally spaced points.
    let want = (t(5) - t(3)) / 2.0;
    assert!((column(&table, "d/dt(T)@3s")[row] - want).abs() < 1e-12);

    let mut cyclic = DeriveOptions::default();
    for (k, v) in [("X", "T_a + Y"), ("Y", "2*X")] {
        cyclic
            .define
            .insert(k.into(), FeatureExpr::parse(v).expect("def"));
    }
    let m = derive(&a, &exprs(&["X"]), &cyclic)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(m.contains("X -> Y -> X"), "{m}");
    let mut shadow = DeriveOptions::default();
    shadow
        .define
        .insert("T_a".into(), FeatureExpr::parse("T_b").expect("def"));
    let m = derive(&a, &exprs(&["T_a"]), &shadow)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(m.contains("also a column"), "{m}");
}
