//! The crate's error type.

use polars::prelude::PolarsError;

/// Everything that can go wrong in resampling and feature derivation. Each variant names the signal,
/// feature, key or input it concerns and, where there is one, what to do about it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FeatureError {
    /// A duration string could not be parsed.
    #[error("invalid duration \"{input}\": {reason}")]
    InvalidDuration {
        /// The string as given.
        input: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A resampling or derivation setting is out of range.
    #[error("invalid setting `{key}`: {reason}")]
    InvalidSpec {
        /// The setting's key, as written in the TOML.
        key: &'static str,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// A signal the spec needs was not among the inputs.
    #[error("signal `{name}` not found{}; available signals: {}", suggest(.suggestion), .available.join(", "))]
    MissingSignal {
        /// The name asked for.
        name: String,
        /// The closest available name, if any is close.
        suggestion: Option<String>,
        /// All names that were given.
        available: Vec<String>,
    },
    /// The same signal name was given twice.
    #[error("signal `{name}` was given more than once; give each signal once")]
    DuplicateSignal {
        /// The repeated name.
        name: String,
    },
    /// A signal frame lacks a column or has it with the wrong type.
    #[error("signal `{signal}`: column `{column}` {problem}")]
    BadColumn {
        /// The signal.
        signal: String,
        /// The column (`t_ns` or `value`).
        column: &'static str,
        /// What is wrong (missing, wrong dtype, nulls).
        problem: String,
    },
    /// A signal has no rows.
    #[error("signal `{signal}` has no samples")]
    EmptySignal {
        /// The signal.
        signal: String,
    },
    /// A signal's timestamps go backwards.
    #[error("signal `{signal}` is not sorted by time: row {row} (t_ns = {t_ns}) is earlier than the row before; sort it by t_ns first")]
    NotSorted {
        /// The signal.
        signal: String,
        /// The first offending row.
        row: usize,
        /// Its timestamp.
        t_ns: i64,
    },
    /// A signal holds NaN or an infinity.
    #[error("signal `{signal}` has a non-finite value ({value}) at row {row} (t_ns = {t_ns}); drop or repair it before resampling")]
    NonFinite {
        /// The signal.
        signal: String,
        /// The row.
        row: usize,
        /// Its timestamp.
        t_ns: i64,
        /// The value.
        value: f64,
    },
    /// A feature expression could not be parsed, or names something that does not exist.
    #[error("feature `{expr}`, column {column}: {message}{}\n  {expr}\n  {caret}^", hint_text(.hint))]
    Expression {
        /// The expression as written.
        expr: String,
        /// 1-based column (in characters) where the problem starts.
        column: usize,
        /// Spaces to put the caret under the column in the rendered message.
        caret: String,
        /// What is wrong.
        message: String,
        /// A suggestion (closest name, the right syntax).
        hint: Option<String>,
    },
    /// Two features have the same name, or a feature name clashes with a reserved column.
    #[error("feature name `{name}` {problem}")]
    FeatureName {
        /// The name.
        name: String,
        /// The clash.
        problem: String,
    },
    /// A window or lag is not a whole number of grid periods.
    #[error("feature `{feature}`: {what} {span} is not a whole multiple (>= {min_periods}) of the grid period {period}; pick a multiple of the period")]
    NotGridMultiple {
        /// The feature expression.
        feature: String,
        /// "window" or "lag".
        what: &'static str,
        /// The span as written.
        span: String,
        /// The grid period.
        period: String,
        /// The smallest allowed number of periods.
        min_periods: i64,
    },
    /// A feature name asked of a table is not one of its columns.
    #[error("feature `{name}` is not in the feature table{}; columns: {}", suggest(.suggestion), .available.join(", "))]
    UnknownFeature {
        /// The name asked for.
        name: String,
        /// The closest column name.
        suggestion: Option<String>,
        /// The table's feature columns.
        available: Vec<String>,
    },
    /// The gap policy or feature warm-up left no rows.
    #[error("no rows left: {reason}")]
    NoRows {
        /// Which rule removed the last rows, with the counts.
        reason: String,
    },
    /// polars failed on an operation this crate asked of it.
    #[error("polars failed while {context}: {source}")]
    Polars {
        /// What was being done.
        context: String,
        /// polars' error.
        #[source]
        source: PolarsError,
    },
}

fn suggest(s: &Option<String>) -> String {
    s.as_ref()
        .map(|s| format!(" (did you mean `{s}`?)"))
        .unwrap_or_default()
}

fn hint_text(s: &Option<String>) -> String {
    s.as_ref().map(|s| format!("; {s}")).unwrap_or_default()
}

impl FeatureError {
    pub(crate) fn polars(context: impl Into<String>) -> impl FnOnce(PolarsError) -> Self {
        let context = context.into();
        move |source| Self::Polars { context, source }
    }
}

/// The closest of `candidates` to `name` by Jaro-Winkler similarity, if reasonably close.
pub(crate) fn closest<'a>(
    name: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    candidates
        .into_iter()
        .map(|c| (strsim::jaro_winkler(name, c), c))
        .filter(|(score, _)| *score >= 0.7)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c.to_string())
}
