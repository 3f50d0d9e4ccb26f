//! Extrapolation-aware weights (issue 24): on a row where a member's features leave the range
//! they had in its training rows, that member gets less weight.
//!
//! # The gate
//! For member `m` with training ranges `[lo_j, hi_j]` over its features `j`, a row `x` has the
//! **excess**
//! ```text
//! e_m(x) = max_j  d_j,   d_j = (lo_j − x_j) / (hi_j − lo_j)   if x_j < lo_j
//!                              (x_j − hi_j) / (hi_j − lo_j)   if x_j > hi_j
//!                              0                              otherwise
//! ```
//! (how far outside its training range the row lies, in units of that range's width; a feature
//! that was constant in training, `hi_j = lo_j`, is not looked at). The member's gate is
//! `g_m = 1 / (1 + (e_m / h)²)`: 1 inside the range, ½ at `h` range widths outside. The row's
//! weights are the fixed weights `λ_m` (of the fusion's rule) times the gates, renormalised:
//! ```text
//! ŷ(x) = Σ_m v_m p_m(x) / Σ_m v_m,   v_m = λ_m g_m(x)
//! ```
//! summed in member order. Inside every member's range the gated fusion is the fixed one (up to
//! the order of the sum); where only one member leaves its range, weight moves to the others.
//! A member with `λ_m = 0` stays at 0, so `best_single` is never changed. If `Σ v_m` is not
//! positive (every weighted member's gate underflowed), the fixed weights are used.
//! `stacking` is not gated (its stacker is a model, not weights).
//!
//! # Choosing `h` out of fold
//! `gate = "auto"` scores the fixed weights and every [`GATE_CANDIDATES`] scale on the members'
//! out-of-fold predictions, where each row's excess is measured against the ranges of the
//! fold that predicted it ([`out_of_fold_excess`]): the same situation as a held-out row
//! against the final model. A scale is kept only if it beats the fixed weights by more than
//! one standard error of the per-fold gain (the mean over the fusion's validation blocks of
//! `MSE_fixed − MSE_gated`, against its standard error): the one-standard-error rule, so
//! that a gate is not adopted on a difference the folds do not agree on. Of the scales that
//! clear it, the lowest RMSE wins; if none does, the fixed weights stay. `gate = <h>` fixes
//! the scale and records both scores. [`GateSelection`] carries the scores for the report.

use std::ops::Range;

use ndarray::{Array1, ArrayView1, ArrayView2, Axis};
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::cv::{blocked_folds, CvSpec};
use crate::ModelError;

/// The scales `gate = "auto"` tries (range widths outside at which a member's weight halves),
/// after the fixed weights.
pub const GATE_CANDIDATES: [f64; 6] = [2.0, 1.0, 0.5, 0.25, 0.1, 0.05];

/// What a fusion spec asks of the gate: `"off"` (the default), `"auto"`, or a fixed scale.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum GateSetting {
    /// Fixed weights.
    #[default]
    Off,
    /// The scale (or none) of lowest out-of-fold RMSE.
    Auto,
    /// This scale, in training-range widths (> 0).
    HalveAt(f64),
}

impl GateSetting {
    /// `true` for [`GateSetting::Off`].
    pub fn is_off(&self) -> bool {
        matches!(self, GateSetting::Off)
    }

    /// Checks a fixed scale.
    pub fn check(&self) -> Result<(), ModelError> {
        match self {
            GateSetting::HalveAt(h) if !(h.is_finite() && *h > 0.0) => {
                Err(ModelError::InvalidParam {
                    name: "fusion.gate".into(),
                    value: h.to_string(),
                    why: "the gate's scale is a positive number of training-range widths (e.g. 0.25), \"auto\" or \"off\"".into(),
                })
            }
            _ => Ok(()),
        }
    }
}

impl Serialize for GateSetting {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            GateSetting::Off => s.serialize_str("off"),
            GateSetting::Auto => s.serialize_str("auto"),
            GateSetting::HalveAt(h) => s.serialize_f64(*h),
        }
    }
}

/// The schema of what [`GateSetting`]'s `Deserialize` reads (written beside it, as the
/// `Deserialize` is by hand): `"off"`, `"auto"` or a positive number.
#[cfg(feature = "schema")]
impl schemars::JsonSchema for GateSetting {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "GateSetting".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "The extrapolation gate: \"off\" (default), \"auto\" (the scale, or none, of lowest out-of-fold RMSE) or a scale: the training-range widths outside at which a member's weight on a row halves (e.g. 0.25).",
            "oneOf": [
                { "type": "string", "enum": ["off", "auto"] },
                { "type": "number", "exclusiveMinimum": 0 }
            ]
        })
    }
}

impl<'de> Deserialize<'de> for GateSetting {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = GateSetting;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"off\", \"auto\" or a positive number of training-range widths")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<GateSetting, E> {
                match v {
                    "off" => Ok(GateSetting::Off),
                    "auto" => Ok(GateSetting::Auto),
                    other => Err(E::invalid_value(de::Unexpected::Str(other), &self)),
                }
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<GateSetting, E> {
                if v.is_finite() && v > 0.0 {
                    Ok(GateSetting::HalveAt(v))
                } else {
                    Err(E::invalid_value(de::Unexpected::Float(v), &self))
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<GateSetting, E> {
                self.visit_f64(v as f64)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<GateSetting, E> {
                self.visit_f64(v as f64)
            }
        }
        d.deserialize_any(V)
    }
}

/// A fitted gate: each member's training ranges and the scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeGate {
    /// Range widths outside at which a member's weight halves.
    pub halve_at: f64,
    /// Per member (fusion order), per feature of the member (its `feature_names` order):
    /// `[lo, hi]` over its training rows.
    pub ranges: Vec<Vec<[f64; 2]>>,
}

/// One scale's out-of-fold score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateScore {
    /// The scale; `None` = the fixed weights.
    pub halve_at: Option<f64>,
    /// RMSE of the fused out-of-fold prediction (target units).
    pub oof_rmse: f64,
    /// Validation blocks on which it has a lower MSE than the fixed weights.
    pub folds_better: usize,
    /// Its mean per-fold MSE gain over the fixed weights exceeds one standard error.
    pub clears_one_se: bool,
}

/// How the gate was set and what it scored out of fold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateSelection {
    /// What the spec asked for.
    pub setting: GateSetting,
    /// The scale the fusion carries (`None`: fixed weights were best).
    pub chosen: Option<f64>,
    /// The fixed weights first, then each scale tried.
    pub candidates: Vec<GateScore>,
    /// Share of out-of-fold rows on which some weighted member was outside its fold's range.
    pub oof_share_outside: f64,
}

/// `[lo, hi]` of each column's finite values (`[0, 0]` for a column with none, which the gate
/// then ignores).
pub fn training_ranges(x: ArrayView2<f64>) -> Vec<[f64; 2]> {
    x.axis_iter(Axis(1))
        .map(|c| {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &v in c.iter().filter(|v| v.is_finite()) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if lo <= hi {
                [lo, hi]
            } else {
                [0.0, 0.0]
            }
        })
        .collect()
}

/// The excess of one row (`x_j` for the member's features, in `ranges` order): the widest
/// relative distance outside a range, 0 inside all. Written as the exported code computes it.
pub fn excess(ranges: &[[f64; 2]], x: impl IntoIterator<Item = f64>) -> f64 {
    let mut e = 0.0f64;
    for (&[lo, hi], v) in ranges.iter().zip(x) {
        if hi > lo {
            if v < lo {
                let d = (lo - v) / (hi - lo);
                if d > e {
                    e = d;
                }
            } else if v > hi {
                let d = (v - hi) / (hi - lo);
                if d > e {
                    e = d;
                }
            }
        }
    }
    e
}

/// A member's gated, not yet renormalised weight: `w / (1 + (e / h)²)`, as the exported code
/// computes it.
pub fn gated_weight(w: f64, e: f64, halve_at: f64) -> f64 {
    let r = e / halve_at;
    w * (1.0 / (1.0 + r * r))
}

/// The gated weighted sum of one row: `weights` (fixed), the members' predictions `p`, their
/// excesses `e` and the scale `halve_at`. The one definition that prediction, the out-of-fold
/// score and the exported code follow, operation for operation.
pub fn gated_sum(weights: &[f64], p: &[f64], e: &[f64], halve_at: f64) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for ((&w, &pk), &ek) in weights.iter().zip(p).zip(e) {
        let v = gated_weight(w, ek, halve_at);
        num += v * pk;
        den += v;
    }
    if den > 0.0 {
        num / den
    } else {
        let mut s = 0.0f64;
        for (&w, &pk) in weights.iter().zip(p) {
            s += w * pk;
        }
        s
    }
}

/// Each row's excess against the ranges of the blocked fold (with its guard) whose training
/// rows predicted it out of fold: the folds [`crate::fusion::out_of_fold`] uses for the same
/// `x`, `t_ns` and `cv`.
pub fn out_of_fold_excess(
    x: ArrayView2<f64>,
    t_ns: Option<&[i64]>,
    cv: &CvSpec,
) -> Result<Array1<f64>, ModelError> {
    let folds = blocked_folds(x.nrows(), cv, t_ns)?;
    let mut out = Array1::zeros(x.nrows());
    for f in &folds {
        let ranges = training_ranges(x.select(Axis(0), &f.train).view());
        for i in f.valid.clone() {
            out[i] = excess(&ranges, x.row(i).iter().copied());
        }
    }
    Ok(out)
}

/// Squared errors of the fused out-of-fold prediction under `halve_at` (`None`: the fixed
/// weights), one per row.
fn oof_squared_errors(
    weights: &[f64],
    oof: ArrayView2<f64>,
    oof_excess: ArrayView2<f64>,
    y: ArrayView1<f64>,
    halve_at: Option<f64>,
) -> Vec<f64> {
    oof.outer_iter()
        .zip(oof_excess.outer_iter())
        .zip(y)
        .map(|((p, e), &yi)| {
            let p = p.to_vec();
            let pred = match halve_at {
                Some(h) => gated_sum(weights, &p, &e.to_vec(), h),
                None => weights.iter().zip(&p).map(|(w, v)| w * v).sum(),
            };
            (pred - yi).powi(2)
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// A candidate's score against the fixed weights' squared errors, over validation `blocks`.
fn score(halve_at: Option<f64>, se: &[f64], fixed: &[f64], blocks: &[Range<usize>]) -> GateScore {
    let gains: Vec<f64> = blocks
        .iter()
        .filter(|b| !b.is_empty())
        .map(|b| mean(&fixed[b.clone()]) - mean(&se[b.clone()]))
        .collect();
    let g = mean(&gains);
    let k = gains.len() as f64;
    let sd = if k > 1.0 {
        (gains.iter().map(|v| (v - g).powi(2)).sum::<f64>() / (k - 1.0)).sqrt()
    } else {
        f64::INFINITY
    };
    GateScore {
        halve_at,
        oof_rmse: mean(se).sqrt(),
        folds_better: gains.iter().filter(|&&v| v > 0.0).count(),
        clears_one_se: halve_at.is_some() && g > 0.0 && g > sd / k.sqrt(),
    }
}

/// Scores the fixed weights and the scales `setting` asks for on the out-of-fold rows, per
/// validation block of `blocks` (the fusion's folds), and returns the selection (`None` for
/// [`GateSetting::Off`]).
pub fn select_gate(
    setting: GateSetting,
    weights: &[f64],
    oof: ArrayView2<f64>,
    oof_excess: ArrayView2<f64>,
    y: ArrayView1<f64>,
    blocks: &[Range<usize>],
) -> Result<Option<GateSelection>, ModelError> {
    setting.check()?;
    if oof.dim() != oof_excess.dim() || oof.nrows() != y.len() || oof.ncols() != weights.len() {
        return Err(ModelError::ShapeMismatch {
            what: format!(
                "gate: {:?} out-of-fold predictions, {:?} excesses, {} targets, {} weights",
                oof.dim(),
                oof_excess.dim(),
                y.len(),
                weights.len()
            ),
        });
    }
    let scales: Vec<f64> = match setting {
        GateSetting::Off => return Ok(None),
        GateSetting::Auto => GATE_CANDIDATES.to_vec(),
        GateSetting::HalveAt(h) => vec![h],
    };
    if blocks.iter().any(|b| b.end > y.len()) {
        return Err(ModelError::ShapeMismatch {
            what: format!("gate: a validation block beyond {} rows", y.len()),
        });
    }
    let fixed = oof_squared_errors(weights, oof, oof_excess, y, None);
    let mut candidates = vec![score(None, &fixed, &fixed, blocks)];
    for h in scales {
        let se = oof_squared_errors(weights, oof, oof_excess, y, Some(h));
        candidates.push(score(Some(h), &se, &fixed, blocks));
    }
    let chosen = match setting {
        GateSetting::HalveAt(h) => Some(h),
        _ => {
            let mut best = &candidates[0];
            for c in candidates[1..].iter().filter(|c| c.clears_one_se) {
                if best.halve_at.is_none() || c.oof_rmse < best.oof_rmse {
                    best = c;
                }
            }
            best.halve_at
        }
    };
    let outside = oof_excess
        .outer_iter()
        .filter(|e| e.iter().zip(weights).any(|(&ek, &w)| w > 0.0 && ek > 0.0))
        .count();
    Ok(Some(GateSelection {
        setting,
        chosen,
        candidates,
        oof_share_outside: outside as f64 / y.len().max(1) as f64,
    }))
}

impl RangeGate {
    /// Checks the gate against a fusion of `feature_counts` members' feature counts.
    pub(crate) fn check(&self, feature_counts: &[usize]) -> Result<(), ModelError> {
        if !(self.halve_at.is_finite() && self.halve_at > 0.0) {
            return Err(ModelError::Artifact(format!(
                "the gate's scale {} is not a positive number",
                self.halve_at
            )));
        }
        if self.ranges.len() != feature_counts.len()
            || self
                .ranges
                .iter()
                .zip(feature_counts)
                .any(|(r, &n)| r.len() != n)
        {
            return Err(ModelError::Artifact(
                "the gate's ranges do not match the members' features".into(),
            ));
        }
        if self
            .ranges
            .iter()
            .flatten()
            .any(|&[lo, hi]| !(lo.is_finite() && hi.is_finite() && lo <= hi))
        {
            return Err(ModelError::Artifact(
                "a gate range is not finite with lo <= hi".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn excess_is_zero_inside_and_relative_outside() {
        let r = [[0.0, 2.0], [10.0, 20.0]];
        assert_eq!(excess(&r, [1.0, 15.0]), 0.0);
        assert_eq!(excess(&r, [0.0, 20.0]), 0.0);
        assert_eq!(excess(&r, [3.0, 15.0]), 0.5);
        assert_eq!(excess(&r, [1.0, 5.0]), 0.5);
        assert_eq!(excess(&r, [-2.0, 25.0]), 1.0);
        // A feature constant in training is not looked at.
        assert_eq!(excess(&[[3.0, 3.0]], [100.0]), 0.0);
    }

    #[test]
    fn gate_is_the_fixed_fusion_inside_and_moves_weight_outside() {
        let w = [0.5, 0.5];
        let p = [1.0, 3.0];
        assert_eq!(gated_sum(&w, &p, &[0.0, 0.0], 0.25), 2.0);
        // Member 0 a quarter range outside: its weight halves, 1/3 against 2/3.
        let g = gated_sum(&w, &p, &[0.25, 0.0], 0.25);
        assert!((g - (0.25 * 1.0 + 0.5 * 3.0) / 0.75).abs() < 1e-15, "{g}");
        // Far outside: all weight on the other member.
        assert!((gated_sum(&w, &p, &[1e6, 0.0], 0.25) - 3.0).abs() < 1e-9);
        // A zero weight stays zero.
        assert_eq!(gated_sum(&[1.0, 0.0], &p, &[5.0, 0.0], 0.25), 1.0);
        // Every gate underflowed: the fixed weights.
        assert_eq!(gated_sum(&w, &p, &[1e300, 1e300], 1e-10), 2.0);
    }

    #[test]
    fn out_of_fold_excess_uses_each_folds_training_range() {
        // A ramp: the first and last validation blocks lie outside their folds' ranges.
        let x = Array2::from_shape_fn((40, 1), |(i, _)| i as f64);
        let cv = CvSpec {
            folds: 4,
            ..Default::default()
        };
        let e = out_of_fold_excess(x.view(), None, &cv).expect("excess");
        assert!(e[0] > 0.0 && e[39] > 0.0, "{e}");
        // An interior block is inside the rows around it.
        let folds = blocked_folds(40, &cv, None).expect("folds");
        for i in folds[1].valid.clone() {
            let lo = folds[1]
                .train
                .iter()
                .map(|&k| k as f64)
                .fold(f64::INFINITY, f64::min);
            let hi = folds[1].train.iter().map(|&k| k as f64).fold(0.0, f64::max);
            assert_eq!(e[i] > 0.0, (i as f64) < lo || (i as f64) > hi);
        }
    }

    #[test]
    fn auto_keeps_fixed_weights_unless_the_gate_helps_out_of_fold() {
        let y = Array1::from_iter((0..60).map(|i| (i as f64 * 0.3).sin()));
        // Member 0 is exact but extrapolates on half the rows; member 1 is biased there.
        let mut oof = Array2::zeros((60, 2));
        let mut ex = Array2::zeros((60, 2));
        for i in 0..60 {
            let out = i >= 30;
            oof[[i, 0]] = y[i] + if out { 1.0 } else { 0.0 };
            oof[[i, 1]] = y[i] + 0.2;
            ex[[i, 0]] = if out { 1.0 } else { 0.0 };
        }
        let w = [0.5, 0.5];
        // Six blocks of ten rows; the extrapolating half spans three of them.
        let blocks: Vec<Range<usize>> = (0..6).map(|b| 10 * b..10 * b + 10).collect();
        let s = select_gate(
            GateSetting::Auto,
            &w,
            oof.view(),
            ex.view(),
            y.view(),
            &blocks,
        )
        .expect("select")
        .expect("auto gives a selection");
        assert!(s.chosen.is_some(), "{s:?}");
        assert!(
            s.candidates[0].oof_rmse
                > s.candidates
                    .iter()
                    .skip(1)
                    .map(|c| c.oof_rmse)
                    .fold(f64::INFINITY, f64::min)
        );
        assert!((s.oof_share_outside - 0.5).abs() < 1e-12);
        // Where extrapolating members are the good ones, the gate hurts and is not kept.
        let mut good_out = oof.clone();
        for i in 0..60 {
            good_out[[i, 0]] = y[i];
            good_out[[i, 1]] = y[i] + if i >= 30 { 1.0 } else { 0.0 };
        }
        let s = select_gate(
            GateSetting::Auto,
            &w,
            good_out.view(),
            ex.view(),
            y.view(),
            &blocks,
        )
        .expect("select")
        .expect("selection");
        assert_eq!(s.chosen, None, "{s:?}");
        assert!(select_gate(
            GateSetting::Off,
            &w,
            oof.view(),
            ex.view(),
            y.view(),
            &blocks
        )
        .expect("off")
        .is_none());
        let fixed = select_gate(
            GateSetting::HalveAt(0.3),
            &w,
            good_out.view(),
            ex.view(),
            y.view(),
            &blocks,
        )
        .expect("fixed")
        .expect("selection");
        assert_eq!(fixed.chosen, Some(0.3));
        assert_eq!(fixed.candidates.len(), 2);
    }

    #[test]
    fn settings_read_from_toml_values() {
        let v: GateSetting = serde_json::from_str("\"auto\"").expect("auto");
        assert_eq!(v, GateSetting::Auto);
        let v: GateSetting = serde_json::from_str("0.25").expect("number");
        assert_eq!(v, GateSetting::HalveAt(0.25));
        let v: GateSetting = serde_json::from_str("1").expect("integer");
        assert_eq!(v, GateSetting::HalveAt(1.0));
        assert!(serde_json::from_str::<GateSetting>("\"sometimes\"").is_err());
        assert!(serde_json::from_str::<GateSetting>("-1.0").is_err());
        assert_eq!(
            serde_json::to_string(&GateSetting::Off).expect("json"),
            "\"off\""
        );
    }
}
