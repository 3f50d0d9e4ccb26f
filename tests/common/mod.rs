//! Fixtures shared by the end-to-end tests of the binary.
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// A short simulated chamber run: 4 h from 20 to 60 to -10 degC, the gyro at 10 Hz so the
/// dev-profile tests stay quick.
pub const SPEC: &str = r#"name = "short"
seed = 3
duration = "4h"
[rates]
gyro_hz = 10.0
[[chamber.segment]]
hold = "20min"
[[chamber.segment]]
ramp_to_celsius = 60.0
rate_celsius_per_min = 1.0
[[chamber.segment]]
hold = "40min"
[[chamber.segment]]
ramp_to_celsius = -10.0
rate_celsius_per_min = 1.0
[[chamber.segment]]
hold = "20min"
"#;

/// Runs the built `driftfuse` with `args` in `cwd`.
pub fn driftfuse(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driftfuse"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run driftfuse")
}

/// A one-hour chamber run (gyro at 10 Hz) for tests that need a whole pipeline quickly.
pub const TINY_SPEC: &str = r#"name = "tiny"
seed = 3
duration = "1h"
[rates]
gyro_hz = 10.0
[[chamber.segment]]
hold = "10min"
[[chamber.segment]]
ramp_to_celsius = 40.0
rate_celsius_per_min = 2.0
[[chamber.segment]]
hold = "10min"
[[chamber.segment]]
ramp_to_celsius = 0.0
rate_celsius_per_min = 2.0
[[chamber.segment]]
hold = "10min"
"#;

/// The pipeline of tests/run_cli.rs on [`TINY_SPEC`] (as `tiny.toml`), windows shrunk to match.
pub const TINY_PIPELINE: &str = r#"name = "tiny"
[datasets.train]
sim = "tiny.toml"
seed = 1
[datasets.rerun]
sim = "tiny.toml"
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
features = ["T", "d/dt(T)@5min"]
terms = ["1", "T", "T^2", "d/dt(T)@5min"]

[models.optical]
role = "submodel"
kind = "svr"
features = ["I", "d/dt(I)@5min", "T"]
c = 10.0
gamma = 0.3
solver = "smo"

[models.fused]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "inverse_variance"
cv = { folds = 3, guard = "5min" }

[evaluation]
bootstrap = { replicates = 20, block = "5min", seed = 7 }
protocols = [
  { kind = "in_sample", datasets = ["train"] },
  { kind = "cross_dataset", train = ["train"], test = ["rerun"] },
]
"#;
