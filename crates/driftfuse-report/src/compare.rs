//! Comparing strategies across datasets: many runs' held-out rows gathered into one matrix, a
//! tie-aware rank per dataset, and a summary across datasets that keeps the worst case visible
//! (a strategy that wins on one dataset and loses on another shows as such, not as one mean).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::run_report::{sig, tie_ranks};
use crate::RunReport;

/// `format` of a compare.json.
pub const COMPARE_FORMAT: &str = "driftfuse-compare";

/// One strategy on one held-out dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Cell {
    /// `pipeline/row` (`raw` and `oracle` without a pipeline).
    pub strategy: String,
    /// Row kind.
    pub kind: String,
    /// `protocol:dataset` of the held-out evaluation.
    pub dataset: String,
    /// Slope-line B, deg/h.
    pub b_deg_h: Option<f64>,
    /// Its interval.
    pub b_ci_deg_h: Option<[f64; 2]>,
    /// Centred RMSE against truth, deg/h.
    pub rmse_centred_dph: Option<f64>,
    /// Centred residual RMSE against the measured bias, deg/h (with or without truth).
    #[serde(default)]
    pub residual_rmse_centred_dph: Option<f64>,
    /// The value of the comparison's `rank_by` metric, deg/h.
    #[serde(default)]
    pub value: Option<f64>,
    /// Its interval.
    #[serde(default)]
    pub value_ci: Option<[f64; 2]>,
    /// Tie-aware rank by `rank_by` among the strategies on this dataset.
    pub rank: Option<usize>,
}

/// A strategy across datasets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StrategySummary {
    /// `pipeline/row`.
    pub strategy: String,
    /// Row kind.
    pub kind: String,
    /// Datasets it was evaluated on.
    pub datasets: usize,
    /// Mean rank over those datasets.
    pub mean_rank: f64,
    /// Worst rank.
    pub worst_rank: usize,
    /// Datasets where it ranks 1 (ties included).
    pub wins: usize,
}

/// The comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CompareReport {
    /// Always [`COMPARE_FORMAT`].
    pub format: String,
    /// Format version (1).
    pub format_version: u32,
    /// The pipelines gathered, in order.
    pub pipelines: Vec<String>,
    /// The metric cells rank by: the runs' own `rank_by` when they all agree (a run without
    /// truth ranks by `residual_centred`), else `b`, which every run has.
    #[serde(default = "default_rank_by")]
    pub rank_by: String,
    /// Held-out datasets (`protocol:dataset`), in first-seen order.
    pub datasets: Vec<String>,
    /// Every cell.
    pub cells: Vec<Cell>,
    /// Per strategy, sorted by mean rank then worst rank.
    pub summary: Vec<StrategySummary>,
    /// Cells of a matrix that have not finished (`pipeline × dataset (cell KEY)`); absent when
    /// every cell is there.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<String>,
    /// Things a reader must know about some cells (a held-out dataset with the same bytes as a
    /// training dataset, say).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

fn default_rank_by() -> String {
    "b".into()
}

/// Gathers the held-out rows of `reports` (in-sample rows never enter a comparison).
///
/// `content_ids[i]` maps run i's dataset names to an identity of their bytes (e.g. the first
/// 12 hex digits of the file's SHA-256 from its manifest.json): datasets of different runs are
/// the same column only when name *and* content agree, so two pipelines that call different
/// files `rerun` are never ranked against each other. Missing entries fall back to the name.
pub fn compare(reports: &[RunReport], content_ids: &[BTreeMap<String, String>]) -> CompareReport {
    let mut datasets: Vec<String> = Vec::new();
    let mut cells: Vec<Cell> = Vec::new();
    let rank_by = match reports.first() {
        Some(first) if reports.iter().all(|r| r.rank_by == first.rank_by) => first.rank_by.clone(),
        _ => default_rank_by(),
    };
    for (ri, r) in reports.iter().enumerate() {
        for e in r.evaluations.iter().filter(|e| e.segment == "test") {
            // A chronological segment `name[0.5..]` belongs to dataset `name`.
            let base = e.dataset.split('[').next().unwrap_or(&e.dataset);
            let ds = match content_ids.get(ri).and_then(|m| m.get(base)) {
                Some(id) => format!("{}:{}@{id}", e.protocol, e.dataset),
                None => format!("{}:{}", e.protocol, e.dataset),
            };
            if !datasets.contains(&ds) {
                datasets.push(ds.clone());
            }
            for row in &e.rows {
                let strategy = if row.kind == "raw" || row.kind == "oracle" {
                    row.name.clone()
                } else {
                    format!("{}/{}", r.pipeline, row.name)
                };
                // raw and oracle once per dataset (from the first run that has it).
                if cells
                    .iter()
                    .any(|c| c.strategy == strategy && c.dataset == ds)
                {
                    continue;
                }
                cells.push(Cell {
                    strategy,
                    kind: row.kind.clone(),
                    dataset: ds.clone(),
                    b_deg_h: row.b_deg_h,
                    b_ci_deg_h: row.b_ci_deg_h,
                    rmse_centred_dph: row.rmse_centred_dph,
                    residual_rmse_centred_dph: row.residual_rmse_centred_dph,
                    value: row.metric(&rank_by),
                    value_ci: row.metric_interval(&rank_by),
                    rank: None,
                });
            }
        }
    }
    for ds in &datasets {
        let idx: Vec<usize> = (0..cells.len())
            .filter(|&i| &cells[i].dataset == ds)
            .collect();
        let ms: Vec<Option<[f64; 2]>> = idx.iter().map(|&i| cells[i].value_ci).collect();
        for (&i, rank) in idx.iter().zip(tie_ranks(&ms)) {
            cells[i].rank = rank;
        }
    }
    let mut order: Vec<(String, String)> = Vec::new();
    for c in &cells {
        if !order.iter().any(|(s, _)| s == &c.strategy) {
            order.push((c.strategy.clone(), c.kind.clone()));
        }
    }
    let mut summary: Vec<StrategySummary> = order
        .into_iter()
        .filter_map(|(strategy, kind)| {
            let ranks: Vec<usize> = cells
                .iter()
                .filter(|c| c.strategy == strategy)
                .filter_map(|c| c.rank)
                .collect();
            if ranks.is_empty() {
                return None;
            }
            Some(StrategySummary {
                mean_rank: ranks.iter().sum::<usize>() as f64 / ranks.len() as f64,
                worst_rank: ranks.iter().copied().max().unwrap_or(0),
                wins: ranks.iter().filter(|&&r| r == 1).count(),
                datasets: ranks.len(),
                strategy,
                kind,
            })
        })
        .collect();
    summary.sort_by(|a, b| {
        a.mean_rank
            .total_cmp(&b.mean_rank)
            .then(a.worst_rank.cmp(&b.worst_rank))
            .then(a.strategy.cmp(&b.strategy))
    });
    CompareReport {
        format: COMPARE_FORMAT.into(),
        format_version: 1,
        pipelines: reports.iter().map(|r| r.pipeline.clone()).collect(),
        rank_by,
        datasets,
        cells,
        summary,
        missing: Vec::new(),
        notes: Vec::new(),
    }
}

/// The ranking metric in words, for the tables' captions.
fn metric_words(rank_by: &str) -> String {
    match rank_by {
        "b" => "slope-line B".into(),
        "rmse" => "RMSE against the true drift".into(),
        "rmse_centred" => "centred RMSE against the true drift".into(),
        "residual" => "residual RMSE against the measured bias".into(),
        "residual_centred" => "centred residual RMSE against the measured bias".into(),
        other => format!("`{other}`"),
    }
}

/// `compare.md`: the rank matrix (strategies × held-out datasets, B and rank in each cell) and
/// the summary across datasets.
pub fn render_compare_markdown(c: &CompareReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# driftfuse compare: {}\n", c.pipelines.join(", "));
    let _ = writeln!(
        s,
        "Held-out rows only. Each cell: {} (°/h) and its tie-aware rank on that dataset (1 + the strategies better beyond both intervals). The summary keeps the worst rank beside the mean, so a strategy that wins on one dataset and loses on another shows as such.\n",
        metric_words(&c.rank_by)
    );
    let _ = write!(s, "| strategy | kind |");
    for d in &c.datasets {
        let _ = write!(s, " {d} |");
    }
    let _ = writeln!(s);
    let _ = write!(s, "|---|---|");
    for _ in &c.datasets {
        let _ = write!(s, "---:|");
    }
    let _ = writeln!(s);
    let by: BTreeMap<(&str, &str), &Cell> = c
        .cells
        .iter()
        .map(|x| ((x.strategy.as_str(), x.dataset.as_str()), x))
        .collect();
    for st in &c.summary {
        let _ = write!(s, "| {} | {} |", st.strategy, st.kind);
        for d in &c.datasets {
            match by.get(&(st.strategy.as_str(), d.as_str())) {
                Some(x) => {
                    let _ = write!(
                        s,
                        " {} (#{}) |",
                        sig(x.value),
                        x.rank.map_or("–".into(), |r| r.to_string())
                    );
                }
                None => {
                    let _ = write!(s, " |");
                }
            }
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "\n## Summary across datasets\n");
    let _ = writeln!(
        s,
        "| strategy | kind | datasets | mean rank | worst rank | wins |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|");
    for st in &c.summary {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {} | {} |",
            st.strategy, st.kind, st.datasets, st.mean_rank, st.worst_rank, st.wins
        );
    }
    if !c.missing.is_empty() {
        let _ = writeln!(s, "\n## Missing cells (not finished; rerun them alone)\n");
        for m in &c.missing {
            let _ = writeln!(s, "- {m}");
        }
    }
    if !c.notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for m in &c.notes {
            let _ = writeln!(s, "- {m}");
        }
    }
    s
}

/// `compare.csv`: one line per cell.
pub fn render_compare_csv(c: &CompareReport) -> String {
    let num = |v: Option<f64>| {
        v.filter(|x| x.is_finite())
            .map_or(String::new(), |x| x.to_string())
    };
    let mut s = String::from(
        "strategy,kind,dataset,b_deg_h,b_ci_low_deg_h,b_ci_high_deg_h,rmse_centred_dph,rank\n",
    );
    for x in &c.cells {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            x.strategy,
            x.kind,
            x.dataset,
            num(x.b_deg_h),
            num(x.b_ci_deg_h.map(|c| c[0])),
            num(x.b_ci_deg_h.map(|c| c[1])),
            num(x.rmse_centred_dph),
            x.rank.map_or(String::new(), |r| r.to_string())
        );
    }
    s
}

/// The JSON Schema of compare.json.
pub fn compare_schema() -> String {
    let schema = schemars::schema_for!(CompareReport);
    let mut s = serde_json::to_string_pretty(&schema).unwrap_or_default();
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AllanReadings, Evaluation, Row};

    fn row(name: &str, kind: &str, b: f64, half: f64) -> Row {
        Row {
            name: name.into(),
            kind: kind.into(),
            dataset: String::new(),
            protocol: "cross_dataset".into(),
            segment: "test".into(),
            b_deg_h: Some(b),
            b_ci_deg_h: Some([b - half, b + half]),
            b_tau_s: None,
            rmse_dph: None,
            rmse_ci_dph: None,
            rmse_centred_dph: None,
            rmse_centred_ci_dph: None,
            residual_rmse_dph: None,
            residual_rmse_ci_dph: None,
            residual_rmse_centred_dph: None,
            residual_rmse_centred_ci_dph: None,
            adev_at_dph: BTreeMap::new(),
            error: None,
            b_improvement: None,
            oracle_ratio: None,
            rank: None,
            weights: None,
            weights_gated: false,
            flags: vec![],
            outside_training_range: BTreeMap::new(),
            allan: AllanReadings::default(),
        }
    }

    fn report(pipeline: &str, evals: Vec<(&str, &str, Vec<Row>)>) -> RunReport {
        RunReport {
            format: crate::REPORT_FORMAT.into(),
            format_version: 1,
            pipeline: pipeline.into(),
            description: String::new(),
            rank_by: "b".into(),
            method_notes: vec![],
            evaluations: evals
                .into_iter()
                .map(|(ds, seg, rows)| Evaluation {
                    protocol: "cross_dataset".into(),
                    train: vec!["train".into()],
                    dataset: ds.into(),
                    axis: None,
                    segment: seg.into(),
                    tests: String::new(),
                    rows_evaluated: 100,
                    period_s: 1.0,
                    duration_s: 100.0,
                    damaged_inputs: vec![],
                    rows,
                })
                .collect(),
            pooled: vec![],
            models: BTreeMap::new(),
        }
    }

    #[test]
    fn a_strategy_that_wins_once_and_loses_once_shows_its_worst_rank() {
        let a = report(
            "p",
            vec![
                (
                    "d1",
                    "test",
                    vec![
                        row("raw", "raw", 0.03, 0.001),
                        row("x", "fusion", 0.01, 0.001),
                        row("y", "submodel", 0.02, 0.001),
                    ],
                ),
                (
                    "d2",
                    "test",
                    vec![
                        row("raw", "raw", 0.03, 0.001),
                        row("x", "fusion", 0.025, 0.001),
                        row("y", "submodel", 0.012, 0.001),
                    ],
                ),
                ("d0", "train", vec![row("x", "fusion", 0.001, 0.0001)]),
            ],
        );
        let c = compare(&[a], &[]);
        assert_eq!(
            c.datasets,
            ["cross_dataset:d1", "cross_dataset:d2"],
            "in-sample rows never enter"
        );
        let x = c.summary.iter().find(|s| s.strategy == "p/x").expect("x");
        assert_eq!((x.wins, x.worst_rank), (1, 2));
        let raw = c.summary.iter().find(|s| s.strategy == "raw").expect("raw");
        assert_eq!(raw.worst_rank, 3);
        let md = render_compare_markdown(&c);
        assert!(
            md.contains("| p/x | fusion | 0.0100 (#1) | 0.0250 (#2) |"),
            "{md}"
        );
        assert_eq!(render_compare_csv(&c).lines().count(), 1 + 6);
    }

    #[test]
    fn overlapping_intervals_tie() {
        let a = report(
            "p",
            vec![(
                "d",
                "test",
                vec![
                    row("x", "fusion", 0.010, 0.002),
                    row("y", "fusion", 0.011, 0.002),
                ],
            )],
        );
        let c = compare(
            &[a.clone(), a],
            &[
                BTreeMap::from([("d".to_string(), "aaaa".to_string())]),
                BTreeMap::from([("d".to_string(), "bbbb".to_string())]),
            ],
        );
        assert!(c.cells.iter().all(|c| c.rank == Some(1)));
        assert_eq!(
            c.datasets,
            ["cross_dataset:d@aaaa", "cross_dataset:d@bbbb"],
            "same name, other bytes: two columns"
        );
    }
}
