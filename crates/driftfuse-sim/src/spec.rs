//! The dataset spec: every physical parameter of a simulated test, as read from TOML.
//!
//! Every table and every field has a default, so an empty file is a valid spec (the paper-like
//! default rig with a 20 °C hold). Unknown keys are rejected with their line and column.

use serde::{Deserialize, Serialize};

use crate::chamber::{Profile, Segment};
use crate::error::SimError;

/// Longest run (and longest single duration anywhere in a spec): 365 days, s. A chamber
/// campaign is hours to weeks; a longer value is a typo (and far longer ones would overflow
/// the nanosecond clock).
pub const MAX_DURATION_S: f64 = driftfuse_core::duration::MAX_SECONDS;

/// Largest accepted gyro read rate, Hz (`rates.gyro_hz`).
pub const MAX_GYRO_HZ: f64 = 1e5;

/// Largest |`pzt.modes_per_celsius`|, modes/°C. A 0.4 m cavity at 633 nm is about 6e5
/// wavelengths long, so even an unstabilised glass body (1e-5 /°C) moves 6 modes/°C; the
/// zero-expansion ceramics of real RLGs move about 0.03.
pub const MAX_MODES_PER_CELSIUS: f64 = 10.0;

/// Largest `unit.spread` (a 100 % 1-σ unit-to-unit spread).
pub const MAX_UNIT_SPREAD: f64 = 1.0;

/// Range of `noise.flicker_per_decade`.
pub const FLICKER_PER_DECADE_RANGE: std::ops::RangeInclusive<f64> = 0.1..=100.0;

/// Most flicker components (`flicker_per_decade` × decades from `flicker_min_tau_s` to
/// `flicker_max_tau_s`, + 1); each costs work on every gyro sample.
pub const MAX_FLICKER_COMPONENTS: usize = 1000;

/// Range of every temperature in a spec (`chamber.start_celsius`, ramp targets,
/// `drift.reference_celsius`), °C: absolute zero to a furnace.
pub const CELSIUS_RANGE: std::ops::RangeInclusive<f64> = -273.15..=1000.0;

/// The paper-like default spec, shipped as `pipelines/datasets/paper-default.toml`.
pub const DEFAULT_SPEC_TOML: &str = include_str!("../data/paper-default.toml");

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
    /// Total duration, e.g. `"12h"`, at most [`MAX_DURATION_S`]; empty = the chamber profile's
    /// length, or one hour when the spec has no chamber segments.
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
    /// Mirror alignment: tilt, its creep, and what it does to intensity and bias.
    pub mirrors: MirrorSpec,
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
            mirrors: MirrorSpec::default(),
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
    /// Relative 1-σ spread of this unit's coefficients; 0 = the spec's values exactly.
    /// Dimensionless, at most [`MAX_UNIT_SPREAD`]. The full spread goes to `drift.offset_dph`
    /// (either sign), the other `drift.*` coefficients except `reference_celsius`,
    /// `hysteresis_width_celsius` and `mode_hop_step_dph`, `photodiode.linear_per_celsius`,
    /// `quadratic_per_celsius2` and `pzt_loss_per_mode2`, `dither.tempco_ppm_per_celsius` and
    /// `q_factor_ref`, `mirrors.offset_urad` and `tilt_per_gradient_urad_per_celsius`; half of it
    /// to the thermal time constants `thermal.case_tau_s`, `block_a_tau_s`, `block_b_tau_s`,
    /// `optical_path_tau_s`, `wheel_tau_s`, to the two `thermal.self_heating_*` and to
    /// `pzt.modes_per_celsius`; 2 % of it to `dither.nominal_hz`. The block's
    /// `block_diffusion_tau_s`, `block_layers` and `heat_source_position` (geometry and material
    /// of one design) and everything else (sensors, noise, rates) are not perturbed. Each factor
    /// is `1 + k · spread · g` with g a normal draw clipped to ±3, floored at 0.05.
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
        1e9 / period_ns(self.gyro_hz) as f64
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

/// Heat flow: chamber air → case (housing, first-order) → cavity block, a distributed body
/// (a diffusion chain of `block_layers` layers from face A, the discharge side, to face B, each
/// face coupled to the case through its mount) → optical path (the gas in the gain bores, inside
/// the block) and dither wheel (in the block's centre hole). The discharge heats the block near
/// `heat_source_position` and the optical path from power-on (self-heating).
///
/// Physics: the block is a glass-ceramic monolith (Zerodur, diffusivity ≈ 7.2e-7 m²/s); heat
/// takes `L²/α` ≈ 1 h to cross 5 cm of it, so the surface thermometers see the beam through
/// diffusion, not through one lag, and the gradient along the bores differs from the difference
/// of the two surface readings (the paper's §3, point 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalSpec {
    /// Case (housing) following the chamber air, s.
    pub case_tau_s: f64,
    /// Layers of the block's diffusion chain, face A to face B (2 to 64).
    pub block_layers: u32,
    /// Diffusion time across the block, face A to face B: `L²/α`, s.
    pub block_diffusion_tau_s: f64,
    /// Mount of face A: the time constant with which the whole block would follow the case
    /// through face A alone, s.
    pub block_a_tau_s: f64,
    /// Mount of face B, the same for face B, s.
    pub block_b_tau_s: f64,
    /// Where the discharge heat enters the block: 0 = face A, 1 = face B.
    pub heat_source_position: f64,
    /// Discharge self-heating: the steady rise of the block's mean over the case, °C.
    pub self_heating_celsius: f64,
    /// Optical path (gain gas and mirrors) following the block's interior mean, s.
    pub optical_path_tau_s: f64,
    /// Dither wheel (in the block's centre hole) following the block's centre, s.
    pub wheel_tau_s: f64,
    /// Extra self-heating of the optical path over the block's interior mean, °C.
    pub self_heating_optical_path_celsius: f64,
}

impl Default for ThermalSpec {
    fn default() -> Self {
        Self {
            case_tau_s: 1500.0,
            block_layers: 8,
            block_diffusion_tau_s: 3600.0,
            block_a_tau_s: 1200.0,
            block_b_tau_s: 1400.0,
            heat_source_position: 0.3,
            self_heating_celsius: 4.0,
            optical_path_tau_s: 30.0,
            wheel_tau_s: 600.0,
            self_heating_optical_path_celsius: 1.5,
        }
    }
}

/// Mirror alignment, which the photodiode sees and which moves the bias through backscatter.
///
/// The tilt θ (µrad) of the cavity mirrors is `tilt_per_gradient_urad_per_celsius` times the
/// block's internal gradient (uneven expansion bends the mounts) plus a Gauss–Markov creep of the
/// mounts (`creep_urad` 1-σ, `creep_tau_s`), drawn anew at each power-on. The beam loses intensity
/// as `1 - intensity_loss_per_urad2 (offset + θ)²` (offset: the residual misalignment left at
/// alignment), and the backscatter that sets a dithered gyro's residual lock-in bias moves with the
/// spot on the mirrors: `drift.backscatter_dph_per_urad · θ`. Thermometers see only the
/// gradient-driven part, the photodiode sees it all (the paper's §3, point 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MirrorSpec {
    /// Residual misalignment at alignment, µrad (per unit).
    pub offset_urad: f64,
    /// Tilt per °C of internal gradient, µrad/°C.
    pub tilt_per_gradient_urad_per_celsius: f64,
    /// 1-σ mount creep, µrad.
    pub creep_urad: f64,
    /// Correlation time of the creep, s.
    pub creep_tau_s: f64,
    /// Relative intensity loss per µrad² of misalignment, 1/µrad².
    pub intensity_loss_per_urad2: f64,
}

impl Default for MirrorSpec {
    fn default() -> Self {
        Self {
            offset_urad: 5.0,
            tilt_per_gradient_urad_per_celsius: 0.5,
            creep_urad: 1.0,
            creep_tau_s: 5400.0,
            intensity_loss_per_urad2: 2.0e-4,
        }
    }
}

/// Most layers of the block's diffusion chain (more adds cost, not physics, at 10 Hz).
pub const MAX_BLOCK_LAYERS: u32 = 64;

/// The three thermometers: `cavity_a` on the block's face A, `cavity_b` on face B, `housing` on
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
/// controller resets by whole modes (n ± 1, or more after a large step): a mode hop, which steps
/// both intensity and bias. `T_lock` is the optical-path temperature at power-on.
///
/// `half_range_modes` must be at least 0.5: a reset moves p by one whole mode, so with a range
/// narrower than ±0.5 mode a displacement near ±0.5 lands outside the range on the other side
/// after the reset and the controller would hop back and forth every step (phantom hops).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PztSpec {
    /// Cavity length change per °C of optical path, in longitudinal modes (wavelengths) per °C;
    /// |value| at most [`MAX_MODES_PER_CELSIUS`].
    pub modes_per_celsius: f64,
    /// Half range of the PZT, modes; at least 0.5 (see above).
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
/// `+ k_grad · (T(¼) − T(¾))` (thermal-stress birefringence and Langmuir-flow asymmetry from the
/// gradient along the gain bores, inside the block: see [`ThermalSpec`]),
/// `+ h · (T_op − z)/w` with z the play operator of width w on T_op (heating/cooling hysteresis of
/// the mirror mounts: the heating branch sits `2h` above the cooling branch),
/// `+ k_pzt · p²` (backscatter phase as the PZT mirror moves), `+ s_n` (per-mode bias, a step at
/// every mode hop), `+ k_dither · δf` (dither amplitude error from the drive-loop jitter),
/// `+ k_bs · θ` (backscatter as the mirror tilt θ moves the spot on the mirrors: see
/// [`MirrorSpec`]).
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
    /// k_bs, °/h per µrad of mirror tilt.
    pub backscatter_dph_per_urad: f64,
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
            backscatter_dph_per_urad: 0.004,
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
            backscatter_dph_per_urad: 0.0,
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
    /// Flicker components per decade of correlation time, 0.1 to 100; at most
    /// [`MAX_FLICKER_COMPONENTS`] components in all.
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

    /// Checks value ranges; the error names the key. Every number in the spec must be finite
    /// (checked generically over the serialized spec, so a new field is covered without being
    /// listed), then each field is checked against its own range.
    pub fn validate(&self) -> Result<(), SimError> {
        self.check_all_finite()?;
        self.check_positive()?;
        self.check_non_negative()?;
        self.check_noise()?;
        self.check_physics()?;
        self.check_temperatures()?;
        self.check_rates()?;
        self.check_profile()
    }

    /// Time constants, rates and scales positive.
    fn check_positive(&self) -> Result<(), SimError> {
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
                "thermal.block_diffusion_tau_s",
                self.thermal.block_diffusion_tau_s,
            ),
            ("mirrors.creep_tau_s", self.mirrors.creep_tau_s),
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
                    message: format!("must be a positive number, got {}", num(v)),
                });
            }
        }
        Ok(())
    }

    /// Noise levels, spreads and resolutions zero or positive.
    fn check_non_negative(&self) -> Result<(), SimError> {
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
            ("mirrors.creep_urad", self.mirrors.creep_urad),
            (
                "mirrors.intensity_loss_per_urad2",
                self.mirrors.intensity_loss_per_urad2,
            ),
            (
                "thermal.self_heating_celsius",
                self.thermal.self_heating_celsius,
            ),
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
                    message: format!("must be zero or positive, got {}", num(v)),
                });
            }
        }
        Ok(())
    }

    /// The flicker band and its component count.
    fn check_noise(&self) -> Result<(), SimError> {
        if self.noise.flicker_max_tau_s < self.noise.flicker_min_tau_s {
            return Err(SimError::Invalid {
                key: "noise.flicker_max_tau_s".into(),
                message: "must be at least noise.flicker_min_tau_s".into(),
            });
        }
        let per_decade = self.noise.flicker_per_decade;
        if !FLICKER_PER_DECADE_RANGE.contains(&per_decade) {
            return Err(SimError::Invalid {
                key: "noise.flicker_per_decade".into(),
                message: format!(
                    "must be from {} to {} components per decade, got {}",
                    FLICKER_PER_DECADE_RANGE.start(),
                    FLICKER_PER_DECADE_RANGE.end(),
                    num(per_decade)
                ),
            });
        }
        let components = self.noise.flicker_components();
        if components > MAX_FLICKER_COMPONENTS as f64 {
            return Err(SimError::Invalid {
                key: "noise.flicker_per_decade".into(),
                message: format!(
                    "with noise.flicker_min_tau_s = {} and noise.flicker_max_tau_s = {} this \
                     makes {components:.0} flicker components, more than {MAX_FLICKER_COMPONENTS}: \
                     narrow the tau band or use fewer per decade",
                    self.noise.flicker_min_tau_s, self.noise.flicker_max_tau_s
                ),
            });
        }
        Ok(())
    }

    /// The PZT's range, the block's layers and heat source, the unit spread.
    fn check_physics(&self) -> Result<(), SimError> {
        if self.pzt.half_range_modes < 0.5 {
            return Err(SimError::Invalid {
                key: "pzt.half_range_modes".into(),
                message: format!(
                    "must be at least 0.5 (a mode hop moves the PZT by one whole mode, so a \
                     narrower range hops back and forth), got {}",
                    num(self.pzt.half_range_modes)
                ),
            });
        }
        if self.pzt.modes_per_celsius.abs() > MAX_MODES_PER_CELSIUS {
            return Err(SimError::Invalid {
                key: "pzt.modes_per_celsius".into(),
                message: format!(
                    "must be within ±{MAX_MODES_PER_CELSIUS} modes/°C (real cavities move about \
                     0.03), got {}",
                    num(self.pzt.modes_per_celsius)
                ),
            });
        }
        if !(2..=MAX_BLOCK_LAYERS).contains(&self.thermal.block_layers) {
            return Err(SimError::Invalid {
                key: "thermal.block_layers".into(),
                message: format!(
                    "must be from 2 to {MAX_BLOCK_LAYERS} layers, got {}",
                    self.thermal.block_layers
                ),
            });
        }
        let pos = self.thermal.heat_source_position;
        if !(0.0..=1.0).contains(&pos) {
            return Err(SimError::Invalid {
                key: "thermal.heat_source_position".into(),
                message: format!("must be from 0 (face A) to 1 (face B), got {}", num(pos)),
            });
        }
        if self.unit.spread > MAX_UNIT_SPREAD {
            return Err(SimError::Invalid {
                key: "unit.spread".into(),
                message: format!(
                    "must be at most {MAX_UNIT_SPREAD} (a relative 1-σ spread), got {}",
                    num(self.unit.spread)
                ),
            });
        }
        Ok(())
    }

    /// Every temperature the spec sets, within the chamber's range.
    fn check_temperatures(&self) -> Result<(), SimError> {
        let mut temperatures = vec![
            (
                "chamber.start_celsius".to_string(),
                self.chamber.start_celsius,
            ),
            (
                "drift.reference_celsius".to_string(),
                self.drift.reference_celsius,
            ),
        ];
        for (i, seg) in self.chamber.segments.iter().enumerate() {
            if let Some(t) = seg.ramp_to_celsius {
                temperatures.push((format!("chamber.segment[{i}].ramp_to_celsius"), t));
            }
        }
        for (key, v) in temperatures {
            if !CELSIUS_RANGE.contains(&v) {
                return Err(SimError::Invalid {
                    key,
                    message: format!(
                        "must be a temperature from {} to {} °C, got {}",
                        CELSIUS_RANGE.start(),
                        CELSIUS_RANGE.end(),
                        num(v)
                    ),
                });
            }
        }
        Ok(())
    }

    /// The gyro's rate bounded, and no other stream faster than it.
    fn check_rates(&self) -> Result<(), SimError> {
        let r = &self.rates;
        // Whole-ns sample periods need gyro_hz well below 1 GHz; 100 kHz is far above any RLG
        // pulse readout (the dither itself runs at a few hundred Hz), and keeps a day-long run
        // finite in size.
        if r.gyro_hz > MAX_GYRO_HZ {
            return Err(SimError::Invalid {
                key: "rates.gyro_hz".into(),
                message: format!(
                    "must be at most {} Hz (an RLG pulse readout), got {}",
                    num(MAX_GYRO_HZ),
                    num(r.gyro_hz)
                ),
            });
        }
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
                    message: format!(
                        "must not exceed rates.gyro_hz ({} Hz), got {}",
                        r.gyro_hz,
                        num(v)
                    ),
                });
            }
        }
        Ok(())
    }

    /// Each chamber segment one kind, the profile and `duration` within a run's length.
    fn check_profile(&self) -> Result<(), SimError> {
        for (i, seg) in self.chamber.segments.iter().enumerate() {
            segment_kind(seg, i)?;
        }
        let profile_s = self.chamber.profile()?.duration_s();
        if profile_s > MAX_DURATION_S {
            return Err(crate::chamber::profile_too_long(profile_s));
        }
        if !self.duration.is_empty() {
            parse_duration_s(&self.duration).map_err(|message| SimError::Invalid {
                key: "duration".into(),
                message,
            })?;
        }
        Ok(())
    }

    /// Every floating-point value in the spec must be finite: walks the serialized spec, so
    /// the error names the dotted key (`chamber.segment[2].ramp_to_celsius`) and any field added
    /// later is covered too.
    fn check_all_finite(&self) -> Result<(), SimError> {
        let value = toml::Value::try_from(self).map_err(|e| SimError::Invalid {
            key: "(spec)".into(),
            message: format!("cannot be represented as TOML: {e}"),
        })?;
        match first_non_finite(&value, String::new()) {
            Some((key, v)) => Err(SimError::Invalid {
                key,
                message: format!("must be a finite number, got {}", num(v)),
            }),
            None => Ok(()),
        }
    }
}

impl NoiseSpec {
    /// Number of flicker components: `floor(decades · flicker_per_decade) + 1` (as f64, so a
    /// huge value cannot overflow).
    pub(crate) fn flicker_components(&self) -> f64 {
        let decades = libm::log10(self.flicker_max_tau_s / self.flicker_min_tau_s);
        libm::floor(decades * self.flicker_per_decade) + 1.0
    }
}

/// The first float in `value` (depth first, in key order) that is NaN or infinite, with its
/// dotted key path.
fn first_non_finite(value: &toml::Value, path: String) -> Option<(String, f64)> {
    match value {
        toml::Value::Float(f) if !f.is_finite() => Some((path, *f)),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            first_non_finite(v, p)
        }),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, v)| first_non_finite(v, format!("{path}[{i}]"))),
        _ => None,
    }
}

/// A sample rate's period in whole nanoseconds (at least 1): the time step every stream of the
/// simulator is stamped with.
pub(crate) fn period_ns(hz: f64) -> u64 {
    (libm::round(1e9 / hz) as u64).max(1)
}

impl ChamberSpec {
    /// The set-point profile, after checking every segment.
    pub(crate) fn profile(&self) -> Result<Profile, SimError> {
        let segments = self
            .segments
            .iter()
            .enumerate()
            .map(|(i, seg)| segment_kind(seg, i))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Profile::new(self.start_celsius, &segments))
    }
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
                    message: format!("must be a positive number, got {}", num(rate)),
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

/// Parses `"90s"`, `"30min"`, `"2h"`, `"1.5h"`, `"500ms"`, `"1d"`, `"1e3s"` into seconds. The
/// value must be positive and at most [`MAX_DURATION_S`]; a bare number is seconds
/// ([`driftfuse_core::duration::parse_seconds`], the same units as every duration in driftfuse).
///
/// # Errors
/// What is wrong with the text, as a sentence.
pub fn parse_duration_s(text: &str) -> Result<f64, String> {
    driftfuse_core::duration::parse_seconds(text).map_err(|e| e.to_string())
}

/// A number for an error message: plain, or in exponent form when huge or tiny.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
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

    fn invalid_key(toml_text: &str) -> String {
        match DatasetSpec::from_toml_str(toml_text) {
            Err(SimError::Invalid { key, .. }) => key,
            other => panic!("expected an Invalid error for {toml_text:?}, got {other:?}"),
        }
    }

    #[test]
    fn every_float_must_be_finite() {
        // Set each float of the shipped spec (segments included) to NaN and to inf in turn: each
        // must be refused naming exactly that key, so no field can be left unchecked.
        let base = toml::Value::try_from(DatasetSpec::paper_default()).unwrap();
        fn leaves(v: &toml::Value, path: Vec<String>, out: &mut Vec<Vec<String>>) {
            match v {
                toml::Value::Float(_) => out.push(path),
                toml::Value::Table(t) => {
                    for (k, v) in t {
                        let mut p = path.clone();
                        p.push(k.clone());
                        leaves(v, p, out);
                    }
                }
                toml::Value::Array(a) => {
                    for (i, v) in a.iter().enumerate() {
                        let mut p = path.clone();
                        p.push(format!("[{i}]"));
                        leaves(v, p, out);
                    }
                }
                _ => {}
            }
        }
        fn leaf<'a>(v: &'a mut toml::Value, path: &[String]) -> &'a mut toml::Value {
            path.iter().fold(v, |v, k| match k.strip_prefix('[') {
                Some(i) => &mut v[i.trim_end_matches(']').parse::<usize>().unwrap()],
                None => &mut v[k.as_str()],
            })
        }
        let mut paths = Vec::new();
        leaves(&base, Vec::new(), &mut paths);
        assert!(paths.len() > 60, "only {} floats found", paths.len());
        for path in &paths {
            let dotted = path.join(".").replace(".[", "[");
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut v = base.clone();
                *leaf(&mut v, path) = toml::Value::Float(bad);
                let spec: DatasetSpec = v.try_into().unwrap();
                match spec.validate() {
                    Err(SimError::Invalid { key, message }) => {
                        assert_eq!(key, dotted, "{bad}: {message}");
                        assert!(message.contains("finite"), "{dotted}: {message}");
                    }
                    other => panic!("{dotted} = {bad} accepted: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn non_finite_values_from_toml_name_their_key() {
        assert_eq!(
            invalid_key("[chamber]\nstart_celsius = inf\n"),
            "chamber.start_celsius"
        );
        assert_eq!(
            invalid_key("[thermal]\nself_heating_celsius = nan\n"),
            "thermal.self_heating_celsius"
        );
        assert_eq!(
            invalid_key("[drift]\noffset_dph = nan\n"),
            "drift.offset_dph"
        );
        assert_eq!(
            invalid_key("[noise]\nrate_ramp_dph_per_h = -inf\n"),
            "noise.rate_ramp_dph_per_h"
        );
    }

    #[test]
    fn physical_ranges() {
        assert_eq!(
            invalid_key("[pzt]\nmodes_per_celsius = 1e300\n"),
            "pzt.modes_per_celsius"
        );
        assert_eq!(
            invalid_key("[pzt]\nmodes_per_celsius = -11\n"),
            "pzt.modes_per_celsius"
        );
        assert!(DatasetSpec::from_toml_str("[pzt]\nmodes_per_celsius = -10\n").is_ok());
        assert_eq!(invalid_key("[unit]\nspread = 1e300\n"), "unit.spread");
        assert!(DatasetSpec::from_toml_str("[unit]\nspread = 1.0\n").is_ok());
        assert_eq!(
            invalid_key("[chamber]\nstart_celsius = -300\n"),
            "chamber.start_celsius"
        );
        assert_eq!(
            invalid_key("[[chamber.segment]]\nramp_to_celsius = 1e6\nrate_celsius_per_min = 1\n"),
            "chamber.segment[0].ramp_to_celsius"
        );
        assert_eq!(
            invalid_key("[drift]\nreference_celsius = 5000\n"),
            "drift.reference_celsius"
        );
    }

    #[test]
    fn half_range_below_half_a_mode_is_refused() {
        assert_eq!(
            invalid_key("[pzt]\nhalf_range_modes = 0.3\n"),
            "pzt.half_range_modes"
        );
        assert_eq!(
            invalid_key("[pzt]\nhalf_range_modes = 0.4999\n"),
            "pzt.half_range_modes"
        );
        assert!(DatasetSpec::from_toml_str("[pzt]\nhalf_range_modes = 0.5\n").is_ok());
    }

    #[test]
    fn gyro_rate_is_bounded() {
        assert_eq!(invalid_key("[rates]\ngyro_hz = 1e10\n"), "rates.gyro_hz");
        assert_eq!(invalid_key("[rates]\ngyro_hz = 100001\n"), "rates.gyro_hz");
        assert!(DatasetSpec::from_toml_str("[rates]\ngyro_hz = 2000\n").is_ok());
    }

    #[test]
    fn flicker_per_decade_is_bounded() {
        for bad in ["1e18", "1e-30", "0.09", "101"] {
            let text = format!("[noise]\nflicker_per_decade = {bad}\n");
            assert_eq!(invalid_key(&text), "noise.flicker_per_decade", "{bad}");
        }
        // In range per decade, but too many components over a wide band.
        let err = DatasetSpec::from_toml_str(
            "[noise]\nflicker_per_decade = 100\nflicker_min_tau_s = 1e-100\nflicker_max_tau_s = 1e100\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("flicker components"), "{err}");
        assert!(DatasetSpec::from_toml_str("[noise]\nflicker_per_decade = 100\n").is_ok());
        assert!(DatasetSpec::from_toml_str("[noise]\nflicker_per_decade = 0.1\n").is_ok());
    }

    #[test]
    fn huge_duration_is_refused_naming_duration() {
        let err = DatasetSpec::from_toml_str("duration = \"1000000000000d\"\n").unwrap_err();
        match &err {
            SimError::Invalid { key, message } => {
                assert_eq!(key, "duration");
                assert!(message.contains("365 d"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert!(DatasetSpec::from_toml_str("duration = \"365d\"\n").is_ok());
        assert_eq!(
            invalid_key("[[chamber.segment]]\nhold = \"400d\"\n"),
            "chamber.segment[0].hold"
        );
    }

    #[test]
    fn duration_messages_are_precise() {
        let neg = parse_duration_s("-5s").unwrap_err();
        assert!(neg.contains("must be positive"), "{neg}");
        assert!(parse_duration_s("-0.5h")
            .unwrap_err()
            .contains("must be positive"));
        assert_eq!(parse_duration_s("1e3s").unwrap(), 1000.0);
        assert_eq!(parse_duration_s("2.5E-1h").unwrap(), 900.0);
        assert_eq!(parse_duration_s("1_000ms").unwrap(), 1.0);
        let unit = parse_duration_s("1e3x").unwrap_err();
        assert!(unit.contains("unknown unit `x`"), "{unit}");
        let big = parse_duration_s("1e400s").unwrap_err();
        assert!(big.contains("longer than the maximum"), "{big}");
        assert!(parse_duration_s("e3s")
            .unwrap_err()
            .contains("not a duration like"));
    }

    #[test]
    fn round_trip() {
        let s = DatasetSpec::paper_default();
        let back = DatasetSpec::from_toml_str(&s.to_toml_string()).unwrap();
        assert_eq!(s, back);
    }
}
