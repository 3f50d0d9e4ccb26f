//! Weighted fusion: a model whose members are models (the paper's Eq. 7,
//! `S_f(x) = Σ_m λ_m S_m(x)`), and out-of-fold predictions to fit the weights on.
//!
//! # How a fusion is fitted
//! 1. Each member is fitted on all training rows (an SVR member runs its own search there).
//! 2. Each member's **out-of-fold** predictions are made over blocked folds with a guard gap
//!    ([`crate::cv::blocked_folds`]): for every fold the member is refitted on the fold's
//!    training rows *with the hyperparameters its search chose on all training rows*
//!    ([`FittedModel::refit_spec`]) and predicts the fold's validation block. Every row lies in
//!    exactly one validation block, so every training row has an out-of-fold prediction; the
//!    guard only removes rows from the training side.
//! 3. A [`WeightRule`] turns the out-of-fold prediction matrix (rows × members) and the target
//!    into one weight per member; `stacking` instead fits a model over the members' outputs.
//!
//! Weights are never fitted on in-sample predictions: an in-sample SVR output correlates with
//! the target at ≈ 0.99 whatever its quality, so the paper's correlation weights would come out
//! uniform. Test rows are never seen: the caller passes training rows only.
//!
//! # Rules
//! - `correlation` (the paper): `λ_m = max(ρ_m, 0) / Σ_k max(ρ_k, 0)` with `ρ_m` the Pearson
//!   correlation of member m's out-of-fold output with the bias. A member whose output is
//!   anti-correlated (or uncorrelated) with the bias gets weight 0; if no member correlates
//!   positively the fit fails.
//! - `correlation_squared`: the same with `max(ρ_m, 0)²`, sharper towards the best member.
//! - `inverse_variance`: `λ_m ∝ 1 / mean((y − p_m)²)`, the out-of-fold mean squared error
//!   (members with zero error share all the weight equally).
//! - `simplex_ls`: least squares of the target on the members' outputs with `λ ≥ 0`,
//!   `Σ λ = 1`. Always succeeds for finite inputs, even for collinear or duplicate members;
//!   where several weightings fit equally well it takes the one nearest to equal weights
//!   (smallest `‖λ‖²`). Exact, by enumeration of the simplex's faces; at most 12 members.
//! - `equal`: `1/M` each. `best_single`: weight 1 on the member of lowest out-of-fold RMSE.
//! - `stacking`: any model (`stacker`) fitted on the out-of-fold outputs, whose feature names
//!   are the member names (e.g. `poly_ls` with terms `["1", "optical", "thermal"]`).
//! - `auto`: the rule of [`AUTO_CANDIDATES`] with the lowest out-of-fold score on the training
//!   rows, chosen over the same folds and guard and itself scored nested ([`auto`]); the fitted
//!   fusion carries the chosen rule and [`FusionModel::selection`] says why. Its candidates
//!   include `stacking` with a linear stacker ([`auto::linear_stacker`]). A stacking fusion,
//!   also one `auto` chose, is not gated ([`gate`]).
//!
//! A new rule implements [`WeightRule`] and gets a [`WeightRuleSpec`] variant.

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cv::{blocked_folds, CvSpec};
use crate::{FittedModel, Model, ModelError, ModelSpec};

pub mod auto;
pub mod gate;
mod simplex;

use auto::{select_rule, RuleSelection};
use gate::{GateSelection, GateSetting, RangeGate};

/// Largest member count `simplex_ls` accepts (each of its few solver steps enumerates the
/// 2^M − 1 faces of the simplex).
pub const SIMPLEX_MAX_MEMBERS: usize = 12;

/// A pluggable weight rule: member predictions (rows = samples, columns = members) and the
/// target in, one weight per member out.
pub trait WeightRule {
    /// Weights, one per column of `member_predictions`.
    fn weights(
        &self,
        member_predictions: ArrayView2<f64>,
        target: ArrayView1<f64>,
    ) -> Result<Vec<f64>, ModelError>;
}

/// The weight rules a pipeline can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum WeightRuleSpec {
    /// λ ∝ max(ρ, 0), ρ the correlation of a member's output with the bias (the paper).
    Correlation,
    /// λ ∝ max(ρ, 0)².
    CorrelationSquared,
    /// λ ∝ 1 / out-of-fold mean squared error.
    InverseVariance,
    /// Least squares on the simplex (λ ≥ 0, Σλ = 1).
    SimplexLs,
    /// 1/M each.
    Equal,
    /// 1 for the member of lowest out-of-fold RMSE.
    BestSingle,
    /// A model (`stacker`) over the members' outputs.
    Stacking,
    /// The candidate rule of lowest out-of-fold score (chosen by `select_rule`).
    Auto,
}

impl WeightRuleSpec {
    /// Every rule, in the order the documentation lists them (a new variant must be added
    /// here and to [`Self::name`]; the pipeline's schema test checks its JSON Schema by this).
    pub const ALL: [WeightRuleSpec; 8] = [
        WeightRuleSpec::Correlation,
        WeightRuleSpec::CorrelationSquared,
        WeightRuleSpec::InverseVariance,
        WeightRuleSpec::SimplexLs,
        WeightRuleSpec::Equal,
        WeightRuleSpec::BestSingle,
        WeightRuleSpec::Stacking,
        WeightRuleSpec::Auto,
    ];

    /// The rule's name as written in TOML.
    pub fn name(self) -> &'static str {
        match self {
            WeightRuleSpec::Correlation => "correlation",
            WeightRuleSpec::CorrelationSquared => "correlation_squared",
            WeightRuleSpec::InverseVariance => "inverse_variance",
            WeightRuleSpec::SimplexLs => "simplex_ls",
            WeightRuleSpec::Equal => "equal",
            WeightRuleSpec::BestSingle => "best_single",
            WeightRuleSpec::Stacking => "stacking",
            WeightRuleSpec::Auto => "auto",
        }
    }

    /// The rule object; `None` for `stacking`, which fits a model instead of weights, and for
    /// `auto`, which chooses one of the others ([`select_rule`]).
    pub fn rule(self) -> Option<Box<dyn WeightRule + Send + Sync>> {
        Some(match self {
            WeightRuleSpec::Correlation => Box::new(CorrelationRule { power: 1 }),
            WeightRuleSpec::CorrelationSquared => Box::new(CorrelationRule { power: 2 }),
            WeightRuleSpec::InverseVariance => Box::new(InverseVarianceRule),
            WeightRuleSpec::SimplexLs => Box::new(SimplexLsRule),
            WeightRuleSpec::Equal => Box::new(EqualRule),
            WeightRuleSpec::BestSingle => Box::new(BestSingleRule),
            WeightRuleSpec::Stacking | WeightRuleSpec::Auto => return None,
        })
    }
}

fn check_shapes(p: ArrayView2<f64>, y: ArrayView1<f64>) -> Result<(), ModelError> {
    if p.ncols() == 0 {
        return Err(ModelError::InvalidParam {
            name: "fusion.members".into(),
            value: "[]".into(),
            why: "a fusion needs at least one member".into(),
        });
    }
    if p.nrows() != y.len() {
        return Err(ModelError::ShapeMismatch {
            what: format!(
                "{} rows of member predictions for {} targets",
                p.nrows(),
                y.len()
            ),
        });
    }
    if p.nrows() < 3 {
        return Err(ModelError::TooFewRows {
            got: p.nrows(),
            need: 3,
            why: "fusion weights need a spread of predictions".into(),
        });
    }
    for ((r, c), v) in p.indexed_iter() {
        if !v.is_finite() {
            return Err(ModelError::NonFinite {
                place: format!("member {c} predictions"),
                row: r,
                value: *v,
            });
        }
    }
    if let Some((row, &value)) = y.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ModelError::NonFinite {
            place: "target".into(),
            row,
            value,
        });
    }
    Ok(())
}

/// Pearson correlation; 0 when either side has no spread.
pub fn pearson(a: ArrayView1<f64>, b: ArrayView1<f64>) -> f64 {
    let n = a.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let ma = a.sum() / n;
    let mb = b.sum() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b.iter()) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa.sqrt() * sbb.sqrt())
    }
}

fn mse(p: ArrayView1<f64>, y: ArrayView1<f64>) -> f64 {
    p.iter()
        .zip(y.iter())
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / y.len().max(1) as f64
}

fn normalize(raw: Vec<f64>, rule: &str) -> Result<Vec<f64>, ModelError> {
    let s: f64 = raw.iter().sum();
    if !(s > 0.0 && s.is_finite()) {
        return Err(ModelError::InvalidParam {
            name: "fusion.rule".into(),
            value: rule.into(),
            why: format!(
                "no member earns a positive weight (raw scores {raw:?}); check that the members predict the bias, or use another rule"
            ),
        });
    }
    Ok(raw.into_iter().map(|v| v / s).collect())
}

/// `correlation` (power 1) and `correlation_squared` (power 2).
#[derive(Debug, Clone, Copy)]
pub struct CorrelationRule {
    /// Exponent of the clipped correlation.
    pub power: i32,
}

impl WeightRule for CorrelationRule {
    fn weights(&self, p: ArrayView2<f64>, y: ArrayView1<f64>) -> Result<Vec<f64>, ModelError> {
        check_shapes(p, y)?;
        let raw = p
            .axis_iter(Axis(1))
            .map(|c| pearson(c, y).max(0.0).powi(self.power))
            .collect();
        normalize(
            raw,
            if self.power == 1 {
                "correlation"
            } else {
                "correlation_squared"
            },
        )
    }
}

/// `inverse_variance`.
#[derive(Debug, Clone, Copy)]
pub struct InverseVarianceRule;

impl WeightRule for InverseVarianceRule {
    fn weights(&self, p: ArrayView2<f64>, y: ArrayView1<f64>) -> Result<Vec<f64>, ModelError> {
        check_shapes(p, y)?;
        let m: Vec<f64> = p.axis_iter(Axis(1)).map(|c| mse(c, y)).collect();
        let perfect = m.iter().filter(|&&v| v <= 0.0).count();
        if perfect > 0 {
            // Perfect members take all the weight, shared equally (the limit of 1/mse when
            // their errors vanish together), so duplicates of one get the same weight.
            return Ok(m
                .iter()
                .map(|&v| if v <= 0.0 { 1.0 / perfect as f64 } else { 0.0 })
                .collect());
        }
        normalize(m.iter().map(|v| 1.0 / v).collect(), "inverse_variance")
    }
}

/// `equal`.
#[derive(Debug, Clone, Copy)]
pub struct EqualRule;

impl WeightRule for EqualRule {
    fn weights(&self, p: ArrayView2<f64>, y: ArrayView1<f64>) -> Result<Vec<f64>, ModelError> {
        check_shapes(p, y)?;
        Ok(vec![1.0 / p.ncols() as f64; p.ncols()])
    }
}

/// `best_single`.
#[derive(Debug, Clone, Copy)]
pub struct BestSingleRule;

impl WeightRule for BestSingleRule {
    fn weights(&self, p: ArrayView2<f64>, y: ArrayView1<f64>) -> Result<Vec<f64>, ModelError> {
        check_shapes(p, y)?;
        let m: Vec<f64> = p.axis_iter(Axis(1)).map(|c| mse(c, y)).collect();
        let best = m
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        Ok((0..m.len())
            .map(|i| if i == best { 1.0 } else { 0.0 })
            .collect())
    }
}

/// `simplex_ls`: min ‖y − Pλ‖² subject to λ ≥ 0, Σλ = 1.
///
/// Always returns a minimiser for finite inputs, however collinear the members; where the
/// minimiser is not unique (duplicate or affinely dependent members) it is the one nearest to
/// equal weights (smallest ‖λ‖²). The method and why are in the `simplex` module's docs.
#[derive(Debug, Clone, Copy)]
pub struct SimplexLsRule;

impl WeightRule for SimplexLsRule {
    fn weights(&self, p: ArrayView2<f64>, y: ArrayView1<f64>) -> Result<Vec<f64>, ModelError> {
        check_shapes(p, y)?;
        let m = p.ncols();
        if m > SIMPLEX_MAX_MEMBERS {
            return Err(ModelError::InvalidParam {
                name: "fusion.rule".into(),
                value: "simplex_ls".into(),
                why: format!(
                    "{m} members; simplex_ls takes at most {SIMPLEX_MAX_MEMBERS} (use inverse_variance or stacking)"
                ),
            });
        }
        Ok(simplex::simplex_ls_weights(p, y))
    }
}

/// One member of a fusion spec: a name, the feature columns it reads, its model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionMemberSpec {
    /// Member name (a stacker's feature name for this member's output).
    pub name: String,
    /// Feature columns, by name, that this member reads.
    pub features: Vec<String>,
    /// The member's model.
    pub model: ModelSpec,
}

/// `kind = "fusion"`: members and the rule that weighs them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionSpec {
    /// Members, fusions allowed.
    pub members: Vec<FusionMemberSpec>,
    /// Weight rule.
    pub rule: WeightRuleSpec,
    /// The model over member outputs when `rule = "stacking"`.
    #[serde(default)]
    pub stacker: Option<Box<ModelSpec>>,
    /// Folds for the out-of-fold predictions the weights are fitted on.
    #[serde(default)]
    pub cv: CvSpec,
    /// The extrapolation gate ([`gate`]): `"off"` (default), `"auto"` or a scale.
    #[serde(default, skip_serializing_if = "GateSetting::is_off")]
    pub gate: GateSetting,
}

/// A fitted member.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusedMember {
    /// Member name.
    pub name: String,
    /// The fitted member (reads its own `feature_names` from the fusion's columns).
    pub model: FittedModel,
    /// Weight (for `stacking`, the stacker's linear coefficient where it has one, else NaN
    /// is never written: 0).
    pub weight: f64,
    /// Correlation of its out-of-fold output with the target.
    pub oof_correlation: f64,
    /// Out-of-fold RMSE against the target.
    pub oof_rmse: f64,
}

/// A fitted fusion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "FusionModelFields")]
pub struct FusionModel {
    /// Columns the fusion expects: the union of its members' features, first-use order.
    pub(crate) feature_names: Vec<String>,
    /// Members with their weights.
    pub(crate) members: Vec<FusedMember>,
    /// The rule that set the weights.
    pub(crate) rule: WeightRuleSpec,
    /// The fitted stacker (`rule = "stacking"`), over columns named by the members.
    pub(crate) stacker: Option<Box<FittedModel>>,
    /// Rows the out-of-fold predictions covered.
    pub(crate) oof_rows: usize,
    /// Folds used.
    pub(crate) cv: CvSpec,
    /// How `rule = "auto"` chose [`Self::rule`]; `None` for a named rule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) selection: Option<RuleSelection>,
    /// The extrapolation gate on the weights ([`gate`]); `None`: fixed weights.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) gate: Option<RangeGate>,
    /// How the gate was set and what it scored out of fold; `None` when none was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) gate_selection: Option<GateSelection>,
}

/// A fitted fusion as `model.json` holds it, before its consistency checks.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FusionModelFields {
    /// Columns the fusion expects: the union of its members' features, first-use order.
    feature_names: Vec<String>,
    /// Members with their weights.
    members: Vec<FusedMember>,
    /// The rule that set the weights.
    rule: WeightRuleSpec,
    /// The fitted stacker (`rule = "stacking"`), over columns named by the members.
    stacker: Option<Box<FittedModel>>,
    /// Rows the out-of-fold predictions covered.
    oof_rows: usize,
    /// Folds used.
    cv: CvSpec,
    /// How `rule = "auto"` chose the rule (absent for a named rule and in older files).
    #[serde(default)]
    selection: Option<RuleSelection>,
    /// The extrapolation gate (absent: fixed weights).
    #[serde(default)]
    gate: Option<RangeGate>,
    /// How the gate was set (absent when none was asked for).
    #[serde(default)]
    gate_selection: Option<GateSelection>,
}

/// Read access: the fields are private so that every `FusionModel` is one that fitting or a checked
/// load made.
impl FusionModel {
    /// Columns the fusion expects: the union of its members' features.
    pub fn feature_names(&self) -> &[String] {
        &self.feature_names
    }
    /// Members with their weights.
    pub fn members(&self) -> &[FusedMember] {
        &self.members
    }
    /// The rule that set the weights.
    pub fn rule(&self) -> WeightRuleSpec {
        self.rule
    }
    /// The fitted stacker (`rule = "stacking"`).
    pub fn stacker(&self) -> Option<&FittedModel> {
        self.stacker.as_deref()
    }
    /// Rows the out-of-fold predictions covered.
    pub fn oof_rows(&self) -> usize {
        self.oof_rows
    }
    /// Folds used.
    pub fn cv(&self) -> &CvSpec {
        &self.cv
    }
    /// How `rule = "auto"` chose [`Self::rule`] (candidates' scores, the nested score);
    /// `None` for a named rule.
    pub fn selection(&self) -> Option<&RuleSelection> {
        self.selection.as_ref()
    }
    /// The extrapolation gate on the weights; `None`: fixed weights.
    pub fn gate(&self) -> Option<&RangeGate> {
        self.gate.as_ref()
    }
    /// How the gate was set and what each scale scored out of fold; `None` when the spec
    /// asked for none.
    pub fn gate_selection(&self) -> Option<&GateSelection> {
        self.gate_selection.as_ref()
    }
}

impl TryFrom<FusionModelFields> for FusionModel {
    type Error = ModelError;
    fn try_from(f: FusionModelFields) -> Result<Self, ModelError> {
        let m = FusionModel {
            feature_names: f.feature_names,
            members: f.members,
            rule: f.rule,
            stacker: f.stacker,
            oof_rows: f.oof_rows,
            cv: f.cv,
            selection: f.selection,
            gate: f.gate,
            gate_selection: f.gate_selection,
        };
        m.check()?;
        Ok(m)
    }
}

/// Column indices of `wanted` in `have`.
pub(crate) fn column_indices(
    have: &[String],
    wanted: &[String],
    who: &str,
) -> Result<Vec<usize>, ModelError> {
    wanted
        .iter()
        .map(|w| {
            have.iter()
                .position(|h| h == w)
                .ok_or_else(|| ModelError::UnknownFeature {
                    term: who.to_string(),
                    feature: w.clone(),
                    available: have.join(", "),
                })
        })
        .collect()
}

/// Union of feature lists, first-use order.
pub fn union_features<'a>(lists: impl IntoIterator<Item = &'a [String]>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for l in lists {
        for f in l {
            if !out.contains(f) {
                out.push(f.clone());
            }
        }
    }
    out
}

/// Out-of-fold predictions of `model`'s recipe on (`x`, `y`): for each blocked fold (with its
/// guard) the model's [`FittedModel::refit_spec`] is fitted on the fold's training rows and
/// predicts its validation block. Folds run in parallel; the result is in row order and does
/// not depend on the thread count. `x` has the model's own columns.
pub fn out_of_fold(
    model: &FittedModel,
    x: ArrayView2<f64>,
    y: ArrayView1<f64>,
    t_ns: Option<&[i64]>,
    cv: &CvSpec,
) -> Result<Array1<f64>, ModelError> {
    let names = model.feature_names().to_vec();
    if x.ncols() != names.len() || x.nrows() != y.len() {
        return Err(ModelError::ShapeMismatch {
            what: format!(
                "out-of-fold input {}×{} with {} targets for a model of {} features",
                x.nrows(),
                x.ncols(),
                y.len(),
                names.len()
            ),
        });
    }
    let spec = model.refit_spec();
    let folds = blocked_folds(x.nrows(), cv, t_ns)?;
    let parts: Vec<Result<(usize, Array1<f64>), ModelError>> = folds
        .par_iter()
        .map(|f| {
            let xt = x.select(Axis(0), &f.train);
            let yt = y.select(Axis(0), &f.train);
            let tt: Option<Vec<i64>> = t_ns.map(|t| f.train.iter().map(|&i| t[i]).collect());
            let fitted = spec.fit_timed(xt.view(), &names, yt.view(), tt.as_deref())?;
            let xv = x.slice(ndarray::s![f.valid.clone(), ..]);
            Ok((f.valid.start, fitted.predict(xv)?))
        })
        .collect();
    let mut out = Array1::from_elem(x.nrows(), f64::NAN);
    for p in parts {
        let (start, pred) = p?;
        out.slice_mut(ndarray::s![start..start + pred.len()])
            .assign(&pred);
    }
    Ok(out)
}

/// Builds a fitted fusion from fitted members and their out-of-fold predictions (`oof`,
/// rows × members, on the same training rows as `y`, at times `t_ns` when `cv` has a time
/// guard). This is the entry point for callers that fit members once and reuse them in several
/// fusions (the pipeline does).
pub fn fuse(
    members: Vec<(String, FittedModel)>,
    oof: ArrayView2<f64>,
    y: ArrayView1<f64>,
    t_ns: Option<&[i64]>,
    rule: WeightRuleSpec,
    stacker: Option<&ModelSpec>,
    cv: &CvSpec,
) -> Result<FusionModel, ModelError> {
    if oof.ncols() != members.len() {
        return Err(ModelError::ShapeMismatch {
            what: format!(
                "{} out-of-fold columns for {} members",
                oof.ncols(),
                members.len()
            ),
        });
    }
    for (i, (n, _)) in members.iter().enumerate() {
        if members[..i].iter().any(|(m, _)| m == n) {
            return Err(ModelError::InvalidParam {
                name: "fusion.members".into(),
                value: n.clone(),
                why: "member names must be unique".into(),
            });
        }
    }
    check_shapes(oof, y)?;
    let selection = match (rule, stacker) {
        (WeightRuleSpec::Auto, None) => Some(select_rule(oof, y, t_ns, cv)?),
        _ => None,
    };
    let rule = selection.as_ref().map_or(rule, |s| s.chosen);
    let names: Vec<String> = members.iter().map(|(n, _)| n.clone()).collect();
    // `auto` chose stacking: with the stacker it scored, over the member names.
    let auto_stacker = (selection.is_some() && rule == WeightRuleSpec::Stacking)
        .then(|| auto::linear_stacker(&names));
    let stacker = stacker.or(auto_stacker.as_ref());
    let (weights, fitted_stacker) = match (rule.rule(), stacker) {
        (Some(r), None) => (r.weights(oof, y)?, None),
        (Some(_), Some(_)) => {
            return Err(ModelError::InvalidParam {
                name: "fusion.stacker".into(),
                value: rule.name().into(),
                why: "a stacker is only used with rule = \"stacking\"; remove it".into(),
            })
        }
        (None, None) => {
            return Err(ModelError::InvalidParam {
                name: "fusion.stacker".into(),
                value: "missing".into(),
                why: "rule = \"stacking\" needs a stacker model over the member outputs, e.g. { kind = \"poly_ls\", terms = [\"1\", <member names>] }".into(),
            })
        }
        (None, Some(spec)) => {
            let s = spec.fit(oof, &names, y)?;
            let w = stacker_weights(&s, &names);
            (w, Some(Box::new(s)))
        }
    };
    let union = union_features(members.iter().map(|(_, m)| m.feature_names()));
    let members = members
        .into_iter()
        .zip(oof.axis_iter(Axis(1)))
        .zip(weights)
        .map(|(((name, model), col), weight)| FusedMember {
            name,
            model,
            weight,
            oof_correlation: pearson(col, y),
            oof_rmse: mse(col, y).sqrt(),
        })
        .collect();
    Ok(FusionModel {
        feature_names: union,
        members,
        rule,
        stacker: fitted_stacker,
        oof_rows: y.len(),
        cv: cv.clone(),
        selection,
        gate: None,
        gate_selection: None,
    })
}

/// The linear coefficient of each member in a `poly_ls` stacker (0 where none).
fn stacker_weights(s: &FittedModel, names: &[String]) -> Vec<f64> {
    match s {
        FittedModel::PolyLs(p) => names
            .iter()
            .map(|n| {
                p.terms
                    .iter()
                    .find(|t| {
                        t.factors.len() == 1
                            && &t.factors[0].feature == n
                            && t.factors[0].power == 1
                    })
                    .map(|t| t.coefficient)
                    .unwrap_or(0.0)
            })
            .collect(),
        _ => vec![0.0; names.len()],
    }
}

impl FusionModel {
    /// Each member's prediction on `x` (columns in [`Self::feature_names`] order), as columns.
    pub fn member_predictions(&self, x: ArrayView2<f64>) -> Result<Array2<f64>, ModelError> {
        if x.ncols() != self.feature_names.len() {
            return Err(ModelError::ShapeMismatch {
                what: format!(
                    "fusion input has {} columns, expected {} ({})",
                    x.ncols(),
                    self.feature_names.len(),
                    self.feature_names.join(", ")
                ),
            });
        }
        let mut out = Array2::zeros((x.nrows(), self.members.len()));
        for (j, m) in self.members.iter().enumerate() {
            let idx = column_indices(&self.feature_names, m.model.feature_names(), &m.name)?;
            let xm = x.select(Axis(1), &idx);
            out.column_mut(j).assign(&m.model.predict(xm.view())?);
        }
        Ok(out)
    }

    /// The fused prediction.
    pub fn predict(&self, x: ArrayView2<f64>) -> Result<Array1<f64>, ModelError> {
        self.combine_at(x, self.member_predictions(x)?.view())
    }

    /// The fused prediction from the members' predictions (rows × members, in
    /// [`Self::members`] order): the second half of [`Self::predict`], bit for bit, for a
    /// caller that has the members' predictions already. A gated fusion needs the features
    /// too ([`Self::combine_at`]) and is refused here.
    pub fn combine(&self, member_predictions: ArrayView2<f64>) -> Result<Array1<f64>, ModelError> {
        if self.gate.is_some() {
            return Err(ModelError::InvalidParam {
                name: "fusion.gate".into(),
                value: "gated".into(),
                why: "a gated fusion's weights depend on the features: use combine_at or predict"
                    .into(),
            });
        }
        self.check_member_columns(member_predictions)?;
        match &self.stacker {
            Some(s) => s.predict(member_predictions),
            None => {
                let w = Array1::from(self.fixed_weights());
                Ok(member_predictions.dot(&w))
            }
        }
    }

    /// [`Self::combine`] for any fusion, gated or not: `x` are the rows' features (columns in
    /// [`Self::feature_names`] order), `member_predictions` the members' predictions on them.
    pub fn combine_at(
        &self,
        x: ArrayView2<f64>,
        member_predictions: ArrayView2<f64>,
    ) -> Result<Array1<f64>, ModelError> {
        let Some(g) = &self.gate else {
            return self.combine(member_predictions);
        };
        self.check_member_columns(member_predictions)?;
        let ex = self.excess(x, g)?;
        let w = self.fixed_weights();
        Ok(Array1::from_iter(
            member_predictions
                .outer_iter()
                .zip(ex.outer_iter())
                .map(|(p, e)| gate::gated_sum(&w, &p.to_vec(), &e.to_vec(), g.halve_at)),
        ))
    }

    /// The weights each row gets (rows × members): the fixed weights everywhere for an
    /// ungated fusion, the gated ones ([`gate`]) otherwise.
    pub fn row_weights(&self, x: ArrayView2<f64>) -> Result<Array2<f64>, ModelError> {
        let w = self.fixed_weights();
        let Some(g) = &self.gate else {
            return Ok(Array2::from_shape_fn((x.nrows(), w.len()), |(_, j)| w[j]));
        };
        let ex = self.excess(x, g)?;
        let mut out = Array2::zeros((x.nrows(), w.len()));
        for (i, e) in ex.outer_iter().enumerate() {
            let v: Vec<f64> = w
                .iter()
                .zip(e.iter())
                .map(|(&wk, &ek)| gate::gated_weight(wk, ek, g.halve_at))
                .collect();
            let den: f64 = v.iter().sum();
            for j in 0..w.len() {
                out[[i, j]] = if den > 0.0 { v[j] / den } else { w[j] };
            }
        }
        Ok(out)
    }

    /// Each member's excess on each row of `x` (rows × members).
    fn excess(&self, x: ArrayView2<f64>, g: &RangeGate) -> Result<Array2<f64>, ModelError> {
        if x.ncols() != self.feature_names.len() {
            return Err(ModelError::ShapeMismatch {
                what: format!(
                    "fusion input has {} columns, expected {}",
                    x.ncols(),
                    self.feature_names.len()
                ),
            });
        }
        let mut out = Array2::zeros((x.nrows(), self.members.len()));
        for (j, (m, ranges)) in self.members.iter().zip(&g.ranges).enumerate() {
            let idx = column_indices(&self.feature_names, m.model.feature_names(), &m.name)?;
            for (i, row) in x.outer_iter().enumerate() {
                out[[i, j]] = gate::excess(ranges, idx.iter().map(|&c| row[c]));
            }
        }
        Ok(out)
    }

    fn fixed_weights(&self) -> Vec<f64> {
        self.members.iter().map(|m| m.weight).collect()
    }

    fn check_member_columns(&self, member_predictions: ArrayView2<f64>) -> Result<(), ModelError> {
        if member_predictions.ncols() != self.members.len() {
            return Err(ModelError::ShapeMismatch {
                what: format!(
                    "{} member prediction columns for a fusion of {} members",
                    member_predictions.ncols(),
                    self.members.len()
                ),
            });
        }
        Ok(())
    }

    /// Adds the extrapolation gate `setting` asks for ([`gate`]): `member_training` are the
    /// rows each member was trained on (its own columns, [`FusedMember::model`]'s feature
    /// order), which set its ranges; `oof` (rows × members) the out-of-fold predictions the
    /// weights were fitted on, `oof_excess` each of those rows' excess against the range of the
    /// fold that predicted it ([`gate::out_of_fold_excess`]), `y` the target and `t_ns` its
    /// times (the fusion's folds over these rows score the scales, as for [`fuse`]). With
    /// [`GateSetting::Off`] the fusion is returned as it is.
    pub fn with_gate(
        mut self,
        setting: GateSetting,
        member_training: &[ArrayView2<f64>],
        oof: ArrayView2<f64>,
        oof_excess: ArrayView2<f64>,
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
    ) -> Result<Self, ModelError> {
        if setting.is_off() {
            return Ok(self);
        }
        if self.stacker.is_some() {
            if self.selection.is_some() {
                // `auto` chose stacking: there are no weights to gate.
                return Ok(self);
            }
            return Err(ModelError::InvalidParam {
                name: "fusion.gate".into(),
                value: "stacking".into(),
                why: "a stacker is a model over the members' outputs, not weights; the gate applies to weight rules only (remove `gate`)".into(),
            });
        }
        if member_training.len() != self.members.len()
            || member_training
                .iter()
                .zip(&self.members)
                .any(|(x, m)| x.ncols() != m.model.feature_names().len())
        {
            return Err(ModelError::ShapeMismatch {
                what: "gate: one training matrix per member, with the member's columns".into(),
            });
        }
        let blocks: Vec<std::ops::Range<usize>> = blocked_folds(y.len(), &self.cv, t_ns)?
            .into_iter()
            .map(|f| f.valid)
            .collect();
        let sel = gate::select_gate(setting, &self.fixed_weights(), oof, oof_excess, y, &blocks)?;
        self.gate = sel.as_ref().and_then(|s| s.chosen).map(|h| RangeGate {
            halve_at: h,
            ranges: member_training
                .iter()
                .map(|x| gate::training_ranges(*x))
                .collect(),
        });
        self.gate_selection = sel;
        Ok(self)
    }

    /// The weights, one per member.
    pub fn weights(&self) -> Vec<(String, f64)> {
        self.members
            .iter()
            .map(|m| (m.name.clone(), m.weight))
            .collect()
    }

    pub(crate) fn check(&self) -> Result<(), ModelError> {
        if self.members.is_empty() {
            return Err(ModelError::Artifact("fusion without members".into()));
        }
        for m in &self.members {
            column_indices(&self.feature_names, m.model.feature_names(), &m.name)
                .map_err(|e| ModelError::Artifact(format!("fusion member '{}': {e}", m.name)))?;
            if !m.weight.is_finite() {
                return Err(ModelError::Artifact(format!(
                    "fusion member '{}' has a non-finite weight",
                    m.name
                )));
            }
        }
        if let Some(g) = &self.gate {
            let counts: Vec<usize> = self
                .members
                .iter()
                .map(|m| m.model.feature_names().len())
                .collect();
            g.check(&counts)?;
            if self.stacker.is_some() {
                return Err(ModelError::Artifact(
                    "a stacking fusion cannot carry a gate".into(),
                ));
            }
        }
        if self.rule == WeightRuleSpec::Auto {
            return Err(ModelError::Artifact(
                "a fitted fusion carries the rule `auto` chose, not `auto`".into(),
            ));
        }
        if let Some(sel) = &self.selection {
            if sel.chosen != self.rule {
                return Err(ModelError::Artifact(format!(
                    "the fusion's rule `{}` is not the one its selection chose (`{}`)",
                    self.rule.name(),
                    sel.chosen.name()
                )));
            }
        }
        match (&self.stacker, self.rule) {
            (Some(s), WeightRuleSpec::Stacking) => {
                let names: Vec<String> = self.members.iter().map(|m| m.name.clone()).collect();
                if s.feature_names() != names.as_slice() {
                    return Err(ModelError::Artifact(
                        "the stacker's features are not the member names".into(),
                    ));
                }
            }
            (None, WeightRuleSpec::Stacking) => {
                return Err(ModelError::Artifact(
                    "stacking fusion without a stacker".into(),
                ))
            }
            (Some(_), _) => {
                return Err(ModelError::Artifact(
                    "a stacker is stored but the rule is not stacking".into(),
                ))
            }
            (None, _) => {}
        }
        Ok(())
    }
}

impl Model for FusionSpec {
    fn fit_timed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
    ) -> Result<FittedModel, ModelError> {
        if self.members.is_empty() {
            return Err(ModelError::InvalidParam {
                name: "fusion.members".into(),
                value: "[]".into(),
                why: "a fusion needs at least one member".into(),
            });
        }
        let mut fitted = Vec::with_capacity(self.members.len());
        let mut oof = Array2::zeros((x.nrows(), self.members.len()));
        let mut oof_excess = Array2::zeros((x.nrows(), self.members.len()));
        let mut member_x = Vec::with_capacity(self.members.len());
        for (j, m) in self.members.iter().enumerate() {
            let idx = column_indices(feature_names, &m.features, &m.name)?;
            let xm = x.select(Axis(1), &idx);
            let model = m.model.fit_timed(xm.view(), &m.features, y, t_ns)?;
            oof.column_mut(j)
                .assign(&out_of_fold(&model, xm.view(), y, t_ns, &self.cv)?);
            if !self.gate.is_off() {
                oof_excess.column_mut(j).assign(&gate::out_of_fold_excess(
                    xm.view(),
                    t_ns,
                    &self.cv,
                )?);
            }
            fitted.push((m.name.clone(), model));
            member_x.push(xm);
        }
        let fm = fuse(
            fitted,
            oof.view(),
            y,
            t_ns,
            self.rule,
            self.stacker.as_deref(),
            &self.cv,
        )?;
        let views: Vec<ArrayView2<f64>> = member_x.iter().map(|m| m.view()).collect();
        Ok(FittedModel::Fusion(fm.with_gate(
            self.gate,
            &views,
            oof.view(),
            oof_excess.view(),
            y,
            t_ns,
        )?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{array, Array2};

    fn preds() -> (Array2<f64>, Array1<f64>) {
        // y = truth; member 0 close, member 1 noisier, member 2 anti-correlated.
        let n = 200;
        let y = Array1::from_shape_fn(n, |i| (i as f64 * 0.05).sin());
        let p = Array2::from_shape_fn((n, 3), |(i, j)| {
            let noise = ((i * 7919 + j * 104729) % 1000) as f64 / 1000.0 - 0.5;
            match j {
                0 => y[i] + 0.05 * noise,
                1 => y[i] + 0.5 * noise,
                _ => -y[i] + 0.1 * noise,
            }
        });
        (p, y)
    }

    #[test]
    fn correlation_weights_clip_negative_and_sum_to_one() {
        let (p, y) = preds();
        let w = CorrelationRule { power: 1 }
            .weights(p.view(), y.view())
            .unwrap();
        assert_eq!(w[2], 0.0, "anti-correlated member gets nothing: {w:?}");
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(w[0] > w[1], "{w:?}");
        let w2 = CorrelationRule { power: 2 }
            .weights(p.view(), y.view())
            .unwrap();
        assert!(
            w2[0] / w2[1] > w[0] / w[1],
            "squared is sharper: {w2:?} vs {w:?}"
        );
    }

    #[test]
    fn inverse_variance_and_best_single_prefer_the_accurate_member() {
        let (p, y) = preds();
        let w = InverseVarianceRule.weights(p.view(), y.view()).unwrap();
        assert!(w[0] > 0.9, "{w:?}");
        let b = BestSingleRule.weights(p.view(), y.view()).unwrap();
        assert_eq!(b, vec![1.0, 0.0, 0.0]);
        assert_eq!(
            EqualRule.weights(p.view(), y.view()).unwrap(),
            vec![1.0 / 3.0; 3]
        );
    }

    #[test]
    fn inverse_variance_shares_between_perfect_members() {
        let y = array![1.0, 2.0, 3.0, 5.0];
        let p = array![
            [1.0, 0.0, 1.0],
            [2.0, 0.0, 2.0],
            [3.0, 0.0, 3.0],
            [5.0, 0.0, 5.0]
        ];
        let w = InverseVarianceRule.weights(p.view(), y.view()).unwrap();
        assert_eq!(w, vec![0.5, 0.0, 0.5]);
    }

    #[test]
    fn simplex_ls_recovers_a_convex_mixture() {
        // y = 0.3 a + 0.7 b exactly: the simplex LS finds those weights.
        let n = 100;
        let a = Array1::from_shape_fn(n, |i| (i as f64 * 0.1).sin());
        let b = Array1::from_shape_fn(n, |i| (i as f64 * 0.037).cos());
        let c = Array1::from_shape_fn(n, |i| ((i * 31) % 17) as f64);
        let y = &a * 0.3 + &b * 0.7;
        let mut p = Array2::zeros((n, 3));
        p.column_mut(0).assign(&a);
        p.column_mut(1).assign(&b);
        p.column_mut(2).assign(&c);
        let w = SimplexLsRule.weights(p.view(), y.view()).unwrap();
        assert!(
            (w[0] - 0.3).abs() < 1e-9 && (w[1] - 0.7).abs() < 1e-9,
            "{w:?}"
        );
        assert!(w[2].abs() < 1e-9);
    }

    #[test]
    fn no_positive_correlation_is_an_error() {
        let y = array![1.0, 2.0, 3.0, 4.0];
        let p = array![[-1.0], [-2.0], [-3.0], [-4.0]];
        let e = CorrelationRule { power: 1 }
            .weights(p.view(), y.view())
            .unwrap_err();
        assert!(e.to_string().contains("positive weight"), "{e}");
    }

    #[test]
    fn fusion_fits_on_out_of_fold_predictions_and_round_trips() {
        let n = 240;
        let x = Array2::from_shape_fn((n, 2), |(i, j)| {
            let t = i as f64 / n as f64;
            if j == 0 {
                20.0 + 30.0 * (t * 6.0).sin()
            } else {
                1.0 + 0.2 * (t * 4.0).cos()
            }
        });
        let y = Array1::from_shape_fn(n, |i| 0.01 * x[[i, 0]] + 0.5 * x[[i, 1]]);
        let names = vec!["T".to_string(), "I".to_string()];
        let spec: ModelSpec = serde_json::from_value(serde_json::json!({
            "kind": "fusion",
            "rule": "inverse_variance",
            "members": [
                {"name": "thermal", "features": ["T"], "model": {"kind": "poly_ls", "terms": ["1", "T"]}},
                {"name": "both", "features": ["T", "I"], "model": {"kind": "poly_ls", "terms": ["1", "T", "I"]}}
            ]
        }))
        .unwrap();
        let fitted = spec.fit(x.view(), &names, y.view()).unwrap();
        let FittedModel::Fusion(f) = &fitted else {
            panic!("not a fusion")
        };
        assert_eq!(f.feature_names, names);
        assert!(
            f.members[1].weight > 0.99,
            "the exact member wins: {:?}",
            f.weights()
        );
        let pred = fitted.predict(x.view()).unwrap();
        let rmse = mse(pred.view(), y.view()).sqrt();
        assert!(rmse < 1e-3, "{rmse}");
        let back = FittedModel::from_json(&fitted.to_json().unwrap()).unwrap();
        assert_eq!(back.predict(x.view()).unwrap(), pred);
        assert_eq!(back.describe().kind, "fusion");
    }

    #[test]
    fn stacking_fits_a_model_over_member_outputs() {
        let n = 120;
        let x = Array2::from_shape_fn((n, 1), |(i, _)| i as f64 / 10.0);
        let y = x.column(0).mapv(|t| 2.0 + 0.5 * t);
        let names = vec!["T".to_string()];
        let spec: ModelSpec = serde_json::from_value(serde_json::json!({
            "kind": "fusion",
            "rule": "stacking",
            "stacker": {"kind": "poly_ls", "terms": ["1", "lin"]},
            "members": [
                {"name": "lin", "features": ["T"], "model": {"kind": "poly_ls", "terms": ["1", "T"]}}
            ]
        }))
        .unwrap();
        let fitted = spec.fit(x.view(), &names, y.view()).unwrap();
        let pred = fitted.predict(x.view()).unwrap();
        assert!(mse(pred.view(), y.view()).sqrt() < 1e-9);
    }

    #[test]
    fn a_gated_fusion_moves_weight_off_a_member_outside_its_range_and_reloads_bit_for_bit() {
        let n = 120;
        let x = Array2::from_shape_fn((n, 2), |(i, j)| match j {
            0 => i as f64 / n as f64,
            _ => (i as f64 * 0.3).sin(),
        });
        let y = Array1::from_shape_fn(n, |i| 0.5 * x[[i, 0]] + 0.2 * x[[i, 1]]);
        let names = vec!["a".to_string(), "b".to_string()];
        let member = |name: &str, f: &str| FusionMemberSpec {
            name: name.into(),
            features: vec![f.into()],
            model: ModelSpec::PolyLs(crate::PolyLsParams {
                terms: vec!["1".into(), f.into()],
            }),
        };
        let spec = FusionSpec {
            members: vec![member("ramp", "a"), member("wave", "b")],
            rule: WeightRuleSpec::Equal,
            stacker: None,
            cv: CvSpec {
                folds: 4,
                ..Default::default()
            },
            gate: GateSetting::HalveAt(0.25),
        };
        let fitted = spec.fit(x.view(), &names, y.view()).expect("fit");
        let FittedModel::Fusion(f) = &fitted else {
            panic!("a fusion")
        };
        let g = f.gate().expect("a fixed scale always gates");
        assert_eq!(g.halve_at, 0.25);
        assert_eq!(g.ranges[0], vec![[0.0, (n - 1) as f64 / n as f64]]);
        let sel = f.gate_selection().expect("selection");
        assert_eq!(sel.candidates.len(), 2);
        assert!(
            sel.oof_share_outside > 0.0,
            "the end folds extrapolate in `a`"
        );
        // Inside: the equal-weight fusion; far outside in `a`: (almost) the wave member alone.
        let probe = ndarray::array![[0.5, 0.3], [50.0, 0.3]];
        let mp = f.member_predictions(probe.view()).expect("members");
        let got = fitted.predict(probe.view()).expect("predict");
        assert!((got[0] - 0.5 * (mp[[0, 0]] + mp[[0, 1]])).abs() < 1e-12);
        assert!(
            (got[1] - mp[[1, 1]]).abs() < 1e-3 * mp[[1, 0]].abs(),
            "{got} {mp}"
        );
        let rw = f.row_weights(probe.view()).expect("row weights");
        assert_eq!(rw.row(0).to_vec(), vec![0.5, 0.5]);
        assert!(rw[[1, 0]] < 1e-4 && (rw[[1, 0]] + rw[[1, 1]] - 1.0).abs() < 1e-12);
        assert!(
            f.combine(mp.view()).is_err(),
            "a gated fusion needs the features"
        );
        assert_eq!(
            f.combine_at(probe.view(), mp.view()).expect("combine_at"),
            got
        );
        let back = FittedModel::from_json(&fitted.to_json().expect("json")).expect("reload");
        let again = back.predict(probe.view()).expect("predict");
        assert_eq!(got[0].to_bits(), again[0].to_bits());
        assert_eq!(got[1].to_bits(), again[1].to_bits());
        // The refit recipe keeps the chosen scale.
        let ModelSpec::Fusion(r) = fitted.refit_spec() else {
            panic!("fusion recipe")
        };
        assert_eq!(r.gate, GateSetting::HalveAt(0.25));
        // Stacking cannot be gated.
        let stacked = FusionSpec {
            rule: WeightRuleSpec::Stacking,
            stacker: Some(Box::new(ModelSpec::PolyLs(crate::PolyLsParams {
                terms: vec!["1".into(), "ramp".into(), "wave".into()],
            }))),
            ..spec
        };
        assert!(stacked.fit(x.view(), &names, y.view()).is_err());
    }
}
