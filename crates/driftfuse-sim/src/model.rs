//! The rig model: chamber profile, heat-flow network, PZT/photodiode, dither wheel, drift, noise
//! and the pulse counter, stepped in time and emitting samples to a [`SampleSink`].

use crate::chamber::{profile_too_long, Profile};
use crate::error::SimError;
use crate::rng::{keyed_normal, Rng};
use crate::spec::{parse_duration_s, period_ns, DatasetSpec, MAX_DURATION_S};
use crate::thermal::Block;

/// Earth's rotation rate, °/h (7.2921150e-5 rad/s).
pub const EARTH_RATE_DPH: f64 = 15.041_067_178_669_1;

/// Reference rate seen by the sensitive axis, °/h:
/// `Ω_E (cos φ cos e cos a + sin φ sin e)` (φ latitude, a azimuth from north, e elevation).
pub fn reference_rate_dph(site: &crate::spec::SiteSpec) -> f64 {
    let d = core::f64::consts::PI / 180.0;
    let (phi, a, e) = (
        site.latitude_deg * d,
        site.axis_azimuth_deg * d,
        site.axis_elevation_deg * d,
    );
    EARTH_RATE_DPH * (libm::cos(phi) * libm::cos(e) * libm::cos(a) + libm::sin(phi) * libm::sin(e))
}

/// Which thermometer a reading comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Thermometer {
    /// Cavity block, discharge side (`/rlg/temperature/cavity_a`).
    CavityA,
    /// Cavity block, far side (`/rlg/temperature/cavity_b`).
    CavityB,
    /// Housing inner wall (`/rlg/temperature/housing`).
    Housing,
}

impl Thermometer {
    /// All three, in topic order.
    pub const ALL: [Thermometer; 3] = [Self::CavityA, Self::CavityB, Self::Housing];
    /// Short name (`cavity_a`, ...), also the CDR `frame_id`.
    pub fn name(self) -> &'static str {
        match self {
            Self::CavityA => "cavity_a",
            Self::CavityB => "cavity_b",
            Self::Housing => "housing",
        }
    }
}

/// One gyro read: the pulses counted over the interval ending at `t_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroSample {
    /// End of the interval, ns since power-on.
    pub t_ns: u64,
    /// Interval length, ns.
    pub interval_ns: u64,
    /// Pulses counted in the interval (signed).
    pub pulses: i64,
    /// Counter value at `t_ns` (sum of all pulses so far, plus the power-on read).
    pub counter: i64,
    /// True integrated angle at `t_ns`, in pulses (not logged; for tests).
    pub true_angle_pulses: f64,
    /// True drift over this interval, °/h (logged at the truth rate on `/truth/drift_dph`).
    pub drift_dph: f64,
}

/// Ground truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Time, ns since power-on.
    pub t_ns: u64,
    /// True bias drift (every deterministic and sensor-explainable term), °/h.
    pub drift_dph: f64,
    /// Optical-path temperature (the drift driver), °C.
    pub optical_path_celsius: f64,
    /// Chamber set point, °C.
    pub setpoint_celsius: f64,
    /// Chamber air, °C.
    pub air_celsius: f64,
    /// Case node, °C.
    pub case_celsius: f64,
    /// Block face A, °C.
    pub block_a_celsius: f64,
    /// Block face B, °C.
    pub block_b_celsius: f64,
    /// Gradient along the gain bores (block at ¼ minus block at ¾ from face A), °C.
    pub block_gradient_celsius: f64,
    /// Mirror tilt from alignment, µrad.
    pub mirror_tilt_urad: f64,
    /// Dither wheel, °C.
    pub wheel_celsius: f64,
    /// PZT displacement, modes.
    pub pzt_modes: f64,
    /// Longitudinal mode index relative to power-on.
    pub mode_index: i64,
    /// Dither drive jitter δf, Hz.
    pub dither_jitter_hz: f64,
}

/// Receives the simulated samples in time order.
pub trait SampleSink {
    /// A gyro pulse count.
    fn gyro(&mut self, sample: &GyroSample) -> Result<(), SimError>;
    /// A thermometer reading, °C, with its read variance (°C²).
    fn thermometer(
        &mut self,
        which: Thermometer,
        t_ns: u64,
        celsius: f64,
        variance: f64,
    ) -> Result<(), SimError>;
    /// A photodiode reading, V.
    fn photodiode(&mut self, t_ns: u64, volts: f64) -> Result<(), SimError>;
    /// A dither-frequency reading, Hz.
    fn dither(&mut self, t_ns: u64, hz: f64) -> Result<(), SimError>;
    /// A ground-truth sample.
    fn truth(&mut self, sample: &TruthSample) -> Result<(), SimError>;
}

/// Everything a run produced, kept in memory (for tests and calibration).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MemoryRecorder {
    /// Gyro samples; skipped unless `keep_gyro`.
    pub gyro: Vec<GyroSample>,
    /// Pulses per gyro interval (always kept).
    pub pulses: Vec<i64>,
    /// True drift per gyro interval, °/h (always kept).
    pub drift_dph: Vec<f64>,
    /// Thermometer readings `(t_ns, °C)`, in [`Thermometer::ALL`] order.
    pub thermometers: [Vec<(u64, f64)>; 3],
    /// Photodiode `(t_ns, V)`.
    pub photodiode: Vec<(u64, f64)>,
    /// Dither `(t_ns, Hz)`.
    pub dither: Vec<(u64, f64)>,
    /// Truth samples.
    pub truth: Vec<TruthSample>,
    /// Keep full [`GyroSample`]s (memory heavy at 100 Hz).
    pub keep_gyro: bool,
}

impl MemoryRecorder {
    /// Raw gyro rate per interval, °/h: `pulses · q / Δt` (1 °/h = 1 arcsec/s).
    pub fn rate_dph(&self, spec: &DatasetSpec) -> Vec<f64> {
        let k = spec.noise.pulse_equivalent_arcsec * spec.rates.gyro_hz_exact();
        self.pulses.iter().map(|&p| p as f64 * k).collect()
    }

    /// Oracle residual per interval, °/h: raw rate − reference rate − true drift (the stochastic
    /// noise and quantization that no compensator can remove).
    pub fn oracle_residual_dph(&self, spec: &DatasetSpec) -> Vec<f64> {
        let reference = reference_rate_dph(&spec.site);
        let k = spec.noise.pulse_equivalent_arcsec * spec.rates.gyro_hz_exact();
        self.pulses
            .iter()
            .zip(&self.drift_dph)
            .map(|(&p, &d)| p as f64 * k - reference - d)
            .collect()
    }
}

impl SampleSink for MemoryRecorder {
    fn gyro(&mut self, sample: &GyroSample) -> Result<(), SimError> {
        self.pulses.push(sample.pulses);
        self.drift_dph.push(sample.drift_dph);
        if self.keep_gyro {
            self.gyro.push(*sample);
        }
        Ok(())
    }
    fn thermometer(
        &mut self,
        which: Thermometer,
        t_ns: u64,
        celsius: f64,
        _variance: f64,
    ) -> Result<(), SimError> {
        let i = match which {
            Thermometer::CavityA => 0,
            Thermometer::CavityB => 1,
            Thermometer::Housing => 2,
        };
        self.thermometers[i].push((t_ns, celsius));
        Ok(())
    }
    fn photodiode(&mut self, t_ns: u64, volts: f64) -> Result<(), SimError> {
        self.photodiode.push((t_ns, volts));
        Ok(())
    }
    fn dither(&mut self, t_ns: u64, hz: f64) -> Result<(), SimError> {
        self.dither.push((t_ns, hz));
        Ok(())
    }
    fn truth(&mut self, sample: &TruthSample) -> Result<(), SimError> {
        self.truth.push(*sample);
        Ok(())
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Gyro samples produced.
    pub gyro_samples: u64,
    /// All samples produced (every topic).
    pub total_samples: u64,
    /// Reference (Earth) rate on the axis, °/h.
    pub reference_rate_dph: f64,
    /// Mode hops that occurred.
    pub mode_hops: u64,
}

/// Resolves the run duration: the override, else the spec's `duration`, else the profile's
/// length, else one hour.
pub(crate) fn run_duration_s(
    spec: &DatasetSpec,
    profile: &Profile,
    override_s: Option<f64>,
) -> Result<f64, SimError> {
    if let Some(d) = override_s {
        if d.is_nan() || d <= 0.0 {
            return Err(SimError::Invalid {
                key: "duration".into(),
                message: format!("must be positive, got {d} s"),
            });
        }
        if d > MAX_DURATION_S {
            return Err(SimError::Invalid {
                key: "duration".into(),
                message: format!("must be at most 365 d ({MAX_DURATION_S} s), got {d} s"),
            });
        }
        return Ok(d);
    }
    if !spec.duration.is_empty() {
        return parse_duration_s(&spec.duration).map_err(|message| SimError::Invalid {
            key: "duration".into(),
            message,
        });
    }
    let p = profile.duration_s();
    if p > MAX_DURATION_S {
        return Err(profile_too_long(p));
    }
    Ok(if p > 0.0 { p } else { 3600.0 })
}

/// Physical coefficients after the unit perturbation.
#[derive(Debug, Clone)]
struct Coeffs {
    spec: DatasetSpec,
}

impl Coeffs {
    fn new(spec: &DatasetSpec) -> Self {
        let mut s = spec.clone();
        let spread = spec.unit.spread;
        if spread > 0.0 {
            let mut rng = Rng::with_stream(spec.unit.seed, 0xC0EF);
            // The offset can take either sign from unit to unit.
            let g = rng.normal().clamp(-3.0, 3.0);
            s.drift.offset_dph += spread * g * s.drift.offset_dph.abs().max(0.01);
            let mut rel = |v: &mut f64, k: f64| {
                let g = rng.normal().clamp(-3.0, 3.0);
                *v *= (1.0 + k * spread * g).max(0.05);
            };
            let d = &mut s.drift;
            rel(&mut d.linear_dph_per_celsius, 1.0);
            rel(&mut d.quadratic_dph_per_celsius2, 1.0);
            rel(&mut d.rate_dph_per_celsius_per_min, 1.0);
            rel(&mut d.gradient_dph_per_celsius, 1.0);
            rel(&mut d.hysteresis_dph, 1.0);
            rel(&mut d.pzt_dph_per_mode2, 1.0);
            rel(&mut d.dither_dph_per_hz, 1.0);
            let p = &mut s.photodiode;
            rel(&mut p.linear_per_celsius, 1.0);
            rel(&mut p.quadratic_per_celsius2, 1.0);
            rel(&mut p.pzt_loss_per_mode2, 1.0);
            let di = &mut s.dither;
            rel(&mut di.tempco_ppm_per_celsius, 1.0);
            rel(&mut di.q_factor_ref, 1.0);
            rel(&mut di.nominal_hz, 0.02);
            let th = &mut s.thermal;
            rel(&mut th.case_tau_s, 0.5);
            rel(&mut th.block_a_tau_s, 0.5);
            rel(&mut th.block_b_tau_s, 0.5);
            rel(&mut th.optical_path_tau_s, 0.5);
            rel(&mut th.wheel_tau_s, 0.5);
            rel(&mut th.self_heating_celsius, 0.5);
            rel(&mut th.self_heating_optical_path_celsius, 0.5);
            rel(&mut s.pzt.modes_per_celsius, 0.5);
            rel(&mut s.drift.backscatter_dph_per_urad, 1.0);
            rel(&mut s.mirrors.offset_urad, 1.0);
            rel(&mut s.mirrors.tilt_per_gradient_urad_per_celsius, 1.0);
        }
        Self { spec: s }
    }
}

/// Exact first-order step of `x` towards `target` over a step whose decay factor is `decay`.
#[inline]
fn relax(x: &mut f64, target: f64, decay: f64) {
    *x = target + (*x - target) * decay;
}

fn decay(dt: f64, tau: f64) -> f64 {
    libm::exp(-dt / tau)
}

/// The thermal / optical / mechanical state, stepped at the physics rate.
struct Physics {
    c: Coeffs,
    profile: Profile,
    dt: f64,
    t: f64,
    unit_seed: u64,
    // decay factors
    k_air: f64,
    k_ctrl: f64,
    k_case: f64,
    k_op: f64,
    k_wheel: f64,
    k_jit: f64,
    k_creep: f64,
    k_sensor: [f64; 3],
    // state
    ctrl_err: f64,
    air: f64,
    case: f64,
    block: Block,
    op: f64,
    op_rate_per_s: f64,
    wheel: f64,
    sensor: [f64; 3],
    t_lock: f64,
    mode: i64,
    pzt: f64,
    hyst_z: f64,
    jitter: f64,
    creep_urad: f64,
    drift_dph: f64,
    hops: u64,
}

impl Physics {
    fn new(c: Coeffs, profile: Profile, dt: f64, rng: &mut Rng) -> Self {
        let s = &c.spec;
        let t0 = s.chamber.start_celsius;
        let th = &s.thermometers;
        let mut p = Self {
            k_air: decay(dt, s.chamber.air_tau_s),
            k_ctrl: decay(dt, s.chamber.control_noise_tau_s),
            k_case: decay(dt, s.thermal.case_tau_s),
            k_op: decay(dt, s.thermal.optical_path_tau_s),
            k_wheel: decay(dt, s.thermal.wheel_tau_s),
            k_jit: decay(dt, s.dither.jitter_tau_s),
            k_creep: decay(dt, s.mirrors.creep_tau_s),
            k_sensor: [
                decay(dt, th.cavity_a.tau_s),
                decay(dt, th.cavity_b.tau_s),
                decay(dt, th.housing.tau_s),
            ],
            ctrl_err: s.chamber.control_noise_celsius * rng.normal(),
            air: t0,
            case: t0,
            block: Block::new(&s.thermal, t0),
            op: t0,
            op_rate_per_s: 0.0,
            wheel: t0,
            sensor: [t0; 3],
            t_lock: t0,
            mode: 0,
            pzt: 0.0,
            hyst_z: t0,
            jitter: 0.0,
            creep_urad: 0.0,
            drift_dph: 0.0,
            hops: 0,
            unit_seed: s.unit.seed,
            c,
            profile,
            dt,
            t: 0.0,
        };
        p.jitter = p.jitter_sigma_hz() * rng.normal();
        // The mounts' creep state at power-on: a draw from its stationary distribution.
        p.creep_urad = p.c.spec.mirrors.creep_urad * rng.normal();
        p.update_drift();
        p
    }

    fn q_factor(&self) -> f64 {
        let d = &self.c.spec.dither;
        let dt = self.wheel - self.c.spec.drift.reference_celsius;
        d.q_factor_ref * libm::exp(-d.q_softening_per_celsius * dt)
    }

    fn dither_true_hz(&self) -> f64 {
        let d = &self.c.spec.dither;
        let dt = self.wheel - self.c.spec.drift.reference_celsius;
        d.nominal_hz
            * (1.0
                + 1e-6 * (d.tempco_ppm_per_celsius * dt + d.quadratic_ppm_per_celsius2 * dt * dt))
    }

    fn jitter_sigma_hz(&self) -> f64 {
        self.c.spec.dither.jitter_linewidth_fraction * self.dither_true_hz() / self.q_factor()
    }

    fn mode_bias_dph(&self) -> f64 {
        if self.mode == 0 {
            0.0
        } else {
            self.c.spec.drift.mode_hop_step_dph * keyed_normal(self.unit_seed, self.mode as u64)
        }
    }

    fn mode_gain(&self) -> f64 {
        if self.mode == 0 {
            0.0
        } else {
            self.c.spec.photodiode.mode_gain_sigma
                * keyed_normal(self.unit_seed ^ 0xA5A5_5A5A, self.mode as u64)
        }
    }

    fn step(&mut self, rng: &mut Rng) {
        let s = &self.c.spec;
        let th = &s.thermal;
        self.t += self.dt;
        let setpoint = self.profile.at(self.t);
        // Chamber air: set point through a lag, plus control error.
        let kc = self.k_ctrl;
        self.ctrl_err = kc * self.ctrl_err
            + s.chamber.control_noise_celsius * libm::sqrt(1.0 - kc * kc) * rng.normal();
        relax(&mut self.air, setpoint + self.ctrl_err, self.k_air);
        relax(&mut self.case, self.air, self.k_case);
        // The block: a diffusion chain between its two face mounts, heated by the discharge.
        self.block.step(self.case, self.dt);
        let op_target = self.block.interior_mean() + th.self_heating_optical_path_celsius;
        self.op_rate_per_s = (op_target - self.op) / th.optical_path_tau_s;
        relax(&mut self.op, op_target, self.k_op);
        relax(&mut self.wheel, self.block.at(0.5), self.k_wheel);
        // Sensor lags.
        let nodes = [self.block.face_a(), self.block.face_b(), self.case];
        for ((sensor, node), k) in self.sensor.iter_mut().zip(nodes).zip(self.k_sensor) {
            relax(sensor, node, k);
        }
        // Path-length control and mode hops.
        // Closed form of "reset by one mode while |p| > half": the fewest whole modes k that
        // bring p back into [-half, half] (half >= 0.5 is validated, so one k always does).
        let half = s.pzt.half_range_modes;
        let mut p = (self.op - self.t_lock) * s.pzt.modes_per_celsius - self.mode as f64;
        let k = if p > half {
            libm::ceil(p - half)
        } else if p < -half {
            -libm::ceil(-half - p)
        } else {
            0.0
        };
        if k != 0.0 {
            // Saturating casts: a non-physical jump cannot overflow (the run's finiteness guard
            // reports it).
            let k_i = k as i64;
            self.mode = self.mode.saturating_add(k_i);
            self.hops = self.hops.saturating_add(k_i.unsigned_abs());
            p -= k;
        }
        self.pzt = p;
        // Hysteresis play operator.
        let w = s.drift.hysteresis_width_celsius;
        // max/min rather than clamp: clamp panics on NaN bounds.
        self.hyst_z = self.hyst_z.max(self.op - w).min(self.op + w);
        // Dither drive jitter, its size set by the wheel's Q.
        let kj = self.k_jit;
        let sig = self.jitter_sigma_hz();
        self.jitter = kj * self.jitter + sig * libm::sqrt(1.0 - kj * kj) * rng.normal();
        // Mirror-mount creep.
        let kr = self.k_creep;
        self.creep_urad =
            kr * self.creep_urad + s.mirrors.creep_urad * libm::sqrt(1.0 - kr * kr) * rng.normal();
        self.update_drift();
    }

    fn update_drift(&mut self) {
        let d = &self.c.spec.drift;
        let dt = self.op - d.reference_celsius;
        let hyst = d.hysteresis_dph * (self.op - self.hyst_z) / d.hysteresis_width_celsius;
        self.drift_dph = d.offset_dph
            + d.linear_dph_per_celsius * dt
            + d.quadratic_dph_per_celsius2 * dt * dt
            + d.rate_dph_per_celsius_per_min * self.op_rate_per_s * 60.0
            + d.gradient_dph_per_celsius * self.block.internal_gradient()
            + hyst
            + d.pzt_dph_per_mode2 * self.pzt * self.pzt
            + self.mode_bias_dph()
            + d.dither_dph_per_hz * self.jitter
            + d.backscatter_dph_per_urad * self.tilt_urad();
    }

    /// Mirror tilt from alignment, µrad: bending by the internal gradient plus mount creep.
    fn tilt_urad(&self) -> f64 {
        self.c.spec.mirrors.tilt_per_gradient_urad_per_celsius * self.block.internal_gradient()
            + self.creep_urad
    }

    fn photodiode_volts(&self, rng: &mut Rng) -> f64 {
        let p = &self.c.spec.photodiode;
        let m = &self.c.spec.mirrors;
        let misalign = m.offset_urad + self.tilt_urad();
        let dt = self.op - self.c.spec.drift.reference_celsius;
        p.reference_volts
            * (1.0 + p.linear_per_celsius * dt + p.quadratic_per_celsius2 * dt * dt)
            * (1.0 - p.pzt_loss_per_mode2 * self.pzt * self.pzt)
            * (1.0 - m.intensity_loss_per_urad2 * misalign * misalign)
            * (1.0 + self.mode_gain())
            + p.noise_volts * rng.normal()
    }

    fn dither_read_hz(&self) -> f64 {
        quantize(
            self.dither_true_hz() + self.jitter,
            self.c.spec.dither.resolution_hz,
        )
    }

    fn thermometer(&self, i: usize, rng: &mut Rng) -> (f64, f64) {
        let th = &self.c.spec.thermometers;
        let t = [&th.cavity_a, &th.cavity_b, &th.housing][i];
        let v = self.sensor[i] + t.offset_celsius + t.noise_celsius * rng.normal();
        let var =
            t.noise_celsius * t.noise_celsius + t.resolution_celsius * t.resolution_celsius / 12.0;
        (quantize(v, t.resolution_celsius), var)
    }

    fn truth(&self, t_ns: u64) -> TruthSample {
        TruthSample {
            t_ns,
            drift_dph: self.drift_dph,
            optical_path_celsius: self.op,
            setpoint_celsius: self.profile.at(self.t),
            air_celsius: self.air,
            case_celsius: self.case,
            block_a_celsius: self.block.face_a(),
            block_b_celsius: self.block.face_b(),
            block_gradient_celsius: self.block.internal_gradient(),
            mirror_tilt_urad: self.tilt_urad(),
            wheel_celsius: self.wheel,
            pzt_modes: self.pzt,
            mode_index: self.mode,
            dither_jitter_hz: self.jitter,
        }
    }
}

/// Rounds to a resolution step; exact decimal steps (0.001) round through an integer divisor so
/// the result prints short.
pub(crate) fn quantize(x: f64, res: f64) -> f64 {
    if res <= 0.0 {
        return x;
    }
    let inv = 1.0 / res;
    let inv_r = libm::round(inv);
    if inv_r >= 1.0 && (inv - inv_r).abs() < 1e-9 * inv_r {
        libm::round(x * inv_r) / inv_r
    } else {
        libm::round(x / res) * res
    }
}

/// One flicker component: a Gauss–Markov process updated every `every` gyro steps.
struct Component {
    decay: f64,
    innovation: f64,
    x: f64,
    every: u64,
    countdown: u64,
}

/// The five-term stochastic rate noise.
struct Noise {
    white_sigma_dph: f64,
    flicker: Vec<Component>,
    flicker_sum: f64,
    rrw_sigma_dph: f64,
    rrw_dph: f64,
    rrw_every: u64,
    rrw_countdown: u64,
    ramp_dph_per_s: f64,
}

impl Noise {
    fn new(spec: &crate::spec::NoiseSpec, gyro_dt: f64, rng: &mut Rng) -> Self {
        let per_decade = spec.flicker_per_decade;
        // Validated: per_decade in 0.1..=100 and at most MAX_FLICKER_COMPONENTS; the min()
        // keeps an unvalidated spec from allocating without bound.
        let n = spec
            .flicker_components()
            .clamp(1.0, crate::spec::MAX_FLICKER_COMPONENTS as f64) as usize;
        let ratio = libm::pow(10.0, 1.0 / per_decade);
        let var = spec.bias_instability_dph * spec.bias_instability_dph * libm::log(ratio)
            / core::f64::consts::PI;
        let sigma = libm::sqrt(var);
        let mut flicker = Vec::with_capacity(n);
        let mut sum = 0.0;
        for k in 0..n {
            let tau = spec.flicker_min_tau_s * libm::pow(ratio, k as f64);
            // Held for at most a tenth of its correlation time between updates.
            let every = ((tau / 10.0) / gyro_dt).floor().max(1.0) as u64;
            let a = decay(every as f64 * gyro_dt, tau);
            let x = sigma * rng.normal();
            sum += x;
            flicker.push(Component {
                decay: a,
                innovation: sigma * libm::sqrt(1.0 - a * a),
                x,
                every,
                countdown: every,
            });
        }
        let rrw_every = (1.0 / gyro_dt).floor().max(1.0) as u64;
        Self {
            white_sigma_dph: 60.0 * spec.angle_random_walk_deg_per_sqrt_h / libm::sqrt(gyro_dt),
            flicker,
            flicker_sum: sum,
            rrw_sigma_dph: spec.rate_random_walk_deg_per_h_sqrt_h / 60.0
                * libm::sqrt(rrw_every as f64 * gyro_dt),
            rrw_dph: 0.0,
            rrw_every,
            rrw_countdown: rrw_every,
            ramp_dph_per_s: spec.rate_ramp_dph_per_h / 3600.0,
        }
    }

    /// Mean noise rate over the gyro interval ending at `t_s`, °/h.
    #[inline]
    fn next(&mut self, rng: &mut Rng, t_s: f64) -> f64 {
        let mut changed = false;
        for c in &mut self.flicker {
            c.countdown -= 1;
            if c.countdown == 0 {
                c.countdown = c.every;
                c.x = c.decay * c.x + c.innovation * rng.normal();
                changed = true;
            }
        }
        if changed {
            self.flicker_sum = self.flicker.iter().map(|c| c.x).sum();
        }
        self.rrw_countdown -= 1;
        if self.rrw_countdown == 0 {
            self.rrw_countdown = self.rrw_every;
            self.rrw_dph += self.rrw_sigma_dph * rng.normal();
        }
        self.white_sigma_dph * rng.normal()
            + self.flicker_sum
            + self.rrw_dph
            + self.ramp_dph_per_s * t_s
    }
}

/// Largest |angle| the pulse counter holds, pulses (2^53: exact in f64).
const MAX_ANGLE_PULSES: f64 = 9_007_199_254_740_992.0;

fn diverged(t_ns: u64, what: &'static str) -> SimError {
    SimError::Diverged {
        t_s: t_ns as f64 * 1e-9,
        what,
    }
}

/// Runs the model for `duration_override_s` (or the spec's length) with noise seed `seed`,
/// handing every sample to `sink` in time order; `progress` gets the completed fraction.
pub fn run_model(
    spec: &DatasetSpec,
    seed: u64,
    duration_override_s: Option<f64>,
    sink: &mut dyn SampleSink,
    progress: &mut dyn FnMut(f64),
) -> Result<RunSummary, SimError> {
    spec.validate()?;
    let profile = spec.chamber.profile()?;
    let duration_s = run_duration_s(spec, &profile, duration_override_s)?;
    let coeffs = Coeffs::new(spec);
    let r = &spec.rates;
    let (gyro_dt_ns, n_gyro, end_ns) = gyro_clock(r, duration_s)?;
    let gyro_dt = gyro_dt_ns as f64 * 1e-9;
    let phys_dt_ns = period_ns(r.physics_hz);

    let mut rng_noise = Rng::with_stream(seed, 1);
    let mut rng_read = Rng::with_stream(seed, 2);
    let mut rng_phys = Rng::with_stream(seed, 3);
    let mut rng_sens = Rng::with_stream(seed, 4);

    let mut phys = Physics::new(coeffs, profile, phys_dt_ns as f64 * 1e-9, &mut rng_phys);
    let mut noise = Noise::new(&spec.noise, gyro_dt, &mut rng_noise);
    let reference = reference_rate_dph(&spec.site);
    let pulses_per_dph = gyro_dt / spec.noise.pulse_equivalent_arcsec;

    let mut slow = SlowSensors::new(r);
    let mut phys_next = phys_dt_ns;
    let mut total: u64 = 0;

    let mut angle = 0.0f64;
    let mut counter = libm::floor(angle + rng_read.uniform()) as i64;
    let progress_every = (n_gyro / 200).max(1);
    progress(0.0);

    let mut k: u64 = 0;
    loop {
        let t_ns = k * gyro_dt_ns;
        if k > 0 {
            while phys_next <= t_ns {
                phys.step(&mut rng_phys);
                phys_next += phys_dt_ns;
                if !(phys.drift_dph.is_finite() && phys.op.is_finite() && phys.wheel.is_finite()) {
                    return Err(diverged(t_ns, "the thermal model or the drift"));
                }
            }
            let t_s = t_ns as f64 * 1e-9;
            let rate = reference + phys.drift_dph + noise.next(&mut rng_noise, t_s);
            angle += rate * pulses_per_dph;
            // The counter is an i64 read through f64: keep the angle where f64 counts exactly
            // (2^53 pulses), so `c - counter` cannot overflow and no pulse is lost.
            if !(angle.is_finite() && angle.abs() < MAX_ANGLE_PULSES) {
                return Err(diverged(t_ns, "the integrated gyro angle (pulse counter)"));
            }
            let c = libm::floor(angle + rng_read.uniform()) as i64;
            let sample = GyroSample {
                t_ns,
                interval_ns: gyro_dt_ns,
                pulses: c - counter,
                counter: c,
                true_angle_pulses: angle,
                drift_dph: phys.drift_dph,
            };
            counter = c;
            sink.gyro(&sample)?;
            total += 1;
        }
        total += slow.emit_due(t_ns, &mut phys, &mut rng_sens, sink)?;
        if k % progress_every == 0 && k > 0 {
            progress(k as f64 / n_gyro as f64);
        }
        if t_ns >= end_ns {
            break;
        }
        k += 1;
    }
    progress(1.0);
    Ok(RunSummary {
        duration_s: end_ns as f64 * 1e-9,
        gyro_samples: n_gyro,
        total_samples: total,
        reference_rate_dph: reference,
        mode_hops: phys.hops,
    })
}

/// The gyro's sample period (ns), its number of samples in `duration_s` and the run's end
/// (ns); an error when not one sample fits or the end overflows the nanosecond clock.
fn gyro_clock(r: &crate::spec::RatesSpec, duration_s: f64) -> Result<(u64, u64, u64), SimError> {
    let gyro_dt_ns = period_ns(r.gyro_hz);
    let gyro_dt = gyro_dt_ns as f64 * 1e-9;
    let n_gyro = (duration_s / gyro_dt).floor() as u64;
    if n_gyro == 0 {
        return Err(SimError::Invalid {
            key: "duration".into(),
            message: format!(
                "{duration_s} s is shorter than one gyro period ({gyro_dt} s at rates.gyro_hz = \
                 {} Hz), so no gyro sample would be written: lengthen duration or raise \
                 rates.gyro_hz",
                r.gyro_hz
            ),
        });
    }
    let end_ns = n_gyro
        .checked_mul(gyro_dt_ns)
        .filter(|&e| e <= i64::MAX as u64)
        .ok_or_else(|| SimError::Invalid {
            key: "duration".into(),
            message: format!(
                "{duration_s} s does not fit the nanosecond clock (at most {} s)",
                i64::MAX as f64 * 1e-9
            ),
        })?;
    Ok((gyro_dt_ns, n_gyro, end_ns))
}

/// The slower sensors' schedules, each (period ns, next time ns): thermometers, photodiode,
/// dither pick-off and truth.
struct SlowSensors {
    therm: (u64, u64),
    photodiode: (u64, u64),
    dither: (u64, u64),
    truth: (u64, u64),
}

impl SlowSensors {
    fn new(r: &crate::spec::RatesSpec) -> Self {
        SlowSensors {
            therm: (period_ns(r.thermometer_hz), 0),
            photodiode: (period_ns(r.photodiode_hz), 0),
            dither: (period_ns(r.dither_hz), 0),
            truth: (period_ns(r.truth_hz), 0),
        }
    }

    /// Writes every reading due at or before `t_ns`, in the order thermometers, photodiode,
    /// dither, truth; returns how many samples it wrote.
    fn emit_due(
        &mut self,
        t_ns: u64,
        phys: &mut Physics,
        rng_sens: &mut Rng,
        sink: &mut dyn SampleSink,
    ) -> Result<u64, SimError> {
        let mut total = 0;
        while self.therm.1 <= t_ns {
            for (i, which) in Thermometer::ALL.iter().enumerate() {
                let (v, var) = phys.thermometer(i, rng_sens);
                sink.thermometer(*which, self.therm.1, v, var)?;
                total += 1;
            }
            self.therm.1 += self.therm.0;
        }
        while self.photodiode.1 <= t_ns {
            let v = phys.photodiode_volts(rng_sens);
            sink.photodiode(self.photodiode.1, v)?;
            total += 1;
            self.photodiode.1 += self.photodiode.0;
        }
        while self.dither.1 <= t_ns {
            sink.dither(self.dither.1, phys.dither_read_hz())?;
            total += 1;
            self.dither.1 += self.dither.0;
        }
        while self.truth.1 <= t_ns {
            sink.truth(&phys.truth(self.truth.1))?;
            total += 1;
            self.truth.1 += self.truth.0;
        }
        Ok(total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn earth_rate_vertical_axis() {
        let site = crate::spec::SiteSpec {
            latitude_deg: 30.0,
            axis_azimuth_deg: 0.0,
            axis_elevation_deg: 90.0,
        };
        assert!((reference_rate_dph(&site) - EARTH_RATE_DPH * 0.5).abs() < 1e-9);
        let north = crate::spec::SiteSpec {
            latitude_deg: 60.0,
            axis_azimuth_deg: 0.0,
            axis_elevation_deg: 0.0,
        };
        assert!((reference_rate_dph(&north) - EARTH_RATE_DPH * 0.5).abs() < 1e-9);
    }

    #[test]
    fn quantize_prints_short() {
        assert_eq!(quantize(400.0123456, 0.001).to_string(), "400.012");
        assert_eq!(quantize(21.40, 0.0625), 21.375);
        assert_eq!(quantize(1.234, 0.0), 1.234);
    }

    fn run(
        toml_text: &str,
        duration_s: Option<f64>,
    ) -> Result<(RunSummary, MemoryRecorder), SimError> {
        let spec = DatasetSpec::from_toml_str(toml_text)?;
        let mut rec = MemoryRecorder::default();
        let summary = run_model(&spec, 7, duration_s, &mut rec, &mut |_| {})?;
        Ok((summary, rec))
    }

    fn invalid(r: Result<(RunSummary, MemoryRecorder), SimError>) -> (String, String) {
        match r {
            Err(SimError::Invalid { key, message }) => (key, message),
            Err(other) => panic!("expected Invalid, got {other}"),
            Ok((s, _)) => panic!("expected an error, got {s:?}"),
        }
    }

    #[test]
    fn duration_shorter_than_a_gyro_period_is_an_error() {
        let (key, message) = invalid(run("", Some(1e-3)));
        assert_eq!(key, "duration");
        assert!(message.contains("rates.gyro_hz"), "{message}");
        // One whole period is enough.
        let (s, rec) = run("", Some(0.01)).unwrap();
        assert_eq!((s.gyro_samples, rec.pulses.len()), (1, 1));
    }

    #[test]
    fn huge_duration_override_is_an_error_not_an_overflow() {
        for d in [1e12 * 86400.0, 1e300, f64::INFINITY] {
            let (key, message) = invalid(run("", Some(d)));
            assert_eq!(key, "duration", "{d}: {message}");
        }
        // A profile longer than the maximum, from many long holds.
        let holds = "[[chamber.segment]]\nhold = \"300d\"\n".repeat(2);
        let (key, message) = invalid(run(&holds, None));
        assert_eq!(key, "chamber.segment", "{message}");
    }

    #[test]
    fn mode_hops_are_closed_form_and_keep_the_pzt_in_range() {
        // 10 modes/°C over a 20 °C ramp: ~200 hops, each counted once, the PZT always within
        // ±half_range_modes and the mode index following the temperature monotonically.
        let text = "[unit]\nspread = 0\n[pzt]\nmodes_per_celsius = 10\nhalf_range_modes = 0.5\n\
                    [[chamber.segment]]\nramp_to_celsius = 40\nrate_celsius_per_min = 5\n";
        let (s, rec) = run(text, Some(3600.0)).unwrap();
        let last = rec.truth.last().unwrap();
        assert!(s.mode_hops > 150, "{}", s.mode_hops);
        assert_eq!(s.mode_hops, last.mode_index.unsigned_abs());
        for t in &rec.truth {
            assert!(t.pzt_modes.abs() <= 0.5 + 1e-12, "{t:?}");
            let expect = (t.optical_path_celsius - rec.truth[0].optical_path_celsius) * 10.0;
            assert!(
                (expect - t.mode_index as f64 - t.pzt_modes).abs() < 1e-6,
                "{t:?}"
            );
        }
    }

    #[test]
    fn a_wide_pzt_range_hops_rarely() {
        // The reviewer's case: 0.6 modes of half range, 1 mode/°C, a 20 °C ramp: a handful of
        // hops, not thousands (0.3 used to give 4451 and is now refused by validation).
        let text = "[pzt]\nhalf_range_modes = 0.6\nmodes_per_celsius = 1.0\n\
                    [[chamber.segment]]\nramp_to_celsius = 40\nrate_celsius_per_min = 5\n";
        let (s, _) = run(text, Some(4.0 * 3600.0)).unwrap();
        assert!(s.mode_hops < 100, "{}", s.mode_hops);
    }

    #[test]
    fn an_absurd_drift_is_an_error_not_an_overflow() {
        for text in [
            "[drift]\noffset_dph = 1e300\n",
            "[drift]\noffset_dph = -1e300\n",
        ] {
            match run(text, Some(10.0)) {
                Err(e @ SimError::Diverged { .. }) => {
                    assert!(e.to_string().contains("pulse counter"), "{e}")
                }
                other => panic!("{text}: {:?}", other.map(|r| r.0)),
            }
        }
    }
}
