//! `rule = "auto"`: the weight rule chosen by its out-of-fold score (issue 24).
//!
//! The members' out-of-fold predictions (rows × members, the matrix every rule is fitted on)
//! are split again into the fusion's blocked folds with their guard. For each candidate rule
//! ([`AUTO_CANDIDATES`]) and each fold the weights are fitted on the fold's training rows and
//! score its validation block; a rule's score is the RMSE over all validation rows. The lowest
//! score wins (ties: the first in [`AUTO_CANDIDATES`]), and its weights are then fitted on all
//! rows, as the named rule would be.
//!
//! The winner's own score is optimistic: it is the minimum of several. The procedure itself is
//! scored **nested** ([`RuleSelection::nested_cv_rmse`]): for each outer fold the whole choice
//! is rerun on the outer training rows only (inner blocked folds over them) and the rule it
//! picks, fitted there, predicts the outer validation block, which took no part in choosing.
//! That figure, against [`RuleSelection::best_member_oof_rmse`], says whether choosing pays.
//!
//! `best_single` is a candidate, so in expectation the chosen fusion is no worse than its best
//! member. `stacking` is the last candidate, with the one stacker `auto` writes itself: the
//! **linear stacker** ([`linear_stacker`]), `poly_ls` over `["1", <members>]`, an intercept and
//! one unconstrained coefficient per member fitted by least squares. It undoes a shrinkage all
//! members share (an ε-insensitive SVR's outputs are pulled towards the mean) that weights
//! summing to 1 cannot; where members are collinear its fit fails on a fold and it is skipped
//! with its error, like any candidate that cannot be fitted.

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};
use serde::{Deserialize, Serialize};

use super::WeightRuleSpec;
use crate::cv::{blocked_folds, CvSpec, Fold};
use crate::{Model, ModelError, ModelSpec, PolyLsParams};

/// The rules `auto` chooses among, in tie-break order (`stacking` with [`linear_stacker`]).
pub const AUTO_CANDIDATES: [WeightRuleSpec; 7] = [
    WeightRuleSpec::BestSingle,
    WeightRuleSpec::SimplexLs,
    WeightRuleSpec::InverseVariance,
    WeightRuleSpec::CorrelationSquared,
    WeightRuleSpec::Correlation,
    WeightRuleSpec::Equal,
    WeightRuleSpec::Stacking,
];

/// The stacker `auto` fits when it chooses `stacking`: `poly_ls` over `["1", <members>]`.
pub fn linear_stacker(members: &[String]) -> ModelSpec {
    let mut terms = vec!["1".to_string()];
    terms.extend(members.iter().cloned());
    ModelSpec::PolyLs(PolyLsParams { terms })
}

/// Column names the fold fits give the members (the stacker's features there).
fn placeholder_names(m: usize) -> Vec<String> {
    (0..m).map(|j| format!("m{j}")).collect()
}

/// One candidate's out-of-fold score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuleScore {
    /// The candidate rule.
    pub rule: WeightRuleSpec,
    /// RMSE of its fused prediction over every validation row (target units); `None` when the
    /// rule could not be fitted on some fold (see `error`).
    pub cv_rmse: Option<f64>,
    /// Why it could not be fitted, if it could not.
    pub error: Option<String>,
}

/// What `auto` chose and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuleSelection {
    /// The rule whose weights the fusion carries.
    pub chosen: WeightRuleSpec,
    /// Every candidate's score, in [`AUTO_CANDIDATES`] order.
    pub candidates: Vec<RuleScore>,
    /// RMSE of the whole choice scored on rows that took no part in it (nested folds); `None`
    /// when the outer training rows are too few for inner folds.
    pub nested_cv_rmse: Option<f64>,
    /// The rule the nested choice picked on each outer fold.
    pub nested_choices: Vec<WeightRuleSpec>,
    /// The lowest out-of-fold RMSE of a single member (the bar a fusion must clear).
    pub best_member_oof_rmse: f64,
}

/// Squared errors of `rule`'s weights, fitted on `train` rows, over the `valid` rows.
fn fold_sse(
    rule: WeightRuleSpec,
    oof: ArrayView2<f64>,
    y: ArrayView1<f64>,
    train: &[usize],
    valid: &[usize],
) -> Result<f64, ModelError> {
    let ot = oof.select(Axis(0), train);
    let yt = y.select(Axis(0), train);
    let pred = match rule.rule() {
        Some(r) => {
            let w = Array1::from(r.weights(ot.view(), yt.view())?);
            oof.select(Axis(0), valid).dot(&w)
        }
        None if rule == WeightRuleSpec::Stacking => {
            let names = placeholder_names(oof.ncols());
            let stacker = linear_stacker(&names).fit(ot.view(), &names, yt.view())?;
            stacker.predict(oof.select(Axis(0), valid).view())?
        }
        None => {
            return Err(ModelError::InvalidParam {
                name: "fusion.rule".into(),
                value: rule.name().into(),
                why: "not a weight rule `auto` can choose".into(),
            })
        }
    };
    Ok(valid
        .iter()
        .zip(pred.iter())
        .map(|(&i, p)| (p - y[i]).powi(2))
        .sum())
}

/// Every candidate's validation RMSE over `folds` of (`oof`, `y`).
fn scores(oof: ArrayView2<f64>, y: ArrayView1<f64>, folds: &[Fold]) -> Vec<RuleScore> {
    AUTO_CANDIDATES
        .iter()
        .map(|&rule| {
            let mut sse = 0.0;
            let mut n = 0usize;
            for f in folds {
                let valid: Vec<usize> = f.valid.clone().collect();
                match fold_sse(rule, oof, y, &f.train, &valid) {
                    Ok(s) => {
                        sse += s;
                        n += valid.len();
                    }
                    Err(e) => {
                        return RuleScore {
                            rule,
                            cv_rmse: None,
                            error: Some(e.to_string()),
                        }
                    }
                }
            }
            let rmse = (sse / n.max(1) as f64).sqrt();
            RuleScore {
                rule,
                cv_rmse: rmse.is_finite().then_some(rmse),
                error: (!rmse.is_finite()).then(|| "non-finite score".to_string()),
            }
        })
        .collect()
}

/// The lowest-scoring candidate (first of equals).
fn best(scores: &[RuleScore]) -> Option<WeightRuleSpec> {
    let mut out: Option<(WeightRuleSpec, f64)> = None;
    for s in scores {
        if let Some(v) = s.cv_rmse {
            if out.is_none_or(|(_, b)| v < b) {
                out = Some((s.rule, v));
            }
        }
    }
    out.map(|(r, _)| r)
}

/// Rows `idx` of the optional timestamps.
fn pick_t(t_ns: Option<&[i64]>, idx: &[usize]) -> Option<Vec<i64>> {
    t_ns.map(|t| idx.iter().map(|&i| t[i]).collect())
}

/// The nested score: for each outer fold, the choice rerun on its training rows only.
fn nested(
    oof: ArrayView2<f64>,
    y: ArrayView1<f64>,
    t_ns: Option<&[i64]>,
    cv: &CvSpec,
    outer: &[Fold],
) -> Option<(f64, Vec<WeightRuleSpec>)> {
    let mut sse = 0.0;
    let mut n = 0usize;
    let mut choices = Vec::with_capacity(outer.len());
    for f in outer {
        let ot: Array2<f64> = oof.select(Axis(0), &f.train);
        let yt = y.select(Axis(0), &f.train);
        let tt = pick_t(t_ns, &f.train);
        let inner = blocked_folds(f.train.len(), cv, tt.as_deref()).ok()?;
        let rule = best(&scores(ot.view(), yt.view(), &inner))?;
        let valid: Vec<usize> = f.valid.clone().collect();
        sse += fold_sse(rule, oof, y, &f.train, &valid).ok()?;
        n += valid.len();
        choices.push(rule);
    }
    let rmse = (sse / n.max(1) as f64).sqrt();
    rmse.is_finite().then_some((rmse, choices))
}

/// Chooses the weight rule for (`oof`, `y`) over the blocked folds of `cv` (see the module
/// docs). Errors when the folds cannot be built or no candidate can be fitted.
pub fn select_rule(
    oof: ArrayView2<f64>,
    y: ArrayView1<f64>,
    t_ns: Option<&[i64]>,
    cv: &CvSpec,
) -> Result<RuleSelection, ModelError> {
    let folds = blocked_folds(oof.nrows(), cv, t_ns)?;
    let candidates = scores(oof, y, &folds);
    let chosen = best(&candidates).ok_or_else(|| ModelError::InvalidParam {
        name: "fusion.rule".into(),
        value: "auto".into(),
        why: format!(
            "no candidate rule could be fitted on every fold ({})",
            candidates
                .iter()
                .map(|c| format!("{}: {}", c.rule.name(), c.error.as_deref().unwrap_or("-")))
                .collect::<Vec<_>>()
                .join("; ")
        ),
    })?;
    let (nested_cv_rmse, nested_choices) = match nested(oof, y, t_ns, cv, &folds) {
        Some((r, c)) => (Some(r), c),
        None => (None, Vec::new()),
    };
    let best_member_oof_rmse = oof
        .axis_iter(Axis(1))
        .map(|c| super::mse(c, y).sqrt())
        .fold(f64::INFINITY, f64::min);
    Ok(RuleSelection {
        chosen,
        candidates,
        nested_cv_rmse,
        nested_choices,
        best_member_oof_rmse,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    /// Deterministic pseudo-noise in [-1, 1].
    fn noise(i: usize, k: usize) -> f64 {
        let x = ((i * 7919 + k * 104_729) % 10_007) as f64 / 10_007.0;
        2.0 * x - 1.0
    }

    fn target(n: usize) -> Array1<f64> {
        Array1::from_iter((0..n).map(|i| (i as f64 / 40.0).sin() + 0.3 * (i as f64 / 7.0).cos()))
    }

    #[test]
    fn a_convex_mixture_is_won_by_simplex_ls() {
        // Two members with independent errors of equal size: their mean halves the error
        // variance, which simplex_ls (and equal) find and best_single cannot.
        let n = 600;
        let y = target(n);
        let mut p = Array2::zeros((n, 2));
        for i in 0..n {
            p[[i, 0]] = y[i] + 0.3 * noise(i, 1);
            p[[i, 1]] = y[i] + 0.3 * noise(i, 2);
        }
        let s = select_rule(p.view(), y.view(), None, &CvSpec::default()).unwrap();
        let score = |r: WeightRuleSpec| {
            s.candidates
                .iter()
                .find(|c| c.rule == r)
                .unwrap()
                .cv_rmse
                .unwrap()
        };
        assert_ne!(s.chosen, WeightRuleSpec::BestSingle);
        assert!(score(s.chosen) < 0.8 * score(WeightRuleSpec::BestSingle));
        assert!(s.nested_cv_rmse.unwrap() < s.best_member_oof_rmse);
        assert_eq!(s.nested_choices.len(), 5);
    }

    #[test]
    fn one_good_member_among_bad_ones_is_won_by_best_single_or_its_equivalent() {
        // One accurate member and two that are anti-correlated or noisy: the paper's correlation
        // rule mixes the noisy one in; the choice must land on (near) the accurate member alone.
        let n = 600;
        let y = target(n);
        let mut p = Array2::zeros((n, 3));
        for i in 0..n {
            p[[i, 0]] = y[i] + 0.05 * noise(i, 1);
            p[[i, 1]] = 0.5 * y[i] + 0.8 * noise(i, 2);
            p[[i, 2]] = -y[i] + 0.1 * noise(i, 3);
        }
        let s = select_rule(p.view(), y.view(), None, &CvSpec::default()).unwrap();
        let score = |r: WeightRuleSpec| {
            s.candidates
                .iter()
                .find(|c| c.rule == r)
                .unwrap()
                .cv_rmse
                .unwrap()
        };
        assert!(score(s.chosen) <= score(WeightRuleSpec::Correlation));
        assert!(score(s.chosen) < 0.5 * score(WeightRuleSpec::Equal));
        assert!(score(s.chosen) <= 1.05 * s.best_member_oof_rmse);
        // The nested score is honest: never below what the chosen rule scored un-nested by
        // much, and within reach of the best member.
        assert!(s.nested_cv_rmse.unwrap() <= 1.2 * s.best_member_oof_rmse);
    }

    #[test]
    fn members_that_all_shrink_the_target_are_won_by_the_linear_stacker() {
        // Both members see the target at 60 % of its size (as an ε-insensitive SVR's outputs are
        // pulled towards the mean): no weights summing to 1 can undo that, a linear stacker can.
        let n = 600;
        let y = target(n);
        let mut p = Array2::zeros((n, 2));
        for i in 0..n {
            p[[i, 0]] = 0.6 * y[i] + 0.05 * noise(i, 1);
            p[[i, 1]] = 0.6 * y[i] + 0.05 * noise(i, 2);
        }
        let s = select_rule(p.view(), y.view(), None, &CvSpec::default()).unwrap();
        assert_eq!(s.chosen, WeightRuleSpec::Stacking, "{s:?}");
        assert!(
            s.nested_cv_rmse.unwrap() < 0.5 * s.best_member_oof_rmse,
            "{s:?}"
        );
        // Fitted through `fuse`, the fusion carries the linear stacker over the member names.
        let members = vec![
            ("a".to_string(), constant_member()),
            ("b".to_string(), constant_member()),
        ];
        let f = super::super::fuse(
            members,
            p.view(),
            y.view(),
            None,
            WeightRuleSpec::Auto,
            None,
            &CvSpec::default(),
        )
        .unwrap();
        assert_eq!(f.rule(), WeightRuleSpec::Stacking);
        let st = f.stacker().expect("a stacker");
        assert_eq!(st.feature_names(), ["a".to_string(), "b".to_string()]);
        let back = crate::FittedModel::from_json(
            &crate::FittedModel::Fusion(f.clone()).to_json().unwrap(),
        )
        .unwrap();
        assert_eq!(back, crate::FittedModel::Fusion(f));
    }

    /// A fitted member (its predictions are not used by `fuse`'s weights).
    fn constant_member() -> crate::FittedModel {
        let x = Array2::from_shape_fn((10, 1), |(i, _)| i as f64);
        let y = Array1::from_iter((0..10).map(|i| i as f64));
        crate::ModelSpec::PolyLs(PolyLsParams {
            terms: vec!["1".into(), "x".into()],
        })
        .fit(x.view(), &["x".to_string()], y.view())
        .unwrap()
    }

    #[test]
    fn too_few_rows_for_folds_is_an_error_not_a_panic() {
        let y = target(8);
        let p = Array2::from_shape_fn((8, 2), |(i, j)| y[i] + 0.1 * noise(i, j));
        assert!(select_rule(p.view(), y.view(), None, &CvSpec::default()).is_err());
    }
}
