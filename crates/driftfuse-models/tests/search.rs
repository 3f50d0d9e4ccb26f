mod common;

use common::nonlinear;
use driftfuse_models::{
    blocked_folds, candidates, data_driven_defaults, rung_folds, Pruning, SearchMethod, SvrDefaults,
};
use driftfuse_models::{CvSpec, FittedModel, Model, ModelError, SearchSpec, SolverChoice, SvrSpec};

#[test]
fn folds_are_contiguous_disjoint_and_guarded() {
    for n in [30, 97, 500] {
        for folds in [2, 3, 5, 7] {
            for guard in [0, 1, 4] {
                let cv = CvSpec {
                    folds,
                    guard_rows: guard,
                    guard_ns: None,
                };
                let fs = blocked_folds(n, &cv, None).unwrap();
                assert_eq!(fs.len(), folds);
                // validation blocks tile 0..n, in order, without overlap
                let mut next = 0;
                for f in &fs {
                    assert_eq!(f.valid.start, next);
                    assert!(f.valid.end > f.valid.start);
                    next = f.valid.end;
                    for &i in &f.train {
                        assert!(
                            !f.valid.contains(&i),
                            "training row {i} inside validation {:?}",
                            f.valid
                        );
                        let dist = if i < f.valid.start {
                            f.valid.start - i
                        } else {
                            i + 1 - f.valid.end
                        };
                        assert!(
                            dist > guard,
                            "row {i} within guard {guard} of {:?}",
                            f.valid
                        );
                    }
                    // nothing beyond the guard is lost
                    let expect = (0..n)
                        .filter(|&i| i + guard < f.valid.start || i >= f.valid.end + guard)
                        .count();
                    assert_eq!(f.train.len(), expect);
                }
                assert_eq!(next, n);
            }
        }
    }
}

#[test]
fn time_guard_uses_timestamps() {
    // rows every 10 s, with a 100 s hole after row 49
    let t: Vec<i64> = (0..100)
        .map(|i| i * 10_000_000_000 + if i >= 50 { 100_000_000_000 } else { 0 })
        .collect();
    let cv = CvSpec {
        folds: 4,
        guard_rows: 0,
        guard_ns: Some(35_000_000_000),
    };
    let fs = blocked_folds(100, &cv, Some(&t)).unwrap();
    for f in &fs {
        let (t0, t1) = (t[f.valid.start], t[f.valid.end - 1]);
        for &i in &f.train {
            assert!(t[i] < t0 - 35_000_000_000 || t[i] > t1 + 35_000_000_000);
        }
    }
    // fold 1 = rows 25..50: with the hole, row 50 (t = 600 s) is > 35 s after row 49 (490 s)
    assert!(fs[1].train.contains(&50));
    assert!(fs[1].train.contains(&21), "t = 210 s < 250 s - 35 s");
    assert!(!fs[1].train.contains(&22), "t = 220 s is inside the guard");
    let e = blocked_folds(100, &cv, None).unwrap_err();
    assert!(e.to_string().contains("timestamps"), "{e}");
    let mut bad = t.clone();
    bad.swap(3, 4);
    assert!(blocked_folds(100, &cv, Some(&bad)).is_err());
    assert!(matches!(
        blocked_folds(5, &CvSpec::default(), None),
        Err(ModelError::TooFewRows { .. })
    ));
}

#[test]
fn candidates_grid_and_random() {
    let d = SvrDefaults {
        c: 2.0,
        gamma: 0.5,
        epsilon: 0.01,
    };
    let grid = SearchSpec {
        method: SearchMethod::Grid,
        c: Some(vec![1.0, 10.0]),
        gamma: None,
        epsilon: Some(vec![0.0]),
        candidates: None,
        seed: None,
        cv: CvSpec::default(),
        pruning: Default::default(),
    };
    let g = candidates(&grid, &d).unwrap();
    assert_eq!(g.len(), 2 * 3);
    assert_eq!(g[1].gamma, 0.5);
    let random = SearchSpec {
        method: SearchMethod::Random,
        c: None,
        epsilon: None,
        candidates: Some(50),
        seed: Some(1),
        ..grid.clone()
    };
    let a = candidates(&random, &d).unwrap();
    let b = candidates(&random, &d).unwrap();
    assert_eq!(a, b, "same seed, same candidates");
    for c in &a {
        assert!((0.02..=200.0).contains(&c.c) && (0.05..=5.0).contains(&c.gamma));
    }
    let other = candidates(
        &SearchSpec {
            seed: Some(2),
            ..random.clone()
        },
        &d,
    )
    .unwrap();
    assert_ne!(a, other);
    let e = candidates(
        &SearchSpec {
            gamma: Some(vec![1.0, 0.1]),
            ..random
        },
        &d,
    )
    .unwrap_err();
    assert!(e.to_string().contains("low <= high"), "{e}");
}

#[test]
fn defaults_are_sane() {
    let (x, _, _) = nonlinear(300, 2, 0.1, 31);
    let z = (&x - &x.mean_axis(ndarray::Axis(0)).unwrap()) / &x.std_axis(ndarray::Axis(0), 0.0);
    // a smooth series in time order plus white noise of std 0.1
    let mut r = common::Lcg(5);
    let y = ndarray::Array1::from_shape_fn(300, |i| (i as f64 / 50.0).sin() + 0.1 * r.normal());
    let d = data_driven_defaults(z.view(), y.view());
    assert!(d.c > 1.5 && d.c < 3.0, "{d:?}");
    // 2-d standardized uniform: mean |z_i - z_j|^2 = 4, the median is smaller
    assert!(d.gamma > 0.25 && d.gamma < 0.4, "{d:?}");
    // eps = 3 sigma sqrt(ln n / n) = 0.041 for sigma = 0.1
    assert!((d.epsilon - 0.041).abs() < 0.01, "{d:?}");
}

#[test]
fn search_is_deterministic_across_thread_counts_and_picks_the_best() {
    let (x, y, n) = nonlinear(240, 3, 0.05, 32);
    let spec = SvrSpec {
        solver: SolverChoice::Smo,
        search: Some(SearchSpec {
            method: SearchMethod::Grid,
            c: Some(vec![0.1, 10.0]),
            gamma: Some(vec![0.05, 0.5]),
            epsilon: Some(vec![0.01]),
            candidates: None,
            seed: None,
            cv: CvSpec {
                folds: 4,
                guard_rows: 3,
                guard_ns: None,
            },
            pruning: Default::default(),
        }),
        ..Default::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| spec.fit(x.view(), &n, y.view()).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.to_json().unwrap(), b.to_json().unwrap());
    let FittedModel::Svr(m) = a else { panic!() };
    let r = m.search().unwrap();
    assert_eq!(r.table.len(), 4);
    let best = r
        .table
        .iter()
        .map(|row| row.rmse)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(r.table[r.chosen].rmse, best);
    assert_eq!(m.params().c, r.table[r.chosen].candidate.c);
    assert_eq!(r.folds.len(), 4);
    // C = 10 with gamma 0.5 should beat the heavily regularised C = 0.1
    assert!(r.table[r.chosen].candidate.c == 10.0, "{:?}", r.table);
}

#[test]
fn default_grown_search_is_bit_identical_on_one_and_two_threads() {
    // The default grid (grown at its edges, warm-started SMO per fold and gamma): every score
    // and the choice must not depend on the thread count.
    let (x, y, n) = nonlinear(150, 3, 0.05, 33);
    let spec = SvrSpec {
        solver: SolverChoice::Smo,
        search: Some(SearchSpec::default()),
        ..Default::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| spec.fit(x.view(), &n, y.view()).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.to_json().unwrap(), b.to_json().unwrap());
    let FittedModel::Svr(m) = a else { panic!() };
    assert!(m.search().unwrap().table.len() >= 27);
}

/// The observer hears every (candidate, fold) solve of a search that grows past its edges, in
/// a count that only rises and ends at the table's size; the fit is the plain fit's.
#[test]
fn a_search_reports_its_progress_and_the_fit_is_unchanged() {
    use std::sync::Mutex;
    struct Log(Mutex<Vec<(usize, usize)>>);
    impl driftfuse_models::FitObserver for Log {
        fn search_progress(&self, done: usize, total: usize) {
            self.0.lock().unwrap().push((done, total));
        }
    }
    let (x, y, n) = nonlinear(200, 2, 0.05, 9);
    let spec = SvrSpec {
        solver: SolverChoice::Smo,
        search: Some(SearchSpec {
            cv: CvSpec {
                folds: 3,
                guard_rows: 0,
                guard_ns: None,
            },
            ..SearchSpec::default()
        }),
        ..Default::default()
    };
    let log = Log(Mutex::new(Vec::new()));
    let observed = spec
        .fit_observed(x.view(), &n, y.view(), None, &log)
        .unwrap();
    assert_eq!(
        observed.to_json().unwrap(),
        spec.fit(x.view(), &n, y.view()).unwrap().to_json().unwrap()
    );
    let FittedModel::Svr(m) = observed else {
        panic!()
    };
    // Pruned candidates stop at the rung's folds.
    let solves: usize = m
        .search()
        .unwrap()
        .table
        .iter()
        .map(|r| r.scored_folds.len())
        .sum();
    assert!(
        solves < m.search().unwrap().table.len() * 3,
        "halving pruned nothing"
    );
    let mut ticks = log.0.into_inner().unwrap();
    assert!(ticks.len() >= 2, "{ticks:?}");
    ticks.sort();
    let last = *ticks.last().unwrap();
    // Every solve is counted: the table's scores and the rung solves that stopped at their
    // budget and were finished for a kept candidate.
    assert_eq!(last.0, last.1);
    assert!(last.0 >= solves, "{last:?} < {solves}");
    assert!(ticks.iter().all(|&(d, t)| d <= t && t <= last.1));
}

/// Successive halving: every candidate is scored on the rung's two folds, the best third on
/// all five; only complete candidates are chosen; the winner without pruning survives the rung
/// here, so both searches choose the same candidate.
#[test]
fn halving_scores_the_best_third_on_every_fold_and_keeps_the_winner() {
    let (x, y, n) = nonlinear(300, 3, 0.05, 5);
    let search = |pruning| SvrSpec {
        solver: SolverChoice::Smo,
        search: Some(SearchSpec {
            c: Some(vec![0.3, 3.0, 30.0]),
            gamma: Some(vec![0.03, 0.3, 3.0]),
            epsilon: Some(vec![0.01, 0.1]),
            pruning,
            ..SearchSpec::default()
        }),
        ..Default::default()
    };
    let report = |pruning| {
        let FittedModel::Svr(m) = search(pruning).fit(x.view(), &n, y.view()).unwrap() else {
            panic!()
        };
        m.search().unwrap().clone()
    };
    let (h, full) = (report(Pruning::Halving), report(Pruning::None));
    assert_eq!(rung_folds(5), vec![1, 3]);
    assert_eq!(h.table.len(), 18);
    let complete: Vec<_> = h.table.iter().filter(|r| r.complete(5)).collect();
    assert_eq!(complete.len(), 6);
    for r in h.table.iter().filter(|r| !r.complete(5)) {
        assert_eq!(r.scored_folds, vec![1, 3]);
        assert_eq!(r.fold_rmse.len(), 2);
    }
    assert!(h.table[h.chosen].complete(5));
    assert!(complete.iter().all(|r| h.table[h.chosen].rmse <= r.rmse));
    assert!(full.table.iter().all(|r| r.scored_folds.len() == 5));
    assert_eq!(
        h.table[h.chosen].candidate,
        full.table[full.chosen].candidate
    );
    // The same candidate; its score moves only by where the SMO was warm-started from (the
    // pruned search solved fewer neighbours first), within the solver's tolerance.
    let (a, b) = (h.table[h.chosen].rmse, full.table[full.chosen].rmse);
    assert!((a - b).abs() < 0.01 * b, "{a} vs {b}");
}
