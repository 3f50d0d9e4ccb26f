//! The analysis driver: samples in, an Allan curve with confidence intervals out.

use crate::ci::{chi2_bounds, edf_greenhall, edf_simple, noise_id_acf, EdfMethod};
use crate::dev::{raw_sums, Deviation};
use crate::error::{AllanError, Result};
use crate::phase::{segments, GapPolicy, Phase};
use crate::taus::{select_ms, StopRule, TauSet};

/// What the samples are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DataKind {
    /// Rate (frequency) samples, e.g. deg/h; integrated to phase after removing the mean.
    #[default]
    Rate,
    /// Angle (phase) samples: cumulative angle in the rate unit times seconds.
    Angle,
}

/// Noise model used for the EDF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseModel {
    /// Identify alpha at each tau by the lag-1 ACF (default). Where fewer than
    /// [`crate::ci::NOISE_ID_MIN_POINTS`] decimated points remain, the alpha of the previous
    /// (smaller) tau is carried on (WFM, 0, if none). Whatever the model, the EDF is capped at
    /// the previous tau's (it cannot grow with tau).
    #[default]
    Acf,
    /// One alpha for every tau (e.g. 0 for white FM, as the Stable32 reference tables).
    Fixed(i32),
}

/// Confidence-interval options.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CiOptions {
    /// EDF method.
    pub edf: EdfMethod,
    /// Noise model for the EDF.
    pub noise: NoiseModel,
    /// Two-sided confidence level (default 0.683, Stable32's "1 sigma").
    pub confidence: f64,
}

impl Default for CiOptions {
    fn default() -> Self {
        CiOptions {
            edf: EdfMethod::Greenhall,
            noise: NoiseModel::Acf,
            confidence: 0.683,
        }
    }
}

/// All options of [`analyze`]. `Default` is OADEV at octave taus, quarter-length stop,
/// Greenhall EDF with ACF noise identification, and gaps as errors.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct AllanOptions {
    /// Which deviation.
    pub deviation: Deviation,
    /// Which taus.
    pub taus: TauSet,
    /// Largest m for generated tau sets.
    pub stop: StopRule,
    /// Confidence intervals.
    pub ci: CiOptions,
    /// NaN / infinite samples.
    pub gaps: GapPolicy,
}

/// One point of an Allan curve. `dev`, `ci_low`, `ci_high` are in the input's rate unit
/// (phase unit for TDEV).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Point {
    /// tau = m / rate, seconds.
    pub tau_s: f64,
    /// Averaging factor.
    pub m: usize,
    /// Number of terms (summed over segments).
    pub n: usize,
    /// The deviation.
    pub dev: f64,
    /// Lower confidence bound.
    pub ci_low: f64,
    /// Upper confidence bound.
    pub ci_high: f64,
    /// Equivalent degrees of freedom behind the bounds.
    pub edf: f64,
    /// Noise exponent alpha used for the EDF.
    pub alpha: i32,
}

/// An Allan curve: the points plus what they were computed from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AllanCurve {
    /// Which deviation.
    pub deviation: Deviation,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Samples given (including gap samples).
    pub n_samples: usize,
    /// Finite samples used.
    pub n_used: usize,
    /// Gap-free segments analysed.
    pub segments: usize,
    /// Time span of the samples used, seconds (sum over segments); for a curve pooled over
    /// several runs ([`crate::pool_curves`]) the shortest run's, so that the `T / 10` fit
    /// window stays that of one run.
    pub duration_s: f64,
    /// The points, ascending in tau; never a NaN.
    pub points: Vec<Point>,
}

/// Allan analysis of `data` (rate or angle samples at `rate_hz`) with `opts`.
pub fn analyze(
    data: &[f64],
    kind: DataKind,
    rate_hz: f64,
    opts: &AllanOptions,
) -> Result<AllanCurve> {
    Segments::from_slice(data, kind, rate_hz, opts.gaps)?.analyze(opts)
}

/// The gap-free phase segments of a sample series, built once and analysed as often as needed
/// (several deviations, say) without copying the samples again.
#[derive(Debug, Clone)]
pub struct Segments {
    phases: Vec<Phase>,
    n_samples: usize,
    n_used: usize,
    rate_hz: f64,
}

impl Segments {
    /// Splits `data` by the gap policy and integrates it to phase. A gap-free series is
    /// converted in place (no second copy of the samples).
    pub fn new(data: Vec<f64>, kind: DataKind, rate_hz: f64, gaps: GapPolicy) -> Result<Segments> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(AllanError::BadRate { rate_hz });
        }
        let first_bad = crate::phase::first_non_finite(&data);
        match (first_bad, gaps) {
            (Some(index), GapPolicy::Error) => Err(AllanError::NonFinite {
                index,
                value: data[index],
            }),
            (None, _) => {
                let n = data.len();
                let p = match kind {
                    DataKind::Rate => Phase::from_rate_vec(data, rate_hz)?,
                    DataKind::Angle => Phase::from_angle_vec(data, rate_hz)?,
                };
                Ok(Segments {
                    phases: vec![p],
                    n_samples: n,
                    n_used: n,
                    rate_hz,
                })
            }
            (Some(_), GapPolicy::Split) => Self::from_slice(&data, kind, rate_hz, gaps),
        }
    }

    /// Like [`Segments::new`], copying from a slice.
    pub fn from_slice(
        data: &[f64],
        kind: DataKind,
        rate_hz: f64,
        gaps: GapPolicy,
    ) -> Result<Segments> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(AllanError::BadRate { rate_hz });
        }
        let min_len = 3;
        let segs = match gaps {
            GapPolicy::Error => {
                if let Some(index) = crate::phase::first_non_finite(data) {
                    return Err(AllanError::NonFinite {
                        index,
                        value: data[index],
                    });
                }
                vec![(0, data.len())]
            }
            GapPolicy::Split => segments(data, min_len),
        };
        let mut phases = Vec::with_capacity(segs.len());
        for &(s, e) in &segs {
            let p = match kind {
                DataKind::Rate => Phase::from_rate(&data[s..e], rate_hz),
                DataKind::Angle => Phase::from_angle(&data[s..e], rate_hz),
            };
            match p {
                Ok(p) => phases.push(p),
                Err(AllanError::TooShort { .. }) if segs.len() > 1 => {}
                Err(e) => return Err(e),
            }
        }
        if phases.is_empty() {
            return Err(AllanError::TooShort {
                n: data.iter().filter(|v| v.is_finite()).count(),
                min: min_len,
            });
        }
        Ok(Segments {
            phases,
            n_samples: data.len(),
            n_used: segs.iter().map(|(s, e)| e - s).sum(),
            rate_hz,
        })
    }

    /// The phase segments.
    pub fn phases(&self) -> &[Phase] {
        &self.phases
    }

    /// Allan analysis of the segments (`opts.gaps` was applied when they were built).
    pub fn analyze(&self, opts: &AllanOptions) -> Result<AllanCurve> {
        let mut curve = analyze_phases(&self.phases, opts)?;
        curve.n_samples = self.n_samples;
        curve.n_used = self.n_used;
        curve.duration_s = self.n_used as f64 / self.rate_hz;
        Ok(curve)
    }
}

/// Allan analysis of one gap-free phase series (the zero-copy path for huge inputs, see
/// [`Phase::from_rate_vec`]).
pub fn analyze_phase(phase: &Phase, opts: &AllanOptions) -> Result<AllanCurve> {
    analyze_phases(std::slice::from_ref(phase), opts)
}

fn analyze_phases(phases: &[Phase], opts: &AllanOptions) -> Result<AllanCurve> {
    let dev = opts.deviation;
    let longest = phases
        .iter()
        .max_by_key(|p| p.len())
        .ok_or(AllanError::TooShort { n: 0, min: 3 })?;
    let tau0 = longest.tau0_s();
    let rate_hz = 1.0 / tau0;
    if !(opts.ci.confidence > 0.0 && opts.ci.confidence < 1.0) {
        return Err(AllanError::BadOption {
            name: "confidence",
            reason: format!("{} is not inside (0, 1)", opts.ci.confidence),
        });
    }
    let ms = select_ms(&opts.taus, opts.stop, dev, longest.len(), rate_hz)?;
    let mut sums = vec![0.0f64; ms.len()];
    let mut ns = vec![0usize; ms.len()];
    for p in phases {
        let s2 = p.scale() * p.scale();
        for (k, r) in raw_sums(p.as_slice(), dev, &ms).into_iter().enumerate() {
            // Pool in physical units so segments of any scale combine.
            sums[k] += r.sum * s2;
            ns[k] += r.n;
        }
    }
    let d = dev.difference_order();
    let mut carried_alpha = 0i32;
    let mut prev_edf = f64::INFINITY;
    let mut points = Vec::with_capacity(ms.len());
    for (k, &m) in ms.iter().enumerate() {
        if ns[k] < 2 {
            continue;
        }
        let Some(value) = dev.deviation(sums[k], ns[k], m, 1.0, tau0) else {
            continue;
        };
        if !value.is_finite() {
            continue;
        }
        let alpha = match opts.ci.noise {
            NoiseModel::Fixed(a) => a,
            NoiseModel::Acf => {
                if let Some(id) = noise_id_acf(longest.as_slice(), m, d) {
                    carried_alpha = id.alpha;
                }
                carried_alpha
            }
        };
        // Keep alpha where the variance converges (alpha + 2d > 1) and the tables are defined.
        let alpha = alpha.clamp(2 - 2 * d as i32, 2);
        let mut edf = 0.0;
        for p in phases {
            if dev.n_terms(p.len(), m) == 0 {
                continue;
            }
            let e = match opts.ci.edf {
                EdfMethod::Greenhall => {
                    edf_greenhall(alpha, d, m, p.len(), dev.overlapping(), dev.modified())
                        .unwrap_or_else(|| edf_simple(p.len(), m, alpha))
                }
                EdfMethod::Simple => edf_simple(p.len(), m, alpha),
            };
            edf += e;
        }
        // The EDF of a variance never grows with tau; a jump up means a misidentified noise
        // type at a long tau, so cap it at the previous tau's.
        let edf = edf.min(prev_edf);
        prev_edf = edf;
        let (ci_low, ci_high) = chi2_bounds(value, edf, opts.ci.confidence);
        points.push(Point {
            tau_s: m as f64 * tau0,
            m,
            n: ns[k],
            dev: value,
            ci_low,
            ci_high,
            edf,
            alpha,
        });
    }
    if points.is_empty() {
        return Err(AllanError::NoTaus {
            reason: "every averaging factor had fewer than 2 terms".into(),
        });
    }
    let n_used: usize = phases.iter().map(|p| p.n_samples()).sum();
    Ok(AllanCurve {
        deviation: dev,
        rate_hz,
        n_samples: n_used,
        n_used,
        segments: phases.len(),
        duration_s: n_used as f64 * tau0,
        points,
    })
}

/// Overlapping ADEV of rate samples at octave taus with default options: the one-liner.
pub fn oadev_rate(rate: &[f64], rate_hz: f64) -> Result<AllanCurve> {
    analyze(rate, DataKind::Rate, rate_hz, &AllanOptions::default())
}

/// Overlapping ADEV of angle samples at octave taus with default options.
pub fn oadev_angle(angle: &[f64], rate_hz: f64) -> Result<AllanCurve> {
    analyze(angle, DataKind::Angle, rate_hz, &AllanOptions::default())
}
