//! Durations written as strings (`"10s"`, `"1min"`, `"2h"`), parsed exactly to nanoseconds.

use std::fmt;

use serde::{Deserialize, Deserializer};

use crate::FeatureError;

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
        driftfuse_core::duration::parse_ns(input)
            .map(|ns| Self { ns })
            .map_err(|e| FeatureError::InvalidDuration {
                input: e.input,
                reason: e.reason,
            })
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

impl fmt::Display for TimeSpan {
    /// The largest unit that divides the span exactly, e.g. `10s`, `90s`, `2h`, `1500ms`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&driftfuse_core::duration::format_ns(self.ns))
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
