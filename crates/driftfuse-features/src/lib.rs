//! driftfuse-features: from per-signal logs to feature tables.
//!
//! The middle stage of the pipeline. It takes per-signal polars frames (`t_ns: i64` ns since the log
//! epoch, `value: f64`, sorted by time, as `driftfuse-mcap` reads them) and produces:
//!
//! 1. [`resample()`] → [`Aligned`]: every signal on one regular grid of a chosen period
//!    ([`TimeSpan::parse`]`("10s")` for the fit grid, `"1s"` for the evaluation grid). Each bin is
//!    `[t_ns, t_ns + period)`, aggregated in one pass over the sorted samples. A signal's value is the mean of
//!    its samples in the bin. The gyro signal ([`GyroSpec`]) is either integer pulse counts per sample
//!    interval ([`GyroScale::Pulses`]), whose bin rate is
//!    `Σ pulses × pulse_equivalent_deg / covered duration × 3600` deg/h, or a rate per sample in
//!    `rad/s`, `deg/s` or `deg/h` ([`GyroScale::Rate`], e.g. `sensor_msgs/msg/Imu`
//!    `angular_velocity.z`), whose bin rate is the time-weighted mean
//!    `Σ rate × sample duration / covered duration`, converted to deg/h. The covered duration is the
//!    sum of the durations of the bin's samples (each sample covers the time since the previous one,
//!    or one nominal interval after a gap): a bin half-covered by data gets the rate of the data it
//!    has, not half of it. Both forms of the same counts give the same bin rates. `bias_dph =
//!    rate_dph − reference_rate_dph` is the model target.
//! 2. The gap policy, reported in a [`GapReport`]: a bin where any signal covers less than
//!    `coverage_min_fraction` of it is dropped (the gyro with no samples counts as uncovered); an empty
//!    bin of another signal is filled per [`GapFill`] within `max_gap`, else dropped. The default,
//!    `fill = "hold"`, carries the last present value forward for at most `max_gap` and is causal;
//!    `fill = "linear"` interpolates between the bins either side of the gap, which reads the next
//!    present bin, i.e. the future. The gyro is never filled.
//! 3. [`FeatureExpr::parse`] → [`derive()`] → [`FeatureTable`]: named derivations written as strings
//!    (so the pipeline TOML can list them), parsed into an AST with errors that point at the column
//!    and suggest names. Grammar in [`expr`]: signals by name, `+ - * /`, `x^2` / `pow(x,2)`,
//!    `mean(a,b,..)`, `grad(a,b)` = a − b, `lag(x, D)`, `from_start(x)` (x minus its first defined
//!    value: a power-on reference), and `d/dt(x)@W`, the least-squares slope per
//!    second over a window `W` that is causal by default (only the row and earlier bins, so a fitted
//!    model can run in real time) or centred ([`DeriveOptions`]). Causal end to end only with
//!    `fill = "hold"`: with `"linear"` a filled bin inside a causal window already reads a later
//!    sample. Names can be defined once and
//!    reused (`define.T = "mean(T_a,T_b)"`, then `T^2`, `d/dt(T)@10min`): the issue's "T, any
//!    thermometer or their mean". Each feature column is named by its expression string. Windows and lags are counted in time on the full grid, with the gap policy's
//!    holes undefined; a row where any feature is undefined (warm-up, lag, too sparse a window) is
//!    dropped and counted in [`DeriveReport`], never filled.
//! 4. [`FeatureTable::to_matrix`] → `ndarray::Array2<f64>` in a chosen feature order, with `t_ns`, and
//!    [`FeatureTable::target_dph`], for `driftfuse-models`.
//!
//! Both grids use the same derivations: resample the same signals at the evaluation period and call
//! [`derive()`] with the same expressions (windows and lags must be whole multiples of both periods).
//!
//! Not here: standardization. Its statistics must be fitted on training rows only and travel with the
//! model, so `driftfuse-models` fits them and stores them in the model artifact.
//!
//! Spec types ([`ResampleSpec`], [`GyroSpec`], [`DeriveOptions`], [`TimeSpan`], [`FeatureExpr`])
//! deserialize from TOML, rejecting unknown keys. The crate never prints; errors are
//! [`FeatureError`] and name the signal, feature or key concerned. Same inputs give the same bytes:
//! every computation is sequential and order-fixed.
//!
//! ```
//! use driftfuse_features::{
//!     derive, resample, DeriveOptions, FeatureExpr, GapFill, GyroSpec, ResampleSpec, TimeSpan,
//! };
//! use polars::prelude::{Column, DataFrame};
//!
//! let frame = |f: &dyn Fn(i64) -> f64| {
//!     let t: Vec<i64> = (0..600).map(|i| i * 100_000_000).collect(); // 10 Hz for 60 s
//!     let v: Vec<f64> = t.iter().map(|&t| f(t)).collect();
//!     DataFrame::new(600, vec![Column::new("t_ns".into(), t), Column::new("value".into(), v)])
//! };
//! let signals = vec![
//!     ("gyro_pulses".to_string(), frame(&|_| 2.0)?),
//!     ("T_a".to_string(), frame(&|t| 20.0 + t as f64 * 1e-9)?),
//! ];
//! let spec = ResampleSpec {
//!     period: TimeSpan::parse("1s")?,
//!     coverage_min_fraction: 0.9,
//!     max_gap: TimeSpan::parse("5s")?,
//!     fill: GapFill::Hold,
//!     gyro: GyroSpec::pulses("gyro_pulses", 1e-4, 0.0),
//! };
//! let aligned = resample(&signals, &spec)?;
//! let features = [FeatureExpr::parse("T_a")?, FeatureExpr::parse("d/dt(T_a)@10s")?];
//! let table = derive(&aligned, &features, &DeriveOptions::default())?;
//! let (x, t_ns) = table.to_matrix(&["T_a", "d/dt(T_a)@10s"])?;
//! assert_eq!(x.nrows(), 51); // 60 bins, the first 9 lack a full 10 s window
//! assert!((x[[0, 1]] - 1.0).abs() < 1e-9); // 1 °C/s
//! assert_eq!(t_ns[0], 9_000_000_000);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! In a pipeline file the spec types read like this (the pipeline crate owns the surrounding keys):
//!
//! ```
//! # use driftfuse_features::{DeriveOptions, FeatureExpr, ResampleSpec};
//! #[derive(serde::Deserialize)]
//! struct Section { resample: ResampleSpec, derive: DeriveOptions, features: Vec<FeatureExpr> }
//! let section: Section = toml::from_str(r#"
//!     features = ["T", "T^2", "d/dt(T)@10min", "grad(T_a,T_b)", "I", "d/dt(I)@10min", "lag(T, 5min)"]
//!     [resample]
//!     period = "10s"
//!     coverage_min_fraction = 0.9
//!     max_gap = "1min"
//!     gyro = { signal = "gyro_pulses", pulse_equivalent_deg = 1e-4, reference_rate_dph = 9.7 }
//!     ## or, for a gyro logged as a rate: gyro = { signal = "gyro", unit = "rad/s", reference_rate_dph = 9.7 }
//!     [derive]
//!     slope = "causal"
//!     define = { T = "mean(T_a,T_b)" }
//! "#)?;
//! assert_eq!(section.derive.signals_of(&section.features), ["T_a", "T_b", "I"]);
//! # Ok::<(), toml::de::Error>(())
//! ```
#![deny(missing_docs)]

mod derive;
mod error;
pub mod expr;
mod graph;
mod resample;
mod stream;
mod timespan;

pub use derive::{derive, DeriveOptions, DeriveReport, FeatureTable, SlopeWindow};
pub use error::FeatureError;
pub use expr::FeatureExpr;
pub use graph::{slope_need, FeatureGraph, GraphNode};
pub use resample::{
    resample, Aligned, GapFill, GapReport, GyroScale, GyroSpec, RateUnit, ResampleSpec, SignalGaps,
    BIAS_COLUMN, RATE_COLUMN, TIME_COLUMN, VALUE_COLUMN,
};
pub use stream::FeatureStream;
pub use timespan::TimeSpan;
