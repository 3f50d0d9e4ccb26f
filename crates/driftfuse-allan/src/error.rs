//! The crate's error type.

/// What went wrong in an Allan analysis, with where and what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AllanError {
    /// The sample rate is not a positive finite number.
    #[error("sample rate {rate_hz} Hz is not a positive finite number; pass the rate the samples were taken at")]
    BadRate {
        /// The rejected rate.
        rate_hz: f64,
    },
    /// Too few samples for even the smallest averaging factor.
    #[error("{n} samples are too few for an Allan analysis (need at least {min}); record a longer series")]
    TooShort {
        /// Samples given (after removing gaps, for the longest segment).
        n: usize,
        /// Samples needed.
        min: usize,
    },
    /// A NaN or infinite sample where the gap policy forbids it.
    #[error("sample {index} is not finite ({value}); fill or cut the gap, or use the `split` gap policy")]
    NonFinite {
        /// Zero-based sample index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A tau request that selects no averaging factor.
    #[error("no usable averaging factor: {reason}")]
    NoTaus {
        /// Why every requested tau was dropped.
        reason: String,
    },
    /// The coefficient fit had nothing to fit.
    #[error("coefficient fit: {reason}")]
    Fit {
        /// Why the fit could not run.
        reason: String,
    },
    /// Curves that cannot be pooled ([`crate::pool_curves`]).
    #[error("cannot pool Allan curves: {reason}")]
    Pool {
        /// What differs between the curves, or what is missing.
        reason: String,
    },
    /// An input table that cannot be read as a series ([`crate::text`]).
    #[error("{source_name}: {message}")]
    Input {
        /// The file (or stream) name.
        source_name: String,
        /// What is wrong, where (line, column) and what to do.
        message: String,
    },
    /// An option value out of range.
    #[error("invalid option `{name}`: {reason}")]
    BadOption {
        /// Option name.
        name: &'static str,
        /// What is wrong with it and what is allowed.
        reason: String,
    },
}

/// Shorthand result type.
pub type Result<T> = std::result::Result<T, AllanError>;
