//! Fixtures shared by the end-to-end tests of the binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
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

/// Where the ArduSub log's gyro z axis and temperature are in one form of it.
pub struct RovLog {
    /// Gyro topic, field and unit.
    pub gyro: (&'static str, &'static str, &'static str),
    /// Temperature topic and field.
    pub temp: (&'static str, &'static str),
}

/// tests/data/real/ardusub_imu.csv (and the MCAP `driftfuse import` writes from it).
pub const ROV_TABLE: RovLog = RovLog {
    gyro: ("/table", "gyro_z_mrad_s", "mrad/s"),
    temp: ("/table", "temp_c"),
};

/// tests/data/rosbag2/ardusub-humble (and its MCAP copy).
pub const ROV_BAG: RovLog = RovLog {
    gyro: ("/imu/data", "angular_velocity.z", "rad/s"),
    temp: ("/imu/temperature", "temperature"),
};

/// A pipeline over `path` (a dataset `rov`), the gyro's z axis, the IMU temperature as the one
/// signal; `dataset` is more of the dataset's section (a table section, `msg_paths`).
pub fn rov_pipeline(path: &Path, log: &RovLog, dataset: &str, extra_models: &str) -> String {
    format!(
        r#"name = "rov"
[datasets.rov]
path = "{}"
{dataset}

[gyro]
topic = "{}"
field = "{}"
unit = "{}"
reference_rate_dph = 0.0

[signals]
T = {{ topic = "{}", field = "{}" }}

[grid]
fit = "10s"
evaluation = "2s"

[models.temp_ls]
role = "baseline"
kind = "poly_ls"
features = ["T"]
terms = ["1", "T"]

[models.temp_svr]
role = "submodel"
kind = "svr"
features = ["T"]
c = 10.0
gamma = 0.5
epsilon = 1.0
solver = "smo"

[models.fused]
role = "fusion"
kind = "fusion"
members = ["temp_ls", "temp_svr"]
rule = "simplex_ls"
cv = {{ folds = 3, guard = "10s" }}
{extra_models}
[evaluation]
bootstrap = {{ replicates = 20, block = "20s", seed = 7 }}
allan = {{ adev_at = ["10s"] }}
protocols = [
  {{ kind = "chronological", dataset = "rov", train_fraction = 0.6 }},
]
"#,
        path.display(),
        log.gyro.0,
        log.gyro.1,
        log.gyro.2,
        log.temp.0,
        log.temp.1
    )
}

/// Writes `text` as `dir/NAME.toml` and runs it into `dir/NAME` (cache `dir/cache`, quiet).
pub fn run_pipeline(dir: &Path, name: &str, text: &str) -> (std::process::Output, PathBuf) {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    let out = dir.join(name);
    let o = driftfuse(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--cache",
            dir.join("cache").to_str().unwrap(),
            "-q",
        ],
        dir,
    );
    (o, out)
}

/// A run directory's report.json.
pub fn report(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap()
}
