//! The other pictures of a run and of a comparison (SVG, plotters, no font stack):
//! * [`compare_svg`]: the ranking metric of every strategy on every held-out dataset (a forest
//!   plot: one band per strategy, one marker shape per dataset, CI bars, log scale, the best
//!   per dataset ringed);
//! * [`timeseries_svg`]: bias, the model's prediction, the compensated residual and the truth
//!   against time, temperatures on a second axis, one panel per sub-module and fusion (the
//!   paper's Figs. 4 and 5);
//! * [`bias_vs_signals_svg`]: bias against temperature, intensity and dither frequency, the
//!   heating, cooling and soak legs told apart by marker shape (the paper's Fig. 3).
//!
//! Long series are reduced to bin means (at most [`MAX_POINTS`] per line) so a 12 h run at 1 s
//! stays a small file; colours come with distinct marker shapes and dash patterns, so every
//! picture reads in greyscale.

use crate::compare::CompareReport;
use crate::ReportError;
use plotters::chart::DualCoordChartContext;
use plotters::coord::combinators::LogCoord;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Most points per drawn line (bin means above that): enough for a 12 h run's structure,
/// few enough that the noise of the residual does not fill the panel.
pub const MAX_POINTS: usize = 400;

/// Height of a figure-level legend strip, px.
const LEGEND_H: u32 = 52;

/// A legend entry: label, colour, stroke width, dash `(on, off)` px (solid when `None`).
type LegendEntry = (String, RGBColor, u32, Option<(u32, u32)>);

/// One row (wrapping to a second) of legend entries across the top of a figure: a line
/// sample (solid or dashed `(on, off)` px) and its label.
fn draw_legend_row<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
) -> Result<(), String> {
    let (w, _) = area.dim_in_pixel();
    let (mut x, mut y) = (70i32, 14i32);
    for (label, color, width, dash) in entries {
        let text_w = 7 * label.chars().count() as i32;
        if x + 40 + text_w > w as i32 - 10 {
            x = 70;
            y += 22;
        }
        match dash {
            None => area
                .draw(&PathElement::new(
                    vec![(x, y), (x + 30, y)],
                    color.stroke_width(*width),
                ))
                .map_err(|e| e.to_string())?,
            Some((on, off)) => {
                let mut s = x;
                while s < x + 30 {
                    let e = (s + *on as i32).min(x + 30);
                    area.draw(&PathElement::new(
                        vec![(s, y), (e, y)],
                        color.stroke_width(*width),
                    ))
                    .map_err(|e| e.to_string())?;
                    s = e + *off as i32;
                }
            }
        }
        area.draw(&Text::new(
            label.clone(),
            (x + 36, y),
            ("sans-serif", 13)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(|e| e.to_string())?;
        x += 36 + text_w + 24;
    }
    Ok(())
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(0, 0, 0),
    RGBColor(140, 86, 75),
    RGBColor(255, 127, 14),
    RGBColor(127, 127, 127),
];

fn perr(what: &str) -> impl Fn(String) -> ReportError + '_ {
    move |reason| ReportError::Plot {
        what: what.to_string(),
        reason,
    }
}

/// Draws marker `shape` (0 circle, 1 triangle, 2 square, 3 diamond, 4 cross, then repeating)
/// at backend pixel `(x, y)`.
fn marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    shape: usize,
    (x, y): (i32, i32),
    size: i32,
    color: RGBColor,
    filled: bool,
) -> Result<(), String> {
    let style = if filled {
        color.filled()
    } else {
        color.stroke_width(2)
    };
    let r = match shape % 5 {
        0 => area.draw(&Circle::new((x, y), size, style)),
        1 => area
            .draw(&Polygon::new(
                vec![
                    (x, y - size - 1),
                    (x - size - 1, y + size),
                    (x + size + 1, y + size),
                ],
                if filled {
                    color.filled()
                } else {
                    color.stroke_width(2)
                },
            ))
            .and_then(|_| {
                area.draw(&PathElement::new(
                    vec![
                        (x, y - size - 1),
                        (x - size - 1, y + size),
                        (x + size + 1, y + size),
                        (x, y - size - 1),
                    ],
                    color.stroke_width(2),
                ))
            }),
        2 => area.draw(&Rectangle::new(
            [(x - size, y - size), (x + size, y + size)],
            style,
        )),
        3 => area.draw(&PathElement::new(
            vec![
                (x, y - size - 2),
                (x + size + 2, y),
                (x, y + size + 2),
                (x - size - 2, y),
                (x, y - size - 2),
            ],
            color.stroke_width(2),
        )),
        _ => area
            .draw(&PathElement::new(
                vec![(x - size, y - size), (x + size, y + size)],
                color.stroke_width(2),
            ))
            .and_then(|_| {
                area.draw(&PathElement::new(
                    vec![(x - size, y + size), (x + size, y - size)],
                    color.stroke_width(2),
                ))
            }),
    };
    r.map_err(|e| e.to_string())
}

/// A tick label with `decimals` decimals and no negative zero.
fn tick(v: f64, decimals: usize) -> String {
    let t = format!("{v:.decimals$}");
    if t.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        t.trim_start_matches('-').to_string()
    } else {
        t
    }
}

fn short(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(n.saturating_sub(1)).collect();
        t.push('…');
        t
    }
}

/// The comparison chart: one band per strategy (in the summary's order: best mean rank first),
/// one marker per held-out dataset inside it at the strategy's slope-line B (log x axis) with
/// its confidence interval as a bar; the best strategy of each dataset (rank 1, ties included)
/// is ringed. The title states the metric, the protocol(s) and that only held-out (test)
/// segments enter.
///
/// # Errors
/// [`ReportError::Plot`] when no cell has a positive B, or a drawing failure.
pub fn compare_svg(c: &CompareReport) -> Result<String, ReportError> {
    let err = perr("compare chart");
    let strategies: Vec<&str> = c.summary.iter().map(|s| s.strategy.as_str()).collect();
    let Some((lo, hi)) = b_range(c) else {
        return Err(err("no cell has a positive B to plot".into()));
    };
    let (x0, x1) = (lo / 1.6, hi * 1.6);
    let nd = c.datasets.len().max(1);
    let band = 18 + 12 * nd as u32;
    let legend_h = 30 + 22 * nd as u32;
    let height = 110 + legend_h + band * strategies.len().max(1) as u32;
    let width = 1100u32;
    let mut protocols: Vec<&str> = c
        .datasets
        .iter()
        .map(|d| d.split(':').next().unwrap_or(d))
        .collect();
    protocols.dedup();
    let title = format!(
        "Held-out slope-line B per strategy and dataset (protocol {}, test segments only)",
        protocols.join(", ")
    );
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (top, legend) = root.split_vertically(height - legend_h);
        let n = strategies.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&top)
            .caption(&title, ("sans-serif", title_px(&title, width, 20)))
            .margin(14)
            .x_label_area_size(50)
            .y_label_area_size(330)
            .build_cartesian_2d((x0..x1).log_scale(), -0.5f64..(n - 0.5))
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(0)
            .x_labels(10)
            .x_desc("slope-line B (deg/h), log scale; bars: confidence interval; ring: best on that dataset (rank 1, ties included)")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 14))
            .x_label_formatter(&|v| format!("{v:.1e}"))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (si, st) in strategies.iter().enumerate() {
            let y = (strategies.len() - 1 - si) as f64;
            draw_strategy_row(&top, &mut chart, c, st, (y, si % 2 == 0), (x0, x1)).map_err(&err)?;
        }
        draw_dataset_legend(&legend, &c.datasets).map_err(&err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

/// One strategy's band of the compare chart at row `y` (`shaded`: every other band): its
/// label, then per dataset its B marker, confidence bar and, for rank 1, a ring.
fn draw_strategy_row(
    top: &DrawingArea<SVGBackend<'_>, Shift>,
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<LogCoord<f64>, RangedCoordf64>>,
    c: &CompareReport,
    st: &str,
    (y, shaded): (f64, bool),
    (x0, x1): (f64, f64),
) -> Result<(), String> {
    let nd = c.datasets.len().max(1);
    if shaded {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x0, y - 0.5), (x1, y + 0.5)],
                RGBColor(236, 236, 236).filled(),
            )))
            .map_err(|e| e.to_string())?;
    }
    let (px, py) = chart.backend_coord(&(x0, y));
    let kind = c
        .summary
        .iter()
        .find(|s| s.strategy == st)
        .map_or("", |s| s.kind.as_str());
    top.draw(&Text::new(
        format!("{} ({kind})", short(st, 40)),
        (px - 8, py),
        ("sans-serif", 13)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Right, VPos::Center)),
    ))
    .map_err(|e| e.to_string())?;
    for (di, ds) in c.datasets.iter().enumerate() {
        let Some(cell) = c
            .cells
            .iter()
            .find(|x| x.strategy == *st && &x.dataset == ds)
        else {
            continue;
        };
        let Some(b) = cell.b_deg_h.filter(|b| *b > 0.0 && b.is_finite()) else {
            continue;
        };
        // Markers of one strategy stay in the middle of its band, bands apart.
        let spread = (0.12 * nd as f64).min(0.6);
        let off = if nd > 1 {
            spread / 2.0 - spread * di as f64 / (nd - 1) as f64
        } else {
            0.0
        };
        let yy = y + off;
        let color = COLORS[di % COLORS.len()];
        if let Some([a, z]) = cell.b_ci_deg_h {
            let a = a.max(x0);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(a, yy), (z.min(x1), yy)],
                    color.stroke_width(2),
                )))
                .map_err(|e| e.to_string())?;
        }
        let p = chart.backend_coord(&(b, yy));
        marker(top, di, p, 5, color, true)?;
        if cell.rank == Some(1) {
            top.draw(&Circle::new(p, 10, BLACK.stroke_width(2)))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// The smallest and largest positive B (and interval ends) of the cells, for the log axis.
fn b_range(c: &CompareReport) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for x in &c.cells {
        if let Some(b) = x.b_deg_h.filter(|b| *b > 0.0 && b.is_finite()) {
            let [a, z] = x.b_ci_deg_h.unwrap_or([b, b]);
            lo = lo.min(if a > 0.0 { a } else { b }).min(b);
            hi = hi.max(z.max(b));
        }
    }
    (lo.is_finite() && hi > 0.0).then_some((lo, hi))
}

/// The compare chart's legend: one line per dataset, its marker and its full label.
fn draw_dataset_legend(
    legend: &DrawingArea<SVGBackend<'_>, Shift>,
    datasets: &[String],
) -> Result<(), String> {
    legend
        .draw(&Text::new(
            "Datasets (protocol:dataset@first 12 hex digits of its SHA-256):",
            (20, 8),
            ("sans-serif", 14).into_font().color(&BLACK),
        ))
        .map_err(|e| e.to_string())?;
    for (di, ds) in datasets.iter().enumerate() {
        let y = 36 + 22 * di as i32;
        marker(legend, di, (34, y), 5, COLORS[di % COLORS.len()], true)?;
        legend
            .draw(&Text::new(
                ds.clone(),
                (52, y),
                ("sans-serif", 14)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Bin means of `(x, y)` pairs in index order, at most `max` bins; non-finite pairs are
/// skipped, empty bins dropped.
pub fn bin_means(x: &[f64], y: &[f64], max: usize) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n == 0 || max == 0 {
        return Vec::new();
    }
    let per = n.div_ceil(max);
    let mut out = Vec::with_capacity(n / per + 1);
    let mut i = 0;
    while i < n {
        let end = (i + per).min(n);
        let (mut sx, mut sy, mut k) = (0.0, 0.0, 0usize);
        for j in i..end {
            if x[j].is_finite() && y[j].is_finite() {
                sx += x[j];
                sy += y[j];
                k += 1;
            }
        }
        if k > 0 {
            out.push((sx / k as f64, sy / k as f64));
        }
        i = end;
    }
    out
}

/// A line of a figure.
#[derive(Debug, Clone, Copy)]
pub struct Line<'a> {
    /// Legend label, with its unit where the axis does not say it.
    pub label: &'a str,
    /// Values, one per time.
    pub values: &'a [f64],
}

/// One panel of [`timeseries_svg`]: a model's prediction.
#[derive(Debug, Clone, Copy)]
pub struct ModelPanel<'a> {
    /// Model name.
    pub name: &'a str,
    /// Its role (`submodel`, `fusion`, `baseline`).
    pub role: &'a str,
    /// Predicted bias, deg/h, one per time.
    pub prediction_dph: &'a [f64],
}

/// Inputs of [`timeseries_svg`].
#[derive(Debug, Clone)]
pub struct TimeFigure<'a> {
    /// Title (the evaluation).
    pub title: String,
    /// Time since the start of the segment, s.
    pub t_s: &'a [f64],
    /// Measured bias, deg/h.
    pub bias_dph: &'a [f64],
    /// True drift, deg/h, where the log has it.
    pub truth_dph: Option<&'a [f64]>,
    /// Temperatures, degC (second axis).
    pub temperatures: Vec<Line<'a>>,
    /// One panel each.
    pub panels: Vec<ModelPanel<'a>>,
}

/// Bias against time, one panel per model: the measured bias (grey bin means), the truth
/// (black, dashed) where known, the model's prediction (blue) and the compensated residual
/// bias − prediction (red), all in deg/h on the left axis; temperatures in degC on the right
/// axis (dotted).
///
/// # Errors
/// [`ReportError::Plot`] when there is nothing to draw or a drawing failure.
pub fn timeseries_svg(f: &TimeFigure<'_>) -> Result<String, ReportError> {
    let err = perr("bias against time");
    if f.panels.is_empty() || f.t_s.is_empty() {
        return Err(err("no model panels or no rows".into()));
    }
    let hours: Vec<f64> = f.t_s.iter().map(|t| t / 3600.0).collect();
    let panel_h = 300u32;
    let width = 1100u32;
    let height = 50 + LEGEND_H + panel_h * f.panels.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let root = root
            .titled(&f.title, ("sans-serif", title_px(&f.title, width, 20)))
            .map_err(|e| err(e.to_string()))?;
        let (legend, root) = root.split_vertically(LEGEND_H);
        draw_legend_row(&legend, &time_legend(f)).map_err(&err)?;
        let areas = root.split_evenly((f.panels.len(), 1));
        let (temp_lo, temp_hi) = finite_range(
            f.temperatures.iter().flat_map(|l| l.values.iter().copied()),
            (0.0, 1.0),
        );
        let pad = ((temp_hi - temp_lo) * 0.08).max(0.5);
        let series = TimeSeries {
            x: (hours[0], hours[hours.len() - 1].max(hours[0] + 1e-6)),
            temp: ((temp_lo - pad), (temp_hi + pad)),
            bias: bin_means(&hours, f.bias_dph, MAX_POINTS),
            truth: f.truth_dph.map(|t| bin_means(&hours, t, MAX_POINTS)),
            temperatures: f
                .temperatures
                .iter()
                .map(|l| bin_means(&hours, l.values, MAX_POINTS / 3))
                .collect(),
            hours,
        };
        for (panel, area) in f.panels.iter().zip(areas.iter()) {
            draw_time_panel(area, f, panel, &series).map_err(&err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

/// The colour and dash of the `k`-th temperature line.
fn temp_style(k: usize) -> (RGBColor, (u32, u32)) {
    (
        [COLORS[6], COLORS[5], COLORS[3]][k % 3],
        [(2, 3), (6, 3), (10, 4)][k % 3],
    )
}

/// The legend of the bias-against-time figure.
fn time_legend(f: &TimeFigure<'_>) -> Vec<LegendEntry> {
    let mut entries: Vec<LegendEntry> =
        vec![("measured bias".into(), RGBColor(150, 150, 150), 1, None)];
    if f.truth_dph.is_some() {
        entries.push(("true drift".into(), BLACK, 2, Some((8, 4))));
    }
    entries.push(("the panel's model prediction".into(), COLORS[0], 2, None));
    entries.push((
        "compensated residual = bias - prediction".into(),
        COLORS[1],
        1,
        None,
    ));
    for (k, l) in f.temperatures.iter().enumerate() {
        let (c, d) = temp_style(k);
        entries.push((format!("{} (degC, right axis)", l.label), c, 2, Some(d)));
    }
    entries
}

/// A drawing error as text.
pub(crate) fn text_of<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A title's font size: `max_px`, smaller (down to half of it) where a long title (a training
/// set and an axis in it, `chronological on rov[0.6..]@y (trained on rov[..0.6]@y)`) would run
/// past the picture's edges. Sans-serif glyphs average about 0.42 em.
pub(crate) fn title_px(title: &str, width: u32, max_px: u32) -> u32 {
    let room = f64::from(width.saturating_sub(32));
    let fits = room / (title.chars().count().max(1) as f64 * 0.42);
    (fits.floor() as u32).clamp(max_px / 2, max_px)
}

/// The smallest and largest finite value, or `empty` when there is none.
fn finite_range(values: impl Iterator<Item = f64>, empty: (f64, f64)) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo.is_finite() {
        (lo, hi)
    } else {
        empty
    }
}

/// What every panel of the bias-against-time figure shares: the time axis, the temperature
/// axis, the binned bias, truth and temperatures.
struct TimeSeries {
    hours: Vec<f64>,
    x: (f64, f64),
    temp: (f64, f64),
    bias: Vec<(f64, f64)>,
    truth: Option<Vec<(f64, f64)>>,
    temperatures: Vec<Vec<(f64, f64)>>,
}

/// The time panel's axes: hours along, bias on the left, temperature on the right.
fn time_axes(
    chart: &mut DualCoordChartContext<
        '_,
        SVGBackend<'_>,
        Cartesian2d<RangedCoordf64, RangedCoordf64>,
        Cartesian2d<RangedCoordf64, RangedCoordf64>,
    >,
) -> Result<(), String> {
    let e = text_of;
    chart
        .configure_mesh()
        .x_desc("time since segment start (h)")
        .y_desc("bias (deg/h)")
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .y_label_formatter(&|v| tick(*v, 3))
        .x_labels(12)
        .y_labels(6)
        .draw()
        .map_err(e)?;
    chart
        .configure_secondary_axes()
        .y_desc("temperature (degC)")
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .y_labels(6)
        .draw()
        .map_err(e)?;
    Ok(())
}

/// One model's panel: bias, truth, prediction and residual on the left axis, temperatures on
/// the right.
fn draw_time_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    f: &TimeFigure<'_>,
    panel: &ModelPanel<'_>,
    s: &TimeSeries,
) -> Result<(), String> {
    let e = text_of;
    let resid: Vec<f64> = f
        .bias_dph
        .iter()
        .zip(panel.prediction_dph)
        .map(|(b, p)| b - p)
        .collect();
    let pred = bin_means(&s.hours, panel.prediction_dph, MAX_POINTS);
    let res = bin_means(&s.hours, &resid, MAX_POINTS);
    let (lo, hi) = finite_range(
        s.bias
            .iter()
            .chain(&pred)
            .chain(&res)
            .chain(s.truth.iter().flatten())
            .map(|(_, v)| *v),
        (-1.0, 1.0),
    );
    let ypad = ((hi - lo) * 0.08).max(1e-6);
    let (t0, t1) = s.x;
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "{} ({}): bias, prediction and compensated residual",
                panel.name, panel.role
            ),
            ("sans-serif", 16),
        )
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .right_y_label_area_size(70)
        .build_cartesian_2d(t0..t1, (lo - ypad)..(hi + ypad))
        .map_err(e)?
        .set_secondary_coord(t0..t1, s.temp.0..s.temp.1);
    time_axes(&mut chart)?;
    let grey = RGBColor(150, 150, 150);
    chart
        .draw_series(LineSeries::new(
            s.bias.iter().copied(),
            grey.stroke_width(1),
        ))
        .map_err(e)?;
    if let Some(t) = &s.truth {
        chart
            .draw_series(DashedLineSeries::new(
                t.iter().copied(),
                8,
                4,
                BLACK.stroke_width(2),
            ))
            .map_err(e)?;
    }
    chart
        .draw_series(LineSeries::new(
            pred.iter().copied(),
            COLORS[0].stroke_width(2),
        ))
        .map_err(e)?;
    chart
        .draw_series(LineSeries::new(
            res.iter().copied(),
            COLORS[1].stroke_width(1),
        ))
        .map_err(e)?;
    for (k, pts) in s.temperatures.iter().enumerate() {
        let (color, dash) = temp_style(k);
        chart
            .draw_secondary_series(DashedLineSeries::new(
                pts.iter().copied(),
                dash.0,
                dash.1,
                color.stroke_width(2),
            ))
            .map_err(e)?;
    }
    Ok(())
}

/// Leg of a thermal cycle at each row: 1 heating, -1 cooling, 0 soak, from the slope of
/// `temp` over `window_s` centred (|slope| above `threshold_c_per_min`).
pub fn thermal_legs(t_s: &[f64], temp: &[f64], window_s: f64, threshold_c_per_min: f64) -> Vec<i8> {
    let n = t_s.len().min(temp.len());
    let mut out = vec![0i8; n];
    let (mut a, mut b) = (0usize, 0usize);
    for i in 0..n {
        while a < i && t_s[i] - t_s[a] > window_s / 2.0 {
            a += 1;
        }
        if b < i {
            b = i;
        }
        while b + 1 < n && t_s[b + 1] - t_s[i] <= window_s / 2.0 {
            b += 1;
        }
        let dt = t_s[b] - t_s[a];
        if dt > 0.0 && temp[a].is_finite() && temp[b].is_finite() {
            let slope = (temp[b] - temp[a]) / dt * 60.0;
            out[i] = if slope > threshold_c_per_min {
                1
            } else if slope < -threshold_c_per_min {
                -1
            } else {
                0
            };
        }
    }
    out
}

/// Inputs of [`bias_vs_signals_svg`].
#[derive(Debug, Clone)]
pub struct ScatterFigure<'a> {
    /// Title.
    pub title: String,
    /// Time since segment start, s.
    pub t_s: &'a [f64],
    /// Measured bias, deg/h.
    pub bias_dph: &'a [f64],
    /// The temperature that decides heating and cooling, degC.
    pub leg_temperature: &'a [f64],
    /// One panel each: label with unit (`T_a (degC)`) and values.
    pub signals: Vec<Line<'a>>,
}

/// Bias (bin means, deg/h) against each signal, one panel per signal, the heating leg as
/// filled red triangles, cooling as open blue circles, soaks as grey crosses (legs from the
/// 10-minute slope of `leg_temperature`, threshold 0.1 degC/min).
///
/// # Errors
/// [`ReportError::Plot`] when there is nothing to draw or a drawing failure.
pub fn bias_vs_signals_svg(f: &ScatterFigure<'_>) -> Result<String, ReportError> {
    let err = perr("bias against signals");
    if f.signals.is_empty() || f.t_s.is_empty() {
        return Err(err("no signals or no rows".into()));
    }
    let legs = thermal_legs(f.t_s, f.leg_temperature, 600.0, 0.1);
    let bins = leg_bins(f, &legs);
    if bins.is_empty() {
        return Err(err("no finite rows".into()));
    }
    let np = f.signals.len();
    let width = (380 * np as u32).max(760);
    let height = 470u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let root = root
            .titled(&f.title, ("sans-serif", title_px(&f.title, width, 18)))
            .map_err(|e| err(e.to_string()))?;
        let (lo, hi) = bins
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x.1), b.max(x.1))
            });
        let ypad = ((hi - lo) * 0.08).max(1e-6);
        let areas = root.split_evenly((1, np));
        for (q, (s, area)) in f.signals.iter().zip(areas.iter()).enumerate() {
            let (xlo, xhi) = bins
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(x.2[q]), b.max(x.2[q]))
                });
            let xpad = ((xhi - xlo) * 0.05).max(1e-9);
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(44)
                .y_label_area_size(64)
                .build_cartesian_2d((xlo - xpad)..(xhi + xpad), (lo - ypad)..(hi + ypad))
                .map_err(|e| err(e.to_string()))?;
            let span = xhi - xlo;
            chart
                .configure_mesh()
                .x_desc(s.label)
                .y_desc("bias (deg/h)")
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 14))
                .x_labels(6)
                .y_labels(8)
                .x_label_formatter(&|v| {
                    if span < 0.05 {
                        format!("{v:.4}")
                    } else if span < 5.0 {
                        format!("{v:.2}")
                    } else {
                        format!("{v:.0}")
                    }
                })
                .y_label_formatter(&|v| tick(*v, 3))
                .draw()
                .map_err(|e| err(e.to_string()))?;
            draw_leg_markers(&mut chart, &bins, q).map_err(&err)?;
            if q == 0 {
                chart
                    .configure_series_labels()
                    .label_font(("sans-serif", 12))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::UpperLeft)
                    .draw()
                    .map_err(|e| err(e.to_string()))?;
            }
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

/// One bin of the bias-against-signals figure: its thermal leg (-1 cooling, 0 soak, 1
/// heating), the mean bias and each signal's mean.
type LegBin = (i8, f64, Vec<f64>);

/// Bin means of about `n / 600` rows per contiguous run of one leg, so a bin never mixes
/// heating and cooling; rows where the bias or a signal is not finite are left out.
fn leg_bins(f: &ScatterFigure<'_>, legs: &[i8]) -> Vec<LegBin> {
    let n = f.t_s.len();
    let per = n.div_ceil(600).max(1);
    // Bin means per contiguous run of one leg, so a bin never mixes heating and cooling.
    let mut bins: Vec<LegBin> = Vec::new();
    let mut i = 0;
    while i < n {
        let leg = legs[i];
        let mut end = i;
        while end < n && end - i < per && legs[end] == leg {
            end += 1;
        }
        let mut k = 0usize;
        let mut sb = 0.0;
        let mut ss = vec![0.0; f.signals.len()];
        for j in i..end {
            let ok = f.bias_dph[j].is_finite() && f.signals.iter().all(|s| s.values[j].is_finite());
            if ok {
                k += 1;
                sb += f.bias_dph[j];
                for (q, s) in f.signals.iter().enumerate() {
                    ss[q] += s.values[j];
                }
            }
        }
        // A bin cut short by a leg change holds a few noisy samples: drop it rather than
        // draw an outlier (a bin of 1 s rates has the white noise of one second).
        if k > 0 && k * 3 >= per {
            bins.push((
                leg,
                sb / k as f64,
                ss.iter().map(|v| v / k as f64).collect(),
            ));
        }
        i = end.max(i + 1);
    }
    bins
}

/// The bins of signal `q` as markers per leg (heating red triangles, cooling blue circles,
/// soak grey crosses), with the legend entries on the first panel.
fn draw_leg_markers(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    bins: &[LegBin],
    q: usize,
) -> Result<(), String> {
    let red = COLORS[1];
    let blue = COLORS[0];
    let grey = RGBColor(120, 120, 120);
    for (leg, label) in [(0i8, "soak"), (-1, "cooling"), (1, "heating")] {
        let pts: Vec<(f64, f64)> = bins
            .iter()
            .filter(|b| b.0 == leg)
            .map(|b| (b.2[q], b.1))
            .collect();
        let drawn = match leg {
            1 => chart
                .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 4, red.filled())))
                .map(|a| {
                    if q == 0 {
                        a.label(label)
                            .legend(move |(x, y)| TriangleMarker::new((x + 8, y), 4, red.filled()));
                    }
                }),
            -1 => chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, blue.stroke_width(1))))
                .map(|a| {
                    if q == 0 {
                        a.label(label)
                            .legend(move |(x, y)| Circle::new((x + 8, y), 4, blue.stroke_width(1)));
                    }
                }),
            _ => chart
                .draw_series(pts.iter().map(|&p| Cross::new(p, 3, grey.stroke_width(1))))
                .map(|a| {
                    if q == 0 {
                        a.label(label)
                            .legend(move |(x, y)| Cross::new((x + 8, y), 3, grey.stroke_width(1)));
                    }
                }),
        };
        drawn.map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legs_follow_the_temperature_slope() {
        let t: Vec<f64> = (0..3600).map(|i| i as f64).collect();
        // Up 1 degC/min for 20 min, hold 20 min, down 1 degC/min for 20 min.
        let temp: Vec<f64> = t
            .iter()
            .map(|&s| {
                let m = s / 60.0;
                if m < 20.0 {
                    m
                } else if m < 40.0 {
                    20.0
                } else {
                    20.0 - (m - 40.0)
                }
            })
            .collect();
        let legs = thermal_legs(&t, &temp, 300.0, 0.1);
        assert_eq!(legs[600], 1);
        assert_eq!(legs[1800], 0);
        assert_eq!(legs[3000], -1);
    }

    #[test]
    fn bin_means_bound_the_points() {
        let x: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let b = bin_means(&x, &x, 100);
        assert_eq!(b.len(), 100);
        assert_eq!(b[0], (49.5, 49.5));
    }
}
