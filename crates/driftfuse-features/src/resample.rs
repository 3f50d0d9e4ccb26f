//! Put every signal on one regular time grid, with the gyro rate formed from summed pulses or from
//! the time-weighted mean of rate samples.

use std::collections::BTreeMap;

use polars::prelude::{Column, DataFrame, DataType, NamedFrom, Series};
use polars::series::IsSorted;
use serde::{Deserialize, Serialize};

use crate::error::closest;
use crate::{FeatureError, TimeSpan};

/// Name of the time column in every frame this crate reads or writes (ns since the log epoch).
pub const TIME_COLUMN: &str = "t_ns";
/// Name of the value column of an input signal frame.
pub const VALUE_COLUMN: &str = "value";
/// Column of the aligned frame holding the gyro rate per bin, deg/h.
pub const RATE_COLUMN: &str = "rate_dph";
/// Column of the aligned frame holding the bias (rate minus reference), deg/h: the model target.
pub const BIAS_COLUMN: &str = "bias_dph";

/// Most bins a grid may have (from the first to the last bin of any signal), a guard against
/// timestamps from different epochs allocating without bound.
const MAX_BINS: usize = 50_000_000;

/// The unit of a gyro signal logged as a rate (in TOML `"rad/s"`, `"deg/s"` or `"deg/h"`), from
/// the shared vocabulary.
pub use driftfuse_core::units::RateUnit;

/// What the gyro signal's values are, and so how a bin's rate is formed from them.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum GyroScale {
    /// Integer pulse counts per sample interval: a bin's rate is
    /// `Σ pulses × pulse_equivalent_deg / covered duration` (× 3600 for deg/h).
    Pulses {
        /// Angle per pulse, degrees (finite, > 0).
        pulse_equivalent_deg: f64,
    },
    /// A rate per sample (the mean rate over the sample's interval), in `unit`: a bin's rate is
    /// the time-weighted mean `Σ rate × sample duration / covered duration`, converted to deg/h.
    Rate {
        /// The unit of the signal's values.
        unit: RateUnit,
    },
}

impl GyroScale {
    /// Pulse counts of an RLG with pulse equivalent `q` (the shared unit type: no hand
    /// conversion from arcsec).
    pub fn pulses(q: driftfuse_core::units::PulseEquivalent) -> Self {
        GyroScale::Pulses {
            pulse_equivalent_deg: q.deg(),
        }
    }
}

/// How the gyro signal becomes a rate in deg/h, and the declared reference rate.
///
/// In TOML, one of the two scale keys (never both):
/// `gyro = { signal = "gyro", pulse_equivalent_deg = 2.5e-5, reference_rate_dph = 7.1 }` (pulse
/// counts; the form this type always had) or
/// `gyro = { signal = "gyro", unit = "rad/s", reference_rate_dph = 7.1 }` (a rate). Unknown keys
/// are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GyroSpecToml", into = "GyroSpecToml")]
pub struct GyroSpec {
    /// Name of the gyro signal (pulse counts or rate samples, per `scale`).
    pub signal: String,
    /// What the signal's values are.
    pub scale: GyroScale,
    /// Declared reference rate (e.g. the Earth-rate component for a static test), deg/h.
    pub reference_rate_dph: f64,
}

impl GyroSpec {
    /// A gyro logged as pulse counts, `pulse_equivalent_deg` degrees per pulse.
    pub fn pulses(
        signal: impl Into<String>,
        pulse_equivalent_deg: f64,
        reference_rate_dph: f64,
    ) -> Self {
        GyroSpec {
            signal: signal.into(),
            scale: GyroScale::Pulses {
                pulse_equivalent_deg,
            },
            reference_rate_dph,
        }
    }

    /// A gyro logged as a rate in `unit`.
    pub fn rate(signal: impl Into<String>, unit: RateUnit, reference_rate_dph: f64) -> Self {
        GyroSpec {
            signal: signal.into(),
            scale: GyroScale::Rate { unit },
            reference_rate_dph,
        }
    }
}

/// The TOML/serde form of [`GyroSpec`]: the scale as one of two optional keys.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GyroSpecToml {
    signal: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pulse_equivalent_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    unit: Option<RateUnit>,
    reference_rate_dph: f64,
}

impl TryFrom<GyroSpecToml> for GyroSpec {
    type Error = String;
    fn try_from(g: GyroSpecToml) -> Result<Self, String> {
        let scale = match (g.pulse_equivalent_deg, g.unit) {
            (Some(pulse_equivalent_deg), None) => GyroScale::Pulses {
                pulse_equivalent_deg,
            },
            (None, Some(unit)) => GyroScale::Rate { unit },
            (Some(_), Some(_)) => {
                return Err(format!(
                    "gyro `{}`: give either `pulse_equivalent_deg` (the signal is pulse counts) \
                     or `unit` (the signal is a rate), not both",
                    g.signal
                ))
            }
            (None, None) => {
                return Err(format!(
                    "gyro `{}`: say what the signal is: `pulse_equivalent_deg = ...` (degrees per \
                     pulse, for pulse counts) or `unit = \"rad/s\" | \"deg/s\" | \"deg/h\"` (for a rate)",
                    g.signal
                ))
            }
        };
        Ok(GyroSpec {
            signal: g.signal,
            scale,
            reference_rate_dph: g.reference_rate_dph,
        })
    }
}

impl From<GyroSpec> for GyroSpecToml {
    fn from(g: GyroSpec) -> Self {
        let (pulse_equivalent_deg, unit) = match g.scale {
            GyroScale::Pulses {
                pulse_equivalent_deg,
            } => (Some(pulse_equivalent_deg), None),
            GyroScale::Rate { unit } => (None, Some(unit)),
        };
        GyroSpecToml {
            signal: g.signal,
            pulse_equivalent_deg,
            unit,
            reference_rate_dph: g.reference_rate_dph,
        }
    }
}

/// How an empty bin of a non-gyro signal is filled across a short gap (at most
/// [`ResampleSpec::max_gap`]). In TOML `fill = "hold"` or `fill = "linear"`; `"hold"` when absent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum GapFill {
    /// Carry the last present bin's value forward, for at most `max_gap` after that bin (bins later
    /// in the same gap are gap bins). Causal: a filled bin depends only on earlier bins, so features
    /// built on the grid (including a causal `d/dt`) use no future samples and a fitted model can
    /// run in real time. Also fills bins after a signal's last sample, up to `max_gap`. The default.
    #[default]
    Hold,
    /// Interpolate linearly between the present bins either side of the gap, when they are at most
    /// `max_gap` apart (else the whole gap is gap bins). NOT causal: a filled bin reads the next
    /// present bin, i.e. the future, so even a causal `d/dt` window over it sees later samples.
    /// Closer for offline analysis of a smooth signal.
    Linear,
}

/// How to resample: grid period, gap policy and the gyro. Deserializes from TOML with unknown keys
/// rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResampleSpec {
    /// Grid period (bin width), e.g. `"10s"` for the fit grid, `"1s"` for the evaluation grid.
    pub period: TimeSpan,
    /// Smallest fraction of a bin a signal's samples must cover for the bin to be kept, in (0, 1].
    pub coverage_min_fraction: f64,
    /// Longest gap a non-gyro signal's empty bins are filled across (see [`GapFill`]): with
    /// `"hold"` the longest time a value is carried forward after its bin, with `"linear"` the
    /// longest distance between the two bins interpolated between. `"0s"` fills nothing. The gyro
    /// is never filled.
    pub max_gap: TimeSpan,
    /// How empty bins are filled within `max_gap`; `"hold"` (causal) when absent.
    #[serde(default)]
    pub fill: GapFill,
    /// The gyro signal and its scale.
    pub gyro: GyroSpec,
}

/// Per-signal counts of what the gap policy did, over the gyro's span of bins.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SignalGaps {
    /// Nominal sample interval, ns: the median interval between consecutive samples (of up to
    /// 100 000 intervals spread evenly over the signal).
    pub sample_interval_ns: i64,
    /// Bins where this signal had samples covering less than the minimum fraction (for the gyro also
    /// bins with no samples).
    pub low_coverage_bins: usize,
    /// Bins with no samples of this signal that the fill rule left empty: beyond `max_gap` (with
    /// `"hold"`, the part of a gap more than `max_gap` after the last present bin; with `"linear"`,
    /// a whole gap longer than `max_gap`), before its first sample, and (`"linear"` only) after its
    /// last sample.
    pub gap_bins: usize,
    /// Kept bins whose value of this signal was filled (held or interpolated) across a short gap.
    pub interpolated_bins: usize,
    /// Samples whose value was NaN or infinite (a JSON `null`, a blank table cell imported as
    /// one): left out before binning, so they are gaps the policy above judges, never values.
    pub non_finite_samples: usize,
}

/// What the gap policy removed. Each dropped bin is counted once in the totals, under the first rule
/// that fired in the order: low coverage, then gap. The per-signal counts count every signal that
/// would have dropped the bin, so they can add up to more than the totals.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct GapReport {
    /// Bins from the gyro's first to its last bin.
    pub grid_bins: usize,
    /// Bins kept (rows of the aligned frame).
    pub kept_bins: usize,
    /// Bins dropped because some signal covered too little of the bin.
    pub dropped_low_coverage: usize,
    /// Bins dropped because some signal was missing across a gap longer than `max_gap`.
    pub dropped_gap: usize,
    /// Per-signal detail, by signal name.
    pub per_signal: BTreeMap<String, SignalGaps>,
}

/// Signals on a common grid: one row per kept bin.
///
/// Columns: `t_ns` (bin start, a multiple of the period since the log epoch; the bin is
/// `[t_ns, t_ns + period)`), one `f64` column per non-gyro signal (mean of its samples in the bin, or
/// interpolated), `rate_dph` and `bias_dph`. Dropped bins leave holes in `t_ns`; derivations work
/// on the time axis, so a hole is never mistaken for a neighbour.
#[derive(Debug, Clone)]
pub struct Aligned {
    /// The aligned table.
    pub frame: DataFrame,
    /// What the gap policy removed.
    pub gap_report: GapReport,
    /// The grid period.
    pub period: TimeSpan,
    /// Non-gyro signal columns, in input order.
    pub signals: Vec<String>,
}

/// Per-bin aggregates of one signal (the bins that hold a sample).
struct Bins {
    k: Vec<i64>,
    /// Per [`Agg`]: the mean of the values, the sum of the values, or the sum of value × sample
    /// duration (ns).
    value: Vec<f64>,
    covered_ns: Vec<i64>,
}

/// What a signal's bin value aggregates.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Agg {
    /// The mean of the samples (slow signals).
    Mean,
    /// The sum of the samples (pulse counts).
    Sum,
    /// The sum of sample × its duration in ns (rates: divided by the covered ns, the time-weighted
    /// mean).
    DurationWeightedSum,
}

impl ResampleSpec {
    /// Check the numeric settings.
    ///
    /// # Errors
    /// [`FeatureError::InvalidSpec`] naming the key.
    pub fn validate(&self) -> Result<(), FeatureError> {
        let bad = |key, reason: &str| {
            Err(FeatureError::InvalidSpec {
                key,
                reason: reason.to_string(),
            })
        };
        if self.period.is_zero() {
            return bad("period", "must be longer than 0s, e.g. \"10s\"");
        }
        if !(self.coverage_min_fraction > 0.0 && self.coverage_min_fraction <= 1.0) {
            return bad(
                "coverage_min_fraction",
                &format!("must be in (0, 1], got {}", self.coverage_min_fraction),
            );
        }
        if let GyroScale::Pulses {
            pulse_equivalent_deg,
        } = self.gyro.scale
        {
            if !(pulse_equivalent_deg.is_finite() && pulse_equivalent_deg > 0.0) {
                return bad(
                    "gyro.pulse_equivalent_deg",
                    &format!(
                        "must be a positive number of degrees per pulse, got {pulse_equivalent_deg}"
                    ),
                );
            }
        }
        if !self.gyro.reference_rate_dph.is_finite() {
            return bad("gyro.reference_rate_dph", "must be a finite number");
        }
        Ok(())
    }
}

/// Resample `signals` (name, frame with `t_ns: i64` sorted and `value: f64`) onto the grid of
/// `spec.period`. Every signal given is required: pass only the ones the features need.
///
/// # Errors
/// A bad spec, a missing gyro signal, a duplicate name, a frame without `t_ns`/`value`, unsorted
/// times, non-finite values, or a gap policy that leaves no bins.
pub fn resample(
    signals: &[(String, DataFrame)],
    spec: &ResampleSpec,
) -> Result<Aligned, FeatureError> {
    spec.validate()?;
    let names: Vec<&str> = signals.iter().map(|(n, _)| n.as_str()).collect();
    let gyro_index = check_signal_names(&names, spec)?;
    let period_ns = spec.period.as_ns();
    let (bins, mut report) = bin_all(signals, spec, gyro_index)?;
    let span = grid_span(&bins, spec, gyro_index)?;
    report.grid_bins = span.g_hi - span.g_lo + 1;
    let dense = densify(&bins, spec, gyro_index, &span);
    let keep = select_bins(&names, &dense, &span, &mut report);
    report.kept_bins = keep.len();
    if keep.is_empty() {
        return Err(FeatureError::NoRows {
            reason: format!(
                "the gap policy dropped all {} bins ({} for low coverage, {} for gaps longer than {}); \
                 lower coverage_min_fraction, raise max_gap, or check the signals overlap in time",
                report.grid_bins, report.dropped_low_coverage, report.dropped_gap, spec.max_gap
            ),
        });
    }

    let height = keep.len();
    let mut t = Series::new(
        TIME_COLUMN.into(),
        keep.iter()
            .map(|&i| (i as i64 + span.k_lo) * period_ns)
            .collect::<Vec<i64>>(),
    );
    t.set_sorted_flag(IsSorted::Ascending);
    let mut columns = vec![Column::from(t)];
    let mut signal_names = Vec::new();
    for (j, name) in names.iter().enumerate() {
        if j == gyro_index {
            continue;
        }
        signal_names.push(name.to_string());
        let v: Vec<f64> = keep.iter().map(|&i| dense.value[j][i]).collect();
        columns.push(Column::new((*name).into(), v));
    }
    let rate: Vec<f64> = keep.iter().map(|&i| dense.value[gyro_index][i]).collect();
    let bias: Vec<f64> = rate
        .iter()
        .map(|r| r - spec.gyro.reference_rate_dph)
        .collect();
    columns.push(Column::new(RATE_COLUMN.into(), rate));
    columns.push(Column::new(BIAS_COLUMN.into(), bias));
    let frame = DataFrame::new(height, columns)
        .map_err(FeatureError::polars("assembling the aligned table"))?;
    Ok(Aligned {
        frame,
        gap_report: report,
        period: spec.period,
        signals: signal_names,
    })
}

/// Every name once and none reserved; the gyro's position among them.
fn check_signal_names(names: &[&str], spec: &ResampleSpec) -> Result<usize, FeatureError> {
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(FeatureError::DuplicateSignal {
                name: n.to_string(),
            });
        }
        if [TIME_COLUMN, RATE_COLUMN, BIAS_COLUMN].contains(n) {
            return Err(FeatureError::FeatureName {
                name: n.to_string(),
                problem: "is reserved for an aligned-table column; rename the signal".into(),
            });
        }
    }
    names
        .iter()
        .position(|n| *n == spec.gyro.signal)
        .ok_or_else(|| FeatureError::MissingSignal {
            name: spec.gyro.signal.clone(),
            suggestion: closest(&spec.gyro.signal, names.iter().copied()),
            available: names.iter().map(|s| s.to_string()).collect(),
        })
}

/// Each signal binned (means; the gyro summed, or duration-weighted for a rate), with its
/// nominal sample interval and non-finite samples in the gap report.
fn bin_all(
    signals: &[(String, DataFrame)],
    spec: &ResampleSpec,
    gyro_index: usize,
) -> Result<(Vec<Bins>, GapReport), FeatureError> {
    let period_ns = spec.period.as_ns();
    let mut bins = Vec::with_capacity(signals.len());
    let mut report = GapReport::default();
    for (j, (name, frame)) in signals.iter().enumerate() {
        let agg = match (j == gyro_index, spec.gyro.scale) {
            (false, _) => Agg::Mean,
            (true, GyroScale::Pulses { .. }) => Agg::Sum,
            (true, GyroScale::Rate { .. }) => Agg::DurationWeightedSum,
        };
        let (b, interval_ns, non_finite_samples) = bin_signal(name, frame, period_ns, agg)?;
        report.per_signal.insert(
            name.clone(),
            SignalGaps {
                sample_interval_ns: interval_ns,
                non_finite_samples,
                ..SignalGaps::default()
            },
        );
        bins.push(b);
    }
    Ok((bins, report))
}

/// The dense grid: its first bin `k_lo` and length over the union of all signals' bins, and
/// the gyro's first and last bin in it (the rules are judged over the gyro's span).
struct GridSpan {
    k_lo: i64,
    len: usize,
    g_lo: usize,
    g_hi: usize,
}

fn grid_span(
    bins: &[Bins],
    spec: &ResampleSpec,
    gyro_index: usize,
) -> Result<GridSpan, FeatureError> {
    let period_ns = spec.period.as_ns();
    let k_lo = bins
        .iter()
        .filter_map(|b| b.k.first())
        .min()
        .copied()
        .unwrap_or(0);
    let k_hi = bins
        .iter()
        .filter_map(|b| b.k.last())
        .max()
        .copied()
        .unwrap_or(0);
    let len = usize::try_from(k_hi - k_lo + 1)
        .ok()
        .filter(|n| *n <= MAX_BINS)
        .ok_or_else(|| FeatureError::InvalidSpec {
            key: "period",
            reason: format!(
                "the signals span {} bins of {} (from t_ns = {} to {}), more than {MAX_BINS}; \
                 use a longer period or check the signals' timestamps share one epoch",
                k_hi - k_lo + 1,
                spec.period,
                k_lo * period_ns,
                k_hi * period_ns
            ),
        })?;
    let gyro = &bins[gyro_index];
    match (gyro.k.first(), gyro.k.last()) {
        (Some(a), Some(b)) => Ok(GridSpan {
            k_lo,
            len,
            g_lo: (a - k_lo) as usize,
            g_hi: (b - k_lo) as usize,
        }),
        _ => Err(FeatureError::EmptySignal {
            signal: spec.gyro.signal.clone(),
        }),
    }
}

/// Per signal on the dense grid: the value (the gyro as deg/h; NaN = none), and whether each
/// bin is under-covered, in a gap too long to fill, or interpolated.
struct Dense {
    value: Vec<Vec<f64>>,
    low: Vec<Vec<bool>>,
    gap: Vec<Vec<bool>>,
    interp: Vec<Vec<bool>>,
}

fn densify(bins: &[Bins], spec: &ResampleSpec, gyro_index: usize, span: &GridSpan) -> Dense {
    let (k_lo, len) = (span.k_lo, span.len);
    let period_ns = spec.period.as_ns();
    let min_cov = spec.coverage_min_fraction;
    let max_gap_bins = spec.max_gap.as_ns() / period_ns;
    let mut d = Dense {
        value: Vec::with_capacity(bins.len()),
        low: Vec::with_capacity(bins.len()),
        gap: Vec::with_capacity(bins.len()),
        interp: Vec::with_capacity(bins.len()),
    };
    for (j, b) in bins.iter().enumerate() {
        let is_gyro = j == gyro_index;
        let mut value = vec![f64::NAN; len];
        let mut present = vec![false; len];
        let mut low_j = vec![false; len];
        for (idx, &k) in b.k.iter().enumerate() {
            let i = (k - k_lo) as usize;
            present[i] = true;
            let coverage = b.covered_ns[idx] as f64 / period_ns as f64;
            if coverage < min_cov {
                low_j[i] = true;
            }
            value[i] = match (is_gyro, spec.gyro.scale) {
                (
                    true,
                    GyroScale::Pulses {
                        pulse_equivalent_deg,
                    },
                ) => {
                    let secs = b.covered_ns[idx] as f64 * 1e-9;
                    b.value[idx] * pulse_equivalent_deg / secs * 3600.0
                }
                (true, GyroScale::Rate { unit }) => {
                    b.value[idx] / b.covered_ns[idx] as f64 * unit.dph_per_unit()
                }
                (false, _) => b.value[idx],
            };
        }
        let mut gap_j = vec![false; len];
        let mut interp_j = vec![false; len];
        if is_gyro {
            for i in 0..len {
                if !present[i] {
                    low_j[i] = true;
                }
            }
        } else {
            fill_gaps(
                spec.fill,
                &mut value,
                &present,
                max_gap_bins,
                &mut gap_j,
                &mut interp_j,
            );
        }
        d.value.push(value);
        d.low.push(low_j);
        d.gap.push(gap_j);
        d.interp.push(interp_j);
    }
    d
}

/// The gyro-span bins every signal can use (none under-covered, none in a long gap), counting
/// the dropped and interpolated bins into `report`.
fn select_bins(names: &[&str], d: &Dense, span: &GridSpan, report: &mut GapReport) -> Vec<usize> {
    let mut keep = Vec::with_capacity(report.grid_bins);
    for i in span.g_lo..=span.g_hi {
        let mut any_low = false;
        let mut any_gap = false;
        for (j, name) in names.iter().enumerate() {
            let entry = report.per_signal.get_mut(*name);
            if d.low[j][i] {
                any_low = true;
                if let Some(e) = entry {
                    e.low_coverage_bins += 1;
                }
            } else if d.gap[j][i] {
                any_gap = true;
                if let Some(e) = entry {
                    e.gap_bins += 1;
                }
            }
        }
        if any_low {
            report.dropped_low_coverage += 1;
        } else if any_gap {
            report.dropped_gap += 1;
        } else {
            keep.push(i);
            for (j, name) in names.iter().enumerate() {
                if d.interp[j][i] {
                    if let Some(e) = report.per_signal.get_mut(*name) {
                        e.interpolated_bins += 1;
                    }
                }
            }
        }
    }
    keep
}

/// Fill empty bins per `fill` (hold: the last present value, at most `max_gap_bins` after it;
/// linear: between the neighbouring present bins when they are at most `max_gap_bins` apart); mark
/// the others as gap bins.
fn fill_gaps(
    fill: GapFill,
    value: &mut [f64],
    present: &[bool],
    max_gap_bins: i64,
    gap: &mut [bool],
    interp: &mut [bool],
) {
    let len = value.len();
    let mut prev: Option<usize> = None;
    let mut i = 0;
    while i < len {
        if present[i] {
            prev = Some(i);
            i += 1;
            continue;
        }
        let start = i;
        while i < len && !present[i] {
            i += 1;
        }
        let next = (i < len).then_some(i);
        match (fill, prev, next) {
            (GapFill::Hold, Some(p), _) => {
                for m in start..i {
                    if (m - p) as i64 <= max_gap_bins {
                        value[m] = value[p];
                        interp[m] = true;
                    } else {
                        gap[m] = true;
                    }
                }
            }
            (GapFill::Linear, Some(p), Some(n)) if (n - p) as i64 <= max_gap_bins => {
                let (vp, vn) = (value[p], value[n]);
                let span = (n - p) as f64;
                for m in start..n {
                    value[m] = vp + (vn - vp) * ((m - p) as f64 / span);
                    interp[m] = true;
                }
            }
            _ => gap[start..i].iter_mut().for_each(|g| *g = true),
        }
    }
}

/// Validate one signal frame and aggregate it per bin, the value per `agg`. Returns the bins,
/// the nominal sample interval and the count of non-finite samples left out.
fn bin_signal(
    name: &str,
    frame: &DataFrame,
    period_ns: i64,
    agg: Agg,
) -> Result<(Bins, i64, usize), FeatureError> {
    let column = |c: &'static str| {
        frame.column(c).map_err(|_| FeatureError::BadColumn {
            signal: name.to_string(),
            column: c,
            problem: format!(
                "is missing (columns: {})",
                frame
                    .get_column_names()
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })
    };
    let t_col = column(TIME_COLUMN)?;
    let v_col = column(VALUE_COLUMN)?;
    for (c, cname) in [(t_col, TIME_COLUMN), (v_col, VALUE_COLUMN)] {
        if c.null_count() > 0 {
            return Err(FeatureError::BadColumn {
                signal: name.to_string(),
                column: cname,
                problem: format!("has {} null values", c.null_count()),
            });
        }
    }
    // Work on the input's own buffers (one chunk, no copy when it already is one chunk).
    if t_col.dtype() != &DataType::Int64 {
        return Err(FeatureError::BadColumn {
            signal: name.to_string(),
            column: TIME_COLUMN,
            problem: format!("must be i64 nanoseconds, found {}", t_col.dtype()),
        });
    }
    if !v_col.dtype().is_primitive_numeric() {
        return Err(FeatureError::BadColumn {
            signal: name.to_string(),
            column: VALUE_COLUMN,
            problem: format!("must be numeric (f64), found {}", v_col.dtype()),
        });
    }
    let read = |what: &str| FeatureError::polars(format!("reading `{name}`.{what}"));
    let t_col = t_col.rechunk();
    let v_col = if v_col.dtype() == &DataType::Float64 {
        v_col.rechunk()
    } else {
        v_col
            .cast(&DataType::Float64)
            .map_err(read("value as f64"))?
            .rechunk()
    };
    let t_ca = t_col.i64().map_err(read(TIME_COLUMN))?;
    let t = t_ca.cont_slice().map_err(read(TIME_COLUMN))?;
    let v_ca = v_col.f64().map_err(read(VALUE_COLUMN))?;
    let v = v_ca.cont_slice().map_err(read(VALUE_COLUMN))?;
    if t.is_empty() {
        return Err(FeatureError::EmptySignal {
            signal: name.to_string(),
        });
    }
    if let Some(row) = t.windows(2).position(|w| w[1] < w[0]) {
        return Err(FeatureError::NotSorted {
            signal: name.to_string(),
            row: row + 1,
            t_ns: t[row + 1],
        });
    }
    // A non-finite sample is no sample: left out (and counted), so it is a gap for the policy.
    let non_finite = v.iter().filter(|x| !x.is_finite()).count();
    let kept: Option<(Vec<i64>, Vec<f64>)> = (non_finite > 0).then(|| {
        t.iter()
            .zip(v)
            .filter(|(_, x)| x.is_finite())
            .map(|(a, b)| (*a, *b))
            .unzip()
    });
    let (t, v) = match &kept {
        Some((t, v)) => (t.as_slice(), v.as_slice()),
        None => (t, v),
    };
    if t.is_empty() {
        return Err(FeatureError::EmptySignal {
            signal: name.to_string(),
        });
    }

    let interval_ns = nominal_interval(t).unwrap_or(period_ns);
    let bins = aggregate(t, v, interval_ns, period_ns, agg);
    Ok((bins, interval_ns, non_finite))
}

/// Aggregates sorted samples into their bins `[k·period, (k+1)·period)`, in one pass: only bins
/// that hold a sample appear, labelled by `k`, as polars' `group_by_dynamic` with left-closed,
/// left-labelled windows of `every = period` gives them. Each sample covers the interval since
/// the previous one, except after a gap (more than 1.5× the nominal interval) or for the first
/// sample, where it covers one nominal interval. Each bin's sums run in sample order, so a bin's
/// aggregate depends on its own samples and the one before them alone (a window of the log that
/// starts before the bin gives the same bits).
fn aggregate(t: &[i64], v: &[f64], interval_ns: i64, period_ns: i64, agg: Agg) -> Bins {
    let cap = interval_ns.saturating_add(interval_ns / 2);
    let mut bins = Bins {
        k: Vec::new(),
        value: Vec::new(),
        covered_ns: Vec::new(),
    };
    let mut i = 0;
    while i < t.len() {
        let k = t[i].div_euclid(period_ns);
        // None: the bin reaches past i64::MAX, so every later sample is in it.
        let end = k.checked_add(1).and_then(|k1| k1.checked_mul(period_ns));
        let (mut sum, mut covered, mut count) = (0.0f64, 0i64, 0usize);
        while i < t.len() && end.is_none_or(|e| t[i] < e) {
            let d = match i {
                0 => interval_ns,
                _ => match t[i].saturating_sub(t[i - 1]) {
                    d if d > cap => interval_ns,
                    d => d,
                },
            };
            // A rate sample counts for the time it covers: aggregate rate × duration, as the
            // pulse path sums pulses (each the integral of the rate over its sample's interval).
            sum += match agg {
                Agg::Mean | Agg::Sum => v[i],
                Agg::DurationWeightedSum => v[i] * d as f64,
            };
            covered = covered.saturating_add(d);
            count += 1;
            i += 1;
        }
        bins.k.push(k);
        bins.value.push(match agg {
            Agg::Mean => sum / count as f64,
            Agg::Sum | Agg::DurationWeightedSum => sum,
        });
        bins.covered_ns.push(covered);
    }
    bins
}

/// Median of the positive intervals between consecutive timestamps (of at most about 100 000
/// intervals spread evenly over the signal, which is plenty for a median and keeps it cheap).
fn nominal_interval(t: &[i64]) -> Option<i64> {
    let n = t.len().saturating_sub(1);
    let stride = (n / 100_000).max(1);
    let mut d: Vec<i64> = (0..n)
        .step_by(stride)
        .map(|i| t[i + 1].saturating_sub(t[i]))
        .filter(|d| *d > 0)
        .collect();
    if d.is_empty() {
        return None;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable(mid);
    Some(*m)
}

#[cfg(test)]
mod aggregate_tests {
    use super::{aggregate, Agg};

    #[test]
    fn bins_hold_their_samples_and_skip_empty_ones() {
        // 10 ns samples, 30 ns bins, negative times, a gap of 60 ns (bins -1.. skip k = 2, 3).
        let t = [-20, -10, 0, 10, 20, 90, 100];
        let v = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0];
        let b = aggregate(&t, &v, 10, 30, Agg::Mean);
        assert_eq!(b.k, vec![-1, 0, 3]);
        assert_eq!(b.value, vec![1.5, 4.0, 7.0]);
        // The sample after the 70 ns step covers one nominal interval, not 70 ns.
        assert_eq!(b.covered_ns, vec![20, 30, 20]);
        let s = aggregate(&t, &v, 10, 30, Agg::Sum);
        assert_eq!(s.value, vec![3.0, 12.0, 14.0]);
        let w = aggregate(&t, &v, 10, 30, Agg::DurationWeightedSum);
        assert_eq!(w.value, vec![30.0, 120.0, 140.0]);
    }

    #[test]
    fn extreme_times_do_not_overflow() {
        let t = [i64::MIN, 0, i64::MAX - 1, i64::MAX];
        let v = [1.0; 4];
        let b = aggregate(&t, &v, i64::MAX, 1 << 62, Agg::Mean);
        assert_eq!(b.k, vec![-2, 0, 1]);
        assert_eq!(b.value, vec![1.0; 3]);
        assert!(b.covered_ns.iter().all(|&c| c > 0));
    }
}
