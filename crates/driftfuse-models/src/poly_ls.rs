//! `poly_ls`: least squares over named polynomial terms.
//!
//! A term is `1` (the intercept), a feature name (`T`, `dT/dt@60s`), a power of one
//! (`T^2`), or a product of such factors joined by `*` (`T*I`, `T^2*grad(T1,T2)`). A term that
//! is itself exactly a feature name is always taken as that feature, so names produced by the
//! features crate (which may contain `^` or `*`) need no quoting. The paper's Eq. 1–3 are term
//! lists such as `["1", "T", "T^2", "dT/dt@60s"]`.
//!
//! Solved by Householder QR on the column-equilibrated design (each column scaled to unit
//! 2-norm), without pivoting so that a collinear column is reported under the term the user
//! wrote: a relative pivot `|R_kk| < 1e-10` means term k lies in the span of the terms before it.

use ndarray::{Array1, ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

use crate::linalg::{householder_qr, ColMajor};
use crate::standardize::{check_predict_input, check_training_input};
use crate::ModelError;

/// Relative pivot below which a term is called collinear with the terms before it.
pub const RANK_TOLERANCE: f64 = 1e-10;

/// Highest power a feature may carry in one term (after merging repeated factors, `T^2*T` = `T^3`).
/// Far above any physical drift law; it keeps `powi` exponents small and exact, and turns a typo
/// such as `T^4294967295` into an error naming the term rather than an overflow.
pub const MAX_POWER: u32 = 16;

/// Hyperparameters of `poly_ls`: the term list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct PolyLsParams {
    /// Terms, in order, e.g. `["1", "T", "T^2", "dT/dt@60s"]`.
    pub terms: Vec<String>,
}

/// One factor of a term: a feature raised to a positive integer power, at most [`MAX_POWER`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Factor {
    /// Feature name.
    pub feature: String,
    /// Power, in `1..=MAX_POWER`.
    pub power: u32,
}

/// A fitted term: its text, its factors (empty for the intercept), coefficient and standard
/// error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FittedTerm {
    /// The term as written.
    pub term: String,
    /// Its factors; empty means the constant 1.
    pub factors: Vec<Factor>,
    /// Least-squares coefficient, in target units per term unit.
    pub coefficient: f64,
    /// Standard error of the coefficient, `sigma * sqrt((A^T A)^-1_kk)`.
    pub std_error: f64,
}

/// Fit statistics of a `poly_ls` model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolyLsMetrics {
    /// Training rows.
    pub n_rows: usize,
    /// Coefficient of determination, `1 - RSS/TSS` (TSS about the target mean).
    pub r2: f64,
    /// Root-mean-square training residual.
    pub rmse_train: f64,
    /// Residual standard deviation `sqrt(RSS / (n - p))`.
    pub sigma: f64,
    /// 2-norm condition number of the column-equilibrated design matrix.
    pub condition_number: f64,
}

/// A fitted `poly_ls` model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PolyLsModelFields")]
pub struct PolyLsModel {
    /// Feature names the model was fitted on (prediction columns must match).
    pub(crate) feature_names: Vec<String>,
    /// Fitted terms in the order given.
    pub(crate) terms: Vec<FittedTerm>,
    /// Fit statistics.
    pub(crate) metrics: PolyLsMetrics,
    /// Solver that ran (`householder_qr`).
    pub(crate) solver: String,
}

/// A fitted `poly_ls` model as `model.json` holds it, before its consistency checks.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PolyLsModelFields {
    /// Feature names the model was fitted on (prediction columns must match).
    feature_names: Vec<String>,
    /// Fitted terms in the order given.
    terms: Vec<FittedTerm>,
    /// Fit statistics.
    metrics: PolyLsMetrics,
    /// Solver that ran (`householder_qr`).
    solver: String,
}

/// Read access: the fields are private so that every `PolyLsModel` is one that fitting or a checked
/// load made.
impl PolyLsModel {
    /// Feature names the model was fitted on.
    pub fn feature_names(&self) -> &[String] {
        &self.feature_names
    }
    /// Fitted terms in the order given.
    pub fn terms(&self) -> &[FittedTerm] {
        &self.terms
    }
    /// Fit statistics.
    pub fn metrics(&self) -> &PolyLsMetrics {
        &self.metrics
    }
    /// Solver that ran (`householder_qr`).
    pub fn solver(&self) -> &str {
        &self.solver
    }
}

impl TryFrom<PolyLsModelFields> for PolyLsModel {
    type Error = ModelError;
    fn try_from(f: PolyLsModelFields) -> Result<Self, ModelError> {
        let m = PolyLsModel {
            feature_names: f.feature_names,
            terms: f.terms,
            metrics: f.metrics,
            solver: f.solver,
        };
        m.check()?;
        Ok(m)
    }
}

/// Parses one term against the available feature names.
///
/// # Errors
/// [`ModelError::BadTerm`] naming the term for an empty term or factor, a power that is not an
/// integer in `1..=MAX_POWER` (also after merging repeated factors); [`ModelError::UnknownFeature`]
/// for a name not among `feature_names`.
pub fn parse_term(term: &str, feature_names: &[String]) -> Result<Vec<Factor>, ModelError> {
    let t = term.trim();
    if t.is_empty() {
        return Err(ModelError::BadTerm {
            term: term.into(),
            why: "empty term".into(),
        });
    }
    if t == "1" {
        return Ok(Vec::new());
    }
    if feature_names.iter().any(|n| n == t) {
        return Ok(vec![Factor {
            feature: t.into(),
            power: 1,
        }]);
    }
    let mut factors = Vec::new();
    for f in t.split('*') {
        let f = f.trim();
        if f.is_empty() {
            return Err(ModelError::BadTerm {
                term: term.into(),
                why: "empty factor around '*'".into(),
            });
        }
        let (name, power) = if feature_names.iter().any(|n| n == f) {
            (f, 1)
        } else if let Some((name, pow)) = f.rsplit_once('^') {
            let pow = pow.trim();
            let p: u32 = pow.parse().map_err(|_| ModelError::BadTerm {
                term: term.into(),
                why: if !pow.is_empty() && pow.bytes().all(|b| b.is_ascii_digit()) {
                    format!("power '{pow}' is above the limit {MAX_POWER}")
                } else {
                    format!("power '{pow}' is not a positive integer")
                },
            })?;
            if p == 0 {
                return Err(ModelError::BadTerm {
                    term: term.into(),
                    why: "power 0: write the term \"1\"".into(),
                });
            }
            (name.trim(), p)
        } else {
            (f, 1)
        };
        if !feature_names.iter().any(|n| n == name) {
            return Err(ModelError::UnknownFeature {
                term: term.into(),
                feature: name.into(),
                available: feature_names.join(", "),
            });
        }
        let too_high = |total: String| ModelError::BadTerm {
            term: term.into(),
            why: format!(
                "'{name}' is raised to the power {total} in all, above the limit {MAX_POWER}"
            ),
        };
        match factors.iter_mut().find(|x: &&mut Factor| x.feature == name) {
            Some(existing) => {
                let total = existing
                    .power
                    .checked_add(power)
                    .ok_or_else(|| too_high(format!("{} + {power}", existing.power)))?;
                if total > MAX_POWER {
                    return Err(too_high(total.to_string()));
                }
                existing.power = total;
            }
            None if power > MAX_POWER => return Err(too_high(power.to_string())),
            None => factors.push(Factor {
                feature: name.into(),
                power,
            }),
        }
    }
    Ok(factors)
}

/// Checks a term's stored factors (as read from a possibly hand-edited artifact): each power in
/// `1..=MAX_POWER`, no feature twice. The error says which factor is wrong.
fn check_factors(factors: &[Factor]) -> Result<(), String> {
    for (i, f) in factors.iter().enumerate() {
        if !(1..=MAX_POWER).contains(&f.power) {
            return Err(format!(
                "factor '{}' has power {}; powers must be in 1..={MAX_POWER}",
                f.feature, f.power
            ));
        }
        if factors[..i].iter().any(|g| g.feature == f.feature) {
            return Err(format!("feature '{}' appears in two factors", f.feature));
        }
    }
    Ok(())
}

impl PolyLsModel {
    /// Checks the model's internal consistency (as after loading a possibly hand-edited artifact):
    /// every factor names a feature in `feature_names` and has a power in `1..=MAX_POWER`.
    ///
    /// # Errors
    /// [`ModelError::Artifact`] naming the term and the factor.
    pub(crate) fn check(&self) -> Result<(), ModelError> {
        let bad = |term: &str, why: String| {
            Err(ModelError::Artifact(format!(
                "inconsistent model: term '{term}': {why}"
            )))
        };
        for t in &self.terms {
            if let Err(why) = check_factors(&t.factors) {
                return bad(&t.term, why);
            }
            if let Some(f) = t
                .factors
                .iter()
                .find(|f| !self.feature_names.contains(&f.feature))
            {
                return bad(
                    &t.term,
                    format!("uses feature '{}' not in feature_names", f.feature),
                );
            }
        }
        Ok(())
    }
}

/// Resolves factor feature names to column indices, with powers checked (so the `i32` exponent is
/// exact and positive).
fn resolve(
    term: &str,
    factors: &[Factor],
    feature_names: &[String],
) -> Result<Vec<(usize, i32)>, ModelError> {
    check_factors(factors).map_err(|why| ModelError::BadTerm {
        term: term.into(),
        why,
    })?;
    factors
        .iter()
        .map(|f| {
            let idx = feature_names
                .iter()
                .position(|n| *n == f.feature)
                .ok_or_else(|| ModelError::UnknownFeature {
                    term: term.into(),
                    feature: f.feature.clone(),
                    available: feature_names.join(", "),
                })?;
            let power = i32::try_from(f.power).map_err(|_| ModelError::BadTerm {
                term: term.into(),
                why: format!("factor '{}' has power {}", f.feature, f.power),
            })?;
            Ok((idx, power))
        })
        .collect()
}

fn term_value(row: ArrayView1<f64>, factors: &[(usize, i32)]) -> f64 {
    factors
        .iter()
        .fold(1.0, |acc, &(c, p)| acc * row[c].powi(p))
}

impl PolyLsParams {
    /// Fits the terms to `y` by least squares.
    pub fn fit(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
    ) -> Result<PolyLsModel, ModelError> {
        if self.terms.is_empty() {
            return Err(ModelError::InvalidParam {
                name: "terms".into(),
                value: "[]".into(),
                why: "poly_ls needs at least one term".into(),
            });
        }
        let p = self.terms.len();
        check_training_input(
            x,
            feature_names,
            y,
            p + 1,
            "poly_ls needs more rows than terms",
        )?;
        let parsed: Vec<Vec<Factor>> = self
            .terms
            .iter()
            .map(|t| parse_term(t, feature_names))
            .collect::<Result<_, _>>()?;
        let resolved: Vec<Vec<(usize, i32)>> = parsed
            .iter()
            .zip(&self.terms)
            .map(|(f, t)| resolve(t, f, feature_names))
            .collect::<Result<_, _>>()?;
        let m = x.nrows();
        let (a, scale) = self.design(x, &resolved)?;
        let qr = householder_qr(a);
        for k in 0..p {
            let rel = qr.rdiag[k].abs();
            if rel.is_nan() || rel < RANK_TOLERANCE {
                return Err(ModelError::RankDeficient {
                    term: self.terms[k].clone(),
                    relative_pivot: rel,
                });
            }
        }
        let mut qty = y.to_vec();
        qr.apply_qt(&mut qty);
        let beta_s = qr.solve_r(&qty);
        let rss: f64 = qty[p..].iter().map(|v| v * v).sum();
        let mean = y.sum() / m as f64;
        let tss: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
        let sigma = (rss / (m - p) as f64).sqrt();
        let rinv = qr.r_inverse();
        let sv = qr.singular_values();
        let condition_number = sv[0] / sv[p - 1];
        let terms = (0..p)
            .map(|k| {
                let row_norm = rinv[k].iter().map(|v| v * v).sum::<f64>().sqrt();
                FittedTerm {
                    term: self.terms[k].clone(),
                    factors: parsed[k].clone(),
                    coefficient: beta_s[k] / scale[k],
                    std_error: sigma * row_norm / scale[k],
                }
            })
            .collect();
        let r2 = if tss > 0.0 { 1.0 - rss / tss } else { 0.0 };
        Ok(PolyLsModel {
            feature_names: feature_names.to_vec(),
            terms,
            metrics: PolyLsMetrics {
                n_rows: m,
                r2,
                rmse_train: (rss / m as f64).sqrt(),
                sigma,
                condition_number,
            },
            solver: "householder_qr".into(),
        })
    }

    /// The design matrix, one column per term over the rows of `x`, each column scaled to unit
    /// norm (the norms returned beside it).
    fn design(
        &self,
        x: ArrayView2<f64>,
        resolved: &[Vec<(usize, i32)>],
    ) -> Result<(ColMajor, Vec<f64>), ModelError> {
        let (m, p) = (x.nrows(), resolved.len());
        let mut a = ColMajor::zeros(m, p);
        let mut scale = vec![0.0; p];
        for (k, fac) in resolved.iter().enumerate() {
            let col = a.col_mut(k);
            for (i, row) in x.outer_iter().enumerate() {
                col[i] = term_value(row, fac);
            }
            if let Some(v) = col.iter().find(|v| !v.is_finite()) {
                return Err(ModelError::InvalidParam {
                    name: format!("term '{}'", self.terms[k]),
                    value: v.to_string(),
                    why: "term overflows f64 on the training rows".into(),
                });
            }
            let norm = col.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm == 0.0 {
                return Err(ModelError::RankDeficient {
                    term: self.terms[k].clone(),
                    relative_pivot: 0.0,
                });
            }
            col.iter_mut().for_each(|v| *v /= norm);
            scale[k] = norm;
        }
        Ok((a, scale))
    }
}

impl PolyLsModel {
    /// Predicts the target for every row of `x` (columns as in `feature_names`).
    pub fn predict(&self, x: ArrayView2<f64>) -> Result<Array1<f64>, ModelError> {
        check_predict_input(x, &self.feature_names, None)?;
        let resolved: Vec<(Vec<(usize, i32)>, f64)> = self
            .terms
            .iter()
            .map(|t| {
                Ok((
                    resolve(&t.term, &t.factors, &self.feature_names)?,
                    t.coefficient,
                ))
            })
            .collect::<Result<_, ModelError>>()?;
        Ok(x.outer_iter()
            .map(|row| resolved.iter().map(|(f, c)| c * term_value(row, f)).sum())
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn parses_terms() {
        let n = names(&["T", "dT/dt@60s", "T^2"]);
        assert!(parse_term("1", &n).unwrap().is_empty());
        assert_eq!(
            parse_term("T^2", &n).unwrap()[0].power,
            1,
            "exact feature name wins"
        );
        let f = parse_term("T^3*dT/dt@60s", &n).unwrap();
        assert_eq!(
            f,
            vec![
                Factor {
                    feature: "T".into(),
                    power: 3
                },
                Factor {
                    feature: "dT/dt@60s".into(),
                    power: 1
                }
            ]
        );
        assert_eq!(
            parse_term("T*T", &n).unwrap(),
            vec![Factor {
                feature: "T".into(),
                power: 2
            }]
        );
        assert!(matches!(
            parse_term("X^2", &n),
            Err(ModelError::UnknownFeature { .. })
        ));
        assert!(matches!(
            parse_term("T^a", &n),
            Err(ModelError::BadTerm { .. })
        ));
        assert!(matches!(
            parse_term("T**2", &n),
            Err(ModelError::BadTerm { .. })
        ));
    }
}
