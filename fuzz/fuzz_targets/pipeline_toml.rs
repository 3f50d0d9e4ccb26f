//! Pipeline TOML (driftfuse-pipeline `Pipeline::parse`: TOML, model entries and validation,
//! everything `driftfuse check` does; nothing is run) on arbitrary text. The pipeline is placed
//! in the repository's `pipelines/` folder, so the shipped pipelines' `sim = "datasets/..."`
//! paths resolve and validation goes past them.
#![no_main]

use std::path::Path;

use driftfuse_pipeline::Pipeline;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let file = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../pipelines/fuzz.toml"
    ));
    let _ = Pipeline::parse(file, text.to_string());
});
