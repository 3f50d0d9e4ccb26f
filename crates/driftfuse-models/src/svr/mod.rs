//! `svr`: epsilon-SVR with the Gaussian kernel `K = exp(-gamma |x - x'|^2)` (the paper's Eq. 6).
//!
//! Features are standardized on the training rows (the [`Standardizer`] travels in the model),
//! so `gamma` acts on standardized units; the target is used as given, so `epsilon` is in
//! target units (deg/h). Two solvers behind one strategy ([`SolverChoice`]): linfa-svm, or this
//! crate's own SMO (libsvm's algorithm). Both solve the same dual; the fitted model stores the
//! support vectors, dual coefficients and bias, and predicts with its own kernel evaluation, so
//! a model predicts the same whichever solver produced it, and bit-identically after loading.

pub mod kexp;
pub(crate) mod smo;

use linfa::prelude::*;
use linfa_svm::Svm;
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::standardize::{check_predict_input, check_training_input, Standardizer};
use crate::ModelError;

/// From this many training rows on, `solver = "auto"` uses the own SMO; below, linfa-svm.
///
/// Measured (`bench_models --sizes 50,100,200,400 --linfa-max 400`, 2 cores, d = 5, C = 10,
/// epsilon = 0.01, gamma = 0.2, tol = 1e-3): the own SMO was faster at every size (n = 100:
/// 1 ms vs 12 ms; n = 400: 42 ms vs 195 ms), both under 1 ms at n = 50 with identical RMSE.
/// So `auto` keeps linfa, the maintained reference, only for tiny fits where the choice costs
/// nothing.
pub const AUTO_SMO_MIN_ROWS: usize = 64;

/// Which SMO implementation fits the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum SolverChoice {
    /// linfa-svm 0.8 (no shrinking: it panics in 0.8.1).
    Linfa,
    /// This crate's SMO (WSS2, shrinking, LRU kernel cache).
    Smo,
    /// linfa below [`AUTO_SMO_MIN_ROWS`] rows, SMO from there on.
    #[default]
    Auto,
}

/// The solver that actually ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum SolverUsed {
    /// linfa-svm.
    Linfa,
    /// Own SMO.
    Smo,
}

/// Fixed SVR hyperparameters and solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SvrParams {
    /// Box constraint C (> 0), in target units per unit of dual weight.
    pub c: f64,
    /// Width of the epsilon-insensitive tube, in target units (>= 0).
    pub epsilon: f64,
    /// Kernel width gamma (> 0), on standardized features.
    pub gamma: f64,
    /// Stopping tolerance on the maximal KKT violation (libsvm's `-e`).
    #[serde(default = "default_tol")]
    pub tol: f64,
    /// Solver choice.
    #[serde(default)]
    pub solver: SolverChoice,
    /// Kernel cache budget of the own SMO, MiB.
    #[serde(default = "default_cache_mib")]
    pub cache_mib: usize,
    /// Shrinking heuristic in the own SMO (linfa always runs without).
    #[serde(default = "default_true")]
    pub shrinking: bool,
}

fn default_tol() -> f64 {
    1e-3
}
fn default_cache_mib() -> usize {
    256
}
fn default_true() -> bool {
    true
}

impl SvrParams {
    /// Parameters with the defaults for tol (1e-3), solver (auto), cache (256 MiB), shrinking.
    pub fn new(c: f64, epsilon: f64, gamma: f64) -> Self {
        Self {
            c,
            epsilon,
            gamma,
            tol: default_tol(),
            solver: SolverChoice::Auto,
            cache_mib: default_cache_mib(),
            shrinking: true,
        }
    }

    /// Checks the ranges and returns the parameters as the type fitting takes (linfa's
    /// `ParamGuard` pattern: unchecked parameters cannot be fitted with).
    ///
    /// # Errors
    /// [`ModelError::InvalidParam`] naming the parameter, its value and the allowed range.
    pub fn check(self) -> Result<CheckedSvrParams, ModelError> {
        self.check_ref()?;
        Ok(CheckedSvrParams(self))
    }

    /// The range checks of [`check`](Self::check), without taking the parameters.
    ///
    /// # Errors
    /// As [`check`](Self::check).
    pub fn check_ref(&self) -> Result<(), ModelError> {
        let bad = |name: &str, v: f64, why: &str| ModelError::InvalidParam {
            name: name.into(),
            value: v.to_string(),
            why: why.into(),
        };
        if !(self.c > 0.0 && self.c.is_finite()) {
            return Err(bad("c", self.c, "must be finite and > 0"));
        }
        if !(self.epsilon >= 0.0 && self.epsilon.is_finite()) {
            return Err(bad("epsilon", self.epsilon, "must be finite and >= 0"));
        }
        if !(self.gamma > 0.0 && self.gamma.is_finite()) {
            return Err(bad("gamma", self.gamma, "must be finite and > 0"));
        }
        if !(self.tol > 0.0 && self.tol.is_finite()) {
            return Err(bad("tol", self.tol, "must be finite and > 0"));
        }
        Ok(())
    }

    /// Checks the parameters, then fits on raw (unstandardized) features.
    ///
    /// # Errors
    /// Bad parameters ([`check`](Self::check)), too few rows, non-finite or constant features.
    pub fn fit(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
    ) -> Result<SvrModel, ModelError> {
        self.clone().check()?.fit(x, feature_names, y)
    }
}

/// SVR parameters whose ranges [`SvrParams::check`] has checked: the only ones that fit.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedSvrParams(SvrParams);

impl CheckedSvrParams {
    /// The parameters.
    pub fn get(&self) -> &SvrParams {
        &self.0
    }

    /// Fits on raw (unstandardized) features.
    ///
    /// # Errors
    /// Too few rows, non-finite or constant features.
    pub fn fit(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
    ) -> Result<SvrModel, ModelError> {
        check_training_input(x, feature_names, y, 3, "SVR needs at least 3 rows")?;
        let standardizer = Standardizer::fit(x, feature_names)?;
        let z = standardizer.transform(x);
        self.fit_standardized(z.view(), y, standardizer, true)
    }

    /// Fits on already standardized features (the search standardizes per fold). Every fit
    /// path ends here (fixed parameters, data-driven defaults, search candidates), and the type
    /// says the parameters were checked: a bad C, gamma, epsilon or tol is an error naming it,
    /// never a model fitted on garbage that its own artifact check would then refuse.
    pub(crate) fn fit_standardized(
        &self,
        z: ArrayView2<f64>,
        y: ArrayView1<f64>,
        standardizer: Standardizer,
        parallel_rows: bool,
    ) -> Result<SvrModel, ModelError> {
        let p = &self.0;
        let n = z.nrows();
        let used = match p.solver {
            SolverChoice::Linfa => SolverUsed::Linfa,
            SolverChoice::Smo => SolverUsed::Smo,
            SolverChoice::Auto if n < AUTO_SMO_MIN_ROWS => SolverUsed::Linfa,
            SolverChoice::Auto => SolverUsed::Smo,
        };
        let (coef, bias, iterations, converged) = match used {
            SolverUsed::Linfa => {
                let ds = Dataset::new(z.to_owned(), y.to_owned());
                let svm = Svm::<f64, f64>::params()
                    .c_svr(p.c, Some(p.epsilon))
                    .gaussian_kernel(1.0 / p.gamma)
                    .eps(p.tol)
                    .fit(&ds)
                    .map_err(|e| ModelError::Linfa(e.to_string()))?;
                // linfa-svm 0.8 keeps its exit reason and iteration count private; its Display
                // form is the only public report of them ("Exited after N iterations ..." or
                // "Reached maximal iterations N ...").
                let summary = svm.to_string();
                let converged = !summary.starts_with("Reached maximal iterations");
                let iterations = summary
                    .split_whitespace()
                    .find_map(|w| w.parse::<usize>().ok());
                (svm.alpha.clone(), -svm.rho, iterations, converged)
            }
            SolverUsed::Smo => {
                let zc = z.as_standard_layout();
                let flat = zc.as_slice().unwrap_or(&[]);
                let settings = smo::SmoSettings {
                    c: p.c,
                    epsilon: p.epsilon,
                    gamma: p.gamma,
                    tol: p.tol,
                    cache_bytes: p.cache_mib.saturating_mul(1 << 20),
                    shrinking: p.shrinking,
                    parallel_rows,
                    max_iter: 10_000_000usize.max(100 * 2 * n),
                };
                let yv = y.to_vec();
                let sol = smo::solve(flat, z.ncols(), &yv, &settings);
                (
                    sol.coef,
                    sol.bias,
                    Some(sol.iterations),
                    !sol.reached_max_iter,
                )
            }
        };
        let keep: Vec<usize> = (0..n).filter(|&i| coef[i] != 0.0).collect();
        let support_vectors: Vec<Vec<f64>> = keep.iter().map(|&i| z.row(i).to_vec()).collect();
        let dual_coef: Vec<f64> = keep.iter().map(|&i| coef[i]).collect();
        let mut model = SvrModel {
            feature_names: standardizer.feature_names.clone(),
            standardizer,
            params: p.clone(),
            solver_used: used,
            support_vectors,
            dual_coef,
            bias,
            fit: SvrFitInfo {
                n_rows: n,
                n_support: keep.len(),
                iterations,
                converged,
                rmse_train: 0.0,
            },
            search: None,
        };
        let pred = model.predict_standardized(z);
        let rmse = (pred
            .iter()
            .zip(y)
            .map(|(p, t)| (p - t) * (p - t))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        model.fit.rmse_train = rmse;
        Ok(model)
    }
}

/// What a fit produced, beside the model itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SvrFitInfo {
    /// Training rows.
    pub n_rows: usize,
    /// Support vectors (non-zero dual coefficients).
    pub n_support: usize,
    /// Solver iterations (for linfa, read from its summary line).
    pub iterations: Option<usize>,
    /// False when the iteration limit stopped the solver.
    pub converged: bool,
    /// Root-mean-square training residual.
    pub rmse_train: f64,
}

/// A fitted epsilon-SVR: `f(x) = sum_i dual_coef_i K(z(x), sv_i) + bias`, `z` standardized.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SvrModelFields")]
pub struct SvrModel {
    /// Feature names, in column order.
    pub(crate) feature_names: Vec<String>,
    /// Training standardization.
    pub(crate) standardizer: Standardizer,
    /// Hyperparameters and solver settings it was fitted with.
    pub(crate) params: SvrParams,
    /// Solver that ran.
    pub(crate) solver_used: SolverUsed,
    /// Support vectors, standardized, one per row.
    pub(crate) support_vectors: Vec<Vec<f64>>,
    /// Dual coefficients `a+ - a-`, one per support vector.
    pub(crate) dual_coef: Vec<f64>,
    /// Bias (`-rho`).
    pub(crate) bias: f64,
    /// Fit statistics.
    pub(crate) fit: SvrFitInfo,
    /// Hyperparameter search that chose `params`, if one ran.
    #[serde(default)]
    pub(crate) search: Option<crate::search::SearchReport>,
}

/// A fitted SVR as `model.json` holds it, before the checks that make prediction safe.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SvrModelFields {
    /// Feature names, in column order.
    feature_names: Vec<String>,
    /// Training standardization.
    standardizer: Standardizer,
    /// Hyperparameters and solver settings it was fitted with.
    params: SvrParams,
    /// Solver that ran.
    solver_used: SolverUsed,
    /// Support vectors, standardized, one per row.
    support_vectors: Vec<Vec<f64>>,
    /// Dual coefficients `a+ - a-`, one per support vector.
    dual_coef: Vec<f64>,
    /// Bias (`-rho`).
    bias: f64,
    /// Fit statistics.
    fit: SvrFitInfo,
    /// Hyperparameter search that chose `params`, if one ran.
    #[serde(default)]
    search: Option<crate::search::SearchReport>,
}

/// Read access: the fields are private so that every `SvrModel` is one that fitting or a checked
/// load made.
impl SvrModel {
    /// Feature names, in column order.
    pub fn feature_names(&self) -> &[String] {
        &self.feature_names
    }
    /// The training standardization.
    pub fn standardizer(&self) -> &Standardizer {
        &self.standardizer
    }
    /// Hyperparameters and solver settings it was fitted with.
    pub fn params(&self) -> &SvrParams {
        &self.params
    }
    /// The solver that ran.
    pub fn solver_used(&self) -> SolverUsed {
        self.solver_used
    }
    /// Support vectors, standardized, one per row.
    pub fn support_vectors(&self) -> &[Vec<f64>] {
        &self.support_vectors
    }
    /// Dual coefficients `a+ - a-`, one per support vector.
    pub fn dual_coef(&self) -> &[f64] {
        &self.dual_coef
    }
    /// Bias (`-rho`).
    pub fn bias(&self) -> f64 {
        self.bias
    }
    /// Fit statistics.
    pub fn fit_info(&self) -> &SvrFitInfo {
        &self.fit
    }
    /// The hyperparameter search that chose `params`, if one ran.
    pub fn search(&self) -> Option<&crate::search::SearchReport> {
        self.search.as_ref()
    }
}

impl TryFrom<SvrModelFields> for SvrModel {
    type Error = ModelError;
    fn try_from(f: SvrModelFields) -> Result<Self, ModelError> {
        let m = SvrModel {
            feature_names: f.feature_names,
            standardizer: f.standardizer,
            params: f.params,
            solver_used: f.solver_used,
            support_vectors: f.support_vectors,
            dual_coef: f.dual_coef,
            bias: f.bias,
            fit: f.fit,
            search: f.search,
        };
        m.check()?;
        Ok(m)
    }
}

impl SvrModel {
    /// The consistency a loaded artifact must have for prediction to be safe (what fitting
    /// guarantees by construction): the standardizer covers the features with positive finite
    /// spreads, one dual coefficient per support vector, every vector of the feature count,
    /// valid hyperparameters, a search table that holds its chosen row.
    pub(crate) fn check(&self) -> Result<(), ModelError> {
        let bad = |what: String| Err(ModelError::Artifact(format!("inconsistent model: {what}")));
        let d = self.feature_names.len();
        let st = &self.standardizer;
        if st.feature_names != self.feature_names || st.mean.len() != d || st.std.len() != d {
            return bad(format!("standardizer does not cover the {d} features"));
        }
        if st.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return bad("standardizer std must be finite and > 0".into());
        }
        if self.dual_coef.len() != self.support_vectors.len() {
            return bad(format!(
                "{} dual coefficients for {} support vectors",
                self.dual_coef.len(),
                self.support_vectors.len()
            ));
        }
        if let Some(k) = self.support_vectors.iter().position(|v| v.len() != d) {
            return bad(format!(
                "support vector {k} has {} values, expected {d}",
                self.support_vectors[k].len()
            ));
        }
        self.params.check_ref()?;
        if let Some(r) = &self.search {
            if r.chosen >= r.table.len() {
                return bad(format!(
                    "search.chosen = {} but the table has {} rows",
                    r.chosen,
                    r.table.len()
                ));
            }
        }
        Ok(())
    }

    /// Predicts for raw feature rows.
    pub fn predict(&self, x: ArrayView2<f64>) -> Result<Array1<f64>, ModelError> {
        check_predict_input(x, &self.feature_names, None)?;
        let z = self.standardizer.transform(x);
        Ok(self.predict_standardized(z.view()))
    }

    pub(crate) fn predict_standardized(&self, z: ArrayView2<f64>) -> Array1<f64> {
        let g = self.params.gamma;
        let nsv = self.support_vectors.len();
        // Support vectors by coordinate, so that each coordinate's pass over them vectorizes.
        let svt: Vec<f64> = (0..self.feature_names.len())
            .flat_map(|k| self.support_vectors.iter().map(move |sv| sv[k]))
            .collect();
        let rows: Vec<ArrayView1<f64>> = z.axis_iter(Axis(0)).collect();
        let avx2 = crate::simd::has_avx2();
        let d = self.feature_names.len();
        let mut out = vec![0.0f64; rows.len()];
        // Rows in blocks of SUM_ROWS: each row's sum still runs in support-vector order (the
        // exports' bits), but the block's sums are independent chains, so they overlap instead
        // of each waiting on its own last addition.
        out.par_chunks_mut(SUM_ROWS)
            .zip(rows.par_chunks(SUM_ROWS))
            .with_min_len(16)
            .for_each_init(
                || {
                    (
                        vec![0.0f64; SUM_ROWS * nsv],
                        Vec::with_capacity(SUM_ROWS * d),
                    )
                },
                |(buf, zr), (o, block)| {
                    if block.len() == SUM_ROWS {
                        zr.clear();
                        for r in block {
                            zr.extend(r.iter().copied());
                        }
                        let s = kernel_sums(avx2, zr, &svt, &self.dual_coef, -g, buf);
                        for (o, s) in o.iter_mut().zip(s) {
                            *o = s + self.bias;
                        }
                    } else {
                        for (o, r) in o.iter_mut().zip(block) {
                            zr.clear();
                            zr.extend(r.iter().copied());
                            *o = kernel_sum(avx2, zr, &svt, &self.dual_coef, -g, buf) + self.bias;
                        }
                    }
                },
            );
        Array1::from(out)
    }
}

/// `buf[i] = exp(neg_gamma |z - p_i|^2)` for the points `p_i` of `pt` (their coordinates,
/// coordinate-major, `buf.len()` points), each `|z - p_i|^2` summed coordinate by coordinate:
/// one row of kernel values, as prediction and the search's validation compute them.
#[inline(always)]
fn kernel_row_impl(z: &[f64], pt: &[f64], neg_gamma: f64, buf: &mut [f64]) {
    let n = buf.len();
    buf.fill(0.0);
    for (k, &zk) in z.iter().enumerate() {
        for (d2, &c) in buf.iter_mut().zip(&pt[k * n..(k + 1) * n]) {
            let t = zk - c;
            *d2 += t * t;
        }
    }
    for d2 in buf.iter_mut() {
        *d2 = kexp::kernel_exp(neg_gamma * *d2);
    }
}

crate::simd::dispatch!(pub(crate) kernel_row, kernel_row_avx2, kernel_row_impl,
    (z: &[f64], pt: &[f64], neg_gamma: f64, buf: &mut [f64]) -> ());

/// `sum_i dual_i exp(neg_gamma |z - sv_i|^2)` over the support vectors (`svt`: their
/// coordinates, coordinate-major): [`kernel_row`]'s values summed in support-vector order,
/// what the C and Rust exports compute, bit for bit.
#[inline(always)]
fn kernel_sum_impl(z: &[f64], svt: &[f64], dual: &[f64], neg_gamma: f64, buf: &mut [f64]) -> f64 {
    let buf = &mut buf[..dual.len()];
    kernel_row_impl(z, svt, neg_gamma, buf);
    let mut s = 0.0;
    for (a, &k) in dual.iter().zip(buf.iter()) {
        s += a * k;
    }
    s
}

crate::simd::dispatch!(kernel_sum, kernel_sum_avx2, kernel_sum_impl,
    (z: &[f64], svt: &[f64], dual: &[f64], neg_gamma: f64, buf: &mut [f64]) -> f64);

/// Rows whose kernel sums [`kernel_sums`] computes together.
const SUM_ROWS: usize = 4;
// `kernel_sums_impl` writes its four chains out by hand.
const _: () = assert!(SUM_ROWS == 4, "kernel_sums_impl sums exactly four rows");

/// [`kernel_sum_impl`] of [`SUM_ROWS`] rows at once (`z`: the rows one after another): each
/// row's kernel values summed in support-vector order, so every sum has the bits of
/// [`kernel_sum`]'s; the rows' additions are independent, so they run side by side.
#[inline(always)]
fn kernel_sums_impl(
    z: &[f64],
    svt: &[f64],
    dual: &[f64],
    neg_gamma: f64,
    buf: &mut [f64],
) -> [f64; SUM_ROWS] {
    let n = dual.len();
    let d = z.len() / SUM_ROWS;
    let buf = &mut buf[..SUM_ROWS * n];
    for r in 0..SUM_ROWS {
        kernel_row_impl(
            &z[r * d..(r + 1) * d],
            svt,
            neg_gamma,
            &mut buf[r * n..(r + 1) * n],
        );
    }
    let (b0, rest) = buf.split_at(n);
    let (b1, rest) = rest.split_at(n);
    let (b2, b3) = rest.split_at(n);
    let mut s = [0.0; SUM_ROWS];
    for j in 0..n {
        let a = dual[j];
        s[0] += a * b0[j];
        s[1] += a * b1[j];
        s[2] += a * b2[j];
        s[3] += a * b3[j];
    }
    s
}

crate::simd::dispatch!(kernel_sums, kernel_sums_avx2, kernel_sums_impl,
    (z: &[f64], svt: &[f64], dual: &[f64], neg_gamma: f64, buf: &mut [f64]) -> [f64; SUM_ROWS]);

/// Support vectors as a matrix (rows = vectors), for inspection.
pub fn support_matrix(model: &SvrModel) -> Array2<f64> {
    let d = model.feature_names.len();
    let mut m = Array2::zeros((model.support_vectors.len(), d));
    for (mut row, sv) in m.axis_iter_mut(Axis(0)).zip(&model.support_vectors) {
        row.assign(&ArrayView1::from(sv.as_slice()));
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_sums_have_the_bits_of_one_row_sums_on_both_code_paths() {
        // 37 support vectors in 3 coordinates, coefficients of both signs, 4 rows.
        let (nsv, d) = (37usize, 3usize);
        let unit = |i: usize| ((i * 7919 + 13) % 1000) as f64 / 1000.0 - 0.5;
        let svt: Vec<f64> = (0..nsv * d).map(|i| 3.0 * unit(i)).collect();
        let dual: Vec<f64> = (0..nsv).map(|i| unit(i + 500) * 4.0).collect();
        let z: Vec<f64> = (0..SUM_ROWS * d).map(|i| 2.0 * unit(i + 900)).collect();
        let mut buf = vec![0.0; SUM_ROWS * nsv];
        for avx2 in [false, crate::simd::has_avx2()] {
            let block = kernel_sums(avx2, &z, &svt, &dual, -0.8, &mut buf);
            for (r, s) in block.iter().enumerate() {
                let one = kernel_sum(false, &z[r * d..(r + 1) * d], &svt, &dual, -0.8, &mut buf);
                assert_eq!(s.to_bits(), one.to_bits(), "row {r}, avx2 {avx2}");
            }
        }
    }
}
