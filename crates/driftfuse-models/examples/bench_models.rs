//! SVR fit-time benchmark: own SMO vs linfa-svm on the same data, n = 1000, 3000, 6000, d = 5,
//! C = 10, epsilon = 0.01, gamma = 0.2 (standardized features), tol = 1e-3.
//!
//! `cargo run --release -p driftfuse-models --example bench_models [-- --linfa-max N] [--csv-dir DIR]`
//!
//! `--linfa-max` (default 3000) skips linfa above that n (it took 141 s at n = 6000 here).
//! `--search N` also times the default 27-candidate grid search with 5 blocked folds at n = N.
//! `--csv-dir DIR` writes each data set as `DIR/svr_n<N>_{train,test}.csv` (x0..x4,y) so that
//! `examples/bench_libsvm.py DIR` can time scikit-learn's libsvm on identical data.
//!
//! Measured 2026-12-24 on the 2-core dev machine (load ~1.7), fit seconds, test RMSE
//! (`--linfa-max 0 --csv-dir D`, then `bench_libsvm.py D`):
//! n = 1000: smo 0.051, libsvm (scikit-learn 1.9.1) 0.216, both 0.1408;
//! n = 3000: smo 0.410, libsvm 1.416, both 0.1158;
//! n = 6000: smo 1.459, libsvm 4.892, both 0.1090 (0.24-0.30 x libsvm's time).
//! On 2026-12-12 (load ~2.5): smo 0.191 / 0.929 / 3.73, linfa 0.962 / 19.5 / -, libsvm 0.203 /
//! 1.565 / 6.52.

use std::time::Instant;

use driftfuse_models::{SolverChoice, SvrParams};
use ndarray::{Array1, Array2};

struct Lcg(u64);
impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.unit().max(1e-300), self.unit());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

fn data(n: usize, seed: u64) -> (Array2<f64>, Array1<f64>) {
    let mut r = Lcg(seed);
    let x = Array2::from_shape_fn((n, 5), |_| 4.0 * r.unit() - 2.0);
    let y = Array1::from_shape_fn(n, |i| {
        let v = x.row(i);
        (1.5 * v[0]).sin() * v[1].cos()
            + 0.5 * (v[2] * v[2] - 1.0)
            + 0.3 * v[3] * v[4]
            + 0.1 * r.normal()
    });
    (x, y)
}

fn write_csv(path: &str, x: &Array2<f64>, y: &Array1<f64>) -> std::io::Result<()> {
    let mut s = String::from("x0,x1,x2,x3,x4,y\n");
    for (row, t) in x.outer_iter().zip(y) {
        for v in row {
            s.push_str(&format!("{v:?},"));
        }
        s.push_str(&format!("{t:?}\n"));
    }
    std::fs::write(path, s)
}

fn rmse(a: &Array1<f64>, b: &Array1<f64>) -> f64 {
    (a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>() / a.len() as f64).sqrt()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let opt = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let linfa_max: usize = opt("--linfa-max")
        .map(|v| v.parse())
        .transpose()?
        .unwrap_or(3000);
    let csv_dir = opt("--csv-dir");
    let sizes: Vec<usize> = match opt("--sizes") {
        Some(s) => s.split(',').map(|v| v.parse()).collect::<Result<_, _>>()?,
        None => vec![1000, 3000, 6000],
    };
    let names: Vec<String> = (0..5).map(|k| format!("x{k}")).collect();
    let (xt, yt) = data(2000, 777);
    println!(
        "SVR fit, d = 5, C = 10, epsilon = 0.01, gamma = 0.2, tol = 1e-3, {} rayon threads",
        rayon::current_num_threads()
    );
    println!(
        "{:>6} {:>6} {:>10} {:>10} {:>11} {:>10} {:>10}",
        "n", "solver", "fit_s", "iters", "n_support", "rmse_trn", "rmse_test"
    );
    for &n in &sizes {
        let (x, y) = data(n, n as u64);
        if let Some(dir) = &csv_dir {
            write_csv(&format!("{dir}/svr_n{n}_train.csv"), &x, &y)?;
            write_csv(&format!("{dir}/svr_n{n}_test.csv"), &xt, &yt)?;
        }
        for solver in [SolverChoice::Smo, SolverChoice::Linfa] {
            if solver == SolverChoice::Linfa && n > linfa_max {
                println!("{n:>6} {:>6} {:>10}", "linfa", "skipped (n > --linfa-max)");
                continue;
            }
            let mut p = SvrParams::new(10.0, 0.01, 0.2);
            p.solver = solver;
            let t0 = Instant::now();
            let m = p.fit(x.view(), &names, y.view())?;
            let fit_s = t0.elapsed().as_secs_f64();
            let test = rmse(&m.predict(xt.view())?, &yt);
            let label = if solver == SolverChoice::Smo {
                "smo"
            } else {
                "linfa"
            };
            let iters = m
                .fit_info()
                .iterations
                .map(|i| i.to_string())
                .unwrap_or_else(|| "-".into());
            println!(
                "{n:>6} {label:>6} {fit_s:>10.3} {iters:>10} {:>11} {:>10.5} {test:>10.5}",
                m.fit_info().n_support,
                m.fit_info().rmse_train
            );
        }
    }
    if let Some(n) = opt("--search").map(|v| v.parse::<usize>()).transpose()? {
        use driftfuse_models::SearchMethod;
        use driftfuse_models::{CvSpec, Model, SearchSpec, SvrSpec};
        let (x, y) = data(n, n as u64);
        let spec = SvrSpec {
            solver: SolverChoice::Smo,
            search: Some(SearchSpec {
                method: SearchMethod::Grid,
                c: None,
                gamma: None,
                epsilon: None,
                candidates: None,
                seed: None,
                cv: CvSpec {
                    folds: 5,
                    guard_rows: 10,
                    guard_ns: None,
                },
                pruning: Default::default(),
            }),
            ..Default::default()
        };
        let t0 = Instant::now();
        let m = spec.fit(x.view(), &names, y.view())?;
        let d = m.describe();
        println!(
            "grid search n = {n}: 27 candidates x 5 folds + refit in {:.2} s; chosen C = {:.4}, gamma = {:.4}, epsilon = {:.4}, cv_rmse = {:.5}, test rmse = {:.5}",
            t0.elapsed().as_secs_f64(),
            d.hyperparameters["c"].as_f64().unwrap_or(f64::NAN),
            d.hyperparameters["gamma"].as_f64().unwrap_or(f64::NAN),
            d.hyperparameters["epsilon"].as_f64().unwrap_or(f64::NAN),
            d.metrics["cv_rmse"],
            rmse(&m.predict(xt.view())?, &yt)
        );
    }
    Ok(())
}
