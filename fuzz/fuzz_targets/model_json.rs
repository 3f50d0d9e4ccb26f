//! Model artifact JSON (driftfuse-models `FittedModel::from_json`: format check, and the
//! consistency checks each model kind runs as it is deserialized) and a run's model file
//! (driftfuse-export `RunModels::from_json`) on arbitrary text. A model that loads must predict
//! three rows without panicking (what those checks are for), describe itself, and survive
//! `to_json` → `from_json` unchanged.
#![no_main]

use std::path::Path;

use driftfuse_export::RunModels;
use driftfuse_models::FittedModel;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = RunModels::from_json(text, Path::new("fuzz/model.json"));
    let Ok(model) = FittedModel::from_json(text) else {
        return;
    };
    let n = model.feature_names().len();
    if n <= 256 {
        let x = ndarray::Array2::from_shape_fn((3, n), |(i, j)| [0.0, 1.5, -2.0][i] + j as f64);
        let _ = model.predict(x.view());
    }
    let _ = model.describe();
    let json = model.to_json().expect("a loaded model serializes");
    match FittedModel::from_json(&json) {
        Ok(back) => assert_eq!(back, model, "artifact round trip"),
        Err(e) => panic!("a loaded model, written again, does not load: {e}"),
    }
});
