//! driftfuse-sim: a mechanically dithered ring-laser gyro (MDRLG) in a thermal chamber, simulated
//! and written as the MCAP log a real rig would record. It is driftfuse's embedded default
//! dataset: no public log of such a test exists.
//!
//! # What it models
//! * **Chamber**: a set-point profile of holds and ramps ([`spec::ChamberSpec`]); the air follows
//!   it through a lag plus a Gauss–Markov control error.
//! * **Heat flow**: air → case (first-order) → cavity block, a distributed body (a diffusion
//!   chain between its two face mounts, heated by the discharge off-centre) → optical path (the
//!   gain bores inside the block) and dither wheel (its centre). The optical-path temperature
//!   drives the bias and is not observed (only on `/truth/...`); the surface thermometers see it
//!   through diffusion, which no finite set of derivatives inverts.
//! * **Thermometers**: three (cavity A, cavity B, housing), each with its own lag, offset, noise
//!   and resolution: they lag the drift driver (the paper's §3 point 1).
//! * **Photodiode**: a nonlinear function of the optical-path temperature, of the PZT
//!   displacement under path-length control (with mode hops) and of the mirrors' misalignment;
//!   no lag, so it tracks the drift driver (point 2). Mirror tilt (bent by the block's internal
//!   gradient, plus mount creep no thermometer sees) also moves the bias through backscatter.
//! * **Dither frequency**: falls with wheel temperature; its drive jitter scales with f/Q and Q
//!   falls as the wheel warms, so the scatter grows when hot (point 3).
//! * **Drift**: offset, T, T², dT/dt, internal gradient, hysteresis, PZT, mode-hop, dither-jitter
//!   and backscatter (mirror-tilt) terms
//!   ([`spec::DriftSpec`] documents each form and its physics).
//! * **Gyro**: input = reference (Earth) rate + drift + five-term noise ([`spec::NoiseSpec`]),
//!   integrated to an angle and read by a pulse counter at a pulse equivalent, so quantization is
//!   real and the count never strays a whole pulse from the true angle.
//! * **Units**: `unit.seed` perturbs the physical coefficients: another gyro of the same type.
//!
//! # Topics (JSON + jsonschema by default, `cdr` + ros2msg on request)
//! | topic | JSON fields | ROS 2 type (cdr) | default rate |
//! | --- | --- | --- | --- |
//! | `/rlg/gyro` | `pulses` (i64, counts in the interval), `interval_ns` (u64) | `driftfuse_msgs/msg/GyroPulses` | 100 Hz |
//! | `/rlg/imu` (instead of `/rlg/gyro` with [`GyroFormat::Imu`]) | `sensor_msgs/msg/Imu` fields; `angular_velocity.z` in rad/s | `sensor_msgs/msg/Imu` | 100 Hz |
//! | `/rlg/temperature/cavity_a`, `/rlg/temperature/cavity_b`, `/rlg/temperature/housing` | `temperature` (°C), `variance` (°C²) | `sensor_msgs/msg/Temperature` | 1 Hz |
//! | `/rlg/photodiode` | `data` (V) | `std_msgs/msg/Float64` | 10 Hz |
//! | `/rlg/dither` | `data` (Hz) | `std_msgs/msg/Float64` | 1 Hz |
//! | `/truth/drift_dph` | `data` (°/h) | `std_msgs/msg/Float64` | 10 Hz |
//! | `/truth/optical_path_celsius` | `temperature` (°C), `variance` (0) | `sensor_msgs/msg/Temperature` | 10 Hz |
//!
//! A gyro message stamped `t` covers `(t − interval_ns, t]`; its rate in °/h is
//! `pulses · pulse_equivalent_arcsec / (interval_ns · 1e-9)` (1 °/h = 1 arcsec/s). The metadata
//! record `driftfuse.sim` carries the full spec (TOML), the seeds, `pulse_equivalent_arcsec`,
//! `pulse_equivalent_deg` and `reference_rate_dph` (the Earth-rate component the pipeline
//! subtracts: `15.041067 · (cos φ cos e cos a + sin φ sin e)` °/h for latitude φ, axis azimuth a
//! and elevation e).
//!
//! With [`SimOptions::gyro_format`] = [`GyroFormat::Imu`] the gyro is written as
//! `sensor_msgs/msg/Imu` on `/rlg/imu` instead: `angular_velocity.z` in rad/s =
//! `pulses · pulse_equivalent_rad / (interval_ns · 1e-9)`, the same counts (same seed, same noise,
//! same quantization) as a rate, so both forms resample to the same bin rates. The metadata record
//! then adds `gyro_format = imu`, `gyro_field = angular_velocity.z`, `gyro_unit = rad/s` and
//! `gyro_interval_ns`, and `gyro_topic` is `/rlg/imu`; without `gyro_format` (the default, whose
//! bytes are unchanged) the gyro is pulses in field `pulses` of `gyro_topic`.
//!
//! # Example
//! ```
//! use driftfuse_sim::{simulate_in_memory, DatasetSpec};
//! let spec = DatasetSpec::paper_default();
//! let (rec, run) = simulate_in_memory(&spec, 1, Some(60.0), false).unwrap();
//! assert_eq!(run.gyro_samples, 6000);
//! // Raw rate minus reference and true drift leaves only the stochastic noise.
//! let resid = rec.oracle_residual_dph(&spec);
//! let mean = resid.iter().sum::<f64>() / resid.len() as f64;
//! assert!(mean.abs() < 0.5, "mean residual {mean} deg/h");
//! ```
//!
//! # Design decisions
//! * The model core ([`run_model`]) is pure and emits samples to a [`SampleSink`]; MCAP writing
//!   is one sink ([`simulate`]) and [`MemoryRecorder`] another, so tests check physics without I/O.
//! * Own PRNG (xoshiro256++, Box–Muller) and `libm` transcendentals: the same spec and seed give
//!   the same bytes on every platform. Independent streams for gyro noise, counter reads, physics
//!   and sensor noise, so changing one sensor's rate leaves the gyro noise unchanged.
//! * JSON bodies are written by hand (itoa / ryu) into a reused buffer: a 24 h run has 8.6 M gyro
//!   messages.
#![deny(missing_docs)]

mod chamber;
mod error;
mod model;
mod output;
mod rng;
pub mod spec;
mod thermal;

use std::collections::BTreeMap;
use std::path::Path;

use driftfuse_core::simmeta::keys;

pub use error::SimError;
pub use model::{
    reference_rate_dph, run_model, GyroSample, MemoryRecorder, RunSummary, SampleSink, Thermometer,
    TruthSample, EARTH_RATE_DPH,
};
pub use output::{schemas, topics, Encoding, GyroFormat};
pub use spec::{DatasetSpec, DEFAULT_SPEC_TOML};

/// Options of one simulation run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimOptions {
    /// Duration override, s, at most [`spec::MAX_DURATION_S`] and at least one gyro period (else
    /// the spec's `duration`, else the chamber profile's length, else 1 h without segments).
    pub duration_s: Option<f64>,
    /// Message encoding.
    pub encoding: Encoding,
    /// How the gyro is written: pulse counts on `/rlg/gyro` (default) or `sensor_msgs/msg/Imu`
    /// in rad/s on `/rlg/imu`. The default writes the same bytes as before the option existed.
    pub gyro_format: GyroFormat,
}

/// What [`simulate`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSummary {
    /// The model run.
    pub run: RunSummary,
    /// Messages in the file.
    pub messages: u64,
}

/// The embedded default spec's TOML text (`pipelines/datasets/paper-default.toml`).
pub fn default_spec_toml() -> &'static str {
    DEFAULT_SPEC_TOML
}

/// The expected quantization coefficient Q of the pulse readout, rad: `q / √6` (see
/// [`spec::NoiseSpec`]).
pub fn quantization_q_rad(spec: &DatasetSpec) -> f64 {
    spec.noise.pulse_equivalent_arcsec / 3600.0 * core::f64::consts::PI / 180.0 / libm::sqrt(6.0)
}

/// The `driftfuse.sim` metadata record's entries for a run (`driftfuse_core::simmeta` reads
/// them back).
pub fn metadata_entries(
    spec: &DatasetSpec,
    seed: u64,
    options: &SimOptions,
    duration_s: f64,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put(
        "simulator",
        format!("driftfuse-sim {}", env!("CARGO_PKG_VERSION")),
    );
    put("dataset", spec.name.clone());
    put(keys::SPEC_TOML, spec.to_toml_string());
    put("seed", seed.to_string());
    put("unit_seed", spec.unit.seed.to_string());
    put("encoding", options.encoding.as_str().to_string());
    put("duration_s", fmt_f64(duration_s));
    put(
        "reference_rate_dph",
        fmt_f64(reference_rate_dph(&spec.site)),
    );
    put(
        "reference_rate_formula",
        "15.041067 * (cos(lat) cos(elev) cos(azim) + sin(lat) sin(elev)) deg/h".into(),
    );
    put("latitude_deg", fmt_f64(spec.site.latitude_deg));
    put("axis_azimuth_deg", fmt_f64(spec.site.axis_azimuth_deg));
    put("axis_elevation_deg", fmt_f64(spec.site.axis_elevation_deg));
    put(
        keys::PULSE_EQUIVALENT_ARCSEC,
        fmt_f64(spec.noise.pulse_equivalent_arcsec),
    );
    put(
        "pulse_equivalent_deg",
        fmt_f64(spec.noise.pulse_equivalent_arcsec / 3600.0),
    );
    put(keys::GYRO_TOPIC, options.gyro_format.topic().into());
    put(keys::GYRO_RATE_HZ, fmt_f64(spec.rates.gyro_hz));
    match options.gyro_format {
        // Unchanged keys: the default file keeps its bytes.
        GyroFormat::Pulses => put(
            "gyro_rate_formula",
            "rate_dph = pulses * pulse_equivalent_arcsec / (interval_ns * 1e-9)".into(),
        ),
        GyroFormat::Imu => {
            put("gyro_format", GyroFormat::Imu.as_str().into());
            put(keys::GYRO_FIELD, GyroFormat::Imu.field().into());
            put(keys::GYRO_UNIT, GyroFormat::Imu.unit().into());
            put(
                "gyro_interval_ns",
                spec::period_ns(spec.rates.gyro_hz).to_string(),
            );
            put(
                "gyro_rate_formula",
                "angular_velocity.z [rad/s] = pulses * pulse_equivalent_rad / (interval_ns * 1e-9) \
                 over the interval (stamp - gyro_interval_ns, stamp]; rate_dph = angular_velocity.z \
                 * 180/pi * 3600"
                    .into(),
            );
        }
    }
    put("truth_drift_topic", topics::TRUTH_DRIFT.into());
    put("expected_q_urad", fmt_f64(quantization_q_rad(spec) * 1e6));
    m
}

fn fmt_f64(v: f64) -> String {
    let mut b = ryu::Buffer::new();
    b.format(v).to_string()
}

/// Simulates `spec` with noise seed `seed` and writes the MCAP to `out` (atomically: a temp file
/// renamed on success). `progress` gets the completed fraction in [0, 1].
pub fn simulate(
    spec: &DatasetSpec,
    seed: u64,
    options: &SimOptions,
    out: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<SimSummary, SimError> {
    spec.validate()?;
    let mut sink = output::McapSink::create(
        out,
        options.encoding,
        options.gyro_format,
        spec.noise.pulse_equivalent_arcsec,
    )?;
    let run = run_model(spec, seed, options.duration_s, &mut sink, progress)?;
    sink.write_metadata(&metadata_entries(spec, seed, options, run.duration_s))?;
    let messages = sink.finish()?;
    Ok(SimSummary { run, messages })
}

/// The file name a cached dataset gets in a cache folder: `<name>-<hash>.mcap`, the hash
/// (FNV-1a 64) covering the simulator version, the full spec, the seed, duration, encoding and a
/// non-default gyro format, so a changed spec never reuses a stale file (and the default's name is
/// the one it had before the gyro format existed).
pub fn cached_file_name(spec: &DatasetSpec, seed: u64, options: &SimOptions) -> String {
    let mut key = format!(
        "{}\n{}\n{seed}\n{:?}\n{}",
        env!("CARGO_PKG_VERSION"),
        spec.to_toml_string(),
        options.duration_s,
        options.encoding.as_str()
    );
    if options.gyro_format != GyroFormat::Pulses {
        key.push_str("\ngyro=");
        key.push_str(options.gyro_format.as_str());
    }
    let h = driftfuse_core::cache::key_hash(key.as_bytes());
    let safe = driftfuse_core::cache::file_name_part(&spec.name);
    format!("{safe}-{h:016x}.mcap")
}

/// Returns the dataset's file in `cache_dir`, simulating it first when it is missing (the
/// pipeline uses this to make the default dataset on a fresh machine). Creates `cache_dir`.
pub fn ensure_cached(
    cache_dir: &Path,
    spec: &DatasetSpec,
    seed: u64,
    options: &SimOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<std::path::PathBuf, SimError> {
    let path = cache_dir.join(cached_file_name(spec, seed, options));
    if path.is_file() {
        return Ok(path);
    }
    std::fs::create_dir_all(cache_dir).map_err(|source| SimError::CacheDir {
        path: cache_dir.to_path_buf(),
        source,
    })?;
    simulate(spec, seed, options, &path, progress)?;
    Ok(path)
}

/// Simulates into memory (no file).
pub fn simulate_in_memory(
    spec: &DatasetSpec,
    seed: u64,
    duration_s: Option<f64>,
    keep_gyro: bool,
) -> Result<(MemoryRecorder, RunSummary), SimError> {
    let mut rec = MemoryRecorder {
        keep_gyro,
        ..MemoryRecorder::default()
    };
    let run = run_model(spec, seed, duration_s, &mut rec, &mut |_| {})?;
    Ok((rec, run))
}
