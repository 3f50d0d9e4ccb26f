//! Feature derivation one grid row at a time: the engine `driftfuse apply` runs over a log of any
//! length in bounded memory.
//!
//! [`derive()`](crate::derive()) evaluates each expression over the whole grid at once. Two of its
//! choices depend on the whole series, so calling it on pieces of a log would not give its bits:
//! a `d/dt` offsets its values by the series' first finite value (to keep the sums small), and
//! recomputes its sliding sums from scratch every `width` bins counted from the grid's first row.
//! [`FeatureStream`] keeps exactly that state between rows (the first finite value seen, the
//! position since the first row) and runs the same [`WindowSums`] code, so fed the rows of an
//! [`Aligned`](crate::Aligned) table in order it returns, row for row, the bits `derive()` gives on
//! the whole table (`tests/stream.rs` checks this on grids with holes, warm-up and defines).
//! Memory is one ring per `lag` and `d/dt` (its window or lag in bins), whatever the log's length.
//!
//! Causal only: a centred window needs bins after the row, which a stream does not have yet.

use std::collections::VecDeque;

use crate::derive::{compile, WindowSums};
use crate::expr::BinOp;
use crate::graph::{slope_need, GraphNode};
use crate::resample::TIME_COLUMN;
use crate::{DeriveOptions, FeatureError, FeatureExpr, SlopeWindow, TimeSpan};

/// Most grid positions one [`FeatureStream::push`] may step over (a hole of the gap policy),
/// the same guard as resampling's bin limit.
const MAX_STEP: i64 = 50_000_000;

/// One evaluation node; children come before parents in [`FeatureStream::nodes`].
#[derive(Debug, Clone)]
enum Op {
    Const(f64),
    Input(usize),
    Neg(usize),
    Bin(BinOp, usize, usize),
    Powi(usize, i32),
    Powf(usize, f64),
    Mean(Vec<usize>),
    /// `from_start`: the argument minus its first finite value, once seen (NaN before).
    FromStart {
        arg: usize,
        first: Option<f64>,
    },
    Lag {
        arg: usize,
        bins: usize,
        ring: VecDeque<f64>,
    },
    Slope {
        arg: usize,
        width: usize,
        need: i64,
        /// The last `width + 1` values of the argument (the outgoing one included).
        ring: VecDeque<f64>,
        sums: WindowSums,
        /// The series' first finite value, once seen (derive's `y0`).
        y0: Option<f64>,
    },
}

impl Op {
    /// The stream's state machine for one node of the graph: the per-row walker.
    fn of(n: &GraphNode, options: &DeriveOptions) -> Op {
        match n {
            GraphNode::Const(x) => Op::Const(*x),
            GraphNode::Signal(j) => Op::Input(*j),
            GraphNode::Neg(a) => Op::Neg(*a),
            GraphNode::Bin(op, a, b) => Op::Bin(*op, *a, *b),
            GraphNode::Powi(a, n) => Op::Powi(*a, *n),
            GraphNode::Powf(a, p) => Op::Powf(*a, *p),
            GraphNode::Mean(args) => Op::Mean(args.clone()),
            GraphNode::FromStart(arg) => Op::FromStart {
                arg: *arg,
                first: None,
            },
            GraphNode::Lag { arg, bins } => Op::Lag {
                arg: *arg,
                bins: *bins,
                ring: VecDeque::with_capacity(bins + 1),
            },
            GraphNode::Slope { arg, bins } => Op::Slope {
                arg: *arg,
                width: *bins,
                need: slope_need(*bins, options.min_window_fraction) as i64,
                ring: VecDeque::with_capacity(bins + 2),
                sums: WindowSums::default(),
                y0: None,
            },
        }
    }
}

/// Streaming, bit-identical counterpart of [`derive()`](crate::derive()) for causal features.
///
/// Build it with the features, the options and the grid period, then [`push`](Self::push) the
/// aligned rows (time and the signal values in [`signals`](Self::signals) order) in time order.
#[derive(Debug, Clone)]
pub struct FeatureStream {
    signals: Vec<String>,
    features: Vec<String>,
    nodes: Vec<Op>,
    roots: Vec<usize>,
    values: Vec<f64>,
    period_ns: i64,
    period_s: f64,
    /// Time of the grid's first row and the next position to evaluate.
    t0: Option<i64>,
    next: i64,
    /// Longest window or lag, in bins (the warm-up of a fresh stream).
    history_bins: usize,
}

impl FeatureStream {
    /// Compiles `features` for a grid of `period` whose rows carry `signals` (the aligned
    /// table's signal columns, in the order [`push`](Self::push) will get them).
    ///
    /// # Errors
    /// The errors [`derive()`](crate::derive()) gives for the same input (unknown signal, a
    /// feature reading the target, a window or lag not a multiple of the period, a definition
    /// cycle, duplicate features, `min_window_fraction` out of range), and
    /// [`FeatureError::InvalidSpec`] for centred slopes, which read future bins.
    pub fn new(
        features: &[FeatureExpr],
        options: &DeriveOptions,
        period: TimeSpan,
        signals: &[String],
    ) -> Result<Self, FeatureError> {
        if options.slope != SlopeWindow::Causal {
            return Err(FeatureError::InvalidSpec {
                key: "slope",
                reason: "a centred d/dt window reads bins after the row, which a stream has not \
                         seen yet; streaming derivation needs slope = \"causal\""
                    .into(),
            });
        }
        let graph = compile(features, options, period, signals)?;
        let nodes: Vec<Op> = graph.nodes().iter().map(|n| Op::of(n, options)).collect();
        let hist = graph.history_bins();
        let roots = graph.outputs().to_vec();
        let history_bins = roots.iter().map(|&r| hist[r]).max().unwrap_or(0);
        let n = nodes.len();
        Ok(FeatureStream {
            signals: signals.to_vec(),
            features: features.iter().map(|f| f.name().to_string()).collect(),
            nodes,
            roots,
            values: vec![f64::NAN; n],
            period_ns: period.as_ns(),
            period_s: period.as_secs_f64(),
            t0: None,
            next: 0,
            history_bins,
        })
    }

    /// The signals [`push`](Self::push) takes, in order.
    pub fn signals(&self) -> &[String] {
        &self.signals
    }

    /// The feature names, in output order.
    pub fn features(&self) -> &[String] {
        &self.features
    }

    /// The most grid bins before a row that any feature reads (windows and lags along each
    /// expression, summed): a fresh stream's warm-up, and the history a row after a hole needs.
    pub fn history_bins(&self) -> usize {
        self.history_bins
    }

    /// Evaluates the row at `t_ns` with its `signals` values, writing each feature into `out`
    /// (NaN or infinite where undefined, where [`derive()`](crate::derive()) drops the row).
    /// Grid positions between the previous row and this one are holes (the gap policy's dropped
    /// bins) and are stepped through as undefined, as in `derive()`.
    ///
    /// # Errors
    /// [`FeatureError::BadColumn`] when `t_ns` is not on the grid of the first row, not after the
    /// previous row, or more than 50 million bins after it; [`FeatureError::InvalidSpec`] when
    /// `signals` or `out` has the wrong length.
    pub fn push(
        &mut self,
        t_ns: i64,
        signals: &[f64],
        out: &mut [f64],
    ) -> Result<(), FeatureError> {
        if signals.len() != self.signals.len() || out.len() != self.roots.len() {
            return Err(FeatureError::InvalidSpec {
                key: "push",
                reason: format!(
                    "expected {} signal values and room for {} features, got {} and {}",
                    self.signals.len(),
                    self.roots.len(),
                    signals.len(),
                    out.len()
                ),
            });
        }
        let t0 = *self.t0.get_or_insert(t_ns);
        let off = t_ns - t0;
        let k = off / self.period_ns;
        if off % self.period_ns != 0 || k < self.next || k - self.next > MAX_STEP {
            return Err(FeatureError::BadColumn {
                signal: "(aligned row)".into(),
                column: TIME_COLUMN,
                problem: format!(
                    "t_ns = {t_ns} is not on the {} ns grid after the previous row (first row at {t0}, next position {}); push rows in time order",
                    self.period_ns, self.next
                ),
            });
        }
        if self.next < k {
            let holes = vec![f64::NAN; signals.len()];
            while self.next < k {
                let p = self.next as usize;
                self.step(p, &holes);
                self.next += 1;
            }
        }
        self.step(k as usize, signals);
        self.next = k + 1;
        for (o, &r) in out.iter_mut().zip(&self.roots) {
            *o = self.values[r];
        }
        Ok(())
    }

    /// Evaluates grid position `p` (0 = the first row).
    fn step(&mut self, p: usize, inputs: &[f64]) {
        let period_s = self.period_s;
        for i in 0..self.nodes.len() {
            let (done, rest) = self.values.split_at_mut(i);
            let v = match &mut self.nodes[i] {
                Op::Const(x) => *x,
                Op::Input(j) => inputs[*j],
                Op::Neg(a) => -done[*a],
                Op::Bin(op, a, b) => {
                    let (x, y) = (done[*a], done[*b]);
                    match op {
                        BinOp::Add => x + y,
                        BinOp::Sub => x - y,
                        BinOp::Mul => x * y,
                        BinOp::Div => x / y,
                    }
                }
                Op::Powi(a, n) => done[*a].powi(*n),
                Op::Powf(a, p) => done[*a].powf(*p),
                Op::Mean(args) => {
                    let mut acc = 0.0;
                    for a in args.iter() {
                        acc += done[*a];
                    }
                    acc / args.len() as f64
                }
                Op::FromStart { arg, first } => {
                    let x = done[*arg];
                    if first.is_none() && x.is_finite() {
                        *first = Some(x);
                    }
                    x - first.unwrap_or(f64::NAN)
                }
                Op::Lag { arg, bins, ring } => {
                    ring.push_back(done[*arg]);
                    if ring.len() > *bins {
                        ring.pop_front().unwrap_or(f64::NAN)
                    } else {
                        f64::NAN
                    }
                }
                Op::Slope {
                    arg,
                    width,
                    need,
                    ring,
                    sums,
                    y0,
                } => {
                    let x = done[*arg];
                    if y0.is_none() && x.is_finite() {
                        *y0 = Some(x);
                    }
                    let y0v = y0.unwrap_or(0.0);
                    ring.push_back(x);
                    if ring.len() > *width + 1 {
                        ring.pop_front();
                    }
                    let w = *width;
                    if p + 1 < w {
                        f64::NAN
                    } else {
                        let start = p + 1 - w;
                        if start % w == 0 {
                            *sums =
                                WindowSums::over(ring.iter().skip(ring.len() - w).copied(), y0v);
                        } else {
                            // ring holds a[start-1 ..= p].
                            let outgoing = ring.front().copied().unwrap_or(f64::NAN);
                            sums.slide(outgoing, x, w, y0v);
                        }
                        if sums.count() >= *need {
                            sums.slope() / period_s
                        } else {
                            f64::NAN
                        }
                    }
                }
            };
            rest[0] = v;
        }
    }
}
