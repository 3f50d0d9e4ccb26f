//! `driftfuse allan --input FILE [--rate HZ] [--column NAME | --topic T --field F] [--kind rate|angle]
//! [--deviation oadev|adev|mdev|hdev|ohdev|tdev] [--taus octave|decade|all|N]
//! [--unit RATE-UNIT (mrad/s, °/s, deg/h, ...) | --pulse-equivalent-arcsec Q] [--gaps error|split]
//! [--edf greenhall|simple] [--confidence 0.683] [--tau-stop quarter|half]
//! [--fit-tau-min S] [--fit-tau-max S] [--fit-weighting relative|edf] [--json] [--plot allan.svg]
//! [--filter-yaml imu.yaml] [--filter-inflation X] [--filter-confidence P] [--rostopic T]`:
//! Allan analysis of one series. Pulse counts are analysed as the deg/h they stand for; for the
//! simulator's gyro topic of an MCAP file, the rate and the pulse equivalent (or the IMU unit)
//! default to the file's `driftfuse.sim` metadata (see `Scale`).
//!
//! Inputs: CSV (own small reader: `#` comments, optional header, `,` `;` tab or space
//! delimited, empty/`nan`/`NA` cells are gaps), Parquet (`driftfuse_allan::parquet`, row
//! groups decoded in parallel into the buffer the analysis integrates; nulls are gaps)
//! and MCAP (through `driftfuse_mcap::read_signals`, `--topic` + `--field`; missing samples,
//! seen as steps in `t_ns` longer than 1.5 sample intervals, become gaps). Gaps then follow
//! `--gaps`.
//!
//! The B that ranks is the slope-line reading at the curve's flat bottom (the minimum inside
//! the IEEE fit's window, tau <= T/10 by default, / 0.6643), printed first with its tau and
//! confidence interval; then the IEEE fit. On drifting curves the IEEE fit's R and K terms
//! absorb the drift, so its B is too small and not comparable across compensations.
//!
//! The fit window is `--fit-tau-min`..`--fit-tau-max` (defaults: the smallest tau, T/10); a
//! `--fit-tau-max` is used as given, also past T/10 (with `--tau-stop half` the octave taus
//! reach N/2 samples, the range maximum-overlap tools give). On filtered or quantised data
//! start the window past the distorted taus: the IEEE fit then says `fit_poor` no longer.
//! `--fit-weighting` is `relative` (default: residuals relative to the variance) or `edf`
//! (the rule before issue 19).
//!
//! The JSON (`--json`) is a stable contract: `deviation`, `rate_hz`, `n_samples`, `confidence`,
//! `pulse_equivalent_arcsec` (null unless the samples were pulse counts),
//! `points` (`tau_s, m, n, dev, ci_low, ci_high`, plus `edf`, `alpha`) in the input's unit,
//! `coefficients_slope_line` (the B that ranks: `b_deg_h`, `b_ci_deg_h` [low, high] at
//! `confidence`, `b_edf`, `b_at_window_edge`, `tau_read_s`, `window_tau_max_s`, `window`,
//! `deviation`, `convention`, and Q, N, K, R by slope lines) and `coefficients` (IEEE NNLS,
//! with `reduced_chi2`, `rms_relative_misfit`, `fit_poor`, `window` {`tau_min_s`,
//! `tau_max_s`, `tau_min_source`, `tau_max_source`: `default`|`user`}, `weighting`,
//! `deviation`, `convention`; or null with `coefficients_note`) in the paper's units;
//! `tau_stop` (`quarter`|`half`); `primary_method` is `"slope_line"`, the method whose B
//! ranks. Coefficients always come from OADEV (`convention` `ieee952`), also with
//! `--deviation mdev`: published figures that fit the ADEV model to the MDEV read lower.
//! `filter` carries what a navigation filter takes (`driftfuse_allan::FilterParams`: white
//! noise density rad/s/sqrt(Hz) and per-sample sigma, bias random walk rad/s^2/sqrt(Hz), the
//! bias instability as a Gauss-Markov sigma and correlation time with the tau range used, each
//! with its interval at `--filter-confidence` and a conservative value: the upper bound times
//! `--filter-inflation`), or null with `filter_note`. `--filter-yaml` writes the Kalibr /
//! OpenVINS `imu.yaml` keys (`gyroscope_noise_density`, `gyroscope_random_walk`,
//! `update_rate`, `rostopic`) from the conservative values. Several axes (`--field` or
//! `--column` with comma-separated names) are each analysed as above; the JSON is then
//! `{axes: {NAME: <the contract above>}, axis_order, filter_worst_axis}` (the worst of each
//! filter figure and the axis it came from, as allan_variance_ros writes it), and the YAML
//! carries the worst axis.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use driftfuse_allan::{
    filter_params, imu_yaml, FilterOptions, FilterParams, GyroNoise, ImuYamlOptions,
};
use driftfuse_allan::{
    fit_ieee, fit_slope_lines, AllanCurve, AllanOptions, CiOptions, Coefficients, DataKind,
    Deviation, EdfMethod, FitOptions, FitWeighting, GapPolicy, Point, RateUnit, Segments,
    SlopeCoefficients, StopRule, TauSet, WindowSource,
};
use driftfuse_core::simmeta::{self, SimMetadata};
use driftfuse_core::units::PulseEquivalent;
use serde::Serialize;

/// Flags of `driftfuse allan`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Input file: .csv (or .txt), .parquet or .mcap.
    #[arg(long, short)]
    pub input: PathBuf,
    /// Sample rate in Hz. For an MCAP file the simulator wrote, the gyro topic's rate is read
    /// from its `driftfuse.sim` metadata when not given.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Column to read (CSV header name or 0-based index, Parquet column name); several
    /// separated by commas (`gx,gy,gz`) are analysed as the axes of one gyro.
    #[arg(long, conflicts_with_all = ["topic", "field"])]
    pub column: Option<String>,
    /// MCAP topic.
    #[arg(long, requires = "field")]
    pub topic: Option<String>,
    /// MCAP numeric field path, e.g. `angular_velocity.z`; several separated by commas
    /// (`angular_velocity.x,angular_velocity.y,angular_velocity.z`) are analysed as the axes of
    /// one gyro: per-axis figures, and the worst axis in the filter YAML.
    #[arg(long, requires = "topic")]
    pub field: Option<String>,
    /// What the samples are: `rate` (e.g. deg/h) or `angle` (cumulative angle: rad for rad/s,
    /// deg for deg/s and deg/h).
    #[arg(long, default_value = "rate", value_parser = ["rate", "angle"])]
    pub kind: String,
    /// Which deviation.
    #[arg(long, default_value = "oadev", value_parser = ["oadev", "adev", "mdev", "hdev", "ohdev", "tdev"])]
    pub deviation: String,
    /// Tau set: octave, decade, all, or N per decade.
    #[arg(long, default_value = "octave")]
    pub taus: String,
    /// Unit of the samples: any rate unit (rad/s, mrad/s, µrad/s, deg/s, °/s, dps, deg/h, mdeg/h,
    /// ...; default deg/h); with --kind angle, the cumulative angle in its angle (mrad for
    /// mrad/s). For
    /// the simulator's IMU-form gyro it is read from the file's `driftfuse.sim` metadata.
    #[arg(long)]
    pub unit: Option<String>,
    /// NaN / missing samples: `error` (default) or `split` into gap-free segments.
    #[arg(long, default_value = "error", value_parser = ["error", "split"])]
    pub gaps: String,
    /// EDF for the confidence intervals: `greenhall` (Greenhall & Riley) or `simple` (SP 1065
    /// Table 5).
    #[arg(long, default_value = "greenhall", value_parser = ["greenhall", "simple"])]
    pub edf: String,
    /// Two-sided confidence level of the intervals.
    #[arg(long, default_value_t = 0.683)]
    pub confidence: f64,
    /// Where generated tau sets stop: `quarter` (tau <= T/4, Stable32) or `half`
    /// (tau <= T/2, N/2 samples, as maximum-overlap tools).
    #[arg(long, default_value = "quarter", value_parser = ["quarter", "half"])]
    pub tau_stop: String,
    /// Smallest tau (s) in the fit window of the IEEE fit and the slope-line B (default: the
    /// smallest tau). Set it past the taus a low-pass filter or a quantiser distorts.
    #[arg(long, value_name = "SECONDS")]
    pub fit_tau_min: Option<f64>,
    /// Largest tau (s) in the fit window (default: a tenth of the record); used as given, also
    /// past T/10.
    #[arg(long, value_name = "SECONDS")]
    pub fit_tau_max: Option<f64>,
    /// How the IEEE fit weights residuals: `relative` (to the variance; default) or `edf`
    /// (by each point's degrees of freedom, the rule before issue 19).
    #[arg(long, default_value = "relative", value_parser = ["relative", "edf"])]
    pub fit_weighting: String,
    /// The samples are RLG pulse counts per sample interval, one pulse being this angle
    /// (arcsec); they are analysed as the rate they stand for, in deg/h (pulses · Q · rate).
    /// Read from the `driftfuse.sim` metadata for the simulator's pulse topic when not given.
    #[arg(long)]
    pub pulse_equivalent_arcsec: Option<f64>,
    /// Print the JSON contract instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write the Allan plot (SVG) here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the navigation-filter noise parameters as a Kalibr / OpenVINS `imu.yaml` here
    /// (the conservative values: upper confidence bound times --filter-inflation).
    #[arg(long, value_name = "FILE")]
    pub filter_yaml: Option<PathBuf>,
    /// Factor (>= 1) the upper bounds are multiplied by for the conservative filter values;
    /// Kalibr users commonly inflate the noise density by about 10. Default 1: none.
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    pub filter_inflation: f64,
    /// Two-sided confidence level of the filter parameters' intervals (the conservative value
    /// is the upper end).
    #[arg(long, default_value_t = 0.95, value_name = "P")]
    pub filter_confidence: f64,
    /// The `rostopic` written into the filter YAML.
    #[arg(long, default_value = "/imu0")]
    pub rostopic: String,
}

#[derive(Serialize)]
struct JsonOut<'a> {
    deviation: &'a str,
    rate_hz: f64,
    n_samples: usize,
    n_used: usize,
    segments: usize,
    kind: &'a str,
    unit: &'a str,
    confidence: f64,
    tau_stop: &'a str,
    pulse_equivalent_arcsec: Option<f64>,
    points: &'a [Point],
    coefficients: Option<Coefficients>,
    coefficients_slope_line: Option<SlopeCoefficients>,
    primary_method: &'a str,
    coefficients_note: Option<String>,
    filter: Option<FilterParams>,
    filter_note: Option<String>,
}

/// One series analysed: the deviation asked for, the OADEV the fits read, the fits and the
/// navigation-filter parameters.
struct Analysis {
    scale: Scale,
    curve: AllanCurve,
    oadev: Option<AllanCurve>,
    coefficients: Option<Coefficients>,
    note: Option<String>,
    slope: SlopeCoefficients,
    filter: Option<FilterParams>,
    filter_note: Option<String>,
}

impl Analysis {
    /// The curve the fits read (OADEV).
    fn fit_curve(&self) -> &AllanCurve {
        self.oadev.as_ref().unwrap_or(&self.curve)
    }
}

/// Loads and analyses the one series `args` names.
fn analyze_series(args: &Args) -> anyhow::Result<Analysis> {
    let scale = Scale::resolve(args)?;
    for note in &scale.notes {
        eprintln!("note: {note}");
    }
    let data = load(args, scale.rate_hz)?;
    analyze_loaded(args, scale, data)
}

/// The analysis and fit options `args` give, the fit window checked.
fn options(
    args: &Args,
    deviation: Deviation,
    taus: TauSet,
    gaps: GapPolicy,
) -> anyhow::Result<(AllanOptions, FitOptions)> {
    let stop: StopRule = args.tau_stop.parse()?;
    let opts = AllanOptions {
        deviation,
        taus,
        stop,
        gaps,
        ci: CiOptions {
            edf: if args.edf == "simple" {
                EdfMethod::Simple
            } else {
                EdfMethod::Greenhall
            },
            confidence: args.confidence,
            ..CiOptions::default()
        },
    };
    for (flag, v) in [
        ("--fit-tau-min", args.fit_tau_min),
        ("--fit-tau-max", args.fit_tau_max),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v >= 0.0) {
                bail!("{flag} {v} is not a non-negative number of seconds");
            }
        }
    }
    if let (Some(lo), Some(hi)) = (args.fit_tau_min, args.fit_tau_max) {
        if lo > hi {
            bail!("--fit-tau-min {lo} s is above --fit-tau-max {hi} s: the fit window is empty");
        }
    }
    let fit_opts = FitOptions {
        tau_min_s: args.fit_tau_min.unwrap_or(0.0),
        tau_max_s: args.fit_tau_max,
        weighting: if args.fit_weighting == "edf" {
            FitWeighting::Edf
        } else {
            FitWeighting::Relative
        },
        ..FitOptions::default()
    };
    Ok((opts, fit_opts))
}

/// Analyses `data`, the series `args` names, read at `scale`.
fn analyze_loaded(args: &Args, scale: Scale, mut data: Vec<f64>) -> anyhow::Result<Analysis> {
    let rate_hz = scale.rate_hz;
    let unit = scale.unit;
    let kind = if args.kind == "angle" {
        DataKind::Angle
    } else {
        DataKind::Rate
    };
    let deviation = Deviation::from_name(&args.deviation)
        .with_context(|| format!("unknown deviation `{}`", args.deviation))?;
    let taus: TauSet = args.taus.parse()?;
    let gaps = if args.gaps == "split" {
        GapPolicy::Split
    } else {
        GapPolicy::Error
    };

    if let Some(q) = scale.pulse_equivalent {
        let dph_per_pulse = q.dph_per_pulse_at_hz(rate_hz);
        data.iter_mut().for_each(|v| *v *= dph_per_pulse);
    }
    if kind == DataKind::Angle && unit.per_time_s() != 1.0 {
        // Angle in the unit's angle (deg for deg/h); the phase of a rate per hour is in
        // (angle/h) · s, so 3600 times the angle.
        let k = unit.per_time_s();
        data.iter_mut().for_each(|v| *v *= k);
    }
    let (opts, fit_opts) = options(args, deviation, taus, gaps)?;
    let n = data.len();
    let context = || {
        format!(
            "Allan analysis of {} ({n} samples at {} Hz)",
            args.input.display(),
            rate_hz
        )
    };
    // Integrated once (in place when gap-free), analysed for each deviation needed.
    let segments = Segments::new(data, kind, rate_hz, gaps).with_context(context)?;
    let curve = segments.analyze(&opts).with_context(context)?;
    let oadev_curve = if matches!(deviation, Deviation::Oadev | Deviation::Adev) {
        None
    } else {
        let o = AllanOptions {
            deviation: Deviation::Oadev,
            ..opts.clone()
        };
        Some(segments.analyze(&o).with_context(context)?)
    };
    let fit_curve: &AllanCurve = oadev_curve.as_ref().unwrap_or(&curve);
    let (coefficients, note) = match fit_ieee(fit_curve, unit, &fit_opts) {
        Ok(c) => (Some(c), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let slope = fit_slope_lines(fit_curve, unit, &fit_opts);
    let (filter, filter_note) = filter_of(args, fit_curve, coefficients.as_ref(), unit)?;
    Ok(Analysis {
        scale,
        curve,
        oadev: oadev_curve,
        coefficients,
        note,
        slope,
        filter,
        filter_note,
    })
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let axes = axis_args(&args);
    if axes.len() > 1 {
        return run_axes(&args, &axes);
    }
    let a = analyze_series(&args)?;
    if let Some(path) = &args.filter_yaml {
        let Some(f) = &a.filter else {
            bail!(
                "--filter-yaml {}: no filter parameters to write ({}); check the fit window (--fit-tau-min, --fit-tau-max)",
                path.display(),
                a.filter_note.as_deref().unwrap_or("no IEEE fit")
            );
        };
        write_filter_yaml(&args, path, &GyroNoise::from(f))?;
    }
    if let Some(plot) = &args.plot {
        write_plot(&args, plot, &[(String::new(), &a)])?;
    }
    if args.json {
        emit(&(serde_json::to_string_pretty(&json_out(&args, &a))? + "\n"))?;
    } else {
        emit(&text_out(&args, &a))?;
    }
    Ok(())
}

/// `args` once per axis when `--field` or `--column` lists several (comma-separated), each
/// with its own name; one entry otherwise.
fn axis_args(args: &Args) -> Vec<(String, Args)> {
    let split = |v: &Option<String>| -> Vec<String> {
        v.as_deref()
            .map(|s| {
                s.split(',')
                    .map(|p| p.trim().to_string())
                    .filter(|p| !p.is_empty())
                    .collect()
            })
            .unwrap_or_default()
    };
    let (fields, columns) = (split(&args.field), split(&args.column));
    if fields.len() > 1 {
        fields
            .into_iter()
            .map(|f| {
                (
                    f.clone(),
                    Args {
                        field: Some(f),
                        ..args.clone()
                    },
                )
            })
            .collect()
    } else if columns.len() > 1 {
        columns
            .into_iter()
            .map(|c| {
                (
                    c.clone(),
                    Args {
                        column: Some(c),
                        ..args.clone()
                    },
                )
            })
            .collect()
    } else {
        vec![(String::new(), args.clone())]
    }
}

/// Several axes of one gyro: each analysed as one series; the JSON has them under `axes` and
/// the worst of each filter figure under `filter_worst_axis`, which the YAML carries.
fn run_axes(args: &Args, axes: &[(String, Args)]) -> anyhow::Result<()> {
    // The axes share the file and topic, so its simulator record is read once.
    let meta = sim_metadata(args)?;
    let scales = axes
        .iter()
        .map(|(_, a)| Scale::with_metadata(a, meta.as_ref()))
        .collect::<anyhow::Result<Vec<Scale>>>()?;
    for note in &scales[0].notes {
        eprintln!("note: {note}");
    }
    // Every axis from one pass over the file.
    let data = load_axes(args, axes, scales[0].rate_hz)?;
    let mut results = Vec::with_capacity(axes.len());
    for (((name, a), scale), series) in axes.iter().zip(scales).zip(data) {
        let r = analyze_loaded(a, scale, series).with_context(|| format!("axis {name}"))?;
        results.push((name.clone(), r));
    }
    let with_filter: Vec<(&str, &FilterParams)> = results
        .iter()
        .filter_map(|(n, r)| r.filter.as_ref().map(|f| (n.as_str(), f)))
        .collect();
    let worst = if with_filter.len() == results.len() {
        Some(driftfuse_allan::worst_axis(&with_filter)?)
    } else {
        None
    };
    if let Some(path) = &args.filter_yaml {
        let Some(g) = &worst else {
            let (name, r) = results
                .iter()
                .find(|(_, r)| r.filter.is_none())
                .context("an axis without filter parameters")?;
            bail!(
                "--filter-yaml {}: axis {name} has no filter parameters ({}); check the fit window (--fit-tau-min, --fit-tau-max)",
                path.display(),
                r.filter_note.as_deref().unwrap_or("no IEEE fit")
            );
        };
        write_filter_yaml(args, path, g)?;
    }
    if let Some(plot) = &args.plot {
        let refs: Vec<(String, &Analysis)> = results.iter().map(|(n, r)| (n.clone(), r)).collect();
        write_plot(args, plot, &refs)?;
    }
    if args.json {
        #[derive(Serialize)]
        struct AxesOut<'a> {
            axes: std::collections::BTreeMap<&'a str, JsonOut<'a>>,
            axis_order: Vec<&'a str>,
            filter_worst_axis: Option<GyroNoise>,
        }
        let out = AxesOut {
            axes: results
                .iter()
                .zip(axes)
                .map(|((n, r), (_, a))| (n.as_str(), json_out(a, r)))
                .collect(),
            axis_order: results.iter().map(|(n, _)| n.as_str()).collect(),
            filter_worst_axis: worst,
        };
        emit(&(serde_json::to_string_pretty(&out)? + "\n"))?;
    } else {
        for ((name, r), (_, a)) in results.iter().zip(axes) {
            emit(&format!("== axis {name}\n"))?;
            emit(&text_out(a, r))?;
        }
        if let Some(g) = &worst {
            emit(&format!(
                "Worst axis (the filter YAML's values, conservative): noise density {:.4e} rad/s/sqrt(Hz) from {}, bias random walk {:.4e} rad/s^2/sqrt(Hz) from {}\n",
                g.noise_density_conservative_rad_s_sqrt_hz,
                g.from_axis[1],
                g.random_walk_conservative_rad_s2_sqrt_hz,
                g.from_axis[3]
            ))?;
        }
    }
    Ok(())
}

/// The JSON contract of one series.
fn json_out<'a>(args: &'a Args, a: &'a Analysis) -> JsonOut<'a> {
    JsonOut {
        deviation: a.curve.deviation.name(),
        rate_hz: a.curve.rate_hz,
        n_samples: a.curve.n_samples,
        n_used: a.curve.n_used,
        segments: a.curve.segments,
        kind: &args.kind,
        unit: a.scale.unit.as_str(),
        confidence: args.confidence,
        tau_stop: &args.tau_stop,
        pulse_equivalent_arcsec: a.scale.pulse_equivalent.map(PulseEquivalent::arcsec),
        points: &a.curve.points,
        coefficients: a.coefficients,
        coefficients_slope_line: Some(a.slope),
        primary_method: "slope_line",
        coefficients_note: a.note.clone(),
        filter: a.filter.clone(),
        filter_note: a.filter_note.clone(),
    }
}

/// The table of one series, with its filter parameters.
fn text_out(args: &Args, a: &Analysis) -> String {
    let mut o = table(
        args,
        &a.curve,
        a.scale.unit,
        a.coefficients.as_ref(),
        &a.slope,
        a.note.as_deref(),
    );
    match (&a.filter, &a.filter_note) {
        (Some(f), _) => o.push_str(&filter_table(f)),
        (None, Some(n)) => o.push_str(&format!("Filter parameters: not available ({n})\n")),
        (None, None) => {}
    }
    o
}

/// The Allan plot of one or several analysed series (the IEEE fit drawn for one only).
fn write_plot(args: &Args, plot: &Path, series: &[(String, &Analysis)]) -> anyhow::Result<()> {
    let file = args
        .input
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let labels: Vec<String> = series
        .iter()
        .map(|(name, a)| {
            let dev = a.fit_curve().deviation.name();
            if name.is_empty() {
                format!("{dev} ({file})")
            } else {
                format!("{dev} {name} ({file})")
            }
        })
        .collect();
    let drawn: Vec<driftfuse_report::AllanSeries> = series
        .iter()
        .zip(&labels)
        .map(|((_, a), label)| driftfuse_report::AllanSeries {
            label,
            curve: a.fit_curve(),
            unit: a.scale.unit,
        })
        .collect();
    let fit = match series {
        [(_, a)] => a.coefficients.as_ref(),
        _ => None,
    };
    let svg = driftfuse_report::allan_svg(
        &drawn,
        fit,
        &driftfuse_report::AllanPlotOptions {
            title: format!("Allan deviation: {file}"),
            ..Default::default()
        },
    )?;
    super::ensure_parent_dir(plot)?;
    driftfuse_report::write_atomic(plot, svg.as_bytes())?;
    Ok(())
}

/// The filter parameters of the OADEV and its IEEE fit, or why there are none; bad
/// `--filter-*` values are refused.
fn filter_of(
    args: &Args,
    curve: &AllanCurve,
    coefficients: Option<&Coefficients>,
    unit: RateUnit,
) -> anyhow::Result<(Option<FilterParams>, Option<String>)> {
    if !(args.filter_inflation.is_finite() && args.filter_inflation >= 1.0) {
        bail!(
            "--filter-inflation {} must be a number >= 1 (1: the upper bound as it is)",
            args.filter_inflation
        );
    }
    if !(args.filter_confidence > 0.0 && args.filter_confidence < 1.0) {
        bail!(
            "--filter-confidence {} must be strictly between 0 and 1 (e.g. 0.95)",
            args.filter_confidence
        );
    }
    let Some(c) = coefficients else {
        return Ok((None, Some("no IEEE fit to read them from".into())));
    };
    let opts = FilterOptions {
        confidence: args.filter_confidence,
        inflation: args.filter_inflation,
        ..FilterOptions::default()
    };
    Ok(match filter_params(curve, c, unit, &opts) {
        Ok(f) => (Some(f), None),
        Err(e) => (None, Some(e.to_string())),
    })
}

/// Writes `--filter-yaml` atomically.
fn write_filter_yaml(args: &Args, path: &Path, gyro: &GyroNoise) -> anyhow::Result<()> {
    let yaml = imu_yaml(
        gyro,
        &ImuYamlOptions {
            rostopic: args.rostopic.clone(),
            ..ImuYamlOptions::default()
        },
    )?;
    super::ensure_parent_dir(path)?;
    driftfuse_report::write_atomic(path, yaml.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn filter_table(f: &FilterParams) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let pct = f.confidence * 100.0;
    let _ = writeln!(
        o,
        "Filter parameters ({pct:.1} % CI; conservative = upper bound x {}):",
        f.inflation
    );
    let gm = &f.gauss_markov;
    for (name, e, unit) in [
        (
            "white noise density",
            &f.noise_density_rad_s_sqrt_hz,
            "rad/s/sqrt(Hz)",
        ),
        ("  per sample", &f.noise_discrete_rad_s, "rad/s"),
        (
            "bias random walk",
            &f.random_walk_rad_s2_sqrt_hz,
            "rad/s^2/sqrt(Hz)",
        ),
        ("Gauss-Markov sigma", &gm.sigma_rad_s, "rad/s"),
        ("Gauss-Markov tau_c", &gm.tau_c_s, "s"),
    ] {
        let _ = writeln!(
            o,
            "  {name:<20} {:.4e} {unit}  CI [{:.4e}, {:.4e}]  conservative {:.4e}",
            e.value, e.ci_low, e.ci_high, e.conservative
        );
    }
    let _ = writeln!(
        o,
        "  Gauss-Markov {:?} over tau {:.3e}..{:.3e} s ({} points){}",
        gm.method,
        gm.tau_min_s,
        gm.tau_max_s,
        gm.n_points,
        gm.fallback_reason
            .as_deref()
            .map(|r| format!("; {r}"))
            .unwrap_or_default()
    );
    o
}

/// Writes to stdout; a closed pipe (`| head`) ends quietly.
fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}

fn table(
    args: &Args,
    curve: &AllanCurve,
    unit: RateUnit,
    c: Option<&Coefficients>,
    s: &SlopeCoefficients,
    note: Option<&str>,
) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} of {} ({} samples, {} used, {} segment(s), {} Hz, unit {})",
        curve.deviation.name().to_uppercase(),
        args.input.display(),
        curve.n_samples,
        curve.n_used,
        curve.segments,
        curve.rate_hz,
        unit.as_str()
    );
    let _ = writeln!(
        o,
        "{:>12} {:>10} {:>10} {:>13} {:>13} {:>13} {:>6}",
        "tau_s", "m", "n", "dev", "ci_low", "ci_high", "alpha"
    );
    for p in &curve.points {
        let _ = writeln!(
            o,
            "{:>12.4e} {:>10} {:>10} {:>13.6e} {:>13.6e} {:>13.6e} {:>6}",
            p.tau_s, p.m, p.n, p.dev, p.ci_low, p.ci_high, p.alpha
        );
    }
    let f = |v: Option<f64>| v.map(|x| format!("{x:.4e}")).unwrap_or_else(|| "-".into());
    b_lines(&mut o, args, s);
    ieee_lines(&mut o, c, note);
    let _ = writeln!(
        o,
        "slope lines: Q {} urad, N {} deg/sqrt(h), K {} deg/h^1.5, R {} deg/h^2",
        f(s.q_urad),
        f(s.n_deg_rt_h),
        f(s.k_deg_h_rt_h),
        f(s.r_deg_h2)
    );
    o
}

/// The ranking B (the slope-line reading at the flat bottom), with its CI and why it ranks.
fn b_lines(o: &mut String, args: &Args, s: &SlopeCoefficients) {
    use std::fmt::Write as _;
    let pct = args.confidence * 100.0;
    match (s.b_deg_h, s.tau_read_s[2]) {
        (Some(b), Some(tau)) => {
            let ci = s
                .b_ci_deg_h
                .map(|[lo, hi]| format!("{pct:.1} % CI [{lo:.4e}, {hi:.4e}]"))
                .unwrap_or_else(|| "no CI".into());
            let edf = s
                .b_edf
                .map(|e| format!("{e:.1}"))
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(
                o,
                "B (ranks; flat bottom of the OADEV, {}): {b:.4e} deg/h at tau = {tau:.4e} s, {ci}, edf {edf}",
                window_text(&s.window)
            );
            if s.b_at_window_edge {
                let _ = writeln!(
                    o,
                    "  upper bound: the minimum is at the window's edge (no flat bottom inside it)"
                );
            }
        }
        _ => {
            let _ = writeln!(
                o,
                "B (ranks; flat bottom): not available (no point with {} and enough edf)",
                window_text(&s.window)
            );
        }
    }
    let _ = writeln!(
        o,
        "  why this B: on drifting curves the IEEE fit's R/K terms absorb the drift, so its B is not comparable across compensations"
    );
}

/// The IEEE fit's coefficients with their sigmas and fit quality, or why there are none.
fn ieee_lines(o: &mut String, c: Option<&Coefficients>, note: Option<&str>) {
    use std::fmt::Write as _;
    match c {
        Some(c) => {
            let weighting = match c.weighting {
                FitWeighting::Edf => "edf",
                _ => "relative",
            };
            let _ = writeln!(
                o,
                "IEEE fit (OADEV, {}, points at tau {:.3e}..{:.3e} s, {} points, {weighting} weighting):",
                window_text(&c.window),
                c.tau_min_s,
                c.tau_max_s,
                c.n_points
            );
            let misfit = c
                .rms_relative_misfit
                .map(|m| format!("{:.1} %", m * 100.0))
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(
                o,
                "  reduced chi2 {:.3e}, RMS relative misfit of the deviation {misfit}, fit_poor {}",
                c.reduced_chi2, c.fit_poor
            );
            if c.fit_poor {
                let _ = writeln!(
                    o,
                    "  POOR FIT: the model misses the curve (reduced chi2 > {}, misfit > {} %); do not quote these coefficients; start the window past distorted taus (--fit-tau-min)",
                    driftfuse_allan::FIT_POOR_REDUCED_CHI2,
                    driftfuse_allan::FIT_POOR_RELATIVE_MISFIT * 100.0
                );
            }
            for (name, value, sigma, unit) in [
                ("Q", c.q_urad, c.q_urad_sigma, "urad"),
                ("N", c.n_deg_rt_h, c.n_deg_rt_h_sigma, "deg/sqrt(h)"),
                ("B", c.b_deg_h, c.b_deg_h_sigma, "deg/h"),
                ("K", c.k_deg_h_rt_h, c.k_deg_h_rt_h_sigma, "deg/h^1.5"),
                ("R", c.r_deg_h2, c.r_deg_h2_sigma, "deg/h^2"),
            ] {
                let _ = writeln!(o, "  {name} = {value:.4e} +- {sigma:.2e} {unit}");
            }
        }
        None => {
            let _ = writeln!(
                o,
                "IEEE fit: not available ({})",
                note.unwrap_or("no reason given")
            );
        }
    }
}

/// `tau 0.000e0 (default)..5.243e3 s (default)`: the window and where each end came from.
fn window_text(w: &driftfuse_allan::FitWindow) -> String {
    let src = |s: WindowSource| match s {
        WindowSource::User => "given",
        WindowSource::Default => "default",
    };
    format!(
        "tau {:.3e} ({})..{:.3e} s ({})",
        w.tau_min_s,
        src(w.tau_min_source),
        w.tau_max_s,
        src(w.tau_max_source)
    )
}

fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// What the samples are, resolved from the flags and, for a file the simulator wrote, its
/// `driftfuse.sim` metadata record (`gyro_topic`, `gyro_rate_hz`, `pulse_equivalent_arcsec`,
/// `gyro_unit`, `gyro_field`): one system of units instead of a multiplier typed by hand.
struct Scale {
    rate_hz: f64,
    unit: RateUnit,
    pulse_equivalent: Option<PulseEquivalent>,
    /// What was read from the file, said on stderr.
    notes: Vec<String>,
}

/// The file's `driftfuse.sim` record when it describes the analysed topic: read once per
/// file, whatever the number of axes.
fn sim_metadata(args: &Args) -> anyhow::Result<Option<SimMetadata>> {
    // The metadata applies only to the simulator's gyro topic of this file.
    let record = match (&args.topic, extension(&args.input).as_str()) {
        (Some(_), "mcap") => driftfuse_mcap::read_metadata(&args.input)
            .ok()
            .and_then(|records| records.into_iter().find(|m| m.name == simmeta::RECORD)),
        _ => None,
    };
    // The record describes the simulator's gyro topic only: another topic's analysis
    // neither reads it nor fails on it.
    Ok(match record {
        Some(r) if r.entries.get(simmeta::keys::GYRO_TOPIC) == args.topic.as_ref() => {
            Some(SimMetadata::from_entries(&r.entries)?)
        }
        _ => None,
    })
}

impl Scale {
    fn resolve(args: &Args) -> anyhow::Result<Self> {
        Self::with_metadata(args, sim_metadata(args)?.as_ref())
    }

    /// The scale of `args`' series, given the file's simulator record (`meta`).
    fn with_metadata(args: &Args, meta: Option<&SimMetadata>) -> anyhow::Result<Self> {
        let mut notes = Vec::new();
        let field = args.field.as_deref().unwrap_or_default();
        let rate_hz = match (args.rate, meta.as_ref().and_then(|m| m.gyro_rate_hz)) {
            (Some(r), _) => r,
            (None, Some(r)) => {
                notes.push(format!("--rate {r} Hz from the file's driftfuse.sim metadata"));
                r
            }
            (None, None) => bail!(
                "give --rate (the sample rate in Hz); only a simulator MCAP's gyro topic has it in its metadata"
            ),
        };
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            bail!("--rate {rate_hz} is not a positive number of Hz");
        }
        let pulse_equivalent = match args.pulse_equivalent_arcsec {
            Some(q) => Some(PulseEquivalent::from_arcsec(q).context("--pulse-equivalent-arcsec")?),
            // The simulator's pulse form: the field is `pulses` and no unit is recorded.
            None if field == "pulses" && meta.as_ref().is_some_and(|m| m.gyro_unit.is_none()) => {
                match meta.as_ref().and_then(|m| m.pulse_equivalent_arcsec) {
                    Some(q) => {
                        let q = PulseEquivalent::from_arcsec(q)
                            .context("the driftfuse.sim metadata's pulse_equivalent_arcsec")?;
                        notes.push(format!(
                            "pulse equivalent {} arcsec from the file's driftfuse.sim metadata: one pulse per sample is {} deg/h",
                            q.arcsec(),
                            q.dph_per_pulse_at_hz(rate_hz)
                        ));
                        Some(q)
                    }
                    None => None,
                }
            }
            None => None,
        };
        let unit = match (&args.unit, pulse_equivalent) {
            (Some(u), Some(_)) => {
                let u: RateUnit = u.parse()?;
                if u != RateUnit::DEG_PER_H {
                    bail!("--unit {u} with a pulse equivalent: pulse counts are analysed in deg/h; drop --unit");
                }
                u
            }
            (Some(u), None) => u.parse()?,
            (None, Some(_)) => RateUnit::DEG_PER_H,
            (None, None) => match meta.as_ref().and_then(|m| m.gyro_unit) {
                Some(u) if meta.as_ref().and_then(|m| m.gyro_field.as_deref()) == Some(field) => {
                    notes.push(format!("--unit {u} from the file's driftfuse.sim metadata"));
                    u
                }
                _ => RateUnit::DEG_PER_H,
            },
        };
        Ok(Scale {
            rate_hz,
            unit,
            pulse_equivalent,
            notes,
        })
    }
}

/// The series of every axis, read in one pass for MCAP and text tables (Parquet is columnar:
/// each column is read on its own).
fn load_axes(args: &Args, axes: &[(String, Args)], rate_hz: f64) -> anyhow::Result<Vec<Vec<f64>>> {
    let picks: Vec<&Args> = axes.iter().map(|(_, a)| a).collect();
    load_series(args, &picks, rate_hz)
}

/// The one series `args` names.
fn load(args: &Args, rate_hz: f64) -> anyhow::Result<Vec<f64>> {
    let mut one = load_series(args, &[args], rate_hz)?;
    one.pop()
        .ok_or_else(|| anyhow::anyhow!("{}: no series was read", args.input.display()))
}

/// The series of `args.input` that `picks` name (each its `--field` for MCAP, on `args`'s
/// topic, or its `--column` for a table), in the order given.
fn load_series(args: &Args, picks: &[&Args], rate_hz: f64) -> anyhow::Result<Vec<Vec<f64>>> {
    let path = &args.input;
    let ext = extension(path);
    if ext == "mcap" {
        let fields: Option<Vec<&str>> = picks.iter().map(|a| a.field.as_deref()).collect();
        let (Some(topic), Some(fields)) = (&args.topic, fields) else {
            bail!(
                "{} is MCAP: give --topic and --field (see `driftfuse inspect {}`)",
                path.display(),
                path.display()
            );
        };
        return driftfuse_mcap::read_series_many(path, topic, &fields, rate_hz).with_context(
            || {
                format!(
                    "reading {topic} {} as series at --rate {rate_hz} Hz",
                    fields.join(", ")
                )
            },
        );
    }
    let parquet = matches!(ext.as_str(), "parquet" | "pq");
    if args.topic.is_some() {
        let kind = if parquet { "Parquet" } else { "CSV" };
        bail!("--topic/--field are for MCAP input; use --column for {kind}");
    }
    let columns: Vec<Option<&str>> = picks.iter().map(|a| a.column.as_deref()).collect();
    if parquet {
        return columns
            .iter()
            .map(|&c| Ok(driftfuse_allan::parquet::read_column(path, c)?))
            .collect();
    }
    Ok(driftfuse_allan::text::read_columns(path, &columns)?)
}
