//! The MCAP sink: topics, schemas, hand-written JSON and CDR bodies, the metadata record.

use std::collections::BTreeMap;
use std::path::Path;

use driftfuse_mcap::write::{CdrWriter, ChannelId, McapFileWriter, SchemaDef, WriterOptions};

use crate::error::SimError;
use crate::model::{GyroSample, SampleSink, Thermometer, TruthSample};

/// Topic names written by the simulator.
pub mod topics {
    /// Gyro pulse counts (`pulses`, `interval_ns`), the default [`crate::GyroFormat::Pulses`].
    pub const GYRO: &str = "/rlg/gyro";
    /// The gyro as a rate, `sensor_msgs/msg/Imu` with `angular_velocity.z` in rad/s
    /// ([`crate::GyroFormat::Imu`]; written instead of [`GYRO`]).
    pub const IMU: &str = "/rlg/imu";
    /// Cavity block thermometer, discharge side.
    pub const TEMPERATURE_CAVITY_A: &str = "/rlg/temperature/cavity_a";
    /// Cavity block thermometer, far side.
    pub const TEMPERATURE_CAVITY_B: &str = "/rlg/temperature/cavity_b";
    /// Housing inner-wall thermometer.
    pub const TEMPERATURE_HOUSING: &str = "/rlg/temperature/housing";
    /// Photodiode intensity, V (`data`).
    pub const PHOTODIODE: &str = "/rlg/photodiode";
    /// Dither frequency, Hz (`data`).
    pub const DITHER: &str = "/rlg/dither";
    /// True drift, °/h (`data`).
    pub const TRUTH_DRIFT: &str = "/truth/drift_dph";
    /// True optical-path temperature, °C (`temperature`).
    pub const TRUTH_OPTICAL_PATH: &str = "/truth/optical_path_celsius";
}

/// Embedded schema texts (from the workspace `schemas/` folder).
pub mod schemas {
    /// JSON Schema of `/rlg/gyro`.
    pub const GYRO_PULSES_JSON: &str = include_str!("../data/schemas/gyro_pulses.schema.json");
    /// JSON Schema of the thermometer topics and `/truth/optical_path_celsius`.
    pub const TEMPERATURE_JSON: &str = include_str!("../data/schemas/temperature.schema.json");
    /// JSON Schema of `/rlg/photodiode`.
    pub const PHOTODIODE_JSON: &str =
        include_str!("../data/schemas/photodiode_intensity.schema.json");
    /// JSON Schema of `/rlg/dither`.
    pub const DITHER_JSON: &str = include_str!("../data/schemas/dither_frequency.schema.json");
    /// JSON Schema of `/truth/drift_dph`.
    pub const TRUTH_DRIFT_JSON: &str = include_str!("../data/schemas/truth_drift.schema.json");
    /// JSON Schema of `/rlg/imu` (`sensor_msgs/msg/Imu` as JSON).
    pub const IMU_JSON: &str = include_str!("../data/schemas/imu.schema.json");
    /// JSON Schema of a compensated-rate message (written by `apply`).
    pub const COMPENSATED_RATE_JSON: &str =
        include_str!("../data/schemas/compensated_rate.schema.json");
    /// ros2msg of `driftfuse_msgs/msg/GyroPulses`.
    pub const GYRO_PULSES_MSG: &str = include_str!("../data/schemas/ros2msg/GyroPulses.msg");
    /// ros2msg of `sensor_msgs/msg/Imu` (with its dependencies), for `/rlg/imu`.
    pub const IMU_MSG: &str = include_str!("../data/schemas/ros2msg/Imu.msg");
    /// ros2msg of `sensor_msgs/msg/Temperature` (with its dependencies).
    pub const TEMPERATURE_MSG: &str = include_str!("../data/schemas/ros2msg/Temperature.msg");
    /// ros2msg of `std_msgs/msg/Float64`.
    pub const FLOAT64_MSG: &str = include_str!("../data/schemas/ros2msg/Float64.msg");
    /// ros2msg of `driftfuse_msgs/msg/CompensatedRate`.
    pub const COMPENSATED_RATE_MSG: &str =
        include_str!("../data/schemas/ros2msg/CompensatedRate.msg");
}

/// Message encoding of the written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Encoding {
    /// `json` messages with `jsonschema` schemas (default).
    #[default]
    Json,
    /// ROS 2 `cdr` messages with `ros2msg` schemas.
    Cdr,
}

impl Encoding {
    /// `json` or `cdr`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Json => "json",
            Self::Cdr => "cdr",
        }
    }
}

/// How the gyro is written.
///
/// * `Pulses` (default): `/rlg/gyro`, `pulses` (i64) and `interval_ns` per message.
/// * `Imu`: `/rlg/imu`, `sensor_msgs/msg/Imu` with `angular_velocity.z` in rad/s =
///   `pulses · pulse_equivalent_rad / (interval_ns · 1e-9)`: the same pulse counts (same seed,
///   same noise realisation, same quantization) as a rate, so resampling either form gives the
///   same bin rates. The metadata record says which (`gyro_format`, `gyro_topic`, `gyro_field`,
///   `gyro_unit`, `gyro_interval_ns`); a file without `gyro_format` is `pulses`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum GyroFormat {
    /// Integer pulse counts per interval (`/rlg/gyro`).
    #[default]
    Pulses,
    /// `sensor_msgs/msg/Imu`, `angular_velocity.z` in rad/s (`/rlg/imu`).
    Imu,
}

impl GyroFormat {
    /// `pulses` or `imu`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Pulses => "pulses",
            Self::Imu => "imu",
        }
    }

    /// The gyro's topic in this format.
    pub fn topic(self) -> &'static str {
        match self {
            Self::Pulses => topics::GYRO,
            Self::Imu => topics::IMU,
        }
    }

    /// The message field holding the gyro reading (`pulses`, `angular_velocity.z`).
    pub fn field(self) -> &'static str {
        match self {
            Self::Pulses => "pulses",
            Self::Imu => "angular_velocity.z",
        }
    }

    /// The unit of [`Self::field`]: `pulse` or `rad/s` (also the channel's `unit` metadata).
    pub fn unit(self) -> &'static str {
        match self {
            Self::Pulses => "pulse",
            Self::Imu => "rad/s",
        }
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Gyro,
    Imu,
    Temperature,
    Photodiode,
    Dither,
    TruthDrift,
}

fn schema_for(kind: Kind, enc: Encoding) -> SchemaDef<'static> {
    match enc {
        Encoding::Json => {
            let (name, text) = match kind {
                Kind::Gyro => ("driftfuse/GyroPulses", schemas::GYRO_PULSES_JSON),
                Kind::Imu => ("sensor_msgs/msg/Imu", schemas::IMU_JSON),
                Kind::Temperature => ("driftfuse/Temperature", schemas::TEMPERATURE_JSON),
                Kind::Photodiode => ("driftfuse/PhotodiodeIntensity", schemas::PHOTODIODE_JSON),
                Kind::Dither => ("driftfuse/DitherFrequency", schemas::DITHER_JSON),
                Kind::TruthDrift => ("driftfuse/TruthDrift", schemas::TRUTH_DRIFT_JSON),
            };
            SchemaDef {
                name,
                encoding: "jsonschema",
                data: text.as_bytes(),
            }
        }
        Encoding::Cdr => {
            let (name, text) = match kind {
                Kind::Gyro => ("driftfuse_msgs/msg/GyroPulses", schemas::GYRO_PULSES_MSG),
                Kind::Imu => ("sensor_msgs/msg/Imu", schemas::IMU_MSG),
                Kind::Temperature => ("sensor_msgs/msg/Temperature", schemas::TEMPERATURE_MSG),
                _ => ("std_msgs/msg/Float64", schemas::FLOAT64_MSG),
            };
            SchemaDef {
                name,
                encoding: "ros2msg",
                data: text.as_bytes(),
            }
        }
    }
}

/// Writes samples to an MCAP file.
pub(crate) struct McapSink {
    w: McapFileWriter,
    enc: Encoding,
    /// `Some(pulse equivalent, rad)` when the gyro is written as `sensor_msgs/msg/Imu`.
    imu_pulse_equivalent_rad: Option<f64>,
    gyro: ChannelId,
    therm: [ChannelId; 3],
    photodiode: ChannelId,
    dither: ChannelId,
    truth_drift: ChannelId,
    truth_op: ChannelId,
    json: Vec<u8>,
    cdr: CdrWriter,
}

impl McapSink {
    /// `pulse_equivalent_arcsec` is used by the `Imu` form only.
    pub(crate) fn create(
        path: &Path,
        enc: Encoding,
        gyro_format: GyroFormat,
        pulse_equivalent_arcsec: f64,
    ) -> Result<Self, SimError> {
        let opts = WriterOptions {
            profile: match enc {
                Encoding::Json => String::new(),
                Encoding::Cdr => "ros2".into(),
            },
            ..WriterOptions::default()
        };
        let mut w = McapFileWriter::create(path, &opts)?;
        let e = enc.as_str();
        let mut add = |topic: &str, kind: Kind, unit: &str| {
            let mut md = BTreeMap::new();
            md.insert("unit".to_string(), unit.to_string());
            w.add_channel(topic, e, Some(schema_for(kind, enc)), &md)
        };
        let gyro = match gyro_format {
            GyroFormat::Pulses => add(topics::GYRO, Kind::Gyro, GyroFormat::Pulses.unit())?,
            GyroFormat::Imu => add(topics::IMU, Kind::Imu, GyroFormat::Imu.unit())?,
        };
        let therm = [
            add(topics::TEMPERATURE_CAVITY_A, Kind::Temperature, "degC")?,
            add(topics::TEMPERATURE_CAVITY_B, Kind::Temperature, "degC")?,
            add(topics::TEMPERATURE_HOUSING, Kind::Temperature, "degC")?,
        ];
        let photodiode = add(topics::PHOTODIODE, Kind::Photodiode, "V")?;
        let dither = add(topics::DITHER, Kind::Dither, "Hz")?;
        let truth_drift = add(topics::TRUTH_DRIFT, Kind::TruthDrift, "deg/h")?;
        let truth_op = add(topics::TRUTH_OPTICAL_PATH, Kind::Temperature, "degC")?;
        Ok(Self {
            w,
            enc,
            imu_pulse_equivalent_rad: (gyro_format == GyroFormat::Imu)
                .then(|| pulse_equivalent_rad(pulse_equivalent_arcsec)),
            gyro,
            therm,
            photodiode,
            dither,
            truth_drift,
            truth_op,
            json: Vec::with_capacity(128),
            cdr: CdrWriter::new(),
        })
    }

    pub(crate) fn write_metadata(
        &mut self,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), SimError> {
        self.w
            .write_metadata(driftfuse_core::simmeta::RECORD, entries)?;
        Ok(())
    }

    pub(crate) fn finish(self) -> Result<u64, SimError> {
        Ok(self.w.finish()?.message_count)
    }

    fn put(&mut self, ch: ChannelId, t_ns: u64, which: bool) -> Result<(), SimError> {
        let data = if which {
            &self.json[..]
        } else {
            self.cdr.as_bytes()
        };
        self.w.write(ch, t_ns, t_ns, data)?;
        Ok(())
    }

    fn float64(&mut self, ch: ChannelId, t_ns: u64, v: f64) -> Result<(), SimError> {
        match self.enc {
            Encoding::Json => {
                self.json.clear();
                self.json.extend_from_slice(b"{\"data\":");
                push_f64(&mut self.json, v);
                self.json.push(b'}');
                self.put(ch, t_ns, true)
            }
            Encoding::Cdr => {
                self.cdr.start().f64(v);
                self.put(ch, t_ns, false)
            }
        }
    }

    fn temperature(
        &mut self,
        ch: ChannelId,
        frame: &str,
        t_ns: u64,
        v: f64,
        var: f64,
    ) -> Result<(), SimError> {
        match self.enc {
            Encoding::Json => {
                self.json.clear();
                self.json.extend_from_slice(b"{\"temperature\":");
                push_f64(&mut self.json, v);
                self.json.extend_from_slice(b",\"variance\":");
                push_f64(&mut self.json, var);
                self.json.push(b'}');
                self.put(ch, t_ns, true)
            }
            Encoding::Cdr => {
                self.cdr.start().header(t_ns, frame).f64(v).f64(var);
                self.put(ch, t_ns, false)
            }
        }
    }
}

/// The pulse equivalent in radians, from arcseconds.
pub(crate) fn pulse_equivalent_rad(arcsec: f64) -> f64 {
    arcsec / 3600.0 * (core::f64::consts::PI / 180.0)
}

/// The Imu frame id (the gyro's case).
const IMU_FRAME_ID: &str = "rlg";

/// The constant JSON of an Imu message around the stamp and `angular_velocity.z`.
const IMU_JSON_STAMP: &[u8] = b"{\"header\":{\"stamp\":{\"sec\":";
const IMU_JSON_NANOSEC: &[u8] = b",\"nanosec\":";
const IMU_JSON_Z: &[u8] = b"},\"frame_id\":\"rlg\"},\
    \"orientation\":{\"x\":0,\"y\":0,\"z\":0,\"w\":1},\
    \"orientation_covariance\":[-1,0,0,0,0,0,0,0,0],\
    \"angular_velocity\":{\"x\":0,\"y\":0,\"z\":";
const IMU_JSON_END: &[u8] = b"},\
    \"angular_velocity_covariance\":[0,0,0,0,0,0,0,0,0],\
    \"linear_acceleration\":{\"x\":0,\"y\":0,\"z\":0},\
    \"linear_acceleration_covariance\":[-1,0,0,0,0,0,0,0,0]}";

impl McapSink {
    /// Writes one gyro sample as `sensor_msgs/msg/Imu`, `angular_velocity.z` in rad/s.
    fn imu(&mut self, s: &GyroSample, pulse_equivalent_rad: f64) -> Result<(), SimError> {
        let z_rad_s = s.pulses as f64 * pulse_equivalent_rad / (s.interval_ns as f64 * 1e-9);
        match self.enc {
            Encoding::Json => {
                // The stamp as the CDR header writes it (sec saturates at i32::MAX).
                let sec = (s.t_ns / 1_000_000_000).min(i32::MAX as u64);
                let nanosec = s.t_ns % 1_000_000_000;
                let mut b = itoa::Buffer::new();
                self.json.clear();
                self.json.extend_from_slice(IMU_JSON_STAMP);
                self.json.extend_from_slice(b.format(sec).as_bytes());
                self.json.extend_from_slice(IMU_JSON_NANOSEC);
                self.json.extend_from_slice(b.format(nanosec).as_bytes());
                self.json.extend_from_slice(IMU_JSON_Z);
                push_f64(&mut self.json, z_rad_s);
                self.json.extend_from_slice(IMU_JSON_END);
                self.put(self.gyro, s.t_ns, true)
            }
            Encoding::Cdr => {
                let w = self.cdr.start().header(s.t_ns, IMU_FRAME_ID);
                w.f64(0.0).f64(0.0).f64(0.0).f64(1.0);
                w.f64(-1.0);
                for _ in 0..8 {
                    w.f64(0.0);
                }
                w.f64(0.0).f64(0.0).f64(z_rad_s);
                for _ in 0..9 {
                    w.f64(0.0);
                }
                w.f64(0.0).f64(0.0).f64(0.0);
                w.f64(-1.0);
                for _ in 0..8 {
                    w.f64(0.0);
                }
                self.put(self.gyro, s.t_ns, false)
            }
        }
    }
}

fn push_f64(buf: &mut Vec<u8>, v: f64) {
    if v.is_finite() {
        let mut b = ryu::Buffer::new();
        buf.extend_from_slice(b.format_finite(v).as_bytes());
    } else {
        buf.extend_from_slice(b"null");
    }
}

impl SampleSink for McapSink {
    fn gyro(&mut self, s: &GyroSample) -> Result<(), SimError> {
        if let Some(pe_rad) = self.imu_pulse_equivalent_rad {
            return self.imu(s, pe_rad);
        }
        match self.enc {
            Encoding::Json => {
                self.json.clear();
                self.json.extend_from_slice(b"{\"pulses\":");
                let mut b = itoa::Buffer::new();
                self.json.extend_from_slice(b.format(s.pulses).as_bytes());
                self.json.extend_from_slice(b",\"interval_ns\":");
                self.json
                    .extend_from_slice(b.format(s.interval_ns).as_bytes());
                self.json.push(b'}');
                self.put(self.gyro, s.t_ns, true)
            }
            Encoding::Cdr => {
                self.cdr.start().i64(s.pulses).u64(s.interval_ns);
                self.put(self.gyro, s.t_ns, false)
            }
        }
    }

    fn thermometer(
        &mut self,
        which: Thermometer,
        t_ns: u64,
        celsius: f64,
        variance: f64,
    ) -> Result<(), SimError> {
        let ch = match which {
            Thermometer::CavityA => self.therm[0],
            Thermometer::CavityB => self.therm[1],
            Thermometer::Housing => self.therm[2],
        };
        self.temperature(ch, which.name(), t_ns, celsius, variance)
    }

    fn photodiode(&mut self, t_ns: u64, volts: f64) -> Result<(), SimError> {
        self.float64(self.photodiode, t_ns, volts)
    }

    fn dither(&mut self, t_ns: u64, hz: f64) -> Result<(), SimError> {
        self.float64(self.dither, t_ns, hz)
    }

    fn truth(&mut self, s: &TruthSample) -> Result<(), SimError> {
        self.float64(self.truth_drift, s.t_ns, s.drift_dph)?;
        self.temperature(
            self.truth_op,
            "optical_path",
            s.t_ns,
            s.optical_path_celsius,
            0.0,
        )
    }
}
