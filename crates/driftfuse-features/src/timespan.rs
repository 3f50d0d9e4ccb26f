//! Durations written as strings (`"10s"`, `"1min"`, `"2h"`), parsed exactly to nanoseconds.

use std::fmt;

use serde::{Deserialize, Deserializer};

use crate::FeatureError;

/// Units accepted after the number, longest first so `ms` wins over `m`-prefixed lookups.
const UNITS: &[(&str, i64)] = &[
    ("ns", 1),
    ("us", 1_000),
    ("µs", 1_000),
    ("ms", 1_000_000),
    ("s", 1_000_000_000),
    ("min", 60_000_000_000),
    ("h", 3_600_000_000_000),
    ("d", 86_400_000_000_000),
];

/// A non-negative time span, held as whole nanoseconds.
///
/// Parsed from a number followed by one unit: `ns`, `us` (or `µs`), `ms`, `s`, `min`, `h`, `d`.
/// Decimals are allowed when the result is a whole number of nanoseconds (`"1.5s"`, `"0.25ms"`).
/// In TOML a `TimeSpan` is written as a string.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TimeSpan {
    ns: i64,
}

impl TimeSpan {
    /// A span of `ns` nanoseconds; `None` when negative.
    pub fn from_ns(ns: i64) -> Option<Self> {
        (ns >= 0).then_some(Self { ns })
    }

    /// A span of whole seconds (for defaults in spec types).
    pub const fn from_secs(s: u32) -> Self {
        Self {
            ns: s as i64 * 1_000_000_000,
        }
    }

    /// Parse `"10s"`, `"1min"`, `"2h"`, `"500ms"`, `"1.5s"`.
    ///
    /// # Errors
    /// [`FeatureError::InvalidDuration`] naming the input and what is wrong with it (missing number,
    /// unknown unit with the closest known one, negative, fractional nanoseconds, overflow).
    pub fn parse(input: &str) -> Result<Self, FeatureError> {
        let err = |reason: String| FeatureError::InvalidDuration {
            input: input.to_string(),
            reason,
        };
        let s = input.trim();
        if s.is_empty() {
            return Err(err(
                "empty string; write a number and a unit, e.g. \"10s\"".into()
            ));
        }
        if s.starts_with('-') {
            return Err(err("durations cannot be negative".into()));
        }
        let split = s
            .char_indices()
            .find(|(_, c)| !(c.is_ascii_digit() || *c == '.'))
            .map_or(s.len(), |(i, _)| i);
        let (number, unit) = (&s[..split], s[split..].trim());
        if number.is_empty() {
            return Err(err("no number before the unit; write e.g. \"10s\"".into()));
        }
        if unit.is_empty() {
            return Err(err(format!(
                "no unit after {number}; add one of {}",
                unit_list()
            )));
        }
        let Some(&(_, scale)) = UNITS.iter().find(|(u, _)| *u == unit) else {
            let best = UNITS
                .iter()
                .map(|(u, _)| (strsim::levenshtein(u, unit), *u))
                .min()
                .map(|(_, u)| u)
                .unwrap_or("s");
            return Err(err(format!(
                "unknown unit `{unit}` (did you mean `{best}`?); units: {}",
                unit_list()
            )));
        };
        let (int_part, frac_part) = match number.split_once('.') {
            Some((i, f)) => (i, f),
            None => (number, ""),
        };
        if frac_part.contains('.') || (int_part.is_empty() && frac_part.is_empty()) {
            return Err(err(format!("`{number}` is not a number")));
        }
        let overflow = || err("too large (more than about 292 years)".into());
        let int_value: i64 = if int_part.is_empty() {
            0
        } else {
            int_part.parse().map_err(|_| overflow())?
        };
        let mut ns = int_value.checked_mul(scale).ok_or_else(overflow)?;
        if !frac_part.is_empty() {
            let digits = frac_part.trim_end_matches('0');
            if !digits.is_empty() {
                // A unit is at most 8.64e13 ns, so a fraction with more digits than fit in the
                // exact arithmetic below cannot be a whole number of nanoseconds anyway.
                let too_many = || {
                    err(format!(
                        "too many decimal places ({}); a duration is held in whole nanoseconds",
                        digits.len()
                    ))
                };
                let frac: i128 = digits.parse().map_err(|_| too_many())?;
                let denom = u32::try_from(digits.len())
                    .ok()
                    .and_then(|n| 10_i128.checked_pow(n))
                    .ok_or_else(too_many)?;
                let scaled = frac.checked_mul(i128::from(scale)).ok_or_else(too_many)?;
                if scaled % denom != 0 {
                    return Err(err("not a whole number of nanoseconds".into()));
                }
                let add = i64::try_from(scaled / denom).map_err(|_| overflow())?;
                ns = ns.checked_add(add).ok_or_else(overflow)?;
            }
        }
        Ok(Self { ns })
    }

    /// The span in nanoseconds.
    pub fn as_ns(self) -> i64 {
        self.ns
    }

    /// The span in seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.ns as f64 * 1e-9
    }

    /// True for a zero span.
    pub fn is_zero(self) -> bool {
        self.ns == 0
    }
}

fn unit_list() -> String {
    UNITS.iter().map(|(u, _)| *u).collect::<Vec<_>>().join(", ")
}

impl fmt::Display for TimeSpan {
    /// The largest unit that divides the span exactly, e.g. `10s`, `90s`, `2h`, `1500ms`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.ns == 0 {
            return write!(f, "0s");
        }
        let (unit, scale) = UNITS
            .iter()
            .rev()
            .find(|(u, scale)| *u != "µs" && self.ns % scale == 0)
            .copied()
            .unwrap_or(("ns", 1));
        write!(f, "{}{unit}", self.ns / scale)
    }
}

impl std::str::FromStr for TimeSpan {
    type Err = FeatureError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl<'de> Deserialize<'de> for TimeSpan {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = String::deserialize(deserializer)?;
        Self::parse(&s).map_err(serde::de::Error::custom)
    }
}

impl serde::Serialize for TimeSpan {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_units_and_decimals() {
        let ns = |s: &str| TimeSpan::parse(s).map(TimeSpan::as_ns);
        assert_eq!(ns("10s").ok(), Some(10_000_000_000));
        assert_eq!(ns("1min").ok(), Some(60_000_000_000));
        assert_eq!(ns("2h").ok(), Some(7_200_000_000_000));
        assert_eq!(ns("500ms").ok(), Some(500_000_000));
        assert_eq!(ns("1.5s").ok(), Some(1_500_000_000));
        assert_eq!(ns(".25ms").ok(), Some(250_000));
        assert_eq!(ns("7ns").ok(), Some(7));
        assert_eq!(ns(" 3 d ").ok(), Some(3 * 86_400_000_000_000));
        assert_eq!(ns("0s").ok(), Some(0));
    }

    #[test]
    fn errors_say_what_is_wrong() {
        let msg = |s: &str| {
            TimeSpan::parse(s)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(msg("10").contains("no unit"), "{}", msg("10"));
        assert!(msg("s").contains("no number"));
        assert!(
            msg("10mins").contains("did you mean `min`"),
            "{}",
            msg("10mins")
        );
        assert!(msg("-1s").contains("negative"));
        assert!(msg("1.5ns").contains("whole number"));
        assert!(msg("1.2.3s").contains("not a number"));
        assert!(msg("99999999999d").contains("too large"));
        assert!(msg("").contains("empty"));
        // Long decimals used to overflow `frac * scale` (a panic in debug builds).
        for long in [
            "0.1111111111111111111111111111111s",
            "0.1111111111111111111111111111111d",
            "1.99999999999999999999999999999999999999999999s",
        ] {
            assert!(
                msg(long).contains("too many decimal places"),
                "{}",
                msg(long)
            );
        }
        assert_eq!(
            TimeSpan::parse("1.000000000000000000000000000000000000000000s")
                .ok()
                .map(TimeSpan::as_ns),
            Some(1_000_000_000)
        );
    }

    #[test]
    fn display_round_trips() {
        for s in ["10s", "90s", "2h", "1500ms", "1min", "3ns", "0s"] {
            let t = TimeSpan::parse(s).ok();
            assert_eq!(t.map(|t| t.to_string()).as_deref(), Some(s));
        }
        assert_eq!(
            TimeSpan::parse("60s")
                .ok()
                .map(|t| t.to_string())
                .as_deref(),
            Some("1min")
        );
    }
}
