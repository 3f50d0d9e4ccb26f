//! Dataset-spec TOML (driftfuse-sim `DatasetSpec::from_toml_str`: parsing and validation) on
//! arbitrary text; a spec that loads must serialize (`to_toml_string`, what `driftfuse sim`
//! writes into its `driftfuse.sim` metadata record) and load again to the same spec.
#![no_main]

use driftfuse_sim::DatasetSpec;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(spec) = DatasetSpec::from_toml_str(text) else {
        return;
    };
    let written = spec.to_toml_string();
    match DatasetSpec::from_toml_str(&written) {
        Ok(back) => assert_eq!(back, spec, "spec written as\n{written}\nloads differently"),
        Err(e) => panic!("a valid spec, written as\n{written}\ndoes not load again: {e}"),
    }
});
