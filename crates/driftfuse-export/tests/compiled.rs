//! Exported sources compiled with the system C compiler and rustc reproduce driftfuse's own
//! predictions and feature derivation bit for bit: poly_ls, svr, a weighted fusion, a gated fusion, a 9-member
//! fusion (ndarray's 8-way unrolled dot), a stacking fusion and a nested fusion, on features
//! derived from signals with gaps (holes and held bins).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use driftfuse_export::{export, ExportOptions, Lang, RunModels};
use driftfuse_features::{
    derive, resample, Aligned, DeriveOptions, FeatureExpr, GapFill, GyroSpec, ResampleSpec,
    TimeSpan,
};
use driftfuse_models::{FittedModel, Model, ModelSpec};
use polars::prelude::{Column, DataFrame};

const DEFINE: &[(&str, &str)] = &[("T", "mean(T_a, T_b)")];

/// Every feature any model below reads.
const FEATURES: &[&str] = &[
    "T",
    "d/dt(T)@5min",
    "grad(T_a,T_b)",
    "lag(T, 2min)",
    "I",
    "d/dt(I)@5min",
    "(T_a - 20)^3 / 1000 + -T_b * I",
    "mean(T_a, T_b, I)",
    "pow(I, -2)",
    "d/dt(lag(I, 1min))@3min",
    "from_start(I)",
];

fn frame(t: &[i64], v: &[f64]) -> DataFrame {
    DataFrame::new(
        t.len(),
        vec![
            Column::new("t_ns".into(), t.to_vec()),
            Column::new("value".into(), v.to_vec()),
        ],
    )
    .expect("frame")
}

/// 3 h at 2 Hz: a thermal ramp, a light intensity, a gyro; a 12 min hole in T_b (dropped bins)
/// and a 20 s gap in I (held).
fn aligned() -> Aligned {
    let n = 3 * 3600 * 2;
    let t_all: Vec<i64> = (0..n).map(|i| i as i64 * 500_000_000).collect();
    let secs = |t: i64| t as f64 * 1e-9;
    let t_a: Vec<f64> = t_all
        .iter()
        .map(|&t| 20.0 + 30.0 * (secs(t) / 4000.0).sin() + 0.01 * (secs(t) * 3.1).sin())
        .collect();
    let keep_b: Vec<usize> = (0..n).filter(|&i| !(4000..5440).contains(&i)).collect();
    let t_b_t: Vec<i64> = keep_b.iter().map(|&i| t_all[i]).collect();
    let t_b: Vec<f64> = keep_b
        .iter()
        .map(|&i| 21.0 + 28.0 * (secs(t_all[i]) / 4100.0).sin())
        .collect();
    let keep_i: Vec<usize> = (0..n).filter(|&i| !(12000..12040).contains(&i)).collect();
    let i_t: Vec<i64> = keep_i.iter().map(|&i| t_all[i]).collect();
    let i_v: Vec<f64> = keep_i
        .iter()
        .map(|&i| 1.0 + 0.2 * (secs(t_all[i]) / 2500.0).cos() + 1e-3 * ((i * 7919) % 13) as f64)
        .collect();
    let gyro: Vec<f64> = (0..n).map(|i| (2 + (i * 31) % 5) as f64).collect();
    let signals = vec![
        ("gyro".to_string(), frame(&t_all, &gyro)),
        ("T_a".to_string(), frame(&t_all, &t_a)),
        ("T_b".to_string(), frame(&t_b_t, &t_b)),
        ("I".to_string(), frame(&i_t, &i_v)),
    ];
    let spec = ResampleSpec {
        period: TimeSpan::parse("10s").expect("period"),
        coverage_min_fraction: 0.5,
        max_gap: TimeSpan::parse("30s").expect("gap"),
        fill: GapFill::Hold,
        gyro: GyroSpec::pulses("gyro", 1e-4, 0.0),
    };
    resample(&signals, &spec).expect("resample")
}

fn options() -> DeriveOptions {
    let mut define = BTreeMap::new();
    for (k, v) in DEFINE {
        define.insert(k.to_string(), FeatureExpr::parse(v).expect("define"));
    }
    DeriveOptions {
        define,
        ..DeriveOptions::default()
    }
}

fn exprs(names: &[String]) -> Vec<FeatureExpr> {
    names
        .iter()
        .map(|n| FeatureExpr::parse(n).expect("feature"))
        .collect()
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// Rows × features of `names` where all are defined, with their grid t_ns.
fn features(a: &Aligned, names: &[String]) -> (ndarray::Array2<f64>, Vec<i64>) {
    let table = derive(a, &exprs(names), &options()).expect("derive");
    table.to_matrix(names).expect("matrix")
}

fn spec(v: serde_json::Value) -> ModelSpec {
    serde_json::from_value(v).expect("model spec")
}

/// (name, role, features, fitted model) of every exported row.
fn models(a: &Aligned) -> Vec<(String, String, Vec<String>, FittedModel)> {
    let all = strings(FEATURES);
    let (x, _) = features(a, &all);
    let y = x.column(0).mapv(|t| 0.01 * t) + x.column(4).mapv(|i| 0.5 * i)
        - x.column(1).mapv(|d| 20.0 * d);
    // `rows`: fit on the first rows only, so that the later ones leave the training ranges.
    let fit = |s: &ModelSpec, names: &[String], rows: usize| -> FittedModel {
        let idx: Vec<usize> = names
            .iter()
            .map(|n| all.iter().position(|f| f == n).expect("known feature"))
            .collect();
        let xm = x.select(ndarray::Axis(1), &idx);
        let rows = rows.min(xm.nrows());
        let head = xm.slice(ndarray::s![..rows, ..]);
        s.fit(head, names, y.slice(ndarray::s![..rows]))
            .expect("fit")
    };
    let [eq1, svr, odd] = leaf_specs();
    let [fused, stacked, nine, nested, gated] = fusion_specs(&all, &eq1, &svr, &odd);
    let mut out = Vec::new();
    for (name, role, m, rows) in [
        ("eq1", "baseline", &eq1, usize::MAX),
        ("svr", "submodel", &svr, usize::MAX),
        ("odd", "baseline", &odd, usize::MAX),
        ("fused", "fusion", &fused, usize::MAX),
        ("stacked", "fusion", &stacked, usize::MAX),
        ("nine", "fusion", &nine, usize::MAX),
        ("nested", "fusion", &nested, usize::MAX),
        ("gated", "fusion", &gated, x.nrows() / 2),
    ] {
        let fitted = fit(&m.1, &m.0, rows);
        assert_eq!(fitted.feature_names(), m.0.as_slice(), "{name}");
        out.push((name.to_string(), role.to_string(), m.0.clone(), fitted));
    }
    out
}

/// A row's features and model spec.
type Row = (Vec<String>, ModelSpec);

/// The three single models: a polynomial (with a lag and a gradient), an SVR, and a polynomial
/// on odd feature expressions.
fn leaf_specs() -> [Row; 3] {
    let eq1 = (
        strings(&["T", "d/dt(T)@5min", "grad(T_a,T_b)", "lag(T, 2min)"]),
        spec(
            serde_json::json!({"kind": "poly_ls", "terms": ["1", "T", "T^2", "T^3*grad(T_a,T_b)", "d/dt(T)@5min", "lag(T, 2min)"]}),
        ),
    );
    let svr = (
        strings(&["I", "d/dt(I)@5min", "T", "mean(T_a, T_b, I)"]),
        spec(
            serde_json::json!({"kind": "svr", "c": 10.0, "gamma": 0.3, "epsilon": 0.005, "solver": "smo"}),
        ),
    );
    let odd = (
        strings(&[
            "(T_a - 20)^3 / 1000 + -T_b * I",
            "pow(I, -2)",
            "d/dt(lag(I, 1min))@3min",
            "from_start(I)",
        ]),
        spec(
            serde_json::json!({"kind": "poly_ls", "terms": ["1", "(T_a - 20)^3 / 1000 + -T_b * I", "pow(I, -2)", "d/dt(lag(I, 1min))@3min", "from_start(I)"]}),
        ),
    );
    [eq1, svr, odd]
}

/// `m` as a fusion member named `name`.
fn member(name: &str, m: &Row) -> serde_json::Value {
    serde_json::json!({"name": name, "features": m.0, "model": m.1})
}

/// The features of `lists`, each once, in first-seen order.
fn union(lists: &[&Vec<String>]) -> Vec<String> {
    let mut u: Vec<String> = Vec::new();
    for l in lists {
        for f in *l {
            if !u.contains(f) {
                u.push(f.clone());
            }
        }
    }
    u
}

/// The fusions over them: inverse variance, stacking, nine one-feature members, a fusion
/// nested in a fusion, and a gated one.
fn fusion_specs(all: &[String], eq1: &Row, svr: &Row, odd: &Row) -> [Row; 5] {
    let fused = (
        union(&[&eq1.0, &svr.0]),
        spec(
            serde_json::json!({"kind": "fusion", "rule": "inverse_variance",
            "members": [member("eq1", eq1), member("svr", svr)], "cv": {"folds": 4}}),
        ),
    );
    let stacked = (
        union(&[&eq1.0, &svr.0, &odd.0]),
        spec(serde_json::json!({"kind": "fusion", "rule": "stacking",
            "stacker": {"kind": "poly_ls", "terms": ["1", "eq1", "svr", "odd"]},
            "members": [member("eq1", eq1), member("svr", svr), member("odd", odd)], "cv": {"folds": 4}})),
    );
    let nine_members: Vec<serde_json::Value> = (0..9)
        .map(|k| {
            let f = &all[k];
            serde_json::json!({"name": format!("p{k}"), "features": [f],
                "model": {"kind": "poly_ls", "terms": ["1", f]}})
        })
        .collect();
    let nine = (
        all[..9].to_vec(),
        spec(
            serde_json::json!({"kind": "fusion", "rule": "inverse_variance", "members": nine_members, "cv": {"folds": 3}}),
        ),
    );
    let nested = (
        union(&[&fused.0, &odd.0]),
        spec(serde_json::json!({"kind": "fusion", "rule": "equal",
            "members": [member("inner", &fused), member("odd", odd)], "cv": {"folds": 3}})),
    );
    // Gated by the members' training ranges, fitted on the first half of the rows: the second
    // half takes the gate's outside branches.
    let gated = (
        union(&[&eq1.0, &svr.0, &odd.0]),
        spec(
            serde_json::json!({"kind": "fusion", "rule": "equal", "gate": 0.25,
            "members": [member("eq1", eq1), member("svr", svr), member("odd", odd)], "cv": {"folds": 4}}),
        ),
    );
    [fused, stacked, nine, nested, gated]
}

fn run_file(rows: &[(String, String, Vec<String>, FittedModel)]) -> String {
    let mut set = serde_json::Map::new();
    for (name, role, features, model) in rows {
        set.insert(
            name.clone(),
            serde_json::json!({"role": role, "features": features, "artifact": model.to_artifact()}),
        );
    }
    let define: BTreeMap<&str, &str> = DEFINE.iter().copied().collect();
    serde_json::to_string_pretty(&serde_json::json!({
        "format": "driftfuse-run-models",
        "format_version": 1,
        "pipeline": "synthetic",
        "grid": {"fit": "30s", "evaluation": "10s", "coverage_min_fraction": 0.5, "max_gap": "30s", "fill": "hold"},
        "define": define,
        "derive": {"slope": "causal", "min_window_fraction": 0.75},
        "training_sets": {"train": set},
    }))
    .expect("json")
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
    assert!(
        out.status.success(),
        "{what} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn run_with_input(prog: &Path, args: &[&str], input: &str) -> String {
    use std::io::Write;
    let mut child = Command::new(prog)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("write");
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "{} failed", prog.display());
    String::from_utf8(out.stdout).expect("utf8")
}

fn parse(tok: &str) -> f64 {
    match tok.trim_start_matches('-') {
        "nan" | "NaN" => f64::NAN,
        _ => tok.parse().unwrap_or_else(|_| panic!("number `{tok}`")),
    }
}

struct Built {
    c: Option<PathBuf>,
    rust: PathBuf,
}

fn build(dir: &Path, run: &RunModels, row: &str, model_only: bool, cc: Option<&str>) -> Built {
    let sel = run.select(None, Some(row)).expect("select");
    let d = dir.join(row);
    std::fs::create_dir_all(&d).expect("dir");
    let mut built = Built {
        c: None,
        rust: d.join("rust-prog"),
    };
    for lang in [Lang::C, Lang::Rust] {
        let out = export(
            run,
            &sel,
            &ExportOptions {
                lang,
                model_only,
                ..Default::default()
            },
        )
        .expect("export");
        match lang {
            Lang::C => {
                let Some(cc) = cc else { continue };
                std::fs::write(d.join("model.c"), &out.source).expect("write");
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
                    &format!("{cc} -c {row}/model.c"),
                );
                // Nothing from libm (the kernel's exp is written out), nothing else undefined
                // but memcpy (which -O2 inlines).
                if let Ok(nm) = Command::new("nm")
                    .args(["-u", "model.o"])
                    .current_dir(&d)
                    .output()
                {
                    let syms = String::from_utf8_lossy(&nm.stdout);
                    for s in syms.split_whitespace().filter(|s| *s != "U") {
                        assert!(s == "memcpy", "{row}: model.o needs `{s}`: {syms}");
                    }
                }
                std::fs::write(
                    d.join("main.c"),
                    driftfuse_export::c_driver(&out.ident, !model_only),
                )
                .expect("write");
                check(
                    Command::new(cc)
                        .args(flags)
                        .args(["main.c", "-o", "c-prog", "-lm"])
                        .current_dir(&d),
                    &format!("{cc} {row}/main.c"),
                );
                built.c = Some(d.join("c-prog"));
            }
            Lang::Rust => {
                std::fs::write(d.join("model.rs"), &out.source).expect("write");
                std::fs::write(
                    d.join("main.rs"),
                    driftfuse_export::rust_driver(!model_only),
                )
                .expect("write");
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
                    &format!("rustc {row}/main.rs"),
                );
            }
            other => panic!("no compile check for {other:?}"),
        }
    }
    built
}

/// The aligned grid as input lines (every grid position from the first row; holes all-NaN),
/// in the signal order of the export.
fn grid_lines(a: &Aligned, signals: &[String]) -> (String, Vec<i64>) {
    let t: Vec<i64> = a
        .frame
        .column("t_ns")
        .expect("t")
        .i64()
        .expect("i64")
        .into_no_null_iter()
        .collect();
    let cols: Vec<Vec<f64>> = signals
        .iter()
        .map(|s| {
            a.frame
                .column(s)
                .expect("signal")
                .f64()
                .expect("f64")
                .into_no_null_iter()
                .collect()
        })
        .collect();
    let p = a.period.as_ns();
    let mut lines = String::new();
    let mut grid_t = Vec::new();
    let mut row = 0;
    let mut tk = t[0];
    while tk <= *t.last().expect("rows") {
        let vals: Vec<String> = if t[row] == tk {
            let v = cols.iter().map(|c| format!("{:e}", c[row])).collect();
            row += 1;
            v
        } else {
            vec!["nan".to_string(); signals.len()]
        };
        lines.push_str(&vals.join(" "));
        lines.push('\n');
        grid_t.push(tk);
        tk += p;
    }
    (lines, grid_t)
}

#[test]
fn exported_c_and_rust_reproduce_driftfuse_bit_for_bit() {
    let a = aligned();
    assert!(a.gap_report.dropped_gap > 0, "the test needs holes");
    let rows = models(&a);
    let tmp = tempfile::tempdir().expect("tmp");
    let root = tmp.path().to_path_buf();
    if std::env::var_os("DRIFTFUSE_EXPORT_KEEP").is_some() {
        eprintln!("keeping the build folder {}", root.display());
        std::mem::forget(tmp);
    }
    let text = run_file(&rows);
    let path = root.join("model.json");
    std::fs::write(&path, &text).expect("write");
    let run = RunModels::load(&path).expect("load");
    let cc = c_compiler();
    if cc.is_none() {
        eprintln!("SKIPPED the C half: no C compiler (cc, gcc, clang; or set CC)");
    }
    for (name, _, feats, model) in &rows {
        let built = build(&root, &run, name, false, cc.as_deref());
        // 1. predict on recorded feature rows.
        let (x, t) = features(&a, feats);
        assert!(x.nrows() > 200, "{name}: {} rows", x.nrows());
        let want = model.predict(x.view()).expect("predict");
        gate_moves_some_rows(model, &x, name);
        let mut progs = vec![("rust", built.rust.clone())];
        if let Some(c) = &built.c {
            progs.push(("c", c.clone()));
        }
        programs_predict_the_rows(&progs, &x, &want, name);
        // 2. stream the raw grid through the state machine.
        let stream = Streamed {
            run: &run,
            a: &a,
            t: &t,
            x: &x,
            want: &want,
        };
        stream.check(&progs, feats, name);
    }
    // --model-only builds without the state machine, too.
    build(&root, &run, "fused", true, cc.as_deref());
}

/// A gated fusion's row weights move on some rows and not on others, so the test sees both
/// branches of the gate.
fn gate_moves_some_rows(model: &FittedModel, x: &ndarray::Array2<f64>, name: &str) {
    if let FittedModel::Fusion(f) = model {
        if f.gate().is_some() {
            // The test must see rows where the gate moves weight, and rows where it does not.
            let rw = f.row_weights(x.view()).expect("row weights");
            let moved = rw
                .outer_iter()
                .filter(|r| (r[0] - 1.0 / 3.0).abs() > 1e-9)
                .count();
            assert!(
                moved > 10 && moved < x.nrows(),
                "{name}: {moved} rows gated"
            );
        }
    }
}

/// Each program predicts the recorded feature rows `x` as driftfuse does (`want`), bit for bit.
fn programs_predict_the_rows(
    progs: &[(&str, PathBuf)],
    x: &ndarray::Array2<f64>,
    want: &ndarray::Array1<f64>,
    name: &str,
) {
    let input: String = x
        .outer_iter()
        .map(|r| {
            let v: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
            v.join(" ") + "\n"
        })
        .collect();
    for (lang, prog) in progs {
        let got: Vec<f64> = run_with_input(prog, &[], &input)
            .lines()
            .map(parse)
            .collect();
        assert_eq!(got.len(), want.len(), "{name} {lang}");
        for (k, (g, w)) in got.iter().zip(want.iter()).enumerate() {
            assert_eq!(
                g.to_bits(),
                w.to_bits(),
                "{name} {lang} row {k}: {g:e} vs {w:e}"
            );
        }
    }
}

/// One row's recorded features and predictions beside the raw grid they came from.
struct Streamed<'a> {
    run: &'a RunModels,
    a: &'a Aligned,
    t: &'a [i64],
    x: &'a ndarray::Array2<f64>,
    want: &'a ndarray::Array1<f64>,
}

impl Streamed<'_> {
    /// The raw grid streamed through each program's state machine gives, bin by bin, the
    /// recorded features and prediction where driftfuse has a row and `undef` elsewhere.
    fn check(&self, progs: &[(&str, PathBuf)], feats: &[String], name: &str) {
        let Streamed { run, a, t, x, want } = *self;
        let sel = run.select(None, Some(name)).expect("select");
        let dag = export(run, &sel, &ExportOptions::default())
            .expect("export")
            .features
            .expect("features");
        let (lines, grid_t) = grid_lines(a, &dag.signals);
        let defined: BTreeMap<i64, usize> = t.iter().enumerate().map(|(i, &tk)| (tk, i)).collect();
        for (lang, prog) in progs {
            let out = run_with_input(prog, &["stream"], &lines);
            let out: Vec<&str> = out.lines().collect();
            assert_eq!(out.len(), grid_t.len(), "{name} {lang}");
            let mut n_def = 0;
            for (line, tk) in out.iter().zip(&grid_t) {
                match defined.get(tk) {
                    None => assert_eq!(*line, "undef", "{name} {lang} at t = {tk}"),
                    Some(&i) => {
                        n_def += 1;
                        let (f, p) = line.split_once(" | ").unwrap_or_else(|| {
                            panic!("{name} {lang} at t = {tk}: `{line}`, expected features")
                        });
                        let f: Vec<f64> = f.split_whitespace().map(parse).collect();
                        for (j, v) in f.iter().enumerate() {
                            assert_eq!(
                                v.to_bits(),
                                x[[i, j]].to_bits(),
                                "{name} {lang} t = {tk} feature {}: {v:e} vs {:e}",
                                feats[j],
                                x[[i, j]]
                            );
                        }
                        assert_eq!(
                            parse(p).to_bits(),
                            want[i].to_bits(),
                            "{name} {lang} t = {tk}"
                        );
                    }
                }
            }
            assert_eq!(n_def, t.len(), "{name} {lang}");
            eprintln!(
                "{name} ({lang}): {} feature rows predicted, {} grid bins streamed, {n_def} defined: bit-identical",
                want.len(),
                grid_t.len()
            );
        }
    }
}

/// The features the bit-for-bit test above exports hold every kind of graph node the emitters
/// accept (all but a non-integral power, which export refuses), so that test walks each kind
/// through both emitters. Matched without a wildcard: a new node kind does not compile here.
#[test]
fn the_exported_features_hold_every_node_kind() {
    use driftfuse_features::expr::BinOp;
    use driftfuse_features::GraphNode;
    let kind = |n: &GraphNode| match n {
        GraphNode::Const(_) => "const",
        GraphNode::Signal(_) => "signal",
        GraphNode::Neg(_) => "neg",
        GraphNode::Bin(BinOp::Add, ..) => "add",
        GraphNode::Bin(BinOp::Sub, ..) => "sub",
        GraphNode::Bin(BinOp::Mul, ..) => "mul",
        GraphNode::Bin(BinOp::Div, ..) => "div",
        GraphNode::Powi(_, p) if *p < 0 => "powi_negative",
        GraphNode::Powi(..) => "powi",
        GraphNode::Powf(..) => "powf",
        GraphNode::Mean(_) => "mean",
        GraphNode::Lag { .. } => "lag",
        GraphNode::FromStart(_) => "from_start",
        GraphNode::Slope { .. } => "slope",
    };
    let define: BTreeMap<String, String> = DEFINE
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let o = options();
    let dag = driftfuse_export::lower_features(
        &strings(FEATURES),
        &define,
        o.slope,
        o.min_window_fraction,
        aligned().period,
    )
    .expect("lower");
    let kinds: std::collections::BTreeSet<&str> = dag.nodes.iter().map(kind).collect();
    assert_eq!(
        kinds.into_iter().collect::<Vec<_>>(),
        [
            "add",
            "const",
            "div",
            "from_start",
            "lag",
            "mean",
            "mul",
            "neg",
            "powi",
            "powi_negative",
            "signal",
            "slope",
            "sub"
        ]
    );
}
