#!/bin/sh
# Runs one fuzz target for SECONDS seconds: `fuzz/run.sh TARGET SECONDS [libFuzzer options]`
# (what `just fuzz TARGET SECONDS` calls). Needs the nightly toolchain and cargo-fuzz
# (`cargo install cargo-fuzz --locked`); the corpus is seeded by seed.py on first use.
# Honours CARGO_TARGET_DIR. Findings land in fuzz/artifacts/TARGET/.
set -eu
target=$1
seconds=$2
shift 2
cd "$(dirname "$0")"
case $target in
    mcap_*) max_len=262144 ;;
    feature_expr) max_len=1024 ;;
    *) max_len=65536 ;;
esac
dict=""
[ -f "dicts/$target.dict" ] && dict="-dict=dicts/$target.dict"
[ -d "corpus/$target" ] || python3 seed.py
# No sanitizer: the code is safe Rust (panics, aborts, overflows, OOM and hangs are what is
# looked for), and ASan would halve the executions. Debug assertions and overflow checks on.
exec cargo +nightly fuzz run "$target" --debug-assertions --sanitizer none --codegen-units 16 \
    "corpus/$target" -- \
    -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len="$max_len" \
    -print_final_stats=1 $dict "$@"
