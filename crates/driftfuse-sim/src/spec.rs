//! The dataset spec: every physical parameter of a simulated test, as read from TOML.
//!
//! Every table and every field has a default, so an empty file is a valid spec (the paper-like
//! default rig with a 20 °C hold). Unknown keys are rejected with their line and column.

use serde::{Deserialize, Serialize};

use crate::error::SimError;

/// The paper-like default spec, shipped as `pipelines/datasets/paper-default.toml`.
pub const DEFAULT_SPEC_TOML: &str = include_str!("../../../pipelines/datasets/paper-default.toml");

/// A whole simulated test campaign run: chamber profile, rig physics, sensors and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetSpec {
    /// Dataset name (used in metadata and file names).
    pub name: String,
    /// Free-text description.
    pub description: String,
    /// Noise seed used when the caller gives none (`driftfuse sim` without `--seed`).
    pub seed: u64,
    /// Total duration, e.g. `"12h"`; empty = the chamber profile's length.
    pub duration: String,
    /// Which gyro this is (unit-to-unit variation).
    pub unit: UnitSpec,
    /// Where the rig stands and where its sensitive axis points (sets the reference rate).
    pub site: SiteSpec,
    /// Output sample rates.
    pub rates: RatesSpec,
    /// Thermal chamber set-point profile.
    pub chamber: ChamberSpec,
    /// Heat-flow network inside the gyro.
    pub thermal: ThermalSpec,
    /// The three thermometers.
    pub thermometers: ThermometersSpec,
    /// Path-length control (PZT mirror) and its mode hops.
    pub pzt: PztSpec,
    /// Photodiode (laser intensity) readout.
    pub photodiode: PhotodiodeSpec,
    /// Mechanical dither wheel and its frequency readout.
    pub dither: DitherSpec,
    /// Deterministic (environment-driven) bias drift.
    pub drift: DriftSpec,
    /// Stochastic gyro noise (the five Allan terms) and the pulse readout.
    pub noise: NoiseSpec,
}

impl Default for DatasetSpec {
    fn default() -> Self {
        Self {
            name: "unnamed".into(),
            description: String::new(),
            seed: 1,
            duration: String::new(),
            unit: UnitSpec::default(),
            site: SiteSpec::default(),
            rates: RatesSpec::default(),
            chamber: ChamberSpec::default(),
            thermal: ThermalSpec::default(),
            thermometers: ThermometersSpec::default(),
            pzt: PztSpec::default(),
            photodiode: PhotodiodeSpec::default(),
            dither: DitherSpec::default(),
            drift: DriftSpec::default(),
            noise: NoiseSpec::default(),
        }
    }
}

/// Unit-to-unit variation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnitSpec {
    /// Seed of this unit's coefficient perturbation (a different seed = another gyro of the
    /// same type). Independent of the noise seed.
    pub seed: u64,
    /// Relative 1-σ spread applied to the drift, photodiode and dither coefficients (and half of it
    /// to the thermal time constants); 0 = the spec's values exactly. Dimensionless.
    pub spread: f64,
}

impl Default for UnitSpec {
    fn default() -> Self {
        Self {
            seed: 1,
            spread: 0.15,
        }
    }
}

/// Site and axis: reference rate = Ω_E (cos φ cos e cos a + sin φ sin e), with Ω_E =
/// 15.041067 °/h, φ the latitude, a the axis azimuth from north (towards east) and e its
/// elevation above the horizontal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiteSpec {
    /// Geodetic latitude, degrees north (Changsha, the paper's lab, is 28.2).
    pub latitude_deg: f64,
    /// Sensitive-axis azimuth from north towards east, degrees.
    pub axis_azimuth_deg: f64,
    /// Sensitive-axis elevation above the local horizontal, degrees (90 = pointing up).
    pub axis_elevation_deg: f64,
}

impl Default for SiteSpec {
    fn default() -> Self {
        Self {
            latitude_deg: 28.2,
            axis_azimuth_deg: 0.0,
            axis_elevation_deg: 90.0,
        }
    }
}

/// Sample rates of the logged topics, Hz. Sample `k` of a topic is stamped at
/// `k · round(1e9 / rate)` ns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RatesSpec {
    /// Gyro pulse-count rate, Hz.
    pub gyro_hz: f64,
    /// Thermometer rate, Hz.
    pub thermometer_hz: f64,
    /// Photodiode rate, Hz.
    pub photodiode_hz: f64,
    /// Dither-frequency readout rate, Hz.
    pub dither_hz: f64,
    /// Ground-truth topics rate, Hz.
    pub truth_hz: f64,
    /// Step of the thermal/optical/mechanical model, Hz (the drift is held between steps).
    pub physics_hz: f64,
}

impl Default for RatesSpec {
    fn default() -> Self {
        Self {
            gyro_hz: 100.0,
            thermometer_hz: 1.0,
            photodiode_hz: 10.0,
            dither_hz: 1.0,
            truth_hz: 10.0,
            physics_hz: 10.0,
        }
    }
}

impl RatesSpec {
    /// The gyro rate actually used, Hz: `1e9 / round(1e9 / gyro_hz)` (periods are whole ns).
    pub fn gyro_hz_exact(&self) -> f64 {
        1e9 / crate::model::period_ns(self.gyro_hz) as f64
    }
}

/// Thermal chamber: the air follows the set-point profile through a first-order lag plus a
/// control error (Gauss–Markov).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChamberSpec {
    /// Set point at power-on, °C; every node of the gyro starts here too.
    pub start_celsius: f64,
    /// Time constant of the chamber air following its set point, s.
    pub air_tau_s: f64,
    /// 1-σ control error of the air temperature, °C.
    pub control_noise_celsius: f64,
    /// Correlation time of that control error, s.
    pub control_noise_tau_s: f64,
    /// Profile segments, in order. After the last one the set point holds.
    #[serde(rename = "segment")]
    pub segments: Vec<SegmentSpec>,
}

impl Default for ChamberSpec {
    fn default() -> Self {
        Self {
            start_celsius: 20.0,
            air_tau_s: 120.0,
            control_noise_celsius: 0.05,
            control_noise_tau_s: 60.0,
            segments: Vec::new(),
        }
    }
}

/// One profile segment: either `hold = "2h"` (hold the current set point) or
/// `ramp_to_celsius = -40` with `rate_celsius_per_min = 1.0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    /// Hold duration, e.g. `"30min"`, `"2h"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold: Option<String>,
    /// Ramp target, °C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp_to_celsius: Option<f64>,
    /// Ramp rate magnitude, °C/min.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_celsius_per_min: Option<f64>,
}

/// Heat flow, as first-order nodes: chamber air → case (housing) → cavity block (two nodes, A near
/// the discharge, B far from it, coupled to each other) → optical path and dither wheel. The
/// discharge heats the block and the optical path from power-on (self-heating). Each `*_tau_s` is
/// the time constant of a node following its driver; each `self_heating_*` is the steady rise it
/// adds to that node's driver, °C.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalSpec {
    /// Case (housing) following the chamber air, s.
    pub case_tau_s: f64,
    /// Block node A (discharge side) following the case, s.
    pub block_a_tau_s: f64,
    /// Block node B (far side) following the case, s.
    pub block_b_tau_s: f64,
    /// Conduction between block nodes A and B, s.
    pub block_coupling_tau_s: f64,
    /// Optical path (gain gas and mirrors) following the block mean, s.
    pub optical_path_tau_s: f64,
    /// Dither wheel (in the block's centre hole) following the block mean, s.
    pub wheel_tau_s: f64,
    /// Discharge self-heating of block A at steady state, °C.
    pub self_heating_block_a_celsius: f64,
    /// Discharge self-heating of block B at steady state, °C.
    pub self_heating_block_b_celsius: f64,
    /// Extra self-heating of the optical path over the block mean, °C.
    pub self_heating_optical_path_celsius: f64,
}

impl Default for ThermalSpec {
    fn default() -> Self {
        Self {
            case_tau_s: 1500.0,
            block_a_tau_s: 1200.0,
            block_b_tau_s: 1400.0,
            block_coupling_tau_s: 2400.0,
            optical_path_tau_s: 30.0,
            wheel_tau_s: 600.0,
            self_heating_block_a_celsius: 5.0,
            self_heating_block_b_celsius: 2.5,
            self_heating_optical_path_celsius: 1.5,
        }
    }
}

/// The three thermometers: `cavity_a` on block node A, `cavity_b` on block node B, `housing` on
/// the case inner wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermometersSpec {
    /// Thermometer on the cavity block, discharge side.
    pub cavity_a: ThermometerSpec,
    /// Thermometer on the cavity block, far side.
    pub cavity_b: ThermometerSpec,
    /// Thermometer on the housing inner wall.
    pub housing: ThermometerSpec,
}

impl Default for ThermometersSpec {
    fn default() -> Self {
        Self {
            cavity_a: ThermometerSpec {
                tau_s: 180.0,
                noise_celsius: 0.01,
                resolution_celsius: 0.0625,
                offset_celsius: 0.1,
            },
            cavity_b: ThermometerSpec {
                tau_s: 240.0,
                noise_celsius: 0.01,
                resolution_celsius: 0.0625,
                offset_celsius: -0.15,
            },
            housing: ThermometerSpec {
                tau_s: 120.0,
                noise_celsius: 0.02,
                resolution_celsius: 0.0625,
                offset_celsius: 0.05,
            },
        }
    }
}

/// One thermometer: a first-order sensor lag on its node, a calibration offset, white noise and
/// a resolution step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermometerSpec {
    /// Sensor time constant (mounting and package), s.
    pub tau_s: f64,
    /// 1-σ white read noise, °C.
    pub noise_celsius: f64,
    /// Resolution (LSB), °C; 0 = none.
    pub resolution_celsius: f64,
    /// Calibration offset, °C.
    pub offset_celsius: f64,
}

impl Default for ThermometerSpec {
    fn default() -> Self {
        Self {
            tau_s: 180.0,
            noise_celsius: 0.01,
            resolution_celsius: 0.0625,
            offset_celsius: 0.0,
        }
    }
}

/// Path-length control. The PZT displacement, in modes, is
/// `p = (T_op − T_lock) · modes_per_celsius − n`; when |p| passes `half_range_modes` the
/// controller resets by one mode (n ± 1): a mode hop, which steps both intensity and bias.
/// `T_lock` is the optical-path temperature at power-on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PztSpec {
    /// Cavity length change per °C of optical path, in longitudinal modes (wavelengths) per °C.
    pub modes_per_celsius: f64,
    /// Half range of the PZT, modes.
    pub half_range_modes: f64,
}

impl Default for PztSpec {
    fn default() -> Self {
        Self {
            modes_per_celsius: 0.03,
            half_range_modes: 0.75,
        }
    }
}

/// Photodiode intensity under path-length control:
/// `I = V_ref · (1 + a1 ΔT + a2 ΔT²) · (1 − loss · p²) · (1 + g_n) + noise`, with
/// ΔT = T_op − `drift.reference_celsius`, p the PZT displacement and g_n a per-mode gain offset.
/// Intensity falls with temperature (a1 < 0): gain falls as the discharge gas warms. It has no lag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhotodiodeSpec {
    /// Output at the reference temperature on the centre of the PZT range, V.
    pub reference_volts: f64,
    /// Relative change per °C (a1), 1/°C.
    pub linear_per_celsius: f64,
    /// Relative change per °C² (a2), 1/°C².
    pub quadratic_per_celsius2: f64,
    /// Relative intensity loss at one mode of PZT displacement (mirror tilt), 1/mode².
    pub pzt_loss_per_mode2: f64,
    /// 1-σ relative gain offset of each longitudinal mode (drawn per unit and mode).
    pub mode_gain_sigma: f64,
    /// 1-σ white read noise, V.
    pub noise_volts: f64,
}

impl Default for PhotodiodeSpec {
    fn default() -> Self {
        Self {
            reference_volts: 2.5,
            linear_per_celsius: -0.004,
            quadratic_per_celsius2: -1.5e-5,
            pzt_loss_per_mode2: 0.08,
            mode_gain_sigma: 0.01,
            noise_volts: 0.002,
        }
    }
}

/// Dither wheel: `f = f0 · (1 + 1e-6 (c1 ΔT_w + c2 ΔT_w²)) + δf`, ΔT_w the wheel temperature over
/// `drift.reference_celsius`. The wheel softens as it warms (c1 < 0) and its quality factor falls,
/// `Q = Q_ref · exp(−s ΔT_w)`; the drive loop's frequency jitter δf is Gauss–Markov with 1-σ
/// `jitter_linewidth_fraction · f / Q`, so the scatter grows at high temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DitherSpec {
    /// Resonance at the reference temperature, Hz.
    pub nominal_hz: f64,
    /// Linear temperature coefficient c1, ppm/°C.
    pub tempco_ppm_per_celsius: f64,
    /// Quadratic coefficient c2, ppm/°C².
    pub quadratic_ppm_per_celsius2: f64,
    /// Quality factor at the reference temperature.
    pub q_factor_ref: f64,
    /// Softening rate s of Q, 1/°C.
    pub q_softening_per_celsius: f64,
    /// Jitter 1-σ as a fraction of the resonance linewidth f/Q.
    pub jitter_linewidth_fraction: f64,
    /// Correlation time of the jitter, s.
    pub jitter_tau_s: f64,
    /// Readout resolution, Hz.
    pub resolution_hz: f64,
}

impl Default for DitherSpec {
    fn default() -> Self {
        Self {
            nominal_hz: 400.0,
            tempco_ppm_per_celsius: -40.0,
            quadratic_ppm_per_celsius2: -0.15,
            q_factor_ref: 2000.0,
            q_softening_per_celsius: 0.02,
            jitter_linewidth_fraction: 0.1,
            jitter_tau_s: 5.0,
            resolution_hz: 0.001,
        }
    }
}

/// True bias drift, °/h, summed from physical terms (ΔT = T_op − `reference_celsius`):
/// `offset + k1 ΔT + k2 ΔT²` (thermal expansion and backscatter of the optical path),
/// `+ k_rate · dT_op/dt` (°C/min; transient Langmuir-flow asymmetry from gas temperature change),
/// `+ k_grad · (T_A − T_B)` (thermal-stress birefringence from the block gradient),
/// `+ h · (T_op − z)/w` with z the play operator of width w on T_op (heating/cooling hysteresis of
/// the mirror mounts: the heating branch sits `2h` above the cooling branch),
/// `+ k_pzt · p²` (backscatter phase as the PZT mirror moves), `+ s_n` (per-mode bias, a step at
/// every mode hop), `+ k_dither · δf` (dither amplitude error from the drive-loop jitter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriftSpec {
    /// Reference temperature of all temperature coefficients, °C.
    pub reference_celsius: f64,
    /// Constant bias, °/h.
    pub offset_dph: f64,
    /// k1, °/h per °C.
    pub linear_dph_per_celsius: f64,
    /// k2, °/h per °C².
    pub quadratic_dph_per_celsius2: f64,
    /// k_rate, °/h per (°C/min).
    pub rate_dph_per_celsius_per_min: f64,
    /// k_grad, °/h per °C of block gradient.
    pub gradient_dph_per_celsius: f64,
    /// Hysteresis half-gap h, °/h.
    pub hysteresis_dph: f64,
    /// Hysteresis play width w, °C.
    pub hysteresis_width_celsius: f64,
    /// k_pzt, °/h per mode².
    pub pzt_dph_per_mode2: f64,
    /// 1-σ of the per-mode bias s_n, °/h (s_0 = 0 at power-on's mode).
    pub mode_hop_step_dph: f64,
    /// k_dither, °/h per Hz of dither jitter.
    pub dither_dph_per_hz: f64,
}

impl Default for DriftSpec {
    fn default() -> Self {
        Self {
            reference_celsius: 20.0,
            offset_dph: 0.02,
            linear_dph_per_celsius: 0.004,
            quadratic_dph_per_celsius2: 5.0e-5,
            rate_dph_per_celsius_per_min: 0.03,
            gradient_dph_per_celsius: 0.01,
            hysteresis_dph: 0.008,
            hysteresis_width_celsius: 2.0,
            pzt_dph_per_mode2: 0.015,
            mode_hop_step_dph: 0.008,
            dither_dph_per_hz: 0.2,
        }
    }
}

impl DriftSpec {
    /// No drift at all (for noise-only runs).
    pub fn none() -> Self {
        Self {
            offset_dph: 0.0,
            linear_dph_per_celsius: 0.0,
            quadratic_dph_per_celsius2: 0.0,
            rate_dph_per_celsius_per_min: 0.0,
            gradient_dph_per_celsius: 0.0,
            hysteresis_dph: 0.0,
            pzt_dph_per_mode2: 0.0,
            mode_hop_step_dph: 0.0,
            dither_dph_per_hz: 0.0,
            ..Self::default()
        }
    }
}

/// Stochastic rate noise, IEEE Std 952 terms, and the pulse readout.
///
/// * N: white rate, per-sample σ = 60 N / √Δt °/h.
/// * B: flicker, a sum of Gauss–Markov processes with correlation times log-spaced from
///   `flicker_min_tau_s` to `flicker_max_tau_s`, `flicker_per_decade` per decade, each of
///   variance B² ln r / π (r the spacing ratio), which approximates S(f) = B² / (2π f) in the band.
/// * K: rate random walk, increments of σ = (K / 60) √h °/h over each step h in s.
/// * R: rate ramp, R · t (t in h).
/// * Q: from pulse counting, not configured directly: the counter reads
///   `floor(θ / q + u)` with u uniform on [0, 1) (the dither phase at the read instant), so the
///   angle error is zero-mean, below one pulse, uncorrelated between reads, and of variance q²/6:
///   Q = q / √6 with q the pulse equivalent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseSpec {
    /// N, angle random walk, °/√h.
    pub angle_random_walk_deg_per_sqrt_h: f64,
    /// B, bias instability, °/h.
    pub bias_instability_dph: f64,
    /// Shortest flicker correlation time, s.
    pub flicker_min_tau_s: f64,
    /// Longest flicker correlation time, s.
    pub flicker_max_tau_s: f64,
    /// Flicker components per decade of correlation time.
    pub flicker_per_decade: f64,
    /// K, rate random walk, °/h^(3/2).
    pub rate_random_walk_deg_per_h_sqrt_h: f64,
    /// R, rate ramp, °/h².
    pub rate_ramp_dph_per_h: f64,
    /// Pulse equivalent q, arcsec per pulse.
    pub pulse_equivalent_arcsec: f64,
}

impl Default for NoiseSpec {
    fn default() -> Self {
        Self {
            angle_random_walk_deg_per_sqrt_h: 5.0e-3,
            bias_instability_dph: 4.0e-3,
            flicker_min_tau_s: 1.0,
            flicker_max_tau_s: 1.0e6,
            flicker_per_decade: 3.0,
            rate_random_walk_deg_per_h_sqrt_h: 1.0e-3,
            rate_ramp_dph_per_h: 5.0e-4,
            pulse_equivalent_arcsec: 0.09,
        }
    }
}

impl DatasetSpec {
    /// Parses a spec from TOML. Errors give the line, column and key.
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let spec: DatasetSpec = toml::from_str(text).map_err(|e| {
            let (line, column) = match e.span() {
                Some(span) => line_col(text, span.start),
                None => (0, 0),
            };
            SimError::Spec {
                line,
                column,
                message: e.message().to_string(),
            }
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Reads and parses a spec file.
    pub fn from_path(path: &std::path::Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::ReadSpec {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            SimError::Spec {
                line,
                column,
                message,
            } => SimError::SpecFile {
                path: path.to_path_buf(),
                line,
                column,
                message,
            },
            SimError::Invalid { key, message } => SimError::InvalidInFile {
                path: path.to_path_buf(),
                key,
                message,
            },
            other => other,
        })
    }

    /// The embedded paper-like default spec.
    pub fn paper_default() -> Self {
        // The embedded file is checked by a unit test, so the fallback is unreachable in a
        // build that passed its tests.
        Self::from_toml_str(DEFAULT_SPEC_TOML).unwrap_or_default()
    }

    /// Serializes the spec (all defaults filled in) back to TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks value ranges; the error names the key.
    pub fn validate(&self) -> Result<(), SimError> {
        let positive = [
            ("rates.gyro_hz", self.rates.gyro_hz),
            ("rates.thermometer_hz", self.rates.thermometer_hz),
            ("rates.photodiode_hz", self.rates.photodiode_hz),
            ("rates.dither_hz", self.rates.dither_hz),
            ("rates.truth_hz", self.rates.truth_hz),
            ("rates.physics_hz", self.rates.physics_hz),
            ("chamber.air_tau_s", self.chamber.air_tau_s),
            (
                "chamber.control_noise_tau_s",
                self.chamber.control_noise_tau_s,
            ),
            ("thermal.case_tau_s", self.thermal.case_tau_s),
            ("thermal.block_a_tau_s", self.thermal.block_a_tau_s),
            ("thermal.block_b_tau_s", self.thermal.block_b_tau_s),
            (
                "thermal.block_coupling_tau_s",
                self.thermal.block_coupling_tau_s,
            ),
            (
                "thermal.optical_path_tau_s",
                self.thermal.optical_path_tau_s,
            ),
            ("thermal.wheel_tau_s", self.thermal.wheel_tau_s),
            (
                "thermometers.cavity_a.tau_s",
                self.thermometers.cavity_a.tau_s,
            ),
            (
                "thermometers.cavity_b.tau_s",
                self.thermometers.cavity_b.tau_s,
            ),
            (
                "thermometers.housing.tau_s",
                self.thermometers.housing.tau_s,
            ),
            ("pzt.half_range_modes", self.pzt.half_range_modes),
            ("dither.nominal_hz", self.dither.nominal_hz),
            ("dither.q_factor_ref", self.dither.q_factor_ref),
            ("dither.jitter_tau_s", self.dither.jitter_tau_s),
            (
                "drift.hysteresis_width_celsius",
                self.drift.hysteresis_width_celsius,
            ),
            ("noise.flicker_min_tau_s", self.noise.flicker_min_tau_s),
            ("noise.flicker_max_tau_s", self.noise.flicker_max_tau_s),
            ("noise.flicker_per_decade", self.noise.flicker_per_decade),
            (
                "noise.pulse_equivalent_arcsec",
                self.noise.pulse_equivalent_arcsec,
            ),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Invalid {
                    key: key.into(),
                    message: format!("must be a positive number, got {v}"),
                });
            }
        }
        let non_negative = [
            ("unit.spread", self.unit.spread),
            (
                "noise.angle_random_walk_deg_per_sqrt_h",
                self.noise.angle_random_walk_deg_per_sqrt_h,
            ),
            (
                "noise.bias_instability_dph",
                self.noise.bias_instability_dph,
            ),
            (
                "noise.rate_random_walk_deg_per_h_sqrt_h",
                self.noise.rate_random_walk_deg_per_h_sqrt_h,
            ),
            (
                "chamber.control_noise_celsius",
                self.chamber.control_noise_celsius,
            ),
            ("photodiode.noise_volts", self.photodiode.noise_volts),
            (
                "photodiode.mode_gain_sigma",
                self.photodiode.mode_gain_sigma,
            ),
            ("dither.resolution_hz", self.dither.resolution_hz),
            (
                "dither.jitter_linewidth_fraction",
                self.dither.jitter_linewidth_fraction,
            ),
            ("drift.mode_hop_step_dph", self.drift.mode_hop_step_dph),
            (
                "thermometers.cavity_a.noise_celsius",
                self.thermometers.cavity_a.noise_celsius,
            ),
            (
                "thermometers.cavity_b.noise_celsius",
                self.thermometers.cavity_b.noise_celsius,
            ),
            (
                "thermometers.housing.noise_celsius",
                self.thermometers.housing.noise_celsius,
            ),
            (
                "thermometers.cavity_a.resolution_celsius",
                self.thermometers.cavity_a.resolution_celsius,
            ),
            (
                "thermometers.cavity_b.resolution_celsius",
                self.thermometers.cavity_b.resolution_celsius,
            ),
            (
                "thermometers.housing.resolution_celsius",
                self.thermometers.housing.resolution_celsius,
            ),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Invalid {
                    key: key.into(),
                    message: format!("must be zero or positive, got {v}"),
                });
            }
        }
        if self.noise.flicker_max_tau_s < self.noise.flicker_min_tau_s {
            return Err(SimError::Invalid {
                key: "noise.flicker_max_tau_s".into(),
                message: "must be at least noise.flicker_min_tau_s".into(),
            });
        }
        let r = &self.rates;
        for (key, v) in [
            ("rates.physics_hz", r.physics_hz),
            ("rates.thermometer_hz", r.thermometer_hz),
            ("rates.photodiode_hz", r.photodiode_hz),
            ("rates.dither_hz", r.dither_hz),
            ("rates.truth_hz", r.truth_hz),
        ] {
            if v > r.gyro_hz {
                return Err(SimError::Invalid {
                    key: key.into(),
                    message: format!("must not exceed rates.gyro_hz ({} Hz), got {v}", r.gyro_hz),
                });
            }
        }
        for (i, seg) in self.chamber.segments.iter().enumerate() {
            segment_kind(seg, i)?;
        }
        if !self.duration.is_empty() {
            parse_duration_s(&self.duration).map_err(|message| SimError::Invalid {
                key: "duration".into(),
                message,
            })?;
        }
        Ok(())
    }
}

/// A validated segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Segment {
    Hold {
        duration_s: f64,
    },
    Ramp {
        to_celsius: f64,
        rate_celsius_per_s: f64,
    },
}

pub(crate) fn segment_kind(seg: &SegmentSpec, i: usize) -> Result<Segment, SimError> {
    let key = format!("chamber.segment[{i}]");
    match (&seg.hold, seg.ramp_to_celsius, seg.rate_celsius_per_min) {
        (Some(d), None, None) => {
            let duration_s = parse_duration_s(d).map_err(|message| SimError::Invalid {
                key: format!("{key}.hold"),
                message,
            })?;
            Ok(Segment::Hold { duration_s })
        }
        (None, Some(to), Some(rate)) => {
            if !(rate.is_finite() && rate > 0.0 && to.is_finite()) {
                return Err(SimError::Invalid {
                    key: format!("{key}.rate_celsius_per_min"),
                    message: format!("must be a positive number, got {rate}"),
                });
            }
            Ok(Segment::Ramp {
                to_celsius: to,
                rate_celsius_per_s: rate / 60.0,
            })
        }
        _ => Err(SimError::Invalid {
            key,
            message:
                "a segment is either `hold = \"<duration>\"` or `ramp_to_celsius = <°C>` with \
                      `rate_celsius_per_min = <°C/min>`"
                    .into(),
        }),
    }
}

/// Parses `"90s"`, `"30min"`, `"2h"`, `"1.5h"`, `"500ms"`, `"1d"` into seconds.
pub fn parse_duration_s(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '_'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let value: f64 = num
        .replace('_', "")
        .parse()
        .map_err(|_| format!("`{text}` is not a duration like \"90s\", \"30min\", \"2h\""))?;
    let scale = match unit.trim() {
        "ms" => 1e-3,
        "s" | "" => 1.0,
        "m" | "min" => 60.0,
        "h" => 3600.0,
        "d" => 86400.0,
        other => {
            return Err(format!(
                "unknown unit `{other}` in duration `{text}` (use ms, s, min, h or d)"
            ))
        }
    };
    let s = value * scale;
    if !(s.is_finite() && s > 0.0) {
        return Err(format!("duration `{text}` must be positive"));
    }
    Ok(s)
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.len(), |p| before.len() - p - 1)
        + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_default_parses() {
        let s = DatasetSpec::from_toml_str(DEFAULT_SPEC_TOML).unwrap();
        assert_eq!(s.name, "paper-default");
        assert!(s.chamber.segments.len() >= 6);
    }

    #[test]
    fn empty_spec_is_valid() {
        let s = DatasetSpec::from_toml_str("").unwrap();
        assert_eq!(s, DatasetSpec::default());
    }

    #[test]
    fn unknown_key_has_position() {
        let err = DatasetSpec::from_toml_str("name = \"x\"\n[noise]\nbias_instabilty_dph = 1\n")
            .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("bias_instabilty_dph"), "{msg}");
        assert!(msg.contains("line 3"), "{msg}");
    }

    #[test]
    fn bad_segment_names_key() {
        let err =
            DatasetSpec::from_toml_str("[[chamber.segment]]\nramp_to_celsius = 5\n").unwrap_err();
        assert!(err.to_string().contains("chamber.segment[0]"), "{err}");
    }

    #[test]
    fn durations() {
        assert_eq!(parse_duration_s("90s").unwrap(), 90.0);
        assert_eq!(parse_duration_s("30min").unwrap(), 1800.0);
        assert_eq!(parse_duration_s("1.5h").unwrap(), 5400.0);
        assert!(parse_duration_s("3 parsecs").is_err());
        assert!(parse_duration_s("0s").is_err());
    }

    #[test]
    fn round_trip() {
        let s = DatasetSpec::paper_default();
        let back = DatasetSpec::from_toml_str(&s.to_toml_string()).unwrap();
        assert_eq!(s, back);
    }
}
