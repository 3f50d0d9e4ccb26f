//! The run directory: written in full into a temporary sibling folder, then swapped in, so a
//! failed or killed run never leaves a half-written directory.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use driftfuse_runfile::{
    DatasetInput, DeriveInfo, Entry, GridInfo, GyroInput, Inputs, RunModelsFile, SignalInput,
};
use serde::Serialize;

use crate::run::{hex, EvalTables, RunOutcome};
use crate::{Pipeline, PipelineError};

/// `format` of model.json.
pub use driftfuse_runfile::RUN_MODELS_FORMAT as MODELS_FORMAT;

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> PipelineError {
    let path = path.to_path_buf();
    move |source| PipelineError::Io { what, path, source }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), PipelineError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(io("writing", &path))
}

fn json<T: Serialize>(v: &T) -> Result<Vec<u8>, PipelineError> {
    let mut s = serde_json::to_string_pretty(v).map_err(|e| PipelineError::Data {
        what: format!("serializing: {e}"),
        hint: "this is a bug".into(),
    })?;
    s.push('\n');
    Ok(s.into_bytes())
}

fn num(v: f64) -> String {
    if v.is_finite() {
        let mut b = String::new();
        let _ = write!(b, "{v}");
        b
    } else {
        String::new()
    }
}

#[derive(Serialize)]
struct Manifest<'a> {
    driftfuse_version: &'a str,
    pipeline_file: String,
    pipeline_sha256: String,
    datasets: &'a [crate::run::DatasetInfo],
    timings_s: BTreeMap<String, f64>,
    outputs: Vec<String>,
}

/// What a signal measures, from its topic and name (the pipeline names signals freely): the
/// unit for axis labels and whether it is a temperature.
fn signal_unit(name: &str, topic: &str) -> (&'static str, bool) {
    let t = topic.to_ascii_lowercase();
    if t.contains("temperature") || t.contains("thermo") {
        ("degC", true)
    } else if t.contains("photodiode") || t.contains("intensity") {
        ("V", false)
    } else if t.contains("dither") {
        ("Hz", false)
    } else if name.starts_with('T') {
        ("degC", true)
    } else {
        ("unit not known", false)
    }
}

/// The bias-against-time panels and the bias-against-signals picture of one evaluation.
fn extra_figures(
    p: &Pipeline,
    t: &crate::run::EvalTables,
    dir: &Path,
    files: &mut Vec<String>,
) -> Result<Vec<driftfuse_report::Figure>, PipelineError> {
    let mut out = Vec::new();
    let Some(&t0) = t.t_ns.first() else {
        return Ok(out);
    };
    let t_s: Vec<f64> = t.t_ns.iter().map(|v| (v - t0) as f64 * 1e-9).collect();
    let col = |name: &str| t.columns.iter().find(|(c, _)| c == name).map(|(_, v)| v);
    let Some(bias) = col("bias_dph") else {
        return Ok(out);
    };
    let truth = col("truth_dph");
    let labels: Vec<(String, &Vec<f64>, bool)> = t
        .signals
        .iter()
        .map(|(name, v)| {
            let topic = p.spec.signals.get(name).map_or("", |s| s.topic.as_str());
            let (unit, is_temp) = signal_unit(name, topic);
            (format!("{name} ({unit})"), v, is_temp)
        })
        .collect();
    let temp_names: Vec<String> = t
        .signals
        .iter()
        .zip(&labels)
        .filter(|(_, l)| l.2)
        .map(|((n, _), _)| n.clone())
        .collect();
    let temperatures: Vec<driftfuse_report::Line> = t
        .signals
        .iter()
        .zip(&labels)
        .filter(|(_, l)| l.2)
        .take(3)
        .map(|((n, v), _)| driftfuse_report::Line {
            label: n,
            values: v,
        })
        .collect();
    let series = Series {
        t_s: &t_s,
        bias,
        truth,
        labels: &labels,
    };
    out.extend(time_figure(
        p,
        t,
        &series,
        temperatures,
        &temp_names,
        dir,
        files,
    )?);
    out.extend(signals_figure(t, &series, dir, files)?);
    Ok(out)
}

/// What the two figures of an evaluation read: time from its first row, s; the measured bias;
/// the truth where there is one; each signal's label, values and whether it is a temperature.
struct Series<'a> {
    t_s: &'a [f64],
    bias: &'a Vec<f64>,
    truth: Option<&'a Vec<f64>>,
    labels: &'a [(String, &'a Vec<f64>, bool)],
}

/// Bias, each sub-module's and fusion's prediction and the residual against time (the
/// baselines too when the pipeline has nothing else), with up to three temperatures.
fn time_figure(
    p: &Pipeline,
    t: &crate::run::EvalTables,
    s: &Series<'_>,
    temperatures: Vec<driftfuse_report::Line>,
    temp_names: &[String],
    dir: &Path,
    files: &mut Vec<String>,
) -> Result<Option<driftfuse_report::Figure>, PipelineError> {
    let mut panels: Vec<driftfuse_report::ModelPanel> = Vec::new();
    let order = p.model_order();
    let roles = |wanted: &[&str]| -> Vec<&String> {
        order
            .iter()
            .filter(|m| wanted.contains(&p.models[*m].role().name()))
            .collect()
    };
    let mut chosen = roles(&["submodel", "fusion"]);
    if chosen.is_empty() {
        chosen = roles(&["baseline", "submodel", "fusion"]);
    }
    for m in chosen {
        if let Some((c, v)) = t.columns.iter().find(|(c, _)| c == &format!("{m}_dph")) {
            let _ = c;
            panels.push(driftfuse_report::ModelPanel {
                name: m,
                role: p.models[m].role().name(),
                prediction_dph: v,
            });
        }
    }
    if !panels.is_empty() {
        let fig = driftfuse_report::TimeFigure {
            title: format!("Bias against time: {}", t.title),
            t_s: s.t_s,
            bias_dph: s.bias,
            truth_dph: s.truth.map(|v| v.as_slice()),
            temperatures,
            panels,
        };
        let svg = driftfuse_report::timeseries_svg(&fig).map_err(Box::new)?;
        let name = format!("{}-bias-time.svg", t.stem);
        write(dir, &name, svg.as_bytes())?;
        files.push(name);
        return Ok(Some(driftfuse_report::Figure {
            caption: format!(
                "Bias, each sub-module's and fusion's prediction and the compensated residual against time, temperatures ({}) on the right axis ({})",
                if temp_names.is_empty() { "none read".to_string() } else { temp_names.join(", ") },
                t.title
            ),
            svg,
        }));
    }
    Ok(None)
}

/// Bias against the first temperature and every other signal, by thermal leg.
fn signals_figure(
    t: &crate::run::EvalTables,
    s: &Series<'_>,
    dir: &Path,
    files: &mut Vec<String>,
) -> Result<Option<driftfuse_report::Figure>, PipelineError> {
    // Bias against the first temperature and every other signal; legs from that temperature.
    let mut first_temp = true;
    let mut ordered: Vec<&(String, &Vec<f64>, bool)> = s.labels.iter().collect();
    ordered.sort_by_key(|l| !l.2);
    let scatter: Vec<driftfuse_report::Line> = ordered
        .into_iter()
        .filter(|l| {
            if l.2 {
                std::mem::replace(&mut first_temp, false)
            } else {
                true
            }
        })
        .map(|l| driftfuse_report::Line {
            label: &l.0,
            values: l.1,
        })
        .collect();
    if let Some(leg) = s.labels.iter().find(|l| l.2) {
        let fig = driftfuse_report::ScatterFigure {
            title: format!(
                "Bias against temperature and signals, by thermal leg: {}",
                t.title
            ),
            t_s: s.t_s,
            bias_dph: s.bias,
            leg_temperature: leg.1,
            signals: scatter,
        };
        let svg = driftfuse_report::bias_vs_signals_svg(&fig).map_err(Box::new)?;
        let name = format!("{}-bias-vs-signals.svg", t.stem);
        write(dir, &name, svg.as_bytes())?;
        files.push(name);
        return Ok(Some(driftfuse_report::Figure {
            caption: format!(
                "Measured bias (bin means) against {}; heating and cooling legs (10-minute slope of {} above 0.1 degC/min) told apart ({})",
                fig.signals.iter().map(|l| l.label).collect::<Vec<_>>().join(", "),
                leg.0,
                t.title
            ),
            svg,
        }));
    }
    Ok(None)
}

/// model.json: the run's grids, definitions and derivation settings, every fitted model per
/// training set, and what the models read from a log (driftfuse-runfile's one definition).
fn run_models_file(p: &Pipeline, outcome: &RunOutcome) -> RunModelsFile {
    let training_sets = outcome
        .models
        .iter()
        .map(|(key, models)| {
            let rows = models
                .iter()
                .map(|(name, (features, model))| {
                    let entry = Entry {
                        role: p.models[name].role().name().to_string(),
                        features: features.clone(),
                        artifact: model.to_artifact(),
                    };
                    (name.clone(), entry)
                })
                .collect();
            (key.clone(), rows)
        })
        .collect();
    let g = &p.spec.grid;
    let fill = serde_json::to_value(g.fill)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default();
    let inputs = Inputs {
        gyro: GyroInput {
            topic: p.spec.gyro.topic.clone(),
            field: p.spec.gyro.field.clone(),
            unit: p.spec.gyro.unit,
            axes: p
                .spec
                .gyro
                .axis_fields()
                .into_iter()
                .filter_map(|(a, f)| a.map(|a| (a, f)))
                .collect(),
        },
        signals: p
            .spec
            .signals
            .iter()
            .map(|(n, s)| {
                let input = SignalInput {
                    topic: s.topic.clone(),
                    field: s.field.clone(),
                };
                (n.clone(), input)
            })
            .collect(),
        datasets: outcome
            .datasets
            .iter()
            .map(|d| {
                let input = DatasetInput {
                    pulse_equivalent_arcsec: d.pulse_equivalent_arcsec,
                    reference_rate_dph: d.reference_rate_dph,
                    sample_interval_ns: d.sample_interval_ns.clone(),
                    channel_units: d.channel_units.clone(),
                };
                (d.name.clone(), input)
            })
            .collect(),
    };
    RunModelsFile::new(
        &p.spec.name,
        GridInfo::new(
            g.fit,
            g.evaluation,
            g.coverage_min_fraction,
            g.max_gap,
            &fill,
        ),
        p.spec
            .define
            .iter()
            .map(|(k, v)| (k.clone(), v.name().to_string()))
            .collect(),
        DeriveInfo {
            slope: p.spec.derive.slope,
            min_window_fraction: p.spec.derive.min_window_fraction,
        },
        training_sets,
        Some(inputs),
    )
}

/// Writes the run directory `out` (replacing an earlier one only once the new one is complete).
/// Returns the files written (relative names).
pub fn write_run_dir(
    p: &Pipeline,
    outcome: &RunOutcome,
    out: &Path,
) -> Result<Vec<String>, PipelineError> {
    let parent = replaceable_parent(out)?;
    let tmp = tempfile::Builder::new()
        .prefix(".driftfuse-run-")
        .tempdir_in(&parent)
        .map_err(io("creating a temporary folder in", &parent))?;
    let dir = tmp.path();
    let mut files = Vec::new();

    let report = json(&outcome.report)?;
    write(dir, "report.json", &report)?;
    files.push("report.json".to_string());
    write(
        dir,
        "report.md",
        driftfuse_report::render_markdown(&outcome.report).as_bytes(),
    )?;
    files.push("report.md".to_string());

    write(dir, "model.json", &json(&run_models_file(p, outcome))?)?;
    files.push("model.json".to_string());

    let mut figures: Vec<Vec<driftfuse_report::Figure>> = Vec::new();
    for (ei, t) in outcome.tables.iter().enumerate() {
        let eval = outcome.report.evaluations.get(ei);
        figures.push(write_evaluation(p, t, eval, dir, &mut files)?);
    }
    write(
        dir,
        "report.html",
        driftfuse_report::render_report_html(&outcome.report, &figures).as_bytes(),
    )?;
    files.push("report.html".to_string());

    use sha2::Digest;
    let manifest = Manifest {
        driftfuse_version: env!("CARGO_PKG_VERSION"),
        pipeline_file: p.file.display().to_string(),
        pipeline_sha256: hex(&sha2::Sha256::digest(p.text.as_bytes())),
        datasets: &outcome.datasets,
        timings_s: outcome.timings_s.iter().cloned().collect(),
        outputs: files.clone(),
    };
    write(dir, "manifest.json", &json(&manifest)?)?;
    files.push("manifest.json".to_string());
    swap_in(tmp.keep(), out, &parent)?;
    Ok(files)
}

/// The folder `out` goes into (created), once `out` is known to be replaceable: absent, empty
/// or an earlier run, never a folder of other things.
fn replaceable_parent(out: &Path) -> Result<PathBuf, PipelineError> {
    let parent = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io("creating", &parent))?;
    if out.exists() {
        let is_run = out.join("manifest.json").is_file() && out.join("report.json").is_file();
        let empty = std::fs::read_dir(out)
            .map(|mut d| d.next().is_none())
            .unwrap_or(false);
        if !(is_run || empty) {
            return Err(PipelineError::Data {
                what: format!(
                    "{} exists and is not a driftfuse run directory (no manifest.json and report.json)",
                    out.display()
                ),
                hint: "pick another --out, or remove that folder yourself".into(),
            });
        }
    }
    Ok(parent)
}

/// One evaluation's files (predictions and Allan CSVs, the Allan SVG and the extra figures),
/// returning its figures for report.html.
fn write_evaluation(
    p: &Pipeline,
    t: &EvalTables,
    eval: Option<&driftfuse_report::Evaluation>,
    dir: &Path,
    files: &mut Vec<String>,
) -> Result<Vec<driftfuse_report::Figure>, PipelineError> {
    let name = format!("{}-predictions.csv", t.stem);
    write(dir, &name, predictions_csv(t).as_bytes())?;
    files.push(name);
    let name = format!("{}-allan.csv", t.stem);
    write(dir, &name, allan_csv(t).as_bytes())?;
    files.push(name);
    let svg = allan_figure(t, eval)?;
    let name = format!("{}-allan.svg", t.stem);
    write(dir, &name, svg.as_bytes())?;
    files.push(name);
    let mut figs = vec![driftfuse_report::Figure {
        caption: format!(
            "Overlapping Allan deviation of every row ({}): CI bars, each row's IEEE fit dotted, the slope-line B read-off point as an open square",
            t.title
        ),
        svg,
    }];
    figs.extend(extra_figures(p, t, dir, files)?);
    Ok(figs)
}

/// `t_ns` and every prediction column, one row per evaluated bin.
fn predictions_csv(t: &EvalTables) -> String {
    let mut s = String::from("t_ns");
    for (c, _) in &t.columns {
        s.push(',');
        s.push_str(c);
    }
    s.push('\n');
    for (i, tn) in t.t_ns.iter().enumerate() {
        let _ = write!(s, "{tn}");
        for (_, v) in &t.columns {
            s.push(',');
            s.push_str(&num(v[i]));
        }
        s.push('\n');
    }
    s
}

/// Every row's Allan points with their intervals and EDF.
fn allan_csv(t: &EvalTables) -> String {
    let mut a = String::from("row,tau_s,m,n,dev_dph,ci_low_dph,ci_high_dph,edf\n");
    for (row, c) in &t.curves {
        for pt in &c.points {
            let _ = writeln!(
                a,
                "{row},{},{},{},{},{},{},{}",
                num(pt.tau_s),
                pt.m,
                pt.n,
                num(pt.dev),
                num(pt.ci_low),
                num(pt.ci_high),
                num(pt.edf)
            );
        }
    }
    a
}

/// The Allan deviation of every row, with its IEEE fit and its B read-off point.
fn allan_figure(
    t: &EvalTables,
    eval: Option<&driftfuse_report::Evaluation>,
) -> Result<String, PipelineError> {
    let row_of = |row: &str| eval.and_then(|e| e.rows.iter().find(|r| r.name == row));
    let labels: Vec<String> = t
        .curves
        .iter()
        .map(
            |(row, _)| match row_of(row).and_then(|r| r.b_deg_h.zip(r.b_tau_s)) {
                Some((b, tau)) => format!("{row}: B {b:.2e} deg/h read at tau {tau:.0} s"),
                None => row.clone(),
            },
        )
        .collect();
    let series: Vec<driftfuse_report::AllanSeries> = t
        .curves
        .iter()
        .zip(&labels)
        .map(|((_, c), label)| driftfuse_report::AllanSeries {
            label,
            curve: c,
            unit: driftfuse_allan::RateUnit::DEG_PER_H,
        })
        .collect();
    let marks: Vec<driftfuse_report::RowMarks> = t
        .curves
        .iter()
        .map(|(row, _)| {
            let r = row_of(row);
            driftfuse_report::RowMarks {
                fit: r.and_then(|r| r.allan.ieee.as_ref()),
                b_read: r.and_then(|r| match (r.b_tau_s, r.b_deg_h) {
                    (Some(tau), Some(b)) => Some((tau, b * 0.6643)),
                    _ => None,
                }),
            }
        })
        .collect();
    let opts = driftfuse_report::AllanPlotOptions {
        title: format!("Overlapping Allan deviation: {}", t.title),
        show_terms: false,
        ..Default::default()
    };
    Ok(driftfuse_report::allan_rows_svg(&series, &marks, &opts).map_err(Box::new)?)
}

/// Moves an old run at `out` aside, renames the finished one `done` to `out`, removes the old
/// one; on a failed rename the old run is put back.
fn swap_in(done: PathBuf, out: &Path, parent: &Path) -> Result<(), PipelineError> {
    let old = if out.exists() {
        let aside = tempfile::Builder::new()
            .prefix(".driftfuse-old-")
            .tempdir_in(parent)
            .map_err(io("creating a temporary folder in", parent))?
            .keep();
        let target = aside.join("run");
        std::fs::rename(out, &target).map_err(io("moving the previous run aside:", out))?;
        Some(aside)
    } else {
        None
    };
    if let Err(e) = std::fs::rename(&done, out) {
        if let Some(aside) = &old {
            let _ = std::fs::rename(aside.join("run"), out);
        }
        let _ = std::fs::remove_dir_all(&done);
        return Err(io("renaming the finished run to", out)(e));
    }
    if let Some(aside) = old {
        let _ = std::fs::remove_dir_all(aside);
    }
    Ok(())
}
