//! The run report: `report.json`'s types and `report.md`, the paper's Table 1 per protocol.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// `format` of a report.json.
pub const REPORT_FORMAT: &str = "driftfuse-report";
/// Format version of report.json written by this build.
pub const REPORT_FORMAT_VERSION: u32 = 1;

/// Everything `driftfuse run` measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RunReport {
    /// Always [`REPORT_FORMAT`].
    pub format: String,
    /// [`REPORT_FORMAT_VERSION`].
    pub format_version: u32,
    /// Pipeline name.
    pub pipeline: String,
    /// Pipeline description.
    pub description: String,
    /// The metric rows are ranked by (`b`, `rmse`, `rmse_centred`).
    pub rank_by: String,
    /// How B is read and ranked, in words (printed under each table).
    pub method_notes: Vec<String>,
    /// One evaluation per protocol × test segment.
    pub evaluations: Vec<Evaluation>,
    /// Per protocol with several held-out segments: Allan variance pooled over them.
    pub pooled: Vec<Pooled>,
    /// Fitted models per training set: training-set label → model name → summary.
    pub models: BTreeMap<String, BTreeMap<String, ModelSummary>>,
}

/// One protocol applied to one test segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Evaluation {
    /// `in_sample`, `chronological`, `cross_dataset`, `leave_one_dataset_out`.
    pub protocol: String,
    /// Training datasets (segments), as labels.
    pub train: Vec<String>,
    /// The evaluated dataset (segment) label.
    pub dataset: String,
    /// The gyro axis (`[gyro] axes`) this evaluation judges; absent for a one-axis gyro.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<String>,
    /// `train` (in-sample) or `test` (held out).
    pub segment: String,
    /// What the protocol tests, in words (same run, same unit other run, other unit).
    pub tests: String,
    /// Evaluation-grid rows where every model is defined (the rows every row is judged on).
    pub rows_evaluated: usize,
    /// Evaluation grid period, s.
    pub period_s: f64,
    /// Time span of the evaluated rows, s.
    pub duration_s: f64,
    /// The damaged datasets (`damaged = "use_readable"`) it was trained or tested on, each with
    /// what was lost; its rows are flagged `damaged_input`.
    #[serde(default)]
    pub damaged_inputs: Vec<String>,
    /// The rows: raw, oracle, baselines, sub-models, fusions.
    pub rows: Vec<Row>,
}

/// A protocol's held-out segments pooled: per τ the Allan variances averaged with EDF weights
/// (EDFs added), so several runs of a unit resolve B better than any one of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Pooled {
    /// Protocol name.
    pub protocol: String,
    /// The pooled segments.
    pub datasets: Vec<String>,
    /// One row per model (and raw, oracle).
    pub rows: Vec<PooledRow>,
}

/// One pooled row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PooledRow {
    /// Row name.
    pub name: String,
    /// Row kind.
    pub kind: String,
    /// Slope-line B of the pooled curve, deg/h.
    pub b_deg_h: Option<f64>,
    /// Its interval (pooled EDF), deg/h.
    pub b_ci_deg_h: Option<[f64; 2]>,
    /// τ it was read at, s.
    pub b_tau_s: Option<f64>,
    /// EDF of that point.
    pub b_edf: Option<f64>,
    /// Raw B / this B.
    pub b_improvement: Option<f64>,
    /// This B / oracle B.
    pub oracle_ratio: Option<f64>,
    /// Tie-aware rank by B.
    pub rank: Option<usize>,
    /// `b_at_window_edge` where the pooled curve still falls at the window's end.
    pub flags: Vec<String>,
}

/// One row of a Table-1-style table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Row {
    /// `raw`, `oracle`, or the model name.
    pub name: String,
    /// `raw` | `oracle` | `baseline` | `submodel` | `fusion`.
    pub kind: String,
    /// Evaluated dataset (segment).
    pub dataset: String,
    /// Protocol name.
    pub protocol: String,
    /// `train` | `test`.
    pub segment: String,
    /// The B that ranks: the slope-line (flat-bottom) reading, deg/h.
    pub b_deg_h: Option<f64>,
    /// Its confidence interval (the point's χ² interval), deg/h.
    pub b_ci_deg_h: Option<[f64; 2]>,
    /// τ the B was read at, s.
    pub b_tau_s: Option<f64>,
    /// RMSE of the predicted drift against the true drift, deg/h (null without truth).
    pub rmse_dph: Option<f64>,
    /// Its block-bootstrap interval.
    pub rmse_ci_dph: Option<[f64; 2]>,
    /// RMSE with the mean error removed (run-to-run offsets no signal predicts), deg/h.
    pub rmse_centred_dph: Option<f64>,
    /// Its block-bootstrap interval.
    pub rmse_centred_ci_dph: Option<[f64; 2]>,
    /// RMSE of the residual, the measured bias minus the prediction averaged over each
    /// fit-grid period (raw: the bias itself), deg/h: what is left after compensation, with
    /// or without truth.
    #[serde(default)]
    pub residual_rmse_dph: Option<f64>,
    /// Its block-bootstrap interval.
    #[serde(default)]
    pub residual_rmse_ci_dph: Option<[f64; 2]>,
    /// The residual RMSE with the mean removed (a new run's turn-on offset), deg/h.
    #[serde(default)]
    pub residual_rmse_centred_dph: Option<f64>,
    /// Its block-bootstrap interval.
    #[serde(default)]
    pub residual_rmse_centred_ci_dph: Option<[f64; 2]>,
    /// Allan deviation of the row's residual at each τ of the pipeline's `adev_at` (keyed as
    /// written there, e.g. `1h`), deg/h; a τ the curve does not reach is left out.
    #[serde(default)]
    pub adev_at_dph: BTreeMap<String, f64>,
    /// Why this row has no figures: the model failed to fit or predict, or a fusion was
    /// skipped because a member failed. The run is then partial (`driftfuse run` exits 3).
    #[serde(default)]
    pub error: Option<String>,
    /// Raw B / this row's B.
    pub b_improvement: Option<f64>,
    /// This row's B / the oracle's B (same reading).
    pub oracle_ratio: Option<f64>,
    /// Rank by the evaluation's metric: 1 + the number of rows better beyond both intervals
    /// (rows whose intervals overlap share ranks).
    pub rank: Option<usize>,
    /// Fusion weights by member (for a gated fusion, the mean of its per-row weights over the
    /// evaluated rows).
    pub weights: Option<BTreeMap<String, f64>>,
    /// `weights` are the means of a gated fusion's per-row weights, not fixed ones.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub weights_gated: bool,
    /// Flags: `over_fitted` (B below the oracle's), `extrapolating`, `b_at_window_edge`.
    pub flags: Vec<String>,
    /// Per feature: the share of evaluated rows outside the training range (held-out rows).
    pub outside_training_range: BTreeMap<String, f64>,
    /// Both Allan readings in full.
    pub allan: AllanReadings,
}

impl Row {
    /// The row's value of the metric named `rank_by` (report.json's `rank_by`: `b`, `rmse`,
    /// `rmse_centred`, `residual`, `residual_centred`) as the interval ranks compare: its
    /// confidence interval, or the point `[v, v]` without one; `None` where the row has no value
    /// (no truth, a failed model) or the name is unknown.
    pub fn metric_interval(&self, rank_by: &str) -> Option<[f64; 2]> {
        let (v, ci) = match rank_by {
            "b" => (self.b_deg_h, self.b_ci_deg_h),
            "rmse" => (self.rmse_dph, self.rmse_ci_dph),
            "rmse_centred" => (self.rmse_centred_dph, self.rmse_centred_ci_dph),
            "residual" => (self.residual_rmse_dph, self.residual_rmse_ci_dph),
            "residual_centred" => (
                self.residual_rmse_centred_dph,
                self.residual_rmse_centred_ci_dph,
            ),
            _ => (None, None),
        };
        v.map(|v| ci.unwrap_or([v, v]))
    }

    /// The row's value of the metric named `rank_by` (see [`Row::metric_interval`]).
    pub fn metric(&self, rank_by: &str) -> Option<f64> {
        match rank_by {
            "b" => self.b_deg_h,
            "rmse" => self.rmse_dph,
            "rmse_centred" => self.rmse_centred_dph,
            "residual" => self.residual_rmse_dph,
            "residual_centred" => self.residual_rmse_centred_dph,
            _ => None,
        }
    }
}

/// The two Allan readings of a row, and the navigation-filter parameters read from them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct AllanReadings {
    /// IEEE Std 952 weighted fit (Q, N, B, K, R with uncertainties); null when it failed.
    #[schemars(with = "Option<BTreeMap<String, serde_json::Value>>")]
    pub ieee: Option<driftfuse_allan::Coefficients>,
    /// Why the IEEE fit failed, if it did.
    pub ieee_error: Option<String>,
    /// Slope-line readings (B at the flat bottom inside the fit window); null on a row with
    /// an `error`.
    #[schemars(with = "Option<BTreeMap<String, serde_json::Value>>")]
    pub slope: Option<driftfuse_allan::SlopeCoefficients>,
    /// What a navigation filter takes from this row's gyro ([`driftfuse_allan::FilterParams`]:
    /// white noise density rad/s/sqrt(Hz), bias random walk rad/s^2/sqrt(Hz), the bias as a
    /// Gauss-Markov sigma and correlation time, each with its interval and conservative
    /// value); null without an IEEE fit.
    #[serde(default)]
    #[schemars(with = "Option<BTreeMap<String, serde_json::Value>>")]
    pub filter: Option<driftfuse_allan::FilterParams>,
    /// Why there are no filter parameters, if there are none.
    #[serde(default)]
    pub filter_error: Option<String>,
}

/// A fitted model, summarized for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ModelSummary {
    /// Role (`baseline`, `submodel`, `fusion`).
    pub role: String,
    /// Model kind.
    pub kind: String,
    /// Features it reads.
    pub features: Vec<String>,
    /// Hyperparameters (chosen ones for searched models).
    pub hyperparameters: BTreeMap<String, serde_json::Value>,
    /// Fit metrics.
    pub metrics: BTreeMap<String, f64>,
    /// Training rows.
    pub training_rows: usize,
}

/// The JSON Schema of report.json.
pub fn report_schema() -> String {
    let schema = schemars::schema_for!(RunReport);
    let mut s = serde_json::to_string_pretty(&schema).unwrap_or_default();
    s.push('\n');
    s
}

fn f(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => {
            if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) {
                format!("{x:.*e}", digits.saturating_sub(1))
            } else {
                format!("{x:.*}", digits)
            }
        }
        _ => "–".into(),
    }
}

/// Tie-aware ranks from intervals: 1 + the number of entries whose interval lies wholly below
/// this one's, so entries whose intervals overlap share ranks; `None` stays unranked. Used for
/// the rows of a run and the cells of a comparison alike.
pub fn tie_ranks(intervals: &[Option<[f64; 2]>]) -> Vec<Option<usize>> {
    intervals
        .iter()
        .map(|m| {
            m.map(|ci| {
                1 + intervals
                    .iter()
                    .flatten()
                    .filter(|cj| cj[1] < ci[0])
                    .count()
            })
        })
        .collect()
}

/// Three significant digits, `–` for a missing or non-finite value.
pub(crate) fn sig(v: Option<f64>) -> String {
    match v {
        Some(x) if !x.is_finite() => "–".into(),
        Some(x) if x.abs() > 0.0 => {
            let mag = x.abs().log10().floor() as i32;
            let decimals = (2 - mag).max(0) as usize;
            format!("{x:.decimals$}")
        }
        Some(_) => "0".into(),
        None => "–".into(),
    }
}

fn ci(v: Option<[f64; 2]>) -> String {
    match v {
        Some([a, b]) => format!("[{}, {}]", sig(Some(a)), sig(Some(b))),
        None => String::new(),
    }
}

/// The evaluation's table: every row's B, RMSE against truth, residual RMSE against the
/// measured bias, the deviations at `adev_at`, flags; rows with an `error` say it instead.
fn rows_table(s: &mut String, e: &Evaluation) {
    let taus: Vec<&String> = {
        let mut t: Vec<&String> = Vec::new();
        for k in e.rows.iter().flat_map(|r| r.adev_at_dph.keys()) {
            if !t.contains(&k) {
                t.push(k);
            }
        }
        t
    };
    let tau_head: String = taus.iter().map(|t| format!(" σ({t}) (°/h) |")).collect();
    let tau_rule: String = taus.iter().map(|_| "---:|").collect();
    let _ = writeln!(
        s,
        "| rank | row | kind | B (°/h) | B CI | τ_B (s) | raw/B | B/oracle | RMSE (°/h) | RMSE CI | centred RMSE | centred CI | residual (°/h) | residual CI | centred residual | centred residual CI |{tau_head} flags |"
    );
    let _ = writeln!(
        s,
        "|---:|---|---|---:|---|---:|---:|---:|---:|---|---:|---|---:|---|---:|---|{tau_rule}---|"
    );
    for row in &e.rows {
        if let Some(err) = &row.error {
            let blanks: String = taus.iter().map(|_| " |").collect();
            let _ = writeln!(
                s,
                "| – | {} | {} | **failed:** {} | | | | | | | | | | | | |{blanks} error |",
                row.name,
                row.kind,
                err.replace('|', "\\|").replace('\n', " ")
            );
            continue;
        }
        let tau_cells: String = taus
            .iter()
            .map(|t| format!(" {} |", sig(row.adev_at_dph.get(*t).copied())))
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |{} {} |",
            row.rank.map_or("–".into(), |r| r.to_string()),
            row.name,
            row.kind,
            sig(row.b_deg_h),
            ci(row.b_ci_deg_h),
            sig(row.b_tau_s),
            f(row.b_improvement, 2),
            f(row.oracle_ratio, 2),
            sig(row.rmse_dph),
            ci(row.rmse_ci_dph),
            sig(row.rmse_centred_dph),
            ci(row.rmse_centred_ci_dph),
            sig(row.residual_rmse_dph),
            ci(row.residual_rmse_ci_dph),
            sig(row.residual_rmse_centred_dph),
            ci(row.residual_rmse_centred_ci_dph),
            tau_cells,
            row.flags.join(", ")
        );
    }
}

/// The IEEE Std 952 coefficients of every row of `e`.
fn ieee_table(s: &mut String, e: &Evaluation) {
    let _ = writeln!(s, "\nIEEE Std 952 fit (over the same τ window as B):\n");
    let _ = writeln!(
        s,
        "| row | Q (µrad) | N (°/√h) | B (°/h) | K (°/h^1.5) | R (°/h²) | χ²_red |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    for row in e.rows.iter().filter(|r| r.error.is_none()) {
        match &row.allan.ieee {
            Some(c) => {
                let _ = writeln!(
                    s,
                    "| {} | {} ± {} | {} ± {} | {} ± {} | {} ± {} | {} ± {} | {} |",
                    row.name,
                    sig(Some(c.q_urad)),
                    sig(Some(c.q_urad_sigma)),
                    sig(Some(c.n_deg_rt_h)),
                    sig(Some(c.n_deg_rt_h_sigma)),
                    sig(Some(c.b_deg_h)),
                    sig(Some(c.b_deg_h_sigma)),
                    sig(Some(c.k_deg_h_rt_h)),
                    sig(Some(c.k_deg_h_rt_h_sigma)),
                    sig(Some(c.r_deg_h2)),
                    sig(Some(c.r_deg_h2_sigma)),
                    f(Some(c.reduced_chi2), 2)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | fit failed: {} | | | | | |",
                    row.name,
                    row.allan.ieee_error.as_deref().unwrap_or("")
                );
            }
        }
    }
}

/// What a navigation filter gets from every row of `e`: the conservative white-noise density,
/// bias random walk and Gauss-Markov bias (see `driftfuse_allan::FilterParams`).
fn filter_table(s: &mut String, e: &Evaluation) {
    let Some(first) = e.rows.iter().find_map(|r| r.allan.filter.as_ref()) else {
        if let Some(why) = e.rows.iter().find_map(|r| r.allan.filter_error.as_deref()) {
            let _ = writeln!(s, "\nNavigation-filter parameters: not available ({why}).");
        }
        return;
    };
    let _ = writeln!(
        s,
        "\nNavigation-filter parameters (conservative: the {:.1} % upper bound × {}; τc: its lower bound):\n",
        first.confidence * 100.0,
        first.inflation
    );
    let _ = writeln!(
        s,
        "| row | noise density (rad/s/√Hz) | bias random walk (rad/s²/√Hz) | Gauss-Markov σ (rad/s) | τc (s) | GM from |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---|");
    for row in e.rows.iter().filter(|r| r.error.is_none()) {
        match &row.allan.filter {
            Some(p) => {
                let gm = &p.gauss_markov;
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} |",
                    row.name,
                    sig(Some(p.noise_density_rad_s_sqrt_hz.conservative)),
                    sig(Some(p.random_walk_rad_s2_sqrt_hz.conservative)),
                    sig(Some(gm.sigma_rad_s.conservative)),
                    sig(Some(gm.tau_c_s.conservative)),
                    match gm.method {
                        driftfuse_allan::GmMethod::Fitted => "fit",
                        _ => "B reading",
                    }
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | not available: {} | | | | |",
                    row.name,
                    row.allan.filter_error.as_deref().unwrap_or("")
                );
            }
        }
    }
}

/// `report.md`: per evaluation a table of the rows (B that ranks, its CI and τ, RMSE, ratios,
/// rank, flags), the IEEE coefficients, fusion weights, and the chosen hyperparameters.
pub fn render_markdown(r: &RunReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# driftfuse run: {}\n", r.pipeline);
    if !r.description.is_empty() {
        let _ = writeln!(s, "{}\n", r.description);
    }
    let _ = writeln!(s, "Rows are ranked by `{}`.", r.rank_by);
    for n in &r.method_notes {
        let _ = writeln!(s, "- {n}");
    }
    let _ = writeln!(s);
    for e in &r.evaluations {
        evaluation_section(&mut s, e);
    }
    for pl in &r.pooled {
        pooled_section(&mut s, pl);
    }
    models_section(&mut s, r);
    s
}

/// One evaluation: its heading, what it trained on, its rows, IEEE and filter tables, fusion
/// weights and the held-out rows' shares outside the training ranges.
fn evaluation_section(s: &mut String, e: &Evaluation) {
    let _ = writeln!(
        s,
        "## {} · {} on `{}` ({})\n",
        e.protocol,
        if e.segment == "train" {
            "in-sample"
        } else {
            "held out"
        },
        e.dataset,
        e.segment
    );
    let _ = writeln!(
        s,
        "Trained on {}; {}. {} evaluation rows of {} s ({:.2} h).\n",
        e.train
            .iter()
            .map(|t| format!("`{t}`"))
            .collect::<Vec<_>>()
            .join(", "),
        e.tests,
        e.rows_evaluated,
        e.period_s,
        e.duration_s / 3600.0
    );
    for d in &e.damaged_inputs {
        let _ = writeln!(s, "**Damaged input, readable part used:** {d}\n");
    }
    rows_table(s, e);
    ieee_table(s, e);
    filter_table(s, e);
    let weighted: Vec<&Row> = e.rows.iter().filter(|r| r.weights.is_some()).collect();
    if !weighted.is_empty() {
        let _ = writeln!(s, "\nFusion weights:\n");
        for row in weighted {
            if let Some(w) = &row.weights {
                let list: Vec<String> = w.iter().map(|(k, v)| format!("{k} {v:.3}")).collect();
                let how = if row.weights_gated {
                    " (gated: the mean of its per-row weights over these rows)"
                } else {
                    ""
                };
                let _ = writeln!(s, "- {}: {}{how}", row.name, list.join(", "));
            }
        }
    }
    let extrap: Vec<&Row> = e
        .rows
        .iter()
        .filter(|r| !r.outside_training_range.is_empty())
        .collect();
    if !extrap.is_empty() && e.segment == "test" {
        let _ = writeln!(
            s,
            "\nShare of evaluated rows outside each feature's training range:\n"
        );
        for row in extrap {
            let list: Vec<String> = row
                .outside_training_range
                .iter()
                .map(|(k, v)| format!("`{k}` {:.1} %", v * 100.0))
                .collect();
            let _ = writeln!(s, "- {}: {}", row.name, list.join(", "));
        }
    }
    let _ = writeln!(s);
}

/// One protocol's rows pooled over its held-out runs.
fn pooled_section(s: &mut String, pl: &Pooled) {
    let _ = writeln!(
        s,
        "## {} · pooled over {} held-out runs ({})\n",
        pl.protocol,
        pl.datasets.len(),
        pl.datasets
            .iter()
            .map(|d| format!("`{d}`"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "| rank | row | kind | B (°/h) | B CI | τ_B (s) | EDF | raw/B | B/oracle | flags |"
    );
    let _ = writeln!(s, "|---:|---|---|---:|---|---:|---:|---:|---:|---|");
    for row in &pl.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            row.rank.map_or("–".into(), |r| r.to_string()),
            row.name,
            row.kind,
            sig(row.b_deg_h),
            ci(row.b_ci_deg_h),
            sig(row.b_tau_s),
            f(row.b_edf, 1),
            f(row.b_improvement, 2),
            f(row.oracle_ratio, 2),
            row.flags.join(", ")
        );
    }
    let _ = writeln!(s);
}

/// Every training set's fitted models with their hyperparameters and metrics.
fn models_section(s: &mut String, r: &RunReport) {
    let _ = writeln!(s, "## Fitted models\n");
    for (train, models) in &r.models {
        let _ = writeln!(s, "### trained on {train}\n");
        let _ = writeln!(
            s,
            "| model | role | kind | rows | hyperparameters | metrics |"
        );
        let _ = writeln!(s, "|---|---|---|---:|---|---|");
        for (name, m) in models {
            let hp: Vec<String> = m
                .hyperparameters
                .iter()
                .filter(|(k, _)| !k.starts_with("rule_candidates"))
                .map(|(k, v)| match v.as_f64() {
                    Some(x) => format!("{k} = {}", sig(Some(x))),
                    None => format!("{k} = {v}"),
                })
                .collect();
            let mt: Vec<String> = m
                .metrics
                .iter()
                .filter(|(k, _)| {
                    !k.starts_with("weight.")
                        && !k.starts_with("auto.cv_rmse.")
                        && !k.starts_with("gate.oof_rmse.")
                        && !k.starts_with("gate.folds_better.")
                        && !k.starts_with("gate.clears_one_se.")
                })
                .map(|(k, v)| format!("{k} = {}", sig(Some(*v))))
                .collect();
            let _ = writeln!(
                s,
                "| {name} | {} | {} | {} | {} | {} |",
                m.role,
                m.kind,
                m.training_rows,
                hp.join("; "),
                mt.join("; ")
            );
        }
        let _ = writeln!(s);
        auto_rule_section(s, models);
        gate_section(s, models);
    }
}

/// For each gated fusion (`gate = "auto"` or a scale): the scale it carries, each scale's
/// out-of-fold RMSE against the fixed weights', and how many out-of-fold rows left a range.
fn gate_section(s: &mut String, models: &BTreeMap<String, ModelSummary>) {
    for (name, m) in models {
        let Some(setting) = m.hyperparameters.get("gate") else {
            continue;
        };
        let chosen = m
            .hyperparameters
            .get("gate_halve_at")
            .and_then(|v| v.as_f64());
        let fixed = m.metrics.get("gate.oof_rmse.fixed").copied();
        let mut scales: Vec<(f64, f64)> = m
            .metrics
            .iter()
            .filter_map(|(k, v)| {
                k.strip_prefix("gate.oof_rmse.")
                    .and_then(|h| h.parse::<f64>().ok())
                    .map(|h| (h, *v))
            })
            .collect();
        scales.sort_by(|a, b| b.0.total_cmp(&a.0));
        let verdict = match chosen {
            Some(h) => format!("gates its weights at **{}** training-range widths", sig(Some(h))),
            None => "keeps its **fixed weights** (no scale beat them out of fold by more than one standard error of the per-fold gain)".into(),
        };
        let folds = m.metrics.get("gate.folds").copied().unwrap_or(0.0);
        let share = m
            .metrics
            .get("gate.oof_share_outside")
            .copied()
            .unwrap_or(0.0);
        let _ = writeln!(
            s,
            "`{name}` (gate = {setting}) {verdict}. Out of fold, with each row's excess measured against the range of the fold that predicted it ({:.1} % of the rows left some weighted member's range):\n",
            share * 100.0
        );
        let _ = writeln!(s, "- fixed weights: {}", sig(fixed));
        for (h, v) in &scales {
            let rel = match fixed {
                Some(f) if f > 0.0 => format!(" ({:+.1} %)", (v / f - 1.0) * 100.0),
                _ => String::new(),
            };
            let better = m
                .metrics
                .get(&format!("gate.folds_better.{h}"))
                .copied()
                .unwrap_or(0.0);
            let clears = m.metrics.get(&format!("gate.clears_one_se.{h}")).copied() == Some(1.0);
            let _ = writeln!(
                s,
                "- gate at {} widths: {}{rel}, better on {better:.0} of {folds:.0} folds{}",
                sig(Some(*h)),
                sig(Some(*v)),
                if clears { ", clears one SE" } else { "" }
            );
        }
        let _ = writeln!(s);
    }
}

/// For each `rule = "auto"` fusion: the rule it chose, every candidate's out-of-fold RMSE
/// (best first, with its excess over the winner), and the nested score of the choice against
/// the best single member.
fn auto_rule_section(s: &mut String, models: &BTreeMap<String, ModelSummary>) {
    for (name, m) in models {
        if m.hyperparameters
            .get("rule_selected_by")
            .and_then(|v| v.as_str())
            != Some("auto")
        {
            continue;
        }
        let chosen = m
            .hyperparameters
            .get("rule")
            .and_then(|v| v.as_str())
            .unwrap_or("?");
        let mut scores: Vec<(&str, f64)> = m
            .metrics
            .iter()
            .filter_map(|(k, v)| k.strip_prefix("auto.cv_rmse.").map(|r| (r, *v)))
            .collect();
        scores.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(b.0)));
        let win = scores.iter().find(|(r, _)| *r == chosen).map(|(_, v)| *v);
        let _ = writeln!(
            s,
            "`{name}` (rule = \"auto\") chose **{chosen}** by its out-of-fold RMSE on the training rows:\n"
        );
        for (r, v) in &scores {
            let excess = match win {
                Some(w) if w > 0.0 && *r != chosen => format!(" (+{:.1} %)", (v / w - 1.0) * 100.0),
                _ => String::new(),
            };
            let _ = writeln!(s, "- {r}: {}{excess}", sig(Some(*v)));
        }
        let nested = m.metrics.get("auto.nested_cv_rmse").copied();
        let best = m.metrics.get("auto.best_member_oof_rmse").copied();
        let _ = writeln!(
            s,
            "\nThe choice itself, scored on rows that took no part in it (nested folds): {}; the best single member out of fold: {}.\n",
            sig(nested),
            sig(best)
        );
    }
}
