//! The search's engine: [`run_search`] (folds, candidates, successive halving, the grid's
//! growth past its edges) over every (candidate, fold) validation error, computed per
//! (fold, gamma) task.
//!
//! The Gaussian kernel of a fold's training rows depends on gamma only, so one task owns one
//! [`RbfKernel`] (and one validation × training cross kernel) and solves all of its
//! candidates (every C and epsilon of that gamma) on it, in increasing C then epsilon, each
//! SMO solve warm-started from the nearest solution already found for that (fold, gamma)
//! ([`WarmStarts`]; earlier growth rounds included). Tasks run in parallel on rayon's threads,
//! started longest first by an estimate of their SMO cost ([`longest_first`]: a long task
//! started last leaves the other threads idle at the round's end); each is sequential inside,
//! its warm-start sources depend only on which candidates were solved before it, and results
//! are collected by index, so every score is bit-identical for any thread count and order.
//!
//! Memory per running task: kernel rows `min(4 n_train^2, cache_mib MiB)` (see [`RbfKernel`]),
//! the cross kernel `8 n_valid n_train` bytes when that fits the same budget (else validation
//! kernels are evaluated on the fly), one `8 n_train`-byte coefficient vector per solved
//! (candidate, fold) kept for warm starts across rounds, and the final gradients
//! (`16 n_train` bytes) of the task's own solves while it runs: a start from a solve of the
//! same task at the same or a smaller C takes its gradient over instead of recomputing it from
//! the coefficients (`O(n)` instead of `O(n n_SV)`; `smo::Start::Solved`).

use std::collections::BTreeMap;

use ndarray::{Array2, ArrayView1, ArrayView2, Axis};

use super::{
    blocked_folds, candidates, cross, grid_axes, grow_at_edges, rung_folds, Candidate, CvRow, Fold,
    FoldSummary, Pruning, SearchMethod, SearchReport, SearchSpec, SvrDefaults,
    PRUNE_MIN_CANDIDATES, RUNG_BUDGET_FACTOR, RUNG_BUDGET_MIN_PER_ROW, RUNG_KEEP,
};
use crate::standardize::Standardizer;
use crate::svr::smo::{self, RbfKernel, SmoSettings};
use crate::svr::{SolverChoice, SvrParams, AUTO_SMO_MIN_ROWS};
use crate::ModelError;

/// A solved (candidate, fold): its C, epsilon and coefficients `a+ - a-`.
struct Solved {
    c: f64,
    epsilon: f64,
    coef: Vec<f64>,
    /// SMO iterations the solve took.
    iterations: usize,
    /// Whether it stopped at its rung budget (a feasible point, not the optimum).
    capped: bool,
}

/// Solutions kept for warm starts, by (fold, gamma bits), in the order they were solved.
pub(super) struct WarmStarts {
    by_task: BTreeMap<(usize, u64), Vec<Solved>>,
    /// False: every solve starts from zero (the kernel is still shared); for tests.
    enabled: bool,
}

impl Default for WarmStarts {
    fn default() -> Self {
        Self {
            by_task: BTreeMap::new(),
            enabled: true,
        }
    }
}

impl WarmStarts {
    /// Every solve from zero, as a search without warm starts would run.
    #[cfg(test)]
    pub(super) fn cold() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }
}

/// `|ln a - ln b|`, with zero and equal values handled (epsilon may be 0).
fn log_gap(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else if a > 0.0 && b > 0.0 {
        (a.ln() - b.ln()).abs()
    } else {
        f64::INFINITY
    }
}

/// A warm start's distance: (C tier, C gap, epsilon gap, stopped at its budget); smaller wins.
type StartKey = (u8, f64, f64, bool);

/// The warm start for (c, epsilon) among `solved`: the same C with the nearest epsilon, else
/// the largest smaller C (nearest epsilon; feasible as it is), else the smallest larger C
/// (clipped into the box by the solver). At equal distance a solve that converged wins over
/// one stopped at its budget, then the first found, so the choice depends only on the order
/// of `solved`.
fn pick_start<'s>(
    solved: impl IntoIterator<Item = &'s Solved>,
    c: f64,
    epsilon: f64,
) -> Option<&'s Solved> {
    let key = |s: &Solved| {
        let tier = if s.c == c {
            0
        } else if s.c < c {
            1
        } else {
            2
        };
        (tier, log_gap(s.c, c), log_gap(s.epsilon, epsilon), s.capped)
    };
    let mut best: Option<(&Solved, StartKey)> = None;
    for s in solved {
        let k = key(s);
        let better = match &best {
            None => true,
            Some((_, b)) => {
                k.0 < b.0
                    || (k.0 == b.0
                        && (k.1 < b.1
                            || (k.1 == b.1 && (k.2 < b.2 || (k.2 == b.2 && !k.3 && b.3)))))
            }
        };
        if better {
            best = Some((s, k));
        }
    }
    best.map(|(s, _)| s)
}

/// `sum_j coef_j exp(-gamma |v - z_j|^2) + bias` over the non-zero coefficients in index order:
/// the same arithmetic as [`crate::svr::SvrModel`]'s prediction, so a score equals what the
/// fitted model would give.
fn kernel_value(v: ArrayView1<f64>, zj: ArrayView1<f64>, gamma: f64) -> f64 {
    let mut d2 = 0.0;
    for (u, w) in v.iter().zip(zj) {
        let t = u - w;
        d2 += t * t;
    }
    crate::kexp::kernel_exp(-gamma * d2)
}

/// Validation × training kernel of one (fold, gamma), row-major, or `None` past the budget:
/// each row by `svr::kernel_row` (the training points by coordinate, vectorized), the same
/// values as [`kernel_value`].
fn cross_kernel(zv: &Array2<f64>, zt: &Array2<f64>, gamma: f64, budget: usize) -> Option<Vec<f64>> {
    let (nv, nt) = (zv.nrows(), zt.nrows());
    if nv.saturating_mul(nt).saturating_mul(8) > budget {
        return None;
    }
    let by_coord: Vec<f64> = zt.columns().into_iter().flatten().copied().collect();
    let avx2 = crate::simd::has_avx2();
    let mut k = vec![0.0f64; nv * nt];
    let mut vr = Vec::with_capacity(zv.ncols());
    for (v, row) in zv.rows().into_iter().zip(k.chunks_exact_mut(nt.max(1))) {
        vr.clear();
        vr.extend(v.iter().copied());
        crate::svr::kernel_row(avx2, &vr, &by_coord, -gamma, row);
    }
    Some(k)
}

/// Sum of squared validation errors of the model `coef`, `bias` on one fold.
fn validation_sse(
    coef: &[f64],
    bias: f64,
    gamma: f64,
    fold: &PreparedFold,
    cross: Option<&[f64]>,
    y_valid: &[f64],
) -> f64 {
    let (zt, _, zv, _) = fold;
    let nt = zt.nrows();
    let support: Vec<usize> = (0..nt).filter(|&j| coef[j] != 0.0).collect();
    let mut sse = 0.0;
    for (vi, (v, &yv)) in zv.rows().into_iter().zip(y_valid).enumerate() {
        let mut s = 0.0;
        match cross {
            Some(k) => {
                let row = &k[vi * nt..(vi + 1) * nt];
                for &j in &support {
                    s += coef[j] * row[j];
                }
            }
            None => {
                for &j in &support {
                    s += coef[j] * kernel_value(v, zt.row(j), gamma);
                }
            }
        }
        let p = s + bias;
        sse += (p - yv) * (p - yv);
    }
    sse
}

/// One (fold, gamma) task: its candidates' indices into the round's list.
struct Task {
    fold: usize,
    gamma: f64,
    cands: Vec<usize>,
}

/// Whether the fold's fits run the own SMO (else linfa, scored one fit at a time).
fn uses_smo(base: &SvrParams, n_train: usize) -> bool {
    match base.solver {
        SolverChoice::Smo => true,
        SolverChoice::Linfa => false,
        SolverChoice::Auto => n_train >= AUTO_SMO_MIN_ROWS,
    }
}

/// (candidate, fold) solves done and known of one search, across its growth rounds.
#[derive(Debug, Default)]
pub(super) struct Counts {
    done: usize,
    total: usize,
}

/// Validation SSEs `[candidate][fold]` (NaN on the folds not scored) and whether each solve
/// stopped at its rung budget.
pub(super) struct Scored {
    pub(super) sse: Vec<Vec<f64>>,
    pub(super) capped: Vec<Vec<bool>>,
}

/// Validation SSE of every candidate `i` on its folds `want[i]` (NaN elsewhere), one task per
/// (fold, gamma) that has any; with `budgeted` (a halving rung) each warm-started SMO solve
/// stops at its budget ([`RUNG_BUDGET_FACTOR`]). New solutions are added to `warm` in task
/// order; `observer` hears of every finished solve.
#[allow(clippy::too_many_arguments)]
pub(super) fn score(
    base: &SvrParams,
    cands: &[Candidate],
    folds: &[Fold],
    prepared: &[PreparedFold],
    want: &[Vec<usize>],
    budgeted: bool,
    y: ArrayView1<f64>,
    warm: &mut WarmStarts,
    counts: &mut Counts,
    observer: &dyn crate::FitObserver,
) -> Result<Scored, ModelError> {
    // Every candidate's parameters are checked before any work starts.
    let params: Vec<SvrParams> = cands
        .iter()
        .map(|cand| {
            let p = SvrParams {
                c: cand.c,
                gamma: cand.gamma,
                epsilon: cand.epsilon,
                ..base.clone()
            };
            p.check_ref().map(|_| p)
        })
        .collect::<Result<_, _>>()?;
    // Gammas in order of first appearance; within a task, increasing C then epsilon.
    let mut gammas: Vec<f64> = Vec::new();
    for c in cands {
        if !gammas.iter().any(|g| g.to_bits() == c.gamma.to_bits()) {
            gammas.push(c.gamma);
        }
    }
    let mut tasks = Vec::new();
    for fold in 0..folds.len() {
        for &gamma in &gammas {
            let mut idx: Vec<usize> = (0..cands.len())
                .filter(|&i| cands[i].gamma.to_bits() == gamma.to_bits() && want[i].contains(&fold))
                .collect();
            if idx.is_empty() {
                continue;
            }
            idx.sort_by(|&a, &b| {
                cands[a]
                    .c
                    .total_cmp(&cands[b].c)
                    .then(cands[a].epsilon.total_cmp(&cands[b].epsilon))
                    .then(a.cmp(&b))
            });
            tasks.push(Task {
                fold,
                gamma,
                cands: idx,
            });
        }
    }
    let y_valid: Vec<Vec<f64>> = folds
        .iter()
        .map(|f| f.valid.clone().map(|i| y[i]).collect())
        .collect();
    let warm_ref = &*warm;
    counts.total += want.iter().map(Vec::len).sum::<usize>();
    let (before, total) = (counts.done, counts.total);
    observer.search_progress(before, total);
    let finished = std::sync::atomic::AtomicUsize::new(before);
    let tick = |k: usize| {
        let d = finished.fetch_add(k, std::sync::atomic::Ordering::Relaxed) + k;
        observer.search_progress(d, total);
    };
    let order = longest_first(&tasks, cands);
    let done: Vec<TaskResult> = run_in_order(&tasks, &order, |t| {
        let fold = &prepared[t.fold];
        let yv = &y_valid[t.fold];
        let r = if uses_smo(base, fold.0.nrows()) {
            run_smo_task(t, &params, fold, yv, warm_ref, budgeted)
        } else {
            run_fit_task(t, &params, fold, yv)
        };
        tick(t.cands.len());
        r
    });
    counts.done = total;
    let mut sse = vec![vec![f64::NAN; folds.len()]; cands.len()];
    let mut capped = vec![vec![false; folds.len()]; cands.len()];
    for (t, r) in tasks.iter().zip(done) {
        for (ci, s, solved) in r? {
            sse[ci][t.fold] = s;
            if let Some(solved) = solved {
                capped[ci][t.fold] = solved.capped;
                warm.by_task
                    .entry((t.fold, t.gamma.to_bits()))
                    .or_default()
                    .push(solved);
            }
        }
    }
    Ok(Scored { sse, capped })
}

/// The tasks' indices in decreasing estimated cost. SMO's iterations grow with C and gamma
/// (on a 1500-row search, a C = 424 solve took some 60 times the iterations of a C = 4.2 one,
/// and gamma 1.08 some 20 times those of gamma 0.004), so a task is estimated by
/// `sum over its candidates of C^0.8 (1 + gamma)`; ties keep the task order. Only when a task
/// starts depends on this, never what it computes.
fn longest_first(tasks: &[Task], cands: &[Candidate]) -> Vec<usize> {
    let cost: Vec<f64> = tasks
        .iter()
        .map(|t| {
            t.cands
                .iter()
                .map(|&i| cands[i].c.powf(0.8) * (1.0 + cands[i].gamma))
                .sum()
        })
        .collect();
    let mut order: Vec<usize> = (0..tasks.len()).collect();
    order.sort_by(|&a, &b| cost[b].total_cmp(&cost[a]).then(a.cmp(&b)));
    order
}

/// Runs `f` on every item, starting them in `order` as rayon threads become free (longest
/// first: a long task started last would leave the other threads idle at a round's end); each
/// result is stored at its item's index, so the output does not depend on scheduling.
fn run_in_order<T: Sync, R: Send>(
    items: &[T],
    order: &[usize],
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    let workers = rayon::current_num_threads().clamp(1, items.len().max(1));
    rayon::scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some((i, item)) = order.get(k).and_then(|&i| Some((i, items.get(i)?))) else {
                    break;
                };
                let r = f(item);
                if let Ok(mut o) = out.lock() {
                    o[i] = Some(r);
                }
            });
        }
    });
    out.into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect()
}

/// A task's scores: (candidate index, validation SSE, the solution kept for warm starts).
type TaskResult = Result<Vec<(usize, f64, Option<Solved>)>, ModelError>;

/// The own SMO on one shared kernel, warm-started along the task's candidates.
fn run_smo_task(
    t: &Task,
    params: &[SvrParams],
    fold: &PreparedFold,
    y_valid: &[f64],
    warm: &WarmStarts,
    budgeted: bool,
) -> TaskResult {
    let (zt, yt, zv, _) = fold;
    let zt_std = zt.as_standard_layout();
    let flat = zt_std.as_slice().unwrap_or(&[]);
    let n = zt.nrows();
    let budget = params[t.cands[0]].cache_mib.saturating_mul(1 << 20);
    let mut kernel = RbfKernel::new(flat, zt.ncols(), t.gamma, budget, false);
    let cross = cross_kernel(zv, zt, t.gamma, budget);
    let earlier = warm
        .by_task
        .get(&(t.fold, t.gamma.to_bits()))
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    let mut here: Vec<Solved> = Vec::with_capacity(t.cands.len());
    // This task's solutions' final gradients (16 n bytes each, dropped with the task): a
    // start from one of them skips recomputing the gradient (smo::Start::Solved).
    let mut grads: Vec<smo::Gradients> = Vec::with_capacity(t.cands.len());
    let mut out = Vec::with_capacity(t.cands.len());
    for &ci in &t.cands {
        let p = &params[ci];
        // Solutions of this round come after the earlier rounds' (ties go to the earlier).
        let start = if warm.enabled {
            pick_start(earlier.iter().chain(&here), p.c, p.epsilon)
        } else {
            None
        };
        let limit = 10_000_000usize.max(100 * 2 * n);
        // A rung solve's budget: RUNG_BUDGET_FACTOR times its start's iterations.
        let max_iter = match start {
            Some(from) if budgeted => (RUNG_BUDGET_FACTOR * from.iterations)
                .max(RUNG_BUDGET_MIN_PER_ROW * n)
                .min(limit),
            _ => limit,
        };
        let settings = SmoSettings {
            c: p.c,
            epsilon: p.epsilon,
            gamma: p.gamma,
            tol: p.tol,
            cache_bytes: budget,
            shrinking: p.shrinking,
            parallel_rows: false,
            max_iter,
        };
        let from_here = start.and_then(|from| here.iter().position(|h| std::ptr::eq(h, from)));
        let smo_start = match (start, from_here) {
            (Some(from), Some(k)) => Some(smo::Start::Solved {
                coef: &from.coef,
                grads: &grads[k],
                c: from.c,
            }),
            (Some(from), None) => Some(smo::Start::Coef(&from.coef)),
            (None, _) => None,
        };
        let sol = smo::solve_with(&mut kernel, yt, &settings, smo_start);
        let s = validation_sse(
            &sol.coef,
            sol.bias,
            p.gamma,
            fold,
            cross.as_deref(),
            y_valid,
        );
        here.push(Solved {
            c: p.c,
            epsilon: p.epsilon,
            coef: sol.coef,
            iterations: sol.iterations,
            capped: sol.reached_max_iter && max_iter < limit,
        });
        grads.push(sol.grads);
        out.push((ci, s, None));
    }
    // Hand the solutions back for later rounds, in the order solved.
    for (o, s) in out.iter_mut().zip(here) {
        o.2 = Some(s);
    }
    Ok(out)
}

/// Candidates fitted one by one (linfa, for small folds under `auto`).
fn run_fit_task(
    t: &Task,
    params: &[SvrParams],
    fold: &PreparedFold,
    y_valid: &[f64],
) -> TaskResult {
    let (zt, yt, zv, st) = fold;
    t.cands
        .iter()
        .map(|&ci| {
            let model = params[ci].clone().check()?.fit_standardized(
                zt.view(),
                ArrayView1::from(yt.as_slice()),
                st.clone(),
                false,
            )?;
            let pred = model.predict_standardized(zv.view());
            let s = pred
                .iter()
                .zip(y_valid)
                .map(|(p, t)| (p - t) * (p - t))
                .sum::<f64>();
            Ok((ci, s, None))
        })
        .collect()
}

/// A fold's standardized training rows, training targets, standardized validation rows and
/// the standardizer fitted on its training rows.
type PreparedFold = (Array2<f64>, Vec<f64>, Array2<f64>, Standardizer);

fn select_rows(x: ArrayView2<f64>, rows: &[usize]) -> Array2<f64> {
    x.select(Axis(0), rows)
}

/// Per-fold standardized data, the standardizer fitted on the fold's training rows only.
fn prepare_folds(
    folds: &[Fold],
    x: ArrayView2<f64>,
    feature_names: &[String],
    y: ArrayView1<f64>,
) -> Result<Vec<PreparedFold>, ModelError> {
    folds
        .iter()
        .map(|f| {
            let xt = select_rows(x, &f.train);
            let st = Standardizer::fit(xt.view(), feature_names)?;
            let zt = st.transform(xt.view());
            let yt: Vec<f64> = f.train.iter().map(|&i| y[i]).collect();
            let zv = st.transform(x.slice(ndarray::s![f.valid.clone(), ..]));
            Ok((zt, yt, zv, st))
        })
        .collect()
}

/// One search's folds, prepared data and solver state, shared by its rounds.
struct Search<'a, 'y, 'o> {
    base: &'a SvrParams,
    pruning: Pruning,
    folds: Vec<Fold>,
    prepared: Vec<PreparedFold>,
    y: ArrayView1<'y, f64>,
    warm: WarmStarts,
    counts: Counts,
    observer: &'o dyn crate::FitObserver,
}

impl Search<'_, '_, '_> {
    fn k(&self) -> usize {
        self.folds.len()
    }

    /// Every candidate on the folds `ids`.
    fn score(
        &mut self,
        cands: &[Candidate],
        ids: &[usize],
        budgeted: bool,
    ) -> Result<Scored, ModelError> {
        let want = vec![ids.to_vec(); cands.len()];
        self.score_on(cands, &want, budgeted)
    }

    /// Candidate `i` on its folds `want[i]`, all in one parallel batch.
    fn score_on(
        &mut self,
        cands: &[Candidate],
        want: &[Vec<usize>],
        budgeted: bool,
    ) -> Result<Scored, ModelError> {
        score(
            self.base,
            cands,
            &self.folds,
            &self.prepared,
            want,
            budgeted,
            self.y,
            &mut self.warm,
            &mut self.counts,
            self.observer,
        )
    }

    /// A candidate's table row from its SSEs on the folds `ids` (`capped[f]`: fold f's solve
    /// stopped at its budget).
    fn row(&self, cand: &Candidate, sse: &[f64], ids: &[usize], capped: &[bool]) -> CvRow {
        let (mut tot, mut cnt) = (0.0, 0usize);
        let mut fold_rmse = Vec::with_capacity(ids.len());
        for &f in ids {
            let len = self.folds[f].valid.len();
            fold_rmse.push((sse[f] / len as f64).sqrt());
            tot += sse[f];
            cnt += len;
        }
        CvRow {
            candidate: *cand,
            fold_rmse,
            rmse: (tot / cnt.max(1) as f64).sqrt(),
            scored_folds: ids.to_vec(),
            capped_folds: ids.iter().copied().filter(|&f| capped[f]).collect(),
        }
    }

    /// One round's table rows: every candidate on every fold, or a halving round.
    fn round(&mut self, cands: &[Candidate]) -> Result<Vec<CvRow>, ModelError> {
        let k = self.k();
        if self.pruning == Pruning::Halving && cands.len() >= PRUNE_MIN_CANDIDATES && k >= 3 {
            return self.halving_round(cands);
        }
        let all: Vec<usize> = (0..k).collect();
        let r = self.score(cands, &all, false)?;
        let none = vec![false; k];
        Ok(cands
            .iter()
            .zip(&r.sse)
            .map(|(c, s)| self.row(c, s, &all, &none))
            .collect())
    }

    /// The rung: every candidate on two folds, each solve within its budget; then the best
    /// third (at least [`RUNG_KEEP`]) on the rest, their rung solves that stopped at the
    /// budget finished in the same batch.
    fn halving_round(&mut self, cands: &[Candidate]) -> Result<Vec<CvRow>, ModelError> {
        let k = self.k();
        let rung = rung_folds(k);
        let r0 = self.score(cands, &rung, true)?;
        let mut table: Vec<CvRow> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| self.row(c, &r0.sse[i], &rung, &r0.capped[i]))
            .collect();
        let mut order: Vec<usize> = (0..cands.len()).collect();
        order.sort_by(|&a, &b| table[a].rmse.total_cmp(&table[b].rmse).then(a.cmp(&b)));
        let mut keep: Vec<usize> = order[..cands.len().div_ceil(3).max(RUNG_KEEP)].to_vec();
        keep.sort_unstable();
        let mut sse = r0.sse;
        self.finish_survivors(cands, &keep, &rung, &mut sse, &r0.capped)?;
        let all: Vec<usize> = (0..k).collect();
        let none = vec![false; k];
        for &i in &keep {
            table[i] = self.row(&cands[i], &sse[i], &all, &none);
        }
        Ok(table)
    }

    /// Scores the survivors `keep` on the folds the rung did not reach and finishes their
    /// rung solves that stopped at the budget (each continued from the point it stopped at:
    /// its own solution is its nearest warm start), all in one parallel batch. Finishing them
    /// fold by fold, after the rest, left one core idle: one (fold, gamma) task at a time.
    fn finish_survivors(
        &mut self,
        cands: &[Candidate],
        keep: &[usize],
        rung: &[usize],
        sse: &mut [Vec<f64>],
        capped: &[Vec<bool>],
    ) -> Result<(), ModelError> {
        let kept: Vec<Candidate> = keep.iter().map(|&i| cands[i]).collect();
        let want: Vec<Vec<usize>> = keep
            .iter()
            .map(|&i| {
                (0..self.k())
                    .filter(|f| !rung.contains(f) || capped[i][*f])
                    .collect()
            })
            .collect();
        let r = self.score_on(&kept, &want, false)?;
        for (q, &i) in keep.iter().enumerate() {
            for &f in &want[q] {
                sse[i][f] = r.sse[q][f];
            }
        }
        Ok(())
    }
}

/// The complete row of lowest RMSE (the first on ties); 0 when none is complete.
fn best(table: &[CvRow], k: usize) -> usize {
    table
        .iter()
        .enumerate()
        .filter(|(_, r)| r.complete(k))
        .min_by(|a, b| a.1.rmse.total_cmp(&b.1.rmse).then(a.0.cmp(&b.0)))
        .map(|(i, _)| i)
        .unwrap_or(0)
}

/// Runs the search and returns the report (the caller refits the chosen candidate on all rows).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_search(
    base: &SvrParams,
    spec: &SearchSpec,
    x: ArrayView2<f64>,
    feature_names: &[String],
    y: ArrayView1<f64>,
    t_ns: Option<&[i64]>,
    defaults: SvrDefaults,
    observer: &dyn crate::FitObserver,
) -> Result<SearchReport, ModelError> {
    let folds = blocked_folds(x.nrows(), &spec.cv, t_ns)?;
    let cands = candidates(spec, &defaults)?;
    let prepared = prepare_folds(&folds, x, feature_names, y)?;
    let mut search = Search {
        base,
        pruning: spec.pruning,
        folds,
        prepared,
        y,
        warm: WarmStarts::default(),
        counts: Counts::default(),
        observer,
    };
    let k = search.k();
    let mut table = search.round(&cands)?;
    if spec.method == SearchMethod::Grid {
        // Default axes grow while the best candidate sits on their edge; each round scores
        // only the combinations not scored yet, appended in generation order.
        let mut axes = grid_axes(spec, &defaults);
        while let Some(b) = table.get(best(&table, k)).map(|r| r.candidate) {
            if !grow_at_edges(&mut axes, &b) {
                break;
            }
            let new: Vec<Candidate> = cross(&axes)
                .into_iter()
                .filter(|c| !table.iter().any(|r| r.candidate == *c))
                .collect();
            table.extend(search.round(&new)?);
        }
    }
    let chosen = best(&table, k);
    Ok(SearchReport {
        spec: spec.clone(),
        defaults,
        folds: search
            .folds
            .iter()
            .map(|f| FoldSummary {
                valid_start: f.valid.start,
                valid_end: f.valid.end,
                train_rows: f.train.len(),
            })
            .collect(),
        table,
        chosen,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cv::{blocked_folds, CvSpec};
    use ndarray::Array1;

    /// 240 rows in time order: a slow drift in three smooth signals plus noise.
    fn data() -> (Array2<f64>, Array1<f64>, Vec<String>) {
        let n = 240;
        let mut state = 99u64;
        let mut unit = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let x = Array2::from_shape_fn((n, 3), |(i, k)| {
            let t = i as f64 / n as f64;
            (6.0 * t + k as f64).sin() + 0.1 * k as f64 * t + 0.05 * unit()
        });
        let y = Array1::from_shape_fn(n, |i| {
            let r = x.row(i);
            (1.5 * r[0]).tanh() + 0.4 * r[1] * r[2] + 0.03 * (unit() - 0.5)
        });
        (x, y, vec!["a".into(), "b".into(), "c".into()])
    }

    fn grid() -> Vec<Candidate> {
        let mut v = Vec::new();
        for c in [0.3, 3.0, 30.0] {
            for gamma in [0.1, 0.5] {
                for epsilon in [0.005, 0.02] {
                    v.push(Candidate { c, gamma, epsilon });
                }
            }
        }
        v
    }

    fn run(tol: f64, warm: &mut WarmStarts) -> Vec<Vec<f64>> {
        let (x, y, names) = data();
        let folds = blocked_folds(x.nrows(), &CvSpec::default(), None).unwrap();
        let prepared = super::prepare_folds(&folds, x.view(), &names, y.view()).unwrap();
        let mut base = SvrParams::new(1.0, 0.01, 0.5);
        base.tol = tol;
        let ids: Vec<usize> = (0..folds.len()).collect();
        score(
            &base,
            &grid(),
            &folds,
            &prepared,
            &vec![ids; grid().len()],
            false,
            y.view(),
            warm,
            &mut Counts::default(),
            &crate::NoObserver,
        )
        .unwrap()
        .sse
    }

    #[test]
    fn warm_started_scores_match_cold_ones_within_the_tolerance() {
        // Tight tolerance: both reach the same optimum, so the validation errors agree closely.
        // Less closely than the training-row decision values of the SMO tests (1e-6): on these
        // smooth, nearly collinear rows the kernel matrix is close to singular, so dual
        // coefficients that give the same training fit can differ, and held-out rows read
        // that difference (measured: 1.8e-4 relative at worst).
        let cold = run(1e-7, &mut WarmStarts::cold());
        let warm = run(1e-7, &mut WarmStarts::default());
        let worst = cold
            .iter()
            .flatten()
            .zip(warm.iter().flatten())
            .map(|(a, b)| (a - b).abs() / a.abs().max(1e-12))
            .fold(0.0f64, f64::max);
        assert!(worst <= 1e-3, "worst relative SSE gap {worst:e}");
        // The default tolerance (1e-3): both stop anywhere within it of the optimum, and a
        // held-out RMSE reads that freedom; measured here up to 3.4 % apart (pooled RMSE).
        let cold = run(1e-3, &mut WarmStarts::cold());
        let warm = run(1e-3, &mut WarmStarts::default());
        let rmse = |v: &[Vec<f64>]| {
            v.iter()
                .map(|r| r.iter().sum::<f64>().sqrt())
                .collect::<Vec<_>>()
        };
        for (a, b) in rmse(&cold).iter().zip(rmse(&warm)) {
            assert!((a - b).abs() <= 0.05 * a, "cold {a} warm {b}");
        }
    }

    #[test]
    fn warm_starts_carry_over_rounds_and_scores_do_not_depend_on_threads() {
        let in_pool = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut warm = WarmStarts::default();
                    let first = run(1e-3, &mut warm);
                    // A second round on the same store starts from the first round's solutions.
                    let second = run(1e-3, &mut warm);
                    (
                        first,
                        second,
                        warm.by_task.values().map(Vec::len).sum::<usize>(),
                    )
                })
        };
        let (a1, a2, kept) = in_pool(1);
        let (b1, b2, _) = in_pool(2);
        let bits = |v: &[Vec<f64>]| v.iter().flatten().map(|s| s.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a1), bits(&b1));
        assert_eq!(bits(&a2), bits(&b2));
        assert_eq!(kept, 2 * grid().len() * 5);
    }

    #[test]
    fn the_cross_kernel_is_kernel_value_bit_for_bit() {
        let (x, _, _) = data();
        let zt = x.slice(ndarray::s![..150, ..]).to_owned();
        let zv = x.slice(ndarray::s![150..190, ..]).to_owned();
        let k = cross_kernel(&zv, &zt, 0.37, usize::MAX).expect("within the budget");
        for (i, v) in zv.rows().into_iter().enumerate() {
            for (j, t) in zt.rows().into_iter().enumerate() {
                let want = kernel_value(v, t, 0.37);
                assert_eq!(k[i * 150 + j].to_bits(), want.to_bits(), "({i}, {j})");
            }
        }
        assert!(
            cross_kernel(&zv, &zt, 0.37, 1000).is_none(),
            "past the budget"
        );
    }

    #[test]
    fn pick_start_prefers_same_c_then_smaller_c_then_larger() {
        let s = |c: f64, epsilon: f64, capped: bool| Solved {
            c,
            epsilon,
            coef: vec![c, epsilon, capped as u8 as f64],
            iterations: 0,
            capped,
        };
        let solved = [
            s(10.0, 0.01, false),
            s(1.0, 0.02, false),
            s(100.0, 0.02, false),
            s(10.0, 0.04, false),
            s(3.0, 0.02, true),
            s(3.0, 0.02, false),
        ];
        let coef = |c: f64, e: f64| pick_start(&solved, c, e).map(|s| s.coef.as_slice());
        assert_eq!(coef(10.0, 0.03), Some(&[10.0, 0.04, 0.0][..]));
        assert_eq!(coef(30.0, 0.02), Some(&[10.0, 0.01, 0.0][..]));
        assert_eq!(coef(0.5, 0.02), Some(&[1.0, 0.02, 0.0][..]));
        // At equal distance a converged solve wins over one stopped at its budget.
        assert_eq!(coef(3.0, 0.02), Some(&[3.0, 0.02, 0.0][..]));
        assert!(pick_start(&solved[..0], 0.5, 0.02).is_none());
    }

    /// A halving search over decades of C: the rung's expensive solves stop at their budget,
    /// only candidates whose every solve reached the optimum are complete, the chosen one is
    /// among them, and a kept candidate's capped rung solves were finished.
    #[test]
    fn rung_solves_stop_at_their_budget_and_only_finished_candidates_are_chosen() {
        let (x, y, names) = data();
        let mut base = SvrParams::new(1.0, 0.01, 0.5);
        base.solver = SolverChoice::Smo;
        let spec = SearchSpec {
            c: Some(vec![0.1, 1.0, 10.0, 100.0]),
            gamma: Some(vec![0.5, 2.0]),
            epsilon: Some(vec![0.005]),
            ..SearchSpec::default()
        };
        let d = SvrDefaults {
            c: 1.0,
            gamma: 0.5,
            epsilon: 0.01,
        };
        let search = |spec: &SearchSpec| {
            run_search(
                &base,
                spec,
                x.view(),
                &names,
                y.view(),
                None,
                d,
                &crate::NoObserver,
            )
            .unwrap()
        };
        let r = search(&spec);
        let k = r.folds.len();
        assert!(r.table.iter().any(|row| !row.capped_folds.is_empty()));
        for row in &r.table {
            assert!(row
                .capped_folds
                .iter()
                .all(|f| row.scored_folds.contains(f)));
            if row.folds_scored(k) == k {
                assert!(row.capped_folds.is_empty(), "{row:?}");
            }
        }
        assert!(r.table[r.chosen].complete(k));
        // Without pruning nothing is capped, and the same folds give the chosen candidate's
        // scores to within the solver's tolerance.
        let full = SearchSpec {
            pruning: Pruning::None,
            ..spec
        };
        let f = search(&full);
        assert!(f.table.iter().all(|row| row.capped_folds.is_empty()));
        let same = f
            .table
            .iter()
            .find(|row| row.candidate == r.table[r.chosen].candidate)
            .unwrap();
        let gap = (same.rmse - r.table[r.chosen].rmse).abs() / same.rmse;
        assert!(gap < 0.05, "{} vs {}", same.rmse, r.table[r.chosen].rmse);
    }

    #[test]
    fn tasks_start_longest_first_and_results_keep_the_task_order() {
        let cand = |c: f64, gamma: f64| Candidate {
            c,
            gamma,
            epsilon: 0.01,
        };
        let cands = vec![cand(1.0, 0.1), cand(100.0, 0.1), cand(10.0, 1.0)];
        let task = |fold: usize, cands: Vec<usize>| Task {
            fold,
            gamma: 0.1,
            cands,
        };
        // Costs: 1; 1 + 100^0.8; 10^0.8 * 2; 1 (a tie with the first keeps the task order).
        let tasks = vec![
            task(0, vec![0]),
            task(1, vec![0, 1]),
            task(2, vec![2]),
            task(3, vec![0]),
        ];
        assert_eq!(longest_first(&tasks, &cands), vec![1, 2, 0, 3]);
        let order = [3, 1, 0, 2];
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let out = pool.install(|| run_in_order(&tasks, &order, |t| t.fold * 10));
            assert_eq!(out, vec![0, 10, 20, 30], "{threads} threads");
        }
    }
}
