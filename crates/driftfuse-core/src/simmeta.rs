//! The `driftfuse.sim` metadata record of a simulated MCAP: one type for what the simulator
//! writes and the pipeline, `driftfuse apply` and `driftfuse allan` read back (the gyro's
//! topic, field, rate, unit or pulse equivalent, and the dataset spec it was simulated from).
//!
//! ```
//! use std::collections::BTreeMap;
//! use driftfuse_core::simmeta::{keys, SimMetadata};
//!
//! let mut entries = BTreeMap::new();
//! entries.insert(keys::GYRO_TOPIC.to_string(), "/rlg/gyro".to_string());
//! entries.insert(keys::GYRO_RATE_HZ.to_string(), "400".to_string());
//! entries.insert(keys::PULSE_EQUIVALENT_ARCSEC.to_string(), "0.09".to_string());
//! let m = SimMetadata::from_entries(&entries)?;
//! assert_eq!(m.gyro_rate_hz, Some(400.0));
//! assert_eq!(m.gyro_unit, None, "pulse counts");
//! # Ok::<(), driftfuse_core::simmeta::SimMetadataError>(())
//! ```

use std::collections::BTreeMap;

use crate::units::RateUnit;

/// The metadata record's name.
pub const RECORD: &str = "driftfuse.sim";

/// The record's keys that readers use (the simulator writes more, for people).
pub mod keys {
    /// The dataset spec, as TOML.
    pub const SPEC_TOML: &str = "spec_toml";
    /// The gyro's topic.
    pub const GYRO_TOPIC: &str = "gyro_topic";
    /// The gyro's field, for a gyro logged as a rate (absent for pulse counts).
    pub const GYRO_FIELD: &str = "gyro_field";
    /// The gyro's sample rate, Hz.
    pub const GYRO_RATE_HZ: &str = "gyro_rate_hz";
    /// The unit of a gyro logged as a rate (absent for pulse counts).
    pub const GYRO_UNIT: &str = "gyro_unit";
    /// The angle of one pulse, arcsec.
    pub const PULSE_EQUIVALENT_ARCSEC: &str = "pulse_equivalent_arcsec";
}

/// A value of the record that does not read.
#[derive(Debug, thiserror::Error)]
#[error("the {RECORD} metadata's {key} `{value}` {why}")]
pub struct SimMetadataError {
    /// The key.
    pub key: &'static str,
    /// Its value, as stored.
    pub value: String,
    /// What is wrong with it.
    pub why: String,
}

/// The record, read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimMetadata {
    /// The dataset spec the file was simulated from, as TOML.
    pub spec_toml: Option<String>,
    /// The gyro's topic.
    pub gyro_topic: Option<String>,
    /// The gyro's field when it is logged as a rate.
    pub gyro_field: Option<String>,
    /// The gyro's sample rate, Hz.
    pub gyro_rate_hz: Option<f64>,
    /// The unit of a gyro logged as a rate; `None`: pulse counts.
    pub gyro_unit: Option<RateUnit>,
    /// The angle of one pulse, arcsec.
    pub pulse_equivalent_arcsec: Option<f64>,
}

impl SimMetadata {
    /// Reads the record's entries; a number or unit that does not parse is an error naming
    /// the key.
    pub fn from_entries(entries: &BTreeMap<String, String>) -> Result<Self, SimMetadataError> {
        let text = |k: &str| entries.get(k).cloned();
        let number = |key: &'static str| -> Result<Option<f64>, SimMetadataError> {
            match entries.get(key) {
                None => Ok(None),
                Some(v) => match v.trim().parse::<f64>() {
                    Ok(x) if x.is_finite() => Ok(Some(x)),
                    _ => Err(SimMetadataError {
                        key,
                        value: v.clone(),
                        why: "is not a finite number".into(),
                    }),
                },
            }
        };
        let gyro_unit = match entries.get(keys::GYRO_UNIT) {
            None => None,
            Some(v) => Some(v.parse::<RateUnit>().map_err(|e| SimMetadataError {
                key: keys::GYRO_UNIT,
                value: v.clone(),
                why: format!("is not a rate unit ({e})"),
            })?),
        };
        Ok(Self {
            spec_toml: text(keys::SPEC_TOML),
            gyro_topic: text(keys::GYRO_TOPIC),
            gyro_field: text(keys::GYRO_FIELD),
            gyro_rate_hz: number(keys::GYRO_RATE_HZ)?,
            gyro_unit,
            pulse_equivalent_arcsec: number(keys::PULSE_EQUIVALENT_ARCSEC)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_gyro_reads_and_bad_values_name_their_key() {
        let mut e = BTreeMap::new();
        e.insert(keys::GYRO_UNIT.to_string(), "rad/s".to_string());
        e.insert(
            keys::GYRO_FIELD.to_string(),
            "angular_velocity.z".to_string(),
        );
        let m = SimMetadata::from_entries(&e).expect("reads");
        assert_eq!(m.gyro_unit, Some(RateUnit::RAD_PER_S));
        assert_eq!(m.gyro_field.as_deref(), Some("angular_velocity.z"));
        e.insert(keys::GYRO_RATE_HZ.to_string(), "fast".to_string());
        let err = SimMetadata::from_entries(&e).unwrap_err().to_string();
        assert!(
            err.contains("gyro_rate_hz `fast` is not a finite number"),
            "{err}"
        );
        e.remove(keys::GYRO_RATE_HZ);
        e.insert(keys::GYRO_UNIT.to_string(), "furlongs".to_string());
        let err = SimMetadata::from_entries(&e).unwrap_err().to_string();
        assert!(
            err.contains("gyro_unit `furlongs` is not a rate unit"),
            "{err}"
        );
    }
}
