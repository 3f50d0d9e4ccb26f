//! From a fitted model and its feature expressions to a small language-neutral form the emitters
//! print: model functions in dependency order, and the feature derivation as a DAG of per-bin
//! nodes.
//!
//! Every operation keeps driftfuse's own evaluation order (see the comments at each step), so
//! the emitted code reproduces `FittedModel::predict` and `driftfuse_features::derive` bit for
//! bit when compiled without floating-point contraction.

use std::collections::BTreeMap;

use driftfuse_features::expr::BinOp;
use driftfuse_features::{
    slope_need, DeriveOptions, FeatureError, FeatureExpr, FeatureGraph, GraphNode, SlopeWindow,
    TimeSpan,
};
use driftfuse_models::{FittedModel, FusionModel, PolyLsModel, SvrModel, WeightRuleSpec};

use crate::ExportError;

/// Widest slope window (bins) the state machine accepts: the exact integer sums of positions
/// then fit in 64 bits (`count * Σx²` < 2^63).
pub const MAX_WINDOW_BINS: usize = 50_000;

/// One polynomial term: `coef * Π x[col]^power`.
#[derive(Debug, Clone)]
pub struct Term {
    /// As written in the pipeline (`T^2`).
    pub text: String,
    /// Coefficient.
    pub coef: f64,
    /// Factors (column, power ≥ 1), in stored order.
    pub factors: Vec<(usize, u32)>,
}

/// How a fusion combines its members.
#[derive(Debug, Clone)]
pub enum Combine {
    /// `Σ w_m p_m`, in ndarray's `dot` order.
    Weights(Vec<f64>),
    /// A model (function index) over the member outputs.
    Stacker(usize),
    /// The weights gated by each member's training ranges (`driftfuse_models::gate`):
    /// `Σ v_k p_k / Σ v_k`, `v_k = w_k / (1 + (e_k / halve_at)²)`, in member order; the fixed
    /// sum `Σ w_k p_k` (in order) where `Σ v_k` is not positive.
    Gated {
        /// Fixed weights.
        weights: Vec<f64>,
        /// Range widths outside at which a weight halves.
        halve_at: f64,
        /// Per member: (the fusion's column, lo, hi) of each feature with `hi > lo`, in the
        /// member's feature order.
        ranges: Vec<Vec<(usize, f64, f64)>>,
    },
}

/// One fusion member: its function and which of the fusion's columns it reads.
#[derive(Debug, Clone)]
pub struct Member {
    /// Member name.
    pub name: String,
    /// Function index.
    pub func: usize,
    /// The fusion's column of each of the member's inputs.
    pub cols: Vec<usize>,
}

/// An SVR with its standardizer, as the emitters write it out.
#[derive(Debug, Clone)]
pub struct Svr {
    /// Column means.
    pub mean: Vec<f64>,
    /// Column standard deviations.
    pub std: Vec<f64>,
    /// Support vectors (standardized).
    pub sv: Vec<Vec<f64>>,
    /// Dual coefficients.
    pub dual: Vec<f64>,
    /// The kernel's `-gamma`.
    pub neg_gamma: f64,
    /// Intercept.
    pub bias: f64,
}

/// The body of one model function.
#[derive(Debug, Clone)]
pub enum Body {
    /// `poly_ls`.
    Poly(Vec<Term>),
    /// `svr` with its standardizer.
    Svr(Svr),
    /// A fusion of member functions.
    Fusion {
        /// Members in order.
        members: Vec<Member>,
        /// Weighted sum or stacker.
        combine: Combine,
    },
}

/// A model function: `n_in` inputs to one output.
#[derive(Debug, Clone)]
pub struct Func {
    /// Where it sits in the model (`fused`, `fused/temperature`, `fused/stacker`).
    pub path: String,
    /// What it is, for comments (`svr: 1150 support vectors`).
    pub summary: String,
    /// Its input names.
    pub inputs: Vec<String>,
    /// The computation.
    pub body: Body,
}

/// Floating-point operations per evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ops {
    /// Additions and subtractions.
    pub add: u64,
    /// Multiplications.
    pub mul: u64,
    /// Divisions.
    pub div: u64,
    /// Calls of `exp`.
    pub exp: u64,
}

impl Ops {
    /// Sum of all counted operations.
    pub fn total(&self) -> u64 {
        self.add + self.mul + self.div + self.exp
    }

    fn plus(self, o: Ops) -> Ops {
        Ops {
            add: self.add + o.add,
            mul: self.mul + o.mul,
            div: self.div + o.div,
            exp: self.exp + o.exp,
        }
    }
}

impl std::fmt::Display for Ops {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} add/sub, {} mul, {} div, {} exp",
            self.add, self.mul, self.div, self.exp
        )
    }
}

/// Multiplications of `x^p` by repeated squaring (the order `powi` uses).
pub fn powi_muls(p: u32) -> u64 {
    if p == 0 {
        return 0;
    }
    u64::from(31 - p.leading_zeros()) + u64::from(p.count_ones()) - 1
}

/// A model lowered into functions; the last one is the model itself.
#[derive(Debug, Clone)]
pub struct ModelIr {
    /// Functions in dependency order.
    pub funcs: Vec<Func>,
}

impl ModelIr {
    /// The entry function.
    pub fn entry(&self) -> &Func {
        self.funcs.last().expect("at least one function")
    }

    /// Operations of one evaluation of function `i` (members included).
    pub fn ops_of(&self, i: usize) -> Ops {
        let f = &self.funcs[i];
        match &f.body {
            Body::Poly(terms) => {
                let mut o = Ops::default();
                for t in terms {
                    o.add += 1;
                    if !t.factors.is_empty() {
                        o.mul += 1 + t.factors.len() as u64 - 1;
                        o.mul += t.factors.iter().map(|&(_, p)| powi_muls(p)).sum::<u64>();
                    }
                }
                o
            }
            Body::Svr(s) => {
                let d = s.mean.len() as u64;
                let n = s.sv.len() as u64;
                Ops {
                    add: d + n * (2 * d + 1) + 1,
                    mul: n * (d + 2),
                    div: d,
                    exp: n,
                }
            }
            Body::Fusion { members, combine } => {
                let mut o = members
                    .iter()
                    .fold(Ops::default(), |acc, m| acc.plus(self.ops_of(m.func)));
                match combine {
                    Combine::Weights(w) => {
                        o.add += w.len() as u64;
                        o.mul += w.len() as u64;
                    }
                    Combine::Stacker(s) => o = o.plus(self.ops_of(*s)),
                    Combine::Gated {
                        weights, ranges, ..
                    } => {
                        // Per member: one subtraction and one division per range (outside),
                        // then r, v (2 mul, 1 add, 2 div), num and den (1 mul, 2 add); a
                        // final division.
                        let n = weights.len() as u64;
                        let checks: u64 = ranges.iter().map(|r| r.len() as u64).sum();
                        o.add += 2 * checks + 3 * n;
                        o.mul += 3 * n;
                        o.div += checks + 2 * n + 1;
                    }
                }
                o
            }
        }
    }

    /// A formula for the cost of function `i`, e.g. `n_sv*(3d+3) + 2d + 1 flops, n_sv exp`.
    pub fn formula_of(&self, i: usize) -> String {
        let f = &self.funcs[i];
        match &f.body {
            Body::Poly(terms) => format!(
                "poly_ls: per term 1 add, 1 mul per factor and floor(log2 p) + popcount(p) - 1 mul per power p ({} terms)",
                terms.len()
            ),
            Body::Svr(s) => format!(
                "svr: n_sv*(3d+3) + 2d + 1 flops and n_sv exp (n_sv = {}, d = {})",
                s.sv.len(),
                s.mean.len()
            ),
            Body::Fusion { members, combine } => {
                let parts: Vec<String> = members
                    .iter()
                    .map(|m| format!("{} [{}]", m.name, self.ops_of(m.func)))
                    .collect();
                let how = match combine {
                    Combine::Weights(w) => format!("+ {} mul + {} add (weights)", w.len(), w.len()),
                    Combine::Stacker(s) => format!("+ stacker [{}]", self.ops_of(*s)),
                    Combine::Gated { weights, ranges, .. } => format!(
                        "+ gated weights ({} members, {} range checks)",
                        weights.len(),
                        ranges.iter().map(Vec::len).sum::<usize>()
                    ),
                };
                format!("fusion: sum of members {} {how}", parts.join(" + "))
            }
        }
    }
}

/// The gated combination of a fusion's fixed weights `w`.
fn gated(
    row: &str,
    g: &driftfuse_models::gate::RangeGate,
    members: &[Member],
    weights: Vec<f64>,
) -> Result<Combine, ExportError> {
    let halve_at = finite(row, || "the gate's scale".into(), g.halve_at)?;
    let mut ranges = Vec::with_capacity(members.len());
    for (m, r) in members.iter().zip(&g.ranges) {
        let mut checks = Vec::new();
        for (&col, &[lo, hi]) in m.cols.iter().zip(r) {
            let what = || format!("a training range of `{}`", m.name);
            let (lo, hi) = (finite(row, what, lo)?, finite(row, what, hi)?);
            if hi > lo {
                checks.push((col, lo, hi));
            }
        }
        ranges.push(checks);
    }
    Ok(Combine::Gated {
        weights,
        halve_at,
        ranges,
    })
}

fn finite(row: &str, what: impl Fn() -> String, v: f64) -> Result<f64, ExportError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ExportError::NonFinite {
            row: row.to_string(),
            what: what(),
            value: v,
        })
    }
}

/// Lowers `model` (named `row`) into functions.
pub fn lower_model(row: &str, model: &FittedModel) -> Result<ModelIr, ExportError> {
    let mut ir = ModelIr { funcs: Vec::new() };
    lower_into(row, row, model, &mut ir)?;
    Ok(ir)
}

fn lower_into(
    row: &str,
    path: &str,
    model: &FittedModel,
    ir: &mut ModelIr,
) -> Result<usize, ExportError> {
    let inputs = model.feature_names().to_vec();
    let (summary, body) = match model {
        FittedModel::PolyLs(m) => lower_poly(row, m)?,
        FittedModel::Svr(m) => lower_svr(row, m, &inputs)?,
        FittedModel::Fusion(f) => lower_fusion(row, path, f, ir)?,
        _ => {
            return Err(ExportError::Unsupported {
                row: row.to_string(),
            })
        }
    };
    ir.funcs.push(Func {
        path: path.to_string(),
        summary,
        inputs,
        body,
    });
    Ok(ir.funcs.len() - 1)
}

/// The column of `name` among `names`; a model file whose columns disagree (which loading
/// already refuses) is an error, not a panic.
fn column_of(row: &str, names: &[String], name: &str, whose: &str) -> Result<usize, ExportError> {
    names
        .iter()
        .position(|n| n == name)
        .ok_or_else(|| ExportError::Feature {
            feature: name.to_string(),
            reason: format!("model `{row}`: {whose} reads a column its model does not have"),
            hint: "the model file is inconsistent; re-run the pipeline".into(),
        })
}

/// A `poly_ls` model: each term's coefficient and factors (column, power).
fn lower_poly(row: &str, m: &PolyLsModel) -> Result<(String, Body), ExportError> {
    let mut terms = Vec::with_capacity(m.terms().len());
    for t in m.terms() {
        let coef = finite(
            row,
            || format!("the coefficient of `{}`", t.term),
            t.coefficient,
        )?;
        let mut factors = Vec::with_capacity(t.factors.len());
        for f in &t.factors {
            let col = column_of(row, m.feature_names(), &f.feature, "a term")?;
            factors.push((col, f.power));
        }
        terms.push(Term {
            text: t.term.clone(),
            coef,
            factors,
        });
    }
    Ok((format!("poly_ls: {} terms", terms.len()), Body::Poly(terms)))
}

/// An `svr` model: its standardizer, support vectors, dual coefficients, -gamma and bias, each
/// checked finite.
fn lower_svr(row: &str, m: &SvrModel, inputs: &[String]) -> Result<(String, Body), ExportError> {
    let st = &m.standardizer();
    for (j, (&mu, &s)) in st.mean.iter().zip(&st.std).enumerate() {
        finite(
            row,
            || format!("the standardizer mean of `{}`", inputs[j]),
            mu,
        )?;
        finite(
            row,
            || format!("the standardizer std of `{}`", inputs[j]),
            s,
        )?;
    }
    for (i, v) in m.support_vectors().iter().enumerate() {
        for &x in v {
            finite(row, || format!("support vector {i}"), x)?;
        }
    }
    for (i, &a) in m.dual_coef().iter().enumerate() {
        finite(row, || format!("dual coefficient {i}"), a)?;
    }
    let gamma = finite(row, || "gamma".into(), m.params().gamma)?;
    let bias = finite(row, || "the SVR bias".into(), m.bias())?;
    Ok((
        format!(
            "svr: {} support vectors, gamma {}, C {}, epsilon {}",
            m.support_vectors().len(),
            gamma,
            m.params().c,
            m.params().epsilon
        ),
        Body::Svr(Svr {
            mean: st.mean.clone(),
            std: st.std.clone(),
            sv: m.support_vectors().to_vec(),
            dual: m.dual_coef().to_vec(),
            // driftfuse computes `-g * d2` with `g = gamma`: the negation is exact.
            neg_gamma: -gamma,
            bias,
        }),
    ))
}

/// A fusion: each member lowered first (its function and its columns among the fusion's), then
/// the weights, the gate or the stacker.
fn lower_fusion(
    row: &str,
    path: &str,
    f: &FusionModel,
    ir: &mut ModelIr,
) -> Result<(String, Body), ExportError> {
    let mut members = Vec::with_capacity(f.members().len());
    for m in f.members() {
        let func = lower_into(row, &format!("{path}/{}", m.name), &m.model, ir)?;
        let cols = m
            .model
            .feature_names()
            .iter()
            .map(|n| column_of(row, f.feature_names(), n, "a member"))
            .collect::<Result<_, _>>()?;
        members.push(Member {
            name: m.name.clone(),
            func,
            cols,
        });
    }
    let combine = match &f.stacker() {
        Some(s) => Combine::Stacker(lower_into(row, &format!("{path}/stacker"), s, ir)?),
        None => {
            let mut w = Vec::with_capacity(f.members().len());
            for m in f.members() {
                w.push(finite(
                    row,
                    || format!("the weight of `{}`", m.name),
                    m.weight,
                )?);
            }
            match f.gate() {
                None => Combine::Weights(w),
                Some(g) => gated(row, g, &members, w)?,
            }
        }
    };
    let rule = f.rule().name();
    let what = match (f.rule(), f.gate()) {
        (WeightRuleSpec::Stacking, _) => format!("fusion (rule {rule}) of"),
        (_, Some(g)) => format!(
            "fusion (rule {rule}, weighted sum gated at {} training-range widths) of",
            g.halve_at
        ),
        _ => format!("fusion (rule {rule}, weighted sum) of"),
    };
    let names: Vec<String> = f
        .members()
        .iter()
        .map(|m| match f.rule() {
            WeightRuleSpec::Stacking => m.name.clone(),
            _ => format!("{} × {}", m.name, m.weight),
        })
        .collect();
    Ok((
        format!("{what} {}", names.join(", ")),
        Body::Fusion { members, combine },
    ))
}

/// The symbol of a binary operator in both emitted languages.
pub fn op_char(op: BinOp) -> char {
    match op {
        BinOp::Add => '+',
        BinOp::Sub => '-',
        BinOp::Mul => '*',
        BinOp::Div => '/',
    }
}

/// The feature derivation as a DAG: nodes in evaluation order, one output node per feature.
#[derive(Debug, Clone)]
pub struct FeatureDag {
    /// Input signals, in the order the caller passes them (driftfuse's `signals_of` order).
    pub signals: Vec<String>,
    /// Nodes (driftfuse-features' one lowering); every argument comes before its user.
    pub nodes: Vec<GraphNode>,
    /// Output node of each feature, in the model's column order.
    pub outputs: Vec<usize>,
    /// Grid period.
    pub period: TimeSpan,
    /// Grid period in seconds, as driftfuse computes it (`ns as f64 * 1e-9`).
    pub period_s: f64,
    /// The run's `min_window_fraction` (a slope's fewest finite bins, [`slope_need`]).
    pub min_window_fraction: f64,
}

impl FeatureDag {
    /// Operations per bin (a slope counts its sliding update; every `width` bins it instead
    /// recomputes its sums over the window, about `4 width` operations).
    pub fn ops_per_bin(&self) -> Ops {
        let mut o = Ops::default();
        for n in &self.nodes {
            match n {
                GraphNode::Signal(_) | GraphNode::Const(_) | GraphNode::Lag { .. } => {}
                GraphNode::Neg(_) | GraphNode::FromStart(_) => o.add += 1,
                GraphNode::Bin(op, ..) => match op {
                    BinOp::Mul => o.mul += 1,
                    BinOp::Div => o.div += 1,
                    BinOp::Add | BinOp::Sub => o.add += 1,
                },
                GraphNode::Powi(_, p) => {
                    o.mul += powi_muls(p.unsigned_abs());
                    if *p < 0 {
                        o.div += 1;
                    }
                }
                // Refused by `check_exportable`; it costs what a libm `pow` costs.
                GraphNode::Powf(..) => o.mul += 1,
                GraphNode::Mean(args) => {
                    o.add += args.len() as u64;
                    o.div += 1;
                }
                GraphNode::Slope { .. } => {
                    // slide: 2 add (out) + 1 add (sxy) + add (in): 4 add, 1 mul; slope: 2 mul,
                    // 1 add, 2 div.
                    o.add += 5;
                    o.mul += 3;
                    o.div += 2;
                }
            }
        }
        o
    }

    /// Ring-buffer slots the state holds (doubles).
    pub fn state_doubles(&self) -> usize {
        self.nodes
            .iter()
            .map(|n| match n {
                GraphNode::Lag { bins, .. } => *bins,
                GraphNode::Slope { bins, .. } => *bins + 3,
                GraphNode::FromStart(_) => 1,
                GraphNode::Const(_)
                | GraphNode::Signal(_)
                | GraphNode::Neg(_)
                | GraphNode::Bin(..)
                | GraphNode::Powi(..)
                | GraphNode::Powf(..)
                | GraphNode::Mean(_) => 0,
            })
            .sum()
    }

    /// Fewest finite bins of a slope over `width` bins ([`slope_need`]).
    pub fn slope_need(&self, width: usize) -> usize {
        slope_need(width, self.min_window_fraction)
    }
}

/// Lowers the model's feature expressions (with the run's `define`s and derive settings) into a
/// per-bin DAG on a grid of `period`.
pub fn lower_features(
    features: &[String],
    define: &BTreeMap<String, String>,
    slope: SlopeWindow,
    min_window_fraction: f64,
    period: TimeSpan,
) -> Result<FeatureDag, ExportError> {
    let parse = |what: &str, s: &str| {
        FeatureExpr::parse(s).map_err(|e| ExportError::Feature {
            feature: what.to_string(),
            reason: e.to_string(),
            hint: "the model file is inconsistent; re-run the pipeline".into(),
        })
    };
    let mut defs = BTreeMap::new();
    for (k, v) in define {
        defs.insert(k.clone(), parse(k, v)?);
    }
    if !(min_window_fraction > 0.0 && min_window_fraction <= 1.0) {
        return Err(ExportError::Feature {
            feature: "(derive)".into(),
            reason: format!("min_window_fraction {min_window_fraction} is not in (0, 1]"),
            hint: "the model file is inconsistent; re-run the pipeline".into(),
        });
    }
    let options = DeriveOptions {
        slope,
        min_window_fraction,
        define: defs,
    };
    let exprs: Vec<FeatureExpr> = features
        .iter()
        .map(|f| parse(f, f))
        .collect::<Result<_, _>>()?;
    let signals = options.signals_of(&exprs);
    let graph = FeatureGraph::lower(&exprs, &options.define, period, &signals).map_err(|e| match e {
        FeatureError::NotGridMultiple {
            feature,
            what,
            span,
            period,
            min_periods,
        } => ExportError::Feature {
            feature,
            reason: format!("its {what} {span} is not a whole number (at least {min_periods}) of grid periods of {period}"),
            hint: "export for the other grid (--grid fit|evaluation), or export the model alone (--model-only)".into(),
        },
        other => ExportError::Feature {
            feature: "(features)".into(),
            reason: other.to_string(),
            hint: "the model file is inconsistent; re-run the pipeline".into(),
        },
    })?;
    check_exportable(&graph, &exprs, &options)?;
    Ok(FeatureDag {
        signals: graph.signals().to_vec(),
        nodes: graph.nodes().to_vec(),
        outputs: graph.outputs().to_vec(),
        period,
        period_s: period.as_secs_f64(),
        min_window_fraction,
    })
}

/// What a real-time state machine in plain C or Rust cannot evaluate as driftfuse does: a
/// centred slope (it reads later bins), a non-integral power (the exported code calls no libm
/// function), a window wider than the exact integer position sums allow.
fn check_exportable(
    graph: &FeatureGraph,
    exprs: &[FeatureExpr],
    options: &DeriveOptions,
) -> Result<(), ExportError> {
    for (i, n) in graph.nodes().iter().enumerate() {
        let feature = || exprs[graph.origin(i)].name().to_string();
        match n {
            GraphNode::Slope { bins, .. } => {
                if options.slope != SlopeWindow::Causal {
                    return Err(ExportError::Feature {
                        feature: feature(),
                        reason: "the run's slope windows are centred: they read bins after the current one, which a real-time state machine cannot".into(),
                        hint: "fit with `slope = \"causal\"` (the default) for firmware, or export the model alone (--model-only)".into(),
                    });
                }
                if *bins > MAX_WINDOW_BINS {
                    return Err(ExportError::Feature {
                        feature: feature(),
                        reason: format!("its window spans {bins} bins, more than the {MAX_WINDOW_BINS} the exported integer sums allow"),
                        hint: "export for the coarser fit grid (--grid fit), or shorten the window".into(),
                    });
                }
            }
            GraphNode::Powf(_, p) => {
                return Err(ExportError::Feature {
                    feature: feature(),
                    reason: format!("the exponent {p} is not an integer, and the exported code calls no libm function"),
                    hint: "use an integer power in the pipeline, or export the model alone (--model-only)".into(),
                });
            }
            GraphNode::Powi(..)
            | GraphNode::Const(_)
            | GraphNode::Signal(_)
            | GraphNode::Neg(_)
            | GraphNode::Bin(..)
            | GraphNode::Mean(_)
            | GraphNode::Lag { .. }
            | GraphNode::FromStart(_) => {}
        }
    }
    Ok(())
}
