//! driftfuse-models: from a feature matrix and a bias target to a fitted, serializable model.
//!
//! # What this crate does
//! It fits and applies the model strategies of the pipeline's "models" stage: `poly_ls`
//! (least squares over named polynomial terms, the paper's Eq. 1–3) and `svr` (epsilon-SVR with
//! a Gaussian kernel, Eq. 6), with hyperparameter search by blocked time-series
//! cross-validation. Input is an `ndarray::Array2<f64>` (rows = samples in time order, columns =
//! features) with its feature names and the target (bias, deg/h); optional row timestamps
//! (`t_ns`) let the CV guard be a time span.
//!
//! The paper's models are term lists: Eq. 1 `B = a0 + a1 T + a2 T^2 + a3 dT/dt + a4 ΔT` is
//! `poly_ls` with terms `["1", "T", "T^2", "dT/dt@W", "grad(a,b)"]`, Eq. 2 is
//! `["1", "I", "dI/dt@W"]`, Eq. 3 `["1", "v", "dv/dt@W"]` (names as the features crate makes
//! them).
//!
//! ```
//! use driftfuse_models::{FittedModel, Model, ModelSpec};
//!
//! let spec: ModelSpec = serde_json::from_str(r#"{"kind": "poly_ls", "terms": ["1", "T", "T^2"]}"#)?;
//! let x = ndarray::Array2::from_shape_fn((50, 1), |(i, _)| 20.0 + i as f64);
//! let y = x.column(0).mapv(|t| 0.1 + 0.01 * t + 1e-4 * t * t);
//! let names = vec!["T".to_string()];
//! let fitted = spec.fit(x.view(), &names, y.view())?;
//! let back = FittedModel::from_json(&fitted.to_json()?)?;
//! assert_eq!(back.predict(x.view())?, fitted.predict(x.view())?);
//! assert_eq!(back.describe().kind, "poly_ls");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Central types
//! - [`ModelSpec`] (what the pipeline TOML says: `kind = "poly_ls" | "svr"` plus parameters;
//!   serde with `deny_unknown_fields`) implements [`Model`]. Fitting returns a [`FittedModel`].
//! - [`FittedModel`] is an immutable value: [`FittedModel::predict`], [`FittedModel::describe`],
//!   and it serializes into a versioned [`Artifact`] (JSON). Parameters and fitted models are
//!   different types (as in linfa): nothing is half fitted and a fitted model has no setters.
//!
//! # Key design decisions
//! - **Fitted models are a closed, serde-tagged enum**, not `Box<dyn>`: the artifact must be
//!   loadable without a registry, and a tagged enum gives `kind` in the JSON for free.
//!   A new strategy adds a spec variant and a fitted variant.
//! - **Bit-identical reload**: artifacts hold every number the prediction uses (standardizer,
//!   support vectors, coefficients) as f64; serde_json writes the shortest round-tripping
//!   representation and, with its `float_roundtrip` feature (enabled here), parses it back
//!   exactly. Prediction is one deterministic code path for fresh and loaded models.
//! - **Two SVR solvers, one model**: linfa-svm 0.8 and this crate's own SMO (libsvm's method,
//!   about 20× faster per iteration than linfa-svm here) solve the same dual; the fitted
//!   model stores support vectors and dual coefficients and predicts with its own kernel code,
//!   so what is saved does not depend on the solver; the artifact records which solver ran.
//! - **Standardization** (SVR) is fitted on training rows only (per fold inside the search) and
//!   travels in the artifact. `poly_ls` keeps physical units, so its coefficients read like the
//!   paper's.
//! - **Determinism**: no global RNG; the random search is seeded (splitmix64), the parallel
//!   search collects results in candidate order, so results do not depend on the thread count.
//!
//! # Extension: weighted fusion (next issue)
//! Fusion is a model whose members are models, so fusions nest:
//! ```text
//! ModelSpec::Fusion { members: Vec<ModelSpec>, rule: WeightRuleSpec }
//! FittedModel::Fusion { members: Vec<FittedModel>, weights: Vec<f64>, rule: WeightRuleSpec }
//!
//! /// Pluggable weight rule: member predictions (rows = samples, cols = members) and the
//! /// target in, one weight per member out.
//! pub trait WeightRule {
//!     fn weights(&self, member_predictions: ArrayView2<f64>, target: ArrayView1<f64>)
//!         -> Result<Vec<f64>, ModelError>;
//! }
//! ```
//! Fitting a fusion fits each member through [`Model::fit_timed`] (on the same rows, or with
//! out-of-fold predictions from [`blocked_folds`] so the weights are not fitted on
//! in-sample predictions), stacks member predictions, and asks the rule for weights;
//! `predict` is the weighted sum of member predictions.
#![deny(missing_docs)]

mod check;
mod cv;
mod error;
mod fusion;
mod linalg;
mod poly_ls;
mod search;
mod simd;
mod standardize;
mod svr;

use std::collections::BTreeMap;

use ndarray::{Array1, ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

// The one list of what this crate offers: its modules are private, so each item has one path.
pub use check::{check_fusion, SpecError, SpecKey, MAX_FOLDS};
pub use cv::{blocked_folds, CvSpec, Fold};
pub use error::ModelError;
/// The extrapolation gate of a fusion's weights: its setting, the arithmetic that predict,
/// the out-of-fold score and export share, and the choice of its scale.
pub use fusion::gate;
pub use fusion::{
    auto::{linear_stacker, select_rule, RuleScore, RuleSelection, AUTO_CANDIDATES},
    fuse, out_of_fold, pearson, union_features, BestSingleRule, CorrelationRule, EqualRule,
    FusedMember, FusionMemberSpec, FusionModel, FusionSpec, InverseVarianceRule, SimplexLsRule,
    WeightRule, WeightRuleSpec, SIMPLEX_MAX_MEMBERS,
};
pub use poly_ls::{
    parse_term, Factor, FittedTerm, PolyLsMetrics, PolyLsModel, PolyLsParams, MAX_POWER,
    RANK_TOLERANCE,
};
pub use search::{
    candidates, data_driven_defaults, rung_folds, Candidate, CvRow, FoldSummary, Pruning,
    SearchMethod, SearchReport, SearchSpec, SvrDefaults, MAX_EDGE_STEPS, PRUNE_MIN_CANDIDATES,
    RUNG_BUDGET_FACTOR, RUNG_BUDGET_MIN_PER_ROW,
};
pub use standardize::Standardizer;
/// The Gaussian kernel's exponential, shared by fitting, prediction and the exports.
pub use svr::kexp;
pub use svr::{
    support_matrix, CheckedSvrParams, SolverChoice, SolverUsed, SvrFitInfo, SvrModel, SvrParams,
    AUTO_SMO_MIN_ROWS,
};

/// Artifact format version written by this build.
pub const ARTIFACT_FORMAT_VERSION: u32 = 1;

/// Told how a fit progresses, for a progress display. Called from the search's worker
/// threads, so it must be cheap and `Sync`.
pub trait FitObserver: Sync {
    /// `done` of `total` (candidate, fold) solves of the running search; `total` grows when a
    /// default grid grows past its edge.
    fn search_progress(&self, done: usize, total: usize);
}

/// A [`FitObserver`] that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl FitObserver for NoObserver {
    fn search_progress(&self, _done: usize, _total: usize) {}
}

/// A model specification that can be fitted.
pub trait Model {
    /// Fits on `x` (rows = samples in time order) with named columns and target `y`;
    /// `t_ns` are the row timestamps, used by a time guard in cross-validation.
    fn fit_timed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
    ) -> Result<FittedModel, ModelError>;

    /// Fits without row timestamps.
    fn fit(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
    ) -> Result<FittedModel, ModelError> {
        self.fit_timed(x, feature_names, y, None)
    }

    /// [`Model::fit_timed`], telling `observer` how a search progresses (models without a
    /// search ignore it).
    fn fit_observed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
        observer: &dyn FitObserver,
    ) -> Result<FittedModel, ModelError> {
        let _ = observer;
        self.fit_timed(x, feature_names, y, t_ns)
    }
}

/// SVR specification: fixed hyperparameters, data-driven defaults for those left out, or a
/// search.
///
/// The defaults ([`SvrDefaults`]) are scale heuristics computed on all rows given
/// (features standardized on them); inside the search every fold refits its own standardizer
/// on its training rows, and the chosen candidate is refitted on all rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct SvrSpec {
    /// C; omitted: data-driven default.
    #[serde(default)]
    pub c: Option<f64>,
    /// epsilon (target units); omitted: data-driven default.
    #[serde(default)]
    pub epsilon: Option<f64>,
    /// gamma (standardized features); omitted: data-driven default.
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Solver stopping tolerance (default 1e-3).
    #[serde(default)]
    pub tol: Option<f64>,
    /// Solver (default auto).
    #[serde(default)]
    pub solver: SolverChoice,
    /// Own SMO kernel cache, MiB (default 256).
    #[serde(default)]
    pub cache_mib: Option<usize>,
    /// Hyperparameter search; when present, `c`, `gamma`, `epsilon` must be left out.
    #[serde(default)]
    pub search: Option<SearchSpec>,
}

impl Model for SvrSpec {
    fn fit_timed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
    ) -> Result<FittedModel, ModelError> {
        self.fit_observed(x, feature_names, y, t_ns, &NoObserver)
    }

    fn fit_observed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
        observer: &dyn FitObserver,
    ) -> Result<FittedModel, ModelError> {
        standardize::check_training_input(x, feature_names, y, 3, "SVR needs at least 3 rows")?;
        let st = Standardizer::fit(x, feature_names)?;
        let z = st.transform(x);
        let defaults = search::data_driven_defaults(z.view(), y);
        let mut base = SvrParams::new(
            self.c.unwrap_or(defaults.c),
            self.epsilon.unwrap_or(defaults.epsilon),
            self.gamma.unwrap_or(defaults.gamma),
        );
        if let Some(tol) = self.tol {
            base.tol = tol;
        }
        if let Some(mib) = self.cache_mib {
            base.cache_mib = mib;
        }
        base.solver = self.solver;
        let Some(spec) = &self.search else {
            return Ok(FittedModel::Svr(base.check()?.fit_standardized(
                z.view(),
                y,
                st,
                true,
            )?));
        };
        if self.c.is_some() || self.gamma.is_some() || self.epsilon.is_some() {
            return Err(ModelError::InvalidParam {
                name: "svr.search".into(),
                value: "given with fixed c/gamma/epsilon".into(),
                why: "put the values into search.c / search.gamma / search.epsilon instead".into(),
            });
        }
        let report =
            search::engine::run_search(&base, spec, x, feature_names, y, t_ns, defaults, observer)?;
        let chosen = report.table[report.chosen].candidate;
        let params = SvrParams {
            c: chosen.c,
            gamma: chosen.gamma,
            epsilon: chosen.epsilon,
            ..base
        }
        .check()?;
        let mut model = params.fit_standardized(z.view(), y, st, true)?;
        model.search = Some(report);
        Ok(FittedModel::Svr(model))
    }
}

impl Model for PolyLsParams {
    fn fit_timed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        _t_ns: Option<&[i64]>,
    ) -> Result<FittedModel, ModelError> {
        Ok(FittedModel::PolyLs(PolyLsParams::fit(
            self,
            x,
            feature_names,
            y,
        )?))
    }
}

/// What the pipeline TOML says about a model: `kind` plus that kind's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
// Built once per pipeline stage; boxing would only make construction noisier.
#[allow(clippy::large_enum_variant)]
#[non_exhaustive]
pub enum ModelSpec {
    /// Least squares over named terms.
    PolyLs(PolyLsParams),
    /// Epsilon-SVR, Gaussian kernel.
    Svr(SvrSpec),
    /// Weighted fusion of member models (see [`FusionSpec`]).
    Fusion(FusionSpec),
}

impl ModelSpec {
    /// Every `kind` a model table may name, in the order of the variants.
    pub const KINDS: [&'static str; 3] = ["poly_ls", "svr", "fusion"];

    /// The `kind` this spec is written with (one of [`ModelSpec::KINDS`]).
    pub fn kind(&self) -> &'static str {
        match self {
            ModelSpec::PolyLs(_) => "poly_ls",
            ModelSpec::Svr(_) => "svr",
            ModelSpec::Fusion(_) => "fusion",
        }
    }
}

impl Model for ModelSpec {
    fn fit_timed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
    ) -> Result<FittedModel, ModelError> {
        match self {
            ModelSpec::PolyLs(p) => p.fit_timed(x, feature_names, y, t_ns),
            ModelSpec::Svr(s) => s.fit_timed(x, feature_names, y, t_ns),
            ModelSpec::Fusion(f) => f.fit_timed(x, feature_names, y, t_ns),
        }
    }

    fn fit_observed(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
        y: ArrayView1<f64>,
        t_ns: Option<&[i64]>,
        observer: &dyn FitObserver,
    ) -> Result<FittedModel, ModelError> {
        match self {
            ModelSpec::Svr(s) => s.fit_observed(x, feature_names, y, t_ns, observer),
            other => other.fit_timed(x, feature_names, y, t_ns),
        }
    }
}

/// A fitted model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
// One value per fitted stage; the variants own their large data on the heap already.
#[allow(clippy::large_enum_variant)]
#[non_exhaustive]
pub enum FittedModel {
    /// Fitted least squares.
    PolyLs(PolyLsModel),
    /// Fitted SVR.
    Svr(SvrModel),
    /// Fitted fusion.
    Fusion(FusionModel),
}

/// A model's self-description: kind, hyperparameters, metrics, solver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Description {
    /// `poly_ls` or `svr`.
    pub kind: String,
    /// Hyperparameters by name (terms for `poly_ls`; C, gamma, epsilon, tol for `svr`).
    pub hyperparameters: BTreeMap<String, serde_json::Value>,
    /// Fit metrics by name (`r2`, `rmse_train`, `condition_number`, `n_support`, ...).
    pub metrics: BTreeMap<String, f64>,
    /// Solver that ran (`householder_qr`, `smo`, `linfa`).
    pub solver: String,
}

impl FittedModel {
    /// Feature names the model expects, in column order.
    pub fn feature_names(&self) -> &[String] {
        match self {
            FittedModel::PolyLs(m) => &m.feature_names,
            FittedModel::Svr(m) => &m.feature_names,
            FittedModel::Fusion(m) => &m.feature_names,
        }
    }

    /// The spec that refits this model's recipe on other rows with the hyperparameters it was
    /// given or chose (an SVR's searched C, γ, ε become fixed): what out-of-fold predictions
    /// and cross-run refits use.
    pub fn refit_spec(&self) -> ModelSpec {
        match self {
            FittedModel::PolyLs(m) => ModelSpec::PolyLs(PolyLsParams {
                terms: m.terms.iter().map(|t| t.term.clone()).collect(),
            }),
            FittedModel::Svr(m) => ModelSpec::Svr(SvrSpec {
                c: Some(m.params.c),
                epsilon: Some(m.params.epsilon),
                gamma: Some(m.params.gamma),
                tol: Some(m.params.tol),
                solver: m.params.solver,
                cache_mib: Some(m.params.cache_mib),
                search: None,
            }),
            FittedModel::Fusion(f) => ModelSpec::Fusion(FusionSpec {
                members: f
                    .members
                    .iter()
                    .map(|m| FusionMemberSpec {
                        name: m.name.clone(),
                        features: m.model.feature_names().to_vec(),
                        model: m.model.refit_spec(),
                    })
                    .collect(),
                rule: f.rule,
                stacker: f.stacker.as_ref().map(|s| Box::new(s.refit_spec())),
                cv: f.cv.clone(),
                gate: f.gate.as_ref().map_or(fusion::gate::GateSetting::Off, |g| {
                    fusion::gate::GateSetting::HalveAt(g.halve_at)
                }),
            }),
        }
    }

    /// Predicts the target for each row of `x` (columns in [`Self::feature_names`] order).
    pub fn predict(&self, x: ArrayView2<f64>) -> Result<Array1<f64>, ModelError> {
        match self {
            FittedModel::PolyLs(m) => m.predict(x),
            FittedModel::Svr(m) => m.predict(x),
            FittedModel::Fusion(m) => m.predict(x),
        }
    }

    /// Like [`Self::predict`], checking that the given column names match the fitted ones.
    pub fn predict_named(
        &self,
        x: ArrayView2<f64>,
        feature_names: &[String],
    ) -> Result<Array1<f64>, ModelError> {
        standardize::check_predict_input(x, self.feature_names(), Some(feature_names))?;
        self.predict(x)
    }

    /// Kind, hyperparameters, metrics and solver.
    pub fn describe(&self) -> Description {
        match self {
            FittedModel::PolyLs(p) => describe_poly_ls(p),
            FittedModel::Svr(s) => describe_svr(s),
            FittedModel::Fusion(f) => describe_fusion(f),
        }
    }

    /// Wraps the model into an artifact of the current format.
    pub fn to_artifact(&self) -> Artifact {
        Artifact {
            format: ARTIFACT_FORMAT.into(),
            format_version: ARTIFACT_FORMAT_VERSION,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            model: self.clone(),
        }
    }

    /// Serializes to the artifact JSON (pretty-printed, deterministic).
    pub fn to_json(&self) -> Result<String, ModelError> {
        serde_json::to_string_pretty(&self.to_artifact())
            .map_err(|e| ModelError::Artifact(e.to_string()))
    }

    /// Loads a model from artifact JSON, checking the format and version.
    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        #[derive(Deserialize)]
        struct Header {
            format: String,
            format_version: u32,
        }
        let head: Header = serde_json::from_str(text)
            .map_err(|e| ModelError::Artifact(format!("not a driftfuse model artifact: {e}")))?;
        if head.format != ARTIFACT_FORMAT {
            return Err(ModelError::Artifact(format!(
                "format is '{}', expected '{ARTIFACT_FORMAT}'",
                head.format
            )));
        }
        if head.format_version != ARTIFACT_FORMAT_VERSION {
            return Err(ModelError::ArtifactVersion {
                found: head.format_version,
                supported: ARTIFACT_FORMAT_VERSION,
            });
        }
        let a: Artifact = serde_json::from_str(text).map_err(|e| {
            ModelError::Artifact(format!("line {}, column {}: {e}", e.line(), e.column()))
        })?;
        // Deserializing checked every model (each kind's `TryFrom` of its stored fields).
        Ok(a.model)
    }
}

/// The `format` string of a model artifact.
pub const ARTIFACT_FORMAT: &str = "driftfuse-model";

/// A versioned model artifact (what `model.json` holds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Artifact {
    /// Always [`ARTIFACT_FORMAT`].
    pub format: String,
    /// [`ARTIFACT_FORMAT_VERSION`] at writing time.
    pub format_version: u32,
    /// Version of driftfuse-models that wrote it.
    pub crate_version: String,
    /// The model, tagged by `kind`.
    pub model: FittedModel,
}

/// [`FittedModel::describe`] of a `poly_ls` model.
fn describe_poly_ls(p: &PolyLsModel) -> Description {
    use serde_json::json;
    let mut h = BTreeMap::new();
    let mut m = BTreeMap::new();
    h.insert(
        "terms".into(),
        json!(p.terms.iter().map(|t| t.term.clone()).collect::<Vec<_>>()),
    );
    m.insert("n_rows".into(), p.metrics.n_rows as f64);
    m.insert("r2".into(), p.metrics.r2);
    m.insert("rmse_train".into(), p.metrics.rmse_train);
    m.insert("sigma".into(), p.metrics.sigma);
    m.insert("condition_number".into(), p.metrics.condition_number);
    Description {
        kind: "poly_ls".into(),
        hyperparameters: h,
        metrics: m,
        solver: p.solver.clone(),
    }
}

/// [`FittedModel::describe`] of an SVR: its hyperparameters, fit, and what its search did
/// (the budget each candidate reached: all folds, or the halving rung's).
fn describe_svr(s: &SvrModel) -> Description {
    use serde_json::json;
    let mut h = BTreeMap::new();
    let mut m = BTreeMap::new();
    h.insert("c".into(), json!(s.params.c));
    h.insert("gamma".into(), json!(s.params.gamma));
    h.insert("epsilon".into(), json!(s.params.epsilon));
    h.insert("tol".into(), json!(s.params.tol));
    h.insert("searched".into(), json!(s.search.is_some()));
    m.insert("n_rows".into(), s.fit.n_rows as f64);
    m.insert("n_support".into(), s.fit.n_support as f64);
    m.insert("rmse_train".into(), s.fit.rmse_train);
    if let Some(it) = s.fit.iterations {
        m.insert("iterations".into(), it as f64);
    }
    if let Some(r) = &s.search {
        m.insert("cv_rmse".into(), r.table[r.chosen].rmse);
        // The budget each candidate reached: all folds, or the halving rung's.
        let k = r.folds.len();
        let full = r.table.iter().filter(|row| row.complete(k)).count();
        m.insert("search.candidates".into(), r.table.len() as f64);
        m.insert("search.candidates_all_folds".into(), full as f64);
        let capped = r.table.iter().filter(|row| !row.capped_folds.is_empty());
        m.insert("search.candidates_capped".into(), capped.count() as f64);
        m.insert(
            "search.solves".into(),
            r.table.iter().map(|row| row.folds_scored(k)).sum::<usize>() as f64,
        );
    }
    let solver = match s.solver_used {
        SolverUsed::Linfa => "linfa",
        SolverUsed::Smo => "smo",
    };
    Description {
        kind: "svr".into(),
        hyperparameters: h,
        metrics: m,
        solver: solver.into(),
    }
}

/// [`FittedModel::describe`] of a fusion: rule, members and their out-of-fold figures.
fn describe_fusion(f: &FusionModel) -> Description {
    use serde_json::json;
    let mut h = BTreeMap::new();
    let mut m = BTreeMap::new();
    h.insert("rule".into(), json!(f.rule.name()));
    h.insert(
        "members".into(),
        json!(f.members.iter().map(|m| m.name.clone()).collect::<Vec<_>>()),
    );
    h.insert("cv_folds".into(), json!(f.cv.folds));
    describe_rule_selection(f, &mut h, &mut m);
    describe_gate_selection(f, &mut h, &mut m);
    m.insert("n_rows".into(), f.oof_rows as f64);
    for mem in &f.members {
        m.insert(format!("weight.{}", mem.name), mem.weight);
        m.insert(format!("oof_correlation.{}", mem.name), mem.oof_correlation);
        m.insert(format!("oof_rmse.{}", mem.name), mem.oof_rmse);
    }
    Description {
        kind: "fusion".into(),
        hyperparameters: h,
        metrics: m,
        solver: "out_of_fold".into(),
    }
}

/// What `rule = "auto"` chose among, into the fusion's description.
fn describe_rule_selection(
    f: &FusionModel,
    h: &mut BTreeMap<String, serde_json::Value>,
    m: &mut BTreeMap<String, f64>,
) {
    use serde_json::json;
    if let Some(sel) = &f.selection {
        h.insert("rule_selected_by".into(), json!("auto"));
        h.insert(
            "rule_candidates".into(),
            json!(sel
                .candidates
                .iter()
                .map(|c| json!({"rule": c.rule.name(), "cv_rmse": c.cv_rmse, "error": c.error}))
                .collect::<Vec<_>>()),
        );
        h.insert(
            "rule_nested_choices".into(),
            json!(sel
                .nested_choices
                .iter()
                .map(|r| r.name())
                .collect::<Vec<_>>()),
        );
        for c in &sel.candidates {
            if let Some(v) = c.cv_rmse {
                m.insert(format!("auto.cv_rmse.{}", c.rule.name()), v);
            }
        }
        if let Some(v) = sel.nested_cv_rmse {
            m.insert("auto.nested_cv_rmse".into(), v);
        }
        m.insert("auto.best_member_oof_rmse".into(), sel.best_member_oof_rmse);
    }
}

/// What `gate = "auto"` (or a fixed gate) was scored at, into the fusion's description.
fn describe_gate_selection(
    f: &FusionModel,
    h: &mut BTreeMap<String, serde_json::Value>,
    m: &mut BTreeMap<String, f64>,
) {
    use serde_json::json;
    if let Some(gs) = &f.gate_selection {
        h.insert("gate".into(), json!(gs.setting));
        h.insert("gate_halve_at".into(), json!(gs.chosen));
        for c in &gs.candidates {
            match c.halve_at {
                Some(hv) => {
                    m.insert(format!("gate.oof_rmse.{hv}"), c.oof_rmse);
                    m.insert(format!("gate.folds_better.{hv}"), c.folds_better as f64);
                    m.insert(
                        format!("gate.clears_one_se.{hv}"),
                        f64::from(u8::from(c.clears_one_se)),
                    );
                }
                None => {
                    m.insert("gate.oof_rmse.fixed".into(), c.oof_rmse);
                }
            }
        }
        m.insert("gate.folds".into(), f.cv.folds as f64);
        m.insert("gate.oof_share_outside".into(), gs.oof_share_outside);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `KINDS`, `kind()` and serde's tag agree: each listed kind reads into the variant that
    /// names it and writes back under the same tag.
    #[test]
    fn kinds_are_the_serde_tags() {
        let rule = WeightRuleSpec::ALL[0].name();
        let minimal = [
            serde_json::json!({ "kind": "poly_ls", "terms": ["1"] }),
            serde_json::json!({ "kind": "svr" }),
            serde_json::json!({ "kind": "fusion", "members": [], "rule": rule }),
        ];
        assert_eq!(minimal.len(), ModelSpec::KINDS.len());
        for (value, kind) in minimal.into_iter().zip(ModelSpec::KINDS) {
            let spec: ModelSpec = serde_json::from_value(value).expect(kind);
            assert_eq!(spec.kind(), kind);
            let back = serde_json::to_value(&spec).expect("serialize");
            assert_eq!(back["kind"], kind);
        }
    }
}
