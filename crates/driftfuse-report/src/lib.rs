//! driftfuse-report: turns analysis results into files people read.
//!
//! It writes the run report ([`RunReport`]: `report.json`'s types, [`render_markdown`] for
//! `report.md`, a Table 1 per protocol) and draws the Allan plot ([`allan_svg`]): log-log deviation against tau with the
//! confidence bars of every point, the fitted IEEE model and each fitted term's asymptote
//! (Q: slope -1, N: -1/2, B: flat, K: +1/2, R: +1). Several curves can share one plot (raw
//! and compensated rate, say), so later report stages reuse it. The y axis and the default title
//! name the curves' deviation and its unit (`Modified Allan deviation (deg/h)`; TDEV, a phase
//! deviation, in deg/h · s); curves whose units differ, or the IEEE model (an Allan-variance
//! model) over a non-Allan deviation, are an error rather than a misleading plot.
//!
//! Key decisions:
//! * SVG only, through plotters' SVG backend without its font stack: no system fonts, no
//!   bitmap codecs, builds on a bare machine. Text is emitted as SVG `<text>`; the viewer
//!   renders it.
//! * Every file is written through [`write_atomic`] (temp file in the target directory, then
//!   rename), so a crash never leaves a half-written report.
//! * Plot functions return the SVG as a `String`; writing is separate, so tests and other
//!   stages (report.md embedding, CSV next to it) compose freely.
//!
//! # Example
//!
//! Two rows' readings ranked with ties, and an Allan plot of a rate series written atomically:
//!
//! ```
//! use driftfuse_allan::{analyze, fit_ieee, AllanOptions, DataKind, FitOptions, RateUnit};
//! use driftfuse_report::{allan_svg, tie_ranks, write_atomic, AllanPlotOptions, AllanSeries};
//!
//! // B intervals of three rows: the first two overlap (a tie), the third is better than both.
//! let ranks = tie_ranks(&[Some([0.010, 0.013]), Some([0.012, 0.015]), Some([0.004, 0.006])]);
//! assert_eq!(ranks, vec![Some(2), Some(2), Some(1)]);
//!
//! let noise = driftfuse_allan::synth::NoiseSpec { n_deg_rt_h: 0.005, ..Default::default() };
//! let rate_dph = driftfuse_allan::synth::rate_dph(&noise, 10.0, 36_000, 1);
//! let curve = analyze(&rate_dph, DataKind::Rate, 10.0, &AllanOptions::default()).unwrap();
//! let fit = fit_ieee(&curve, RateUnit::DEG_PER_H, &FitOptions::default()).unwrap();
//! let series = [AllanSeries { label: "raw", curve: &curve, unit: RateUnit::DEG_PER_H }];
//! let svg = allan_svg(&series, Some(&fit), &AllanPlotOptions::default()).unwrap();
//! assert!(svg.starts_with("<svg") && svg.contains("Allan deviation"));
//! let dir = tempfile::tempdir().unwrap();
//! write_atomic(&dir.path().join("allan.svg"), svg.as_bytes()).unwrap();
//! ```
#![deny(missing_docs)]

mod allan_plot;
mod compare;
mod figures;
mod html;
mod output;
mod run_report;

// The one list of what this crate offers: its modules are private, so each item has one path.
pub use allan_plot::{allan_rows_svg, allan_svg, AllanPlotOptions, AllanSeries, RowMarks};
pub use compare::{
    compare, compare_schema, render_compare_csv, render_compare_markdown, Cell, CompareReport,
    StrategySummary, COMPARE_FORMAT,
};
pub use figures::{
    bias_vs_signals_svg, compare_svg, timeseries_svg, Line, ModelPanel, ScatterFigure, TimeFigure,
};
pub use html::{render_compare_html, render_report_html, Figure};
pub use output::write_atomic;
pub use run_report::{
    render_markdown, report_schema, tie_ranks, AllanReadings, Evaluation, ModelSummary, Pooled,
    PooledRow, Row, RunReport, REPORT_FORMAT, REPORT_FORMAT_VERSION,
};

/// What went wrong while producing a report file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// The plot could not be drawn.
    #[error("plot `{what}`: {reason}")]
    Plot {
        /// Which plot.
        what: String,
        /// The drawing error.
        reason: String,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}; check that the directory exists and is writable")]
    Write {
        /// Target path.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}
