//! driftfuse-allan: Allan-variance analysis to the IEEE Std 952 method.
//!
//! The verdict of every comparison in driftfuse is an Allan analysis, so this crate is small,
//! pure Rust (no polars) and usable on plain slices. The optional `parquet` feature adds
//! `parquet::read_column` (polars-io's Parquet reader).
//!
//! # Quick start
//!
//! ```
//! use driftfuse_allan::{analyze, fit_ieee, AllanOptions, DataKind, FitOptions, RateUnit};
//! // 10 Hz rate samples in deg/h (here: white noise from the crate's generator).
//! let spec = driftfuse_allan::synth::NoiseSpec { n_deg_rt_h: 0.01, ..Default::default() };
//! let rate_dph = driftfuse_allan::synth::rate_dph(&spec, 10.0, 100_000, 7);
//! let curve = analyze(&rate_dph, DataKind::Rate, 10.0, &AllanOptions::default()).unwrap();
//! let coef = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
//! assert!((coef.n_deg_rt_h / 0.01 - 1.0).abs() < 0.1);
//! for p in &curve.points {
//!     assert!(p.ci_low <= p.dev && p.dev <= p.ci_high);
//! }
//! ```
//!
//! # Central types
//! * [`Phase`]: a gap-free phase series. Rate input becomes `[0, cumsum(y - mean y)]` (mean
//!   removed before integrating, as allantools, for precision); angle input is taken as is.
//!   [`Phase::from_rate_vec`] converts in place so a 1e8-sample log needs no second array.
//! * [`Deviation`] (adev, oadev, mdev, hdev, ohdev, tdev) and [`raw_sums`], the kernels:
//!   every estimator is O(N) per tau on the phase; overlapping ADEV/HDEV run as **one blocked
//!   pass serving all taus at once** (the small-lag streams stay in cache), parallel over fixed
//!   chunks with rayon and summed in chunk order, so results are bit-identical for any thread
//!   count.
//! * [`TauSet`] (octave, decade 1-2-4, all, N per decade, explicit) with a [`StopRule`]:
//!   generated sets stop at m <= (L-1)/4 (tau <= T/4, as Stable32) by default, or at
//!   m <= (L-1)/2 ([`StopRule::HalfLength`], the range maximum-overlap tools give); every point
//!   needs at least 2 terms.
//! * [`Segments`]: the gap-split phase of a series, built once (in place when gap-free) and
//!   analysed for several deviations.
//! * [`analyze`] -> [`AllanCurve`] of [`Point`]s (`tau_s, m, n, dev, ci_low, ci_high, edf,
//!   alpha`). CIs: chi-square bounds on an EDF from Greenhall & Riley (default) or the SP 1065
//!   Table 5 forms ([`ci`]), with the noise type identified per tau by the lag-1 ACF or fixed.
//! * Gaps ([`GapPolicy`]): NaN/inf samples are an error naming the index (default), or
//!   `Split`: each finite run is a segment, sums and term counts are pooled per tau and EDFs
//!   add. No NaN ever reaches a point.
//! * [`fit_slope_lines`] -> [`SlopeCoefficients`]: **the B that ranks compensations** is read
//!   at the curve's flat bottom, the minimum of the deviation inside the fit window
//!   (tau <= T/10 by default, or the user's bounds used as given; edf >= 2), divided by 0.6643, with the tau, EDF and confidence interval of
//!   that point and a flag when the minimum sits at the window's edge (B is then an upper
//!   bound); Q, N, K, R by MATLAB-style slope lines inside the same window.
//! * [`fit_ieee`] -> [`Coefficients`] Q (urad), N (deg/sqrt h), B (deg/h), K (deg/h^1.5),
//!   R (deg/h^2) with SI forms and uncertainties: NNLS over the same tau window, residuals
//!   weighted relative to the variance by default ([`FitWeighting`]), with the reduced
//!   chi-square, the RMS relative misfit and a `fit_poor` flag, the window used and whether
//!   its ends came from the user ([`FitWindow`]), and the convention followed. It
//!   describes the whole curve, but on drifting curves its K and R terms absorb the drift and
//!   its B comes out too small and not comparable across compensations, so rank by the
//!   slope-line B. See [`FitOptions`] for the window and weighting rules.
//! * [`pool_curves`]: Allan variance pooled over several runs of the same unit (EDF-weighted
//!   variances, EDFs added, the shortest run's T/10 window), so a campaign resolves B better
//!   than one run.
//! * [`filter_params`] -> [`FilterParams`]: what a navigation filter takes (issue 22): white
//!   noise density and per-sample sigma, bias random walk, the bias instability as a
//!   first-order Gauss-Markov process (sigma, tau_c fitted to the curve, or read at its
//!   minimum), each with a confidence interval and a conservative value (upper bound x a
//!   documented inflation, default 1); [`imu_yaml`] writes the Kalibr / OpenVINS `imu.yaml`,
//!   [`worst_axis`] the worst of several axes. See [`filter_params`].
//! * [`synth`]: seeded generators of the five noise terms and a Gauss-Markov bias, for tests
//!   and calibration.
//! * [`text`]: one numeric column of a CSV or whitespace table as a series (no CSV dependency).
//!
//! Units: deviations come out in the input's rate unit (phase unit for TDEV); the fit takes
//! the unit ([`RateUnit`]) and reports the paper's units.
#![deny(missing_docs)]

mod analyze;
pub mod ci;
mod dev;
mod error;
mod filter;
mod fit;
#[cfg(feature = "parquet")]
pub mod parquet;
mod phase;
mod pool;
pub mod synth;
mod taus;
pub mod text;

pub use analyze::{
    analyze, analyze_phase, oadev_angle, oadev_rate, AllanCurve, AllanOptions, CiOptions, DataKind,
    NoiseModel, Point, Segments,
};
pub use ci::EdfMethod;
// What this crate offers, in one list; `ci`, `synth`, `text` and `parquet` are namespaces of
// their own (interval arithmetic, generators, readers), every other item has this one path.
pub use dev::{raw_sums, Deviation, RawSum};
pub use error::{AllanError, Result};
pub use filter::{
    filter_params, gauss_markov_avar, imu_yaml, worst_axis, AccelNoise, Estimate, FilterOptions,
    FilterParams, GaussMarkov, GmMethod, GyroNoise, ImuYamlOptions, YamlLayout, YamlValues,
    GM_CI_DRAWS, GM_CI_OCTAVE_CORRELATION, GM_PEAK_DEV_RATIO, GM_PEAK_TAU_RATIO,
};
pub use fit::{
    fit_ieee, fit_ieee_points, fit_slope_lines, Coefficients, FitConvention, FitMethod, FitOptions,
    FitWeighting, FitWindow, RateUnit, SlopeCoefficients, WindowSource, FIT_POOR_REDUCED_CHI2,
    FIT_POOR_RELATIVE_MISFIT, FLICKER_FACTOR, MODEL_ERROR_FLOOR,
};
pub use phase::{segments, GapPolicy, Phase};
pub use pool::{pool_curves, pool_curves_at};
pub use taus::{select_ms, StopRule, TauSet};
