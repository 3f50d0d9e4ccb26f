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

/// The schema's fusion rules are the models crate's rules, both ways: the schema is generated
/// from `WeightRuleSpec` itself, and `ALL` and `name()` must list every variant it serializes.
#[test]
fn schema_fusion_rules_are_the_real_rules() {
    let v: serde_json::Value = serde_json::from_str(&generated("pipeline")).expect("JSON");
    let defs = v
        .get("definitions")
        .or_else(|| v.get("$defs"))
        .expect("definitions");
    let listed: Vec<String> = defs["WeightRuleSpec"]["oneOf"]
        .as_array()
        .expect("WeightRuleSpec oneOf")
        .iter()
        .map(|s| s["const"].as_str().expect("name").to_string())
        .collect();
    let real: Vec<String> = driftfuse_models::WeightRuleSpec::ALL
        .iter()
        .map(|r| r.name().to_string())
        .collect();
    assert_eq!(listed, real);
    for name in &listed {
        let r: driftfuse_models::WeightRuleSpec =
            serde_json::from_value(serde_json::Value::String(name.clone())).expect(name);
        assert_eq!(r.name(), name);
    }
}

/// The model table's schema is assembled from the real parameter types, one arm per `kind`,
/// and its arms are exactly the kinds `ModelSpec` reads: a new model kind cannot be missing
/// from the schema (or listed there without a parser) with every test green.
#[test]
fn schema_model_kinds_are_the_real_kinds() {
    let v: serde_json::Value = serde_json::from_str(&generated("pipeline")).expect("JSON");
    let defs = v
        .get("definitions")
        .or_else(|| v.get("$defs"))
        .expect("definitions");
    let arms = defs["ModelTableDoc"]["oneOf"]
        .as_array()
        .expect("ModelTableDoc oneOf");
    let listed: Vec<&str> = arms
        .iter()
        .map(|a| {
            a["properties"]["kind"]["const"]
                .as_str()
                .expect("kind const")
        })
        .collect();
    assert_eq!(listed, driftfuse_models::ModelSpec::KINDS);
    for (arm, kind) in arms.iter().zip(&listed) {
        // Each arm is closed (a misspelt key is flagged in the editor) and names its role.
        assert_eq!(arm["additionalProperties"], false, "{kind}");
        assert!(arm["properties"]["role"].is_object(), "{kind}");
        // The models crate reads the kind: an error, if any, is about its keys, not the kind.
        let e = serde_json::from_value::<driftfuse_models::ModelSpec>(
            serde_json::json!({ "kind": kind }),
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(!e.contains("unknown variant"), "{kind}: {e}");
    }
    // The parameter keys come from the parameter types themselves.
    let svr = &arms[1]["properties"];
    for key in [
        "c",
        "gamma",
        "epsilon",
        "tol",
        "solver",
        "cache_mib",
        "search",
    ] {
        assert!(svr[key].is_object(), "svr arm lacks `{key}`");
    }
    assert!(arms[0]["properties"]["terms"].is_object());
    assert!(arms[2]["properties"]["members"].is_object());
}
