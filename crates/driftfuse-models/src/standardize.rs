//! Input checks and the [`Standardizer`].

use ndarray::{Array2, ArrayView1, ArrayView2, Axis};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Checks that `x`, `feature_names` and `y` agree in size, hold only finite values and have
/// at least `min_rows` rows.
pub(crate) fn check_training_input(
    x: ArrayView2<f64>,
    feature_names: &[String],
    y: ArrayView1<f64>,
    min_rows: usize,
    why: &str,
) -> Result<(), ModelError> {
    if x.nrows() != y.len() {
        return Err(ModelError::ShapeMismatch {
            what: format!(
                "feature matrix has {} rows but target has {} values",
                x.nrows(),
                y.len()
            ),
        });
    }
    check_matrix(x, feature_names)?;
    if let Some((row, &value)) = y.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ModelError::NonFinite {
            place: "target".into(),
            row,
            value,
        });
    }
    if x.nrows() < min_rows {
        return Err(ModelError::TooFewRows {
            got: x.nrows(),
            need: min_rows,
            why: why.into(),
        });
    }
    Ok(())
}

/// Checks that `x` has one column per name and holds only finite values.
pub(crate) fn check_matrix(x: ArrayView2<f64>, feature_names: &[String]) -> Result<(), ModelError> {
    if x.ncols() != feature_names.len() {
        return Err(ModelError::ShapeMismatch {
            what: format!(
                "feature matrix has {} columns but {} feature names were given",
                x.ncols(),
                feature_names.len()
            ),
        });
    }
    for (row, r) in x.outer_iter().enumerate() {
        if let Some((c, &value)) = r.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                place: format!("feature '{}'", feature_names[c]),
                row,
                value,
            });
        }
    }
    Ok(())
}

/// Checks a prediction input against the fitted feature names.
pub(crate) fn check_predict_input(
    x: ArrayView2<f64>,
    expected: &[String],
    given: Option<&[String]>,
) -> Result<(), ModelError> {
    if let Some(given) = given {
        if given != expected {
            return Err(ModelError::FeatureMismatch {
                expected: expected.join(", "),
                got: given.join(", "),
            });
        }
    }
    if x.ncols() != expected.len() {
        return Err(ModelError::FeatureMismatch {
            expected: expected.join(", "),
            got: format!("{} unnamed columns", x.ncols()),
        });
    }
    check_matrix(x, expected)
}

/// Per-feature affine scaling `(x - mean) / std`, fitted on training rows only.
///
/// It travels inside the model artifact so that prediction applies exactly the training
/// transformation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Standardizer {
    /// Feature names, one per column.
    pub feature_names: Vec<String>,
    /// Column means on the training rows.
    pub mean: Vec<f64>,
    /// Column standard deviations (population, n in the denominator) on the training rows.
    pub std: Vec<f64>,
}

impl Standardizer {
    /// Fits means and standard deviations of every column of `x`.
    ///
    /// A column whose spread is zero (or below 1e-12 of its magnitude) gives
    /// [`ModelError::ConstantFeature`] naming it.
    pub fn fit(x: ArrayView2<f64>, feature_names: &[String]) -> Result<Self, ModelError> {
        check_matrix(x, feature_names)?;
        if x.nrows() < 2 {
            return Err(ModelError::TooFewRows {
                got: x.nrows(),
                need: 2,
                why: "standardization needs a spread".into(),
            });
        }
        let n = x.nrows() as f64;
        let mut mean = Vec::with_capacity(x.ncols());
        let mut std = Vec::with_capacity(x.ncols());
        for (c, col) in x.axis_iter(Axis(1)).enumerate() {
            let m = col.iter().sum::<f64>() / n;
            let var = col.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n;
            let s = var.sqrt();
            if s.is_nan() || s <= 1e-12 * m.abs().max(f64::MIN_POSITIVE) {
                return Err(ModelError::ConstantFeature {
                    feature: feature_names[c].clone(),
                    value: col[0],
                    rows: x.nrows(),
                });
            }
            mean.push(m);
            std.push(s);
        }
        Ok(Self {
            feature_names: feature_names.to_vec(),
            mean,
            std,
        })
    }

    /// Applies the scaling to a matrix with the same columns.
    pub fn transform(&self, x: ArrayView2<f64>) -> Array2<f64> {
        let mut out = x.to_owned();
        for (c, mut col) in out.axis_iter_mut(Axis(1)).enumerate() {
            let (m, s) = (self.mean[c], self.std[c]);
            col.mapv_inplace(|v| (v - m) / s);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn standardizes_to_zero_mean_unit_std() {
        let x = array![[1.0, 10.0], [2.0, 20.0], [3.0, 60.0]];
        let names = vec!["a".to_string(), "b".to_string()];
        let s = Standardizer::fit(x.view(), &names).unwrap();
        let z = s.transform(x.view());
        for col in z.axis_iter(Axis(1)) {
            assert!(col.sum().abs() < 1e-12);
            assert!((col.mapv(|v| v * v).sum() / 3.0 - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn constant_feature_is_named() {
        let x = array![[1.0, 5.0], [2.0, 5.0], [3.0, 5.0]];
        let names = vec!["T".to_string(), "I".to_string()];
        let e = Standardizer::fit(x.view(), &names).unwrap_err();
        assert!(
            matches!(&e, ModelError::ConstantFeature { feature, .. } if feature == "I"),
            "{e}"
        );
        assert!(e.to_string().contains("'I'"));
    }
}
