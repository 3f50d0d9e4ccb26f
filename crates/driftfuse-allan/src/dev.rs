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
#[non_exhaustive]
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
        // An averaging factor too large to span the series has no terms; checked arithmetic keeps
        // an absurd explicit m (e.g. from `--taus` on a huge value) from wrapping around.
        let (Some(m2), Some(m3)) = (m.checked_mul(2), m.checked_mul(3)) else {
            return 0;
        };
        if m == 0 {
            return 0;
        }
        match self {
            Deviation::Oadev => len.saturating_sub(m2),
            Deviation::Ohdev => len.saturating_sub(m3),
            Deviation::Mdev | Deviation::Tdev => {
                if len >= m3 {
                    len - m3 + 1
                } else {
                    0
                }
            }
            Deviation::Adev => {
                if len > m2 {
                    (len - m2 - 1) / m + 1
                } else {
                    0
                }
            }
            Deviation::Hdev => {
                if len > m3 {
                    (len - m3 - 1) / m + 1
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

/// Phase points per parallel work item of the linear sweep. Fixed (not per thread count) so
/// results are bit-identical on any machine.
const CHUNK: usize = 1 << 16;
/// Inner block: the stretch of `i` every `m` visits before moving on, so the small-lag
/// streams stay in L1/L2.
const BLOCK: usize = 512;
/// Averaging factors from here up are served by the strip pass (their streams are too far
/// apart for the cache in a linear sweep).
const LARGE_M: usize = 1 << 17;
/// Cache budget of one strip (rows x width x 8 bytes).
const STRIP_BYTES: usize = 1 << 20;

/// Squared-difference kernel on `[s, e)` for lag `m`; `ORDER` 2 (Allan) or 3 (Hadamard).
/// Written with `mul_add` so every build (scalar, SSE2, AVX2+FMA) rounds identically.
#[inline(always)]
fn block<const ORDER: usize>(x: &[f64], m: usize, s: usize, e: usize, lanes: &mut [f64; 8]) {
    let a = &x[s..e];
    let b = &x[s + m..e + m];
    let c = &x[s + 2 * m..e + 2 * m];
    let dd = if ORDER == 3 {
        &x[s + 3 * m..e + 3 * m]
    } else {
        c
    };
    let mut ia = a.chunks_exact(8);
    let mut ib = b.chunks_exact(8);
    let mut ic = c.chunks_exact(8);
    let mut id = dd.chunks_exact(8);
    for (((ca, cb), cc), cd) in (&mut ia).zip(&mut ib).zip(&mut ic).zip(&mut id) {
        for k in 0..8 {
            let d = if ORDER == 2 {
                (-2.0f64).mul_add(cb[k], cc[k]) + ca[k]
            } else {
                3.0f64.mul_add(cb[k], (-3.0f64).mul_add(cc[k], cd[k])) - ca[k]
            };
            lanes[k] = d.mul_add(d, lanes[k]);
        }
    }
    for (((va, vb), vc), vd) in ia
        .remainder()
        .iter()
        .zip(ib.remainder())
        .zip(ic.remainder())
        .zip(id.remainder())
    {
        let d = if ORDER == 2 {
            (-2.0f64).mul_add(*vb, *vc) + va
        } else {
            3.0f64.mul_add(*vb, (-3.0f64).mul_add(*vc, *vd)) - va
        };
        lanes[0] = d.mul_add(d, lanes[0]);
    }
}

/// Four octave lags at once (m, 2m, 4m, 8m): six streams instead of twelve. Each term and
/// lane is computed exactly as [`block`] does, so the sums are bit-identical to four calls.
#[inline(always)]
fn chain4(x: &[f64], m: usize, s: usize, e: usize, lanes: &mut [[f64; 8]]) {
    let n = e - s;
    let a = &x[s..e];
    let x1 = &x[s + m..s + m + n];
    let x2 = &x[s + 2 * m..s + 2 * m + n];
    let x4 = &x[s + 4 * m..s + 4 * m + n];
    let x8 = &x[s + 8 * m..s + 8 * m + n];
    let x16 = &x[s + 16 * m..s + 16 * m + n];
    let [l0, l1, l2, l3] = lanes else {
        return;
    };
    let mut ia = a.chunks_exact(8);
    let mut i1 = x1.chunks_exact(8);
    let mut i2 = x2.chunks_exact(8);
    let mut i4 = x4.chunks_exact(8);
    let mut i8 = x8.chunks_exact(8);
    let mut i16 = x16.chunks_exact(8);
    for (((((ca, c1), c2), c4), c8), c16) in (&mut ia)
        .zip(&mut i1)
        .zip(&mut i2)
        .zip(&mut i4)
        .zip(&mut i8)
        .zip(&mut i16)
    {
        for k in 0..8 {
            let d0 = (-2.0f64).mul_add(c1[k], c2[k]) + ca[k];
            let d1 = (-2.0f64).mul_add(c2[k], c4[k]) + ca[k];
            let d2 = (-2.0f64).mul_add(c4[k], c8[k]) + ca[k];
            let d3 = (-2.0f64).mul_add(c8[k], c16[k]) + ca[k];
            l0[k] = d0.mul_add(d0, l0[k]);
            l1[k] = d1.mul_add(d1, l1[k]);
            l2[k] = d2.mul_add(d2, l2[k]);
            l3[k] = d3.mul_add(d3, l3[k]);
        }
    }
    let r = n - n % 8;
    for (j, lane) in [l0, l1, l2, l3].into_iter().enumerate() {
        let mj = m << j;
        for i in s + r..e {
            let d = (-2.0f64).mul_add(x[i + mj], x[i + 2 * mj]) + x[i];
            lane[0] = d.mul_add(d, lane[0]);
        }
    }
}

/// Runs of four consecutive octave lags (`ms[k+1] == 2 ms[k]`), as start indices.
fn octave_groups(ms: &[usize]) -> Vec<bool> {
    let mut starts = vec![false; ms.len()];
    let mut k = 0;
    while k + 3 < ms.len() {
        if (0..3).all(|j| ms[k + j + 1] == 2 * ms[k + j]) {
            starts[k] = true;
            k += 4;
        } else {
            k += 1;
        }
    }
    starts
}

fn reduce(l: &[f64; 8]) -> f64 {
    ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]))
}

/// One chunk `[c0, c1)` of the linear sweep, all `ms` at once.
#[inline(always)]
fn sweep_chunk_impl<const ORDER: usize>(x: &[f64], ms: &[usize], c0: usize, c1: usize) -> Vec<f64> {
    let len = x.len();
    let mut lanes = vec![[0.0f64; 8]; ms.len()];
    let groups = if ORDER == 2 {
        octave_groups(ms)
    } else {
        vec![false; ms.len()]
    };
    let mut b0 = c0;
    while b0 < c1 {
        let b1 = (b0 + BLOCK).min(c1);
        let mut k = 0;
        while k < ms.len() {
            let m = ms[k];
            // A group of four is chained when the whole block is in range for its largest lag.
            if groups[k] && b1 <= len.saturating_sub(2 * ms[k + 3]) {
                chain4(x, m, b0, b1, &mut lanes[k..k + 4]);
                k += 4;
                continue;
            }
            let e = b1.min(len.saturating_sub(ORDER * m));
            if b0 < e {
                block::<ORDER>(x, m, b0, e, &mut lanes[k]);
            }
            k += 1;
        }
        b0 = b1;
    }
    lanes.iter().map(reduce).collect()
}

/// One strip of the strip pass: columns `[r0, r1)` of `x` viewed as rows of `width_b`, for
/// averaging factors that are multiples of `width_b`. The strip is gathered once into a
/// contiguous buffer that fits in L2, and every large m is computed from it: one pass over
/// memory serves all of them. In the buffer, lag m is `m / width_b` rows, and the full rows of
/// a lag form one contiguous range, so each m is a single long vector loop.
#[inline(always)]
fn strip_impl<const ORDER: usize>(
    x: &[f64],
    ms: &[usize],
    width_b: usize,
    r0: usize,
    r1: usize,
    buf: &mut Vec<f64>,
) -> Vec<f64> {
    let len = x.len();
    let w = r1 - r0;
    let rows = len.saturating_sub(r0).div_ceil(width_b);
    // One buffer per worker, reused across strips (a fresh 1 MiB allocation per strip would be
    // mmapped and page-faulted every time).
    buf.clear();
    buf.resize(rows * w, 0.0);
    let buf = &mut buf[..];
    for q in 0..rows {
        let s = q * width_b + r0;
        let e = (s + w).min(len);
        buf[q * w..q * w + (e - s)].copy_from_slice(&x[s..e]);
    }
    // For lag m: buffer end of the full rows, and of the valid part of the last row.
    let ends = |m: usize| -> (usize, usize) {
        let n = len.saturating_sub(ORDER * m);
        if n <= r0 {
            return (0, 0);
        }
        let qfull = if n >= r0 + w {
            (n - r0 - w) / width_b + 1
        } else {
            0
        };
        let rest = n.saturating_sub(qfull * width_b + r0).min(w);
        (qfull * w, qfull * w + rest)
    };
    let mut lanes = vec![[0.0f64; 8]; ms.len()];
    let groups = if ORDER == 2 {
        octave_groups(ms)
    } else {
        vec![false; ms.len()]
    };
    let mut k = 0;
    while k < ms.len() {
        let width = if groups[k] { 4 } else { 1 };
        let mut done = 0;
        if width == 4 {
            done = ends(ms[k + 3]).0;
            if done > 0 {
                chain4(buf, ms[k] / width_b * w, 0, done, &mut lanes[k..k + 4]);
            }
        }
        for j in k..k + width {
            let (_, end) = ends(ms[j]);
            if end > done {
                block::<ORDER>(buf, ms[j] / width_b * w, done, end, &mut lanes[j]);
            }
        }
        k += width;
    }
    lanes.iter().map(reduce).collect()
}

macro_rules! multiversion {
    ($name:ident, $avx:ident, $avx512:ident, $imp:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $avx<const ORDER: usize>($($arg: $ty),*) -> Vec<f64> {
            $imp::<ORDER>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn $avx512<const ORDER: usize>($($arg: $ty),*) -> Vec<f64> {
            $imp::<ORDER>($($arg),*)
        }

        fn $name<const ORDER: usize>($($arg: $ty),*) -> Vec<f64> {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU supports the features the function was compiled for.
                    return unsafe { $avx512::<ORDER>($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    return unsafe { $avx::<ORDER>($($arg),*) };
                }
            }
            $imp::<ORDER>($($arg),*)
        }
    };
}

multiversion!(sweep_chunk, sweep_chunk_avx2, sweep_chunk_avx512, sweep_chunk_impl, (x: &[f64], ms: &[usize], c0: usize, c1: usize));
multiversion!(strip, strip_avx2, strip_avx512, strip_impl, (x: &[f64], ms: &[usize], width_b: usize, r0: usize, r1: usize, buf: &mut Vec<f64>));

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Overlapping sums for many `m` at once: a blocked linear sweep (parallel over fixed chunks)
/// for small m and a strip pass (parallel over fixed strips) for large m; partial sums are
/// added in a fixed order.
fn overlapping_sums<const ORDER: usize>(x: &[f64], ms: &[usize]) -> Vec<f64> {
    let len = x.len();
    let mut small: Vec<usize> = ms.iter().copied().filter(|&m| m < LARGE_M).collect();
    let mut large: Vec<usize> = ms.iter().copied().filter(|&m| m >= LARGE_M).collect();
    let mut strip_plan = None;
    if !large.is_empty() {
        let b = large.iter().copied().fold(0, gcd);
        let rows = len.div_ceil(b);
        let width = (STRIP_BYTES / (rows * 8)) / 8 * 8;
        if b >= LARGE_M && width >= 32 {
            strip_plan = Some((b, width.min(b)));
        } else {
            small.append(&mut large);
        }
    }
    let mut sums = std::collections::HashMap::new();
    if !small.is_empty() {
        let n_chunks = len.div_ceil(CHUNK).max(1);
        let parts: Vec<Vec<f64>> = (0..n_chunks)
            .into_par_iter()
            .map(|c| sweep_chunk::<ORDER>(x, &small, c * CHUNK, ((c + 1) * CHUNK).min(len)))
            .collect();
        for (k, &m) in small.iter().enumerate() {
            sums.insert(m, parts.iter().map(|p| p[k]).sum::<f64>());
        }
    }
    if let Some((b, width)) = strip_plan {
        let n_strips = b.div_ceil(width);
        let parts: Vec<Vec<f64>> = (0..n_strips)
            .into_par_iter()
            .map_init(Vec::new, |buf, t| {
                strip::<ORDER>(x, &large, b, t * width, ((t + 1) * width).min(b), buf)
            })
            .collect();
        for (k, &m) in large.iter().enumerate() {
            sums.insert(m, parts.iter().map(|p| p[k]).sum::<f64>());
        }
    }
    ms.iter()
        .map(|m| sums.get(m).copied().unwrap_or(0.0))
        .collect()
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
            let live: Vec<usize> = ms
                .iter()
                .zip(&ns)
                .filter(|(_, &n)| n > 0)
                .map(|(&m, _)| m)
                .collect();
            let sums = if dev.difference_order() == 2 {
                overlapping_sums::<2>(x, &live)
            } else {
                overlapping_sums::<3>(x, &live)
            };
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

    #[test]
    fn absurd_averaging_factors_have_no_terms() {
        for dev in [
            Deviation::Adev,
            Deviation::Oadev,
            Deviation::Mdev,
            Deviation::Tdev,
            Deviation::Hdev,
            Deviation::Ohdev,
        ] {
            assert_eq!(dev.n_terms(1000, usize::MAX), 0);
            assert_eq!(dev.n_terms(1000, usize::MAX / 2 + 1), 0);
            assert_eq!(dev.n_terms(1000, 1000), 0);
        }
    }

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
        let x: Vec<f64> = (0..(3 * LARGE_M + 5 * CHUNK + 3 * BLOCK + 17))
            .map(|i| ((i as f64) * 0.37).sin() * 3.0 + ((i * i) % 97) as f64 * 0.01)
            .collect();
        let ms = [
            1usize,
            2,
            3,
            7,
            64,
            1000,
            30000,
            LARGE_M,
            2 * LARGE_M,
            3 * LARGE_M / 2,
        ];
        for dev in Deviation::ALL {
            let got = raw_sums(&x, dev, &ms);
            for (g, &m) in got.iter().zip(&ms) {
                if dev.modified() && m > 1000 {
                    continue; // the naive modified sum is O(N m)
                }
                let want = naive(&x, dev, m);
                assert_eq!(g.n, want.n, "{dev:?} m={m}");
                let rel = (g.sum - want.sum).abs() / want.sum.abs().max(1e-300);
                assert!(rel < 1e-11, "{dev:?} m={m}: {} vs {}", g.sum, want.sum);
            }
        }
    }

    #[test]
    fn octave_runs_take_chained_kernels_with_the_same_sums() {
        // Octave runs take the chained kernels (sweep and strips): same sums as one m at a time.
        let oct: Vec<usize> = (0..22).map(|k| 1usize << k).collect();
        let x2: Vec<f64> = (0..(40 * LARGE_M + 77))
            .map(|i| ((i as f64) * 0.0137).sin() * 2.0 + ((i * 7) % 13) as f64 * 0.1)
            .collect();
        let mut large_seen = 0;
        for dev in [Deviation::Oadev, Deviation::Ohdev] {
            let all = raw_sums(&x2, dev, &oct);
            for (g, &m) in all.iter().zip(&oct) {
                let one = raw_sums(&x2, dev, &[m])[0];
                assert_eq!(g.n, one.n);
                if g.n == 0 {
                    continue;
                }
                if m >= LARGE_M {
                    large_seen += 1;
                }
                let rel = (g.sum - one.sum).abs() / one.sum.abs().max(1e-300);
                assert!(rel < 1e-11, "{dev:?} m={m}: {} vs {}", g.sum, one.sum);
                let want = naive(&x2, dev, m);
                assert!((g.sum - want.sum).abs() / want.sum < 1e-11, "{dev:?} m={m}");
            }
        }
        assert!(large_seen >= 5, "{large_seen}");
        // A decade set: its large factors share gcd 200000, so they take strips of that width.
        let dec = [
            1usize, 2, 4, 10, 100, 200_000, 400_000, 1_000_000, 2_000_000,
        ];
        let got = raw_sums(&x2, Deviation::Oadev, &dec);
        for (g, &m) in got.iter().zip(&dec) {
            let want = naive(&x2, Deviation::Oadev, m);
            assert_eq!(g.n, want.n);
            assert!((g.sum - want.sum).abs() / want.sum < 1e-11, "decade m={m}");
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
