//! driftfuse-export: a fitted model as one dependency-free source file for the navigation
//! computer.
//!
//! [`RunModels::load`] reads a run's `model.json` (checking its format and version, and each
//! artifact's), [`RunModels::select`] picks one model (the only training set and the only fusion
//! by default), and [`export`] writes it as C99 or Rust source that evaluates the model from its
//! raw features: a polynomial's terms and coefficients; an SVR's standardization, support
//! vectors, dual coefficients, γ and intercept; a fusion as the weighted sum of its members or
//! its stacker over them (members nest). Optionally (the default) the file also holds the
//! feature derivation as a streaming state machine: the firmware feeds one grid bin of raw
//! signal values per period and gets the features (or "undefined" during warm-up and holes).
//!
//! ```no_run
//! use driftfuse_export::{export, ExportOptions, Lang, RunModels};
//! let run = RunModels::load("runs/paper/model.json".as_ref())?;
//! let model = run.select(None, None)?; // the only training set, the only fusion
//! let out = export(&run, &model, &ExportOptions { lang: Lang::C, ..Default::default() })?;
//! driftfuse_export::write_atomic("fused.c".as_ref(), out.source.as_bytes())?;
//! # Ok::<(), driftfuse_export::ExportError>(())
//! ```
//!
//! # Exactness
//! Every number is printed so that it round-trips (C: hexadecimal float literals; Rust: the
//! shortest decimal that parses back to the same bits), and every sum and product keeps the order
//! driftfuse's own code uses (`poly_ls`' folded products and iterator sum, the SVR's in-order
//! kernel sum, ndarray's 8-way unrolled `dot` for fusion weights, the features crate's sliding
//! slope sums with their periodic recompute). Compiled without FMA contraction the output agrees
//! with `FittedModel::predict` and `driftfuse_features::derive` bit for bit, on any C library:
//! the kernel's exponential is written out (`driftfuse_models::kexp`, the one driftfuse itself
//! computes), so no libm function is called; the tests check that.
//!
//! # Limits of the state machine
//! Causal slopes only (a centred window needs future bins), integer powers only (no libm
//! function), windows and lags whole multiples of the grid period, windows of at most
//! [`lower::MAX_WINDOW_BINS`] bins. The caller's binning applies the run's gap policy (coverage,
//! hold across short gaps) and passes NaN for a dropped bin; [`ExportOptions::model_only`] skips
//! the state machine when a feature cannot be streamed.
#![deny(missing_docs)]

mod driver;
mod emit_c;
mod emit_rust;
mod error;
mod kexp;
mod lower;
mod num;

use std::path::Path;

/// The run's model file is read through driftfuse-runfile, its one definition.
pub use driftfuse_runfile::{
    DatasetInput, DeriveInfo, Entry, GridInfo, GyroInput, Inputs, RunFileError, RunModels,
    Selected, SignalInput, RUN_MODELS_FORMAT, RUN_MODELS_FORMAT_VERSION,
};
// The one list of what this crate offers: its modules are private, so each item has one path.
pub use driver::{c_driver, rust_driver};
pub use error::ExportError;
pub use lower::{
    lower_features, lower_model, Body, Combine, FeatureDag, Func, Member, ModelIr, Ops, Term,
    MAX_WINDOW_BINS,
};

/// Output language.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Lang {
    /// C99, `<math.h>` (`exp` only) and `<stdint.h>`.
    #[default]
    C,
    /// Rust, `core` only, as one module file.
    Rust,
}

impl Lang {
    /// `C` or `Rust`.
    pub fn name(self) -> &'static str {
        match self {
            Lang::C => "C",
            Lang::Rust => "Rust",
        }
    }
}

/// Which of the run's grids the state machine runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Grid {
    /// The evaluation grid (where the run applied its models), the default.
    #[default]
    Evaluation,
    /// The fit grid (training rows).
    Fit,
}

/// What to export.
#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// Output language.
    pub lang: Lang,
    /// Grid of the feature state machine.
    pub grid: Grid,
    /// Only the model evaluation, without the feature state machine.
    pub model_only: bool,
}

/// An exported source file and what it costs.
#[derive(Debug, Clone)]
pub struct Exported {
    /// The source text.
    pub source: String,
    /// C identifier part derived from the row name (`driftfuse_predict_<ident>`).
    pub ident: String,
    /// The model as lowered (functions, for cost figures).
    pub ir: ModelIr,
    /// The feature derivation, unless `model_only`.
    pub features: Option<FeatureDag>,
    /// Operations of one prediction.
    pub predict_ops: Ops,
    /// Cost formula of the model.
    pub formula: String,
}

impl Exported {
    /// Lines of the source.
    pub fn lines(&self) -> usize {
        self.source.lines().count()
    }
}

/// The comment block every output starts with.
pub(crate) struct Header {
    pub ident: String,
    pub sha256: String,
    pub lines: Vec<String>,
}

/// `row` as an identifier part: ASCII alphanumerics and `_`, not starting with a digit.
pub fn ident(row: &str) -> String {
    let mut s: String = row
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, 'm');
    }
    s
}

/// Exports `model` (picked from `run`) as source text.
///
/// # Errors
/// [`ExportError::NonFinite`] for a model holding NaN or infinity, [`ExportError::Feature`] for a
/// feature the state machine cannot derive (unless `model_only`).
pub fn export(
    run: &RunModels,
    model: &Selected,
    opts: &ExportOptions,
) -> Result<Exported, ExportError> {
    let ir = lower::lower_model(&model.row, &model.model)?;
    let period = match opts.grid {
        Grid::Evaluation => run.grid.evaluation,
        Grid::Fit => run.grid.fit,
    };
    let dag = if opts.model_only {
        None
    } else {
        Some(lower::lower_features(
            model.model.feature_names(),
            &run.define,
            run.derive.slope,
            run.derive.min_window_fraction,
            period,
        )?)
    };
    let id = ident(&model.row);
    let last = ir.funcs.len() - 1;
    let predict_ops = ir.ops_of(last);
    let formula = ir.formula_of(last);
    let header = header(run, model, opts, &id, &ir, dag.as_ref(), predict_ops);
    let source = match opts.lang {
        Lang::C => emit_c::emit(&header, &ir, dag.as_ref()),
        Lang::Rust => emit_rust::emit(&header, &ir, dag.as_ref()),
    };
    Ok(Exported {
        source,
        ident: id,
        ir,
        features: dag,
        predict_ops,
        formula,
    })
}

fn header(
    run: &RunModels,
    model: &Selected,
    opts: &ExportOptions,
    id: &str,
    ir: &ModelIr,
    dag: Option<&FeatureDag>,
    ops: Ops,
) -> Header {
    let mut l = Vec::new();
    l.push(format!(
        "driftfuse export: model `{}` of pipeline `{}`, training set `{}` (role {}).",
        model.row, run.pipeline, model.training_set, model.role
    ));
    l.push(ir.entry().summary.clone());
    l.push(String::new());
    l.push(
        "Output: the predicted gyro bias in deg/h; compensated rate = measured rate - prediction."
            .into(),
    );
    l.push(format!(
        "Model sha256 (compact JSON of the artifact): {}",
        model.sha256
    ));
    l.push(format!(
        "Exported by driftfuse {}; artifact format driftfuse-model v{} written by driftfuse-models {}; run file {} v{}.",
        env!("CARGO_PKG_VERSION"),
        model.artifact_format_version,
        model.artifact_crate_version,
        RUN_MODELS_FORMAT,
        RUN_MODELS_FORMAT_VERSION
    ));
    l.push(String::new());
    l.push(format!(
        "Features, x[] in this order ({} in all; signals in their logged units, d/dt per second):",
        ir.entry().inputs.len()
    ));
    for (j, f) in ir.entry().inputs.iter().enumerate() {
        l.push(format!("  x[{j}]  {f}"));
    }
    if !run.define.is_empty() {
        let defs: Vec<String> = run
            .define
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        l.push(format!("Defined names: {}", defs.join("; ")));
    }
    l.push(String::new());
    l.push(format!(
        "Cost per prediction: {ops} ({} operations).",
        ops.total()
    ));
    for (i, f) in ir.funcs.iter().enumerate() {
        l.push(format!("  {}: {}", f.path, ir.formula_of(i)));
    }
    derivation_lines(&mut l, run, opts, id, dag);
    l.push(String::new());
    match opts.lang {
        Lang::C => l.push("Build: C99; no libm function is called (the kernel's exp is written out). Results match driftfuse bit for bit on any C library when compiled without FMA contraction (GCC -std=c99 does not contract; in GNU modes pass -ffp-contract=off).".into()),
        Lang::Rust => l.push("Use: `#[path = \"this_file.rs\"] mod model;`, then model::predict(&x). No crates, no allocation, no libm call.".into()),
    }
    Header {
        ident: id.to_string(),
        sha256: model.sha256.clone(),
        lines: l,
    }
}

/// The header's feature-derivation section: what to call per grid bin, the signals in order,
/// the gap policy to apply first; or that it was not exported.
fn derivation_lines(
    l: &mut Vec<String>,
    run: &RunModels,
    opts: &ExportOptions,
    id: &str,
    dag: Option<&FeatureDag>,
) {
    match dag {
        Some(d) => {
            let (update, step) = match opts.lang {
                Lang::C => (
                    format!("driftfuse_{id}_update"),
                    format!("driftfuse_{id}_step"),
                ),
                Lang::Rust => ("FeatureState::update".into(), "FeatureState::step".into()),
            };
            l.push(String::new());
            l.push(format!(
                "Feature derivation ({update}, or {step} for the bias): call once per {} grid bin ({} grid of the run) with each signal's bin value, in this order:",
                d.period,
                match opts.grid {
                    Grid::Evaluation => "evaluation",
                    Grid::Fit => "fit",
                }
            ));
            for (j, s) in d.signals.iter().enumerate() {
                l.push(format!("  s[{j}]  {s}"));
            }
            l.push(format!(
                "A bin's value is the mean of the signal's samples in [t, t + {}). Apply the run's gap policy before calling (drop a bin covered less than {} by any signal, gyro included; fill = {} for at most {}) and pass NaN in any slot for a dropped bin: it is then a hole for every feature, as on driftfuse's grid. Bins before the first present one are skipped.",
                d.period,
                run.grid.coverage_min_fraction,
                run.grid.fill,
                run.grid.max_gap
            ));
            if run.grid.fill != "hold" {
                l.push(format!(
                    "Note: the run filled gaps with `{}`, which reads the next bin; firmware can only hold (causal).",
                    run.grid.fill
                ));
            }
            l.push(format!(
                "Slopes: causal, defined with at least {} of a window's bins present (min 2). Per bin: about {} ({} doubles of state).",
                run.derive.min_window_fraction,
                d.ops_per_bin(),
                d.state_doubles()
            ));
        }
        None => {
            l.push(String::new());
            l.push("Feature derivation: not exported (--model-only); compute the features as driftfuse derives them.".into());
        }
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, synced, then
/// renamed over `path`.
///
/// # Errors
/// [`ExportError::Io`] naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    driftfuse_core::atomic::write(path, bytes).map_err(|source| ExportError::Io {
        what: "writing",
        path: path.to_path_buf(),
        hint: "; check that the folder exists and is writable",
        source,
    })
}
