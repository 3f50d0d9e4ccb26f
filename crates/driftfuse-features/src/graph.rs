//! The one lowering of feature expressions: [`FeatureGraph`], the per-bin node graph that batch
//! derivation (`derive`), streaming (`FeatureStream`) and driftfuse-export's C and Rust emitters
//! all walk.
//!
//! Lowering resolves what every walker needs resolved the same way: `define`d names inlined (a
//! cycle is an error), signals as indices into the input list, the target refused, windows and
//! lags as whole grid periods, `grad(a, b)` as `a - b`, and identical subexpressions shared (one
//! node, so a value two features read is computed once). The meaning of each node, what a walker
//! computes for it, is written once per walker: element-wise over a whole grid in `derive`, one
//! row at a time with its state in the stream, and as code in each emitted language. Every walker
//! matches [`GraphNode`] without a wildcard arm, so a new node kind does not compile until each
//! one handles it, and `tests/stream.rs` (`every_node_kind_is_walked`) evaluates a graph holding
//! every kind through both Rust walkers bit for bit.

use std::collections::{BTreeMap, HashMap};

use crate::error::closest;
use crate::expr::{BinOp, Node};
use crate::resample::{BIAS_COLUMN, RATE_COLUMN};
use crate::{FeatureError, FeatureExpr, TimeSpan};

/// One per-bin node; its arguments are earlier nodes of [`FeatureGraph::nodes`].
#[derive(Debug, Clone, PartialEq)]
pub enum GraphNode {
    /// A number literal.
    Const(f64),
    /// Input signal `j` ([`FeatureGraph::signals`] order); NaN in a hole.
    Signal(usize),
    /// `-a`.
    Neg(usize),
    /// `a op b` (`grad(a, b)` is `a - b`).
    Bin(BinOp, usize, usize),
    /// `a ^ p` for an integral `p` within `i32` (`powi`).
    Powi(usize, i32),
    /// `a ^ p` for any other `p` (`powf`).
    Powf(usize, f64),
    /// `mean(args)`: `((0 + a) + b + ...) / n`, in argument order.
    Mean(Vec<usize>),
    /// The argument `bins` grid periods earlier (NaN before that).
    Lag {
        /// Argument node.
        arg: usize,
        /// Periods, at least 1.
        bins: usize,
    },
    /// The argument minus its first finite value (NaN before it).
    FromStart(usize),
    /// Least-squares slope per second of the argument over a window of `bins` grid periods
    /// (causal: ending at the row; centred: around it, as the run's `SlopeWindow` says).
    Slope {
        /// Argument node.
        arg: usize,
        /// Window, periods, at least 2.
        bins: usize,
    },
}

impl GraphNode {
    /// The nodes this one reads.
    pub fn args(&self) -> Vec<usize> {
        match self {
            GraphNode::Const(_) | GraphNode::Signal(_) => Vec::new(),
            GraphNode::Neg(a)
            | GraphNode::Powi(a, _)
            | GraphNode::Powf(a, _)
            | GraphNode::FromStart(a)
            | GraphNode::Lag { arg: a, .. }
            | GraphNode::Slope { arg: a, .. } => vec![*a],
            GraphNode::Bin(_, a, b) => vec![*a, *b],
            GraphNode::Mean(args) => args.clone(),
        }
    }
}

/// Fewest finite bins a causal slope over `width` bins needs to be defined: the share
/// `min_window_fraction` of the window, at least 2 (the rule `derive`, the stream and the
/// emitted code share).
pub fn slope_need(width: usize, min_window_fraction: f64) -> usize {
    ((min_window_fraction * width as f64).ceil() as usize).max(2)
}

/// Feature expressions lowered onto a grid: nodes in evaluation order (every argument before
/// its user), one output node per feature.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureGraph {
    signals: Vec<String>,
    nodes: Vec<GraphNode>,
    origin: Vec<usize>,
    outputs: Vec<usize>,
    period: TimeSpan,
}

impl FeatureGraph {
    /// Lowers `features` (reading the definitions in `define`) onto a grid of `period` whose
    /// rows carry `signals`.
    ///
    /// # Errors
    /// The first problem in feature order, each expression depth first: a feature reading the
    /// target, a definition cycle, an unknown signal (with the closest name), a window or lag
    /// not a whole number of periods ([`FeatureError::NotGridMultiple`]), or a period that is
    /// not positive.
    pub fn lower(
        features: &[FeatureExpr],
        define: &BTreeMap<String, FeatureExpr>,
        period: TimeSpan,
        signals: &[String],
    ) -> Result<Self, FeatureError> {
        if period.as_ns() <= 0 {
            return Err(FeatureError::InvalidSpec {
                key: "period",
                reason: "the grid period must be longer than 0s".into(),
            });
        }
        let mut l = Lowering {
            define,
            period,
            signals,
            nodes: Vec::new(),
            origin: Vec::new(),
            seen: HashMap::new(),
            active: Vec::new(),
            feature: 0,
        };
        let mut outputs = Vec::with_capacity(features.len());
        for (i, f) in features.iter().enumerate() {
            l.feature = i;
            outputs.push(l.node(f, f.root())?);
        }
        Ok(FeatureGraph {
            signals: signals.to_vec(),
            nodes: l.nodes,
            origin: l.origin,
            outputs,
            period,
        })
    }

    /// The input signals, in the order the walkers take their values.
    pub fn signals(&self) -> &[String] {
        &self.signals
    }

    /// The nodes, every argument before its user.
    pub fn nodes(&self) -> &[GraphNode] {
        &self.nodes
    }

    /// The output node of each feature, in feature order.
    pub fn outputs(&self) -> &[usize] {
        &self.outputs
    }

    /// The index of the first feature whose lowering made node `i` (for error messages).
    pub fn origin(&self, i: usize) -> usize {
        self.origin.get(i).copied().unwrap_or(0)
    }

    /// The grid period.
    pub fn period(&self) -> TimeSpan {
        self.period
    }

    /// Per node, the grid bins before a row its value reads (windows and lags along the path
    /// summed; a causal window of `w` bins reads `w - 1`).
    pub fn history_bins(&self) -> Vec<usize> {
        let mut hist: Vec<usize> = Vec::with_capacity(self.nodes.len());
        for n in &self.nodes {
            let deepest = n.args().iter().map(|&a| hist[a]).max().unwrap_or(0);
            hist.push(match n {
                GraphNode::Lag { bins, .. } => deepest + bins,
                GraphNode::Slope { bins, .. } => deepest + bins - 1,
                _ => deepest,
            });
        }
        hist
    }
}

/// Structural identity of a node, for sharing identical subexpressions.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Key {
    Const(u64),
    Signal(usize),
    Neg(usize),
    Bin(BinOp, usize, usize),
    Powi(usize, i32),
    Powf(usize, u64),
    Mean(Vec<usize>),
    Lag(usize, usize),
    FromStart(usize),
    Slope(usize, usize),
}

impl Key {
    fn of(n: &GraphNode) -> Key {
        match n {
            GraphNode::Const(x) => Key::Const(x.to_bits()),
            GraphNode::Signal(j) => Key::Signal(*j),
            GraphNode::Neg(a) => Key::Neg(*a),
            GraphNode::Bin(op, a, b) => Key::Bin(*op, *a, *b),
            GraphNode::Powi(a, p) => Key::Powi(*a, *p),
            GraphNode::Powf(a, p) => Key::Powf(*a, p.to_bits()),
            GraphNode::Mean(args) => Key::Mean(args.clone()),
            GraphNode::Lag { arg, bins } => Key::Lag(*arg, *bins),
            GraphNode::FromStart(a) => Key::FromStart(*a),
            GraphNode::Slope { arg, bins } => Key::Slope(*arg, *bins),
        }
    }
}

struct Lowering<'a> {
    define: &'a BTreeMap<String, FeatureExpr>,
    period: TimeSpan,
    signals: &'a [String],
    nodes: Vec<GraphNode>,
    origin: Vec<usize>,
    seen: HashMap<Key, usize>,
    /// Definitions being expanded, to catch cycles.
    active: Vec<String>,
    /// The feature being lowered.
    feature: usize,
}

impl Lowering<'_> {
    fn intern(&mut self, n: GraphNode) -> usize {
        let key = Key::of(&n);
        if let Some(&i) = self.seen.get(&key) {
            return i;
        }
        self.nodes.push(n);
        self.origin.push(self.feature);
        self.seen.insert(key, self.nodes.len() - 1);
        self.nodes.len() - 1
    }

    fn signal(&mut self, f: &FeatureExpr, name: &str, pos: usize) -> Result<usize, FeatureError> {
        if name == BIAS_COLUMN || name == RATE_COLUMN {
            return Err(f.error_at(
                pos,
                format!("`{name}` is the gyro output (the target); a feature may not read it"),
                None,
            ));
        }
        if let Some(def) = self.define.get(name) {
            if self.active.iter().any(|a| a == name) {
                let chain = self.active.join(" -> ");
                return Err(f.error_at(
                    pos,
                    format!("definition `{name}` refers back to itself ({chain} -> {name})"),
                    Some("break the cycle in `define`".into()),
                ));
            }
            self.active.push(name.to_string());
            let out = self.node(def, def.root());
            self.active.pop();
            return out;
        }
        match self.signals.iter().position(|s| s == name) {
            Some(j) => Ok(self.intern(GraphNode::Signal(j))),
            None => {
                let known = self
                    .signals
                    .iter()
                    .chain(self.define.keys())
                    .map(String::as_str);
                let hint = closest(name, known)
                    .map(|s| format!("did you mean `{s}`?"))
                    .unwrap_or_else(|| format!("signals: {}", self.signals.join(", ")));
                Err(f.error_at(pos, format!("unknown signal `{name}`"), Some(hint)))
            }
        }
    }

    fn node(&mut self, f: &FeatureExpr, node: &Node) -> Result<usize, FeatureError> {
        let n = match node {
            Node::Number(x) => GraphNode::Const(*x),
            Node::Signal { name, pos } => return self.signal(f, name, *pos),
            Node::Neg(a) => GraphNode::Neg(self.node(f, a)?),
            Node::Binary(op, a, b) => {
                let a = self.node(f, a)?;
                GraphNode::Bin(*op, a, self.node(f, b)?)
            }
            Node::Grad(a, b) => {
                let a = self.node(f, a)?;
                GraphNode::Bin(BinOp::Sub, a, self.node(f, b)?)
            }
            Node::Pow(a, p) => {
                let a = self.node(f, a)?;
                if p.fract() == 0.0 && p.abs() <= f64::from(i32::MAX) {
                    GraphNode::Powi(a, *p as i32)
                } else {
                    GraphNode::Powf(a, *p)
                }
            }
            Node::Mean(args) => {
                let mut ids = Vec::with_capacity(args.len());
                for a in args {
                    ids.push(self.node(f, a)?);
                }
                GraphNode::Mean(ids)
            }
            Node::Lag { arg, by, .. } => {
                let bins = whole_periods(self.period, f, "lag", *by, 1)?;
                GraphNode::Lag {
                    arg: self.node(f, arg)?,
                    bins,
                }
            }
            Node::FromStart(a) => GraphNode::FromStart(self.node(f, a)?),
            Node::Slope { arg, window, .. } => {
                let bins = whole_periods(self.period, f, "window", *window, 2)?;
                GraphNode::Slope {
                    arg: self.node(f, arg)?,
                    bins,
                }
            }
        };
        Ok(self.intern(n))
    }
}

/// Whole grid periods in `span`, at least `min`, or the error naming the feature (the window
/// and lag rule of every walker).
fn whole_periods(
    period: TimeSpan,
    f: &FeatureExpr,
    what: &'static str,
    span: TimeSpan,
    min: i64,
) -> Result<usize, FeatureError> {
    let p = period.as_ns();
    let n = span.as_ns() / p;
    if span.as_ns() % p != 0 || n < min {
        return Err(FeatureError::NotGridMultiple {
            feature: f.name().to_string(),
            what,
            span: span.to_string(),
            period: period.to_string(),
            min_periods: min,
        });
    }
    Ok(n as usize)
}
