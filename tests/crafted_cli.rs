//! The fuzzing reproducers of issue 12 (`tests/data/fuzz/`) through the built binary under an
//! address-space limit of ~3 GB (`ulimit -v 3000000`), where mcap 0.26's 4 GiB reservations
//! abort the process (`memory allocation of 4294967295 bytes failed`) and prost-reflect's panic
//! exits 101. Each file must give a clear error and exit code 1 (`inspect --strict` on the
//! damaged files, `allan` on every file), and a plain `inspect` must report without crashing.

use std::process::{Command, Output};

const FILES: [&str; 6] = [
    "mcap-schema-strlen-4GiB.mcap",
    "mcap-channel-strlen-4GiB.mcap",
    "mcap-chunk-compression-strlen-4GiB.mcap",
    "mcap-summary-schema-strlen-4GiB.mcap",
    "mcap-summary-sub-overflow.mcap",
    "mcap-protobuf-unknown-syntax.mcap",
];

fn fixture(name: &str) -> String {
    format!("{}/tests/data/fuzz/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Runs the binary with `args` under `ulimit -v 3000000` (KiB: ~3 GB of address space).
fn limited(args: &[&str]) -> Output {
    Command::new("bash")
        .arg("-c")
        .arg(r#"ulimit -v 3000000 || exit 99; exec "$0" "$@""#)
        .arg(env!("CARGO_BIN_EXE_driftfuse"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run driftfuse under bash")
}

/// Stderr, after checking the run neither panicked nor died of a failed allocation.
fn checked(what: &str, out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_ne!(out.status.code(), Some(99), "ulimit -v is not available");
    assert!(
        out.status.code().is_some(),
        "{what}: killed by a signal ({:?}); stderr: {err}",
        out.status
    );
    assert_ne!(out.status.code(), Some(101), "{what}: panicked: {err}");
    for bad in ["panicked", "memory allocation of", "with overflow"] {
        assert!(!err.contains(bad), "{what}: stderr has `{bad}`: {err}");
    }
    err
}

#[test]
fn inspect_reports_every_reproducer_without_crashing() {
    for name in FILES {
        let out = limited(&["inspect", &fixture(name)]);
        let err = checked(&format!("inspect {name}"), &out);
        let text = String::from_utf8_lossy(&out.stdout);
        // Damage is data: a plain inspect succeeds and says what it could not read.
        assert_eq!(out.status.code(), Some(0), "inspect {name}: {err}");
        assert!(
            text.contains("claims 4294967295 bytes")
                || text.contains("cut off or has a corrupt length")
                || text.contains("summary unreadable")
                || text.contains("declares syntax `x`"),
            "inspect {name}: {text}"
        );
    }
}

#[test]
fn strict_inspect_fails_with_a_clear_error() {
    for name in &FILES[..5] {
        let out = limited(&["inspect", "--strict", &fixture(name)]);
        let err = checked(&format!("inspect --strict {name}"), &out);
        if *name == "mcap-summary-schema-strlen-4GiB.mcap" {
            // Its data section is intact: only the summary is bad, which inspect reports.
            assert_eq!(out.status.code(), Some(0), "{name}: {err}");
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(
                text.contains(
                    "summary unreadable: the summary schema record at byte 38 is corrupt"
                ),
                "{name}: {text}"
            );
            continue;
        }
        assert_eq!(out.status.code(), Some(1), "inspect --strict {name}: {err}");
        assert!(
            err.starts_with("error: cannot inspect") && err.contains("damaged file (strict mode)"),
            "inspect --strict {name}: {err}"
        );
    }
}

#[test]
fn allan_fails_with_a_clear_error() {
    for name in FILES {
        let path = fixture(name);
        let args = [
            "allan", "--input", &path, "--rate", "100", "--topic", "/t", "--field", "x",
        ];
        let out = limited(&args);
        let err = checked(&format!("allan {name}"), &out);
        assert_eq!(out.status.code(), Some(1), "allan {name}: {err}");
        assert!(err.starts_with("error: "), "allan {name}: {err}");
        if name == "mcap-protobuf-unknown-syntax.mcap" {
            // The channel and schema are named, and what is wrong with the descriptor.
            assert!(
                err.contains("schema `x` of topic /t cannot be parsed")
                    && err.contains("declares syntax `x`"),
                "allan {name}: {err}"
            );
        } else {
            assert!(err.contains("topic `/t` not found"), "allan {name}: {err}");
        }
    }
}
