//! Noise coefficients Q, N, B, K, R from an Allan curve.
//!
//! Two readings, for two purposes: the **slope-line B** (below) is the number that ranks
//! compensations; the **IEEE fit** describes the whole curve. On a drifting curve the fit's K and
//! R terms absorb the drift and its B comes out too small (on the simulator's raw 12 h runs,
//! zero or a few mdeg/h, the paper's figure for its *fused* gyro, while the flat bottom reads
//! the paper's raw 0.027 deg/h), and how much they absorb differs from one compensation to the
//! next, so the IEEE B is not comparable across compensations.
//!
//! **The fit window** ([`FitWindow`], from [`FitOptions::window`]) is the same for both
//! readings: `tau_min_s <= tau <= tau_max`, using only points with `edf >= min_edf` (default
//! 2). Its upper end is [`FitOptions::tau_max_s`] when that is given (`Some`): **used as given,
//! even past `T / 10`** (`T` the record length; `max_tau_fraction` then plays no part), for a
//! user who knows their curve; otherwise (`None`, the default) `max_tau_fraction * T` (default
//! `T / 10`). Its lower end is `tau_min_s`, 0 by default (the curve's smallest tau). Set it past
//! the range a low-pass filter or a quantiser distorts: on a phone gyro filtered before
//! decimation the taus below about 5 s are not the sensor's noise, and a fit that starts at
//! `tau0` is a fit to the filter (issue 19). Both outputs carry the window and say, end by end,
//! whether it came from the user or the default ([`WindowSource`]).
//!
//! **IEEE Std 952 NNLS.** The Allan variance is modelled as
//!
//! `sigma^2(tau) = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3 + R^2 tau^2 / 2`
//!
//! and fitted in the variance domain, non-negative in every term (exact NNLS: all 31 term
//! subsets are solved by Householder least squares and the best feasible one is kept), over the
//! window. **Weighting** ([`FitWeighting`], [`FitOptions::weighting`]):
//!
//! * `Relative` (the default): each residual is divided by the variance times
//!   `sqrt(2 / edf + f^2)`, `f` = [`MODEL_ERROR_FLOOR`] (5 %): a point's statistical spread plus
//!   a relative model error in quadrature, so the fit minimises a relative misfit in which no
//!   point counts for more than a 5 % measurement, as allan_variance_ros-like tools fit
//!   relative residuals. Why the
//!   default: a real curve never follows the model exactly, and the smallest taus carry EDFs of
//!   1e4 to 1e6; under EDF weighting a misfit of a few percent there (a filter, quantisation)
//!   outweighs the whole long-tau half of the curve. On a filtered phone gyro that returned
//!   N = 0 with a reduced chi-square of about 1100 and a B 4.5 times the published one; on an
//!   ADIS16405 quantised at 0.05 deg/s a B of 99.7 deg/h against 33 deg/h at the flat bottom.
//! * `Edf` (the rule before issue 19): each residual is divided by its standard deviation,
//!   `sd(sigma^2) = sqrt(2 / edf) sigma^2`, the maximum-likelihood weighting when the model is
//!   exact (synthetic curves, or a window that keeps only what the model describes).
//!
//! Either way the first pass uses the observed sigma^2, then the weights are recomputed from the
//! model's sigma^2 (iteratively reweighted, 4 passes) so that one low point at long tau cannot
//! drag the fit (the failure in the team's field notes). Uncertainties are the covariance of
//! the weighted least squares evaluated with each point's own variance `2 sigma^4 / edf` (the
//! plain covariance under `Edf`, the sandwich form under `Relative`), scaled by the reduced
//! chi-square when that exceeds 1; for a term fitted to zero the uncertainty is its one-sigma
//! detection level. Neighbouring overlapping-ADEV points are correlated, so treat the
//! uncertainties as indicative.
//!
//! **Goodness of fit.** [`Coefficients::reduced_chi2`] is, whatever the weighting, the
//! chi-square under the points' own EDF: `sum (edf / 2) ((sigma^2_obs - sigma^2_model) /
//! sigma^2_ref)^2 / (points - active terms)`, `sigma^2_ref` the model of the last reweighting
//! (so under `Edf` it is the weighted residual sum of squares over degrees of freedom, as
//! before). [`Coefficients::rms_relative_misfit`] is the RMS over the fitted points of
//! `sigma_obs / sigma_model - 1`, in the deviation domain. [`Coefficients::fit_poor`] is set
//! when **both** exceed their bounds, reduced chi-square > [`FIT_POOR_REDUCED_CHI2`] (10) and
//! misfit > [`FIT_POOR_RELATIVE_MISFIT`] (10 %): the chi-square alone flags every long record
//! (a harmless 1 % systematic misfit at edf 1e5 gives about 20), the misfit alone flags short
//! records whose last few points scatter by 20-30 % by chance; together they say that the
//! model misses the curve beyond its noise *and* by more than a tenth of the deviation. The fit
//! never hides this by zeroing a term silently: a poor fit is returned, flagged; move
//! `tau_min_s` past the distorted taus.
//!
//! **Conventions** ([`FitConvention`]): the IEEE fit takes ADEV or OADEV curves only
//! ([`fit_ieee`] refuses the others), so its figures follow IEEE Std 952 (`ieee952`);
//! `driftfuse allan --deviation mdev` analyses the MDEV for display but fits the OADEV of the
//! same samples. Some published analyses fit the ADEV model to the *modified* deviation and
//! report BI = min(fitted sigma) / 0.664; MDEV reads lower than OADEV (by 1/sqrt 2 for white
//! rate noise; OADEV/MDEV was 1.30-1.37 at 5-50 s on the phone data), so such figures are not
//! IEEE 952's. [`fit_slope_lines`] reads any curve it is given; on MDEV, HDEV, OHDEV or TDEV
//! its figures are the Allan-variance factors applied to that curve and say so
//! (`avar_model_on_other_deviation`).
//!
//! **Slope lines and the B that ranks** (MATLAB `allanvar` example style, with B read at the
//! flat bottom): [`fit_slope_lines`] reads the curve only inside the **same tau window** as the
//! IEEE fit (and never below `edf = 1`; [`FitOptions::terms`] and
//! [`FitOptions::weighting`] are not used).
//!
//! * **B is read at the flat bottom of the bathtub: the minimum of the deviation inside the
//!   window**, `B = sigma_min / sqrt(2 ln 2 / pi)` (= `sigma_min / 0.6643`, [`FLICKER_FACTOR`]),
//!   with the tau it was read at, the EDF of that point and its confidence interval
//!   (`ci_low`, `ci_high` of the point divided by the same factor, so `b_ci_deg_h` is at the
//!   confidence level the curve was analysed at). When the minimum is the first or the last
//!   point of the window (`b_at_window_edge`), the curve shows no bottom inside the window
//!   (typically still falling at `T / 10` under angle random walk): B is then an **upper
//!   bound**, not a reading of the floor.
//!
//!   Why not "the point whose local slope is closest to 0", as before: a slope of 0 is as much a
//!   maximum as a minimum. On compensated curves with a long-tau hump (residual thermal drift
//!   that the compensation turned into a bump, then the last few clusters falling again) it read
//!   the top of the hump: one sub-module got B = 0.0207 deg/h at tau = 8192 s, worse than raw,
//!   although its curve lay below raw's at every tau >= 256 s (issue 8). A maximum is never bias
//!   instability: flicker noise is a floor that the other terms only raise. The minimum rule is
//!   monotone (a curve below another at every tau gets a B no larger) and, restricted to the
//!   fit window, never reads the few-cluster points beyond `T / 10`. It picks the lowest of
//!   several noisy estimates, so it leans low by a fraction of the interval; the interval of
//!   the chosen point is reported so that rankings can treat overlaps as ties.
//! * Q, N, K, R keep the nearest-slope rule inside the window: at the window point whose local
//!   slope (central difference on log-log, one-sided at the window's ends) is closest to -1/2
//!   read N at tau = 1 s on the -1/2 line, at +1/2 read K at tau = 3 s; likewise Q at
//!   tau = sqrt 3 s on the -1 line and R at tau = sqrt 2 s on the +1 line. A term whose slope is
//!   not within 0.25 of the curve's is reported as absent (`None`).
// Index loops mirror the matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

use crate::analyze::{AllanCurve, Point};
use crate::dev::Deviation;
use crate::error::{AllanError, Result};

const DEG: f64 = std::f64::consts::PI / 180.0;
/// sqrt(2 ln 2 / pi), the flicker (bias instability) floor factor, 0.6643.
pub const FLICKER_FACTOR: f64 = 0.664_282_466_918_203_6;

/// The unit of the rate samples (deg/h by default, the paper's), from the shared vocabulary.
pub use driftfuse_core::units::RateUnit;

/// Options of the IEEE fit and of the slope-line reading: the tau window both read the curve
/// in (see the module docs for the window rule) and the IEEE fit's terms and weighting.
///
/// Serde: `tau_max_s` and `weighting` may be missing (or `tau_max_s` null), so options written
/// before they existed still load; a missing `weighting` is today's default, `relative`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitOptions {
    /// Smallest tau used, seconds. 0 (the default) means "from the curve's smallest tau" and is
    /// reported as [`WindowSource::Default`]; a positive value is the user's
    /// ([`WindowSource::User`]).
    pub tau_min_s: f64,
    /// Largest tau used, seconds. `None` (the default): `max_tau_fraction * T`. `Some(t)`: the
    /// user's bound, **used as given**, also past `max_tau_fraction * T` (the fraction then
    /// does not apply).
    #[serde(default)]
    pub tau_max_s: Option<f64>,
    /// Largest tau as a fraction of the record length when `tau_max_s` is `None` (default 0.1).
    pub max_tau_fraction: f64,
    /// Points with fewer equivalent degrees of freedom are left out (default 2).
    pub min_edf: f64,
    /// Which terms to fit, in the order Q, N, B, K, R (default all). Used by the IEEE fit only.
    pub terms: [bool; 5],
    /// How the IEEE fit weights each point's residual (default [`FitWeighting::Relative`]).
    #[serde(default)]
    pub weighting: FitWeighting,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            tau_min_s: 0.0,
            tau_max_s: None,
            max_tau_fraction: 0.1,
            min_edf: 2.0,
            terms: [true; 5],
            weighting: FitWeighting::default(),
        }
    }
}

impl FitOptions {
    /// The window these options give on a record `duration_s` long: the one both
    /// [`fit_ieee`] and [`fit_slope_lines`] read.
    pub fn window(&self, duration_s: f64) -> FitWindow {
        let (tau_max_s, tau_max_source) = match self.tau_max_s {
            Some(t) => (t, WindowSource::User),
            None => (self.max_tau_fraction * duration_s, WindowSource::Default),
        };
        FitWindow {
            tau_min_s: self.tau_min_s,
            tau_max_s,
            tau_min_source: if self.tau_min_s > 0.0 {
                WindowSource::User
            } else {
                WindowSource::Default
            },
            tau_max_source,
        }
    }
}

/// The relative model error `Relative` weighting adds (in quadrature) to each point's
/// statistical one: 5 %. It caps the weight of the huge-EDF small-tau points at that of a 5 %
/// measurement, while the few-EDF long-tau points keep their statistical weight. Measured on
/// synthetic white + flicker + random-walk curves (seeds 1-16), pure relative weighting put B
/// within 17 %, EDF weighting within 5.3 % and this floor within 9 %, and it keeps the filtered
/// and quantised curves' fits (the tests below).
pub const MODEL_ERROR_FLOOR: f64 = 0.05;

/// How the IEEE fit weights each point's residual (see the module docs for why `Relative` is
/// the default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum FitWeighting {
    /// Residual divided by the (model) variance times `sqrt(2 / edf + MODEL_ERROR_FLOOR^2)`:
    /// the statistical spread plus a 5 % relative model error, so no point is trusted to better
    /// than 5 % and the small-tau points cannot dictate the fit. The default.
    #[default]
    Relative,
    /// Residual divided by its standard deviation `sqrt(2 / edf) sigma^2`: the points with the
    /// most degrees of freedom (the smallest taus) dominate. The rule before issue 19.
    Edf,
}

/// The weighting a [`Coefficients`] written before the field existed was fitted with.
fn legacy_weighting() -> FitWeighting {
    FitWeighting::Edf
}

/// Where one end of a [`FitWindow`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowSource {
    /// The default rule: no lower bound, or `max_tau_fraction * T`.
    #[default]
    Default,
    /// Given in [`FitOptions`] (`tau_min_s > 0`, `tau_max_s` `Some`).
    User,
}

/// The tau window a fit read the curve in, as asked for (the points actually fitted may lie
/// inside it: see [`Coefficients::tau_min_s`]). All zeros, sources `default`, in output
/// written before the field existed.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct FitWindow {
    /// Smallest tau allowed, s (0: none).
    pub tau_min_s: f64,
    /// Largest tau allowed, s.
    pub tau_max_s: f64,
    /// Where `tau_min_s` came from.
    pub tau_min_source: WindowSource,
    /// Where `tau_max_s` came from.
    pub tau_max_source: WindowSource,
}

impl FitWindow {
    /// Whether `tau_s` lies inside the window (both ends included).
    pub fn contains(&self, tau_s: f64) -> bool {
        tau_s >= self.tau_min_s && tau_s <= self.tau_max_s
    }
}

/// Which convention a set of coefficients follows: what curve the Allan-variance model (or
/// the 0.6643 flicker factor) was applied to. See the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum FitConvention {
    /// The IEEE Std 952 model applied to an Allan variance (ADEV or OADEV): the standard's
    /// own figures. Always so for [`fit_ieee`]; [`fit_ieee_points`] assumes its points are
    /// Allan deviations. Also what output written before the field existed followed (the CLI
    /// and the pipeline fitted OADEV).
    #[default]
    Ieee952,
    /// The Allan-variance factors applied to another deviation (MDEV, HDEV, OHDEV, TDEV), as
    /// some published analyses do with MDEV: not IEEE 952 figures (MDEV reads lower than OADEV,
    /// by 1/sqrt 2 for white rate noise). Only [`fit_slope_lines`] produces it.
    AvarModelOnOtherDeviation,
}

impl FitConvention {
    /// The convention of coefficients read from a `deviation` curve.
    pub fn of(deviation: Deviation) -> FitConvention {
        match deviation {
            Deviation::Adev | Deviation::Oadev => FitConvention::Ieee952,
            _ => FitConvention::AvarModelOnOtherDeviation,
        }
    }
}

/// Reduced chi-square above which, together with [`FIT_POOR_RELATIVE_MISFIT`], an IEEE fit is
/// flagged [`Coefficients::fit_poor`]: a misfit ten times what the points' EDF allow, well past
/// what the correlation of overlapping points and approximate EDFs explain.
pub const FIT_POOR_REDUCED_CHI2: f64 = 10.0;

/// RMS relative misfit of the deviation (`sigma_obs / sigma_model - 1`) above which, together
/// with [`FIT_POOR_REDUCED_CHI2`], an IEEE fit is flagged [`Coefficients::fit_poor`]: 10 %, more
/// than conventions and reference implementations differ by, and more than a coefficient
/// read off such a model can be trusted to.
pub const FIT_POOR_RELATIVE_MISFIT: f64 = 0.10;

/// Which coefficient method produced a set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum FitMethod {
    /// IEEE Std 952 weighted NNLS (the full noise model).
    Ieee,
    /// Slope-line reading, B at the flat bottom (the B that ranks compensations).
    SlopeLine,
}

/// Coefficients of the IEEE fit, in the paper's units (Table 1) and SI, each with a one-sigma
/// uncertainty (`_sigma`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Coefficients {
    /// Always [`FitMethod::Ieee`].
    pub method: FitMethod,
    /// Angle quantization noise Q, microradians.
    pub q_urad: f64,
    /// Uncertainty of `q_urad`.
    pub q_urad_sigma: f64,
    /// Angle random walk N, deg/sqrt(h).
    pub n_deg_rt_h: f64,
    /// Uncertainty of `n_deg_rt_h`.
    pub n_deg_rt_h_sigma: f64,
    /// Bias instability B, deg/h.
    pub b_deg_h: f64,
    /// Uncertainty of `b_deg_h`.
    pub b_deg_h_sigma: f64,
    /// Rate random walk K, deg/h^1.5.
    pub k_deg_h_rt_h: f64,
    /// Uncertainty of `k_deg_h_rt_h`.
    pub k_deg_h_rt_h_sigma: f64,
    /// Rate ramp R, deg/h^2.
    pub r_deg_h2: f64,
    /// Uncertainty of `r_deg_h2`.
    pub r_deg_h2_sigma: f64,
    /// Q in rad.
    pub q_rad: f64,
    /// N in rad/sqrt(s).
    pub n_rad_rt_s: f64,
    /// B in rad/s.
    pub b_rad_s: f64,
    /// K in rad/s^1.5.
    pub k_rad_s_rt_s: f64,
    /// R in rad/s^2.
    pub r_rad_s2: f64,
    /// Uncertainty of `q_rad`.
    pub q_rad_sigma: f64,
    /// Uncertainty of `n_rad_rt_s`.
    pub n_rad_rt_s_sigma: f64,
    /// Uncertainty of `b_rad_s`.
    pub b_rad_s_sigma: f64,
    /// Uncertainty of `k_rad_s_rt_s`.
    pub k_rad_s_rt_s_sigma: f64,
    /// Uncertainty of `r_rad_s2`.
    pub r_rad_s2_sigma: f64,
    /// Smallest tau in the fit window, s.
    pub tau_min_s: f64,
    /// Largest tau in the fit window, s.
    pub tau_max_s: f64,
    /// Points fitted.
    pub n_points: usize,
    /// Chi-square of the fit under the points' own EDF over its degrees of freedom (points
    /// less active terms), whatever the weighting (see the module docs).
    pub reduced_chi2: f64,
    /// RMS over the fitted points of `sigma_obs / sigma_model - 1` (deviation domain); `None`
    /// in output written before the field existed.
    #[serde(default)]
    pub rms_relative_misfit: Option<f64>,
    /// The model misses the curve: `reduced_chi2 > FIT_POOR_REDUCED_CHI2` and
    /// `rms_relative_misfit > FIT_POOR_RELATIVE_MISFIT`. Do not quote these coefficients; move
    /// the window (`tau_min_s`) past what the model does not describe.
    #[serde(default)]
    pub fit_poor: bool,
    /// The window asked for, and where each end came from.
    #[serde(default)]
    pub window: FitWindow,
    /// How the residuals were weighted (`edf` in output written before the field existed).
    #[serde(default = "legacy_weighting")]
    pub weighting: FitWeighting,
    /// The curve fitted (`None` from [`fit_ieee_points`], and in older output).
    #[serde(default)]
    pub deviation: Option<Deviation>,
    /// The convention the figures follow (always [`FitConvention::Ieee952`]).
    #[serde(default)]
    pub convention: FitConvention,
}

impl Coefficients {
    /// The fitted Allan deviation at `tau_s`, in deg/h.
    pub fn model_dev_deg_h(&self, tau_s: f64) -> f64 {
        self.term_vars(tau_s).iter().sum::<f64>().sqrt()
    }

    /// Each term's Allan variance contribution at `tau_s`, (deg/h)^2, order Q, N, B, K, R
    /// (the asymptotes of the log-log plot are their square roots).
    pub fn term_vars(&self, tau_s: f64) -> [f64; 5] {
        let c = self.variance_coefficients();
        let f = basis(tau_s);
        [
            c[0] * f[0],
            c[1] * f[1],
            c[2] * f[2],
            c[3] * f[3],
            c[4] * f[4],
        ]
    }

    /// The variance-model coefficients c in (deg/h)^2 * s^p, for basis tau^-2, tau^-1, 1, tau, tau^2.
    pub fn variance_coefficients(&self) -> [f64; 5] {
        let q = self.q_urad * 1e-6 / DEG * 3600.0; // deg/h * s
        let n = self.n_deg_rt_h * 60.0; // deg/h * sqrt(s)
        let b = self.b_deg_h;
        let k = self.k_deg_h_rt_h / 60.0; // deg/h / sqrt(s)
        let r = self.r_deg_h2 / 3600.0; // deg/h / s
        [
            3.0 * q * q,
            n * n,
            FLICKER_FACTOR * FLICKER_FACTOR * b * b,
            k * k / 3.0,
            r * r / 2.0,
        ]
    }
}

/// Coefficients read by the slope-line method (see the module docs); `None` where the window
/// shows no such slope (or, for B, holds no point).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SlopeCoefficients {
    /// Always [`FitMethod::SlopeLine`].
    pub method: FitMethod,
    /// Q, microradians.
    pub q_urad: Option<f64>,
    /// N, deg/sqrt(h).
    pub n_deg_rt_h: Option<f64>,
    /// B, deg/h: the window's smallest deviation / 0.6643 (the flat bottom).
    pub b_deg_h: Option<f64>,
    /// Confidence interval `[low, high]` of `b_deg_h`, deg/h: the chosen point's `ci_low` and
    /// `ci_high` / 0.6643, at the confidence level the curve was analysed at.
    pub b_ci_deg_h: Option<[f64; 2]>,
    /// Equivalent degrees of freedom of the point B was read at.
    pub b_edf: Option<f64>,
    /// The minimum is the first or last point of the window: no bottom is seen inside it (the
    /// curve was still falling at the window's end, or rises from its start), so `b_deg_h` is
    /// an upper bound on bias instability. `false` when `b_deg_h` is `None`.
    pub b_at_window_edge: bool,
    /// K, deg/h^1.5.
    pub k_deg_h_rt_h: Option<f64>,
    /// R, deg/h^2.
    pub r_deg_h2: Option<f64>,
    /// tau (s) of the point each value was read at, order Q, N, B, K, R.
    pub tau_read_s: [Option<f64>; 5],
    /// Largest tau (s) the window allowed (`window.tau_max_s`, kept for older readers).
    pub window_tau_max_s: f64,
    /// The window read, and where each end came from.
    #[serde(default)]
    pub window: FitWindow,
    /// The curve read (`None` in output written before the field existed).
    #[serde(default)]
    pub deviation: Option<Deviation>,
    /// The convention the figures follow: [`FitConvention::Ieee952`] on ADEV or OADEV,
    /// [`FitConvention::AvarModelOnOtherDeviation`] on any other curve.
    #[serde(default)]
    pub convention: FitConvention,
}

fn basis(tau: f64) -> [f64; 5] {
    [1.0 / (tau * tau), 1.0 / tau, 1.0, tau, tau * tau]
}

/// Least squares by Householder QR on a column-scaled copy; `None` if rank deficient.
fn lstsq(a: &[Vec<f64>], b: &[f64]) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
    let rows = a.len();
    let k = a.first()?.len();
    if rows < k || k == 0 {
        return None;
    }
    let norms: Vec<f64> = (0..k)
        .map(|j| a.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt())
        .collect();
    if norms.iter().any(|&n| n == 0.0 || !n.is_finite()) {
        return None;
    }
    let mut m: Vec<Vec<f64>> = a
        .iter()
        .map(|r| r.iter().zip(&norms).map(|(v, n)| v / n).collect())
        .collect();
    let mut y = b.to_vec();
    for j in 0..k {
        let alpha: f64 = (j..rows).map(|i| m[i][j] * m[i][j]).sum::<f64>().sqrt();
        if alpha < 1e-12 {
            return None;
        }
        let sign = if m[j][j] >= 0.0 { 1.0 } else { -1.0 };
        let mut v: Vec<f64> = (j..rows).map(|i| m[i][j]).collect();
        v[0] += sign * alpha;
        let vn: f64 = v.iter().map(|x| x * x).sum();
        for c in j..k {
            let dot: f64 = (j..rows).map(|i| v[i - j] * m[i][c]).sum();
            let f = 2.0 * dot / vn;
            for i in j..rows {
                m[i][c] -= f * v[i - j];
            }
        }
        let dot: f64 = (j..rows).map(|i| v[i - j] * y[i]).sum();
        let f = 2.0 * dot / vn;
        for i in j..rows {
            y[i] -= f * v[i - j];
        }
    }
    // Back substitution for R x = Q^T y, and R^-1 for the covariance.
    let mut x = vec![0.0; k];
    for j in (0..k).rev() {
        let s: f64 = ((j + 1)..k).map(|c| m[j][c] * x[c]).sum();
        x[j] = (y[j] - s) / m[j][j];
    }
    let mut rinv = vec![vec![0.0; k]; k];
    for col in 0..k {
        for j in (0..=col).rev() {
            let e = if j == col { 1.0 } else { 0.0 };
            let s: f64 = ((j + 1)..=col).map(|c| m[j][c] * rinv[c][col]).sum();
            rinv[j][col] = (e - s) / m[j][j];
        }
    }
    // cov = R^-1 R^-T, then undo the column scaling.
    let mut cov = vec![vec![0.0; k]; k];
    for i in 0..k {
        for j in 0..k {
            let s: f64 = (0..k).map(|c| rinv[i][c] * rinv[j][c]).sum();
            cov[i][j] = s / (norms[i] * norms[j]);
        }
    }
    let x = x.iter().zip(&norms).map(|(v, n)| v / n).collect();
    Some((x, cov))
}

struct Wls {
    coef: [f64; 5],
    var: [f64; 5],
    rss: f64,
}

/// Weighted NNLS over the allowed terms, by enumeration of term subsets.
fn nnls(taus: &[f64], y: &[f64], w: &[f64], allowed: [bool; 5]) -> Option<Wls> {
    let mut best: Option<Wls> = None;
    for mask in 1u32..32 {
        let cols: Vec<usize> = (0..5)
            .filter(|&j| mask & (1 << j) != 0 && allowed[j])
            .collect();
        if cols.len() != mask.count_ones() as usize || cols.len() > taus.len() {
            continue;
        }
        let a: Vec<Vec<f64>> = taus
            .iter()
            .zip(w)
            .map(|(&t, &wi)| {
                let f = basis(t);
                cols.iter().map(|&j| f[j] * wi).collect()
            })
            .collect();
        let b: Vec<f64> = y.iter().zip(w).map(|(v, wi)| v * wi).collect();
        let Some((x, cov)) = lstsq(&a, &b) else {
            continue;
        };
        if x.iter().any(|&v| v < 0.0 || !v.is_finite()) {
            continue;
        }
        let rss: f64 = a
            .iter()
            .zip(&b)
            .map(|(r, bi)| {
                let p: f64 = r.iter().zip(&x).map(|(c, v)| c * v).sum();
                (bi - p).powi(2)
            })
            .sum();
        if best.as_ref().is_none_or(|bst| rss < bst.rss) {
            let mut coef = [0.0; 5];
            let mut var = [0.0; 5];
            for (i, &j) in cols.iter().enumerate() {
                coef[j] = x[i];
                var[j] = cov[i][i];
            }
            best = Some(Wls { coef, var, rss });
        }
    }
    best
}

/// Variances of the weighted least-squares coefficients of the terms `cols` (basis order),
/// for sqrt-weights `w` and weighted residuals of variance `d` (1 everywhere when `w` are
/// inverse standard deviations): the diagonal of the sandwich `C (A^T D A) C`,
/// `C = (A^T A)^-1`, of the weighted design `A`, computed on unit-norm columns. `None` if rank
/// deficient.
fn wls_var(taus: &[f64], w: &[f64], d: &[f64], cols: &[usize]) -> Option<Vec<f64>> {
    let k = cols.len();
    let a: Vec<Vec<f64>> = taus
        .iter()
        .zip(w)
        .map(|(&t, &wi)| {
            let f = basis(t);
            cols.iter().map(|&c| f[c] * wi).collect()
        })
        .collect();
    let norms: Vec<f64> = (0..k)
        .map(|j| a.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt())
        .collect();
    if norms.iter().any(|&n| n == 0.0 || !n.is_finite()) {
        return None;
    }
    let a: Vec<Vec<f64>> = a
        .iter()
        .map(|r| r.iter().zip(&norms).map(|(v, n)| v / n).collect())
        .collect();
    let (_, c) = lstsq(&a, &vec![0.0; taus.len()])?;
    let mut m = vec![vec![0.0; k]; k];
    for (row, &di) in a.iter().zip(d) {
        for i in 0..k {
            for j in 0..k {
                m[i][j] += di * row[i] * row[j];
            }
        }
    }
    Some(
        (0..k)
            .map(|i| {
                let mut s = 0.0;
                for p in 0..k {
                    for q in 0..k {
                        s += c[i][p] * m[p][q] * c[q][i];
                    }
                }
                s / (norms[i] * norms[i])
            })
            .collect(),
    )
}

/// The model variance at each tau for variance coefficients `coef`.
fn model_of(taus: &[f64], coef: &[f64; 5]) -> Vec<f64> {
    taus.iter()
        .map(|&t| basis(t).iter().zip(coef).map(|(a, c)| a * c).sum())
        .collect()
}

/// sqrt(c / k) and its one-sigma uncertainty from var(c).
fn root_with_sigma(c: f64, var_c: f64, k: f64) -> (f64, f64) {
    let v = (c / k).max(0.0).sqrt();
    let sc = var_c.max(0.0).sqrt();
    let sigma = if c > sc {
        sc / (2.0 * k * v)
    } else {
        ((c + sc) / k).sqrt() - v
    };
    (v, sigma)
}

/// IEEE NNLS fit of `curve` (ADEV or OADEV; samples in `unit`). See the module docs.
pub fn fit_ieee(curve: &AllanCurve, unit: RateUnit, opts: &FitOptions) -> Result<Coefficients> {
    if !matches!(curve.deviation, Deviation::Adev | Deviation::Oadev) {
        return Err(AllanError::Fit {
            reason: format!(
                "the IEEE model is for the Allan variance; got {} (analyse with oadev)",
                curve.deviation.name()
            ),
        });
    }
    let mut c = fit_ieee_points(&curve.points, curve.duration_s, unit, opts)?;
    c.deviation = Some(curve.deviation);
    Ok(c)
}

/// The five IEEE terms and their sigmas in the report's units (and SI), from the fitted
/// variance coefficients `c` (of tau^-2, tau^-1, tau^0, tau^1, tau^2 in (deg/h)^2) and their
/// variances, with the fit's summary.
fn ieee_coefficients(
    c: &[f64],
    var: &[f64],
    taus: &[f64],
    red: f64,
    misfit: f64,
    window: FitWindow,
    weighting: FitWeighting,
) -> Coefficients {
    let (q, sq) = root_with_sigma(c[0], var[0], 3.0); // deg/h * s
    let (n, sn) = root_with_sigma(c[1], var[1], 1.0); // deg/h * sqrt(s)
    let (b, sb) = root_with_sigma(c[2], var[2], FLICKER_FACTOR * FLICKER_FACTOR);
    let (k, sk) = root_with_sigma(c[3], var[3], 1.0 / 3.0); // deg/h / sqrt(s)
    let (r, sr) = root_with_sigma(c[4], var[4], 0.5); // deg/h / s
    let q_urad = q / 3600.0 * DEG * 1e6;
    let si = DEG / 3600.0; // deg/h -> rad/s
    Coefficients {
        method: FitMethod::Ieee,
        q_urad,
        q_urad_sigma: sq / 3600.0 * DEG * 1e6,
        n_deg_rt_h: n / 60.0,
        n_deg_rt_h_sigma: sn / 60.0,
        b_deg_h: b,
        b_deg_h_sigma: sb,
        k_deg_h_rt_h: k * 60.0,
        k_deg_h_rt_h_sigma: sk * 60.0,
        r_deg_h2: r * 3600.0,
        r_deg_h2_sigma: sr * 3600.0,
        q_rad: q * si,
        n_rad_rt_s: n * si,
        b_rad_s: b * si,
        k_rad_s_rt_s: k * si,
        r_rad_s2: r * si,
        q_rad_sigma: sq * si,
        n_rad_rt_s_sigma: sn * si,
        b_rad_s_sigma: sb * si,
        k_rad_s_rt_s_sigma: sk * si,
        r_rad_s2_sigma: sr * si,
        tau_min_s: taus.iter().copied().fold(f64::INFINITY, f64::min),
        tau_max_s: taus.iter().copied().fold(0.0, f64::max),
        n_points: taus.len(),
        reduced_chi2: red,
        rms_relative_misfit: Some(misfit),
        fit_poor: red > FIT_POOR_REDUCED_CHI2 && misfit > FIT_POOR_RELATIVE_MISFIT,
        window,
        weighting,
        deviation: None,
        convention: FitConvention::Ieee952,
    }
}

/// [`fit_ieee`] on bare points (Allan deviations, `dev` in `unit`) of a record `duration_s`
/// long; `deviation` is `None` in the result.
pub fn fit_ieee_points(
    points: &[Point],
    duration_s: f64,
    unit: RateUnit,
    opts: &FitOptions,
) -> Result<Coefficients> {
    let window = opts.window(duration_s);
    let u = unit.dph_per_unit();
    let sel: Vec<&Point> = points
        .iter()
        .filter(|p| {
            window.contains(p.tau_s) && p.edf >= opts.min_edf && p.dev > 0.0 && p.dev.is_finite()
        })
        .collect();
    if sel.len() < 2 {
        return Err(AllanError::Fit {
            reason: format!(
                "{} point(s) in the window {:.4e} s <= tau <= {:.4e} s with edf >= {} (need 2); use a longer record or widen the window",
                sel.len(),
                window.tau_min_s,
                window.tau_max_s,
                opts.min_edf
            ),
        });
    }
    let taus: Vec<f64> = sel.iter().map(|p| p.tau_s).collect();
    let y: Vec<f64> = sel.iter().map(|p| (p.dev * u).powi(2)).collect();
    let edf: Vec<f64> = sel.iter().map(|p| p.edf.max(1.0)).collect();
    // sqrt-weights from the reference variance r of each point.
    let weights = |refv: &[f64]| -> Vec<f64> {
        refv.iter()
            .zip(&edf)
            .map(|(r, e)| match opts.weighting {
                FitWeighting::Relative => 1.0 / (r * (2.0 / e + MODEL_ERROR_FLOOR.powi(2)).sqrt()),
                FitWeighting::Edf => (e / 2.0).sqrt() / r,
            })
            .collect()
    };
    let no_solution = || AllanError::Fit {
        reason: "no non-negative solution (all term subsets rank deficient)".into(),
    };
    let mut refv = y.clone();
    let mut w = weights(&refv);
    let mut last = None;
    for _ in 0..4 {
        let f = nnls(&taus, &y, &w, opts.terms).ok_or_else(no_solution)?;
        refv = model_of(&taus, &f.coef)
            .iter()
            .zip(&y)
            .map(|(m, yo)| if *m > 0.0 { *m } else { *yo })
            .collect();
        w = weights(&refv);
        last = Some(f);
    }
    let last = last.ok_or_else(no_solution)?;
    // Final fit, residuals and covariance at the final weights.
    let f = nnls(&taus, &y, &w, opts.terms).unwrap_or(last);
    let model = model_of(&taus, &f.coef);
    let active: Vec<usize> = (0..5).filter(|&j| f.coef[j] > 0.0).collect();
    let dof = sel.len().saturating_sub(active.len()).max(1);
    let chi2: f64 = (0..sel.len())
        .map(|i| edf[i] / 2.0 * ((y[i] - model[i]) / refv[i]).powi(2))
        .sum();
    let red = chi2 / dof as f64;
    let misfit = rms_relative_misfit(&y, &model);
    let var = term_variances(
        &taus,
        &w,
        &refv,
        &edf,
        &active,
        &f.var,
        &opts.terms,
        red.max(1.0),
    );
    Ok(ieee_coefficients(
        &f.coef,
        &var,
        &taus,
        red,
        misfit,
        window,
        opts.weighting,
    ))
}

/// Each term's coefficient variance at the final weights `w` (reference variances `refv`,
/// degrees of freedom `edf`), multiplied by `inflate` (the reduced chi-square, at least 1): a
/// fitted term's from the weighted least squares over the `active` terms (`fallback`, the
/// fit's own, when that is singular); an enabled term left at zero gets its detection level,
/// its variance were it added to the active set.
#[allow(clippy::too_many_arguments)]
fn term_variances(
    taus: &[f64],
    w: &[f64],
    refv: &[f64],
    edf: &[f64],
    active: &[usize],
    fallback: &[f64; 5],
    terms: &[bool; 5],
    inflate: f64,
) -> [f64; 5] {
    // Variance of each weighted residual under sd(sigma^2) = sqrt(2 / edf) sigma^2_ref.
    let d: Vec<f64> = (0..taus.len())
        .map(|i| w[i] * w[i] * 2.0 * refv[i] * refv[i] / edf[i])
        .collect();
    let mut var = [0.0; 5];
    let active_var = wls_var(taus, w, &d, active);
    for j in 0..5 {
        var[j] = if let Some(i) = active.iter().position(|&c| c == j) {
            active_var.as_ref().map_or(fallback[j], |v| v[i])
        } else if terms[j] {
            // Detection level: its variance when added to the active set (unconstrained).
            let mut cols = active.to_vec();
            cols.push(j);
            cols.sort_unstable();
            let i = cols.iter().position(|&c| c == j).unwrap_or(0);
            wls_var(taus, w, &d, &cols).map_or(0.0, |v| v[i])
        } else {
            0.0
        };
        var[j] *= inflate;
    }
    var
}

/// RMS of `sqrt(y / model) - 1` over the points: how far, relatively, the fitted deviation
/// curve is from the measured one (infinite where the model is not positive).
fn rms_relative_misfit(y: &[f64], model: &[f64]) -> f64 {
    let n = y.len().max(1);
    (y.iter()
        .zip(model)
        .map(|(yi, mi)| {
            let ratio = if *mi > 0.0 {
                (yi / mi).sqrt()
            } else {
                f64::INFINITY
            };
            (ratio - 1.0).powi(2)
        })
        .sum::<f64>()
        / n as f64)
        .sqrt()
}

/// Slope-line coefficients of `curve` (samples in `unit`), read inside the window of `opts`
/// (the IEEE fit's; see the module docs): B at the window's minimum, Q, N, K, R on the
/// nearest-slope rule. Meant for ADEV or OADEV; on another deviation the figures are the
/// Allan-variance factors applied to it, and `convention` says so.
pub fn fit_slope_lines(curve: &AllanCurve, unit: RateUnit, opts: &FitOptions) -> SlopeCoefficients {
    let u = unit.dph_per_unit();
    let window = opts.window(curve.duration_s);
    let min_edf = opts.min_edf.max(1.0);
    let pts: Vec<&Point> = curve
        .points
        .iter()
        .filter(|p| {
            window.contains(p.tau_s)
                && p.edf >= min_edf
                && p.dev > 0.0
                && p.dev.is_finite()
                && p.tau_s > 0.0
        })
        .collect();
    let lt: Vec<f64> = pts.iter().map(|p| p.tau_s.log10()).collect();
    let ls: Vec<f64> = pts.iter().map(|p| (p.dev * u).log10()).collect();
    let n = pts.len();
    let slope: Vec<f64> = (0..n)
        .map(|i| {
            if n < 2 {
                f64::NAN
            } else if i == 0 {
                (ls[1] - ls[0]) / (lt[1] - lt[0])
            } else if i == n - 1 {
                (ls[n - 1] - ls[n - 2]) / (lt[n - 1] - lt[n - 2])
            } else {
                (ls[i + 1] - ls[i - 1]) / (lt[i + 1] - lt[i - 1])
            }
        })
        .collect();
    // (target slope, tau where the line is read) -> sigma on the line at that tau (deg/h).
    let read = |target: f64, tau_ref: f64| -> Option<(f64, f64)> {
        let (i, d) = slope
            .iter()
            .enumerate()
            .filter(|(_, s)| s.is_finite())
            .map(|(i, s)| (i, (s - target).abs()))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        if d > 0.25 {
            return None;
        }
        let b = ls[i] - target * lt[i];
        Some((10f64.powf(target * tau_ref.log10() + b), pts[i].tau_s))
    };
    let q = read(-1.0, 3f64.sqrt()); // sigma = sqrt3 Q / tau -> Q at tau = sqrt 3
    let nn = read(-0.5, 1.0);
    let k = read(0.5, 3.0);
    let r = read(1.0, 2f64.sqrt());
    // B: the flat bottom, the window's minimum (first one on ties).
    let bottom = pts
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.dev.total_cmp(&b.1.dev));
    let b_point = bottom.map(|(_, p)| *p);
    let b_at_window_edge = bottom.is_some_and(|(i, _)| i == 0 || i + 1 == n);
    let b_scale = u / FLICKER_FACTOR;
    SlopeCoefficients {
        method: FitMethod::SlopeLine,
        q_urad: q.map(|(v, _)| v / 3600.0 * DEG * 1e6),
        n_deg_rt_h: nn.map(|(v, _)| v / 60.0),
        b_deg_h: b_point.map(|p| p.dev * b_scale),
        b_ci_deg_h: b_point.map(|p| [p.ci_low * b_scale, p.ci_high * b_scale]),
        b_edf: b_point.map(|p| p.edf),
        b_at_window_edge,
        k_deg_h_rt_h: k.map(|(v, _)| v * 60.0),
        r_deg_h2: r.map(|(v, _)| v * 3600.0),
        tau_read_s: [
            q.map(|(_, t)| t),
            nn.map(|(_, t)| t),
            b_point.map(|p| p.tau_s),
            k.map(|(_, t)| t),
            r.map(|(_, t)| t),
        ],
        window_tau_max_s: window.tau_max_s,
        window,
        deviation: Some(curve.deviation),
        convention: FitConvention::of(curve.deviation),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(f: impl Fn(f64) -> f64) -> Vec<Point> {
        (0..14)
            .map(|k| {
                let tau = 0.1 * 2f64.powi(k);
                let dev = f(tau);
                Point {
                    tau_s: tau,
                    m: 1 << k,
                    n: 1000,
                    dev,
                    ci_low: dev * 0.9,
                    ci_high: dev * 1.1,
                    edf: 100.0,
                    alpha: 0,
                }
            })
            .collect()
    }

    #[test]
    fn exact_model_is_recovered() {
        // N = 0.01 deg/rt h (0.6 deg/h rt s), B = 0.02 deg/h
        let c = [0.0, 0.36, FLICKER_FACTOR.powi(2) * 4e-4, 0.0, 0.0];
        let p = pts(|t| (c[1] / t + c[2]).sqrt());
        let f = fit_ieee_points(&p, 1e6, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
        assert!((f.n_deg_rt_h / 0.01 - 1.0).abs() < 1e-6, "{f:?}");
        assert!((f.b_deg_h / 0.02 - 1.0).abs() < 1e-6, "{f:?}");
        assert!(f.k_deg_h_rt_h < 1e-6 && f.r_deg_h2 < 1e-6);
        assert!((f.model_dev_deg_h(1.0) - (0.36f64 + c[2]).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn units_convert() {
        assert!((RateUnit::RAD_PER_S.dph_per_unit() - 206264.80624709636).abs() < 1e-6);
        assert_eq!("deg/s".parse::<RateUnit>().unwrap(), RateUnit::DEG_PER_S);
    }
    /// An OADEV curve at octave taus 1, 2, 4, ... s of a record `duration_s` long, with the
    /// EDF of white FM (about T / tau) and chi-square 68.3 % intervals.
    fn curve_of(devs: &[f64], duration_s: f64) -> AllanCurve {
        let points = devs
            .iter()
            .enumerate()
            .map(|(k, &dev)| {
                let tau = 2f64.powi(k as i32);
                let edf = (duration_s / tau).max(1.0);
                let (ci_low, ci_high) = crate::ci::chi2_bounds(dev, edf, 0.683);
                Point {
                    tau_s: tau,
                    m: 1 << k,
                    n: (duration_s - 2.0 * tau).max(2.0) as usize,
                    dev,
                    ci_low,
                    ci_high,
                    edf,
                    alpha: 0,
                }
            })
            .collect();
        AllanCurve {
            deviation: Deviation::Oadev,
            rate_hz: 1.0,
            n_samples: duration_s as usize,
            n_used: duration_s as usize,
            segments: 1,
            duration_s,
            points,
        }
    }

    /// A compensated curve of issue 8, taus 1 .. 32768 s: angle random walk falls to a flat
    /// bottom of 0.0113 at 256 s, residual drift makes a hump of 0.0207 at 8192 s (its central
    /// slope exactly 0), and the last points fall again.
    const HUMP: [f64; 16] = [
        0.100, 0.071, 0.050, 0.036, 0.026, 0.019, 0.0145, 0.0122, 0.0113, 0.0115, 0.0125, 0.0145,
        0.0185, 0.0207, 0.0185, 0.0150,
    ];
    /// The raw curve: above `HUMP` at every tau, bottom 0.0140 at 512 s, then thermal drift.
    const RAW: [f64; 16] = [
        0.100, 0.071, 0.050, 0.036, 0.027, 0.020, 0.0160, 0.0145, 0.0141, 0.0140, 0.0150, 0.0175,
        0.0220, 0.0290, 0.0380, 0.0500,
    ];
    /// Long enough that every tau of the curves lies inside T / 10.
    const T_LONG_S: f64 = 400_000.0;

    #[test]
    fn b_is_read_at_the_flat_bottom_not_the_hump_top() {
        let curve = curve_of(&HUMP, T_LONG_S);
        let s = fit_slope_lines(&curve, RateUnit::DEG_PER_H, &FitOptions::default());
        let b = s.b_deg_h.expect("a B");
        assert!((b - 0.0113 / FLICKER_FACTOR).abs() < 1e-12, "{s:?}");
        assert_eq!(s.tau_read_s[2], Some(256.0), "{s:?}");
        assert!(
            !s.b_at_window_edge,
            "the bottom is inside the window: {s:?}"
        );
        let p = curve.points[8];
        let [lo, hi] = s.b_ci_deg_h.expect("a CI");
        assert!((lo - p.ci_low / FLICKER_FACTOR).abs() < 1e-15);
        assert!((hi - p.ci_high / FLICKER_FACTOR).abs() < 1e-15);
        assert!(lo < b && b < hi);
        assert_eq!(s.b_edf, Some(p.edf));
        // The hump top is where the old nearest-zero-slope rule read B (0.0207 / 0.6643).
        assert!(b < 0.0207 / FLICKER_FACTOR * 0.6);
    }

    #[test]
    fn a_curve_below_another_gets_a_lower_b() {
        let opts = FitOptions::default();
        for (low, high) in [(HUMP, RAW), (HUMP.map(|v| v * 0.9), HUMP)] {
            assert!(low.iter().zip(&high).all(|(l, h)| l <= h));
            let bl = fit_slope_lines(&curve_of(&low, T_LONG_S), RateUnit::DEG_PER_H, &opts);
            let bh = fit_slope_lines(&curve_of(&high, T_LONG_S), RateUnit::DEG_PER_H, &opts);
            assert!(bl.b_deg_h < bh.b_deg_h, "{bl:?}\n{bh:?}");
        }
        let raw = fit_slope_lines(&curve_of(&RAW, T_LONG_S), RateUnit::DEG_PER_H, &opts);
        assert!((raw.b_deg_h.unwrap() - 0.0140 / FLICKER_FACTOR).abs() < 1e-12);
    }

    #[test]
    fn points_beyond_the_window_are_ignored() {
        // T = 20000 s: the window ends at 2000 s (1024 s is its last octave tau), so neither the
        // hump nor a spuriously low last point can be read.
        let mut devs = HUMP;
        devs[15] = 0.001;
        let curve = curve_of(&devs, 20_000.0);
        let s = fit_slope_lines(&curve, RateUnit::DEG_PER_H, &FitOptions::default());
        assert_eq!(s.window_tau_max_s, 2000.0);
        assert_eq!(s.tau_read_s[2], Some(256.0), "{s:?}");
        assert!(s.tau_read_s.iter().flatten().all(|&t| t <= 2000.0), "{s:?}");
        // Cut the window before the bottom: B comes from its last point and is flagged as an
        // upper bound (the curve is still falling there).
        let opts = FitOptions {
            tau_max_s: Some(64.0),
            ..FitOptions::default()
        };
        let s = fit_slope_lines(&curve, RateUnit::DEG_PER_H, &opts);
        assert_eq!(s.tau_read_s[2], Some(64.0), "{s:?}");
        assert!(s.b_at_window_edge);
        assert!((s.b_deg_h.unwrap() - 0.0145 / FLICKER_FACTOR).abs() < 1e-12);
        // Points with too few degrees of freedom are not read either.
        let opts = FitOptions {
            min_edf: 1e9,
            ..FitOptions::default()
        };
        let s = fit_slope_lines(&curve, RateUnit::DEG_PER_H, &opts);
        assert_eq!(s.b_deg_h, None);
        assert_eq!(s.b_ci_deg_h, None);
        assert!(!s.b_at_window_edge);
    }

    #[test]
    fn slope_lines_scale_with_the_unit() {
        let dph = curve_of(&HUMP, T_LONG_S);
        let mut rad = dph.clone();
        let f = 1.0 / RateUnit::RAD_PER_S.dph_per_unit();
        for p in &mut rad.points {
            p.dev *= f;
            p.ci_low *= f;
            p.ci_high *= f;
        }
        let a = fit_slope_lines(&dph, RateUnit::DEG_PER_H, &FitOptions::default());
        let b = fit_slope_lines(&rad, RateUnit::RAD_PER_S, &FitOptions::default());
        let (x, y) = (a.b_deg_h.unwrap(), b.b_deg_h.unwrap());
        assert!((x - y).abs() < 1e-12 * x);
        assert!((a.b_ci_deg_h.unwrap()[1] - b.b_ci_deg_h.unwrap()[1]).abs() < 1e-12 * x);
    }

    // ---- Issue 19: weighting, window, goodness of fit, conventions ----

    use crate::synth::{rate_dph, NoiseSpec};
    use crate::{analyze, AllanOptions, DataKind, StopRule};

    const RATE_HZ: f64 = 10.0;
    /// White, flicker and rate random walk: ARW dominates below about 500 s, RRW above.
    const SPEC: NoiseSpec = NoiseSpec {
        q_urad: 0.0,
        n_deg_rt_h: 0.05,
        b_deg_h: 0.2,
        k_deg_h_rt_h: 1.0,
        r_deg_h2: 0.0,
    };

    /// A causal moving average over `len` samples (the first `len - 1` outputs dropped): the
    /// low-pass filter a phone applies before decimating.
    fn moving_average(y: &[f64], len: usize) -> Vec<f64> {
        let mut out = Vec::with_capacity(y.len());
        let mut s = 0.0;
        for i in 0..y.len() {
            s += y[i];
            if i >= len {
                s -= y[i - len];
            }
            if i + 1 >= len {
                out.push(s / len as f64);
            }
        }
        out
    }

    fn oadev(y: &[f64], stop: StopRule) -> AllanCurve {
        let opts = AllanOptions {
            stop,
            ..AllanOptions::default()
        };
        analyze(y, DataKind::Rate, RATE_HZ, &opts).unwrap()
    }

    fn fit_with(curve: &AllanCurve, tau_min_s: f64, weighting: FitWeighting) -> Coefficients {
        let opts = FitOptions {
            tau_min_s,
            weighting,
            ..FitOptions::default()
        };
        fit_ieee(curve, RateUnit::DEG_PER_H, &opts).unwrap()
    }

    fn rel(got: f64, want: f64) -> f64 {
        (got / want - 1.0).abs()
    }

    #[test]
    fn a_low_pass_filtered_curve_is_fitted_past_the_filter() {
        // A 1 s moving average (10 samples at 10 Hz) suppresses the OADEV below a few seconds
        // and lowers it by the factor sqrt(1 - 1 s / (2 tau)) above: 3 % at 8 s.
        let y = rate_dph(&SPEC, RATE_HZ, 1 << 19, 1);
        let curve = oadev(&moving_average(&y, 10), StopRule::QuarterLength);
        // Window from 8 s: N within 5 % and K within 25 % (seeds 1-6 gave N -3.5..+1.8 %,
        // K -14..+12 %), and the fit is not flagged.
        let c = fit_with(&curve, 8.0, FitWeighting::Relative);
        assert!(rel(c.n_deg_rt_h, SPEC.n_deg_rt_h) < 0.05, "{c:?}");
        assert!(rel(c.k_deg_h_rt_h, SPEC.k_deg_h_rt_h) < 0.25, "{c:?}");
        assert!(!c.fit_poor && c.reduced_chi2 < 3.0, "{c:?}");
        assert!(c.rms_relative_misfit.unwrap() < 0.05, "{c:?}");
        assert_eq!(c.weighting, FitWeighting::Relative);
        assert_eq!(c.deviation, Some(Deviation::Oadev));
        assert_eq!(c.convention, FitConvention::Ieee952);
        let w = c.window;
        assert_eq!((w.tau_min_s, w.tau_min_source), (8.0, WindowSource::User));
        assert_eq!(w.tau_max_source, WindowSource::Default);
        assert!((w.tau_max_s - 0.1 * curve.duration_s).abs() < 1e-9, "{w:?}");
        assert!(c.tau_min_s >= 8.0 && c.tau_max_s <= w.tau_max_s, "{c:?}");
        // The slope lines read the same window.
        let opts = FitOptions {
            tau_min_s: 8.0,
            ..FitOptions::default()
        };
        let s = fit_slope_lines(&curve, RateUnit::DEG_PER_H, &opts);
        assert_eq!(s.window, w);
        assert_eq!(s.window_tau_max_s, w.tau_max_s);
        assert!(s.tau_read_s.iter().flatten().all(|&t| t >= 8.0), "{s:?}");
        // The EDF weighting also recovers N there: the window, not the weighting, removes the
        // filter.
        let e = fit_with(&curve, 8.0, FitWeighting::Edf);
        assert!(
            rel(e.n_deg_rt_h, SPEC.n_deg_rt_h) < 0.05 && !e.fit_poor,
            "{e:?}"
        );

        // From the smallest tau the model cannot follow the filter: flagged, whatever the
        // weighting. Under EDF weighting N collapses to 0 and B is ten times too large, the
        // phone gyro's symptom (issue 19).
        let c = fit_with(&curve, 0.0, FitWeighting::Relative);
        assert!(c.fit_poor && c.reduced_chi2 > 1e3, "{c:?}");
        assert!(c.rms_relative_misfit.unwrap() > 0.3, "{c:?}");
        assert_eq!(c.window.tau_min_source, WindowSource::Default);
        let e = fit_with(&curve, 0.0, FitWeighting::Edf);
        assert!(e.fit_poor && e.reduced_chi2 > 1e3, "{e:?}");
        assert_eq!(e.n_deg_rt_h, 0.0, "{e:?}");
        assert!(e.b_deg_h > 5.0 * SPEC.b_deg_h, "{e:?}");
    }

    #[test]
    fn a_quantised_series_is_fitted_by_relative_weighting() {
        // Angle quantised in steps q (pulse counting, Q = q / sqrt 12 = 12 urad): the rate
        // moves the angle by less than a step per sample, so the quantisation error is not
        // white and the curve's short-tau end is not the model's 3 Q^2 / tau^2. The EDF weights
        // of those points decide an EDF-weighted fit: it inflates N by 45 % and zeroes K and B.
        let q_urad = 12.0f64;
        let step = q_urad * 1e-6 / DEG * 3600.0 * 12f64.sqrt(); // deg/h * s
        let y = rate_dph(&SPEC, RATE_HZ, 1 << 19, 1);
        let (mut angle, mut prev) = (0.0, 0.0);
        let yq: Vec<f64> = y
            .iter()
            .map(|v| {
                angle += v / RATE_HZ;
                let a = (angle / step).floor() * step;
                let r = (a - prev) * RATE_HZ;
                prev = a;
                r
            })
            .collect();
        let curve = oadev(&yq, StopRule::QuarterLength);
        // Relative weighting over the default window: N within 15 % and K within 20 % (seeds
        // 1-6: N +7..+11 %, K -1..+12 %), Q seen (9-10 urad), misfit under 10 %.
        let c = fit_with(&curve, 0.0, FitWeighting::Relative);
        assert!(rel(c.n_deg_rt_h, SPEC.n_deg_rt_h) < 0.15, "{c:?}");
        assert!(rel(c.k_deg_h_rt_h, SPEC.k_deg_h_rt_h) < 0.2, "{c:?}");
        assert!(c.q_urad > 0.5 * q_urad && c.q_urad < 1.2 * q_urad, "{c:?}");
        assert!(!c.fit_poor && c.rms_relative_misfit.unwrap() < 0.1, "{c:?}");
        // The chi-square still says the model is not exact at the huge-EDF short taus.
        assert!(c.reduced_chi2 > FIT_POOR_REDUCED_CHI2, "{c:?}");
        let e = fit_with(&curve, 0.0, FitWeighting::Edf);
        assert!(e.fit_poor, "{e:?}");
        assert!(
            e.n_deg_rt_h > 1.3 * SPEC.n_deg_rt_h && e.k_deg_h_rt_h == 0.0,
            "{e:?}"
        );

        // Rate quantised at about twice the per-sample noise (as a MEMS output register):
        // the error is white, step^2 / 12 per sample, and adds to N.
        let s = 20.0;
        let yr: Vec<f64> = y.iter().map(|v| (v / s).round() * s).collect();
        let n_eff = ((SPEC.n_deg_rt_h * 60.0).powi(2) + s * s / 12.0 / RATE_HZ).sqrt() / 60.0;
        let c = fit_with(
            &oadev(&yr, StopRule::QuarterLength),
            0.0,
            FitWeighting::Relative,
        );
        assert!(rel(c.n_deg_rt_h, n_eff) < 0.05, "{c:?} against {n_eff}");
        assert!(
            rel(c.k_deg_h_rt_h, SPEC.k_deg_h_rt_h) < 0.25 && !c.fit_poor,
            "{c:?}"
        );
    }

    #[test]
    fn an_explicit_tau_max_past_a_tenth_is_honoured() {
        let spec = NoiseSpec {
            n_deg_rt_h: 0.05,
            k_deg_h_rt_h: 1.0,
            ..NoiseSpec::default()
        };
        // 50 000 samples: floor(N / 2) = 25 000, whose octave is m = 16 384 (0.33 T).
        let y = rate_dph(&spec, RATE_HZ, 50_000, 3);
        let curve = oadev(&y, StopRule::HalfLength);
        let t = curve.duration_s;
        let last = curve.points.last().unwrap().tau_s;
        assert!(
            last > t / 4.0,
            "the half-length stop reaches past T/4: {last} of {t}"
        );
        let default = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
        assert!(default.tau_max_s <= 0.1 * t, "{default:?}");
        assert_eq!(default.window.tau_max_source, WindowSource::Default);
        let opts = FitOptions {
            tau_max_s: Some(0.45 * t),
            min_edf: 1.0,
            ..FitOptions::default()
        };
        let c = fit_ieee(&curve, RateUnit::DEG_PER_H, &opts).unwrap();
        assert_eq!(c.window.tau_max_s, 0.45 * t);
        assert_eq!(c.window.tau_max_source, WindowSource::User);
        assert_eq!(c.window.tau_min_source, WindowSource::Default);
        assert!(c.tau_max_s > 0.25 * t && c.tau_max_s <= 0.45 * t, "{c:?}");
        assert!(c.n_points > default.n_points);
        let s = fit_slope_lines(&curve, RateUnit::DEG_PER_H, &opts);
        assert_eq!(s.window_tau_max_s, 0.45 * t);
        assert_eq!(s.window, c.window);
        // The fraction rule does not cap an explicit bound, whatever its value.
        let opts = FitOptions {
            max_tau_fraction: 0.01,
            ..opts
        };
        assert_eq!(opts.window(t).tau_max_s, 0.45 * t);
    }

    #[test]
    fn exact_models_are_not_flagged() {
        let c = [0.0, 0.36, FLICKER_FACTOR.powi(2) * 4e-4, 0.0, 0.0];
        let p = pts(|t| (c[1] / t + c[2]).sqrt());
        for weighting in [FitWeighting::Relative, FitWeighting::Edf] {
            let opts = FitOptions {
                weighting,
                ..FitOptions::default()
            };
            let f = fit_ieee_points(&p, 1e6, RateUnit::DEG_PER_H, &opts).unwrap();
            assert!((f.n_deg_rt_h / 0.01 - 1.0).abs() < 1e-6, "{f:?}");
            assert!(!f.fit_poor && f.reduced_chi2 < 1e-9, "{f:?}");
            assert!(f.rms_relative_misfit.unwrap() < 1e-9, "{f:?}");
            assert_eq!(f.deviation, None);
            assert_eq!(f.weighting, weighting);
        }
    }

    #[test]
    fn conventions_follow_the_curve() {
        let y = rate_dph(&SPEC, RATE_HZ, 1 << 14, 4);
        let mdev = analyze(
            &y,
            DataKind::Rate,
            RATE_HZ,
            &AllanOptions {
                deviation: Deviation::Mdev,
                ..AllanOptions::default()
            },
        )
        .unwrap();
        assert!(fit_ieee(&mdev, RateUnit::DEG_PER_H, &FitOptions::default()).is_err());
        let s = fit_slope_lines(&mdev, RateUnit::DEG_PER_H, &FitOptions::default());
        assert_eq!(s.convention, FitConvention::AvarModelOnOtherDeviation);
        assert_eq!(s.deviation, Some(Deviation::Mdev));
        let o = oadev(&y, StopRule::QuarterLength);
        let s = fit_slope_lines(&o, RateUnit::DEG_PER_H, &FitOptions::default());
        assert_eq!(s.convention, FitConvention::Ieee952);
        let json = serde_json::to_value(s).unwrap();
        assert_eq!(json["convention"], "ieee952");
        assert_eq!(json["window"]["tau_min_source"], "default");
    }

    #[test]
    fn options_and_coefficients_written_before_issue_19_still_load() {
        assert_eq!(FitOptions::default().weighting, FitWeighting::Relative);
        assert_eq!(FitOptions::default().tau_max_s, None);
        // Old FitOptions: no weighting; tau_max_s a number (now an explicit bound) or null (the
        // infinity serde_json wrote for the old default).
        let old = r#"{"tau_min_s":0.0,"tau_max_s":null,"max_tau_fraction":0.1,"min_edf":2.0,"terms":[true,true,true,true,true]}"#;
        let o: FitOptions = serde_json::from_str(old).unwrap();
        assert_eq!(o, FitOptions::default());
        let old = old.replace("null", "64.0");
        let o: FitOptions = serde_json::from_str(&old).unwrap();
        assert_eq!(o.tau_max_s, Some(64.0));
        let o: FitOptions = serde_json::from_str(r#"{"tau_min_s":5.0,"tau_max_s":2560.0,"max_tau_fraction":0.1,"min_edf":2.0,"terms":[true,true,true,true,true],"weighting":"edf"}"#).unwrap();
        assert_eq!(o.weighting, FitWeighting::Edf);
        let w = o.window(1000.0);
        assert_eq!(
            (w.tau_min_source, w.tau_max_s, w.tau_max_source),
            (WindowSource::User, 2560.0, WindowSource::User)
        );
        // An old Coefficients: the new fields take their legacy meaning (EDF weighting).
        let p = pts(|t| (0.36 / t).sqrt());
        let c = fit_ieee_points(&p, 1e6, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
        let mut v = serde_json::to_value(c).unwrap();
        for k in [
            "rms_relative_misfit",
            "fit_poor",
            "window",
            "weighting",
            "deviation",
            "convention",
        ] {
            v.as_object_mut().unwrap().remove(k);
        }
        let old: Coefficients = serde_json::from_value(v).unwrap();
        assert_eq!(old.weighting, FitWeighting::Edf);
        assert_eq!(
            (old.fit_poor, old.rms_relative_misfit, old.deviation),
            (false, None, None)
        );
        assert_eq!(old.convention, FitConvention::Ieee952);
        assert_eq!(old.n_deg_rt_h, c.n_deg_rt_h);
        // And new output round-trips.
        let back: Coefficients = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
