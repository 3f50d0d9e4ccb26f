#!/usr/bin/env bash
# driftfuse against the Python stack on the same study and the same files (issue 21).
#
#   bench/python/compare.sh [DRIFTFUSE_BINARY]
#
# 1. Simulation, timed on its own: `driftfuse run pipelines/bench/python-parity.toml` from an
#    empty dataset cache (.cache/bench-python); its `datasets` lap is the simulation of the two
#    runs (skipped when the cache is already there and KEEP_CACHE=1).
# 2. driftfuse from the warm cache: the whole run's wall time, and its per-stage laps from
#    manifest.json (ingest, resample, fit, evaluate).
# 3. bench/python/study.py on the two MCAP files that run read (paths from manifest.json).
# Prints both wall times and the ratio Python / driftfuse (whole run, and fit stage alone).
#
# The binary defaults to target/release/driftfuse (`cargo build --release`); DRIFTFUSE or the
# first argument names another. The Python side runs in bench/python/.venv, created here with
# bench/python/requirements.txt when missing.
set -euo pipefail
cd "$(dirname "$0")/../.."

BIN=${1:-${DRIFTFUSE:-target/release/driftfuse}}
PIPELINE=pipelines/bench/python-parity.toml
CACHE=.cache/bench-python
OUT=runs/bench-python
VENV=bench/python/.venv
PY=$VENV/bin/python

[ -x "$BIN" ] || { echo "no driftfuse binary at $BIN: cargo build --release, or pass its path" >&2; exit 2; }
if [ ! -x "$PY" ]; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q -r bench/python/requirements.txt
fi
mkdir -p "$OUT"

now() { date +%s.%N; }
secs() { "$PY" -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.2f}')" "$1" "$2"; }
stage() { "$PY" -c "import json, sys; print(f\"{json.load(open(sys.argv[1]))['timings_s'].get(sys.argv[2], 0.0):.2f}\")" "$1" "$2"; }

echo "load before: $(uptime)"
echo "driftfuse: $("$BIN" --version 2>/dev/null || echo "$BIN")"
"$BIN" check "$PIPELINE" > /dev/null

# 1. Simulation into an empty cache.
if [ "${KEEP_CACHE:-0}" != 1 ] || [ ! -d "$CACHE" ]; then
    rm -rf "$CACHE"
    t0=$(now)
    "$BIN" run "$PIPELINE" --cache "$CACHE" --out "$OUT/driftfuse-cold" -q > /dev/null || [ $? -eq 3 ]
    t1=$(now)
    echo "driftfuse cold run (simulates both datasets): $(secs "$t0" "$t1") s wall, of which simulation $(stage "$OUT/driftfuse-cold/manifest.json" datasets) s"
fi

# 2. driftfuse from the warm dataset cache, decoding the MCAP files again as the Python side
#    does (--no-signal-cache: the decoded-signal cache would make ingest a file read).
t0=$(now)
"$BIN" run "$PIPELINE" --cache "$CACHE" --out "$OUT/driftfuse" -q --no-signal-cache > "$OUT/driftfuse.txt" || [ $? -eq 3 ]
t1=$(now)
DF_WALL=$(secs "$t0" "$t1")
M=$OUT/driftfuse/manifest.json
DF_FIT=$(stage "$M" fit)

# 3. Python on the same files.
read -r TRAIN RERUN < <("$PY" -c "
import json, sys
d = {x['name']: x['file'] for x in json.load(open(sys.argv[1]))['datasets']}
print(d['train'], d['rerun'])" "$M")
t0=$(now)
"$PY" bench/python/study.py --train "$TRAIN" --rerun "$RERUN" --json "$OUT/python.json" > "$OUT/python.txt"
t1=$(now)
PY_WALL=$(secs "$t0" "$t1")
PY_FIT=$("$PY" -c "import json, sys; print(f\"{json.load(open(sys.argv[1]))['stages_s']['fit']:.2f}\")" "$OUT/python.json")

echo
echo "files: $TRAIN"
echo "       $RERUN"
echo
printf '%-10s %12s %12s\n' stage "driftfuse s" "python s"
for s in datasets ingest resample fit evaluate; do
    py=$("$PY" -c "import json, sys; print(f\"{json.load(open(sys.argv[1]))['stages_s'].get(sys.argv[2], 0.0):.2f}\")" "$OUT/python.json" "$s")
    printf '%-10s %12s %12s\n' "$s" "$(stage "$M" "$s")" "$py"
done
printf '%-10s %12s %12s\n' "wall" "$DF_WALL" "$PY_WALL"
echo
"$PY" -c "
import sys
dw, pw, df, pf = map(float, sys.argv[1:])
print(f'whole run: python {pw:.2f} s / driftfuse {dw:.2f} s = {pw / dw:.1f}x')
print(f'fit stage: python {pf:.2f} s / driftfuse {df:.2f} s = {pf / df:.1f}x')" "$DF_WALL" "$PY_WALL" "$DF_FIT" "$PY_FIT"
echo "load after: $(uptime)"
echo
echo "python's own table: $OUT/python.txt; driftfuse's report: $OUT/driftfuse/report.md"
echo
echo "side by side (driftfuse report.json, python.json):"
"$PY" bench/python/side_by_side.py "$OUT/driftfuse/report.json" "$OUT/python.json" || true
