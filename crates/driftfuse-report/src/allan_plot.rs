//! The Allan deviation plot.

use crate::figures::{text_of, title_px};
use crate::ReportError;
use driftfuse_allan::{AllanCurve, Coefficients, Deviation, RateUnit};
use plotters::prelude::*;

/// One curve on the plot.
#[derive(Debug, Clone, Copy)]
pub struct AllanSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// The curve.
    pub curve: &'a AllanCurve,
    /// Rate unit of the data the curve came from (the plot is drawn in deg/h; a TDEV curve, in
    /// phase units, in deg/h · s).
    pub unit: RateUnit,
}

/// Plot options.
#[derive(Debug, Clone)]
pub struct AllanPlotOptions {
    /// Title; empty (the default) names the plotted deviation, e.g. "Modified Allan deviation".
    pub title: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Draw each fitted term's asymptote (default true).
    pub show_terms: bool,
}

impl Default for AllanPlotOptions {
    fn default() -> Self {
        AllanPlotOptions {
            title: String::new(),
            width: 900,
            height: 640,
            show_terms: true,
        }
    }
}

/// Ten distinguishable colours (Tableau 10 without the term colours' orange and cyan); from
/// the sixth series on, lines are also dashed, so curves stay apart in greyscale.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(0, 0, 0),
    RGBColor(140, 86, 75),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];
const TERM_NAMES: [&str; 5] = ["Q", "N", "B", "K", "R"];
const TERM_COLORS: [RGBColor; 5] = [
    RGBColor(140, 86, 75),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(227, 119, 194),
];

/// Full name of a deviation, for axis labels and titles.
fn long_name(d: Deviation) -> &'static str {
    match d {
        Deviation::Adev => "Allan deviation",
        Deviation::Oadev => "Overlapping Allan deviation",
        Deviation::Mdev => "Modified Allan deviation",
        Deviation::Hdev => "Hadamard deviation",
        Deviation::Ohdev => "Overlapping Hadamard deviation",
        Deviation::Tdev => "Time deviation",
        _ => "Deviation",
    }
}

/// The unit a deviation is plotted in: deg/h for the rate-type deviations; TDEV is a phase
/// deviation, rate × time, so deg/h · s (which is one arcsecond).
fn plot_unit(d: Deviation) -> &'static str {
    match d {
        Deviation::Tdev => "deg/h * s = arcsec",
        _ => "deg/h",
    }
}

/// The y-axis label and default title for `series`, from their deviations. Curves of different
/// deviations share a plot only when they share a unit (no TDEV next to a rate deviation), and the
/// IEEE model (an Allan-variance model) is drawn only over Allan deviations.
fn axis_text(series: &[AllanSeries<'_>], with_model: bool) -> Result<(String, String), String> {
    let Some(first) = series.first().map(|s| s.curve.deviation) else {
        return Err("no curves to plot".into());
    };
    let unit = plot_unit(first);
    if let Some(other) = series
        .iter()
        .map(|s| s.curve.deviation)
        .find(|d| plot_unit(*d) != unit)
    {
        return Err(format!(
            "{} ({}) and {} ({unit}) cannot share one y axis; plot them separately",
            other.name(),
            plot_unit(other),
            first.name()
        ));
    }
    if with_model {
        if let Some(s) = series
            .iter()
            .find(|s| !matches!(s.curve.deviation, Deviation::Adev | Deviation::Oadev))
        {
            return Err(format!(
                "the IEEE model is an Allan-deviation model, but curve `{}` is {}; \
                 draw the model over an adev/oadev curve",
                s.label,
                s.curve.deviation.name()
            ));
        }
    }
    let name = if series.iter().all(|s| s.curve.deviation == first) {
        long_name(first)
    } else {
        "Deviation"
    };
    Ok((format!("{name} ({unit})"), name.to_string()))
}

/// Renders the Allan plot as SVG text: each series' points with CI bars (deg/h, or deg/h · s for
/// TDEV), and, with `model`, the fitted model curve and its terms' asymptotes. The y axis and the
/// default title name the curves' deviation.
///
/// # Errors
/// [`ReportError::Plot`] for no positive points, curves whose units cannot share an axis, a model
/// over a non-Allan deviation, or a drawing failure.
pub fn allan_svg(
    series: &[AllanSeries<'_>],
    model: Option<&Coefficients>,
    opts: &AllanPlotOptions,
) -> Result<String, ReportError> {
    draw(series, &[], model, opts)
}

/// What [`allan_rows_svg`] draws over one curve besides its points and CI bars.
#[derive(Debug, Clone, Copy, Default)]
pub struct RowMarks<'a> {
    /// The row's own IEEE fit, drawn dotted in the curve's colour.
    pub fit: Option<&'a Coefficients>,
    /// The slope-line B read-off point: (tau s, deviation deg/h), i.e. (b_tau_s, B × 0.6643),
    /// drawn as an open square.
    pub b_read: Option<(f64, f64)>,
}

/// The Allan deviation of every row of an evaluation on one log-log chart (the paper's Table 1
/// as a picture): each curve with its CI bars, its own fitted IEEE model (dotted) and its
/// slope-line B read-off point (open square). `marks[i]` belongs to `series[i]` (missing
/// entries draw nothing extra).
///
/// # Errors
/// As [`allan_svg`].
pub fn allan_rows_svg(
    series: &[AllanSeries<'_>],
    marks: &[RowMarks<'_>],
    opts: &AllanPlotOptions,
) -> Result<String, ReportError> {
    draw(series, marks, None, opts)
}

/// The chart every Allan plot draws on: log τ against log deviation.
type LogChart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<LogCoord<f64>, LogCoord<f64>>>;

fn draw(
    series: &[AllanSeries<'_>],
    marks: &[RowMarks<'_>],
    model: Option<&Coefficients>,
    opts: &AllanPlotOptions,
) -> Result<String, ReportError> {
    let axis = axis_text(series, model.is_some());
    let title = match (&axis, opts.title.is_empty()) {
        (Ok((_, name)), true) => name.clone(),
        (Err(_), true) => "Allan plot".to_string(),
        (_, false) => opts.title.clone(),
    };
    let err = |e: String| ReportError::Plot {
        what: title.clone(),
        reason: e,
    };
    let (y_label, _) = axis.map_err(err)?;
    let Some((tmin, tmax, dmin, dmax)) = plot_range(series) else {
        return Err(err("no positive points to plot".into()));
    };
    let (x0, x1) = (tmin / 1.5, tmax * 1.5);
    let (y0, y1) = (dmin / 2.0, dmax * 2.0);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (opts.width, opts.height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&title, ("sans-serif", title_px(&title, opts.width, 28)))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_labels(12)
            .y_labels(10)
            .max_light_lines(4)
            .x_desc(if marks.is_empty() {
                "tau (s)"
            } else {
                "tau (s)   [dotted: each row's IEEE fit; open square: slope-line B read-off]"
            })
            .y_desc(y_label.as_str())
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| format!("{v:.1e}"))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (k, s) in series.iter().enumerate() {
            let m = marks.get(k).copied().unwrap_or_default();
            draw_row(&mut chart, k, s, m, (tmin, tmax), (y0, y1)).map_err(err)?;
        }
        if let Some(c) = model {
            draw_model(&mut chart, c, (x0, x1), (y0, y1), opts.show_terms).map_err(err)?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerLeft)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

/// The τ range and the deviation range (CIs included, in deg/h) of the positive points, `tmax`
/// widened to a decade when there is one τ; `None` when nothing is positive.
fn plot_range(series: &[AllanSeries<'_>]) -> Option<(f64, f64, f64, f64)> {
    let mut tmin = f64::INFINITY;
    let mut tmax = 0.0f64;
    let mut dmin = f64::INFINITY;
    let mut dmax = 0.0f64;
    for s in series {
        let u = s.unit.dph_per_unit();
        for p in &s.curve.points {
            if p.dev > 0.0 {
                tmin = tmin.min(p.tau_s);
                tmax = tmax.max(p.tau_s);
                dmin = dmin.min(p.ci_low.max(p.dev * 1e-3) * u);
                dmax = dmax.max(p.ci_high * u);
            }
        }
    }
    if !(tmin.is_finite() && tmax > 0.0 && dmin.is_finite() && dmax > 0.0) {
        return None;
    }
    if tmax <= tmin {
        tmax = tmin * 10.0;
    }
    Some((tmin, tmax, dmin, dmax))
}

/// One row: its curve (dashed from the sixth row on) with points, its IEEE fit dotted over
/// `taus`, its B read-off square and its CI bars.
fn draw_row(
    chart: &mut LogChart<'_, '_>,
    k: usize,
    s: &AllanSeries<'_>,
    m: RowMarks<'_>,
    taus: (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<(), String> {
    let color = PALETTE[k % PALETTE.len()];
    let u = s.unit.dph_per_unit();
    let pts: Vec<(f64, f64)> = s
        .curve
        .points
        .iter()
        .filter(|p| p.dev > 0.0)
        .map(|p| (p.tau_s, p.dev * u))
        .collect();
    let dashed = k >= 5;
    let anno = if dashed {
        chart
            .draw_series(DashedLineSeries::new(
                pts.iter().copied(),
                8,
                4,
                color.stroke_width(2),
            ))
            .map_err(text_of)?
    } else {
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(text_of)?
    };
    anno.label(s.label).legend(move |(x, y)| {
        if dashed {
            PathElement::new(vec![(x, y), (x + 8, y)], color.stroke_width(2))
        } else {
            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
        }
    });
    chart
        .draw_series(
            pts.iter()
                .map(|&(t, d)| Circle::new((t, d), 3, color.filled())),
        )
        .map_err(text_of)?;
    if let Some(c) = m.fit {
        let (a, b) = taus;
        let fit: Vec<(f64, f64)> = (0..=120)
            .map(|i| a * (b / a).powf(i as f64 / 120.0))
            .map(|t| (t, c.model_dev_deg_h(t)))
            .filter(|&(_, d)| d >= y0 && d <= y1 && d.is_finite())
            .collect();
        if fit.len() >= 2 {
            chart
                .draw_series(DashedLineSeries::new(fit, 2, 4, color.stroke_width(1)))
                .map_err(text_of)?;
        }
    }
    if let Some((t, d)) = m.b_read.filter(|&(t, d)| t > 0.0 && d > 0.0) {
        let d = d.clamp(y0, y1);
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((t, d))
                    + Rectangle::new([(-7, -7), (7, 7)], color.stroke_width(2)),
            ))
            .map_err(text_of)?;
    }
    // CI bars: vertical segment with short caps.
    for p in s.curve.points.iter().filter(|p| p.dev > 0.0) {
        let (lo, hi) = (p.ci_low.max(y0 / u) * u, p.ci_high * u);
        let w = 1.06;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(p.tau_s, lo), (p.tau_s, hi)],
                color.stroke_width(1),
            )))
            .map_err(text_of)?;
        for y in [lo, hi] {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(p.tau_s / w, y), (p.tau_s * w, y)],
                    color.stroke_width(1),
                )))
                .map_err(text_of)?;
        }
    }
    Ok(())
}

/// The fitted model's curve over the plot's τ range (and each term's with `show_terms`).
fn draw_model(
    chart: &mut LogChart<'_, '_>,
    c: &Coefficients,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    show_terms: bool,
) -> Result<(), String> {
    let grid: Vec<f64> = (0..=200)
        .map(|i| x0 * (x1 / x0).powf(i as f64 / 200.0))
        .collect();
    let fit: Vec<(f64, f64)> = grid
        .iter()
        .map(|&t| (t, c.model_dev_deg_h(t)))
        .filter(|&(_, d)| d > 0.0 && d.is_finite())
        .collect();
    chart
        .draw_series(LineSeries::new(fit, BLACK.stroke_width(2)))
        .map_err(text_of)?
        .label(format!(
            "IEEE fit: N={:.3e} deg/rt h, B={:.3e} deg/h, K={:.3e} deg/h^1.5",
            c.n_deg_rt_h, c.b_deg_h, c.k_deg_h_rt_h
        ))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    if show_terms {
        for j in 0..5 {
            let line: Vec<(f64, f64)> = grid
                .iter()
                .map(|&t| (t, c.term_vars(t)[j].sqrt()))
                .filter(|&(_, d)| d >= y0 && d <= y1)
                .collect();
            if line.len() < 2 {
                continue;
            }
            let color = TERM_COLORS[j];
            chart
                .draw_series(DashedLineSeries::new(line, 6, 4, color.stroke_width(1)))
                .map_err(text_of)?
                .label(format!("{} term", TERM_NAMES[j]))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1))
                });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_title_gets_a_smaller_font_and_a_short_one_keeps_28_px() {
        assert_eq!(
            title_px("Overlapping Allan deviation: in_sample on train", 900, 28),
            28
        );
        let long =
            "Overlapping Allan deviation: chronological on rov[0.6..]@y (trained on rov[..0.6]@y)";
        let px = title_px(long, 900, 28);
        assert!((14..28).contains(&px), "{px}");
        assert!(long.chars().count() as f64 * 0.42 * f64::from(px) <= 868.0);
        assert_eq!(title_px(&"x".repeat(500), 900, 28), 14);
    }
    use driftfuse_allan::{analyze, fit_ieee, synth, AllanOptions, DataKind, FitOptions};

    #[test]
    fn plot_has_points_bars_model_and_terms() {
        let spec = synth::NoiseSpec {
            n_deg_rt_h: 0.002,
            b_deg_h: 0.01,
            ..Default::default()
        };
        let y = synth::rate_dph(&spec, 10.0, 1 << 16, 3);
        let curve = analyze(&y, DataKind::Rate, 10.0, &AllanOptions::default()).unwrap();
        let fit = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
        let series = [AllanSeries {
            label: "raw",
            curve: &curve,
            unit: RateUnit::DEG_PER_H,
        }];
        let svg = allan_svg(&series, Some(&fit), &AllanPlotOptions::default()).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
        assert!(svg.contains("tau (s)") && svg.contains("IEEE fit"));
        assert!(svg.contains("N term"));
        assert!(svg.matches("<circle").count() >= curve.points.len());
        let again = allan_svg(&series, Some(&fit), &AllanPlotOptions::default()).unwrap();
        assert_eq!(svg, again, "same inputs, same bytes");
    }

    fn curve_of(deviation: driftfuse_allan::Deviation) -> AllanCurve {
        let spec = synth::NoiseSpec {
            n_deg_rt_h: 0.002,
            ..Default::default()
        };
        let y = synth::rate_dph(&spec, 10.0, 1 << 12, 5);
        let opts = AllanOptions {
            deviation,
            ..AllanOptions::default()
        };
        analyze(&y, DataKind::Rate, 10.0, &opts).unwrap()
    }

    fn svg_of(curves: &[&AllanCurve], opts: &AllanPlotOptions) -> Result<String, ReportError> {
        let series: Vec<AllanSeries> = curves
            .iter()
            .map(|c| AllanSeries {
                label: c.deviation.name(),
                curve: c,
                unit: RateUnit::DEG_PER_H,
            })
            .collect();
        allan_svg(&series, None, opts)
    }

    #[test]
    fn axis_and_title_name_the_deviation_and_its_unit() {
        let d = AllanPlotOptions::default();
        for (dev, label) in [
            (Deviation::Oadev, "Overlapping Allan deviation (deg/h)"),
            (Deviation::Mdev, "Modified Allan deviation (deg/h)"),
            (Deviation::Hdev, "Hadamard deviation (deg/h)"),
            (Deviation::Tdev, "Time deviation (deg/h * s = arcsec)"),
        ] {
            let svg = svg_of(&[&curve_of(dev)], &d).unwrap();
            assert!(svg.contains(label), "{label}");
            // The caption is the first text element, one line on its own.
            let caption = svg.split("<text").nth(1).and_then(|t| t.lines().nth(1));
            assert_eq!(caption, label.split(" (").next(), "title of {label}");
            // The old fixed label, wrong for all of these, is gone.
            let old = svg.contains("\nAllan deviation (deg/h)\n");
            assert!(!old, "{label}");
        }
        // A given title wins; mixed rate deviations get a generic label.
        let custom = AllanPlotOptions {
            title: "run 7".into(),
            ..AllanPlotOptions::default()
        };
        let (o, m) = (curve_of(Deviation::Oadev), curve_of(Deviation::Mdev));
        let svg = svg_of(&[&o, &m], &custom).unwrap();
        assert!(svg.contains("\nrun 7\n") && svg.contains("\nDeviation (deg/h)\n"));
    }

    #[test]
    fn incompatible_units_and_models_are_errors() {
        let (o, t) = (curve_of(Deviation::Oadev), curve_of(Deviation::Tdev));
        let e = svg_of(&[&o, &t], &AllanPlotOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot share one y axis"), "{e}");
        let fit = fit_ieee(&o, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
        let series = [AllanSeries {
            label: "tdev",
            curve: &t,
            unit: RateUnit::DEG_PER_H,
        }];
        let e = allan_svg(&series, Some(&fit), &AllanPlotOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("Allan-deviation model") && e.contains("tdev"),
            "{e}"
        );
    }

    #[test]
    fn empty_curve_is_an_error() {
        let mut curve = analyze(
            &[1.0, 2.0, 3.0, 4.0, 5.0, 1.0, 2.0, 0.0, 9.0],
            DataKind::Rate,
            1.0,
            &AllanOptions::default(),
        )
        .unwrap();
        curve.points.clear();
        let series = [AllanSeries {
            label: "x",
            curve: &curve,
            unit: RateUnit::DEG_PER_H,
        }];
        assert!(allan_svg(&series, None, &AllanPlotOptions::default()).is_err());
    }
}
