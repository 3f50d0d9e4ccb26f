mod common;

use common::{names, nonlinear};
use driftfuse_models::{
    CvSpec, FittedModel, Model, ModelError, ModelSpec, PolyLsParams, SearchMethod, SearchSpec,
    SolverChoice, SvrSpec,
};

fn round_trip(m: &FittedModel, x: ndarray::ArrayView2<f64>) {
    let json = m.to_json().unwrap();
    let back = FittedModel::from_json(&json).unwrap();
    assert_eq!(&back, m, "artifact must reload to the same value");
    let (a, b) = (m.predict(x).unwrap(), back.predict(x).unwrap());
    for (u, v) in a.iter().zip(&b) {
        assert_eq!(u.to_bits(), v.to_bits(), "prediction must be bit-identical");
    }
    assert_eq!(
        back.to_json().unwrap(),
        json,
        "re-serialization is byte-identical"
    );
}

#[test]
fn poly_ls_round_trip_is_bit_identical() {
    let (x, y, n) = nonlinear(200, 3, 0.1, 21);
    let m = ModelSpec::PolyLs(PolyLsParams {
        terms: names(&["1", "x0", "x1^2", "x0*x2"]),
    })
    .fit(x.view(), &n, y.view())
    .unwrap();
    round_trip(&m, x.view());
    let json = m.to_json().unwrap();
    for key in [
        "\"format\": \"driftfuse-model\"",
        "\"format_version\": 1",
        "\"crate_version\"",
        "\"kind\": \"poly_ls\"",
        "\"std_error\"",
    ] {
        assert!(json.contains(key), "artifact lacks {key}");
    }
}

#[test]
fn svr_round_trip_is_bit_identical_for_both_solvers_and_search() {
    let (x, y, n) = nonlinear(240, 3, 0.05, 22);
    for solver in [SolverChoice::Smo, SolverChoice::Linfa] {
        let spec = SvrSpec {
            c: Some(3.0),
            epsilon: Some(0.02),
            gamma: Some(0.3),
            solver,
            ..Default::default()
        };
        let m = spec.fit(x.view(), &n, y.view()).unwrap();
        round_trip(&m, x.view());
        let json = m.to_json().unwrap();
        for key in [
            "\"support_vectors\"",
            "\"dual_coef\"",
            "\"standardizer\"",
            "\"solver_used\"",
        ] {
            assert!(json.contains(key), "artifact lacks {key}");
        }
    }
    let spec = SvrSpec {
        solver: SolverChoice::Smo,
        search: Some(SearchSpec {
            method: SearchMethod::Random,
            c: None,
            gamma: None,
            epsilon: None,
            candidates: Some(4),
            seed: Some(5),
            cv: CvSpec {
                folds: 3,
                guard_rows: 5,
                guard_ns: None,
            },
            pruning: Default::default(),
        }),
        ..Default::default()
    };
    let m = spec.fit(x.view(), &n, y.view()).unwrap();
    round_trip(&m, x.view());
    assert!(m.to_json().unwrap().contains("\"fold_rmse\""));
}

#[test]
fn bad_artifacts_are_rejected_with_reasons() {
    let e = FittedModel::from_json("{}").unwrap_err();
    assert!(
        e.to_string().contains("not a driftfuse model artifact"),
        "{e}"
    );
    let e =
        FittedModel::from_json(r#"{"format":"driftfuse-model","format_version":99}"#).unwrap_err();
    assert!(
        matches!(e, ModelError::ArtifactVersion { found: 99, .. }),
        "{e}"
    );
    let e = FittedModel::from_json(r#"{"format":"other","format_version":1}"#).unwrap_err();
    assert!(e.to_string().contains("'other'"), "{e}");
}

#[test]
fn inconsistent_artifacts_are_rejected_not_panicking() {
    let (x, y, n) = nonlinear(80, 2, 0.05, 23);
    let m = SvrSpec {
        c: Some(1.0),
        epsilon: Some(0.05),
        gamma: Some(0.5),
        ..Default::default()
    }
    .fit(x.view(), &n, y.view())
    .unwrap();
    let json = m.to_json().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["model"]["standardizer"]["mean"] = serde_json::json!([0.0]);
    let e = FittedModel::from_json(&v.to_string()).unwrap_err();
    assert!(e.to_string().contains("standardizer"), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["model"]["support_vectors"][0] = serde_json::json!([1.0, 2.0, 3.0]);
    let e = FittedModel::from_json(&v.to_string()).unwrap_err();
    assert!(e.to_string().contains("support vector 0"), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["model"]["surprise"] = serde_json::json!(1);
    let e = FittedModel::from_json(&v.to_string()).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
}

#[test]
fn extreme_floats_round_trip_exactly() {
    // serde_json with float_roundtrip: shortest representation back to the same bits.
    let vals = [
        0.1,
        1.0 / 3.0,
        std::f64::consts::PI * 1e-300,
        5e-324,
        f64::MAX,
        -0.0,
        1.0000000000000002,
        123456.789e-17,
    ];
    let text = serde_json::to_string(&vals).unwrap();
    let back: Vec<f64> = serde_json::from_str(&text).unwrap();
    for (a, b) in vals.iter().zip(&back) {
        assert_eq!(a.to_bits(), b.to_bits(), "{a} -> {text}");
    }
    let mut r = common::Lcg(99);
    for _ in 0..20000 {
        let v = f64::from_bits(r.unit().to_bits() ^ ((r.unit() * 2e9) as u64));
        let v = v * 10f64.powi((r.unit() * 40.0) as i32 - 20);
        let back: f64 = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
        assert_eq!(v.to_bits(), back.to_bits());
    }
}
