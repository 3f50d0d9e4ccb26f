//! The Allan deviation plot.

use crate::ReportError;
use driftfuse_allan::{AllanCurve, Coefficients, RateUnit};
use plotters::prelude::*;

/// One curve on the plot.
#[derive(Debug, Clone, Copy)]
pub struct AllanSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// The curve.
    pub curve: &'a AllanCurve,
    /// Unit of the curve's deviations (the plot is drawn in deg/h).
    pub unit: RateUnit,
}

/// Plot options.
#[derive(Debug, Clone)]
pub struct AllanPlotOptions {
    /// Title.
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
            title: "Allan deviation".into(),
            width: 900,
            height: 640,
            show_terms: true,
        }
    }
}

const PALETTE: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];
const TERM_NAMES: [&str; 5] = ["Q", "N", "B", "K", "R"];
const TERM_COLORS: [RGBColor; 5] = [
    RGBColor(140, 86, 75),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(227, 119, 194),
];

/// Renders the Allan plot as SVG text: each series' points with CI bars (deg/h), and, with
/// `model`, the fitted model curve and its terms' asymptotes.
pub fn allan_svg(
    series: &[AllanSeries<'_>],
    model: Option<&Coefficients>,
    opts: &AllanPlotOptions,
) -> Result<String, ReportError> {
    let err = |e: String| ReportError::Plot {
        what: opts.title.clone(),
        reason: e,
    };
    let mut tmin = f64::INFINITY;
    let mut tmax = 0.0f64;
    let mut dmin = f64::INFINITY;
    let mut dmax = 0.0f64;
    for s in series {
        let u = s.unit.to_deg_per_h();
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
        return Err(err("no positive points to plot".into()));
    }
    if tmax <= tmin {
        tmax = tmin * 10.0;
    }
    let (x0, x1) = (tmin / 1.5, tmax * 1.5);
    let (y0, y1) = (dmin / 2.0, dmax * 2.0);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (opts.width, opts.height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&opts.title, ("sans-serif", 28))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_labels(12)
            .y_labels(12)
            .x_desc("tau (s)")
            .y_desc("Allan deviation (deg/h)")
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(|e| err(e.to_string()))?;

        for (k, s) in series.iter().enumerate() {
            let color = PALETTE[k % PALETTE.len()];
            let u = s.unit.to_deg_per_h();
            let pts: Vec<(f64, f64)> = s
                .curve
                .points
                .iter()
                .filter(|p| p.dev > 0.0)
                .map(|p| (p.tau_s, p.dev * u))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(
                    pts.iter()
                        .map(|&(t, d)| Circle::new((t, d), 3, color.filled())),
                )
                .map_err(|e| err(e.to_string()))?;
            // CI bars: vertical segment with short caps.
            for p in s.curve.points.iter().filter(|p| p.dev > 0.0) {
                let (lo, hi) = (p.ci_low.max(y0 / u) * u, p.ci_high * u);
                let w = 1.06;
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(p.tau_s, lo), (p.tau_s, hi)],
                        color.stroke_width(1),
                    )))
                    .map_err(|e| err(e.to_string()))?;
                for y in [lo, hi] {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(p.tau_s / w, y), (p.tau_s * w, y)],
                            color.stroke_width(1),
                        )))
                        .map_err(|e| err(e.to_string()))?;
                }
            }
        }

        if let Some(c) = model {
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
                .map_err(|e| err(e.to_string()))?
                .label(format!(
                    "IEEE fit: N={:.3e} deg/rt h, B={:.3e} deg/h, K={:.3e} deg/h^1.5",
                    c.n_deg_rt_h, c.b_deg_h, c.k_deg_h_rt_h
                ))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
            if opts.show_terms {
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
                        .map_err(|e| err(e.to_string()))?
                        .label(format!("{} term", TERM_NAMES[j]))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1))
                        });
                }
            }
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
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
        let fit = fit_ieee(&curve, RateUnit::DegPerH, &FitOptions::default()).unwrap();
        let series = [AllanSeries {
            label: "raw",
            curve: &curve,
            unit: RateUnit::DegPerH,
        }];
        let svg = allan_svg(&series, Some(&fit), &AllanPlotOptions::default()).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
        assert!(svg.contains("tau (s)") && svg.contains("IEEE fit"));
        assert!(svg.contains("N term"));
        assert!(svg.matches("<circle").count() >= curve.points.len());
        let again = allan_svg(&series, Some(&fit), &AllanPlotOptions::default()).unwrap();
        assert_eq!(svg, again, "same inputs, same bytes");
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
            unit: RateUnit::DegPerH,
        }];
        assert!(allan_svg(&series, None, &AllanPlotOptions::default()).is_err());
    }
}
