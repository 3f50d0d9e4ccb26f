//! Confidence intervals: equivalent degrees of freedom (EDF), chi-square bounds and power-law
//! noise identification by the lag-1 autocorrelation.
//!
//! * [`edf_greenhall`]: C. Greenhall and W. Riley, "Uncertainty of stability variances based on
//!   finite differences", PTTI 2003 (the algorithm Stable32 uses), for ADEV, OADEV, MDEV, TDEV,
//!   HDEV and OHDEV.
//! * [`edf_simple`]: the closed forms of NIST SP 1065 Table 5 (overlapping Allan variance).
//! * [`noise_id_acf`]: W. Riley and C. Greenhall, "Power law noise identification using the lag 1
//!   autocorrelation", EFTF 2004.
//!
//! Noise exponents are alpha of S_y(f) ~ f^alpha: +2 WPM, +1 FPM, 0 WFM, -1 FFM, -2 RWFM.
// Index loops mirror the matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// How the equivalent degrees of freedom are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum EdfMethod {
    /// Greenhall & Riley 2003 (default). Falls back to [`EdfMethod::Simple`] where that
    /// algorithm has no case (alpha + 2d <= 1, or WPM with r <= d).
    #[default]
    Greenhall,
    /// NIST SP 1065 Table 5 closed forms (strictly for overlapping ADEV; used as an
    /// approximation for the others).
    Simple,
}

/// Generalized autocovariance of the twice-integrated phase for noise exponent `alpha`.
fn sw(t: f64, alpha: i32) -> f64 {
    let at = t.abs();
    let tlog = |p: i32| {
        if t == 0.0 {
            0.0
        } else {
            t.powi(p) * at.ln()
        }
    };
    match alpha {
        2 => -at,
        1 => tlog(2),
        0 => at.powi(3),
        -1 => tlog(4),
        -2 => at.powi(5),
        -3 => tlog(6),
        _ => at.powi(7),
    }
}

/// `f = None` is the F -> infinity limit.
fn sx(t: f64, f: Option<f64>, alpha: i32) -> f64 {
    match f {
        None => sw(t, alpha + 2),
        Some(f) => f * f * (2.0 * sw(t, alpha) - sw(t - 1.0 / f, alpha) - sw(t + 1.0 / f, alpha)),
    }
}

fn binom(n: u32, k: u32) -> f64 {
    let mut r = 1.0;
    for i in 0..k {
        r = r * (n - i) as f64 / (i + 1) as f64;
    }
    r
}

/// d-th order difference of sx: sum_k (-1)^k C(2d, d-|k|) sx(t + k).
fn sz(t: f64, f: Option<f64>, alpha: i32, d: u32) -> f64 {
    let di = d as i32;
    let mut s = 0.0;
    for k in -di..=di {
        let c = binom(2 * d, (di - k.abs()) as u32);
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        s += sign * c * sx(t + k as f64, f, alpha);
    }
    s
}

fn basic_sum(j: f64, mm: f64, s: f64, f: Option<f64>, alpha: i32, d: u32) -> f64 {
    let mut total = sz(0.0, f, alpha, d).powi(2);
    total += (1.0 - j / mm) * sz(j / s, f, alpha, d).powi(2);
    let mut k = 1.0;
    while k < j {
        total += 2.0 * (1.0 - k / mm) * sz(k / s, f, alpha, d).powi(2);
        k += 1.0;
    }
    total
}

// Greenhall & Riley Table 1 (modified variances), Table 2 (unmodified), Table 3 (alpha = +1):
// (a0, a1) per alpha = +2..-4 (rows) and d = 1..3 (columns); NaN where undefined.
const NA: (f64, f64) = (f64::NAN, f64::NAN);
const TABLE1: [[(f64, f64); 3]; 7] = [
    [
        (2.0 / 3.0, 1.0 / 3.0),
        (7.0 / 9.0, 0.5),
        (22.0 / 25.0, 2.0 / 3.0),
    ],
    [(0.840, 0.345), (0.997, 0.616), (1.141, 0.843)],
    [(1.079, 0.368), (1.033, 0.607), (1.184, 0.848)],
    [NA, (1.048, 0.534), (1.180, 0.816)],
    [NA, (1.302, 0.535), (1.175, 0.777)],
    [NA, NA, (1.194, 0.703)],
    [NA, NA, (1.489, 0.702)],
];
const TABLE2: [[(f64, f64); 3]; 7] = [
    [(1.5, 0.5), (35.0 / 18.0, 1.0), (2.31, 1.5)],
    [(78.6, 25.2), (790.0, 410.0), (9950.0, 6520.0)],
    [
        (2.0 / 3.0, 1.0 / 6.0),
        (2.0 / 3.0, 1.0 / 3.0),
        (7.0 / 9.0, 0.5),
    ],
    [NA, (0.852, 0.375), (0.997, 0.617)],
    [NA, (1.079, 0.368), (1.033, 0.607)],
    [NA, NA, (1.053, 0.553)],
    [NA, NA, (1.302, 0.535)],
];
const TABLE3: [(f64, f64); 3] = [(6.0, 4.0), (15.23, 12.0), (47.8, 40.0)];

fn table(t: &[[(f64, f64); 3]; 7], alpha: i32, d: u32) -> Option<(f64, f64)> {
    let row = usize::try_from(2 - alpha).ok()?;
    let v = *t.get(row)?.get(d.checked_sub(1)? as usize)?;
    (!v.0.is_nan()).then_some(v)
}

/// Greenhall & Riley EDF for a variance of difference order `d` (2 Allan, 3 Hadamard) at
/// averaging factor `m` on `n_phase` phase points. `None` where the algorithm has no case
/// (alpha + 2d <= 1, or alpha = +2 unmodified with ceil(r) <= d), or the input is degenerate.
pub fn edf_greenhall(
    alpha: i32,
    d: u32,
    m: usize,
    n_phase: usize,
    overlapping: bool,
    modified: bool,
) -> Option<f64> {
    if !(1..=3).contains(&d) || alpha + 2 * d as i32 <= 1 || !(-4..=2).contains(&alpha) || m == 0 {
        return None;
    }
    let mf = m as f64;
    let f = if modified { 1.0 } else { mf };
    let s = if overlapping { mf } else { 1.0 };
    let df = d as f64;
    let l = mf / f + mf * df;
    let n = n_phase as f64;
    if n < l {
        return None;
    }
    let mm = 1.0 + (s * (n - l) / mf).floor();
    let j = mm.min((df + 1.0) * s);
    const J_MAX: f64 = 100.0;
    let r = mm / s;
    let inv = if modified {
        if j <= J_MAX {
            basic_sum(j, mm, s, Some(1.0), alpha, d) / (sz(0.0, Some(1.0), alpha, d).powi(2) * mm)
        } else if r > df + 1.0 {
            let (a0, a1) = table(&TABLE1, alpha, d)?;
            (a0 - a1 / r) / r
        } else {
            let mp = J_MAX / r;
            basic_sum(J_MAX, J_MAX, mp, Some(1.0), alpha, d)
                / (sz(0.0, Some(1.0), alpha, d).powi(2) * J_MAX)
        }
    } else if alpha <= 0 {
        if j <= J_MAX {
            let fp = if mf * (df + 1.0) <= J_MAX {
                Some(mf)
            } else {
                None
            };
            basic_sum(j, mm, s, fp, alpha, d) / (sz(0.0, fp, alpha, d).powi(2) * mm)
        } else if r > df + 1.0 {
            let (a0, a1) = table(&TABLE2, alpha, d)?;
            (a0 - a1 / r) / r
        } else {
            let mp = J_MAX / r;
            basic_sum(J_MAX, J_MAX, mp, None, alpha, d) / (sz(0.0, None, alpha, d).powi(2) * J_MAX)
        }
    } else if alpha == 1 {
        if j <= J_MAX {
            basic_sum(j, mm, s, Some(mf), 1, d) / (sz(0.0, Some(mf), 1, d).powi(2) * mm)
        } else if r > df + 1.0 {
            let (a0, a1) = table(&TABLE2, 1, d)?;
            let (b0, b1) = TABLE3[(d - 1) as usize];
            (a0 - a1 / r) / ((b0 + b1 * mf.ln()).powi(2) * r)
        } else {
            let mp = J_MAX / r;
            let (b0, b1) = TABLE3[(d - 1) as usize];
            basic_sum(J_MAX, J_MAX, mp, Some(mp), 1, d) / ((b0 + b1 * mf.ln()).powi(2) * J_MAX)
        }
    } else {
        // alpha = +2, unmodified
        if r.ceil() <= df {
            return None;
        }
        let a0 = binom(4 * d, 2 * d) / binom(2 * d, d).powi(2);
        let a1 = df / 2.0;
        (a0 - a1 / r) / mm
    };
    let edf = 1.0 / inv;
    (edf.is_finite() && edf > 0.0).then_some(edf)
}

/// NIST SP 1065 Table 5 EDF for overlapping ADEV at averaging factor `m` on `n_phase` phase
/// points; `n_phase - 1` for an alpha outside +2..-2. Never below 1.
pub fn edf_simple(n_phase: usize, m: usize, alpha: i32) -> f64 {
    let n = n_phase as f64;
    let m = m as f64;
    let edf = match alpha {
        2 => (n + 1.0) * (n - 2.0 * m) / (2.0 * (n - m)),
        1 => {
            let a = (n - 1.0) / (2.0 * m);
            let b = (2.0 * m + 1.0) * (n - 1.0) / 4.0;
            (a.ln() * b.ln()).max(0.0).sqrt().exp()
        }
        0 => {
            (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n)
                * (4.0 * m * m / (4.0 * m * m + 5.0))
        }
        -1 => {
            if m <= 1.0 {
                2.0 * (n - 2.0) / (2.3 * n - 4.9)
            } else {
                5.0 * n * n / (4.0 * m * (n + 3.0 * m))
            }
        }
        -2 => {
            (n - 2.0) / (m * (n - 3.0).powi(2))
                * ((n - 1.0).powi(2) - 3.0 * m * (n - 1.0) + 4.0 * m * m)
        }
        _ => n - 1.0,
    };
    if edf.is_finite() {
        edf.max(1.0)
    } else {
        1.0
    }
}

/// Chi-square confidence bounds `(low, high)` of a deviation `dev` with `edf` degrees of
/// freedom at two-sided `confidence` (0.683 for the Stable32 "1 sigma" interval):
/// `dev * sqrt(edf / chi2(1 - p))`, `dev * sqrt(edf / chi2(p))`, `p = (1 - confidence) / 2`.
/// Returns `(dev, dev)` when `edf` or `confidence` is unusable.
pub fn chi2_bounds(dev: f64, edf: f64, confidence: f64) -> (f64, f64) {
    if !(edf.is_finite() && edf > 0.0 && confidence > 0.0 && confidence < 1.0) {
        return (dev, dev);
    }
    let Ok(chi) = ChiSquared::new(edf) else {
        return (dev, dev);
    };
    let p = (1.0 - confidence) / 2.0;
    let lo_q = chi2_quantile(&chi, edf, p);
    let hi_q = chi2_quantile(&chi, edf, 1.0 - p);
    let low = dev * (edf / hi_q).sqrt();
    let high = dev * (edf / lo_q).sqrt();
    if low.is_finite() && high.is_finite() {
        (low, high)
    } else {
        (dev, dev)
    }
}

/// Chi-square quantile by bisection on the CDF (statrs' own `inverse_cdf` is off by ~1e-3
/// at a few hundred degrees of freedom, more than the reference CIs allow).
fn chi2_quantile(chi: &ChiSquared, edf: f64, p: f64) -> f64 {
    let mut lo = 0.0f64;
    let mut hi = edf.max(1.0);
    while chi.cdf(hi) < p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi.cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-14 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Lag-1 autocorrelation (Riley 2004 eq. 2).
pub fn lag1_acf(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let mu = crate::phase::mean(x);
    let mut a = 0.0;
    for w in x.windows(2) {
        a += (w[0] - mu) * (w[1] - mu);
    }
    let b: f64 = x.iter().map(|v| (v - mu) * (v - mu)).sum();
    if b > 0.0 {
        a / b
    } else {
        0.0
    }
}

/// Residual of a least-squares polynomial (degree 1 or 2) in the sample index.
fn detrend(x: &[f64], deg: usize) -> Vec<f64> {
    let n = x.len();
    let c = (n as f64 - 1.0) / 2.0;
    let h = c.max(1.0);
    let t: Vec<f64> = (0..n).map(|i| (i as f64 - c) / h).collect();
    let k = deg + 1;
    // Normal equations in the scaled index (well conditioned for k <= 3).
    let mut a = [[0.0f64; 4]; 3];
    for (ti, xi) in t.iter().zip(x) {
        let p = [1.0, *ti, ti * ti];
        for r in 0..k {
            for q in 0..k {
                a[r][q] += p[r] * p[q];
            }
            a[r][3] += p[r] * xi;
        }
    }
    // Gaussian elimination with partial pivoting.
    for col in 0..k {
        let piv = (col..k)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        if a[col][col] == 0.0 {
            return x.to_vec();
        }
        for r in 0..k {
            if r != col {
                let f = a[r][col] / a[col][col];
                for q in col..4 {
                    a[r][q] -= f * a[col][q];
                }
            }
        }
    }
    let coef: Vec<f64> = (0..k).map(|r| a[r][3] / a[r][r]).collect();
    t.iter()
        .zip(x)
        .map(|(ti, xi)| {
            let p = [1.0, *ti, ti * ti];
            xi - (0..k).map(|r| coef[r] * p[r]).sum::<f64>()
        })
        .collect()
}

/// Result of the lag-1 ACF noise identification.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NoiseId {
    /// Integer noise exponent alpha (S_y ~ f^alpha).
    pub alpha: i32,
    /// Non-integer estimate of alpha.
    pub alpha_est: f64,
    /// Differences taken.
    pub d: u32,
    /// rho = r1 / (1 + r1) of the final series.
    pub rho: f64,
}

/// Most decimated points the noise identification reads (the first ones): the lag-1 ACF is
/// well determined long before this, and it bounds time and memory on 1e8-sample logs.
pub const NOISE_ID_MAX_POINTS: usize = 1 << 15;

/// Fewest decimated points the noise identification accepts. Riley & Greenhall suggest 30; on
/// a 32-point decimated random walk the quadratic detrend leaves a low lag-1 ACF often enough
/// to call white FM "white PM" (whose EDF is huge), so this crate asks for 100.
pub const NOISE_ID_MIN_POINTS: usize = 100;

/// Identifies the power-law noise at averaging factor `m` from phase data `x` (decimated by
/// `m`, at most [`NOISE_ID_MAX_POINTS`] points, quadratic trend removed), differencing at most
/// `dmax` times (2 for Allan, 3 for Hadamard). `None` when fewer than
/// [`NOISE_ID_MIN_POINTS`] decimated points remain.
pub fn noise_id_acf(x: &[f64], m: usize, dmax: u32) -> Option<NoiseId> {
    let m = m.max(1);
    let dec: Vec<f64> = x
        .iter()
        .step_by(m)
        .take(NOISE_ID_MAX_POINTS)
        .copied()
        .collect();
    if dec.len() < NOISE_ID_MIN_POINTS {
        return None;
    }
    let mut z = detrend(&dec, 2);
    let mut d = 0u32;
    loop {
        let r1 = lag1_acf(&z);
        let rho = r1 / (1.0 + r1);
        if rho < 0.25 || d >= dmax {
            let alpha_est = -2.0 * (rho + d as f64) + 2.0;
            let alpha = (-(2.0 * rho).round() - 2.0 * d as f64) as i32 + 2;
            return Some(NoiseId {
                alpha,
                alpha_est,
                d,
                rho,
            });
        }
        z = z.windows(2).map(|w| w[1] - w[0]).collect();
        d += 1;
        if z.len() < 2 {
            return None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_quantiles_are_accurate() {
        // scipy.stats.chi2.ppf(0.15865525393145707, 306.0915682342991) = 281.3762791722223
        let c = ChiSquared::new(306.0915682342991).unwrap();
        let q = chi2_quantile(&c, 306.0915682342991, 0.158_655_253_931_457_07);
        assert!((q / 281.376_279_172_222_3 - 1.0).abs() < 1e-10, "{q}");
        for edf in [1.5, 10.0, 306.0915682342991, 5000.0] {
            let c = ChiSquared::new(edf).unwrap();
            for p in [0.158_655_253_931_457_07, 0.841_344_746_068_542_9] {
                let q = chi2_quantile(&c, edf, p);
                assert!((c.cdf(q) - p).abs() < 1e-12, "{edf} {p} {q}");
            }
        }
    }

    #[test]
    fn white_fm_edf_simple_and_greenhall_agree_roughly() {
        let g = edf_greenhall(0, 2, 4, 1001, true, false).unwrap();
        let s = edf_simple(1001, 4, 0);
        assert!((g / s - 1.0).abs() < 0.2, "{g} vs {s}");
        assert!(edf_greenhall(-3, 2, 4, 1001, true, false).is_none());
    }

    #[test]
    fn simple_edf_is_sp1065_table5() {
        // allantools 2024.6 edf_simple(1001, m, alpha).
        let want = [
            (2, 1, 500.499),
            (2, 64, 466.780_149_413_020_3),
            (1, 4, 447.990_269_237_066_46),
            (0, 4, 345.974_720_931_242_7),
            (0, 64, 21.434_954_574_987_525),
            (-1, 4, 309.106_922_507_403_74),
            (-2, 64, 12.919_746_306_239_732),
        ];
        for (alpha, m, e) in want {
            let got = edf_simple(1001, m, alpha);
            assert!(
                (got / e - 1.0).abs() < 1e-12,
                "alpha {alpha} m {m}: {got} vs {e}"
            );
        }
        // SP 1065 gives 0.87 for FFM at m = 1; this crate never reports fewer than 1.
        assert_eq!(edf_simple(1001, 1, -1), 1.0);
    }

    #[test]
    fn detrend_removes_a_parabola() {
        let x: Vec<f64> = (0..50)
            .map(|i| 3.0 + 0.5 * i as f64 - 0.01 * (i * i) as f64)
            .collect();
        assert!(detrend(&x, 2).iter().all(|r| r.abs() < 1e-9));
    }
}
