mod common;

use common::{names, Lcg};
use driftfuse_models::{FittedModel, Model, ModelError, ModelSpec, PolyLsParams};
use ndarray::{Array1, Array2};

/// A thermal-chamber-like feature set: T, dT/dt, grad.
fn thermal(n: usize) -> (Array2<f64>, Vec<String>) {
    let mut r = Lcg(3);
    let x = Array2::from_shape_fn((n, 3), |(i, j)| {
        let t = i as f64 / n as f64;
        match j {
            0 => 20.0 + 40.0 * (3.0 * t).sin() + r.unit(),
            1 => 0.1 * (5.0 * t).cos() + 0.01 * r.unit(),
            _ => 0.5 * (7.0 * t).sin() + 0.05 * r.unit(),
        }
    });
    (x, names(&["T", "dT/dt@60s", "grad(T1,T2)"]))
}

#[test]
fn recovers_known_coefficients_noiseless() {
    let (x, n) = thermal(400);
    let beta = [0.37, -0.012, 2.5e-4, 3.1, -0.8];
    let y = Array1::from_shape_fn(400, |i| {
        let r = x.row(i);
        beta[0] + beta[1] * r[0] + beta[2] * r[0] * r[0] + beta[3] * r[1] + beta[4] * r[2]
    });
    let spec = PolyLsParams {
        terms: names(&["1", "T", "T^2", "dT/dt@60s", "grad(T1,T2)"]),
    };
    let m = spec.fit(x.view(), &n, y.view()).unwrap();
    for (t, b) in m.terms().iter().zip(beta) {
        assert!(
            (t.coefficient - b).abs() < 1e-9,
            "{}: {} vs {}",
            t.term,
            t.coefficient,
            b
        );
        assert!(
            t.std_error < 1e-9,
            "noiseless data: tiny SE, got {}",
            t.std_error
        );
    }
    assert!((m.metrics().r2 - 1.0).abs() < 1e-12);
    assert!(m.metrics().condition_number > 1.0 && m.metrics().condition_number.is_finite());
    let pred = m.predict(x.view()).unwrap();
    for (p, t) in pred.iter().zip(&y) {
        assert!((p - t).abs() < 1e-9);
    }
}

#[test]
fn standard_errors_match_noise_level() {
    let mut r = Lcg(11);
    let n = 500;
    let x = Array2::from_shape_fn((n, 1), |_| r.unit());
    let y = Array1::from_shape_fn(n, |i| 1.0 + 2.0 * x[[i, 0]] + 0.1 * r.normal());
    let m = PolyLsParams {
        terms: names(&["1", "x"]),
    }
    .fit(x.view(), &names(&["x"]), y.view())
    .unwrap();
    // SE of the slope for uniform x on [0,1]: sigma / sqrt(n var x) = 0.1 / sqrt(500/12) ≈ 0.0155
    let se = m.terms()[1].std_error;
    assert!((se - 0.0155).abs() < 0.003, "se {se}");
    assert!((m.terms()[1].coefficient - 2.0).abs() < 4.0 * se);
    assert!((m.metrics().sigma - 0.1).abs() < 0.01);
}

#[test]
fn rank_deficiency_names_the_collinear_term() {
    let (x, n) = thermal(100);
    // extra column = 2*T + 1: collinear with [1, T]
    let mut x2 = Array2::zeros((100, 4));
    x2.slice_mut(ndarray::s![.., 0..3]).assign(&x);
    for i in 0..100 {
        x2[[i, 3]] = 2.0 * x[[i, 0]] + 1.0;
    }
    let mut n2 = n.clone();
    n2.push("T_copy".into());
    let y = Array1::from_shape_fn(100, |i| x[[i, 0]]);
    let e = PolyLsParams {
        terms: names(&["1", "T", "T_copy"]),
    }
    .fit(x2.view(), &n2, y.view())
    .unwrap_err();
    assert!(
        matches!(&e, ModelError::RankDeficient { term, .. } if term == "T_copy"),
        "{e}"
    );
    assert!(e.to_string().contains("T_copy"));
}

#[test]
fn unknown_term_and_too_few_rows_are_errors() {
    let (x, n) = thermal(50);
    let y = Array1::zeros(50);
    let e = PolyLsParams {
        terms: names(&["1", "Tx^2"]),
    }
    .fit(x.view(), &n, y.view())
    .unwrap_err();
    assert!(
        matches!(&e, ModelError::UnknownFeature { feature, .. } if feature == "Tx"),
        "{e}"
    );
    assert!(e.to_string().contains("available features: T, dT/dt@60s"));
    let e = PolyLsParams {
        terms: names(&["1", "T", "T^2"]),
    }
    .fit(
        x.slice(ndarray::s![0..3, ..]),
        &n,
        y.slice(ndarray::s![0..3]),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::TooFewRows {
                got: 3,
                need: 4,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn spec_from_json_rejects_unknown_fields() {
    let s: ModelSpec = serde_json::from_str(r#"{"kind":"poly_ls","terms":["1","T"]}"#).unwrap();
    assert_eq!(
        s,
        ModelSpec::PolyLs(PolyLsParams {
            terms: names(&["1", "T"])
        })
    );
    let e = serde_json::from_str::<ModelSpec>(r#"{"kind":"poly_ls","terms":["1"],"term":["T"]}"#)
        .unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    let e = serde_json::from_str::<ModelSpec>(r#"{"kind":"svr","gama":0.1}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    let e = serde_json::from_str::<ModelSpec>(r#"{"kind":"mlp"}"#).unwrap_err();
    assert!(e.to_string().contains("unknown variant"), "{e}");
}

#[test]
fn fits_through_the_model_trait() {
    let (x, n) = thermal(200);
    let y = Array1::from_shape_fn(200, |i| 0.5 * x[[i, 0]]);
    let spec = ModelSpec::PolyLs(PolyLsParams {
        terms: names(&["1", "T"]),
    });
    let fitted = spec.fit(x.view(), &n, y.view()).unwrap();
    assert!(matches!(fitted, FittedModel::PolyLs(_)));
    let d = fitted.describe();
    assert_eq!(d.kind, "poly_ls");
    assert_eq!(d.solver, "householder_qr");
    assert!(d.metrics["r2"] > 0.999_999);
}

#[test]
fn powers_are_bounded_in_terms_and_artifacts() {
    use driftfuse_models::{parse_term, MAX_POWER};
    let n = names(&["T", "I"]);
    // `T^4294967295*T` used to overflow u32 when the factors merged (a panic in debug builds).
    // Powers are checked per factor and after merging; the merge itself uses checked_add.
    for (term, shows) in [
        ("T^4294967295*T", "4294967295"),
        ("T*T^4294967295", "1 + 4294967295"),
        ("T^4294967295", "4294967295"),
        ("T^17", "17"),
        ("T^9*I*T^8", "17"),
        ("T^99999999999", "99999999999"),
    ] {
        match parse_term(term, &n) {
            Err(e @ ModelError::BadTerm { .. }) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(term) && msg.contains(shows) && msg.contains("limit"),
                    "{term}: {msg}"
                );
            }
            other => panic!("{term}: expected BadTerm, got {other:?}"),
        }
    }
    let max = parse_term(&format!("T^{}*T", MAX_POWER - 1), &n).unwrap();
    assert_eq!(max[0].power, MAX_POWER);

    // A hand-edited artifact with a power beyond i32 (which used to become a negative exponent) or
    // beyond the limit is rejected on load, naming the term.
    let (x, n) = thermal(100);
    let y = Array1::from_shape_fn(100, |i| 1.0 + 0.01 * x[[i, 0]] * x[[i, 0]]);
    let spec = PolyLsParams {
        terms: names(&["1", "T^2"]),
    };
    let m = FittedModel::PolyLs(spec.fit(x.view(), &n, y.view()).unwrap());
    let json = m.to_json().unwrap();
    assert!(json.contains("\"power\": 2"), "{json}");
    for bad in ["3000000000", "17", "0"] {
        let edited = json.replace("\"power\": 2", &format!("\"power\": {bad}"));
        let e = FittedModel::from_json(&edited).unwrap_err().to_string();
        assert!(e.contains("T^2") && e.contains(bad), "{bad}: {e}");
    }
}
