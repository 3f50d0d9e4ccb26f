//! Loading a run's model file, picking a model, and what the export refuses (with a message
//! saying what to do).

use std::path::Path;

use driftfuse_export::{export, ExportOptions, Grid, Lang, RunFileError, RunModels};
use driftfuse_models::{FittedModel, Model, ModelSpec};

fn poly(terms: &[&str], names: &[&str]) -> FittedModel {
    let spec: ModelSpec =
        serde_json::from_value(serde_json::json!({"kind": "poly_ls", "terms": terms}))
            .expect("spec");
    let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let x = ndarray::Array2::from_shape_fn((40, names.len()), |(i, j)| {
        (i as f64 * 0.37 + j as f64).sin() * 10.0 + i as f64
    });
    let y = x.column(0).mapv(|v| 0.5 + 0.01 * v);
    spec.fit(x.view(), &names, y.view()).expect("fit")
}

fn fusion(names: &[&str]) -> FittedModel {
    let spec: ModelSpec = serde_json::from_value(serde_json::json!({
        "kind": "fusion", "rule": "equal", "cv": {"folds": 3},
        "members": [
            {"name": "a", "features": [names[0]], "model": {"kind": "poly_ls", "terms": ["1", names[0]]}},
            {"name": "b", "features": [names[1]], "model": {"kind": "poly_ls", "terms": ["1", names[1]]}}
        ]
    }))
    .expect("spec");
    let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let x = ndarray::Array2::from_shape_fn((60, 2), |(i, j)| (i as f64 * 0.1 + j as f64).cos());
    let y = x.column(0).mapv(|v| 0.5 + v);
    spec.fit(x.view(), &names, y.view()).expect("fit")
}

fn file(
    sets: &[(&str, Vec<(&str, &FittedModel)>)],
    slope: &str,
    define: serde_json::Value,
) -> String {
    let mut ts = serde_json::Map::new();
    for (label, rows) in sets {
        let mut m = serde_json::Map::new();
        for (name, model) in rows {
            m.insert(
                name.to_string(),
                serde_json::json!({"role": "baseline", "features": model.feature_names(), "artifact": model.to_artifact()}),
            );
        }
        ts.insert(label.to_string(), serde_json::Value::Object(m));
    }
    serde_json::json!({
        "format": "driftfuse-run-models", "format_version": 1, "pipeline": "t",
        "grid": {"fit": "30s", "evaluation": "10s", "coverage_min_fraction": 0.5, "max_gap": "30s", "fill": "hold"},
        "define": define,
        "derive": {"slope": slope, "min_window_fraction": 0.75},
        "training_sets": ts,
    })
    .to_string()
}

fn load(text: &str) -> Result<RunModels, RunFileError> {
    RunModels::from_json(text, Path::new("run/model.json"))
}

#[test]
fn defaults_pick_the_only_training_set_and_the_only_fusion() {
    let eq = poly(&["1", "T", "T^2"], &["T"]);
    let fu = fusion(&["T", "d/dt(T)@1min"]);
    let run = load(&file(
        &[("train", vec![("eq", &eq), ("fu", &fu)])],
        "causal",
        serde_json::json!({}),
    ))
    .expect("load");
    let sel = run.select(None, None).expect("defaults");
    assert_eq!(
        (sel.training_set.as_str(), sel.row.as_str()),
        ("train", "fu")
    );
    assert_eq!(sel.sha256.len(), 64);
    let again = run.select(Some("train"), Some("fu")).expect("named");
    assert_eq!(
        again.sha256, sel.sha256,
        "the hash is a function of the artifact"
    );
    assert_ne!(run.select(None, Some("eq")).expect("eq").sha256, sel.sha256);

    // No fusion: --row is needed.
    let run = load(&file(
        &[("train", vec![("eq", &eq)])],
        "causal",
        serde_json::json!({}),
    ))
    .expect("load");
    let e = run.select(None, None).unwrap_err().to_string();
    assert!(
        e.contains("has no fusion to default to; pass --row with one of: eq (poly_ls)"),
        "{e}"
    );

    // Two training sets: --training-set is needed, and the labels are listed.
    let run = load(&file(
        &[("a+b", vec![("eq", &eq)]), ("b", vec![("eq", &eq)])],
        "causal",
        serde_json::json!({}),
    ))
    .expect("load");
    let e = run.select(None, Some("eq")).unwrap_err().to_string();
    assert!(
        e.contains(
            "run/model.json: it holds 2 training sets; pass --training-set with one of: a+b, b"
        ),
        "{e}"
    );
    assert!(run.select(Some("b"), Some("eq")).is_ok());
}

#[test]
fn other_formats_and_versions_are_refused_with_what_to_do() {
    let eq = poly(&["1", "T"], &["T"]);
    let e = load(&eq.to_json().expect("json")).unwrap_err().to_string();
    assert!(e.contains("format is `driftfuse-model` (this is a single model artifact), expected `driftfuse-run-models`"), "{e}");
    let e = load("{").unwrap_err().to_string();
    assert!(e.contains("invalid JSON"), "{e}");
    let text = file(
        &[("train", vec![("eq", &eq)])],
        "causal",
        serde_json::json!({}),
    );
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["format_version"] = 0.into();
    let e = load(&v.to_string()).unwrap_err();
    assert!(
        matches!(
            e,
            RunFileError::FormatVersion {
                found: 0,
                supported: 1,
                ..
            }
        ),
        "{e}"
    );
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["training_sets"]["train"]["eq"]["artifact"]["format_version"] = 2.into();
    let e = load(&v.to_string())
        .expect("the file loads")
        .select(None, Some("eq"))
        .unwrap_err();
    assert!(
        matches!(
            e,
            RunFileError::ArtifactVersion {
                found: 2,
                supported: 1,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("re-run the pipeline with this driftfuse"),
        "{e}"
    );
    // A damaged artifact names the row; the chain carries the models crate's reason.
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["training_sets"]["train"]["eq"]["artifact"]["model"]["terms"][1]["factors"][0]["feature"] =
        "X".into();
    let e = load(&v.to_string())
        .expect("loads")
        .select(None, Some("eq"))
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("model `eq` of training set `train` does not load"),
        "{e}"
    );
    let cause = std::error::Error::source(&e).expect("a cause").to_string();
    assert!(cause.contains("'X'"), "{cause}");
    // Entry features that disagree with the artifact.
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["training_sets"]["train"]["eq"]["features"] = serde_json::json!(["I"]);
    let e = load(&v.to_string())
        .expect("loads")
        .select(None, Some("eq"))
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("lists features [I] but the artifact reads [T]"),
        "{e}"
    );
}

#[test]
fn features_the_state_machine_cannot_stream_are_named() {
    let m = poly(&["1", "d/dt(T)@1min"], &["d/dt(T)@1min"]);
    let centred = load(&file(
        &[("train", vec![("m", &m)])],
        "centred",
        serde_json::json!({}),
    ))
    .expect("load");
    let sel = centred.select(None, Some("m")).expect("select");
    let e = export(&centred, &sel, &ExportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("feature `d/dt(T)@1min`: the run's slope windows are centred"),
        "{e}"
    );
    assert!(e.contains("--model-only"), "{e}");
    let only = ExportOptions {
        model_only: true,
        lang: Lang::Rust,
        ..Default::default()
    };
    let out = export(&centred, &sel, &only).expect("model only");
    assert!(out.features.is_none() && out.source.contains("pub fn predict("));

    // 1 min is 6 bins of the 10 s evaluation grid but 2 of the 30 s fit grid; 45 s is neither.
    let causal = load(&file(
        &[("train", vec![("m", &m)])],
        "causal",
        serde_json::json!({}),
    ))
    .expect("load");
    let sel = causal.select(None, Some("m")).expect("select");
    let fit = ExportOptions {
        grid: Grid::Fit,
        ..Default::default()
    };
    let out = export(&causal, &sel, &fit).expect("fit grid");
    assert!(
        out.source
            .contains("df_m_slope(&st->sums1, st->ring1, 2, 2,"),
        "{}",
        out.source
    );
    let odd = poly(&["1", "d/dt(T)@45s"], &["d/dt(T)@45s"]);
    let run = load(&file(
        &[("train", vec![("m", &odd)])],
        "causal",
        serde_json::json!({}),
    ))
    .expect("load");
    let sel = run.select(None, Some("m")).expect("select");
    let e = export(&run, &sel, &ExportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("its window 45s is not a whole number (at least 2) of grid periods of 10s"),
        "{e}"
    );

    // A fractional power needs powf: the exported code calls no libm function.
    let p = poly(&["1", "T^1.5"], &["T^1.5"]);
    let run = load(&file(
        &[("train", vec![("m", &p)])],
        "causal",
        serde_json::json!({}),
    ))
    .expect("load");
    let sel = run.select(None, Some("m")).expect("select");
    let e = export(&run, &sel, &ExportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("the exponent 1.5 is not an integer"), "{e}");

    // A define that refers to itself.
    let d = poly(&["1", "U"], &["U"]);
    let run = load(&file(
        &[("train", vec![("m", &d)])],
        "causal",
        serde_json::json!({"U": "V + 1", "V": "U * 2"}),
    ))
    .expect("load");
    let sel = run.select(None, Some("m")).expect("select");
    let e = export(&run, &sel, &ExportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("refers back to itself"), "{e}");
}

#[test]
fn output_is_written_atomically_and_readable() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("m.c");
    std::fs::write(&path, "old").expect("old");
    driftfuse_export::write_atomic(&path, b"new").expect("write");
    assert_eq!(std::fs::read_to_string(&path).expect("read"), "new");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&path).expect("meta").permissions().mode();
        assert_eq!(mode & 0o777, 0o644);
    }
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .expect("list")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["m.c"]);
    let e = driftfuse_export::write_atomic(&dir.path().join("no/such/dir/m.c"), b"x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no/such/dir/m.c"), "{e}");
}
