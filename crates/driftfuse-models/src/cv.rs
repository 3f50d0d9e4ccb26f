//! Blocked time-series cross-validation folds, shared by the SVR search
//! ([`crate::search`]) and the fusions' out-of-fold predictions ([`crate::fusion`]).
//!
//! Folds are contiguous blocks of rows in time order. Training rows for a fold are all rows
//! outside the validation block *and* outside a guard zone around it (given in rows, or in
//! nanoseconds when the row timestamps are known), so neighbouring, autocorrelated samples never
//! sit on both sides.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Cross-validation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct CvSpec {
    /// Number of contiguous folds (>= 2).
    #[serde(default = "default_folds")]
    pub folds: usize,
    /// Rows excluded from training on each side of a validation block.
    #[serde(default)]
    pub guard_rows: usize,
    /// Time excluded from training on each side of a validation block, ns (needs row
    /// timestamps; applied in addition to `guard_rows`).
    #[serde(default)]
    pub guard_ns: Option<i64>,
}

fn default_folds() -> usize {
    5
}

impl Default for CvSpec {
    fn default() -> Self {
        Self {
            folds: default_folds(),
            guard_rows: 0,
            guard_ns: None,
        }
    }
}

/// One fold: validation rows (a contiguous block) and the training rows left after the guard.
#[derive(Debug, Clone, PartialEq)]
pub struct Fold {
    /// Validation rows.
    pub valid: Range<usize>,
    /// Training rows, ascending.
    pub train: Vec<usize>,
}

/// Builds blocked folds over `n` rows (in time order).
pub fn blocked_folds(n: usize, cv: &CvSpec, t_ns: Option<&[i64]>) -> Result<Vec<Fold>, ModelError> {
    if cv.folds < 2 {
        return Err(ModelError::InvalidParam {
            name: "cv.folds".into(),
            value: cv.folds.to_string(),
            why: "need at least 2 folds".into(),
        });
    }
    if let Some(t) = t_ns {
        if t.len() != n {
            return Err(ModelError::ShapeMismatch {
                what: format!("{} timestamps for {} rows", t.len(), n),
            });
        }
        if let Some(i) = t.windows(2).position(|w| w[1] < w[0]) {
            return Err(ModelError::InvalidParam {
                name: "t_ns".into(),
                value: format!("t[{}] = {} > t[{}] = {}", i, t[i], i + 1, t[i + 1]),
                why: "row timestamps must be non-decreasing for blocked CV".into(),
            });
        }
    }
    if cv.guard_ns.is_some() && t_ns.is_none() {
        return Err(ModelError::InvalidParam {
            name: "cv.guard_ns".into(),
            value: format!("{:?}", cv.guard_ns),
            why: "a time guard needs the row timestamps; pass t_ns or use guard_rows".into(),
        });
    }
    let need = cv.folds.saturating_mul(3);
    if n < need {
        return Err(ModelError::TooFewRows {
            got: n,
            need,
            why: format!("{} folds need at least 3 rows each", cv.folds),
        });
    }
    let mut folds = Vec::with_capacity(cv.folds);
    for f in 0..cv.folds {
        let start = f * n / cv.folds;
        let end = (f + 1) * n / cv.folds;
        let lo = start.saturating_sub(cv.guard_rows);
        let hi = (end + cv.guard_rows).min(n);
        let train: Vec<usize> = (0..n)
            .filter(|&i| i < lo || i >= hi)
            .filter(|&i| match (cv.guard_ns, t_ns) {
                (Some(g), Some(t)) => {
                    t[i] < t[start].saturating_sub(g) || t[i] > t[end - 1].saturating_add(g)
                }
                _ => true,
            })
            .collect();
        if train.len() < 3 {
            return Err(ModelError::TooFewRows {
                got: train.len(),
                need: 3,
                why: format!(
                    "fold {f} keeps too few training rows after the guard; shrink the guard"
                ),
            });
        }
        folds.push(Fold {
            valid: start..end,
            train,
        });
    }
    Ok(folds)
}
