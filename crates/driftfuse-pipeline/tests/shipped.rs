//! Every pipeline shipped in `pipelines/` parses and validates.

#[test]
fn shipped_pipelines_validate() {
    let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipelines"));
    let mut n = 0;
    for entry in std::fs::read_dir(dir).expect("pipelines/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let p = driftfuse_pipeline::Pipeline::load(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!p.models.is_empty());
            n += 1;
        }
    }
    assert!(n >= 5, "expected the shipped pipelines, found {n}");
}
