//! Default SVR search benchmark (issue 21): a synthetic temperature-drift regression in time
//! order (3 features: temperature `T`, its slope `dT/dt` and a two-sensor gradient `ΔT`), fitted
//! with `SvrSpec { search: Some(SearchSpec::default()), .. }` (the grown default grid, 5 blocked
//! folds), then with the plain 27-candidate grid around the same data-driven centres.
//!
//! `cargo run --release -p driftfuse-models --example bench_search [-- --rows N] [--threads N] [--skip-default] [--skip-27] [--no-prune] [--grid-unpruned]`
//!
//! Prints wall time, candidates × folds, how many reached every fold (successive halving scores
//! the rest on the rung's two folds only) and the (candidate, fold) solves, the chosen C,
//! gamma, epsilon and CV RMSE for each, and the default's time over the grid's. `--no-prune`
//! runs both without pruning; `--grid-unpruned` also times the grid with every candidate on
//! every fold (the grid as issue 21 measured it, before pruning existed).

use std::time::Instant;

use driftfuse_models::{data_driven_defaults, SearchReport};
use driftfuse_models::{FittedModel, Model, SearchSpec, Standardizer, SvrSpec};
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

/// `n` rows, 10 s apart: a thermal profile of warm-ups, soaks and cool-downs; the bias (deg/h)
/// is a smooth nonlinear function of T, dT/dt and ΔT plus white noise.
fn data(n: usize, seed: u64) -> (Array2<f64>, Array1<f64>) {
    let mut r = Lcg(seed);
    let dt = 10.0;
    let mut x = Array2::zeros((n, 3));
    let mut y = Array1::zeros(n);
    let mut temp = 20.0;
    let mut case = 20.0;
    for i in 0..n {
        let t = i as f64 * dt;
        // Setpoint cycles 20 -> 60 -> -10 -> 40 over the run.
        let phase = (i * 4 / n.max(1)) % 4;
        let target = [60.0, -10.0, 40.0, 20.0][phase];
        let prev = temp;
        temp += (target - temp) * (dt / 900.0) + 0.02 * r.normal();
        case += (temp - case) * (dt / 300.0);
        let slope = (temp - prev) / dt * 60.0; // deg C per minute
        let grad = temp - case;
        x[[i, 0]] = temp;
        x[[i, 1]] = slope;
        x[[i, 2]] = grad;
        let u = (temp - 25.0) / 20.0;
        y[i] = 0.8 + 0.6 * u + 0.35 * u * u - 0.2 * (2.0 * u).sin()
            + 0.9 * (slope / 1.5).tanh()
            + 0.05 * grad
            + 0.002 * (t / 3600.0)
            + 0.03 * r.normal();
    }
    (x, y)
}

fn report(m: &FittedModel) -> &SearchReport {
    let FittedModel::Svr(s) = m else {
        panic!("an SVR spec fits an SVR")
    };
    s.search().expect("a search ran")
}

fn run(label: &str, spec: &SvrSpec, x: &Array2<f64>, names: &[String], y: &Array1<f64>) -> f64 {
    let t0 = Instant::now();
    let m = spec.fit(x.view(), names, y.view()).expect("fit");
    let secs = t0.elapsed().as_secs_f64();
    let r = report(&m);
    let best = &r.table[r.chosen];
    if let Ok(dir) = std::env::var("BENCH_TABLE_DIR") {
        let rows: Vec<String> = r
            .table
            .iter()
            .map(|row| {
                format!(
                    "{:e} {:e} {:e} {:e}",
                    row.candidate.c, row.candidate.gamma, row.candidate.epsilon, row.rmse
                )
            })
            .collect();
        std::fs::write(
            format!("{dir}/{}.txt", label.replace(' ', "_")),
            rows.join("\n"),
        )
        .expect("write table");
    }
    let k = r.folds.len();
    let complete = r.table.iter().filter(|row| row.complete(k)).count();
    let solves: usize = r.table.iter().map(|row| row.folds_scored(k)).sum();
    println!(
        "{label}: {secs:.2} s, {} candidates x {k} folds, {complete} on all folds, {solves} solves (+ refit); chosen C = {:.6e}, gamma = {:.6e}, epsilon = {:.6e}, cv_rmse = {:.9}",
        r.table.len(),
        best.candidate.c,
        best.candidate.gamma,
        best.candidate.epsilon,
        best.rmse
    );
    secs
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let opt = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let n: usize = opt("--rows")
        .map(|v| v.parse())
        .transpose()?
        .unwrap_or(1500);
    if let Some(t) = opt("--threads") {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t.parse()?)
            .build_global()?;
    }
    let names: Vec<String> = ["T", "dT/dt", "dT_grad"].map(String::from).to_vec();
    let (x, y) = data(n, 21);
    let st = Standardizer::fit(x.view(), &names)?;
    let d = data_driven_defaults(st.transform(x.view()).view(), y.view());
    println!(
        "n = {n}, d = 3, {} rayon threads; data-driven centre C = {:.4e}, gamma = {:.4e}, epsilon = {:.4e}",
        rayon::current_num_threads(),
        d.c,
        d.gamma,
        d.epsilon
    );
    let pruning = if args.iter().any(|a| a == "--no-prune") {
        driftfuse_models::Pruning::None
    } else {
        driftfuse_models::Pruning::Halving
    };
    let default = SvrSpec {
        search: Some(SearchSpec {
            pruning,
            ..SearchSpec::default()
        }),
        ..Default::default()
    };
    let t_default = (!args.iter().any(|a| a == "--skip-default"))
        .then(|| run("default search", &default, &x, &names, &y));
    let grid = |pruning| SvrSpec {
        search: Some(SearchSpec {
            c: Some(vec![d.c / 10.0, d.c, d.c * 10.0]),
            gamma: Some(vec![d.gamma / 4.0, d.gamma, d.gamma * 4.0]),
            epsilon: Some(vec![d.epsilon / 2.0, d.epsilon, d.epsilon * 2.0]),
            pruning,
            ..SearchSpec::default()
        }),
        ..Default::default()
    };
    if !args.iter().any(|a| a == "--skip-27") {
        let t = run("27-candidate grid", &grid(pruning), &x, &names, &y);
        if let Some(td) = t_default {
            println!("default / 27-candidate grid: {:.2}x", td / t);
        }
    }
    if args.iter().any(|a| a == "--grid-unpruned") {
        let none = driftfuse_models::Pruning::None;
        let t = run(
            "27-candidate grid, every candidate on every fold",
            &grid(none),
            &x,
            &names,
            &y,
        );
        if let Some(td) = t_default {
            println!("default / 27-candidate grid on every fold: {:.2}x", td / t);
        }
    }
    Ok(())
}
