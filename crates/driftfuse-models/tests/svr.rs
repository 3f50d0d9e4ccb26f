mod common;

use common::{names, nonlinear};
use driftfuse_models::{
    FittedModel, Model, ModelError, ModelSpec, PolyLsParams, SolverChoice, SolverUsed, SvrParams,
    SvrSpec,
};
use ndarray::{s, Array1, Array2};

fn rmse(a: &Array1<f64>, b: &Array1<f64>) -> f64 {
    (a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>() / a.len() as f64).sqrt()
}

#[test]
fn svr_beats_poly_ls_on_a_nonlinear_function() {
    let (x, y, n) = nonlinear(500, 3, 0.02, 1);
    let (xt, yt) = (x.slice(s![..400, ..]), y.slice(s![..400]));
    let (xv, yv) = (x.slice(s![400.., ..]), y.slice(s![400..]).to_owned());
    let poly = PolyLsParams {
        terms: names(&["1", "x0", "x1", "x2", "x0^2", "x1^2", "x2^2", "x0*x1"]),
    }
    .fit(xt, &n, yt)
    .unwrap();
    let mut p = SvrParams::new(10.0, 0.01, 0.5);
    p.solver = SolverChoice::Smo;
    let svr = p.fit(xt, &n, yt).unwrap();
    let (e_poly, e_svr) = (
        rmse(&poly.predict(xv).unwrap(), &yv),
        rmse(&svr.predict(xv).unwrap(), &yv),
    );
    assert!(e_svr < 0.5 * e_poly, "svr {e_svr} vs poly {e_poly}");
    assert!(e_svr < 0.1, "svr rmse {e_svr}");
}

#[test]
fn smo_and_linfa_agree() {
    let (x, y, n) = nonlinear(300, 4, 0.05, 2);
    for (c, eps, gamma) in [(10.0, 0.01, 0.2), (1.0, 0.1, 1.0)] {
        let mut p = SvrParams::new(c, eps, gamma);
        p.tol = 1e-6;
        p.solver = SolverChoice::Smo;
        let smo = p.fit(x.view(), &n, y.view()).unwrap();
        p.solver = SolverChoice::Linfa;
        let lin = p.fit(x.view(), &n, y.view()).unwrap();
        assert_eq!(smo.solver_used(), SolverUsed::Smo);
        assert_eq!(lin.solver_used(), SolverUsed::Linfa);
        let (xs, _, _) = nonlinear(100, 4, 0.0, 9);
        let (ps, pl) = (
            smo.predict(xs.view()).unwrap(),
            lin.predict(xs.view()).unwrap(),
        );
        let max = ps
            .iter()
            .zip(&pl)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // Both stop at a KKT violation of 1e-6 (measured: max difference 8e-6 at C = 10, 6e-7 at C = 1).
        assert!(max < 1e-4, "C={c}: max prediction difference {max}");
        assert!((smo.fit_info().rmse_train - lin.fit_info().rmse_train).abs() < 1e-4);
    }
}

#[test]
fn smo_without_shrinking_and_tiny_cache_gives_the_same_model() {
    let (x, y, n) = nonlinear(300, 3, 0.05, 4);
    let mut p = SvrParams::new(5.0, 0.02, 0.5);
    p.solver = SolverChoice::Smo;
    p.tol = 1e-6;
    let a = p.fit(x.view(), &n, y.view()).unwrap();
    p.shrinking = false;
    p.cache_mib = 0; // clamps to 2 rows: every other row recomputed
    let b = p.fit(x.view(), &n, y.view()).unwrap();
    let (pa, pb) = (a.predict(x.view()).unwrap(), b.predict(x.view()).unwrap());
    let max = pa
        .iter()
        .zip(&pb)
        .map(|(u, v)| (u - v).abs())
        .fold(0.0, f64::max);
    assert!(max < 1e-3, "{max}");
}

#[test]
fn auto_picks_a_solver_and_reports_it() {
    let (x, y, n) = nonlinear(120, 2, 0.05, 5);
    let spec = ModelSpec::Svr(SvrSpec {
        c: Some(1.0),
        epsilon: Some(0.05),
        gamma: Some(0.5),
        ..Default::default()
    });
    let FittedModel::Svr(m) = spec.fit(x.view(), &n, y.view()).unwrap() else {
        panic!("not svr")
    };
    let expect = if 120 < driftfuse_models::AUTO_SMO_MIN_ROWS {
        SolverUsed::Linfa
    } else {
        SolverUsed::Smo
    };
    assert_eq!(m.solver_used(), expect);
    let d = FittedModel::Svr(m).describe();
    assert!(d.solver == "smo" || d.solver == "linfa");
}

#[test]
fn defaults_fill_missing_hyperparameters() {
    let (x, y, n) = nonlinear(200, 3, 0.05, 6);
    let spec = SvrSpec::default();
    let FittedModel::Svr(m) = spec.fit(x.view(), &n, y.view()).unwrap() else {
        panic!()
    };
    assert!(m.params().c > 0.0 && m.params().gamma > 0.0 && m.params().epsilon > 0.0);
    // gamma heuristic on standardized 3-d data: median |z_i - z_j|^2 ≈ 2 d = 6
    assert!(
        (m.params().gamma - 1.0 / 6.0).abs() < 0.05,
        "gamma {}",
        m.params().gamma
    );
}

#[test]
fn bad_input_gives_clear_errors() {
    let (mut x, y, n) = nonlinear(50, 2, 0.0, 7);
    let p = SvrParams::new(1.0, 0.01, 0.5);
    // mismatched lengths
    let e = p.fit(x.view(), &n, y.slice(s![..40])).unwrap_err();
    assert!(matches!(e, ModelError::ShapeMismatch { .. }), "{e}");
    let e = p.fit(x.view(), &names(&["x0"]), y.view()).unwrap_err();
    assert!(matches!(e, ModelError::ShapeMismatch { .. }), "{e}");
    // too few rows
    let e = p
        .fit(x.slice(s![..2, ..]), &n, y.slice(s![..2]))
        .unwrap_err();
    assert!(matches!(e, ModelError::TooFewRows { .. }), "{e}");
    // bad hyperparameter
    let e = SvrParams::new(-1.0, 0.01, 0.5)
        .fit(x.view(), &n, y.view())
        .unwrap_err();
    assert!(e.to_string().contains("c = -1"), "{e}");
    // The checked type is what fits; checking is where a bad value is named.
    let e = SvrParams::new(1.0, 0.01, f64::NAN).check().unwrap_err();
    assert!(e.to_string().contains("gamma"), "{e}");
    let checked = SvrParams::new(1.0, 0.01, 0.5).check().unwrap();
    assert_eq!(checked.get().gamma, 0.5);
    let m = checked.fit(x.view(), &n, y.view()).unwrap();
    assert_eq!(m.params(), checked.get());
    // constant feature
    let mut xc = x.clone();
    xc.column_mut(1).fill(3.0);
    let e = p.fit(xc.view(), &n, y.view()).unwrap_err();
    assert!(
        matches!(&e, ModelError::ConstantFeature { feature, .. } if feature == "x1"),
        "{e}"
    );
    // NaN in features and target
    x[[17, 1]] = f64::NAN;
    let e = p.fit(x.view(), &n, y.view()).unwrap_err();
    assert!(e.to_string().contains("feature 'x1' at row 17"), "{e}");
    let e = PolyLsParams {
        terms: names(&["1", "x0"]),
    }
    .fit(x.view(), &n, y.view())
    .unwrap_err();
    assert!(matches!(e, ModelError::NonFinite { row: 17, .. }), "{e}");
    let mut y2 = y.clone();
    y2[3] = f64::INFINITY;
    x[[17, 1]] = 0.0;
    let e = p.fit(x.view(), &n, y2.view()).unwrap_err();
    assert!(e.to_string().contains("target at row 3"), "{e}");
    // prediction with the wrong columns
    let m = FittedModel::Svr(p.fit(x.view(), &n, y.view()).unwrap());
    let e = m.predict(Array2::zeros((3, 5)).view()).unwrap_err();
    assert!(matches!(e, ModelError::FeatureMismatch { .. }), "{e}");
    let e = m
        .predict_named(x.view(), &names(&["x1", "x0"]))
        .unwrap_err();
    assert!(matches!(e, ModelError::FeatureMismatch { .. }), "{e}");
}

#[test]
fn bad_fixed_hyperparameters_are_refused_by_name() {
    // The spec path without a search used to skip the parameter check and fit garbage.
    let (x, y, n) = nonlinear(100, 2, 0.05, 5);
    for (json, key) in [
        (r#"{"kind": "svr", "c": -1.0}"#, "c"),
        (r#"{"kind": "svr", "gamma": 0.0}"#, "gamma"),
        (r#"{"kind": "svr", "epsilon": -0.5}"#, "epsilon"),
        (r#"{"kind": "svr", "tol": 0.0}"#, "tol"),
    ] {
        let spec: ModelSpec = serde_json::from_str(json).unwrap();
        let err = spec.fit(x.view(), &n, y.view()).unwrap_err();
        assert!(
            matches!(&err, ModelError::InvalidParam { name, .. } if name == key),
            "{json}: {err}"
        );
    }
}

#[test]
fn linfa_fit_reports_its_iterations() {
    let (x, y, n) = nonlinear(80, 2, 0.05, 6);
    let mut p = SvrParams::new(10.0, 0.01, 0.5);
    p.solver = SolverChoice::Linfa;
    let m = p.fit(x.view(), &n, y.view()).unwrap();
    let info = &m.fit_info();
    assert!(info.converged);
    assert!(info.iterations.is_some_and(|i| i > 0), "{info:?}");
}
