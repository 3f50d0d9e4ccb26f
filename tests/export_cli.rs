//! `driftfuse export` end to end: a short simulated campaign through `driftfuse run` (LS, SVR, a
//! weighted fusion, a stacking fusion, an `auto` fusion and a gated one), every row exported as C and as Rust, compiled with the
//! system C compiler (`-std=c99 -Wall -Wextra -pedantic -Werror -O2`, no libm function) and
//! rustc, and run on the recorded sequence: the features derived from the run's own log on its
//! evaluation grid (predict mode) and the raw grid bins (streaming mode). Both must reproduce
//! driftfuse's predictions (the run's predictions CSV and `FittedModel::predict`) and its
//! derived features bit for bit. The C half is skipped, with a message, only without a C compiler.
//! Also: the defaults and errors of `--training-set`/`--row`, and model files of another format
//! version.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use driftfuse_features::{
    derive, resample, Aligned, DeriveOptions, FeatureExpr, GapFill, GyroSpec, ResampleSpec,
    TimeSpan,
};
use driftfuse_mcap::{read_signals, ReadOptions, SignalSpec};

mod common;
use common::{driftfuse, SPEC};

/// tests/run_cli.rs's pipeline, with a stacking fusion beside the weighted one.
const PIPELINE: &str = r#"name = "short"
[datasets.train]
sim = "short.toml"
seed = 1
[datasets.rerun]
sim = "short.toml"
seed = 2

[gyro]
topic = "/rlg/gyro"
field = "pulses"

[truth]
topic = "/truth/drift_dph"
field = "data"

[signals]
T_a = { topic = "/rlg/temperature/cavity_a", field = "temperature" }
T_b = { topic = "/rlg/temperature/cavity_b", field = "temperature" }
I = { topic = "/rlg/photodiode", field = "data" }

[grid]
fit = "60s"
evaluation = "10s"

[define]
T = "mean(T_a, T_b)"

[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T", "d/dt(T)@10min"]
terms = ["1", "T", "T^2", "d/dt(T)@10min"]

[models.optical]
role = "submodel"
kind = "svr"
features = ["I", "d/dt(I)@10min", "T"]
c = 10.0
gamma = 0.3
solver = "smo"

[models.fused]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "inverse_variance"
cv = { folds = 4, guard = "20min" }

[models.stacked]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "stacking"
stacker = { kind = "poly_ls", terms = ["1", "eq1", "optical"] }
cv = { folds = 4, guard = "20min" }

[models.chosen]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "auto"
cv = { folds = 4, guard = "20min" }

[models.gated]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "simplex_ls"
gate = 0.25
cv = { folds = 4, guard = "20min" }

[evaluation]
bootstrap = { replicates = 20, block = "20min", seed = 7 }
protocols = [
  { kind = "in_sample", datasets = ["train"] },
]
"#;

fn ok(out: &std::process::Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what}:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails(out: &std::process::Output, what: &str) -> String {
    assert_eq!(out.status.code(), Some(1), "{what} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn c_compiler() -> Option<String> {
    [
        std::env::var("CC").ok(),
        Some("cc".into()),
        Some("gcc".into()),
        Some("clang".into()),
    ]
    .into_iter()
    .flatten()
    .find(|cc| {
        Command::new(cc)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

fn check(cmd: &mut Command, what: &str) {
    let out = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    ok(&out, what);
}

fn run_with_input(prog: &Path, args: &[&str], input: &str) -> String {
    use std::io::Write;
    let mut child = Command::new(prog)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    let input = input.to_string();
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().expect("wait");
    writer.join().expect("writer").expect("write");
    assert!(out.status.success(), "{} failed", prog.display());
    String::from_utf8(out.stdout).expect("utf8")
}

fn parse(tok: &str) -> f64 {
    match tok.trim_start_matches('-') {
        "nan" | "NaN" => f64::NAN,
        _ => tok
            .parse()
            .unwrap_or_else(|_| panic!("not a number: `{tok}`")),
    }
}

/// The run's evaluation grid of dataset `train`, rebuilt from its log exactly as the runner
/// does (same signals, truth included, same gap policy).
fn evaluation_grid(run_dir: &Path, cwd: &Path) -> Aligned {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("manifest.json")).expect("manifest"))
            .expect("manifest json");
    let ds = manifest["datasets"]
        .as_array()
        .expect("datasets")
        .iter()
        .find(|d| d["name"] == "train")
        .expect("train");
    let file = cwd.join(ds["file"].as_str().expect("file"));
    let specs = [
        SignalSpec::new("gyro", "/rlg/gyro", "pulses"),
        SignalSpec::new("I", "/rlg/photodiode", "data"),
        SignalSpec::new("T_a", "/rlg/temperature/cavity_a", "temperature"),
        SignalSpec::new("T_b", "/rlg/temperature/cavity_b", "temperature"),
        SignalSpec::new("truth", "/truth/drift_dph", "data"),
    ];
    let set = read_signals(&file, &specs, &ReadOptions::default()).expect("read the log");
    let frames: Vec<(String, polars::prelude::DataFrame)> = set
        .signals
        .iter()
        .map(|s| (s.spec.name.clone(), s.frame.clone()))
        .collect();
    let spec = ResampleSpec {
        period: TimeSpan::parse("10s").expect("period"),
        coverage_min_fraction: 0.5,
        max_gap: TimeSpan::parse("30s").expect("gap"),
        fill: GapFill::Hold,
        gyro: GyroSpec::pulses(
            "gyro",
            ds["pulse_equivalent_arcsec"].as_f64().expect("pe") / 3600.0,
            ds["reference_rate_dph"].as_f64().expect("ref"),
        ),
    };
    resample(&frames, &spec).expect("resample")
}

fn derive_options() -> DeriveOptions {
    let mut define = BTreeMap::new();
    define.insert(
        "T".to_string(),
        FeatureExpr::parse("mean(T_a, T_b)").expect("define"),
    );
    DeriveOptions {
        define,
        ..DeriveOptions::default()
    }
}

/// The run's predictions CSV: t_ns → column → value.
fn predictions_csv(path: &Path) -> BTreeMap<i64, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).expect("predictions csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let mut out = BTreeMap::new();
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        let t: i64 = v[0].parse().expect("t_ns");
        let row = header[1..]
            .iter()
            .zip(&v[1..])
            .filter(|(_, s)| !s.is_empty())
            .map(|(h, s)| (h.to_string(), s.parse::<f64>().expect("value")))
            .collect();
        out.insert(t, row);
    }
    out
}

/// Every grid position from the first aligned row to the last, holes all-NaN, as driver input.
fn grid_lines(a: &Aligned, signals: &[String]) -> (String, Vec<i64>) {
    let col_f64 = |name: &str| -> Vec<f64> {
        a.frame
            .column(name)
            .expect("column")
            .f64()
            .expect("f64")
            .into_no_null_iter()
            .collect()
    };
    let t: Vec<i64> = a
        .frame
        .column("t_ns")
        .expect("t")
        .i64()
        .expect("i64")
        .into_no_null_iter()
        .collect();
    let cols: Vec<Vec<f64>> = signals.iter().map(|s| col_f64(s)).collect();
    let p = a.period.as_ns();
    let (mut lines, mut grid_t, mut row) = (String::new(), Vec::new(), 0);
    let mut tk = t[0];
    while tk <= t[t.len() - 1] {
        let vals: Vec<String> = if t[row] == tk {
            row += 1;
            cols.iter().map(|c| format!("{:e}", c[row - 1])).collect()
        } else {
            vec!["nan".into(); signals.len()]
        };
        lines.push_str(&vals.join(" "));
        lines.push('\n');
        grid_t.push(tk);
        tk += p;
    }
    (lines, grid_t)
}

/// Exports `row` as C and Rust with the CLI and builds both with the driver; returns the
/// programs (C only when a compiler is there) and the loaded selection.
fn build_row(dir: &Path, row: &str, cc: Option<&str>) -> Vec<(&'static str, PathBuf)> {
    let d = dir.join(format!("build-{row}"));
    std::fs::create_dir_all(&d).expect("dir");
    let mut progs = Vec::new();
    let id = driftfuse_export::ident(row);
    let model = dir.join("out/model.json");
    let m = model.to_str().expect("utf8 path");
    let rs = d.join("model.rs");
    let say = ok(
        &driftfuse(
            &[
                "export",
                "--model",
                m,
                "--row",
                row,
                "--lang",
                "rust",
                "--out",
                rs.to_str().expect("path"),
            ],
            dir,
        ),
        "export rust",
    );
    assert!(say.contains("per prediction:"), "{say}");
    std::fs::write(d.join("main.rs"), driftfuse_export::rust_driver(true)).expect("main");
    check(
        Command::new(std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into()))
            .args([
                "--edition",
                "2021",
                "-O",
                "-D",
                "warnings",
                "main.rs",
                "-o",
                "rust-prog",
            ])
            .current_dir(&d),
        &format!("rustc build-{row}/main.rs"),
    );
    progs.push(("rust", d.join("rust-prog")));
    if let Some(cc) = cc {
        let c = d.join("model.c");
        ok(
            &driftfuse(
                &[
                    "export",
                    "--model",
                    m,
                    "--row",
                    row,
                    "--lang",
                    "c",
                    "--out",
                    c.to_str().expect("path"),
                ],
                dir,
            ),
            "export c",
        );
        let flags = [
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-pedantic",
            "-Werror",
            "-O2",
        ];
        check(
            Command::new(cc)
                .args(flags)
                .args(["-c", "model.c", "-o", "model.o"])
                .current_dir(&d),
            &format!("{cc} -c build-{row}/model.c"),
        );
        if let Ok(nm) = Command::new("nm")
            .args(["-u", "model.o"])
            .current_dir(&d)
            .output()
        {
            let syms = String::from_utf8_lossy(&nm.stdout);
            for s in syms.split_whitespace().filter(|s| *s != "U") {
                assert_eq!(s, "exp", "{row}: the C file needs `{s}` ({syms})");
            }
        }
        std::fs::write(d.join("main.c"), driftfuse_export::c_driver(&id, true)).expect("main");
        check(
            Command::new(cc)
                .args(flags)
                .args(["main.c", "-o", "c-prog", "-lm"])
                .current_dir(&d),
            &format!("{cc} build-{row}/main.c"),
        );
        progs.push(("c", d.join("c-prog")));
    }
    progs
}

#[test]
fn exported_models_reproduce_the_run_bit_for_bit() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path();
    std::fs::write(dir.join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.join("p.toml"), PIPELINE).expect("pipeline");
    ok(
        &driftfuse(
            &["run", "p.toml", "--out", "out", "--cache", "cache", "-q"],
            dir,
        ),
        "driftfuse run",
    );
    let cc = c_compiler();
    if cc.is_none() {
        eprintln!("SKIPPED the C half: no C compiler found (cc, gcc, clang; or set CC)");
    }
    let run = driftfuse_export::RunModels::load(&dir.join("out/model.json")).expect("load");
    let grid = evaluation_grid(&dir.join("out"), dir);
    let csv = predictions_csv(&dir.join("out/e01-in_sample-train-predictions.csv"));
    let report = std::fs::read_to_string(dir.join("out/report.md")).expect("report.md");
    assert!(
        report
            .contains("`gated` (gate = 0.25) gates its weights at **0.250** training-range widths"),
        "report.md states the gate"
    );
    for row in ["eq1", "optical", "fused", "stacked", "chosen", "gated"] {
        let sel = run.select(None, Some(row)).expect("select");
        check_fusion_metadata(&sel.model, row);
        let rebuilt = rebuild_predictions(&sel.model, &grid, &csv, row);
        let progs = build_row(dir, row, cc.as_deref());
        programs_reproduce(&progs, &run, &sel, &grid, &rebuilt, row);
    }
    export_needs_a_known_row_and_training_set(dir);
    export_refuses_other_format_versions(dir);
}

/// A fusion row's stored gate and rule choice: only `gated` has a gate, only `chosen` (rule
/// `auto`) a selection with its nested score.
fn check_fusion_metadata(model: &driftfuse_models::FittedModel, row: &str) {
    if let driftfuse_models::FittedModel::Fusion(f) = model {
        assert_eq!(f.gate().is_some(), row == "gated", "{row}");
        // `auto` stores the rule it chose and why; a named rule stores no selection.
        assert_eq!(f.selection().is_some(), row == "chosen", "{row}");
        if let Some(s) = f.selection() {
            assert_eq!(s.chosen, f.rule());
            assert_eq!(s.candidates.len(), driftfuse_models::AUTO_CANDIDATES.len());
            assert!(s.nested_cv_rmse.is_some(), "{row}: nested score");
        }
    }
}

/// A row's feature matrix rebuilt from the logs, its times and the model's predictions on it.
struct Rebuilt {
    names: Vec<String>,
    x: ndarray::Array2<f64>,
    t: Vec<i64>,
    want: ndarray::Array1<f64>,
}

/// Rebuilds `row`'s features on the evaluation grid and checks that they give the run's own
/// predictions (its CSV), bit for bit.
fn rebuild_predictions(
    model: &driftfuse_models::FittedModel,
    grid: &Aligned,
    csv: &BTreeMap<i64, BTreeMap<String, f64>>,
    row: &str,
) -> Rebuilt {
    let names = model.feature_names().to_vec();
    let exprs: Vec<FeatureExpr> = names
        .iter()
        .map(|n| FeatureExpr::parse(n).expect("feature"))
        .collect();
    let table = derive(grid, &exprs, &derive_options()).expect("derive");
    let (x, t) = table.to_matrix(&names).expect("matrix");
    let want = model.predict(x.view()).expect("predict");
    // The rebuilt features give the run's own predictions.
    let mut in_csv = 0;
    for (k, tk) in t.iter().enumerate() {
        if let Some(v) = csv.get(tk).and_then(|r| r.get(&format!("{row}_dph"))) {
            assert_eq!(v.to_bits(), want[k].to_bits(), "{row} at t = {tk}");
            in_csv += 1;
        }
    }
    assert!(
        in_csv > 1000,
        "{row}: only {in_csv} rows matched the run's CSV"
    );
    Rebuilt { names, x, t, want }
}

/// Each exported program (C, Rust) gives the predictions bit for bit, on feature rows and
/// streamed from the raw signals (features and prediction per grid bin, `undef` where the
/// run has none).
fn programs_reproduce(
    progs: &[(&'static str, PathBuf)],
    run: &driftfuse_export::RunModels,
    sel: &driftfuse_export::Selected,
    grid: &Aligned,
    rebuilt: &Rebuilt,
    row: &str,
) {
    let Rebuilt { names, x, t, want } = rebuilt;
    let input: String = x
        .outer_iter()
        .map(|r| {
            let v: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
            v.join(" ") + "\n"
        })
        .collect();
    let dag = driftfuse_export::export(run, sel, &Default::default())
        .expect("export")
        .features
        .expect("features");
    let (lines, grid_t) = grid_lines(grid, &dag.signals);
    let at: BTreeMap<i64, usize> = t.iter().enumerate().map(|(i, &tk)| (tk, i)).collect();
    for (lang, prog) in progs {
        let got: Vec<f64> = run_with_input(prog, &[], &input)
            .lines()
            .map(parse)
            .collect();
        assert_eq!(got.len(), want.len(), "{row} {lang}");
        for (k, (g, w)) in got.iter().zip(want.iter()).enumerate() {
            assert_eq!(
                g.to_bits(),
                w.to_bits(),
                "{row} {lang} row {k}: {g:e} vs {w:e}"
            );
        }
        let streamed = run_with_input(prog, &["stream"], &lines);
        let mut n_def = 0;
        for (line, tk) in streamed.lines().zip(&grid_t) {
            match at.get(tk) {
                None => assert_eq!(line, "undef", "{row} {lang} at t = {tk}"),
                Some(&i) => {
                    n_def += 1;
                    let (f, p) = line
                        .split_once(" | ")
                        .unwrap_or_else(|| panic!("{row} {lang} at t = {tk}: `{line}`"));
                    for (j, v) in f.split_whitespace().map(parse).enumerate() {
                        assert_eq!(
                            v.to_bits(),
                            x[[i, j]].to_bits(),
                            "{row} {lang} t = {tk}: {} = {v:e}, driftfuse {:e}",
                            names[j],
                            x[[i, j]]
                        );
                    }
                    assert_eq!(parse(p).to_bits(), want[i].to_bits(), "{row} {lang} {tk}");
                }
            }
        }
        assert_eq!(streamed.lines().count(), grid_t.len(), "{row} {lang}");
        assert_eq!(n_def, t.len(), "{row} {lang}");
        eprintln!(
            "{row} ({lang}): {} feature rows and {} streamed bins ({n_def} defined) bit-identical",
            want.len(),
            grid_t.len()
        );
    }
}

/// With four fusions `--row` is needed and the message lists the rows; an unknown row or
/// training set is refused and nothing is written.
fn export_needs_a_known_row_and_training_set(dir: &Path) {
    let m = dir.join("out/model.json");
    let m = m.to_str().expect("path");
    let err = fails(
        &driftfuse(
            &["export", "--model", m, "--lang", "c", "--out", "x.c"],
            dir,
        ),
        "export without --row",
    );
    assert!(err.contains("has 4 fusions"), "{err}");
    assert!(
        err.contains("pass --row with one of: chosen (fusion), eq1 (poly_ls), fused (fusion), gated (fusion), optical (svr), stacked (fusion)"),
        "{err}"
    );
    let err = fails(
        &driftfuse(
            &[
                "export", "--model", m, "--row", "fuse", "--lang", "c", "--out", "x.c",
            ],
            dir,
        ),
        "export of an unknown row",
    );
    assert!(err.contains("has no model `fuse`"), "{err}");
    let err = fails(
        &driftfuse(
            &[
                "export",
                "--model",
                m,
                "--training-set",
                "rerun",
                "--row",
                "eq1",
                "--lang",
                "c",
                "--out",
                "x.c",
            ],
            dir,
        ),
        "export of an unknown training set",
    );
    assert!(
        err.contains("no training set `rerun`; pass --training-set with one of: train"),
        "{err}"
    );
    assert!(!dir.join("x.c").exists(), "nothing written on errors");
}

/// Another format version of the file, or of one artifact, is refused with what to do; the
/// other rows of that file still export, and no temp file is left.
fn export_refuses_other_format_versions(dir: &Path) {
    let text = std::fs::read_to_string(dir.join("out/model.json")).expect("model.json");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["format_version"] = 2.into();
    std::fs::write(dir.join("v2.json"), v.to_string()).expect("write");
    let err = fails(
        &driftfuse(
            &[
                "export", "--model", "v2.json", "--row", "eq1", "--lang", "c", "--out", "x.c",
            ],
            dir,
        ),
        "export of a format_version 2 file",
    );
    assert!(
        err.contains("model file format_version 2, this driftfuse reads version 1"),
        "{err}"
    );
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["training_sets"]["train"]["optical"]["artifact"]["format_version"] = 7.into();
    std::fs::write(dir.join("art7.json"), v.to_string()).expect("write");
    let err = fails(
        &driftfuse(
            &[
                "export",
                "--model",
                "art7.json",
                "--row",
                "optical",
                "--lang",
                "rust",
                "--out",
                "x.rs",
            ],
            dir,
        ),
        "export of an artifact of format_version 7",
    );
    assert!(
        err.contains("model `optical` of training set `train` is an artifact of format_version 7, this driftfuse reads version 1"),
        "{err}"
    );
    // The other rows of that file still export.
    ok(
        &driftfuse(
            &[
                "export",
                "--model",
                "art7.json",
                "--row",
                "eq1",
                "--lang",
                "c",
                "--out",
                "eq1.c",
            ],
            dir,
        ),
        "export eq1 beside a bad artifact",
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .expect("list")
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(".driftfuse-export")
        })
        .collect();
    assert!(leftovers.is_empty(), "temp files left: {leftovers:?}");
}

const BENCH_C: &str = r#"#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "model.c"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

/* stdin: `predict` rows of features, or `stream` rows of signal bins. Prints the best ns per
 * call over 5 passes. */
int main(int argc, char **argv)
{
    static char line[1 << 16];
    size_t cap = 1 << 20, n = 0, rows = 0, width = 0, i;
    double *v = malloc(cap * sizeof *v), best = 1e300, sink = 0.0;
    int stream = argc > 1 && strcmp(argv[1], "stream") == 0, rep;
    while (fgets(line, sizeof line, stdin)) {
        char *p = line, *end;
        size_t w = 0;
        for (;;) {
            double d = strtod(p, &end);
            if (end == p)
                break;
            if (n == cap)
                v = realloc(v, (cap *= 2) * sizeof *v);
            v[n++] = d;
            w++;
            p = end;
        }
        width = w;
        rows++;
    }
    for (rep = 0; rep < 5; rep++) {
        double t0 = now(), t1;
        if (stream) {
            static BENCH_STATE st;
            double x[BENCH_NF];
            BENCH_INIT(&st);
            for (i = 0; i < rows; i++)
                if (BENCH_UPDATE(&st, v + i * width, x))
                    sink += x[0];
        } else {
            for (i = 0; i < rows; i++)
                sink += BENCH_PREDICT(v + i * width);
        }
        t1 = now();
        if ((t1 - t0) / (double)rows < best)
            best = (t1 - t0) / (double)rows;
    }
    printf("%.1f %g\n", best, sink);
    free(v);
    return 0;
}
"#;

/// The report's numbers for `pipelines/paper.toml`: run `driftfuse run pipelines/paper.toml`
/// first, then `cargo test --release --test export_cli -- --ignored --nocapture`. For each model:
/// source size, object size (`cc -O2`), operations and measured ns per prediction (on the first
/// 2000 recorded feature rows of the in-sample evaluation grid) and per streamed bin.
#[test]
#[ignore = "benchmark; needs runs/paper from `driftfuse run pipelines/paper.toml`"]
fn paper_model_costs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run_dir = root.join("runs/paper");
    let Ok(run) = driftfuse_export::RunModels::load(&run_dir.join("model.json")) else {
        eprintln!("SKIPPED: no runs/paper/model.json; run `driftfuse run pipelines/paper.toml`");
        return;
    };
    let Some(cc) = c_compiler() else {
        eprintln!("SKIPPED: no C compiler");
        return;
    };
    let grid = paper_grid(root, &run_dir, &run);
    let tmp = tempfile::tempdir().expect("tmp");
    let csv = predictions_csv(&run_dir.join("e01-in_sample-train-predictions.csv"));
    println!("| model | kind | features | source lines | source bytes (C / Rust) | .o text+data bytes | ops per prediction | ns/prediction | ns/bin (derivation) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let rows: Vec<String> = run.training_sets["train"].keys().cloned().collect();
    for row in rows {
        let sel = run.select(Some("train"), Some(&row)).expect("select");
        let c = driftfuse_export::export(&run, &sel, &Default::default()).expect("export c");
        let rs = driftfuse_export::export(
            &run,
            &sel,
            &driftfuse_export::ExportOptions {
                lang: driftfuse_export::Lang::Rust,
                ..Default::default()
            },
        )
        .expect("export rust");
        let d = tmp.path().join(&row);
        std::fs::create_dir_all(&d).expect("dir");
        std::fs::write(d.join("model.c"), &c.source).expect("write");
        let id = &c.ident;
        let up = id.to_ascii_uppercase();
        let bench = format!(
            "#define BENCH_STATE driftfuse_{id}_state\n#define BENCH_NF DRIFTFUSE_{up}_N_FEATURES\n\
             #define BENCH_INIT driftfuse_{id}_init\n#define BENCH_UPDATE driftfuse_{id}_update\n\
             #define BENCH_PREDICT driftfuse_predict_{id}\n{BENCH_C}"
        );
        std::fs::write(d.join("bench.c"), bench).expect("write");
        check(
            Command::new(&cc)
                .args(["-std=c99", "-O2", "-c", "model.c", "-o", "model.o"])
                .current_dir(&d),
            "cc -c",
        );
        let obj = object_bytes(&d);
        check(
            Command::new(&cc)
                .args(["-std=c99", "-O2", "bench.c", "-o", "bench", "-lm"])
                .current_dir(&d),
            "cc bench",
        );
        let (names, x) = recorded_rows(&sel.model, &run, &grid, &csv, &row);
        let input: String = x
            .outer_iter()
            .take(2000)
            .map(|r| {
                let v: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
                v.join(" ") + "\n"
            })
            .collect();
        let ns = run_with_input(&d.join("bench"), &[], &input);
        let dag = c.features.as_ref().expect("features");
        let (lines, _) = grid_lines(&grid, &dag.signals);
        let ns_bin = run_with_input(&d.join("bench"), &["stream"], &lines);
        let first = |s: &str| s.split_whitespace().next().unwrap_or("?").to_string();
        println!(
            "| {row} | {} | {} | {} / {} | {} / {} | {obj} | {} = {} | {} | {} |",
            sel.model.describe().kind,
            names.len(),
            c.lines(),
            rs.lines(),
            c.source.len(),
            rs.source.len(),
            c.predict_ops.total(),
            c.predict_ops,
            first(&ns),
            first(&ns_bin)
        );
    }
}

/// The paper run's first dataset read from the log its manifest names and resampled onto the
/// run's evaluation grid.
fn paper_grid(root: &Path, run_dir: &Path, run: &driftfuse_export::RunModels) -> Aligned {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("manifest.json")).expect("manifest"))
            .expect("json");
    let ds = &manifest["datasets"][0];
    let specs = [
        SignalSpec::new("gyro", "/rlg/gyro", "pulses"),
        SignalSpec::new("I", "/rlg/photodiode", "data"),
        SignalSpec::new("T_a", "/rlg/temperature/cavity_a", "temperature"),
        SignalSpec::new("T_b", "/rlg/temperature/cavity_b", "temperature"),
        SignalSpec::new("T_h", "/rlg/temperature/housing", "temperature"),
        SignalSpec::new("v", "/rlg/dither", "data"),
        SignalSpec::new("truth", "/truth/drift_dph", "data"),
    ];
    let set = read_signals(
        &root.join(ds["file"].as_str().expect("file")),
        &specs,
        &ReadOptions::default(),
    )
    .expect("read the paper log");
    let frames: Vec<(String, polars::prelude::DataFrame)> = set
        .signals
        .iter()
        .map(|s| (s.spec.name.clone(), s.frame.clone()))
        .collect();
    resample(
        &frames,
        &ResampleSpec {
            period: run.grid.evaluation,
            coverage_min_fraction: run.grid.coverage_min_fraction,
            max_gap: run.grid.max_gap,
            fill: GapFill::Hold,
            gyro: GyroSpec::pulses(
                "gyro",
                ds["pulse_equivalent_arcsec"].as_f64().expect("pe") / 3600.0,
                ds["reference_rate_dph"].as_f64().expect("ref"),
            ),
        },
    )
    .expect("resample")
}

/// `text + data` bytes of `model.o` in `d` by `size`, `?` where `size` is missing.
fn object_bytes(d: &Path) -> String {
    let size = Command::new("size").arg("model.o").current_dir(d).output();
    size.ok()
        .and_then(|o| {
            let s = String::from_utf8_lossy(&o.stdout).into_owned();
            let v: Vec<u64> = s
                .lines()
                .nth(1)?
                .split_whitespace()
                .take(2)
                .filter_map(|x| x.parse().ok())
                .collect();
            Some((v.first()? + v.get(1)?).to_string())
        })
        .unwrap_or_else(|| "?".into())
}

/// `row`'s feature names and matrix on the paper grid, checked to be the run's own rows (their
/// predictions are in its CSV).
fn recorded_rows(
    model: &driftfuse_models::FittedModel,
    run: &driftfuse_export::RunModels,
    grid: &Aligned,
    csv: &BTreeMap<i64, BTreeMap<String, f64>>,
    row: &str,
) -> (Vec<String>, ndarray::Array2<f64>) {
    let names = model.feature_names().to_vec();
    let exprs: Vec<FeatureExpr> = names
        .iter()
        .map(|n| FeatureExpr::parse(n).expect("feature"))
        .collect();
    let mut opts = derive_options();
    opts.min_window_fraction = run.derive.min_window_fraction;
    let table = derive(grid, &exprs, &opts).expect("derive");
    let (x, t) = table.to_matrix(&names).expect("matrix");
    // The recorded rows are the run's: their predictions are in its CSV.
    let want = model.predict(x.view()).expect("predict");
    let matched = t
        .iter()
        .zip(&want)
        .filter(|(tk, w)| {
            csv.get(tk)
                .and_then(|r| r.get(&format!("{row}_dph")))
                .is_some_and(|v| v.to_bits() == w.to_bits())
        })
        .count();
    assert!(
        matched > x.nrows() / 2,
        "{row}: {matched} of {} rows match the CSV",
        x.nrows()
    );
    (names, x)
}
