//! The crate embeds its topics' JSON Schemas from `data/schemas/` (so `cargo package` ships
//! them); the workspace's `schemas/` holds the same bytes for users. Outside the workspace (a
//! packaged crate) the workspace files are absent and this is skipped.

use std::path::Path;

#[test]
fn embedded_schemas_match_the_workspace_files() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = crate_dir.join("../..");
    if !root.join("schemas").is_dir() {
        eprintln!("skipped: not inside the driftfuse workspace");
        return;
    }
    for (name, embedded) in [
        (
            "predicted_bias.schema.json",
            driftfuse_apply::PREDICTED_BIAS_SCHEMA,
        ),
        (
            "compensated_rate.schema.json",
            driftfuse_apply::COMPENSATED_RATE_SCHEMA,
        ),
    ] {
        let original = root.join("schemas").join(name);
        let text = std::fs::read_to_string(&original)
            .unwrap_or_else(|e| panic!("{}: {e}", original.display()));
        assert!(
            text == embedded,
            "crates/driftfuse-apply/data/schemas/{name} differs from schemas/{name}: copy the workspace file into the crate"
        );
        let v: serde_json::Value = serde_json::from_str(embedded).expect("valid JSON");
        assert_eq!(v["type"], "object");
    }
}
