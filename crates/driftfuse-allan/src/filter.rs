//! Noise parameters a navigation filter takes, from an Allan analysis (issue 22).
//!
//! A Kalman filter does not take an Allan plot: it takes a white-noise density, a bias model and
//! its correlation time. [`filter_params`] reads them from an [`AllanCurve`] (ADEV or OADEV) and
//! the [`Coefficients`] [`crate::fit_ieee`] fitted to it, and [`imu_yaml`] writes the Kalibr /
//! OpenVINS `imu.yaml` filters read. Everything is SI, with the unit in each name.
//!
//! **What each figure is** (`rate_hz` is the curve's sample rate, the log's):
//!
//! * White noise density, rad/s/sqrt(Hz) = the angle random walk N in rad/sqrt(s)
//!   ([`Coefficients::n_rad_rt_s`]): a white rate of one-sided PSD `N^2` has the Allan variance
//!   `N^2 / tau`. In the paper's units `N[deg/sqrt(h)] = 60 N[deg/s/sqrt(Hz)]` (checked by a
//!   test on white noise of known per-sample sigma). The discrete per-sample sigma at the log's
//!   rate is `density * sqrt(rate_hz)`, rad/s (Kalibr's `sigma_gd = sigma_g / sqrt(dt)`).
//! * Bias random walk, rad/s^2/sqrt(Hz) = the rate random walk K in rad/s^1.5
//!   ([`Coefficients::k_rad_s_rt_s`], Allan variance `K^2 tau / 3`); per sample
//!   `K * sqrt(1 / rate_hz)`, rad/s (Kalibr's `sigma_bgd = sigma_bg * sqrt(dt)`).
//! * Bias instability as a first-order Gauss-Markov process `db/dt = -b / tau_c + w`, stationary
//!   sigma `sigma` (rad/s), correlation time `tau_c` (s), driving PSD `2 sigma^2 / tau_c`. Its
//!   Allan variance ([`gauss_markov_avar`], exact for the continuous process, overlapping or
//!   not) is `(sigma^2 tau_c^2 / tau^2) (2 tau / tau_c - 3 + 4 e^(-tau/tau_c) - e^(-2 tau/tau_c))`:
//!   `2 sigma^2 tau / (3 tau_c)` (a rate random walk) for `tau << tau_c`, `2 sigma^2 tau_c / tau`
//!   (a white rate) for `tau >> tau_c`, and a peak of [`GM_PEAK_DEV_RATIO`] `sigma` (0.6174) at
//!   [`GM_PEAK_TAU_RATIO`] `tau_c` (1.8926), both computed numerically and checked in the tests.
//!
//! **The Gauss-Markov fit** ([`GmMethod::Fitted`]): the Allan variance is modelled as
//! `N_w^2 / tau + sigma^2 g(tau; tau_c) [+ K_w^2 tau / 3]` over the tau window (by default the
//! window the coefficients were fitted in, [`Coefficients::window`]; points with `edf >= 2`).
//! For each `tau_c` on a log grid (10 per decade, from a third of the window's smallest tau to
//! its largest) the three variances are solved by non-negative least squares, each residual
//! weighted relative to the variance with the 5 % model-error floor of the IEEE fit
//! ([`crate::fit::MODEL_ERROR_FLOOR`]); the best grid `tau_c` is refined by golden section on
//! `log tau_c`, and the weights recomputed from the model (3 passes). The `tau_c` is **not
//! identified** when the best one is at either end of the grid (the curve shows no hump inside
//! the window: a GM far longer than the window is a random walk there, far shorter a white
//! noise), when the GM variance comes out zero, or with fewer than 4 points; the fit then falls
//! back to [`GmMethod::FromBiasInstability`]: `sigma = sigma_A,min / 0.6174` and
//! `tau_c = tau_min / 1.8926` at the window's minimum deviation (the slope-line B reading,
//! `sigma_A,min = 0.6643 B`), the reason said in [`GaussMarkov::fallback_reason`]. That reading
//! takes the whole floor for the GM (white noise and random walk also lift it), so it leans
//! high in sigma, which is the safe side for a filter.
//!
//! **Confidence intervals** at [`FilterOptions::confidence`] (two-sided, default 0.95):
//!
//! * density and random walk: `value -/+ z sigma` from the coefficients' one-sigma
//!   uncertainties (normal `z`), the lower end clipped at 0. A K fitted to zero has as its
//!   uncertainty the one-sigma detection level, so its upper bound is not zero;
//! * Gauss-Markov, fitted: the curve's own intervals propagated by a seeded parametric
//!   resampling: each point's variance is redrawn from its chi-square distribution (its EDF,
//!   Wilson-Hilferty), the fit rerun ([`GM_CI_DRAWS`] draws), and the interval is the draws'
//!   quantiles. Neighbouring overlapping-ADEV points share most of their data, so the draws
//!   are correlated across tau: a Gaussian copula with correlation `r^d` between points `d`
//!   octaves apart ([`FilterOptions::gm_ci_octave_correlation`], default
//!   [`GM_CI_OCTAVE_CORRELATION`] = 0.7). Calibrated with `examples/gm_coverage.rs` on the
//!   white + random walk + Gauss-Markov series of the unit tests (sigma 1 deg/h, tau_c 300 s):
//!   independent draws held sigma on 8 of 12 seeds (1-12) and 34 of 40 (13-52); r = 0.7 on 11
//!   of 12 and 39 of 40, tau_c on 11 of 12 and 40 of 40, the sigma interval 55 % wider. With
//!   tau_c 60 s or 1000 s (seeds 13-36) independent draws already held sigma on 23 and 24 of
//!   24; r = 0.7 holds as many and is about 30 % wider there, the safe side for a filter;
//! * Gauss-Markov, fallback: sigma from the chi-square interval of the minimum point (its EDF),
//!   `tau_c` between the neighbouring taus over 1.8926 (the resolution of the tau grid).
//!
//! **Conservative values**: the upper confidence bound times [`FilterOptions::inflation`]
//! (default **1.0**, no inflation; Kalibr and allan_variance_ros users commonly inflate the
//! density by about 10 to cover unmodelled effects such as vibration and temperature; set it,
//! it is written into the YAML's comment). For `tau_c` the conservative value is the **lower**
//! bound, not inflated: a shorter correlation time means a faster-moving bias (driving PSD
//! `2 sigma^2 / tau_c`).
//!
//! **Writers**: [`FilterParams`] serializes to JSON with serde; [`imu_yaml`] writes the flat
//! Kalibr `imu.yaml` or the OpenVINS `kalibr_imu_chain.yaml` (`imu0:` nested) from a
//! [`GyroNoise`] (one axis, or the worst of several by [`worst_axis`]).

use statrs::distribution::{ContinuousCDF, Normal};

use crate::analyze::{AllanCurve, Point};
use crate::ci::chi2_bounds;
use crate::dev::Deviation;
use crate::error::{AllanError, Result};
use crate::fit::{
    Coefficients, FitConvention, FitOptions, RateUnit, FIT_POOR_RELATIVE_MISFIT, MODEL_ERROR_FLOOR,
};
use crate::synth::Rng;

mod yaml;
pub use yaml::{
    imu_yaml, worst_axis, AccelNoise, GyroNoise, ImuYamlOptions, YamlLayout, YamlValues,
};

/// `tau / tau_c` at which the Allan deviation of a first-order Gauss-Markov process peaks
/// (the maximum of `sqrt(h(x)) / x`, `h` the bracket of [`gauss_markov_avar`], by golden
/// section; checked in the tests).
pub const GM_PEAK_TAU_RATIO: f64 = 1.892_617_812_088_405_8;
/// The peak Allan deviation of a first-order Gauss-Markov process over its sigma.
pub const GM_PEAK_DEV_RATIO: f64 = 0.617_364_283_144_441_4;
/// Resampling draws behind the Gauss-Markov confidence interval (seeded, so the interval is
/// the same on every run).
pub const GM_CI_DRAWS: usize = 200;
/// Default [`FilterOptions::gm_ci_octave_correlation`] (calibrated: see its docs and
/// `examples/gm_coverage.rs`).
pub const GM_CI_OCTAVE_CORRELATION: f64 = 0.7;
/// Points with fewer equivalent degrees of freedom are left out of the Gauss-Markov fit.
const MIN_EDF: f64 = 2.0;
/// tau_c grid points per decade.
const GRID_PER_DECADE: f64 = 10.0;
/// Reweighting passes of the Gauss-Markov fit.
const PASSES: usize = 3;
const DEG: f64 = std::f64::consts::PI / 180.0;

/// Options of [`filter_params`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilterOptions {
    /// Two-sided confidence level of every interval, in (0, 1) (default 0.95: the
    /// conservative value is then a 97.5 % one-sided upper bound).
    pub confidence: f64,
    /// Factor the upper bound is multiplied by for the conservative value, >= 1 (default 1.0:
    /// none). Kalibr users commonly inflate the noise density by about 10.
    pub inflation: f64,
    /// Smallest tau of the Gauss-Markov fit, s; `None` (default): the coefficients' window.
    #[serde(default)]
    pub gm_tau_min_s: Option<f64>,
    /// Largest tau of the Gauss-Markov fit, s; `None` (default): the coefficients' window
    /// (`T / 10` unless the user set it).
    #[serde(default)]
    pub gm_tau_max_s: Option<f64>,
    /// Fit a rate random walk `K^2 tau / 3` beside the white noise and the Gauss-Markov term
    /// (default true).
    pub gm_random_walk: bool,
    /// Correlation, per octave of tau, between the chi-square draws of neighbouring points in
    /// the Gauss-Markov interval's resampling: points `d` octaves apart are drawn with
    /// correlation `r^d` (a Gaussian copula, AR(1) in log2 tau). Overlapping-ADEV estimates at
    /// nearby taus share most of their data; drawing them independently made the 95 % sigma
    /// interval hold the truth on 8 of 12 synthetic seeds. Default [`GM_CI_OCTAVE_CORRELATION`].
    #[serde(default = "default_octave_correlation")]
    pub gm_ci_octave_correlation: f64,
}

fn default_octave_correlation() -> f64 {
    GM_CI_OCTAVE_CORRELATION
}

impl Default for FilterOptions {
    fn default() -> Self {
        FilterOptions {
            confidence: 0.95,
            inflation: 1.0,
            gm_tau_min_s: None,
            gm_tau_max_s: None,
            gm_random_walk: true,
            gm_ci_octave_correlation: GM_CI_OCTAVE_CORRELATION,
        }
    }
}

/// A figure with its confidence interval and conservative value (units in the field name of
/// the [`FilterParams`] member holding it).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Estimate {
    /// Point estimate.
    pub value: f64,
    /// Lower confidence bound (never negative).
    pub ci_low: f64,
    /// Upper confidence bound.
    pub ci_high: f64,
    /// What a filter should be given: `ci_high * inflation` (for `tau_c`: `ci_low`).
    pub conservative: f64,
}

impl Estimate {
    fn upper(value: f64, ci_low: f64, ci_high: f64, inflation: f64) -> Estimate {
        Estimate {
            value,
            ci_low,
            ci_high,
            conservative: ci_high * inflation,
        }
    }

    fn scaled(self, f: f64) -> Estimate {
        Estimate {
            value: self.value * f,
            ci_low: self.ci_low * f,
            ci_high: self.ci_high * f,
            conservative: self.conservative * f,
        }
    }
}

/// How the Gauss-Markov parameters were obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum GmMethod {
    /// Fitted to the curve with a white (and random-walk) term, `tau_c` identified inside the
    /// window.
    Fitted,
    /// Read from the window's minimum deviation: `sigma = sigma_min / 0.6174`,
    /// `tau_c = tau_min / 1.8926`.
    FromBiasInstability,
}

/// The bias instability as a first-order Gauss-Markov process.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GaussMarkov {
    /// Stationary standard deviation of the bias, rad/s.
    pub sigma_rad_s: Estimate,
    /// Correlation time, s; its `conservative` is the lower bound.
    pub tau_c_s: Estimate,
    /// Fitted, or the fallback from the curve's minimum.
    pub method: GmMethod,
    /// Why the fit fell back (`None` when fitted).
    pub fallback_reason: Option<String>,
    /// Smallest tau of the points used, s.
    pub tau_min_s: f64,
    /// Largest tau of the points used, s.
    pub tau_max_s: f64,
    /// Points used.
    pub n_points: usize,
    /// The joint fit's white-noise density, rad/s/sqrt(Hz) (0 for the fallback): the white
    /// term that goes with this GM in a white + GM + random-walk filter model.
    pub white_rad_s_sqrt_hz: f64,
    /// The joint fit's random walk, rad/s^2/sqrt(Hz) (0 for the fallback or when not fitted).
    pub random_walk_rad_s2_sqrt_hz: f64,
    /// RMS of `sigma_obs / sigma_model - 1` over the points (`None` for the fallback).
    pub rms_relative_misfit: Option<f64>,
    /// The misfit exceeds [`FIT_POOR_RELATIVE_MISFIT`] (10 %): the white + GM (+ random walk)
    /// model does not describe the curve; do not trust these figures.
    pub fit_poor: bool,
    /// Fallback only: the minimum is the window's first or last point, so no floor is seen and
    /// sigma is an upper bound.
    pub at_window_edge: bool,
}

/// What a navigation filter needs from one gyro axis, SI throughout. See the module docs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilterParams {
    /// The log's sample rate, Hz (the discrete sigmas are at this rate).
    pub rate_hz: f64,
    /// Two-sided confidence level of the intervals.
    pub confidence: f64,
    /// The inflation applied to the upper bounds for the conservative values.
    pub inflation: f64,
    /// White noise density (angle random walk N), rad/s/sqrt(Hz).
    pub noise_density_rad_s_sqrt_hz: Estimate,
    /// Per-sample white noise sigma at `rate_hz`, rad/s: density * sqrt(rate_hz).
    pub noise_discrete_rad_s: Estimate,
    /// Bias random walk (rate random walk K), rad/s^2/sqrt(Hz).
    pub random_walk_rad_s2_sqrt_hz: Estimate,
    /// Per-sample bias random-walk step at `rate_hz`, rad/s: K * sqrt(1 / rate_hz).
    pub random_walk_discrete_rad_s: Estimate,
    /// The bias instability as a Gauss-Markov process.
    pub gauss_markov: GaussMarkov,
    /// The coefficients were flagged [`Coefficients::fit_poor`]: density and random walk come
    /// from a model that misses the curve.
    pub coefficients_fit_poor: bool,
    /// The curve the figures were read from.
    pub deviation: Deviation,
    /// The convention of the coefficients (IEEE 952).
    pub convention: FitConvention,
}

/// The Allan variance of a first-order Gauss-Markov process of stationary sigma `sigma` and
/// correlation time `tau_c_s` at `tau_s` (units of `sigma` squared). 0 for a non-positive
/// `tau_s` or `tau_c_s`.
pub fn gauss_markov_avar(tau_s: f64, sigma: f64, tau_c_s: f64) -> f64 {
    if !(tau_s > 0.0 && tau_c_s > 0.0) {
        return 0.0;
    }
    let x = tau_s / tau_c_s;
    sigma * sigma * gm_shape(x)
}

/// `h(x) / x^2`, `h(x) = 2x - 3 + 4 e^-x - e^-2x`: the GM Allan variance over sigma^2 at
/// `x = tau / tau_c`. A series below 0.5, where the closed form cancels.
fn gm_shape(x: f64) -> f64 {
    let h = if x < 0.5 {
        // h(x) = sum_{n >= 3} (-1)^n (4 - 2^n) x^n / n!
        let mut term = x * x / 2.0; // x^n / n! at n = 2
        let mut pow2 = 4.0; // 2^n at n = 2 (exact: the doubling is what powi(2, n) gives)
        let mut sum = 0.0;
        for n in 3..30 {
            term *= x / n as f64;
            pow2 *= 2.0;
            let c = 4.0 - pow2;
            let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
            sum += sign * c * term;
        }
        sum
    } else {
        2.0 * x - 3.0 + 4.0 * (-x).exp() - (-2.0 * x).exp()
    };
    h / (x * x)
}

/// Filter parameters of one gyro axis from its Allan `curve` (ADEV or OADEV, deviations in
/// `unit`) and the IEEE [`Coefficients`] fitted to it. See the module docs for every figure.
///
/// Errors: another deviation than ADEV/OADEV, a bad sample rate, options out of range, or no
/// point in the Gauss-Markov window.
pub fn filter_params(
    curve: &AllanCurve,
    coeffs: &Coefficients,
    unit: RateUnit,
    opts: &FilterOptions,
) -> Result<FilterParams> {
    if !matches!(curve.deviation, Deviation::Adev | Deviation::Oadev) {
        return Err(AllanError::Fit {
            reason: format!(
                "filter parameters read an Allan variance; got {} (analyse with oadev)",
                curve.deviation.name()
            ),
        });
    }
    let rate_hz = curve.rate_hz;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(AllanError::BadRate { rate_hz });
    }
    check_options(opts)?;
    check_identified(coeffs)?;
    let z = Normal::new(0.0, 1.0)
        .map(|n| n.inverse_cdf(0.5 + opts.confidence / 2.0))
        .unwrap_or(1.96);
    let normal = |v: f64, s: f64| {
        let s = s.max(0.0);
        Estimate::upper(v, (v - z * s).max(0.0), v + z * s, opts.inflation)
    };
    let density = normal(coeffs.n_rad_rt_s, coeffs.n_rad_rt_s_sigma);
    let walk = normal(coeffs.k_rad_s_rt_s, coeffs.k_rad_s_rt_s_sigma);
    let gauss_markov = gm_params(curve, coeffs, unit, opts)?;
    Ok(FilterParams {
        rate_hz,
        confidence: opts.confidence,
        inflation: opts.inflation,
        noise_density_rad_s_sqrt_hz: density,
        noise_discrete_rad_s: density.scaled(rate_hz.sqrt()),
        random_walk_rad_s2_sqrt_hz: walk,
        random_walk_discrete_rad_s: walk.scaled(1.0 / rate_hz.sqrt()),
        gauss_markov,
        coefficients_fit_poor: coeffs.fit_poor,
        deviation: curve.deviation,
        convention: coeffs.convention,
    })
}

/// Refuses a fit with no degrees of freedom left (no more points than non-zero terms): it
/// passes through its points exactly, its uncertainties come out zero, and an upper bound of
/// zero would tell a filter the gyro has no noise at all.
fn check_identified(c: &Coefficients) -> Result<()> {
    let active = [
        c.q_urad,
        c.n_deg_rt_h,
        c.b_deg_h,
        c.k_deg_h_rt_h,
        c.r_deg_h2,
    ]
    .iter()
    .filter(|v| **v > 0.0)
    .count();
    if c.n_points <= active {
        return Err(AllanError::Fit {
            reason: format!(
                "the IEEE fit has no degrees of freedom left ({} points for {active} non-zero terms), so it bounds nothing; a longer record or a wider fit window gives it some",
                c.n_points
            ),
        });
    }
    Ok(())
}

fn check_options(opts: &FilterOptions) -> Result<()> {
    if !(opts.confidence > 0.0 && opts.confidence < 1.0) {
        return Err(AllanError::BadOption {
            name: "confidence",
            reason: format!("{} is not inside (0, 1)", opts.confidence),
        });
    }
    if !(opts.inflation.is_finite() && opts.inflation >= 1.0) {
        return Err(AllanError::BadOption {
            name: "inflation",
            reason: format!(
                "{} is not a finite number >= 1 (1 is no inflation; a factor below 1 would make the conservative value optimistic)",
                opts.inflation
            ),
        });
    }
    let r = opts.gm_ci_octave_correlation;
    if !(r.is_finite() && (0.0..1.0).contains(&r)) {
        return Err(AllanError::BadOption {
            name: "gm_ci_octave_correlation",
            reason: format!("{r} is not in [0, 1)"),
        });
    }
    for (name, v) in [
        ("gm_tau_min_s", opts.gm_tau_min_s),
        ("gm_tau_max_s", opts.gm_tau_max_s),
    ] {
        if let Some(t) = v {
            if !(t.is_finite() && t >= 0.0) {
                return Err(AllanError::BadOption {
                    name,
                    reason: format!("{t} s is not a finite tau >= 0"),
                });
            }
        }
    }
    Ok(())
}

/// The tau window of the Gauss-Markov fit: the options', else the coefficients' (else, for
/// coefficients written before they carried a window, the default `T / 10`).
fn gm_window(curve: &AllanCurve, coeffs: &Coefficients, opts: &FilterOptions) -> (f64, f64) {
    let w = if coeffs.window.tau_max_s > 0.0 {
        coeffs.window
    } else {
        FitOptions::default().window(curve.duration_s)
    };
    (
        opts.gm_tau_min_s.unwrap_or(w.tau_min_s),
        opts.gm_tau_max_s.unwrap_or(w.tau_max_s),
    )
}

/// A Gauss-Markov result without its estimates: the window it was read from.
fn gm_base(taus: &[f64], method: GmMethod, reason: Option<String>) -> GaussMarkov {
    GaussMarkov {
        sigma_rad_s: Estimate::upper(0.0, 0.0, 0.0, 1.0),
        tau_c_s: Estimate::upper(0.0, 0.0, 0.0, 1.0),
        method,
        fallback_reason: reason,
        tau_min_s: taus[0],
        tau_max_s: *taus.last().unwrap_or(&taus[0]),
        n_points: taus.len(),
        white_rad_s_sqrt_hz: 0.0,
        random_walk_rad_s2_sqrt_hz: 0.0,
        rms_relative_misfit: None,
        fit_poor: false,
        at_window_edge: false,
    }
}

/// The fitted Gauss-Markov process with its confidence intervals.
fn gm_fitted(
    taus: &[f64],
    y: &[f64],
    edf: &[f64],
    with_k: bool,
    f: &GmFit,
    opts: &FilterOptions,
) -> GaussMarkov {
    let (s_ci, t_ci) = gm_ci(
        taus,
        y,
        edf,
        with_k,
        opts.confidence,
        opts.gm_ci_octave_correlation,
    );
    let sigma = f.s2.sqrt();
    // The draws' quantiles are of the draws, not of the point estimate; widen to hold it.
    let s_ci = [s_ci[0].min(sigma), s_ci[1].max(sigma)];
    let t_ci = [t_ci[0].min(f.tau_c), t_ci[1].max(f.tau_c)];
    let misfit = rms_misfit(taus, y, f);
    GaussMarkov {
        sigma_rad_s: Estimate::upper(sigma, s_ci[0], s_ci[1], opts.inflation),
        tau_c_s: Estimate {
            value: f.tau_c,
            ci_low: t_ci[0],
            ci_high: t_ci[1],
            conservative: t_ci[0],
        },
        white_rad_s_sqrt_hz: f.n2.sqrt(),
        random_walk_rad_s2_sqrt_hz: (3.0 * f.k2_3).sqrt(),
        rms_relative_misfit: Some(misfit),
        fit_poor: misfit > FIT_POOR_RELATIVE_MISFIT,
        ..gm_base(taus, GmMethod::Fitted, None)
    }
}

/// The fallback when the fit fails: sigma and tau_c read from the curve's minimum (the bias
/// instability's peak ratios), with `reason` kept.
fn gm_from_minimum(
    pts: &[&Point],
    taus: &[f64],
    rad_s: f64,
    reason: String,
    opts: &FilterOptions,
) -> Result<GaussMarkov> {
    let (i, p) = pts
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.dev.total_cmp(&b.1.dev))
        .map(|(i, p)| (i, **p))
        .ok_or_else(|| AllanError::Fit {
            reason: "no point in the Gauss-Markov window".into(),
        })?;
    let (ci_low, ci_high) = chi2_bounds(p.dev, p.edf, opts.confidence);
    let s = rad_s / GM_PEAK_DEV_RATIO;
    let t_lo = if i > 0 { taus[i - 1] } else { p.tau_s };
    let t_hi = taus.get(i + 1).copied().unwrap_or(p.tau_s);
    Ok(GaussMarkov {
        sigma_rad_s: Estimate::upper(p.dev * s, ci_low * s, ci_high * s, opts.inflation),
        tau_c_s: Estimate {
            value: p.tau_s / GM_PEAK_TAU_RATIO,
            ci_low: t_lo / GM_PEAK_TAU_RATIO,
            ci_high: t_hi / GM_PEAK_TAU_RATIO,
            conservative: t_lo / GM_PEAK_TAU_RATIO,
        },
        at_window_edge: i == 0 || i + 1 == pts.len(),
        ..gm_base(taus, GmMethod::FromBiasInstability, Some(reason))
    })
}

fn gm_params(
    curve: &AllanCurve,
    coeffs: &Coefficients,
    unit: RateUnit,
    opts: &FilterOptions,
) -> Result<GaussMarkov> {
    let (lo, hi) = gm_window(curve, coeffs, opts);
    let pts: Vec<&Point> = curve
        .points
        .iter()
        .filter(|p| {
            p.tau_s >= lo
                && p.tau_s <= hi
                && p.tau_s > 0.0
                && p.edf >= MIN_EDF
                && p.dev > 0.0
                && p.dev.is_finite()
        })
        .collect();
    if pts.is_empty() {
        return Err(AllanError::Fit {
            reason: format!(
                "no point with edf >= {MIN_EDF} in the Gauss-Markov window {lo:.4e} s <= tau <= {hi:.4e} s; widen it or record longer"
            ),
        });
    }
    let rad_s = unit.dph_per_unit() * DEG / 3600.0; // rad/s per unit
    let taus: Vec<f64> = pts.iter().map(|p| p.tau_s).collect();
    let y: Vec<f64> = pts.iter().map(|p| (p.dev * rad_s).powi(2)).collect();
    let edf: Vec<f64> = pts.iter().map(|p| p.edf).collect();
    let with_k = opts.gm_random_walk;
    let fitted = if pts.len() < 4 {
        Err(format!("{} points in the window (need 4)", pts.len()))
    } else {
        fit_gm(&taus, &y, &edf, with_k)
    };
    match fitted {
        Ok(f) => Ok(gm_fitted(&taus, &y, &edf, with_k, &f, opts)),
        Err(reason) => gm_from_minimum(&pts, &taus, rad_s, reason, opts),
    }
}

/// One Gauss-Markov fit: variances of the white, GM and random-walk terms (rad/s)^2 * s^p.
#[derive(Debug, Clone, Copy)]
struct GmFit {
    /// N^2 (coefficient of 1 / tau).
    n2: f64,
    /// sigma^2 (coefficient of the GM shape).
    s2: f64,
    /// K^2 / 3 (coefficient of tau).
    k2_3: f64,
    tau_c: f64,
    cost: f64,
}

impl GmFit {
    fn model(&self, tau: f64) -> f64 {
        self.n2 / tau + self.s2 * gm_shape(tau / self.tau_c) + self.k2_3 * tau
    }
}

fn rms_misfit(taus: &[f64], y: &[f64], f: &GmFit) -> f64 {
    let s: f64 = taus
        .iter()
        .zip(y)
        .map(|(&t, &v)| ((v / f.model(t)).sqrt() - 1.0).powi(2))
        .sum();
    (s / taus.len() as f64).sqrt()
}

/// Weighted NNLS of `y` on the columns 1/tau, g(tau; tau_c) [, tau] at fixed `tau_c`: the
/// weighted Gram matrix is formed once and every subset of columns solved from it (the
/// non-negative solution of least cost wins), so a call allocates nothing; it runs some
/// 10^5 times per curve (grid, golden section and the interval's draws).
fn solve_at(taus: &[f64], y: &[f64], w: &[f64], tau_c: f64, with_k: bool) -> Option<GmFit> {
    let cols = if with_k { 3 } else { 2 };
    let mut g = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    let mut bb = 0.0;
    for ((&t, &v), &wi) in taus.iter().zip(y).zip(w) {
        let a = [wi / t, wi * gm_shape(t / tau_c), wi * t];
        let b = v * wi;
        for i in 0..3 {
            r[i] += a[i] * b;
            for j in 0..3 {
                g[i][j] += a[i] * a[j];
            }
        }
        bb += b * b;
    }
    let mut best: Option<GmFit> = None;
    for mask in 1u32..(1 << cols) {
        let mut idx = [0usize; 3];
        let mut k = 0;
        for j in 0..cols {
            if mask & (1 << j) != 0 {
                idx[k] = j;
                k += 1;
            }
        }
        if taus.len() < k {
            continue;
        }
        let Some(xs) = gram_solve(&g, &r, &idx[..k]) else {
            continue;
        };
        if xs[..k].iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            continue;
        }
        // |b - A x|^2 = b.b - 2 x.(A^T b) + x^T G x
        let mut cost = bb;
        for p in 0..k {
            cost -= 2.0 * xs[p] * r[idx[p]];
            for q in 0..k {
                cost += xs[p] * xs[q] * g[idx[p]][idx[q]];
            }
        }
        let cost = cost.max(0.0);
        if best.as_ref().is_none_or(|bst| cost < bst.cost) {
            let mut c = [0.0; 3];
            for p in 0..k {
                c[idx[p]] = xs[p];
            }
            best = Some(GmFit {
                n2: c[0],
                s2: c[1],
                k2_3: c[2],
                tau_c,
                cost,
            });
        }
    }
    best
}

/// The least-squares solution on the columns `idx` from the Gram matrix `g` and `A^T b` (`r`),
/// on unit-norm columns (Gaussian elimination with partial pivoting); `None` if singular.
fn gram_solve(g: &[[f64; 3]; 3], r: &[f64; 3], idx: &[usize]) -> Option<[f64; 3]> {
    let k = idx.len();
    let mut norms = [0.0f64; 3];
    for (p, &i) in idx.iter().enumerate() {
        norms[p] = g[i][i].sqrt();
        if !(norms[p].is_finite() && norms[p] > 0.0) {
            return None;
        }
    }
    let mut m = [[0.0f64; 4]; 3];
    for p in 0..k {
        for q in 0..k {
            m[p][q] = g[idx[p]][idx[q]] / (norms[p] * norms[q]);
        }
        m[p][3] = r[idx[p]] / norms[p];
    }
    for c in 0..k {
        let p = (c..k).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[p][c].abs() < 1e-12 {
            return None;
        }
        m.swap(c, p);
        let pivot = m[c];
        for (row_i, row) in m.iter_mut().enumerate().take(k) {
            if row_i != c {
                let f = row[c] / pivot[c];
                for col in c..4 {
                    row[col] -= f * pivot[col];
                }
            }
        }
    }
    let mut x = [0.0f64; 3];
    for p in 0..k {
        x[p] = m[p][3] / m[p][p] / norms[p];
    }
    Some(x)
}

/// Relative sqrt-weights from reference variances (the IEEE fit's `Relative` rule).
fn weights(refv: &[f64], edf: &[f64]) -> Vec<f64> {
    refv.iter()
        .zip(edf)
        .map(|(r, e)| 1.0 / (r * (2.0 / e.max(1.0) + MODEL_ERROR_FLOOR.powi(2)).sqrt()))
        .collect()
}

/// The white + GM (+ K) fit over a tau_c grid, refined, reweighted. `Err` says why `tau_c` was
/// not identified.
fn fit_gm(
    taus: &[f64],
    y: &[f64],
    edf: &[f64],
    with_k: bool,
) -> std::result::Result<GmFit, String> {
    let lo = (taus[0] / 3.0).ln();
    let hi = taus[taus.len() - 1].ln();
    let steps = ((hi - lo) / std::f64::consts::LN_10 * GRID_PER_DECADE)
        .ceil()
        .max(2.0) as usize;
    let grid: Vec<f64> = (0..=steps)
        .map(|i| lo + (hi - lo) * i as f64 / steps as f64)
        .collect();
    let mut refv = y.to_vec();
    let mut best: Option<(GmFit, usize)> = None;
    for _ in 0..PASSES {
        let w = weights(&refv, edf);
        let at = |lt: f64| solve_at(taus, y, &w, lt.exp(), with_k);
        let Some((i, g)) = grid
            .iter()
            .enumerate()
            .filter_map(|(i, &lt)| at(lt).map(|f| (i, f)))
            .min_by(|a, b| a.1.cost.total_cmp(&b.1.cost))
        else {
            return Err("no non-negative solution at any tau_c".into());
        };
        let f = if i > 0 && i < steps {
            golden(grid[i - 1], grid[i + 1], &at).unwrap_or(g)
        } else {
            g
        };
        refv = taus
            .iter()
            .zip(y)
            .map(|(&t, &v)| {
                let m = f.model(t);
                if m > 0.0 {
                    m
                } else {
                    v
                }
            })
            .collect();
        best = Some((f, i));
    }
    let (f, i) = best.ok_or("no fit")?;
    if i == 0 || i == steps {
        return Err(format!(
            "the best tau_c ({:.4e} s) is at the end of the grid {:.4e}..{:.4e} s: the curve shows no Gauss-Markov hump inside the window",
            f.tau_c,
            lo.exp(),
            hi.exp()
        ));
    }
    if f.s2 <= 0.0 {
        return Err("the fitted Gauss-Markov variance is zero".into());
    }
    Ok(f)
}

/// Golden-section minimum of the fit cost over `log tau_c` in `[a, b]`.
fn golden(mut a: f64, mut b: f64, at: &dyn Fn(f64) -> Option<GmFit>) -> Option<GmFit> {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let cost = |x: f64| at(x).map_or(f64::INFINITY, |f| f.cost);
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (cost(c), cost(d));
    for _ in 0..40 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = cost(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = cost(d);
        }
        // 1e-4 in ln tau_c: 0.01 %, far inside any interval the curve allows.
        if b - a < 1e-4 {
            break;
        }
    }
    at(0.5 * (a + b))
}

/// Confidence intervals of sigma and tau_c by seeded parametric resampling of the points'
/// chi-square distributions (Wilson-Hilferty): `([sigma_lo, sigma_hi], [tau_lo, tau_hi])`.
/// Draws whose `tau_c` is not identified keep their grid-end value (they widen the interval).
fn gm_ci(
    taus: &[f64],
    y: &[f64],
    edf: &[f64],
    with_k: bool,
    conf: f64,
    octave_r: f64,
) -> ([f64; 2], [f64; 2]) {
    use rayon::prelude::*;
    // Per point, the copula's correlation with the previous point (taus ascending).
    let rho: Vec<f64> = taus
        .iter()
        .enumerate()
        .map(|(i, &t)| match i {
            0 => 0.0,
            _ => octave_r.powf((t / taus[i - 1]).log2().abs()),
        })
        .collect();
    // One generator per draw, seeded from the draw's index: the draws run in parallel and the
    // interval is the same bytes for any thread count.
    let draws: Vec<Option<GmFit>> = (0..GM_CI_DRAWS as u64)
        .into_par_iter()
        .map(|d| {
            let mut rng = Rng::new(0x6a5_5ea4_c0de ^ d.wrapping_mul(0x9e37_79b9_7f4a_7c15));
            let mut z = 0.0f64;
            let yd: Vec<f64> = y
                .iter()
                .zip(edf)
                .zip(&rho)
                .map(|((&v, &e), &r_prev)| {
                    z = r_prev * z + (1.0 - r_prev * r_prev).sqrt() * rng.normal_polar();
                    let a = 2.0 / (9.0 * e);
                    let r = (1.0 - a + z * a.sqrt()).max(0.0).powi(3);
                    // The model error the weights allow for: a relative 5 % on top.
                    let m = (MODEL_ERROR_FLOOR * rng.normal_polar()).exp();
                    v * (r * m).max(1e-12)
                })
                .collect();
            match fit_gm(taus, &yd, edf, with_k) {
                Ok(f) => Some(f),
                // Not identified: the draw's unrefined best (grid end or zero sigma).
                Err(_) => grid_best(taus, &yd, edf, with_k),
            }
        })
        .collect();
    let mut sig: Vec<f64> = draws.iter().flatten().map(|f| f.s2.sqrt()).collect();
    let mut tc: Vec<f64> = draws.iter().flatten().map(|f| f.tau_c).collect();
    let p = (1.0 - conf) / 2.0;
    (quantiles(&mut sig, p), quantiles(&mut tc, p))
}

/// The best grid point of one unweighted-by-model pass (for draws the full fit rejects).
fn grid_best(taus: &[f64], y: &[f64], edf: &[f64], with_k: bool) -> Option<GmFit> {
    let w = weights(y, edf);
    let lo = (taus[0] / 3.0).ln();
    let hi = taus[taus.len() - 1].ln();
    (0..=20)
        .filter_map(|i| {
            solve_at(
                taus,
                y,
                &w,
                (lo + (hi - lo) * i as f64 / 20.0).exp(),
                with_k,
            )
        })
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
}

/// The `p` and `1 - p` quantiles of `v` (linear interpolation); `[NaN, NaN]` if empty.
fn quantiles(v: &mut [f64], p: f64) -> [f64; 2] {
    if v.is_empty() {
        return [f64::NAN, f64::NAN];
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let x = p * (v.len() - 1) as f64;
        let i = x.floor() as usize;
        let j = (i + 1).min(v.len() - 1);
        v[i] + (v[j] - v[i]) * (x - i as f64)
    };
    [q(p), q(1.0 - p)]
}

#[cfg(test)]
mod tests;
