//! Malformed pipeline files: each must be refused with a positioned error that names the key
//! and says what to do. Every case is the valid base file with one edit.

use driftfuse_pipeline::{Pipeline, PipelineError};

const BASE: &str = r#"name = "t"

[datasets.a]
sim = "spec.toml"
seed = 1

[datasets.b]
sim = "spec.toml"
seed = 2

[gyro]
topic = "/rlg/gyro"
field = "pulses"

[truth]
topic = "/truth/drift_dph"
field = "data"

[signals]
T_a = { topic = "/a", field = "temperature" }
T_b = { topic = "/b", field = "temperature" }
I = { topic = "/i", field = "data" }

[define]
T = "mean(T_a, T_b)"

[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T", "d/dt(T)@10min"]
terms = ["1", "T", "T^2", "d/dt(T)@10min"]

[models.opt]
role = "submodel"
kind = "svr"
features = ["I", "T"]
c = 10.0

[models.fused]
role = "fusion"
kind = "fusion"
members = ["eq1", "opt"]
rule = "correlation"

[evaluation]
protocols = [
  { kind = "in_sample", datasets = ["a"] },
  { kind = "cross_dataset", train = ["a"], test = ["b"] },
]
"#;

fn load(text: &str) -> Result<Pipeline, PipelineError> {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("spec.toml"), "name = \"x\"\n").expect("spec");
    let file = dir.path().join("p.toml");
    std::fs::write(&file, text).expect("pipeline");
    Pipeline::load(&file).map_err(|e| {
        // Make the message independent of the temp dir.
        let s = e.to_string().replace(&file.display().to_string(), "p.toml");
        PipelineError::Data {
            what: s,
            hint: String::new(),
        }
    })
}

fn err_of(text: &str) -> String {
    match load(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(PipelineError::Data { what, .. }) => what,
        Err(e) => e.to_string(),
    }
}

fn edit(from: &str, to: &str) -> String {
    assert!(BASE.contains(from), "base lacks {from:?}");
    BASE.replacen(from, to, 1)
}

#[test]
fn the_base_file_is_valid() {
    let p = load(BASE).expect("valid");
    assert_eq!(p.models.len(), 3);
    assert_eq!(p.model_order(), ["eq1", "opt", "fused"]);
    let names: Vec<String> = p
        .features_of("fused")
        .iter()
        .map(|f| f.name().to_string())
        .collect();
    assert_eq!(names, ["T", "d/dt(T)@10min", "I"]);
}

/// (edit from, edit to, expected start of the message (location and key), expected part).
#[rustfmt::skip]
const CASES: &[(&str, &str, &str, &str)] = &[
        // 1. unknown top-level key with did-you-mean
        ("name = \"t\"", "name = \"t\"\ndescripton = \"x\"", "p.toml:2:1", "did you mean `description`?"),
        // 2. missing name
        ("name = \"t\"\n", "", "p.toml", "missing field `name`"),
        // 3. wrong type
        ("seed = 1\n", "seed = \"one\"\n", "p.toml:5:8", "invalid type: string \"one\", expected u64"),
        // 4. dataset with both sim and path
        ("sim = \"spec.toml\"\nseed = 1", "sim = \"spec.toml\"\npath = \"x.mcap\"", "p.toml:3:", "both `sim` and `path` given"),
        // 5. dataset with neither
        ("[datasets.b]\nsim = \"spec.toml\"\nseed = 2", "[datasets.b]\nseed = 2", "p.toml:7:", "neither `sim` nor `path` given"),
        // 6. missing spec file
        ("[datasets.b]\nsim = \"spec.toml\"", "[datasets.b]\nsim = \"nope.toml\"", "p.toml:8:1 (key `datasets.b.sim`)", "not found"),
        // 7. unknown key in a dataset
        ("seed = 2", "seed = 2\nsedd = 3", "p.toml:", "did you mean `seed`?"),
        // 8. bad duration
        ("seed = 2", "seed = 2\nduration = \"3 hours\"", "p.toml:", "duration"),
        // 9. path dataset with a seed
        ("[datasets.b]\nsim = \"spec.toml\"", "[datasets.b]\npath = \"b.mcap\"", "p.toml:7:", "`seed`, `duration`, `encoding` and `gyro` apply to simulated datasets only"),
        // 10. negative pulse equivalent
        ("field = \"pulses\"", "field = \"pulses\"\npulse_equivalent_arcsec = -9.0", "p.toml:14:1 (key `gyro.pulse_equivalent_arcsec`)", "must be a positive angle"),
        // 11. both reference rate and latitude
        ("field = \"pulses\"", "field = \"pulses\"\nreference_rate_dph = 7.0\nlatitude_deg = 28.2", "(key `gyro.latitude_deg`)", "both `reference_rate_dph` and `latitude_deg` given"),
        // 12. latitude out of range
        ("field = \"pulses\"", "field = \"pulses\"\nlatitude_deg = 128.2", "(key `gyro.latitude_deg`)", "outside [-90, 90]"),
        // 13. unknown key in gyro
        ("field = \"pulses\"", "field = \"pulses\"\npulse_equivalent = 9.0", "p.toml:14:1", "did you mean `pulse_equivalent_arcsec`?"),
        // 14. reserved signal name
        ("I = { topic", "truth = { topic = \"/x\", field = \"y\" }\nI = { topic", "(key `signals.truth`)", "`truth` is reserved"),
        // 15. definition shadowing a signal
        ("T = \"mean(T_a, T_b)\"", "T = \"mean(T_a, T_b)\"\nI = \"T_a\"", "(key `define.I`)", "both a signal and a definition"),
        // 16. definition reading an unknown signal, did-you-mean
        ("T = \"mean(T_a, T_b)\"", "T = \"mean(T_a, T_c)\"", "(key `define.T`)", "did you mean `T_a`?"),
        // 17. definition cycle
        ("T = \"mean(T_a, T_b)\"", "T = \"mean(T_a, U)\"\nU = \"T + 1\"", "(key `define.T`)", "refers to itself"),
        // 18. feature that does not parse
        ("features = [\"I\", \"T\"]", "features = [\"I\", \"d/dt(T)@\"]", "p.toml:", "d/dt(T)@"),
        // 19. feature reading an unknown signal
        ("features = [\"I\", \"T\"]", "features = [\"I\", \"T_x\"]", "(key `models.opt.features[1]`)", "reads unknown signal `T_x`"),
        // 20. feature reading the truth
        ("features = [\"I\", \"T\"]", "features = [\"I\", \"truth\"]", "(key `models.opt.features[1]`)", "never the gyro output or the true drift"),
        // 21. feature listed twice
        ("features = [\"I\", \"T\"]", "features = [\"I\", \"T\", \"I\"]", "(key `models.opt.features[2]`)", "listed twice"),
        // 22. missing role
        ("role = \"submodel\"\nkind = \"svr\"", "kind = \"svr\"", "(key `models.opt`)", "missing key `role`"),
        // 23. misspelt role
        ("role = \"submodel\"", "role = \"submodle\"", "(key `models.opt.role`)", "did you mean `submodel`?"),
        // 24. unknown kind
        ("kind = \"svr\"", "kind = \"svm\"", "(key `models.opt.kind`)", "unknown variant `svm`"),
        // 25. misspelt model parameter
        ("c = 10.0", "cc = 10.0", "(key `models.opt.cc`)", "did you mean `c`?"),
        // 26. term on an unknown feature
        ("terms = [\"1\", \"T\", \"T^2\", \"d/dt(T)@10min\"]", "terms = [\"1\", \"T\", \"I^2\"]", "(key `models.eq1.terms[2]`)", "terms multiply the model's features"),
        // 27. missing features
        ("features = [\"I\", \"T\"]\n", "", "(key `models.opt`)", "missing key `features`"),
        // 28. unknown fusion member with did-you-mean
        ("members = [\"eq1\", \"opt\"]", "members = [\"eq1\", \"optt\"]", "(key `models.fused.members[1]`)", "did you mean `opt`?"),
        // 29. fusion member twice
        ("members = [\"eq1\", \"opt\"]", "members = [\"eq1\", \"eq1\"]", "(key `models.fused.members[1]`)", "listed twice"),
        // 30. misspelt fusion rule
        ("rule = \"correlation\"", "rule = \"corelation\"", "(key `models.fused.rule`)", "did you mean `correlation`?"),
        // 31. stacking without a stacker
        ("rule = \"correlation\"", "rule = \"stacking\"", "(key `models.fused.rule`)", "needs a `stacker` model"),
        // 32. stacker with another rule
        ("rule = \"correlation\"", "rule = \"equal\"\nstacker = { kind = \"poly_ls\", terms = [\"1\"] }", "(key `models.fused.stacker`)", "only used with rule = \"stacking\""),
        // 33. fusion with the wrong role
        ("role = \"fusion\"", "role = \"submodel\"", "(key `models.fused.role`)", "a fusion has role = \"fusion\""),
        // 34. fusion cycle
        ("members = [\"eq1\", \"opt\"]", "members = [\"eq1\", \"fused\"]", "(key `models.fused.members", "fusion cycle"),
        // 35. too few folds
        ("rule = \"correlation\"", "rule = \"correlation\"\ncv = { folds = 1 }", "(key `models.fused.cv.folds`)", "at least 2 folds"),
        // 36. protocol names an unknown dataset
        ("test = [\"b\"]", "test = [\"c\"]", "(key `evaluation.protocols[1]`)", "unknown dataset `c`"),
        // 37. train and test share a dataset
        ("test = [\"b\"]", "test = [\"a\"]", "(key `evaluation.protocols[1]`)", "both trained and tested on"),
        // 38. unknown protocol kind
        ("{ kind = \"in_sample\"", "{ kind = \"insample\"", "p.toml:", "unknown variant `insample`"),
        // 39. chronological fraction out of range
        ("{ kind = \"in_sample\", datasets = [\"a\"] }", "{ kind = \"chronological\", dataset = \"a\", train_fraction = 1.5 }", "(key `evaluation.protocols[0]`)", "train_fraction must be in (0, 1)"),
        // 40. fit period not a multiple of the evaluation period
        ("[define]", "[grid]\nfit = \"25s\"\nevaluation = \"10s\"\n\n[define]", "(key `grid.fit`)", "not a whole multiple"),
        // 41. coverage out of range
        ("[define]", "[grid]\ncoverage_min_fraction = 0.0\n\n[define]", "(key `grid.coverage_min_fraction`)", "must be in (0, 1]"),
        // 42. unknown rank_by
        ("[evaluation]", "[evaluation]\nrank_by = \"bias\"", "p.toml:", "unknown variant `bias`"),
        // 43. no protocols
        ("protocols = [\n  { kind = \"in_sample\", datasets = [\"a\"] },\n  { kind = \"cross_dataset\", train = [\"a\"], test = [\"b\"] },\n]", "protocols = []", "(key `evaluation.protocols`)", "no protocols"),
        // 45. both a rate unit and a pulse equivalent
        ("field = \"pulses\"", "field = \"pulses\"\nunit = \"rad/s\"\npulse_equivalent_arcsec = 9.0", "(key `gyro.unit`)", "both `unit` (a rate) and `pulse_equivalent_arcsec`"),
        // 46. unknown rate unit
        ("field = \"pulses\"", "field = \"pulses\"\nunit = \"rad/fortnight\"", "p.toml:", "rad/fortnight"),
        // 47. an Imu dataset read as pulses
        ("seed = 2", "seed = 2\ngyro = \"imu\"", "(key `datasets.b.gyro`)", "reads pulse counts"),
        // 48. a rate gyro over pulse datasets
        ("field = \"pulses\"", "field = \"pulses\"\nunit = \"rad/s\"", "(key `gyro.unit`)", "writes pulse counts"),
        // 49. a dataset listed twice in a protocol
        ("test = [\"b\"]", "test = [\"b\", \"b\"]", "(key `evaluation.protocols[1]`)", "lists dataset `b` twice"),
        // 50. a model named like a report row
        ("[models.opt]", "[models.raw]", "(key `models.raw`)", "reserved for a report row"),
        // 51. a dataset name that cannot name a file
        ("[datasets.b]", "[datasets.\"b/c\"]", "p.toml:", "letters, digits"),
        // 52. absurd fold count
        ("rule = \"correlation\"", "rule = \"correlation\"\ncv = { folds = 6148914691236517206 }", "(key `models.fused.cv.folds`)", "at most 1000"),
        // 53. bootstrap block shorter than the evaluation period
        ("[evaluation]", "[evaluation]\nbootstrap = { block = \"100ms\" }", "(key `evaluation.bootstrap.block`)", "shorter than the evaluation period"),
        // 54. stacker term on a non-member
        ("rule = \"correlation\"", "rule = \"stacking\"\nstacker = { kind = \"poly_ls\", terms = [\"1\", \"eq2\"] }", "(key `models.fused.stacker.terms[1]`)", "multiply the member outputs"),
        // 55. a gated stacking fusion
        ("rule = \"correlation\"", "rule = \"stacking\"\nstacker = { kind = \"poly_ls\", terms = [\"1\", \"eq1\"] }\ngate = \"auto\"", "(key `models.fused.gate`)", "cannot be gated"),
        // 56. a gate scale that is no positive number
        ("rule = \"correlation\"", "rule = \"correlation\"\ngate = -0.5", "models.fused", "positive number of training-range widths"),
        // 57. an unknown gate word
        ("rule = \"correlation\"", "rule = \"correlation\"\ngate = \"on\"", "models.fused", "\"off\", \"auto\""),
        // 58. a field pattern without axes
        ("field = \"pulses\"", "field = \"pulses_{axis}\"", "(key `gyro.field`)", "but [gyro] names no axes"),
        // 59. axes without a pattern
        ("field = \"pulses\"", "field = \"pulses\"\naxes = [\"x\"]", "(key `gyro.field`)", "has no {axis} to put them in"),
        // 60. an axis label that cannot name a training set
        ("field = \"pulses\"", "field = \"pulses_{axis}\"\naxes = [\"x\", \"y z\"]", "(key `gyro.axes[1]`)", "must be letters, digits"),
        // 61. an axis named twice
        ("field = \"pulses\"", "field = \"pulses_{axis}\"\naxes = [\"x\", \"x\"]", "(key `gyro.axes[1]`)", "named twice"),
        // 62. an SVR value out of range, refused at load by the models crate's own check
        ("c = 10.0", "c = 0.0", "(key `models.opt.c`)", "c = 0 must be finite and > 0"),
        // 63. a fixed value beside a search
        ("c = 10.0", "c = 10.0\nsearch = { cv = { folds = 3 } }", "(key `models.opt.c`)", "`c` is given beside `search`"),
        // 64. a search value that cannot be searched, at its index
        ("c = 10.0", "search = { gamma = [0.1, -1.0] }", "(key `models.opt.search.gamma[1]`)", "-1 must be finite and > 0"),
        // 65. a search with one fold
        ("c = 10.0", "search = { cv = { folds = 1 } }", "(key `models.opt.search.cv.folds`)", "need at least 2 folds"),
        // 44. TOML syntax error
        ("[signals]", "[signals", "p.toml:19:", "invalid table header"),
];

#[test]
fn malformed_files_give_their_exact_errors() {
    let cases = CASES;
    assert!(cases.len() >= 30);
    let mut failures = Vec::new();
    for (i, (from, to, at, part)) in cases.iter().enumerate() {
        let e = err_of(&edit(from, to));
        if !(e.contains(at) && e.contains(part)) {
            failures.push(format!(
                "case {}: expected `{at}` and `{part}` in\n    {e}",
                i + 1
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
