//! Fixtures shared by the end-to-end tests of the binary.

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
