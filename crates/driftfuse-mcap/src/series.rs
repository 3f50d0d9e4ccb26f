//! One numeric field of one topic as an evenly sampled series, with NaN where samples are
//! missing: what an Allan analysis of a logged rate needs.

use std::path::Path;

use crate::{read_signals, IngestError, ReadOptions, SignalSpec};

/// The NaN gap fill may make at most this many times the message count...
pub const GAP_FILL_FACTOR: usize = 10;
/// ...or this many samples, whichever is larger (80 MB of f64)...
pub const GAP_FILL_FLOOR: usize = 10_000_000;
/// ...and never more than this (8 GB of f64).
pub const GAP_FILL_CEILING: usize = 1_000_000_000;

/// Longest series the gap fill may make from `n` messages.
fn max_filled_len(n: usize) -> usize {
    n.saturating_mul(GAP_FILL_FACTOR)
        .clamp(GAP_FILL_FLOOR, GAP_FILL_CEILING)
        .max(n)
}

/// Reads `field` of `topic` as a series at `rate_hz`: messages in log-time order, and where two
/// messages are more than 1.5 sample intervals apart, `round(step / interval) - 1` NaN samples
/// between them (a gap the analysis splits at or rejects, never fills). A fill that would make
/// more than [`GAP_FILL_FACTOR`] times the messages (at least [`GAP_FILL_FLOOR`], at most
/// [`GAP_FILL_CEILING`]) is an error: the rate is wrong or the log holds separate sessions.
pub fn read_series(
    path: &Path,
    topic: &str,
    field: &str,
    rate_hz: f64,
) -> Result<Vec<f64>, IngestError> {
    let mut all = read_series_many(path, topic, &[field], rate_hz)?;
    all.pop().ok_or_else(|| IngestError::Series {
        path: path.into(),
        topic: topic.into(),
        field: field.into(),
        reason: "no such signal was read".into(),
    })
}

/// [`read_series`] for several fields of one topic (the axes of a gyro), read in one pass over
/// the file; one series per field, in `fields` order.
pub fn read_series_many(
    path: &Path,
    topic: &str,
    fields: &[&str],
    rate_hz: f64,
) -> Result<Vec<Vec<f64>>, IngestError> {
    let err = |field: &str, reason: String| IngestError::Series {
        path: path.into(),
        topic: topic.into(),
        field: field.into(),
        reason,
    };
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(err(
            fields.first().copied().unwrap_or(""),
            format!("the sample rate {rate_hz} Hz is not a positive number; give the topic's rate"),
        ));
    }
    let names: Vec<String> = (0..fields.len()).map(|i| format!("series{i}")).collect();
    let specs: Vec<SignalSpec> = names
        .iter()
        .zip(fields)
        .map(|(n, f)| SignalSpec::new(n, topic, f))
        .collect();
    let set = read_signals(path, &specs, &ReadOptions::default())?;
    names
        .iter()
        .zip(fields)
        .map(|(name, field)| {
            let sig = set
                .get(name)
                .ok_or_else(|| err(field, "no such signal was read".into()))?;
            even_series(&sig.frame, rate_hz).map_err(|e| match e {
                SeriesProblem::Frame(source) => IngestError::Frame {
                    signal: (*field).to_string(),
                    source,
                },
                SeriesProblem::Reason(r) => err(field, r),
            })
        })
        .collect()
}

enum SeriesProblem {
    Frame(polars::error::PolarsError),
    Reason(String),
}

/// One signal's frame (`t_ns`, `value`) as an even series at `rate_hz`, NaN in the gaps.
fn even_series(frame: &polars::frame::DataFrame, rate_hz: f64) -> Result<Vec<f64>, SeriesProblem> {
    let t = frame
        .column("t_ns")
        .and_then(|c| c.i64().cloned())
        .map_err(SeriesProblem::Frame)?;
    let v = frame
        .column("value")
        .and_then(|c| c.f64().cloned())
        .map_err(SeriesProblem::Frame)?;
    if v.is_empty() {
        return Err(SeriesProblem::Reason("the topic has no messages".into()));
    }
    let dt_ns = 1e9 / rate_hz;
    let stamps: Vec<i64> = t.iter().map(|ti| ti.unwrap_or(i64::MIN)).collect();
    let missing_after = |p: i64, ti: i64| -> f64 {
        let step = ti as f64 - p as f64;
        let missing = (step / dt_ns).round() - 1.0;
        if missing > 0.0 && step > 1.5 * dt_ns {
            missing
        } else {
            0.0
        }
    };
    let n = stamps.len();
    // Count what the fill would make first: a few messages far apart would otherwise ask for an
    // absurd allocation (6 messages 9e8 s apart at 1 Hz = 4.5e9 samples).
    let filled: f64 = stamps
        .windows(2)
        .map(|w| missing_after(w[0], w[1]))
        .sum::<f64>()
        + n as f64;
    let limit = max_filled_len(n);
    if filled > limit as f64 {
        return Err(SeriesProblem::Reason(format!(
            "the timestamps have huge gaps: filling them with NaN at {rate_hz} Hz would make \
             {filled:.0} samples from {n} messages (at most {limit}, {GAP_FILL_FACTOR}x the \
             message count or {GAP_FILL_FLOOR}); check that the rate is the topic's real rate, \
             or cut the recording into its gap-free parts"
        )));
    }
    let mut out = Vec::with_capacity(filled as usize);
    let mut prev: Option<i64> = None;
    for (&ti, vi) in stamps.iter().zip(v.iter()) {
        if let Some(p) = prev {
            let missing = missing_after(p, ti);
            if missing > 0.0 {
                out.extend(std::iter::repeat_n(f64::NAN, missing as usize));
            }
        }
        prev = Some(ti);
        out.push(vi.unwrap_or(f64::NAN));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fill_limit_grows_with_the_log_and_stays_bounded() {
        assert_eq!(max_filled_len(10), GAP_FILL_FLOOR);
        assert_eq!(max_filled_len(5_000_000), 50_000_000);
        assert_eq!(max_filled_len(usize::MAX / 2), usize::MAX / 2);
        assert_eq!(max_filled_len(200_000_000), GAP_FILL_CEILING);
    }
}
