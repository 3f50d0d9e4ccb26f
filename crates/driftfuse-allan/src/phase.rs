//! Phase (integrated rate, or angle) series: the common input of every deviation.

use crate::error::{AllanError, Result};
use rayon::prelude::*;

/// A gap-free phase series `x[0..L)` sampled every `tau0_s`.
///
/// Physical phase is `scale * x[i]`; for rate input `x` is the running sum of
/// `rate - mean(rate)` in samples (so `scale = tau0_s`), which saves a multiply pass and keeps
/// the numbers near unit size. For angle input `scale = 1`. The unit of phase is the rate unit
/// times seconds (deg/h·s for deg/h rate), so deviations come out in the rate unit.
#[derive(Debug, Clone)]
pub struct Phase {
    x: Vec<f64>,
    scale: f64,
    tau0_s: f64,
    n_samples: usize,
}

fn check_rate(rate_hz: f64) -> Result<f64> {
    if rate_hz.is_finite() && rate_hz > 0.0 {
        Ok(1.0 / rate_hz)
    } else {
        Err(AllanError::BadRate { rate_hz })
    }
}

/// Index of the first NaN/infinite sample: a branch-free (vectorized) scan of fixed blocks in
/// parallel, then an exact search inside the first bad block.
pub(crate) fn first_non_finite(v: &[f64]) -> Option<usize> {
    let ok: Vec<bool> = v
        .par_chunks(CONV_CHUNK)
        .map(|c| c.iter().fold(true, |a, x| a & x.is_finite()))
        .collect();
    let b = ok.iter().position(|&o| !o)?;
    let start = b * CONV_CHUNK;
    v[start..]
        .iter()
        .position(|x| !x.is_finite())
        .map(|i| start + i)
}

fn check_finite(v: &[f64]) -> Result<()> {
    match first_non_finite(v) {
        Some(index) => Err(AllanError::NonFinite {
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

/// Samples per block of the mean and of the integration. Fixed, so results do not depend on
/// the thread count.
const CONV_CHUNK: usize = 1 << 18;
/// Blocks integrated side by side in one loop (independent add chains hide the add latency).
const INTERLEAVE: usize = 4;

/// Sum in 8 lanes (vectorizes; error grows with N/8, not N).
fn lane_sum(v: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let mut it = v.chunks_exact(8);
    for c in &mut it {
        for k in 0..8 {
            lanes[k] += c[k];
        }
    }
    let r: f64 = it.remainder().iter().sum();
    ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3]))
        + ((lanes[4] + lanes[5]) + (lanes[6] + lanes[7]))
        + r
}

/// Block sums (parallel, fixed blocks).
fn block_sums(v: &[f64]) -> Vec<f64> {
    v.par_chunks(CONV_CHUNK).map(lane_sum).collect()
}

/// Mean, summed in fixed blocks and then in block order.
pub(crate) fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    block_sums(v).iter().sum::<f64>() / v.len() as f64
}

/// Integrates one block in place; `w[k]` holds `y[start + 1 + k]` and receives
/// `x[start + 1 + k]`; `first = y[start]`, `off = x[start]`.
#[inline(always)]
fn integrate_block(w: &mut [f64], first: f64, off: f64, mu: f64) {
    let mut prev = first;
    let mut a = off;
    for v in w.iter_mut() {
        let cur = *v;
        a += prev - mu;
        *v = a;
        prev = cur;
    }
}

/// In place: `y[0..n)` (with one spare slot at `y[n]`) becomes `[0, cumsum(y - mu)]`.
/// Blocks are integrated in parallel from their starting offsets (block sums added in order),
/// and each block writes one place to the right, so no block writes what another reads.
fn integrate_in_place(y: &mut [f64], mu: f64, sums: &[f64]) {
    let n = y.len() - 1;
    let mut offsets = Vec::with_capacity(sums.len());
    let mut acc = 0.0;
    for (b, s) in sums.iter().enumerate() {
        offsets.push(acc);
        let len = CONV_CHUNK.min(n - b * CONV_CHUNK);
        acc += s - len as f64 * mu;
    }
    let firsts: Vec<f64> = (0..n).step_by(CONV_CHUNK).map(|s| y[s]).collect();
    y[1..]
        .par_chunks_mut(CONV_CHUNK * INTERLEAVE)
        .enumerate()
        .for_each(|(g, w)| {
            let b0 = g * INTERLEAVE;
            let mut parts: Vec<&mut [f64]> = w.chunks_mut(CONV_CHUNK).collect();
            if parts.len() == INTERLEAVE && parts.iter().all(|p| p.len() == CONV_CHUNK) {
                let mut prev = [0.0f64; INTERLEAVE];
                let mut a = [0.0f64; INTERLEAVE];
                prev.copy_from_slice(&firsts[b0..b0 + INTERLEAVE]);
                a.copy_from_slice(&offsets[b0..b0 + INTERLEAVE]);
                let [p0, p1, p2, p3] = parts.as_mut_slice() else {
                    return;
                };
                for k in 0..CONV_CHUNK {
                    let cur = [p0[k], p1[k], p2[k], p3[k]];
                    for l in 0..INTERLEAVE {
                        a[l] += prev[l] - mu;
                    }
                    p0[k] = a[0];
                    p1[k] = a[1];
                    p2[k] = a[2];
                    p3[k] = a[3];
                    prev = cur;
                }
            } else {
                for (l, p) in parts.iter_mut().enumerate() {
                    integrate_block(p, firsts[b0 + l], offsets[b0 + l], mu);
                }
            }
        });
    y[0] = 0.0;
}

impl Phase {
    /// Phase from rate samples (frequency data), copying: `x = [0, cumsum(y - mean y)]`, as allantools.
    ///
    /// Errors on a NaN/infinite sample (split gaps first, see [`crate::segments`]) or fewer than
    /// 2 samples.
    pub fn from_rate(rate: &[f64], rate_hz: f64) -> Result<Phase> {
        let tau0_s = check_rate(rate_hz)?;
        Self::from_rate_vec_checked(rate.to_vec(), tau0_s)
    }

    /// Like [`Phase::from_rate`] but converts the buffer in place (one extra element), so a
    /// 1e8-sample series needs no second 800 MB array. (Growing by one element is a `realloc`;
    /// glibc serves large buffers by mmap and grows them with mremap, without a copy: measured
    /// peak 1.01 x the input at 1e8 samples.)
    pub fn from_rate_vec(rate: Vec<f64>, rate_hz: f64) -> Result<Phase> {
        let tau0_s = check_rate(rate_hz)?;
        Self::from_rate_vec_checked(rate, tau0_s)
    }

    fn from_rate_vec_checked(mut y: Vec<f64>, tau0_s: f64) -> Result<Phase> {
        if y.len() < 2 {
            return Err(AllanError::TooShort { n: y.len(), min: 2 });
        }
        let n = y.len();
        // A NaN or infinity makes its block's sum non-finite, so the sums double as the check.
        let sums = block_sums(&y);
        if sums.iter().any(|s| !s.is_finite()) {
            check_finite(&y)?;
            return Err(AllanError::BadOption {
                name: "samples",
                reason: "their sum overflows f64; rescale the input (e.g. another --unit)".into(),
            });
        }
        let mu = sums.iter().sum::<f64>() / n as f64;
        // Large buffers are mmapped by the allocator, so this grows in place (mremap), not by copy.
        y.reserve_exact(1);
        y.push(0.0);
        integrate_in_place(&mut y, mu, &sums);
        Ok(Phase {
            x: y,
            scale: tau0_s,
            tau0_s,
            n_samples: n,
        })
    }

    /// Phase from angle samples (cumulative angle, e.g. scaled RLG pulse counts), copying.
    pub fn from_angle(angle: &[f64], rate_hz: f64) -> Result<Phase> {
        Self::from_angle_vec(angle.to_vec(), rate_hz)
    }

    /// Phase from angle samples, taking the buffer as is.
    pub fn from_angle_vec(angle: Vec<f64>, rate_hz: f64) -> Result<Phase> {
        let tau0_s = check_rate(rate_hz)?;
        if angle.len() < 3 {
            return Err(AllanError::TooShort {
                n: angle.len(),
                min: 3,
            });
        }
        check_finite(&angle)?;
        Ok(Phase {
            n_samples: angle.len(),
            x: angle,
            scale: 1.0,
            tau0_s,
        })
    }

    /// The stored (unscaled) phase values; physical phase is `scale() * x`.
    pub fn as_slice(&self) -> &[f64] {
        &self.x
    }

    /// Factor from stored to physical phase.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Sample interval in seconds.
    pub fn tau0_s(&self) -> f64 {
        self.tau0_s
    }

    /// Number of phase points `L` (rate samples + 1 for rate input).
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Number of input samples behind this phase (rate samples, or angle samples).
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// True when there are no phase points (never, for a constructed `Phase`).
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// How NaN / infinite samples (gaps) are handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum GapPolicy {
    /// Any non-finite sample is an error naming its index (the default: gaps must be a decision).
    #[default]
    Error,
    /// Split the series at every run of non-finite samples; each segment is analysed on its own
    /// and, per tau, the sums of squares and term counts of all segments long enough are pooled
    /// (EDFs add). Segments shorter than 3 samples are dropped.
    Split,
}

/// Contiguous runs of finite samples, as `(start, end)` index ranges (end exclusive), each at
/// least `min_len` long.
pub fn segments(v: &[f64], min_len: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, x) in v.iter().enumerate() {
        match (x.is_finite(), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                if i - s >= min_len {
                    out.push((s, i));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        if v.len() - s >= min_len {
            out.push((s, v.len()));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_to_phase_matches_cumsum() {
        let y = [1.0, 3.0, 2.0, 6.0];
        let p = Phase::from_rate(&y, 2.0).unwrap();
        // mean 3: increments -2, 0, -1, 3
        assert_eq!(p.as_slice(), &[0.0, -2.0, -2.0, -3.0, 0.0]);
        assert_eq!(p.scale(), 0.5);
    }

    #[test]
    fn parallel_integration_matches_sequential() {
        let n = 9 * CONV_CHUNK + 123;
        let y: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.1).sin() + 5.0).collect();
        let p = Phase::from_rate(&y, 1.0).unwrap();
        let mu = mean(&y);
        let mut acc = 0.0;
        let mut worst = 0.0f64;
        for (i, v) in y.iter().enumerate() {
            acc += v - mu;
            worst = worst.max((p.as_slice()[i + 1] - acc).abs());
        }
        assert_eq!(p.len(), n + 1);
        assert_eq!(p.as_slice()[0], 0.0);
        assert!(worst < 1e-8, "{worst}");
    }

    #[test]
    fn nan_is_reported_with_index() {
        let err = Phase::from_rate(&[1.0, f64::NAN, 2.0], 1.0).unwrap_err();
        assert!(matches!(err, AllanError::NonFinite { index: 1, .. }));
        assert!(Phase::from_rate(&[1.0, 2.0], 0.0).is_err());
    }

    #[test]
    fn segments_split_at_gaps() {
        let v = [1.0, 2.0, f64::NAN, 3.0, f64::NAN, f64::NAN, 4.0, 5.0, 6.0];
        assert_eq!(segments(&v, 2), vec![(0, 2), (6, 9)]);
        assert_eq!(segments(&v, 1), vec![(0, 2), (3, 4), (6, 9)]);
    }
}
