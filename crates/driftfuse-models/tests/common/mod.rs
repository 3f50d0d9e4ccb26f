//! Shared test data generators (deterministic).
#![allow(dead_code)]

use ndarray::{Array1, Array2};

/// Tiny deterministic generator for test data.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (u, v) = (self.unit().max(1e-300), self.unit());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

pub fn names(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// n × d uniform in [-2, 2] and y = sin(x0) * cos(x1) + 0.5 x2^2 - ... + noise.
pub fn nonlinear(
    n: usize,
    d: usize,
    noise: f64,
    seed: u64,
) -> (Array2<f64>, Array1<f64>, Vec<String>) {
    let mut r = Lcg(seed);
    let x = Array2::from_shape_fn((n, d), |_| 4.0 * r.unit() - 2.0);
    let y = Array1::from_shape_fn(n, |i| {
        let row = x.row(i);
        let mut v = (1.5 * row[0]).sin() * row[1].cos();
        if d > 2 {
            v += 0.5 * (row[2] * row[2] - 1.0);
        }
        v + noise * r.normal()
    });
    let names = (0..d).map(|k| format!("x{k}")).collect();
    (x, y, names)
}
