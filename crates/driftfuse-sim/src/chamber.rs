//! The chamber's set point over time: validated segments (holds and ramps) made into a
//! piecewise-linear profile. The spec's TOML form (`[[chamber.segment]]`) is read and checked in
//! `spec.rs`, which hands this module plain [`Segment`]s; this module knows nothing of TOML, so
//! the two do not import each other.

use crate::error::SimError;

/// A validated segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Segment {
    /// Hold the set point for `duration_s`.
    Hold { duration_s: f64 },
    /// Ramp the set point to `to_celsius` at `rate_celsius_per_s` (> 0).
    Ramp {
        to_celsius: f64,
        rate_celsius_per_s: f64,
    },
}

/// Chamber set point as a function of time.
#[derive(Debug, Clone)]
pub(crate) struct Profile {
    /// (start s, end s, start °C, end °C)
    pieces: Vec<(f64, f64, f64, f64)>,
    start_celsius: f64,
}

impl Profile {
    /// The profile that starts at `start_celsius` and runs `segments` in order.
    pub(crate) fn new(start_celsius: f64, segments: &[Segment]) -> Self {
        let mut t = 0.0;
        let mut temp = start_celsius;
        let mut pieces = Vec::new();
        for seg in segments {
            match *seg {
                Segment::Hold { duration_s } => {
                    pieces.push((t, t + duration_s, temp, temp));
                    t += duration_s;
                }
                Segment::Ramp {
                    to_celsius,
                    rate_celsius_per_s,
                } => {
                    let d = (to_celsius - temp).abs() / rate_celsius_per_s;
                    pieces.push((t, t + d, temp, to_celsius));
                    t += d;
                    temp = to_celsius;
                }
            }
        }
        Self {
            pieces,
            start_celsius,
        }
    }

    pub(crate) fn duration_s(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.1)
    }

    pub(crate) fn at(&self, t: f64) -> f64 {
        for &(a, b, ta, tb) in &self.pieces {
            if t < b {
                if b <= a {
                    return tb;
                }
                let f = ((t - a) / (b - a)).clamp(0.0, 1.0);
                return ta + (tb - ta) * f;
            }
        }
        self.pieces.last().map_or(self.start_celsius, |p| p.3)
    }
}

/// The error for a chamber profile longer than [`crate::spec::MAX_DURATION_S`].
pub(crate) fn profile_too_long(profile_s: f64) -> SimError {
    SimError::Invalid {
        key: "chamber.segment".into(),
        message: format!(
            "the profile lasts {:.1} d, longer than the 365 d maximum: shorten its holds or \
             speed up its ramps",
            profile_s / 86400.0
        ),
    }
}

#[cfg(test)]
mod tests {
    use crate::spec::DatasetSpec;

    #[test]
    fn profile_segments() {
        let spec = DatasetSpec::from_toml_str(
            "[chamber]\nstart_celsius = 20\n[[chamber.segment]]\nhold = \"10min\"\n\
             [[chamber.segment]]\nramp_to_celsius = -40\nrate_celsius_per_min = 2\n",
        )
        .unwrap();
        let p = spec.chamber.profile().unwrap();
        assert_eq!(p.duration_s(), 600.0 + 1800.0);
        assert_eq!(p.at(300.0), 20.0);
        assert!((p.at(600.0 + 900.0) - -10.0).abs() < 1e-9);
        assert_eq!(p.at(1e6), -40.0);
    }
}
