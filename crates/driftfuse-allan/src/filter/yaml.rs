//! The Kalibr / OpenVINS IMU noise YAML.
//!
//! Two layouts ([`YamlLayout`]):
//!
//! * `Kalibr`: the flat `imu.yaml` of ethz-asl/kalibr (`working_directory/imu.yaml`):
//!   `accelerometer_noise_density`, `accelerometer_random_walk`, `gyroscope_noise_density`,
//!   `gyroscope_random_walk`, `rostopic`, `update_rate` at the top level.
//! * `OpenVins`: rpng/open_vins' `kalibr_imu_chain.yaml`: the same keys nested under `imu0:`,
//!   after a `%YAML 1.0` / `---` header (OpenCV's FileStorage, which OpenVINS reads it with,
//!   accepts `%YAML:1.0` and `%YAML 1.0`; only the second is valid YAML for other readers such
//!   as Python's `yaml`). OpenVINS's noise loader requires all four noise keys and exits
//!   without them, so this layout is refused without accelerometer figures. The other keys of
//!   a full chain file (`T_i_b`, `time_offset`, `model`, `Tw`, `Ta`, `R_IMUtoGYRO`,
//!   `R_IMUtoACC`, `Tg`) are not written: merge the four noise lines into yours.
//!
//! The accelerometer keys are written only when [`ImuYamlOptions::accel`] is given (driftfuse
//! analyses gyros; a static log's accelerometer figures come from elsewhere). Kalibr's
//! camera-IMU calibration reads them as well, so a gyro-only Kalibr file is a fragment to merge.
//!
//! Numbers are written with a decimal point and a signed exponent (`1.234567e-04`), which YAML
//! 1.1 readers (PyYAML) need to read a float rather than a string; `rostopic` must be a ROS
//! name (letters, digits, `_`, `/`, `~`), so it needs no quoting.

use super::FilterParams;
use crate::error::{AllanError, Result};

/// Which file layout [`imu_yaml`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YamlLayout {
    /// Kalibr's flat `imu.yaml` (the default).
    #[default]
    Kalibr,
    /// OpenVINS's `kalibr_imu_chain.yaml`, keys under `imu0:`.
    OpenVins,
}

/// Which gyro values [`imu_yaml`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YamlValues {
    /// Upper confidence bound x inflation (the default).
    #[default]
    Conservative,
    /// The point estimates.
    Point,
}

/// Accelerometer figures from a static log, written as given.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AccelNoise {
    /// Velocity random walk, m/s^2/sqrt(Hz).
    pub noise_density_m_s2_sqrt_hz: f64,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub random_walk_m_s3_sqrt_hz: f64,
}

/// Options of [`imu_yaml`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImuYamlOptions {
    /// File layout (default Kalibr).
    pub layout: YamlLayout,
    /// Conservative (default) or point values.
    pub values: YamlValues,
    /// The IMU topic (default `/imu0`).
    pub rostopic: String,
    /// `update_rate`, Hz; `None` (default): the log's rate the figures were read at.
    pub update_rate_hz: Option<f64>,
    /// Accelerometer figures; `None` (default): no accelerometer keys.
    pub accel: Option<AccelNoise>,
}

impl Default for ImuYamlOptions {
    fn default() -> Self {
        ImuYamlOptions {
            layout: YamlLayout::Kalibr,
            values: YamlValues::Conservative,
            rostopic: "/imu0".into(),
            update_rate_hz: None,
            accel: None,
        }
    }
}

/// What the YAML takes from the gyro: density and random walk, point and conservative, and
/// the axis each came from. Built from one axis (`GyroNoise::from(&params)`) or the worst of
/// several ([`worst_axis`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GyroNoise {
    /// White noise density, rad/s/sqrt(Hz).
    pub noise_density_rad_s_sqrt_hz: f64,
    /// Its conservative value, rad/s/sqrt(Hz).
    pub noise_density_conservative_rad_s_sqrt_hz: f64,
    /// Bias random walk, rad/s^2/sqrt(Hz).
    pub random_walk_rad_s2_sqrt_hz: f64,
    /// Its conservative value, rad/s^2/sqrt(Hz).
    pub random_walk_conservative_rad_s2_sqrt_hz: f64,
    /// The log's sample rate, Hz.
    pub rate_hz: f64,
    /// Confidence level of the upper bounds.
    pub confidence: f64,
    /// Inflation of the conservative values.
    pub inflation: f64,
    /// The axis each of the four figures above came from, in their order (empty names for
    /// one unnamed axis).
    pub from_axis: [String; 4],
}

impl From<&FilterParams> for GyroNoise {
    fn from(p: &FilterParams) -> GyroNoise {
        GyroNoise {
            noise_density_rad_s_sqrt_hz: p.noise_density_rad_s_sqrt_hz.value,
            noise_density_conservative_rad_s_sqrt_hz: p.noise_density_rad_s_sqrt_hz.conservative,
            random_walk_rad_s2_sqrt_hz: p.random_walk_rad_s2_sqrt_hz.value,
            random_walk_conservative_rad_s2_sqrt_hz: p.random_walk_rad_s2_sqrt_hz.conservative,
            rate_hz: p.rate_hz,
            confidence: p.confidence,
            inflation: p.inflation,
            from_axis: Default::default(),
        }
    }
}

/// The worst (largest) of each gyro figure over named axes (`("x", &px)`, ...), as
/// allan_variance_ros writes the worst axis into its `imu.yaml`; each figure may come from
/// another axis, and [`GyroNoise::from_axis`] says which. Errors when `axes` is empty or the
/// axes differ in rate, confidence or inflation.
pub fn worst_axis(axes: &[(&str, &FilterParams)]) -> Result<GyroNoise> {
    let Some((_, first)) = axes.first() else {
        return Err(AllanError::BadOption {
            name: "axes",
            reason: "no axis given".into(),
        });
    };
    let mut out = GyroNoise::from(*first);
    out.from_axis = std::array::from_fn(|_| axes[0].0.to_string());
    for (name, p) in &axes[1..] {
        let g = GyroNoise::from(*p);
        if g.rate_hz != out.rate_hz
            || g.confidence != out.confidence
            || g.inflation != out.inflation
        {
            return Err(AllanError::BadOption {
                name: "axes",
                reason: format!(
                    "axis {name} was read at {} Hz, confidence {}, inflation {}; the first at {} Hz, {}, {}: analyse every axis alike",
                    g.rate_hz, g.confidence, g.inflation, out.rate_hz, out.confidence, out.inflation
                ),
            });
        }
        let pairs = [
            (
                &mut out.noise_density_rad_s_sqrt_hz,
                g.noise_density_rad_s_sqrt_hz,
            ),
            (
                &mut out.noise_density_conservative_rad_s_sqrt_hz,
                g.noise_density_conservative_rad_s_sqrt_hz,
            ),
            (
                &mut out.random_walk_rad_s2_sqrt_hz,
                g.random_walk_rad_s2_sqrt_hz,
            ),
            (
                &mut out.random_walk_conservative_rad_s2_sqrt_hz,
                g.random_walk_conservative_rad_s2_sqrt_hz,
            ),
        ];
        for (k, (slot, v)) in pairs.into_iter().enumerate() {
            if v > *slot {
                *slot = v;
                out.from_axis[k] = (*name).to_string();
            }
        }
    }
    Ok(out)
}

/// A float as YAML 1.1 reads it: a decimal point and a signed exponent.
fn yaml_float(v: f64) -> String {
    let s = format!("{v:.6e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let e: i32 = e.parse().unwrap_or(0);
            format!("{m}e{e:+03}")
        }
        None => s,
    }
}

/// A rate as a plain YAML float (`200.0`, `204.58`).
fn yaml_rate(v: f64) -> String {
    let s = format!("{v}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

/// What [`imu_yaml`] writes, checked: the update rate, the topic, the figures in gyro-first
/// order and which values they are.
struct Checked<'a> {
    rate: f64,
    topic: &'a str,
    figures: Vec<(&'static str, f64)>,
    what: String,
}

/// The options and figures checked (see [`imu_yaml`]'s errors).
fn check<'a>(gyro: &GyroNoise, opts: &'a ImuYamlOptions) -> Result<Checked<'a>> {
    let bad = |name: &'static str, reason: String| Err(AllanError::BadOption { name, reason });
    let rate = opts.update_rate_hz.unwrap_or(gyro.rate_hz);
    if !(rate.is_finite() && rate > 0.0) {
        return bad(
            "update_rate_hz",
            format!("{rate} Hz is not a positive rate"),
        );
    }
    let topic = &opts.rostopic;
    if topic.is_empty()
        || !topic
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '/' | '~'))
    {
        return bad(
            "rostopic",
            format!("{topic:?} is not a ROS name (letters, digits, _, /, ~)"),
        );
    }
    let (density, walk, what) = match opts.values {
        YamlValues::Conservative => (
            gyro.noise_density_conservative_rad_s_sqrt_hz,
            gyro.random_walk_conservative_rad_s2_sqrt_hz,
            format!(
                "conservative: upper bound of the {:.1} % confidence interval x inflation {}",
                gyro.confidence * 100.0,
                gyro.inflation
            ),
        ),
        YamlValues::Point => (
            gyro.noise_density_rad_s_sqrt_hz,
            gyro.random_walk_rad_s2_sqrt_hz,
            "point estimates (no confidence bound, no inflation)".to_string(),
        ),
    };
    let mut figures = vec![
        ("gyroscope_noise_density", density),
        ("gyroscope_random_walk", walk),
    ];
    if let Some(a) = opts.accel {
        figures.push(("accelerometer_noise_density", a.noise_density_m_s2_sqrt_hz));
        figures.push(("accelerometer_random_walk", a.random_walk_m_s3_sqrt_hz));
    } else if opts.layout == YamlLayout::OpenVins {
        return bad(
            "accel",
            "OpenVINS requires accelerometer_noise_density and accelerometer_random_walk in imu0 and exits without them; give the accelerometer figures, or write the Kalibr layout and merge".into(),
        );
    }
    for (name, v) in &figures {
        if !(v.is_finite() && *v >= 0.0) {
            return bad(
                "values",
                format!("{name} = {v} is not a finite figure >= 0"),
            );
        }
    }
    Ok(Checked {
        rate,
        topic,
        figures,
        what,
    })
}

/// The Kalibr `imu.yaml` or OpenVINS `kalibr_imu_chain.yaml` text for `gyro` (see the module
/// docs of [`crate::filter_params`]), with a comment block saying which values were written, their
/// confidence and inflation, and the point estimates beside them.
///
/// Errors: a non-finite or negative figure, a non-positive update rate, a `rostopic` that is
/// not a ROS name, or the OpenVINS layout without accelerometer figures.
pub fn imu_yaml(gyro: &GyroNoise, opts: &ImuYamlOptions) -> Result<String> {
    let Checked {
        rate,
        topic,
        mut figures,
        what,
    } = check(gyro, opts)?;
    let axes = if gyro.from_axis.iter().all(|a| a.is_empty()) {
        String::new()
    } else {
        format!(
            "# Worst axis per figure: density {} (conservative {}), random walk {} (conservative {}).\n",
            gyro.from_axis[0], gyro.from_axis[1], gyro.from_axis[2], gyro.from_axis[3]
        )
    };
    let mut out = String::new();
    let indent = match opts.layout {
        YamlLayout::Kalibr => "",
        YamlLayout::OpenVins => {
            out.push_str("%YAML 1.0\n---\n");
            "  "
        }
    };
    out.push_str(&format!(
        "# Gyroscope noise from an Allan analysis by driftfuse (IEEE Std 952 fit).\n\
         # Written: {what}.\n\
         # Point estimates: gyroscope_noise_density {} rad/s/sqrt(Hz), gyroscope_random_walk {} rad/s^2/sqrt(Hz).\n\
         # Conservative:    gyroscope_noise_density {} rad/s/sqrt(Hz), gyroscope_random_walk {} rad/s^2/sqrt(Hz).\n\
         # Densities are continuous-time; update_rate discretises them (sigma_d = density * sqrt(update_rate)).\n\
         {axes}",
        yaml_float(gyro.noise_density_rad_s_sqrt_hz),
        yaml_float(gyro.random_walk_rad_s2_sqrt_hz),
        yaml_float(gyro.noise_density_conservative_rad_s_sqrt_hz),
        yaml_float(gyro.random_walk_conservative_rad_s2_sqrt_hz),
    ));
    if opts.accel.is_some() {
        out.push_str("# Accelerometer figures as given to the writer.\n");
    }
    if opts.layout == YamlLayout::OpenVins {
        out.push_str("imu0:\n");
    }
    let units = |name: &str| match name {
        "gyroscope_noise_density" => "[ rad / s / sqrt(Hz) ]",
        "gyroscope_random_walk" => "[ rad / s^2 / sqrt(Hz) ]",
        "accelerometer_noise_density" => "[ m / s^2 / sqrt(Hz) ]",
        _ => "[ m / s^3 / sqrt(Hz) ]",
    };
    // Accelerometer first, as Kalibr's and OpenVINS's own files.
    figures.rotate_left(if opts.accel.is_some() { 2 } else { 0 });
    for (name, v) in &figures {
        out.push_str(&format!(
            "{indent}{:<29}{:<14}# {}\n",
            format!("{name}:"),
            yaml_float(*v),
            units(name)
        ));
    }
    out.push_str(&format!("{indent}{:<29}{topic}\n", "rostopic:"));
    out.push_str(&format!(
        "{indent}{:<29}{:<14}# Hz\n",
        "update_rate:",
        yaml_rate(rate)
    ));
    Ok(out)
}

/// [`yaml_float`] for the parent module's tests.
#[cfg(test)]
pub(super) fn tests_float(v: f64) -> String {
    yaml_float(v)
}
