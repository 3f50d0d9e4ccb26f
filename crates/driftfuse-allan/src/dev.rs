//! The deviations and their O(N)-per-tau kernels on a phase array.
//!
//! Every estimator here is `sum / (c * n)` over `n` squared finite differences of the phase,
//! so [`raw_sums`] returns the bare `(sum, n)` pairs; that keeps segments (gaps) poolable and
//! leaves scaling to [`Deviation::deviation`].

use rayon::prelude::*;

/// Which deviation to compute. All take phase `x` (rate unit · s) sampled every `tau0`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Deviation {
    /// Non-overlapping Allan deviation (stride m).
    Adev,
    /// Overlapping Allan deviation (stride 1), the default and the IEEE Std 952 choice.
    #[default]
    Oadev,
    /// Modified Allan deviation (averages m adjacent second differences).
    Mdev,
    /// Non-overlapping Hadamard deviation (third differences, stride m).
    Hdev,
    /// Overlapping Hadamard deviation.
    Ohdev,
    /// Time deviation, `tau / sqrt(3) * MDEV` (phase unit, i.e. rate unit · s).
    Tdev,
}

impl Deviation {
    /// Every deviation, in a fixed order.
    pub const ALL: [Deviation; 6] = [
        Deviation::Adev,
        Deviation::Oadev,
        Deviation::Mdev,
        Deviation::Hdev,
        Deviation::Ohdev,
        Deviation::Tdev,
    ];

    /// Lower-case name as used in the CLI and JSON (`"oadev"`).
    pub fn name(self) -> &'static str {
        match self {
            Deviation::Adev => "adev",
            Deviation::Oadev => "oadev",
            Deviation::Mdev => "mdev",
            Deviation::Hdev => "hdev",
            Deviation::Ohdev => "ohdev",
            Deviation::Tdev => "tdev",
        }
    }

    /// Parses a name as written by [`Deviation::name`].
    pub fn from_name(s: &str) -> Option<Deviation> {
        Deviation::ALL
            .into_iter()
            .find(|d| d.name().eq_ignore_ascii_case(s))
    }

    /// Order of the phase difference (2 for Allan-type, 3 for Hadamard-type).
    pub fn difference_order(self) -> u32 {
        match self {
            Deviation::Hdev | Deviation::Ohdev => 3,
            _ => 2,
        }
    }

    /// Whether consecutive terms overlap (stride 1).
    pub fn overlapping(self) -> bool {
        !matches!(self, Deviation::Adev | Deviation::Hdev)
    }

    /// Whether the estimator is a "modified" one (MDEV, TDEV).
    pub fn modified(self) -> bool {
        matches!(self, Deviation::Mdev | Deviation::Tdev)
    }

    /// Number of terms the estimator has on `len` phase points at averaging factor `m`
    /// (0 when `m` is too large).
    pub fn n_terms(self, len: usize, m: usize) -> usize {
        if m == 0 {
            return 0;
        }
        match self {
            Deviation::Oadev => len.saturating_sub(2 * m),
            Deviation::Ohdev => len.saturating_sub(3 * m),
            Deviation::Mdev | Deviation::Tdev => {
                if len >= 3 * m {
                    len - 3 * m + 1
                } else {
                    0
                }
            }
            Deviation::Adev => {
                if len > 2 * m {
                    (len - 2 * m - 1) / m + 1
                } else {
                    0
                }
            }
            Deviation::Hdev => {
                if len > 3 * m {
                    (len - 3 * m - 1) / m + 1
                } else {
                    0
                }
            }
        }
    }

    /// Deviation from a raw sum of `n` squared differences at averaging factor `m`, for phase
    /// stored as `x / scale` with sample interval `tau0_s`. Returns `None` when `n == 0`.
    pub fn deviation(self, sum: f64, n: usize, m: usize, scale: f64, tau0_s: f64) -> Option<f64> {
        if n == 0 || m == 0 {
            return None;
        }
        let (n, mf) = (n as f64, m as f64);
        let var = match self {
            Deviation::Adev | Deviation::Oadev => sum / (2.0 * n * mf * mf),
            Deviation::Hdev | Deviation::Ohdev => sum / (6.0 * n * mf * mf),
            Deviation::Mdev => sum / (2.0 * n * mf * mf * mf * mf),
            // tau^2/3 * MVAR with tau = m tau0: tau0 cancels below, so put it back here.
            Deviation::Tdev => sum * tau0_s * tau0_s / (6.0 * n * mf * mf),
        };
        Some((var.max(0.0)).sqrt() * scale / tau0_s)
    }
}

/// Raw sum of squared differences and the number of terms, for one averaging factor.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawSum {
    /// Sum of squared (unscaled) phase differences.
    pub sum: f64,
    /// Number of terms.
    pub n: usize,
}

/// Phase points per parallel work item. Fixed (not per thread count) so results are
/// bit-identical on any machine.
const CHUNK: usize = 1 << 16;
/// Inner block: the stretch of `i` every `m` visits before moving on, so the small-lag
/// streams stay in L1/L2.
const BLOCK: usize = 2048;

#[inline(always)]
fn block2(x: &[f64], m: usize, s: usize, e: usize, lanes: &mut [f64; 8]) {
    let a = &x[s..e];
    let b = &x[s + m..e + m];
    let c = &x[s + 2 * m..e + 2 * m];
    let mut ia = a.chunks_exact(8);
    let mut ib = b.chunks_exact(8);
    let mut ic = c.chunks_exact(8);
    for ((ca, cb), cc) in (&mut ia).zip(&mut ib).zip(&mut ic) {
        for k in 0..8 {
            let d = cc[k] - 2.0 * cb[k] + ca[k];
            lanes[k] += d * d;
        }
    }
    for ((va, vb), vc) in ia
        .remainder()
        .iter()
        .zip(ib.remainder())
        .zip(ic.remainder())
    {
        let d = vc - 2.0 * vb + va;
        lanes[0] += d * d;
    }
}

#[inline(always)]
fn block3(x: &[f64], m: usize, s: usize, e: usize, lanes: &mut [f64; 8]) {
    let a = &x[s..e];
    let b = &x[s + m..e + m];
    let c = &x[s + 2 * m..e + 2 * m];
    let dd = &x[s + 3 * m..e + 3 * m];
    let mut ia = a.chunks_exact(8);
    let mut ib = b.chunks_exact(8);
    let mut ic = c.chunks_exact(8);
    let mut id = dd.chunks_exact(8);
    for (((ca, cb), cc), cd) in (&mut ia).zip(&mut ib).zip(&mut ic).zip(&mut id) {
        for k in 0..8 {
            let d = cd[k] - 3.0 * cc[k] + 3.0 * cb[k] - ca[k];
            lanes[k] += d * d;
        }
    }
    for (((va, vb), vc), vd) in ia
        .remainder()
        .iter()
        .zip(ib.remainder())
        .zip(ic.remainder())
        .zip(id.remainder())
    {
        let d = vd - 3.0 * vc + 3.0 * vb - va;
        lanes[0] += d * d;
    }
}

/// One chunk `[c0, c1)` of the overlapping pass, all `ms` at once.
fn overlapping_chunk(x: &[f64], ms: &[usize], order: usize, c0: usize, c1: usize) -> Vec<f64> {
    let len = x.len();
    let mut lanes = vec![[0.0f64; 8]; ms.len()];
    let mut b0 = c0;
    while b0 < c1 {
        let b1 = (b0 + BLOCK).min(c1);
        for (k, &m) in ms.iter().enumerate() {
            let n = len.saturating_sub(order * m);
            let e = b1.min(n);
            if b0 >= e {
                continue;
            }
            if order == 2 {
                block2(x, m, b0, e, &mut lanes[k]);
            } else {
                block3(x, m, b0, e, &mut lanes[k]);
            }
        }
        b0 = b1;
    }
    lanes
        .iter()
        .map(|l| ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7])))
        .collect()
}

/// Overlapping sums for many `m` in one cache-friendly pass over `x`, parallel over chunks.
fn overlapping_sums(x: &[f64], ms: &[usize], order: usize) -> Vec<f64> {
    let len = x.len();
    let n_chunks = len.div_ceil(CHUNK).max(1);
    let parts: Vec<Vec<f64>> = (0..n_chunks)
        .into_par_iter()
        .map(|c| overlapping_chunk(x, ms, order, c * CHUNK, ((c + 1) * CHUNK).min(len)))
        .collect();
    let mut out = vec![0.0; ms.len()];
    for p in &parts {
        for (o, v) in out.iter_mut().zip(p) {
            *o += v;
        }
    }
    out
}

fn strided_sum(x: &[f64], m: usize, order: usize, n: usize) -> f64 {
    let mut s = 0.0;
    for t in 0..n {
        let i = t * m;
        let d = if order == 2 {
            x[i + 2 * m] - 2.0 * x[i + m] + x[i]
        } else {
            x[i + 3 * m] - 3.0 * x[i + 2 * m] + 3.0 * x[i + m] - x[i]
        };
        s += d * d;
    }
    s
}

/// MDEV sum by the running inner sum (O(N) per m): v_0 = sum of the first m second differences,
/// v_{j+1} = v_j + third difference.
fn modified_sum(x: &[f64], m: usize, n: usize) -> f64 {
    let mut v = 0.0;
    for i in 0..m {
        v += x[i + 2 * m] - 2.0 * x[i + m] + x[i];
    }
    let mut s = v * v;
    for j in 0..n - 1 {
        v += x[j + 3 * m] - 3.0 * x[j + 2 * m] + 3.0 * x[j + m] - x[j];
        s += v * v;
    }
    s
}

/// Raw sums of `dev` on the phase array `x` for each averaging factor in `ms` (any order;
/// `m` with no term gives `n = 0`). Overlapping ADEV/Hadamard run as one blocked, parallel pass
/// over all `m`; the others run one O(N) pass per `m`, in parallel over `m`.
pub fn raw_sums(x: &[f64], dev: Deviation, ms: &[usize]) -> Vec<RawSum> {
    let len = x.len();
    let ns: Vec<usize> = ms.iter().map(|&m| dev.n_terms(len, m)).collect();
    match dev {
        Deviation::Oadev | Deviation::Ohdev => {
            let order = dev.difference_order() as usize;
            let live: Vec<usize> = ms
                .iter()
                .zip(&ns)
                .filter(|(_, &n)| n > 0)
                .map(|(&m, _)| m)
                .collect();
            let sums = overlapping_sums(x, &live, order);
            let mut it = sums.into_iter();
            ns.iter()
                .map(|&n| RawSum {
                    sum: if n > 0 { it.next().unwrap_or(0.0) } else { 0.0 },
                    n,
                })
                .collect()
        }
        _ => ms
            .par_iter()
            .zip(ns.par_iter())
            .map(|(&m, &n)| {
                let sum = if n == 0 {
                    0.0
                } else {
                    match dev {
                        Deviation::Adev => strided_sum(x, m, 2, n),
                        Deviation::Hdev => strided_sum(x, m, 3, n),
                        _ => modified_sum(x, m, n),
                    }
                };
                RawSum { sum, n }
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64], dev: Deviation, m: usize) -> RawSum {
        let len = x.len();
        let n = dev.n_terms(len, m);
        let mut sum = 0.0;
        match dev {
            Deviation::Mdev | Deviation::Tdev => {
                for j in 0..n {
                    let mut v = 0.0;
                    for i in j..j + m {
                        v += x[i + 2 * m] - 2.0 * x[i + m] + x[i];
                    }
                    sum += v * v;
                }
            }
            _ => {
                let stride = if dev.overlapping() { 1 } else { m };
                for t in 0..n {
                    let i = t * stride;
                    let d = if dev.difference_order() == 2 {
                        x[i + 2 * m] - 2.0 * x[i + m] + x[i]
                    } else {
                        x[i + 3 * m] - 3.0 * x[i + 2 * m] + 3.0 * x[i + m] - x[i]
                    };
                    sum += d * d;
                }
            }
        }
        RawSum { sum, n }
    }

    #[test]
    fn kernels_match_naive_sums() {
        // A deterministic wiggly series long enough to cross CHUNK and BLOCK boundaries.
        let x: Vec<f64> = (0..(CHUNK + 3 * BLOCK + 17))
            .map(|i| ((i as f64) * 0.37).sin() * 3.0 + ((i * i) % 97) as f64 * 0.01)
            .collect();
        let ms = [1usize, 2, 3, 7, 64, 1000, 30000];
        for dev in Deviation::ALL {
            let got = raw_sums(&x, dev, &ms);
            for (g, &m) in got.iter().zip(&ms) {
                let want = naive(&x, dev, m);
                assert_eq!(g.n, want.n, "{dev:?} m={m}");
                let rel = (g.sum - want.sum).abs() / want.sum.abs().max(1e-300);
                assert!(rel < 1e-11, "{dev:?} m={m}: {} vs {}", g.sum, want.sum);
            }
        }
    }

    #[test]
    fn n_terms_edges() {
        assert_eq!(Deviation::Oadev.n_terms(10, 5), 0);
        assert_eq!(Deviation::Oadev.n_terms(10, 4), 2);
        assert_eq!(Deviation::Adev.n_terms(10, 2), 3);
        assert_eq!(Deviation::Mdev.n_terms(10, 3), 2);
        assert_eq!(Deviation::Hdev.n_terms(10, 3), 1);
        assert_eq!(Deviation::from_name("OADEV"), Some(Deviation::Oadev));
    }
}
