//! Choice of averaging factors `m` (tau = m * tau0).

use crate::dev::Deviation;
use crate::error::{AllanError, Result};

/// Which taus to evaluate.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum TauSet {
    /// m = 1, 2, 4, 8, ... (the default).
    #[default]
    Octave,
    /// Stable32 style m = 1, 2, 4, 10, 20, 40, 100, ...
    Decade,
    /// Every m = 1, 2, 3, ...
    All,
    /// `k` log-spaced m per decade: m = round(10^(j/k)), duplicates removed.
    PerDecade(u32),
    /// Explicit taus in seconds; m = floor(tau * rate) (with a 1e-9 guard against
    /// representation error, so 0.3 s at 10 Hz gives m = 3).
    Taus(Vec<f64>),
    /// Explicit averaging factors.
    Ms(Vec<usize>),
}

impl std::str::FromStr for TauSet {
    type Err = AllanError;
    /// `octave`, `decade`, `all`, or a positive integer `N` (N per decade).
    fn from_str(s: &str) -> Result<TauSet> {
        match s.trim().to_ascii_lowercase().as_str() {
            "octave" => Ok(TauSet::Octave),
            "decade" => Ok(TauSet::Decade),
            "all" => Ok(TauSet::All),
            other => match other.parse::<u32>() {
                Ok(k) if (1..=1000).contains(&k) => Ok(TauSet::PerDecade(k)),
                _ => Err(AllanError::BadOption {
                    name: "taus",
                    reason: format!(
                        "`{s}` is not one of octave, decade, all or a count per decade 1..=1000"
                    ),
                }),
            },
        }
    }
}

/// The stop rule: the largest m a generated tau set (octave, decade, all, per-decade) may reach.
/// Explicit lists (`Taus`, `Ms`) are only filtered by the estimator having at least 2 terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// m <= (L - 1) / 4 for L phase points, i.e. tau <= T/4 (Stable32's limit; the default).
    #[default]
    QuarterLength,
    /// Keep every m whose estimator has at least this many terms (2 = allantools' behaviour).
    MinTerms(usize),
}

/// Averaging factors of `set` for `dev` on `len` phase points at `rate_hz`, ascending and
/// unique. Errors when none is left.
pub fn select_ms(
    set: &TauSet,
    stop: StopRule,
    dev: Deviation,
    len: usize,
    rate_hz: f64,
) -> Result<Vec<usize>> {
    let enough = |m: usize| dev.n_terms(len, m) >= 2;
    let limit = |m: usize| match stop {
        StopRule::QuarterLength => m <= len.saturating_sub(1) / 4 && enough(m),
        StopRule::MinTerms(k) => dev.n_terms(len, m) >= k.max(1) && enough(m),
    };
    let mut ms: Vec<usize> = Vec::new();
    match set {
        TauSet::Octave => {
            let mut m = 1usize;
            while limit(m) {
                ms.push(m);
                m *= 2;
            }
        }
        TauSet::Decade => {
            let mut p = 1usize;
            'outer: loop {
                for f in [1usize, 2, 4] {
                    let m = f * p;
                    if !limit(m) {
                        break 'outer;
                    }
                    ms.push(m);
                }
                p *= 10;
            }
        }
        TauSet::All => {
            let mut m = 1usize;
            while limit(m) {
                ms.push(m);
                m += 1;
            }
        }
        TauSet::PerDecade(k) => {
            let k = (*k).max(1) as f64;
            let mut j = 0u32;
            loop {
                let m = 10f64.powf(j as f64 / k).round() as usize;
                if !limit(m) {
                    break;
                }
                ms.push(m);
                j += 1;
            }
        }
        TauSet::Taus(taus) => {
            for &t in taus {
                if t.is_finite() && t > 0.0 {
                    let m = (t * rate_hz * (1.0 + 1e-9)).floor() as usize;
                    if m >= 1 && enough(m) {
                        ms.push(m);
                    }
                }
            }
        }
        TauSet::Ms(list) => ms.extend(list.iter().copied().filter(|&m| m >= 1 && enough(m))),
    }
    ms.sort_unstable();
    ms.dedup();
    if ms.is_empty() {
        return Err(AllanError::NoTaus {
            reason: format!(
                "{len} phase points leave no averaging factor for {} with {set:?}; use a longer series or smaller taus",
                dev.name()
            ),
        });
    }
    Ok(ms)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn octave_and_decade_respect_quarter_rule() {
        let ms = select_ms(
            &TauSet::Octave,
            StopRule::QuarterLength,
            Deviation::Oadev,
            1001,
            1.0,
        )
        .unwrap();
        assert_eq!(ms, vec![1, 2, 4, 8, 16, 32, 64, 128]);
        let ms = select_ms(
            &TauSet::Decade,
            StopRule::QuarterLength,
            Deviation::Oadev,
            1001,
            1.0,
        )
        .unwrap();
        assert_eq!(ms, vec![1, 2, 4, 10, 20, 40, 100, 200]);
        let ms = select_ms(
            &TauSet::Octave,
            StopRule::MinTerms(2),
            Deviation::Oadev,
            1001,
            1.0,
        )
        .unwrap();
        assert_eq!(*ms.last().unwrap(), 256);
    }

    #[test]
    fn explicit_taus_floor_with_guard() {
        let ms = select_ms(
            &TauSet::Taus(vec![0.3, 0.05, 1.0]),
            StopRule::QuarterLength,
            Deviation::Oadev,
            1000,
            10.0,
        )
        .unwrap();
        assert_eq!(ms, vec![3, 10]);
        assert!("7".parse::<TauSet>().is_ok());
        assert!("bogus".parse::<TauSet>().is_err());
    }
}
