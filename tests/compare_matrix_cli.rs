//! `driftfuse compare --pipelines ... --datasets ...` end to end on short simulated runs: the
//! matrix runs, a rerun computes nothing, a changed pipeline recomputes only its cells, a
//! serial run gives the same bytes as parallel ones, and a plan's job list run by `xargs -P 2`
//! gathers into the same compare.json as the in-process matrix.

mod common;
use common::{driftfuse, SPEC};
use std::path::Path;

/// Two strategies' pipeline: an LS baseline, an SVR and their fusion; in-sample rows too
/// (which never enter a comparison).
const FULL: &str = r#"name = "full"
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
cv = { folds = 3, guard = "20min" }
[evaluation]
bootstrap = { replicates = 20, block = "20min", seed = 7 }
protocols = [
  { kind = "in_sample", datasets = ["train"] },
  { kind = "cross_dataset", train = ["train"], test = ["rerun"] },
]
"#;

/// A one-model pipeline whose held-out dataset has another name (`other`).
const SMALL: &str = r#"name = "small"
[datasets.train]
sim = "short.toml"
seed = 1
[datasets.other]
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
[grid]
fit = "60s"
evaluation = "10s"
[define]
T = "mean(T_a, T_b)"
[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T", "d/dt(T)@10min"]
terms = ["1", "T", "d/dt(T)@10min"]
[evaluation]
bootstrap = { replicates = 20, block = "20min", seed = 7 }
protocols = [
  { kind = "cross_dataset", train = ["train"], test = ["other"] },
  { kind = "chronological", dataset = "train", train_fraction = 0.5 },
]
"#;

fn ok(out: &std::process::Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        out.status.success(),
        "{err}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    err
}

fn matrix_args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "compare",
        "--pipelines",
        "full.toml",
        "small.toml",
        "--datasets",
        "d5=short.toml@5",
        "d6=short.toml@6",
    ];
    v.extend_from_slice(extra);
    v
}

/// Every file of a cell folder except manifest.json (which holds timings and paths).
fn cell_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("cell dir")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n != "manifest.json")
        .map(|n| {
            let b = std::fs::read(dir.join(&n)).expect("read");
            (n, b)
        })
        .collect();
    v.sort();
    v
}

#[test]
fn the_matrix_runs_caches_plans_and_gathers_the_same_answer() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path();
    std::fs::write(dir.join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.join("full.toml"), FULL).expect("full");
    std::fs::write(dir.join("small.toml"), SMALL).expect("small");

    serial_run_ranks_every_strategy_on_both_datasets(dir);

    // A rerun computes nothing and gives the same bytes.
    let err = ok(&driftfuse(
        &matrix_args(&["--cache", "c", "-j", "2", "--out", "o2"]),
        dir,
    ));
    assert!(
        err.contains("cells: 4 (4 cache hits, 0 computed, 0 failed)"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(dir.join("o1/compare.json")).expect("1"),
        std::fs::read(dir.join("o2/compare.json")).expect("2")
    );

    let jobs = plan_has_one_job_per_cell(dir);
    gather_names_missing_cells_and_matches_the_serial_run(dir, &jobs);

    // A changed pipeline recomputes only its own cells (two at a time).
    std::fs::write(
        dir.join("small.toml"),
        SMALL.replace("train_fraction = 0.5", "train_fraction = 0.6"),
    )
    .expect("edit");
    let err = ok(&driftfuse(
        &matrix_args(&["--cache", "c", "-j", "2", "--out", "o3"]),
        dir,
    ));
    assert!(
        err.contains("cells: 4 (2 cache hits, 2 computed, 0 failed)"),
        "{err}"
    );
}

/// Serial, in-process: four cells computed; held-out columns only; every strategy ranked on
/// both datasets; the csv, svg and html beside the json.
fn serial_run_ranks_every_strategy_on_both_datasets(dir: &Path) {
    let err = ok(&driftfuse(
        &matrix_args(&["--cache", "c", "-j", "1", "--out", "o1"]),
        dir,
    ));
    assert!(
        err.contains("cells: 4 (0 cache hits, 4 computed, 0 failed)"),
        "{err}"
    );
    let md = std::fs::read_to_string(dir.join("o1/compare.md")).expect("md");
    assert!(
        md.contains("cross_dataset:d5@") && md.contains("cross_dataset:d6@"),
        "{md}"
    );
    assert!(
        !md.contains("in_sample") && !md.contains("chronological"),
        "held-out columns only: {md}"
    );
    let c1: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("o1/compare.json")).expect("json"))
            .expect("json");
    assert_eq!(
        c1["datasets"].as_array().map(Vec::len),
        Some(2),
        "{}",
        c1["datasets"]
    );
    // raw, oracle, full/eq1, full/optical, full/fused, small/eq1: each ranked on both datasets.
    let summary = c1["summary"].as_array().expect("summary");
    assert_eq!(summary.len(), 6, "{summary:?}");
    assert!(summary.iter().all(|s| s["datasets"] == 2), "{summary:?}");
    for f in ["compare.csv", "compare.svg", "compare.html"] {
        assert!(dir.join("o1").join(f).is_file(), "{f}");
    }
}

/// The plan: one job per cell, ready files for Slurm (bash -n clean, one array task a cell)
/// and Kubernetes (an Indexed Job of as many completions); returns jobs.jsonl.
fn plan_has_one_job_per_cell(dir: &Path) -> String {
    ok(&driftfuse(&matrix_args(&["--plan", "plan"]), dir));
    let jobs = std::fs::read_to_string(dir.join("plan/jobs.jsonl")).expect("jobs");
    assert_eq!(jobs.lines().count(), 4);
    for line in jobs.lines() {
        let j: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        assert_eq!(j["argv"][1], "run");
        assert!(j["out"].as_str().is_some_and(|o| o.contains("/cells/")));
    }
    let bash = std::process::Command::new("bash")
        .args(["-n", "slurm.sh"])
        .current_dir(dir.join("plan"))
        .output()
        .expect("bash");
    assert!(
        bash.status.success(),
        "{}",
        String::from_utf8_lossy(&bash.stderr)
    );
    let slurm = std::fs::read_to_string(dir.join("plan/slurm.sh")).expect("slurm");
    assert!(slurm.contains("#SBATCH --array=0-3"), "{slurm}");
    let yaml_check = std::process::Command::new("python3")
        .args([
            "-c",
            "import sys, yaml\nd = yaml.safe_load(open(sys.argv[1]))\ns = d['spec']\nassert d['kind'] == 'Job' and s['completionMode'] == 'Indexed', d\nprint(s['completions'])",
            "plan/k8s-indexed-job.yaml",
        ])
        .current_dir(dir)
        .output();
    match yaml_check {
        Ok(o) if o.status.success() => {
            assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "4")
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named") => {
            eprintln!("skipped the YAML check: python3 has no yaml module")
        }
        Ok(o) => panic!("k8s manifest: {}", String::from_utf8_lossy(&o.stderr)),
        Err(e) => eprintln!("skipped the YAML check: no python3 ({e})"),
    }
    jobs
}

/// Gathering names every missing cell, then after one job the three others; after every job
/// by a local process runner (two at a time) the gathered answer is the in-process one, and
/// every cell's files are the serial run's bytes.
fn gather_names_missing_cells_and_matches_the_serial_run(dir: &Path, jobs: &str) {
    let g = driftfuse(&["compare", "--gather", "plan", "--out", "g0"], dir);
    assert!(!g.status.success());
    assert!(String::from_utf8_lossy(&g.stderr).contains("missing"));

    // One job alone, then gather: three cells named missing.
    let first = jobs.lines().next().expect("a job");
    let exe_dir = Path::new(env!("CARGO_BIN_EXE_driftfuse"))
        .parent()
        .expect("bin dir")
        .to_path_buf();
    let path = format!(
        "{}:{}",
        exe_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let cmd: serde_json::Value = serde_json::from_str(first).expect("job");
    let one = std::process::Command::new("sh")
        .args(["-c", cmd["command"].as_str().expect("command")])
        .env("PATH", &path)
        .current_dir("/")
        .output()
        .expect("sh");
    ok(&one);
    let g = driftfuse(&["compare", "--gather", "plan", "--out", "g1"], dir);
    let err = ok(&g);
    assert_eq!(err.matches("missing: ").count(), 3, "{err}");
    let partial = std::fs::read_to_string(dir.join("g1/compare.md")).expect("md");
    assert!(partial.contains("## Missing cells"), "{partial}");

    // Every job by a local process runner, two at a time; then the gathered answer is the
    // in-process one, and every cell's files are the serial run's bytes.
    let xargs = std::process::Command::new("sh")
        .args([
            "-c",
            "tr '\\n' '\\0' < plan/jobs.txt | xargs -0 -n 1 -P 2 sh -c",
        ])
        .env("PATH", &path)
        .current_dir(dir)
        .output()
        .expect("xargs");
    ok(&xargs);
    ok(&driftfuse(
        &["compare", "--gather", "plan", "--out", "g2"],
        dir,
    ));
    assert_eq!(
        std::fs::read(dir.join("g2/compare.json")).expect("gathered"),
        std::fs::read(dir.join("o1/compare.json")).expect("in-process"),
        "the gathered compare.json must equal the in-process one"
    );
    for line in std::fs::read_to_string(dir.join("plan/keys.txt"))
        .expect("keys")
        .lines()
    {
        let serial = cell_files(&dir.join("c/cells").join(line));
        let parallel = cell_files(&dir.join("plan/cells").join(line));
        assert!(serial.len() >= 5, "{serial:?}");
        assert!(
            serial == parallel,
            "cell {line}: a serial run and two parallel jobs must write the same bytes"
        );
    }
}

#[test]
fn matrix_arguments_are_checked_before_anything_runs() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path();
    std::fs::write(dir.join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.join("small.toml"), SMALL).expect("small");
    let only_chrono = SMALL.replace(
        "  { kind = \"cross_dataset\", train = [\"train\"], test = [\"other\"] },\n",
        "",
    );
    std::fs::write(dir.join("chrono.toml"), only_chrono).expect("chrono");
    for (args, want) in [
        (
            vec![
                "compare",
                "--pipelines",
                "chrono.toml",
                "--datasets",
                "x=short.toml",
            ],
            "has no held-out dataset",
        ),
        (
            vec![
                "compare",
                "--pipelines",
                "small.toml",
                "--datasets",
                "x=short.toml@z",
            ],
            "not an integer",
        ),
        (
            vec![
                "compare",
                "--pipelines",
                "small.toml",
                "--datasets",
                "x=a.mcap",
                "x=b.mcap",
            ],
            "given twice",
        ),
        (
            vec![
                "compare",
                "--pipelines",
                "small.toml",
                "--datasets",
                "x=missing.mcap",
            ],
            "missing.mcap",
        ),
        (
            vec!["compare", "--gather", "nowhere"],
            "driftfuse compare --plan",
        ),
    ] {
        let out = driftfuse(&args, dir);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

#[test]
fn a_failed_cell_fails_alone_and_is_named() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path();
    std::fs::write(dir.join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.join("small.toml"), SMALL).expect("small");
    std::fs::write(dir.join("broken.mcap"), b"not an mcap file").expect("broken");
    let out = driftfuse(
        &[
            "compare",
            "--pipelines",
            "small.toml",
            "--datasets",
            "good=short.toml@5",
            "bad=broken.mcap",
            "--cache",
            "c",
            "--out",
            "o",
        ],
        dir,
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cells: 2 (0 cache hits, 1 computed, 1 failed)"),
        "{err}"
    );
    assert!(err.contains("small × bad"), "{err}");
    let md = std::fs::read_to_string(dir.join("o/compare.md")).expect("written anyway");
    assert!(md.contains("cross_dataset:good@"), "{md}");
    assert!(
        md.contains("## Missing cells") && md.contains("small × bad"),
        "{md}"
    );
}
