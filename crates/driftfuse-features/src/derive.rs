//! Evaluate feature expressions over an aligned table into a feature table.

use std::collections::BTreeMap;

use ndarray::{Array1, Array2};
use polars::prelude::{Column, DataFrame, NamedFrom, Series};
use polars::series::IsSorted;
use serde::{Deserialize, Serialize};

use crate::error::closest;
use crate::expr::BinOp;
use crate::graph::{slope_need, FeatureGraph, GraphNode};
use crate::resample::{BIAS_COLUMN, RATE_COLUMN, TIME_COLUMN};
use crate::{Aligned, FeatureError, FeatureExpr, TimeSpan};

/// Where a `d/dt(x)@W` window sits relative to the row it is computed for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
pub enum SlopeWindow {
    /// Only the row and the `W/period - 1` bins before it: uses no future samples, so a fitted model
    /// can run in real time, provided the grid was resampled with the causal gap fill
    /// ([`crate::GapFill::Hold`], the default); a bin filled with [`crate::GapFill::Linear`] already
    /// reads the next present bin. The default.
    #[default]
    Causal,
    /// `W/(2 period)` bins either side of the row (an odd number of bins in all). Not causal.
    #[serde(alias = "centered")]
    Centred,
}

/// Settings for [`derive()`]. Deserializes from TOML with unknown keys rejected; missing keys take the
/// defaults.
///
/// Causality is end to end: `slope = "causal"` (the default) only looks back along the grid, and the
/// grid's filled bins are causal only with `fill = "hold"` in [`crate::ResampleSpec`] (also the
/// default). With `fill = "linear"` a filled bin interpolates towards the next present bin, so a
/// "causal" slope or lag over it uses a sample from after the row: fine offline, not in real time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeriveOptions {
    /// Window placement for every `d/dt(...)@W`.
    pub slope: SlopeWindow,
    /// Smallest fraction of a slope window's bins that must be present (not dropped by the gap
    /// policy) for the slope to be defined, in (0, 1]. At least two bins are always required.
    pub min_window_fraction: f64,
    /// Named sub-expressions that features may use like signals, e.g. `T = "mean(T_a,T_b)"` so that
    /// `T^2` and `d/dt(T)@10min` read the mean thermometer. A name may not be a signal's name;
    /// definitions may use each other, but not in a cycle.
    pub define: BTreeMap<String, FeatureExpr>,
}

impl DeriveOptions {
    /// The signals `features` read, through `define`d names, in first-use order without repeats:
    /// the signals to pass to [`crate::resample()`].
    pub fn signals_of(&self, features: &[FeatureExpr]) -> Vec<String> {
        let mut out = Vec::new();
        let mut stack: Vec<&str> = Vec::new();
        for f in features {
            self.collect_signals(f, &mut stack, &mut out);
        }
        out
    }

    fn collect_signals<'a>(
        &'a self,
        f: &'a FeatureExpr,
        stack: &mut Vec<&'a str>,
        out: &mut Vec<String>,
    ) {
        for name in f.signals() {
            match self.define.get_key_value(&name) {
                Some((key, def)) if !stack.contains(&key.as_str()) => {
                    stack.push(key);
                    self.collect_signals(def, stack, out);
                    stack.pop();
                }
                Some(_) => {}
                None => {
                    if !out.contains(&name) {
                        out.push(name);
                    }
                }
            }
        }
    }
}

impl Default for DeriveOptions {
    fn default() -> Self {
        Self {
            slope: SlopeWindow::Causal,
            min_window_fraction: 0.75,
            define: BTreeMap::new(),
        }
    }
}

/// How many rows derivation dropped, and why.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct DeriveReport {
    /// Rows of the aligned table.
    pub input_rows: usize,
    /// Rows of the feature table: those where every feature is defined.
    pub output_rows: usize,
    /// For each feature (in order), the aligned rows where it was undefined (window warm-up, lag
    /// before the start, too few bins in a window, division by zero). A row can count under several.
    pub undefined_rows: Vec<(String, usize)>,
}

/// Features on a grid: columns `t_ns`, one `f64` column per feature (named by its expression),
/// `rate_dph` and `bias_dph` (the target). Every value is finite.
#[derive(Debug, Clone)]
pub struct FeatureTable {
    /// The table.
    pub frame: DataFrame,
    /// Feature column names, in the order given to [`derive()`].
    pub features: Vec<String>,
    /// Rows dropped and why.
    pub report: DeriveReport,
    /// The grid period.
    pub period: TimeSpan,
}

impl FeatureTable {
    /// The features `names` (in that order) as an `n × d` matrix, with the rows' `t_ns`.
    ///
    /// # Errors
    /// [`FeatureError::UnknownFeature`] for a name that is not a feature column.
    pub fn to_matrix<S: AsRef<str>>(
        &self,
        names: &[S],
    ) -> Result<(Array2<f64>, Vec<i64>), FeatureError> {
        let mut cols = Vec::with_capacity(names.len());
        for name in names {
            let name = name.as_ref();
            if !self.features.iter().any(|f| f == name) {
                return Err(FeatureError::UnknownFeature {
                    name: name.to_string(),
                    suggestion: closest(name, self.features.iter().map(String::as_str)),
                    available: self.features.clone(),
                });
            }
            cols.push(self.f64_column(name)?);
        }
        let n = self.frame.height();
        let m = Array2::from_shape_fn((n, cols.len()), |(i, j)| cols[j][i]);
        Ok((m, self.times_ns()?))
    }

    /// The target, `bias_dph`, one value per row.
    ///
    /// # Errors
    /// Only if the frame was altered and lost the column.
    pub fn target_dph(&self) -> Result<Array1<f64>, FeatureError> {
        Ok(Array1::from(self.f64_column(BIAS_COLUMN)?))
    }

    /// The measured rate, `rate_dph`, one value per row.
    ///
    /// # Errors
    /// Only if the frame was altered and lost the column.
    pub fn rate_dph(&self) -> Result<Array1<f64>, FeatureError> {
        Ok(Array1::from(self.f64_column(RATE_COLUMN)?))
    }

    /// The rows' times, ns since the log epoch (bin starts).
    ///
    /// # Errors
    /// Only if the frame was altered and lost the column.
    pub fn times_ns(&self) -> Result<Vec<i64>, FeatureError> {
        let c = self
            .frame
            .column(TIME_COLUMN)
            .map_err(FeatureError::polars("reading t_ns of the feature table"))?;
        Ok(c.i64()
            .map_err(FeatureError::polars("reading t_ns of the feature table"))?
            .into_no_null_iter()
            .collect())
    }

    fn f64_column(&self, name: &str) -> Result<Vec<f64>, FeatureError> {
        let c = self
            .frame
            .column(name)
            .map_err(FeatureError::polars(format!("reading column `{name}`")))?;
        Ok(c.f64()
            .map_err(FeatureError::polars(format!("reading column `{name}`")))?
            .iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect())
    }
}

/// The checks [`derive`] and [`crate::FeatureStream::new`] both make of their input, then the
/// lowering both evaluate: `min_window_fraction` in (0, 1], each feature named once, no
/// `define` name shadowing a column of the grid (`signals` or the time, rate and bias columns),
/// and what [`FeatureGraph::lower`] checks (signals, the target, cycles, grid multiples, a
/// positive period).
pub(crate) fn compile(
    features: &[FeatureExpr],
    options: &DeriveOptions,
    period: TimeSpan,
    signals: &[String],
) -> Result<FeatureGraph, FeatureError> {
    if !(options.min_window_fraction > 0.0 && options.min_window_fraction <= 1.0) {
        return Err(FeatureError::InvalidSpec {
            key: "min_window_fraction",
            reason: format!("must be in (0, 1], got {}", options.min_window_fraction),
        });
    }
    for (i, f) in features.iter().enumerate() {
        if features[..i].iter().any(|g| g.name() == f.name()) {
            return Err(FeatureError::FeatureName {
                name: f.name().to_string(),
                problem: "is given twice; list each feature once".into(),
            });
        }
    }
    for name in options.define.keys() {
        if signals.iter().any(|s| s == name)
            || [TIME_COLUMN, RATE_COLUMN, BIAS_COLUMN].contains(&name.as_str())
        {
            return Err(FeatureError::FeatureName {
                name: name.clone(),
                problem: "is defined in `define` but is also a column of the aligned table; pick another name".into(),
            });
        }
    }
    FeatureGraph::lower(features, &options.define, period, signals)
}

/// Derive `features` on the grid of `aligned`.
///
/// Features are evaluated over the full regular grid from the first to the last aligned row, with the
/// gap policy's holes undefined, so lags and windows measure time, not rows. A row is kept when every
/// feature is defined and finite there; the rest are dropped and counted in the report.
///
/// # Errors
/// An unknown signal (with the position in the expression and the closest name), a feature reading
/// the target, a window or lag that is not a multiple of the grid period, duplicate feature names, or
/// no rows left.
pub fn derive(
    aligned: &Aligned,
    features: &[FeatureExpr],
    options: &DeriveOptions,
) -> Result<FeatureTable, FeatureError> {
    let graph = compile(features, options, aligned.period, &aligned.signals)?;
    let frame = &aligned.frame;
    let t: Vec<i64> = frame
        .column(TIME_COLUMN)
        .and_then(|c| c.i64().map(|ca| ca.into_no_null_iter().collect()))
        .map_err(FeatureError::polars("reading t_ns of the aligned table"))?;
    // Positive: compile() checked it.
    let period_ns = aligned.period.as_ns();
    let t0 = t.first().copied().unwrap_or(0);
    if let Some(row) =
        (0..t.len()).find(|&i| (t[i] - t0) % period_ns != 0 || (i > 0 && t[i] <= t[i - 1]))
    {
        return Err(FeatureError::BadColumn {
            signal: "(aligned table)".into(),
            column: TIME_COLUMN,
            problem: format!(
                "row {row} (t_ns = {}) is not on the {} grid after the row before; build the table with resample()",
                t[row], aligned.period
            ),
        });
    }
    let index: Vec<usize> = t.iter().map(|&x| ((x - t0) / period_ns) as usize).collect();
    let len = index.last().map_or(0, |k| k + 1);
    let grid = Grid {
        aligned,
        index: &index,
        len,
    };
    let nodes = grid.evaluate(&graph, options)?;
    let values: Vec<&Vec<f64>> = graph.outputs().iter().map(|&o| &nodes[o]).collect();
    let (keep, report) = kept_rows(&index, &values, features)?;

    // Rows of the aligned table at the kept grid positions, for t_ns, rate and bias.
    let mut row_of = vec![usize::MAX; len];
    for (row, &k) in index.iter().enumerate() {
        row_of[k] = row;
    }
    let rows: Vec<usize> = keep.iter().map(|&k| row_of[k]).collect();
    let mut ts = Series::new(
        TIME_COLUMN.into(),
        rows.iter().map(|&r| t[r]).collect::<Vec<i64>>(),
    );
    ts.set_sorted_flag(IsSorted::Ascending);
    let mut columns = vec![Column::from(ts)];
    for (f, v) in features.iter().zip(&values) {
        let col: Vec<f64> = keep.iter().map(|&k| v[k]).collect();
        columns.push(Column::new(f.name().into(), col));
    }
    for name in [RATE_COLUMN, BIAS_COLUMN] {
        let src = grid.column(name)?;
        let col: Vec<f64> = keep.iter().map(|&k| src[k]).collect();
        columns.push(Column::new(name.into(), col));
    }
    let out = DataFrame::new(keep.len(), columns)
        .map_err(FeatureError::polars("assembling the feature table"))?;
    Ok(FeatureTable {
        frame: out,
        features: features.iter().map(|f| f.name().to_string()).collect(),
        report,
        period: aligned.period,
    })
}

/// The grid positions where every feature is defined and finite, and the report counting the
/// rows each feature left undefined; an error when none is left.
fn kept_rows(
    index: &[usize],
    values: &[&Vec<f64>],
    features: &[FeatureExpr],
) -> Result<(Vec<usize>, DeriveReport), FeatureError> {
    let mut keep = Vec::with_capacity(index.len());
    let mut undefined = vec![0usize; features.len()];
    for &k in index {
        let mut ok = true;
        for (j, v) in values.iter().enumerate() {
            if !v[k].is_finite() {
                undefined[j] += 1;
                ok = false;
            }
        }
        if ok {
            keep.push(k);
        }
    }
    let report = DeriveReport {
        input_rows: index.len(),
        output_rows: keep.len(),
        undefined_rows: features
            .iter()
            .zip(&undefined)
            .map(|(f, n)| (f.name().to_string(), *n))
            .collect(),
    };
    if keep.is_empty() && !index.is_empty() {
        let detail: Vec<String> = report
            .undefined_rows
            .iter()
            .map(|(f, n)| format!("`{f}` undefined on {n}"))
            .collect();
        return Err(FeatureError::NoRows {
            reason: format!(
                "no row of {} has every feature defined ({}); shorten windows/lags or use a longer log",
                index.len(),
                detail.join(", ")
            ),
        });
    }
    Ok((keep, report))
}

/// The aligned table on its full grid: row `r` of the table is grid position `index[r]`.
struct Grid<'a> {
    aligned: &'a Aligned,
    index: &'a [usize],
    /// Grid length.
    len: usize,
}

impl Grid<'_> {
    /// A column of the aligned table spread onto the full grid, NaN in the holes.
    fn column(&self, name: &str) -> Result<Vec<f64>, FeatureError> {
        let ca = self
            .aligned
            .frame
            .column(name)
            .and_then(|c| {
                c.f64()
                    .map(|ca| ca.iter().map(|x| x.unwrap_or(f64::NAN)).collect::<Vec<_>>())
            })
            .map_err(FeatureError::polars(format!("reading column `{name}`")))?;
        let mut out = vec![f64::NAN; self.len];
        for (row, &k) in self.index.iter().enumerate() {
            out[k] = ca[row];
        }
        Ok(out)
    }

    /// Every node of `graph` over the whole grid, in node order: the batch walker.
    fn evaluate(
        &self,
        graph: &FeatureGraph,
        options: &DeriveOptions,
    ) -> Result<Vec<Vec<f64>>, FeatureError> {
        let period_s = graph.period().as_secs_f64();
        // A node's values are freed after its last reader (outputs are kept), so memory is
        // the live nodes' columns, not every node's.
        let mut last_read = vec![usize::MAX; graph.nodes().len()];
        for (i, n) in graph.nodes().iter().enumerate() {
            for a in n.args() {
                last_read[a] = i;
            }
        }
        for &o in graph.outputs() {
            last_read[o] = usize::MAX;
        }
        let mut v: Vec<Vec<f64>> = Vec::with_capacity(graph.nodes().len());
        for (i, n) in graph.nodes().iter().enumerate() {
            let out = match n {
                GraphNode::Const(x) => vec![*x; self.len],
                GraphNode::Signal(j) => self.column(&graph.signals()[*j])?,
                GraphNode::Neg(a) => v[*a].iter().map(|x| -x).collect(),
                GraphNode::Bin(op, a, b) => {
                    let op = *op;
                    v[*a]
                        .iter()
                        .zip(&v[*b])
                        .map(|(x, y)| match op {
                            BinOp::Add => x + y,
                            BinOp::Sub => x - y,
                            BinOp::Mul => x * y,
                            BinOp::Div => x / y,
                        })
                        .collect()
                }
                GraphNode::Powi(a, n) => v[*a].iter().map(|x| x.powi(*n)).collect(),
                GraphNode::Powf(a, p) => v[*a].iter().map(|x| x.powf(*p)).collect(),
                GraphNode::Mean(args) => {
                    let mut acc = vec![0.0; self.len];
                    for a in args {
                        for (s, x) in acc.iter_mut().zip(&v[*a]) {
                            *s += x;
                        }
                    }
                    let n = args.len() as f64;
                    acc.into_iter().map(|s| s / n).collect()
                }
                GraphNode::Lag { arg, bins } => {
                    let (a, m) = (&v[*arg], *bins);
                    (0..self.len)
                        .map(|k| if k >= m { a[k - m] } else { f64::NAN })
                        .collect()
                }
                GraphNode::FromStart(arg) => {
                    let a = &v[*arg];
                    // Rows before the first finite one are not finite themselves.
                    match a.iter().copied().find(|x| x.is_finite()) {
                        Some(first) => a.iter().map(|x| x - first).collect(),
                        None => vec![f64::NAN; self.len],
                    }
                }
                GraphNode::Slope { arg, bins } => slope(&v[*arg], *bins, options, period_s),
            };
            v.push(out);
            for a in n.args() {
                if last_read[a] == i {
                    v[a] = Vec::new();
                }
            }
        }
        Ok(v)
    }
}

/// Least-squares slope per second of `a` over a window of `n` bins ending at (causal) or centred on
/// each position. NaN where the window leaves the grid or holds too few finite values.
///
/// O(len): the window's sums slide one bin at a time and are recomputed from scratch every `width`
/// bins, so rounding cannot build up over a long series. The position sums are exact integers.
fn slope(a: &[f64], n: usize, options: &DeriveOptions, period_s: f64) -> Vec<f64> {
    let len = a.len();
    let (before, after) = match options.slope {
        SlopeWindow::Causal => (n - 1, 0),
        SlopeWindow::Centred => (n / 2, n / 2),
    };
    let width = before + after + 1;
    let need = slope_need(width, options.min_window_fraction);
    let mut out = vec![f64::NAN; len];
    if len < width {
        return out;
    }
    // Offset the values by one of them so the sums stay small.
    let y0 = a.iter().copied().find(|y| y.is_finite()).unwrap_or(0.0);
    let mut sums = WindowSums::default();
    for start in 0..=len - width {
        if start % width == 0 {
            sums = WindowSums::over(a[start..start + width].iter().copied(), y0);
        } else {
            sums.slide(a[start - 1], a[start + width - 1], width, y0);
        }
        if sums.count() >= need as i64 {
            out[start + before] = sums.slope() / period_s;
        }
    }
    out
}

/// Sums over the finite values of a window, positions `x` counted from the window's first bin.
#[derive(Debug, Clone, Default)]
pub(crate) struct WindowSums {
    count: i64,
    sx: i64,
    sxx: i128,
    sy: f64,
    sxy: f64,
}

impl WindowSums {
    pub(crate) fn over(w: impl IntoIterator<Item = f64>, y0: f64) -> Self {
        let mut s = Self::default();
        for (x, y) in w.into_iter().enumerate() {
            s.add(x as i64, y, y0);
        }
        s
    }

    fn add(&mut self, x: i64, y: f64, y0: f64) {
        if y.is_finite() {
            let y = y - y0;
            self.count += 1;
            self.sx += x;
            self.sxx += i128::from(x) * i128::from(x);
            self.sy += y;
            self.sxy += x as f64 * y;
        }
    }

    /// Drop the value at position 0, move every position down by one, add `incoming` at the end.
    pub(crate) fn slide(&mut self, outgoing: f64, incoming: f64, width: usize, y0: f64) {
        if outgoing.is_finite() {
            self.count -= 1;
            self.sy -= outgoing - y0;
        }
        // Σ(x-1)² = Σx² - 2Σx + n, Σ(x-1)y = Σxy - Σy, Σ(x-1) = Σx - n.
        self.sxx -= 2 * i128::from(self.sx) - i128::from(self.count);
        self.sxy -= self.sy;
        self.sx -= self.count;
        self.add(width as i64 - 1, incoming, y0);
    }

    /// Finite values in the window.
    pub(crate) fn count(&self) -> i64 {
        self.count
    }

    /// Slope per bin: (nΣxy − ΣxΣy) / (nΣx² − (Σx)²), the denominator exact.
    pub(crate) fn slope(&self) -> f64 {
        let n = self.count as f64;
        let den = i128::from(self.count) * self.sxx - i128::from(self.sx) * i128::from(self.sx);
        (n * self.sxy - self.sx as f64 * self.sy) / den as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct two-pass least squares over each window: the reference for the sliding sums.
    fn direct(a: &[f64], before: usize, after: usize, need: usize) -> Vec<f64> {
        (0..a.len())
            .map(|k| {
                if k < before || k + after >= a.len() {
                    return f64::NAN;
                }
                let pts: Vec<(f64, f64)> = (k - before..=k + after)
                    .filter(|&i| a[i].is_finite())
                    .map(|i| (i as f64, a[i]))
                    .collect();
                if pts.len() < need {
                    return f64::NAN;
                }
                let n = pts.len() as f64;
                let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
                let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
                let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
                let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
                sxy / sxx
            })
            .collect()
    }

    #[test]
    fn sliding_slope_matches_direct_least_squares() {
        let a: Vec<f64> = (0..20_000)
            .map(|i| {
                if i % 23 == 5 || (900..960).contains(&i) {
                    f64::NAN
                } else {
                    let x = i as f64;
                    40.0 + 15.0 * (x / 3000.0).sin() + 0.01 * (x * 1.7).sin()
                }
            })
            .collect();
        for (slope_window, n) in [(SlopeWindow::Causal, 37), (SlopeWindow::Centred, 600)] {
            let options = DeriveOptions {
                slope: slope_window,
                ..DeriveOptions::default()
            };
            let got = slope(&a, n, &options, 1.0);
            let (before, after) = match slope_window {
                SlopeWindow::Causal => (n - 1, 0),
                SlopeWindow::Centred => (n / 2, n / 2),
            };
            let need = ((0.75 * (before + after + 1) as f64).ceil() as usize).max(2);
            let want = direct(&a, before, after, need);
            let mut defined = 0;
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(g.is_finite(), w.is_finite(), "definedness at {k}");
                if w.is_finite() {
                    defined += 1;
                    assert!((g - w).abs() <= 1e-9 * w.abs().max(1e-3), "{k}: {g} vs {w}");
                }
            }
            assert!(defined > 15_000);
        }
    }
}
