//! The simulator embeds its message schemas and the default dataset spec from `data/` inside
//! the crate (so `cargo package` ships them); the workspace's `schemas/` and
//! `pipelines/datasets/paper-default.toml` are what users read. They must be the same bytes.
//! Outside the workspace (a packaged crate) the workspace files are absent and this is skipped.

use std::path::Path;

#[test]
fn embedded_copies_match_the_workspace_files() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = crate_dir.join("../..");
    if !root.join("schemas").is_dir() {
        eprintln!("skipped: not inside the driftfuse workspace");
        return;
    }
    let mut pairs = vec![(
        crate_dir.join("data/paper-default.toml"),
        root.join("pipelines/datasets/paper-default.toml"),
    )];
    for sub in ["", "ros2msg"] {
        let dir = crate_dir.join("data/schemas").join(sub);
        for entry in std::fs::read_dir(&dir).expect("data/schemas") {
            let path = entry.expect("entry").path();
            if path.is_file() {
                let name = path.file_name().expect("name").to_owned();
                pairs.push((path, root.join("schemas").join(sub).join(name)));
            }
        }
    }
    assert!(pairs.len() >= 13, "{pairs:?}");
    for (copy, original) in pairs {
        let a = std::fs::read(&copy).expect("copy");
        let b = std::fs::read(&original).unwrap_or_else(|e| panic!("{}: {e}", original.display()));
        assert!(
            a == b,
            "{} differs from {}: copy the workspace file into the crate",
            copy.display(),
            original.display()
        );
    }
}
