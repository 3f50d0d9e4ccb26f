//! Hyperparameter search for `svr`: grid or seeded log-uniform random candidates over
//! (C, gamma, epsilon), scored by blocked time-series cross-validation.
//!
//! Folds are contiguous blocks of rows in time order. Training rows for a fold are all rows
//! outside the validation block *and* outside a guard zone around it (given in rows, or in
//! nanoseconds when the row timestamps are known), so neighbouring, autocorrelated samples never
//! sit on both sides. The standardizer is refitted on each fold's training rows.
//!
//! Scoring runs per (fold, gamma) task (`engine`): the Gaussian kernel of a fold's training
//! rows does not depend on C or epsilon, so each task computes it once and solves all of that
//! gamma's candidates on it, in increasing C then epsilon, each SMO solve warm-started from the
//! nearest solution found so far for that fold and gamma (a warm start ends within the solver
//! tolerance of a cold one, not bit for bit: held-out RMSEs differ by up to a few per cent at
//! the default `tol = 1e-3`). Tasks run in parallel with rayon and are collected in order, so
//! the table and the choice are bit-identical for any thread count.
//!
//! The *centre* of the candidate grid or random ranges ([`data_driven_defaults`]) is a scale
//! heuristic measured once on all rows given to the search (the target's spread, the median
//! distance of standardized rows, the noise of first differences). It sets where candidates lie,
//! not any fitted value; the scores that choose among them come only from held-out blocks.

use driftfuse_core::rng::SplitMix64;
use ndarray::{ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

pub(crate) mod engine;

use crate::cv::{blocked_folds, CvSpec, Fold};
use crate::ModelError;

/// How candidates are generated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum SearchMethod {
    /// Every combination of the listed values (the default).
    #[default]
    Grid,
    /// `candidates` draws, log-uniform in each `[low, high]`, from `seed`.
    Random,
}

/// How a round's candidates are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Pruning {
    /// Successive halving over folds and iterations (the default): each round's candidates
    /// (at least [`PRUNE_MIN_CANDIDATES`], with 3 folds or more) are scored on two of the folds
    /// first ([`rung_folds`]), each warm-started solve there within an iteration budget
    /// ([`RUNG_BUDGET_FACTOR`]), and only the best third of them (at least [`RUNG_KEEP`]) on
    /// the others, their rung solves that stopped at the budget finished; a candidate that
    /// stopped at the rung keeps its rung score in the table ([`CvRow::scored_folds`], and
    /// [`CvRow::capped_folds`] where it was scored on a solve stopped at the budget) and
    /// cannot be chosen.
    #[default]
    Halving,
    /// Every candidate on every fold.
    None,
}

/// Fewest candidates in a round that [`Pruning::Halving`] prunes.
pub const PRUNE_MIN_CANDIDATES: usize = 6;

/// Fewest candidates a halving round keeps for every fold.
pub const RUNG_KEEP: usize = 3;

/// A rung solve may take this many times the iterations of the solve it is warm-started
/// from (at least [`RUNG_BUDGET_MIN_PER_ROW`] per training row); past that it is scored on the
/// point it reached and marked capped ([`CvRow::capped_folds`]). SMO's iterations grow about
/// 7-fold per decade of C where C is large (on 1200 rows at gamma 1.08: 83 k at C = 42, 662 k
/// at C = 424; libsvm's counts are the same), so a decade step up in C is stopped at about a
/// seventh of its cost, which is enough to rank it: a capped candidate among the rung's best
/// third is finished from where it stopped, and only finished candidates are chosen. Measured
/// (`just bench-search`, 1500 rows): the default search 10.1 s -> 4.5 s (factor 4: 8.6 s, 2:
/// 6.6 s), the same candidate chosen, its CV RMSE within 0.4 %; of the 20 searches of 7
/// shipped pipelines 19 choose the same candidates as without the budget (CV RMSE within
/// 0.11 %) and one, after a near tie at the rung, a better one (CV RMSE 0.0603 -> 0.0559).
pub const RUNG_BUDGET_FACTOR: usize = 1;

/// The least rung budget, in SMO iterations per training row.
pub const RUNG_BUDGET_MIN_PER_ROW: usize = 4;

/// The folds a halving rung scores every candidate on: two folds inside the series (a
/// quarter and three quarters along), so neither end's edge effects decide alone.
pub fn rung_folds(folds: usize) -> Vec<usize> {
    let a = folds / 4;
    let b = (3 * folds / 4).max(a + 1).min(folds.saturating_sub(1));
    if a == b {
        vec![a]
    } else {
        vec![a, b]
    }
}

/// Most steps a default grid axis (C, gamma, epsilon) grows past each of its two edges. C
/// grows one decade at most: past it the solver's time grows faster than the fit improves.
pub const MAX_EDGE_STEPS: [usize; 3] = [1, 2, 2];

/// Search settings.
///
/// Grid: `c`, `gamma`, `epsilon` are value lists; an omitted list means the data-driven
/// default × {0.1, 1, 10} (C), × {0.25, 1, 4} (gamma), × {0.5, 1, 2} (epsilon), and such a
/// default axis grows past its edge while the best candidate sits on that edge: one more step
/// of the same ratio, at most [`MAX_EDGE_STEPS`] steps per side and axis (the data-driven centre is a rule
/// of thumb, and a best value on the grid's edge says the optimum lies beyond it). A list you
/// give is searched exactly as given.
/// Random: they are `[low, high]` ranges; an omitted range is the default ×/÷ 100 (C),
/// ×/÷ 10 (gamma, epsilon); `candidates` and `seed` are required.
///
/// `SearchSpec::default()` is the 27-candidate grid around the data-driven defaults (grown at
/// its edges as above) with
/// 5 blocked folds and no guard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct SearchSpec {
    /// Candidate generation (default grid).
    #[serde(default)]
    pub method: SearchMethod,
    /// C values (grid) or range (random).
    #[serde(default)]
    pub c: Option<Vec<f64>>,
    /// gamma values (grid) or range (random).
    #[serde(default)]
    pub gamma: Option<Vec<f64>>,
    /// epsilon values (grid) or range (random).
    #[serde(default)]
    pub epsilon: Option<Vec<f64>>,
    /// Number of random candidates.
    #[serde(default)]
    pub candidates: Option<usize>,
    /// Seed of the random draw.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Cross-validation.
    #[serde(default)]
    pub cv: CvSpec,
    /// Pruning of the candidates (default: successive halving over folds).
    #[serde(default)]
    pub pruning: Pruning,
}

/// Data-driven default hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SvrDefaults {
    /// `max(|mean + 3 std|, |mean - 3 std|)` of the target (Cherkassky & Ma 2004).
    pub c: f64,
    /// `1 / median |z_i - z_j|^2` over a deterministic subsample of standardized rows.
    pub gamma: f64,
    /// `3 sigma_noise sqrt(ln n / n)` with `sigma_noise = 1.4826 MAD(diff y) / sqrt 2`.
    pub epsilon: f64,
}

/// Computes [`SvrDefaults`] from standardized features `z` and target `y`.
pub fn data_driven_defaults(z: ArrayView2<f64>, y: ArrayView1<f64>) -> SvrDefaults {
    let n = y.len();
    if n == 0 {
        // Nothing to measure: unit scales (fitting checks its own minimum row count).
        return SvrDefaults {
            c: 1.0,
            gamma: 1.0 / z.ncols().max(1) as f64,
            epsilon: 1e-3,
        };
    }
    let mean = y.sum() / n as f64;
    let std = (y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64).sqrt();
    let c = (mean + 3.0 * std)
        .abs()
        .max((mean - 3.0 * std).abs())
        .max(f64::MIN_POSITIVE);
    // gamma: median squared distance over at most 400 evenly spaced rows.
    let m = n.min(400);
    let idx: Vec<usize> = (0..m).map(|k| k * n / m).collect();
    let mut d2 = Vec::with_capacity(m * m.saturating_sub(1) / 2);
    for a in 0..m {
        for b in a + 1..m {
            let (ra, rb) = (z.row(idx[a]), z.row(idx[b]));
            d2.push(
                ra.iter()
                    .zip(rb.iter())
                    .map(|(u, v)| (u - v) * (u - v))
                    .sum::<f64>(),
            );
        }
    }
    let med = median(&mut d2);
    let gamma = if med > 0.0 {
        1.0 / med
    } else {
        1.0 / z.ncols().max(1) as f64
    };
    let mut diffs: Vec<f64> = y
        .as_slice()
        .map(|s| s.to_vec())
        .unwrap_or_else(|| y.to_vec());
    let mut fd: Vec<f64> = diffs.windows(2).map(|w| w[1] - w[0]).collect();
    let med_fd = median(&mut fd.clone());
    for v in fd.iter_mut() {
        *v = (*v - med_fd).abs();
    }
    let sigma = 1.4826 * median(&mut fd) / 2f64.sqrt();
    diffs.clear();
    let nf = n as f64;
    let mut epsilon = 3.0 * sigma * (nf.ln() / nf).sqrt();
    if epsilon.is_nan() || epsilon <= 0.0 {
        epsilon = 1e-3 * std.max(f64::MIN_POSITIVE);
    }
    SvrDefaults { c, gamma, epsilon }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let k = v.len() / 2;
    if v.len() % 2 == 1 {
        v[k]
    } else {
        0.5 * (v[k - 1] + v[k])
    }
}

/// Log-uniform in `[lo, hi)` from one uniform draw.
fn log_uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    (lo.ln() + rng.uniform() * (hi.ln() - lo.ln())).exp()
}

/// One (C, gamma, epsilon) candidate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    /// C.
    pub c: f64,
    /// gamma.
    pub gamma: f64,
    /// epsilon.
    pub epsilon: f64,
}

/// Generates the candidate list.
pub fn candidates(spec: &SearchSpec, d: &SvrDefaults) -> Result<Vec<Candidate>, ModelError> {
    let check = |name: &str, v: &[f64], zero_ok: bool| -> Result<(), ModelError> {
        if v.is_empty() {
            return Err(ModelError::InvalidParam {
                name: format!("search.{name}"),
                value: "[]".into(),
                why: "give at least one value".into(),
            });
        }
        for &x in v {
            if !(x.is_finite() && (x > 0.0 || (zero_ok && x == 0.0))) {
                return Err(ModelError::InvalidParam {
                    name: format!("search.{name}"),
                    value: x.to_string(),
                    why: if zero_ok {
                        "must be finite and >= 0"
                    } else {
                        "must be finite and > 0"
                    }
                    .into(),
                });
            }
        }
        Ok(())
    };
    let out = match spec.method {
        SearchMethod::Grid => {
            let axes = grid_axes(spec, d);
            check("c", &axes[0].values, false)?;
            check("gamma", &axes[1].values, false)?;
            check("epsilon", &axes[2].values, true)?;
            cross(&axes)
        }
        SearchMethod::Random => {
            let missing = |name: &str| ModelError::InvalidParam {
                name: format!("search.{name}"),
                value: "missing".into(),
                why: "random search needs `candidates` and `seed`".into(),
            };
            let n = spec.candidates.ok_or_else(|| missing("candidates"))?;
            let seed = spec.seed.ok_or_else(|| missing("seed"))?;
            if n == 0 {
                return Err(ModelError::InvalidParam {
                    name: "search.candidates".into(),
                    value: "0".into(),
                    why: "need at least one candidate".into(),
                });
            }
            let range = |name: &str,
                         given: &Option<Vec<f64>>,
                         def: [f64; 2]|
             -> Result<[f64; 2], ModelError> {
                let r = match given {
                    None => def,
                    Some(v) if v.len() == 2 => [v[0], v[1]],
                    Some(v) => {
                        return Err(ModelError::InvalidParam {
                            name: format!("search.{name}"),
                            value: format!("{v:?}"),
                            why: "random search takes a [low, high] range".into(),
                        })
                    }
                };
                check(name, &r, false)?;
                if r[0] > r[1] {
                    return Err(ModelError::InvalidParam {
                        name: format!("search.{name}"),
                        value: format!("[{}, {}]", r[0], r[1]),
                        why: "range must be [low, high] with low <= high".into(),
                    });
                }
                Ok(r)
            };
            let cr = range("c", &spec.c, [d.c / 100.0, d.c * 100.0])?;
            let gr = range("gamma", &spec.gamma, [d.gamma / 10.0, d.gamma * 10.0])?;
            let er = range(
                "epsilon",
                &spec.epsilon,
                [d.epsilon / 10.0, d.epsilon * 10.0],
            )?;
            let mut rng = SplitMix64::new(seed);
            (0..n)
                .map(|_| Candidate {
                    c: log_uniform(&mut rng, cr[0], cr[1]),
                    gamma: log_uniform(&mut rng, gr[0], gr[1]),
                    epsilon: log_uniform(&mut rng, er[0], er[1]),
                })
                .collect()
        }
    };
    Ok(out)
}

/// One axis of a grid: its values and whether it may grow past its edges.
#[derive(Debug, Clone)]
struct Axis3 {
    values: Vec<f64>,
    /// Built from the data-driven default (not given by the user): may grow.
    grows: bool,
    /// Ratio between neighbouring default values.
    ratio: f64,
    /// Steps grown below and above.
    grown: [usize; 2],
    /// Most steps per side.
    max_steps: usize,
}

/// The grid's three axes: C, gamma, epsilon.
fn grid_axes(spec: &SearchSpec, d: &SvrDefaults) -> [Axis3; 3] {
    let axis = |given: &Option<Vec<f64>>, centre: f64, ratio: f64, max_steps: usize| match given {
        Some(v) => Axis3 {
            values: v.clone(),
            grows: false,
            ratio,
            grown: [0, 0],
            max_steps,
        },
        None => Axis3 {
            values: vec![centre / ratio, centre, centre * ratio],
            grows: true,
            ratio,
            grown: [0, 0],
            max_steps,
        },
    };
    [
        axis(&spec.c, d.c, 10.0, MAX_EDGE_STEPS[0]),
        axis(&spec.gamma, d.gamma, 4.0, MAX_EDGE_STEPS[1]),
        axis(&spec.epsilon, d.epsilon, 2.0, MAX_EDGE_STEPS[2]),
    ]
}

/// Every combination of the axes' values, C outermost.
fn cross(axes: &[Axis3; 3]) -> Vec<Candidate> {
    let mut v = Vec::new();
    for &c in &axes[0].values {
        for &gamma in &axes[1].values {
            for &epsilon in &axes[2].values {
                v.push(Candidate { c, gamma, epsilon });
            }
        }
    }
    v
}

/// Grows every growable axis on whose edge `best` sits by one step (of at most
/// its own maximum per side); true when some axis grew.
fn grow_at_edges(axes: &mut [Axis3; 3], best: &Candidate) -> bool {
    let mut grew = false;
    for (a, v) in axes.iter_mut().zip([best.c, best.gamma, best.epsilon]) {
        if !a.grows || a.values.len() < 2 {
            continue;
        }
        let lo = a.values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = a.values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if v == lo && a.grown[0] < a.max_steps && lo / a.ratio > 0.0 {
            a.values.insert(0, lo / a.ratio);
            a.grown[0] += 1;
            grew = true;
        } else if v == hi && a.grown[1] < a.max_steps && (hi * a.ratio).is_finite() {
            a.values.push(hi * a.ratio);
            a.grown[1] += 1;
            grew = true;
        }
    }
    grew
}

/// One row of the CV table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CvRow {
    /// The candidate.
    pub candidate: Candidate,
    /// Validation RMSE per fold of `scored_folds`, in their order.
    pub fold_rmse: Vec<f64>,
    /// Pooled validation RMSE over the scored folds (the score; lower is better).
    pub rmse: f64,
    /// The folds the candidate was scored on (the budget it reached): every fold, or the
    /// halving rung's for a pruned candidate. Empty in artifacts written before pruning
    /// (every fold).
    #[serde(default)]
    pub scored_folds: Vec<usize>,
    /// The folds of `scored_folds` whose solve stopped at the halving rung's iteration budget
    /// ([`RUNG_BUDGET_FACTOR`] times its warm start's): the score there is of the point reached,
    /// not of the optimum. A candidate kept past the rung has these solves finished, so only a
    /// pruned candidate lists any; written only when not empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub capped_folds: Vec<usize>,
}

impl CvRow {
    /// How many of the search's `folds` the candidate was scored on (its budget).
    pub fn folds_scored(&self, folds: usize) -> usize {
        if self.scored_folds.is_empty() {
            folds
        } else {
            self.scored_folds.len()
        }
    }

    /// Whether the candidate was scored on all `folds`, each solve to the optimum (only such a
    /// candidate is chosen).
    pub fn complete(&self, folds: usize) -> bool {
        self.folds_scored(folds) == folds && self.capped_folds.is_empty()
    }
}

/// The search's outcome, stored in the artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchReport {
    /// The search settings.
    pub spec: SearchSpec,
    /// Data-driven defaults the candidates were built around.
    pub defaults: SvrDefaults,
    /// Folds as `[start, end)` validation row ranges with their training row counts.
    pub folds: Vec<FoldSummary>,
    /// Every candidate's scores, in generation order.
    pub table: Vec<CvRow>,
    /// Index into `table` of the chosen candidate (lowest RMSE, first on ties).
    pub chosen: usize,
}

/// A fold, summarized.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoldSummary {
    /// First validation row.
    pub valid_start: usize,
    /// One past the last validation row.
    pub valid_end: usize,
    /// Training rows used.
    pub train_rows: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_is_deterministic_and_in_range() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        for _ in 0..100 {
            let v = log_uniform(&mut a, 0.1, 10.0);
            assert_eq!(v, log_uniform(&mut b, 0.1, 10.0));
            assert!((0.1..=10.0).contains(&v));
        }
    }

    #[test]
    fn a_default_axis_grows_at_the_edge_the_best_sits_on_and_a_given_one_never() {
        let d = SvrDefaults {
            c: 1.0,
            gamma: 1.0,
            epsilon: 0.1,
        };
        let spec = SearchSpec {
            epsilon: Some(vec![0.05, 0.1]),
            ..SearchSpec::default()
        };
        let mut axes = grid_axes(&spec, &d);
        // Best at the lowest C, the highest gamma, and an edge of the given epsilon list.
        let best = Candidate {
            c: 0.1,
            gamma: 4.0,
            epsilon: 0.05,
        };
        assert!(grow_at_edges(&mut axes, &best));
        assert_eq!(axes[0].values, vec![0.1 / 10.0, 0.1, 1.0, 10.0]);
        assert_eq!(axes[1].values, vec![0.25, 1.0, 4.0, 16.0]);
        assert_eq!(
            axes[2].values,
            vec![0.05, 0.1],
            "a list the user gave is kept"
        );
        // C may grow one decade per side: a best still on its low edge no longer grows it.
        let again = Candidate { c: 0.01, ..best };
        grow_at_edges(&mut axes, &again);
        assert_eq!(axes[0].values.len(), 4);
        // Gamma grows twice per side at most.
        for _ in 0..3 {
            let top = *axes[1].values.last().unwrap();
            grow_at_edges(
                &mut axes,
                &Candidate {
                    gamma: top,
                    c: 1.0,
                    epsilon: 0.1,
                },
            );
        }
        assert_eq!(axes[1].values.len(), 3 + MAX_EDGE_STEPS[1]);
        // A best inside every axis grows nothing.
        let inside = Candidate {
            c: 1.0,
            gamma: 1.0,
            epsilon: 0.1,
        };
        assert!(!grow_at_edges(&mut axes, &inside));
        // The grid is the cross product of the grown axes.
        assert_eq!(cross(&axes).len(), 4 * 5 * 2);
    }

    #[test]
    fn median_even_odd() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
