//! The bounded-memory feature engine: samples in, one row per grid bin out, with the bits the
//! pipeline's whole-log `resample` + `derive` give.
//!
//! Samples are buffered per signal and cut into chunks of whole grid bins. Each chunk
//! `[cut, cut + chunk)` is resampled with the pipeline's own [`resample()`] over a window that
//! reaches `back` before it (the hold fill's `max_gap`, the first sample's covered duration, two
//! bins and a margin) and `look` after it (the linear fill's `max_gap`, when that is the policy):
//! only the chunk's own bins are kept, and their values are those of the whole-log resample, since
//! a bin's value, coverage and fill depend on nothing farther away. The kept rows go through one
//! [`FeatureStream`] for the whole log, whose state (the first finite value, the window position
//! since the first row) makes every feature bit-identical to [`driftfuse_features::derive()`]
//! over the whole grid. Memory: one chunk of samples plus the stream's rings.
//!
//! One estimate is per chunk rather than per log: each signal's nominal sample interval (the
//! median time step, which sets a sample's covered duration after a step over 1.5 intervals, and
//! the first sample's). On a log sampled at a steady rate both are the same number.

use std::collections::{BTreeMap, VecDeque};

use driftfuse_features::{
    resample, DeriveOptions, FeatureError, FeatureExpr, FeatureStream, GapFill, ResampleSpec,
    TimeSpan, RATE_COLUMN, TIME_COLUMN, VALUE_COLUMN,
};
use polars::prelude::{Column, DataFrame};

fn polars_err(context: String) -> impl FnOnce(polars::error::PolarsError) -> FeatureError {
    move |source| FeatureError::Polars { context, source }
}

/// What the engine computes.
#[derive(Debug, Clone)]
pub struct EngineSpec {
    /// The resampling (grid period, coverage, gap policy, the gyro as signal `gyro.signal`).
    pub resample: ResampleSpec,
    /// The signals besides the gyro, in the order [`Engine::push`] numbers them from 1 (the gyro
    /// is 0).
    pub signals: Vec<String>,
    /// The features, in the model's column order.
    pub features: Vec<FeatureExpr>,
    /// Derivation settings (causal slopes).
    pub derive: DeriveOptions,
    /// Bins per chunk, as a span (a whole number of grid periods).
    pub chunk: TimeSpan,
}

/// One grid bin from the first row on.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Bin start, ns (the bin is `[t_ns, t_ns + period)`).
    pub t_ns: i64,
    /// The gyro rate of the bin, deg/h; `None` for a bin the gap policy dropped.
    pub rate_dph: Option<f64>,
    /// The features (NaN or infinite where undefined); empty for a dropped bin.
    pub features: Vec<f64>,
}

impl Row {
    /// Whether every feature is defined (finite), as `derive` keeps a row.
    pub fn defined(&self) -> bool {
        self.rate_dph.is_some() && self.features.iter().all(|v| v.is_finite())
    }
}

/// The streaming engine.
#[derive(Debug)]
pub struct Engine {
    spec: EngineSpec,
    names: Vec<String>,
    stream: FeatureStream,
    buffers: Vec<VecDeque<(i64, f64)>>,
    period_ns: i64,
    chunk_ns: i64,
    back_ns: i64,
    look_ns: i64,
    cut: Option<i64>,
    last_t: i64,
    /// Start of the next bin to report (holes are reported as dropped rows).
    next_row: Option<i64>,
    intervals: BTreeMap<String, i64>,
}

impl Engine {
    /// An engine for `spec`.
    ///
    /// # Errors
    /// What [`FeatureStream::new`] refuses (centred slopes, unknown signals, windows that are not
    /// multiples of the period), and [`FeatureError::InvalidSpec`] for a chunk that is not a
    /// positive multiple of the period.
    pub fn new(spec: EngineSpec) -> Result<Self, FeatureError> {
        let period_ns = spec.resample.period.as_ns();
        let chunk_ns = spec.chunk.as_ns();
        if period_ns <= 0 || chunk_ns <= 0 || chunk_ns % period_ns != 0 {
            return Err(FeatureError::InvalidSpec {
                key: "chunk",
                reason: format!(
                    "the chunk ({}) must be a positive whole number of grid periods ({})",
                    spec.chunk, spec.resample.period
                ),
            });
        }
        let stream = FeatureStream::new(
            &spec.features,
            &spec.derive,
            spec.resample.period,
            &spec.signals,
        )?;
        let max_gap = spec.resample.max_gap.as_ns();
        let round = |ns: i64| (ns + period_ns - 1) / period_ns * period_ns;
        let back_ns = round(max_gap + 2 * period_ns + 120_000_000_000);
        let look_ns = match spec.resample.fill {
            GapFill::Hold => 0,
            GapFill::Linear => round(max_gap + period_ns),
            // A fill policy newer than this engine: its reach is unknown, so no overlap is safe.
            _ => {
                return Err(FeatureError::InvalidSpec {
                    key: "grid.fill",
                    reason: "this gap fill is not supported by the streaming engine".into(),
                })
            }
        };
        let mut names = vec![spec.resample.gyro.signal.clone()];
        names.extend(spec.signals.iter().cloned());
        Ok(Engine {
            buffers: vec![VecDeque::new(); names.len()],
            names,
            stream,
            period_ns,
            chunk_ns,
            back_ns,
            look_ns,
            cut: None,
            last_t: i64::MIN,
            next_row: None,
            intervals: BTreeMap::new(),
            spec,
        })
    }

    /// The feature stream's warm-up: bins of history the longest feature reads.
    pub fn history_bins(&self) -> usize {
        self.stream.history_bins()
    }

    /// Each signal's nominal sample interval, ns, as the first chunk that held it measured it.
    pub fn sample_intervals(&self) -> &BTreeMap<String, i64> {
        &self.intervals
    }

    /// Adds a sample of signal `signal` (0 = the gyro, then [`EngineSpec::signals`] from 1).
    /// Samples of one signal come in time order (log-time order reading gives that).
    pub fn push(&mut self, signal: usize, t_ns: i64, value: f64) {
        if self.cut.is_none() {
            self.cut = Some(t_ns.div_euclid(self.period_ns) * self.period_ns);
        }
        self.last_t = self.last_t.max(t_ns);
        if let Some(b) = self.buffers.get_mut(signal) {
            b.push_back((t_ns, value));
        }
    }

    /// Processes every chunk whose window is complete when every sample before `now_ns` is in
    /// (reading in log-time order, the log time of the message at hand).
    ///
    /// # Errors
    /// Resampling errors other than "no rows in this chunk" (a non-finite value, a bad spec).
    pub fn advance(&mut self, now_ns: i64, out: &mut Vec<Row>) -> Result<(), FeatureError> {
        while let Some(cut) = self.cut {
            let end = cut + self.chunk_ns;
            if end + self.look_ns > now_ns {
                break;
            }
            self.chunk(cut, end, out)?;
            self.cut = Some(end);
        }
        Ok(())
    }

    /// Processes what is left after the last sample.
    ///
    /// # Errors
    /// As [`advance`](Self::advance).
    pub fn finish(&mut self, out: &mut Vec<Row>) -> Result<(), FeatureError> {
        while let Some(cut) = self.cut {
            if cut > self.last_t {
                break;
            }
            let end = cut + self.chunk_ns;
            self.chunk(cut, end, out)?;
            self.cut = Some(end);
        }
        Ok(())
    }

    fn chunk(&mut self, cut: i64, end: i64, out: &mut Vec<Row>) -> Result<(), FeatureError> {
        let lo = cut - self.back_ns;
        let hi = end + self.look_ns;
        let (frames, empty) = self.frames(lo, hi)?;
        let aligned = if empty {
            None
        } else {
            match resample(&frames, &self.spec.resample) {
                Ok(a) => Some(a),
                Err(FeatureError::NoRows { .. }) | Err(FeatureError::EmptySignal { .. }) => None,
                Err(e) => return Err(e),
            }
        };
        if let Some(a) = &aligned {
            for (name, g) in &a.gap_report.per_signal {
                self.intervals
                    .entry(name.clone())
                    .or_insert(g.sample_interval_ns);
            }
            let read = |c: &str| polars_err(format!("reading the aligned `{c}`"));
            let t: Vec<i64> = a
                .frame
                .column(TIME_COLUMN)
                .and_then(|c| c.i64().map(|ca| ca.into_no_null_iter().collect()))
                .map_err(read(TIME_COLUMN))?;
            let f64s = |c: &str| -> Result<Vec<f64>, FeatureError> {
                a.frame
                    .column(c)
                    .and_then(|col| {
                        col.f64()
                            .map(|ca| ca.iter().map(|x| x.unwrap_or(f64::NAN)).collect())
                    })
                    .map_err(read(c))
            };
            let rate = f64s(RATE_COLUMN)?;
            let signals: Vec<Vec<f64>> = self
                .spec
                .signals
                .iter()
                .map(|s| f64s(s))
                .collect::<Result<_, _>>()?;
            let mut values = vec![0.0; signals.len()];
            for (i, &ti) in t.iter().enumerate() {
                if ti < cut || ti >= end {
                    continue;
                }
                if let Some(mut next) = self.next_row {
                    while next < ti {
                        out.push(Row {
                            t_ns: next,
                            rate_dph: None,
                            features: Vec::new(),
                        });
                        next += self.period_ns;
                    }
                }
                for (v, s) in values.iter_mut().zip(&signals) {
                    *v = s[i];
                }
                let mut f = vec![f64::NAN; self.spec.features.len()];
                self.stream.push(ti, &values, &mut f)?;
                out.push(Row {
                    t_ns: ti,
                    rate_dph: Some(rate[i]),
                    features: f,
                });
                self.next_row = Some(ti + self.period_ns);
            }
        }
        let keep_from = end - self.back_ns;
        for b in &mut self.buffers {
            while b.front().is_some_and(|(t, _)| *t < keep_from) {
                b.pop_front();
            }
        }
        Ok(())
    }

    /// Each signal's buffered samples in `[lo, hi)` as a frame in time order, and whether any
    /// signal has none.
    fn frames(&self, lo: i64, hi: i64) -> Result<(Vec<(String, DataFrame)>, bool), FeatureError> {
        let mut frames = Vec::with_capacity(self.buffers.len());
        let mut empty = false;
        for (name, buf) in self.names.iter().zip(&self.buffers) {
            let mut pts: Vec<(i64, f64)> = buf
                .iter()
                .filter(|(t, _)| *t >= lo && *t < hi)
                .copied()
                .collect();
            // Stable, as ingest sorts (equal stamps keep read order).
            if pts.windows(2).any(|w| w[1].0 < w[0].0) {
                pts.sort_by_key(|p| p.0);
            }
            empty |= pts.is_empty();
            let (t, v): (Vec<i64>, Vec<f64>) = pts.into_iter().unzip();
            let n = t.len();
            let frame = DataFrame::new(
                n,
                vec![
                    Column::new(TIME_COLUMN.into(), t),
                    Column::new(VALUE_COLUMN.into(), v),
                ],
            )
            .map_err(polars_err(format!("building the frame of `{name}`")))?;
            frames.push((name.clone(), frame));
        }
        Ok((frames, empty))
    }
}
