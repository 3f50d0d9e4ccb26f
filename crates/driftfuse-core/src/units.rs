//! Gyro units: the rate units samples come in, and an RLG's pulse equivalent.
//!
//! Every rate driftfuse computes is in deg/h (1 deg/h = 1 arcsec/s). A pulse-counting RLG
//! reports pulses per sample interval; with a pulse equivalent of `q` arcsec, `n` pulses in
//! `dt` seconds are a rate of `n · q / dt` deg/h, so one pulse per sample at `f` Hz is
//! `q · f` deg/h ([`PulseEquivalent::dph_per_pulse_at_hz`]).

use serde::{Deserialize, Serialize};

/// Arcseconds in a degree.
pub const ARCSEC_PER_DEG: f64 = 3600.0;

/// A unit error: what was given and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UnitError {
    /// A rate unit this vocabulary does not know.
    #[error("unknown rate unit `{given}`; use rad/s, deg/s or deg/h")]
    UnknownRateUnit {
        /// What was given.
        given: String,
    },
    /// A pulse equivalent that is not a positive finite number.
    #[error("pulse equivalent {given} arcsec is not a positive finite number (the simulator's RLG has 0.09)")]
    BadPulseEquivalent {
        /// What was given.
        given: f64,
    },
}

/// The unit of a gyro signal logged as a rate. In TOML and JSON `"rad/s"`, `"deg/s"` or `"deg/h"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[non_exhaustive]
pub enum RateUnit {
    /// Radians per second (ROS `sensor_msgs/msg/Imu` `angular_velocity`).
    #[serde(rename = "rad/s")]
    RadPerS,
    /// Degrees per second.
    #[serde(rename = "deg/s")]
    DegPerS,
    /// Degrees per hour: the unit of every rate driftfuse computes, and the paper's.
    #[default]
    #[serde(rename = "deg/h")]
    DegPerH,
}

impl RateUnit {
    /// Every unit, in the order error messages list them.
    pub const ALL: [RateUnit; 3] = [Self::RadPerS, Self::DegPerS, Self::DegPerH];

    /// `rad/s`, `deg/s` or `deg/h`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RadPerS => "rad/s",
            Self::DegPerS => "deg/s",
            Self::DegPerH => "deg/h",
        }
    }

    /// Degrees per hour in one of this unit: 180/π · 3600 for rad/s, 3600 for deg/s, 1 for deg/h.
    pub fn dph_per_unit(self) -> f64 {
        match self {
            Self::RadPerS => 3600.0 * 180.0 / std::f64::consts::PI,
            Self::DegPerS => 3600.0,
            Self::DegPerH => 1.0,
        }
    }
}

impl std::fmt::Display for RateUnit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for RateUnit {
    type Err = UnitError;
    /// `rad/s`, `deg/s` (or `°/s`), `deg/h` (or `°/h`, `dph`); case and spaces ignored.
    fn from_str(s: &str) -> Result<Self, UnitError> {
        match s.trim().to_ascii_lowercase().replace(' ', "").as_str() {
            "rad/s" => Ok(Self::RadPerS),
            "deg/s" | "°/s" => Ok(Self::DegPerS),
            "deg/h" | "°/h" | "dph" => Ok(Self::DegPerH),
            _ => Err(UnitError::UnknownRateUnit { given: s.into() }),
        }
    }
}

/// An RLG's pulse equivalent: the angle one output pulse stands for.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize)]
#[serde(transparent)]
pub struct PulseEquivalent {
    arcsec: f64,
}

impl PulseEquivalent {
    /// A pulse equivalent of `arcsec` arcseconds per pulse.
    ///
    /// # Errors
    /// [`UnitError::BadPulseEquivalent`] unless `arcsec` is finite and positive.
    pub fn from_arcsec(arcsec: f64) -> Result<Self, UnitError> {
        if arcsec.is_finite() && arcsec > 0.0 {
            Ok(Self { arcsec })
        } else {
            Err(UnitError::BadPulseEquivalent { given: arcsec })
        }
    }

    /// Arcseconds per pulse.
    pub fn arcsec(self) -> f64 {
        self.arcsec
    }

    /// Degrees per pulse (`arcsec / 3600`).
    pub fn deg(self) -> f64 {
        self.arcsec / ARCSEC_PER_DEG
    }

    /// Radians per pulse.
    pub fn rad(self) -> f64 {
        self.deg() * std::f64::consts::PI / 180.0
    }

    /// The rate, deg/h, of one pulse per sample interval at `rate_hz` samples per second:
    /// `arcsec · rate_hz` (1 deg/h = 1 arcsec/s).
    pub fn dph_per_pulse_at_hz(self, rate_hz: f64) -> f64 {
        self.arcsec * rate_hz
    }
}

impl<'de> Deserialize<'de> for PulseEquivalent {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let arcsec = f64::deserialize(d)?;
        Self::from_arcsec(arcsec).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_units_parse_print_and_convert() {
        for u in RateUnit::ALL {
            assert_eq!(u.as_str().parse::<RateUnit>(), Ok(u));
            assert_eq!(
                serde_json::to_string(&u).unwrap(),
                format!("\"{}\"", u.as_str())
            );
        }
        assert_eq!(" DPH ".parse::<RateUnit>(), Ok(RateUnit::DegPerH));
        assert!("rpm".parse::<RateUnit>().is_err());
        assert_eq!(RateUnit::DegPerS.dph_per_unit(), 3600.0);
        assert!((RateUnit::RadPerS.dph_per_unit() - 206_264.806_247_096_36).abs() < 1e-6);
    }

    #[test]
    fn pulse_equivalent_conversions() {
        let q = PulseEquivalent::from_arcsec(0.09).unwrap();
        assert_eq!(q.dph_per_pulse_at_hz(100.0), 9.0);
        assert_eq!(q.deg(), 0.09 / 3600.0);
        assert!((q.rad() - 0.09 / 206_264.806_247_096_36).abs() < 1e-18);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(PulseEquivalent::from_arcsec(bad).is_err());
        }
        let back: PulseEquivalent = serde_json::from_str("0.09").unwrap();
        assert_eq!(back, q);
        assert!(serde_json::from_str::<PulseEquivalent>("-1").is_err());
    }
}
