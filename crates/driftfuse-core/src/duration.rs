//! Durations written as strings: a number, then one unit.
//!
//! Units: `ns`, `us` (or `µs`), `ms`, `s`, `min`, `h`, `d`. [`parse_ns`] is exact: decimals are
//! allowed when the result is a whole number of nanoseconds (`"1.5s"`, `"0.25ms"`), and the
//! result is an `i64` count. [`parse_seconds`] is for lengths of simulated time: a positive
//! `f64` number of seconds, at most [`MAX_SECONDS`], where a bare number means seconds and an
//! exponent is allowed (`"1e3s"`). Both read the same unit table and give the same
//! [`DurationError`].

/// Units accepted after the number, with their length in nanoseconds.
pub const UNITS: &[(&str, i64)] = &[
    ("ns", 1),
    ("us", 1_000),
    ("µs", 1_000),
    ("ms", 1_000_000),
    ("s", 1_000_000_000),
    ("min", 60_000_000_000),
    ("h", 3_600_000_000_000),
    ("d", 86_400_000_000_000),
];

/// The longest duration [`parse_seconds`] accepts: 365 days.
pub const MAX_SECONDS: f64 = 365.0 * 86_400.0;

/// A duration that could not be read: the input and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid duration `{input}`: {reason}")]
pub struct DurationError {
    /// The text given.
    pub input: String,
    /// What is wrong, and what to write instead.
    pub reason: String,
}

fn unit_list() -> String {
    UNITS.iter().map(|(u, _)| *u).collect::<Vec<_>>().join(", ")
}

/// The unit's length in ns, or an error naming the closest known unit.
fn unit_ns(unit: &str, err: &dyn Fn(String) -> DurationError) -> Result<i64, DurationError> {
    if let Some(&(_, scale)) = UNITS.iter().find(|(u, _)| *u == unit) {
        return Ok(scale);
    }
    let best = UNITS
        .iter()
        .map(|(u, _)| (strsim::levenshtein(u, unit), *u))
        .min()
        .map_or("s", |(_, u)| u);
    Err(err(format!(
        "unknown unit `{unit}` (did you mean `{best}`?); units: {}",
        unit_list()
    )))
}

/// Parses `"10s"`, `"1min"`, `"2h"`, `"500ms"`, `"1.5s"` exactly into nanoseconds.
///
/// # Errors
/// [`DurationError`] naming the input and what is wrong (missing number or unit, unknown unit
/// with the closest known one, negative, fractional nanoseconds, overflow).
pub fn parse_ns(input: &str) -> Result<i64, DurationError> {
    let err = |reason: String| DurationError {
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
    let scale = unit_ns(unit, &err)?;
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
    let digits = frac_part.trim_end_matches('0');
    if !digits.is_empty() {
        // A unit is at most 8.64e13 ns, so a fraction with more digits than fit in the exact
        // arithmetic below cannot be a whole number of nanoseconds anyway.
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
    Ok(ns)
}

/// Prints `ns` in the largest unit that divides it exactly: `10s`, `90min`, `2h`, `1500ms`.
pub fn format_ns(ns: i64) -> String {
    if ns == 0 {
        return "0s".into();
    }
    let (unit, scale) = UNITS
        .iter()
        .rev()
        .find(|(u, scale)| *u != "µs" && ns % scale == 0)
        .copied()
        .unwrap_or(("ns", 1));
    format!("{}{unit}", ns / scale)
}

/// Parses `"90s"`, `"30min"`, `"2h"`, `"1.5h"`, `"500ms"`, `"1d"`, `"1e3s"` into seconds: positive,
/// at most [`MAX_SECONDS`]; a bare number is seconds.
///
/// # Errors
/// [`DurationError`]: not a number, an unknown unit (with the closest known one), not positive,
/// longer than a year.
pub fn parse_seconds(input: &str) -> Result<f64, DurationError> {
    let err = |reason: String| DurationError {
        input: input.to_string(),
        reason,
    };
    let t = input.trim();
    let b = t.as_bytes();
    // Numeric prefix: sign, digits / `.` / `_`, then an optional exponent `e[+-]digits` (no unit
    // starts with `e`, so `1e3s` is 1000 s).
    let mut i = 0;
    if matches!(b.first(), Some(b'+' | b'-')) {
        i = 1;
    }
    while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.' || b[i] == b'_') {
        i += 1;
    }
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let mut j = i + 1;
        if matches!(b.get(j), Some(b'+' | b'-')) {
            j += 1;
        }
        if b.get(j).is_some_and(u8::is_ascii_digit) {
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            i = j;
        }
    }
    let (num, unit) = t.split_at(i);
    let value: f64 = num.replace('_', "").parse().map_err(|_| {
        err(format!(
            "not a duration like \"90s\", \"30min\", \"2h\" (a number, then one of {})",
            unit_list()
        ))
    })?;
    let unit = unit.trim();
    let scale_s = if unit.is_empty() {
        1.0
    } else {
        // Exact for every unit (a correctly rounded quotient of two exact integers).
        unit_ns(unit, &err)? as f64 / 1e9
    };
    let s = value * scale_s;
    if s.is_nan() || s <= 0.0 {
        return Err(err("must be positive".into()));
    }
    if s > MAX_SECONDS {
        return Err(err(format!(
            "longer than the maximum of 365 d ({MAX_SECONDS} s)"
        )));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_parse_and_print_round_trip() {
        for (text, ns) in [
            ("10s", 10_000_000_000),
            ("1min", 60_000_000_000),
            ("2h", 7_200_000_000_000),
            ("500ms", 500_000_000),
            ("1.5s", 1_500_000_000),
            (".25ms", 250_000),
            ("7ns", 7),
            (" 3 d ", 3 * 86_400_000_000_000),
        ] {
            assert_eq!(parse_ns(text), Ok(ns), "{text}");
            assert_eq!(parse_ns(&format_ns(ns)), Ok(ns));
        }
        assert_eq!(format_ns(5_400_000_000_000), "90min");
        for bad in [
            "",
            "-1s",
            "s",
            "10",
            "1.2.3s",
            "0.5ns",
            "10 parsecs",
            "1e3s",
        ] {
            assert!(parse_ns(bad).is_err(), "{bad}");
        }
        let e = parse_ns("10sec").unwrap_err();
        assert!(e.reason.contains("did you mean `s`"), "{e}");
    }

    #[test]
    fn seconds_parse_is_the_simulators() {
        assert_eq!(parse_seconds("90s"), Ok(90.0));
        assert_eq!(parse_seconds("30min"), Ok(1800.0));
        assert_eq!(parse_seconds("1.5h"), Ok(5400.0));
        assert_eq!(parse_seconds("1e3s"), Ok(1000.0));
        assert_eq!(parse_seconds("250"), Ok(250.0));
        assert_eq!(parse_seconds("1_000s"), Ok(1000.0));
        assert!((parse_seconds("500ms").unwrap() - 0.5).abs() < 1e-15);
        for bad in ["0s", "-5s", "3 parsecs", "400d", "NaN s", ""] {
            assert!(parse_seconds(bad).is_err(), "{bad}");
        }
    }
}
