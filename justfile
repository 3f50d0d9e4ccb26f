# driftfuse task runner. Every recipe mirrors a plain cargo command, so a machine
# without `just` can run the same thing (see README.md).

default:
    @just --list

# The main job on the embedded default (the README's first command): the paper's study.
default-run: (run "pipelines/paper.toml")

# Run a pipeline (e.g. `just run pipelines/paper.toml`); writes runs/<name>/.
run PIPELINE *ARGS:
    cargo run --release -- run {{PIPELINE}} {{ARGS}}

# Export a fitted model as C or Rust (e.g. `just export runs/paper/model.json c fused.c`).
export MODEL LANG OUT *ARGS:
    cargo run --release -- export --model {{MODEL}} --lang {{LANG}} --out {{OUT}} {{ARGS}}

# Regenerate the committed JSON Schemas from the types.
schemas:
    cargo run --release -- schema pipeline > schemas/pipeline.schema.json
    cargo run --release -- schema report > schemas/report.schema.json
    cargo run --release -- schema compare > schemas/compare.schema.json

# The shipped comparison: every pipeline in pipelines/ over every dataset spec in
# pipelines/datasets/ (noise seed 101, which no shipped pipeline trains on; specs shorter
# than 10 h get a second seed, 102), each held-out dataset of each pipeline replaced by each
# spec. Cells are cached in .cache/cells: a second run computes nothing and prints the hits.
# Writes runs/compare/ (compare.md/.csv/.json/.svg/.html).
compare *ARGS:
    cargo run --release -q -- compare --pipelines {{compare-pipelines}} --datasets {{compare-datasets}} --cache .cache --out runs/compare {{ARGS}}

# The shipped comparison as jobs for a cluster (jobs.jsonl, slurm.sh, k8s-indexed-job.yaml);
# `driftfuse compare --gather runs/compare-plan` assembles what has finished.
compare-plan:
    cargo run --release -q -- compare --pipelines {{compare-pipelines}} --datasets {{compare-datasets}} --plan runs/compare-plan

# The compare plan on a real Slurm cluster the test starts on localhost (munge, slurmctld,
# slurmd; installed with apt-get where missing): a datasets job, the array after it, one task
# cancelled and resubmitted, the gather checked against a serial run. Prints SKIP: where Slurm
# cannot run. DRIFTFUSE_BIN=path uses that binary instead of a release build.
slurm-e2e:
    bash tests/slurm/e2e.sh

# The shipped comparison from empty caches, serial (-j 1) and then parallel (-j 2, the
# machine's 2 cores); prints both wall times.
bench-compare:
    cargo build --release
    rm -rf .cache/bench-compare
    /usr/bin/time -f "serial   -j 1: %e s wall, %M KiB peak" cargo run --release -q -- compare --pipelines {{compare-pipelines}} --datasets {{compare-datasets}} --cache .cache/bench-compare/serial --out runs/bench-compare-serial -j 1 > /dev/null
    /usr/bin/time -f "parallel -j 2: %e s wall, %M KiB peak" cargo run --release -q -- compare --pipelines {{compare-pipelines}} --datasets {{compare-datasets}} --cache .cache/bench-compare/parallel --out runs/bench-compare-parallel -j 2 > /dev/null
    cmp runs/bench-compare-serial/compare.json runs/bench-compare-parallel/compare.json && echo "serial and parallel compare.json are identical"

# Every shipped pipeline but the seed study (six held-out runs of one unit, each of which a
# matrix cell would replace by the same dataset: `just seed-study` runs it on its own).
compare-pipelines := `ls pipelines/*.toml | grep -v seed-study | tr '\n' ' '`

# NAME=SPEC@SEED for every dataset spec (and a second seed for the short ones).
compare-datasets := `for s in pipelines/datasets/*.toml; do n=$(basename "$s" .toml); printf '%s ' "$n-s101=$s@101"; case "$n" in room-warmup) printf '%s ' "$n-s102=$s@102";; esac; done`

# How stable is the ordering? Six unseen runs of the default unit, each strategy's rank per run.
seed-study:
    cargo run --release -- run pipelines/seed-study.toml
    cargo run --release -- compare runs/seed-study --out runs/seed-study-compare

# Does the extrapolation gate on fusion weights pay? Trained on a partial temperature range,
# fixed against gated weights held out on full-range runs and on another unit.
gate-study:
    cargo run --release -- run pipelines/extrapolation-gate.toml

# How often the Gauss-Markov confidence intervals of the filter parameters hold the truth on
# synthetic gyros (the calibration of FilterOptions::gm_ci_octave_correlation).
gm-coverage SEEDS="13-52":
    cargo run --release -p driftfuse-allan --example gm_coverage -- --seeds {{SEEDS}} --r 0,0.7

# Validate a pipeline without running it.
check PIPELINE:
    cargo run --release -- check {{PIPELINE}}

# Simulate the paper-like chamber run, then the Allan analysis of its raw gyro with a plot.
demo:
    cargo run --release -- sim pipelines/datasets/paper-default.toml --out runs/paper-default.mcap
    cargo run --release -- allan --input runs/paper-default.mcap --topic /rlg/gyro --field pulses --plot runs/paper-default-allan.svg

# Run the whole test suite (the README's test command).
test:
    cargo test --workspace

# The stage crates used from a crate outside the workspace (by path, public APIs only).
test-outside:
    cargo test --manifest-path tests/outside-crate/Cargo.toml --locked

# Format check and clippy with warnings as errors, as CI runs them.
lint:
    cargo fmt --all -- --check
    cargo clippy --workspace --all-targets -- -D warnings

# The shape of the house: functions over 100/150 lines and public items per crate (a measure, not a test).
house ROOT=".":
    python3 bench/house.py {{ROOT}}

# Field-aware summary of an MCAP file.
inspect FILE:
    cargo run --release -- inspect {{FILE}}

# Simulate a dataset spec into an MCAP file (e.g. `just sim pipelines/datasets/paper-default.toml runs/paper-default.mcap`).
sim SPEC OUT *ARGS:
    cargo run --release -- sim {{SPEC}} --out {{OUT}} {{ARGS}}

# Allan analysis of a series (e.g. `just allan runs/x.mcap --topic /rlg/gyro --field pulses`: rate and pulse equivalent come from the simulator's metadata; `--rate HZ --pulse-equivalent-arcsec Q` for other logs).
allan INPUT *ARGS:
    cargo run --release -- allan --input {{INPUT}} {{ARGS}}

# All benchmarks (each prints its throughput; release builds).
bench: bench-ingest bench-allan bench-sim bench-features bench-models bench-search bench-pipeline bench-apply

# Ingest throughput: raw mcap::MessageStream vs read_signals into DataFrames, 10 million zstd messages; peak memory.
bench-ingest:
    cargo run --release -p driftfuse-mcap --example bench_ingest

# Allan benchmark: OADEV at octave taus on 1e7 and 1e8 rate samples (time, VmHWM).
bench-allan:
    cargo run --release -p driftfuse-allan --example bench_oadev

# Simulator benchmark: simulate and write a 24 h, 100 Hz run; prints messages/s and total time.
bench-sim:
    cargo run --release -p driftfuse-sim --example bench_sim -- 24

# Resampling benchmark: 10 million 100 Hz rows of 4 signals -> 1 s means, 10 features; time and peak memory.
bench-features:
    cargo run --release -p driftfuse-features --example bench_features

# SVR fit time, own SMO vs linfa-svm, n = 1000/3000/6000, d = 5 (linfa skipped above 3000: 141 s at 6000).
bench-models:
    cargo run --release -p driftfuse-models --example bench_models -- --linfa-max 3000 --search 1000

# The default SVR search on 1500 synthetic thermal-drift rows (a real log's size) against the
# plain 27-candidate grid (wall time, candidates x folds, the chosen candidate and its CV RMSE
# for each), then the main job (`pipelines/paper.toml`) from an empty dataset cache and again
# from the cache (each run prints its stage times). The Python side by side is
# `just bench-python` (about 3 min).
# Issue 21's figures, with the machine's load before and after.
bench-search:
    @echo "load before: $(uptime)"
    cargo run --release -q -p driftfuse-models --example bench_search -- --rows 1500 --grid-unpruned
    rm -rf .cache/bench-search
    cargo run --release -q -- run pipelines/paper.toml --out runs/bench-search-paper --cache .cache/bench-search -q
    cargo run --release -q -- run pipelines/paper.toml --out runs/bench-search-paper --cache .cache/bench-search -q
    @echo "load after: $(uptime)"

# Pipeline benchmark, time per stage printed: `pipelines/paper.toml` on the default (11.8 h,
# 5.7 M messages) and `pipelines/ros2-imu.toml` (10 h ROS 2 CDR logs, Imu at 10 Hz, three SVR
# searches + fusion, train on one run, test on another). Each is run twice: the first run
# simulates its datasets into the cache, the second shows the pipeline alone.
bench-pipeline:
    rm -rf .cache/bench-datasets
    cargo run --release -- run pipelines/paper.toml --out runs/bench-paper --cache .cache/bench-datasets -q
    cargo run --release -- run pipelines/paper.toml --out runs/bench-paper --cache .cache/bench-datasets -q
    cargo run --release -- run pipelines/ros2-imu.toml --out runs/bench-ros2 --cache .cache/bench-datasets -q
    cargo run --release -- run pipelines/ros2-imu.toml --out runs/bench-ros2 --cache .cache/bench-datasets -q

# driftfuse against the Python stack (mcap, pandas, scikit-learn, allantools) doing the same
# study on the same two simulated runs: `pipelines/bench/python-parity.toml` (three LS
# baselines, three SVRs searched over 24 candidates x 4 folds, three fusions, in-sample,
# chronological and cross-run) against `bench/python/study.py`. Times the simulation on its
# own, then both from the warm cache; prints per-stage and wall times and the ratio
# (bench/python/README.md). Creates bench/python/.venv with pip on first use.
bench-python:
    cargo build --release
    bench/python/compare.sh "$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')/release/driftfuse"

# Apply benchmark: the paper's fused model (pipelines/paper.toml, fitted once into runs/bench-apply)
# applied to a 24 h, 100 Hz simulated log (~9 M gyro messages); prints messages/s and peak memory
# (VmHWM; target under 200 MB whatever the length), then the ingest + copy of the same file.
bench-apply:
    cargo run --release -- run pipelines/paper.toml --out runs/bench-apply --cache .cache/bench-datasets -q
    test -f .cache/bench-apply/paper-24h.mcap || cargo run --release -- sim pipelines/datasets/paper-default.toml --duration 24h --seed 3 --out .cache/bench-apply/paper-24h.mcap -q
    cargo run --release -p driftfuse-apply --example bench_apply -- runs/bench-apply/model.json .cache/bench-apply/paper-24h.mcap .cache/bench-apply/paper-24h-applied.mcap

# Fuzz one target for SECONDS seconds (nightly + cargo-fuzz; see fuzz/README.md), e.g.
# `just fuzz mcap_indexed 600`. Targets: mcap_indexed mcap_streamed ros2msg_cdr feature_expr
# dataset_spec pipeline_toml model_json. Findings land in fuzz/artifacts/TARGET/.
fuzz TARGET SECONDS="600":
    fuzz/run.sh {{TARGET}} {{SECONDS}}

# Rebuild the fuzz seed corpora (fuzz/corpus/, git-ignored) from tests/data and pipelines/.
fuzz-seed:
    python3 fuzz/seed.py
