//! The JSON Schemas committed in `schemas/` are what `driftfuse schema` generates from the types,
//! and every shipped pipeline points editors at the pipeline schema.

use std::process::Command;

fn generated(which: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .args(["schema", which])
        .output()
        .expect("run driftfuse schema");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

#[test]
fn committed_schemas_match_the_types() {
    let root = env!("CARGO_MANIFEST_DIR");
    for which in ["pipeline", "report", "compare"] {
        let path = format!("{root}/schemas/{which}.schema.json");
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        let now = generated(which);
        assert!(
            committed == now,
            "{path} is stale: run `cargo run -- schema {which} > schemas/{which}.schema.json`"
        );
        let v: serde_json::Value = serde_json::from_str(&now).expect("valid JSON");
        assert_eq!(v["type"], "object", "{which}");
    }
}

#[test]
fn shipped_pipelines_name_the_schema() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/pipelines");
    for entry in std::fs::read_dir(dir).expect("pipelines/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).expect("read");
            assert!(
                text.starts_with("#:schema ../schemas/pipeline.schema.json\n"),
                "{} lacks the #:schema line",
                path.display()
            );
        }
    }
}
