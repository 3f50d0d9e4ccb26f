//! driftfuse-core: the small vocabulary every driftfuse stage shares.
//!
//! * [`units`]: [`RateUnit`](units::RateUnit) and [`PulseEquivalent`](units::PulseEquivalent),
//!   the one spelling of an RLG's scale for the simulator, the pipeline, apply and the Allan
//!   command;
//! * [`duration`]: durations written as strings (`"90s"`, `"1.5h"`), exact to the nanosecond;
//! * [`rng`]: seeded generators whose streams this source alone fixes;
//! * [`atomic`]: output that appears whole or not at all;
//! * [`cache`]: what names and checks a cache entry: a file's stamp and a stable key hash;
//! * [`simmeta`]: the `driftfuse.sim` metadata record a simulated MCAP carries, one type for
//!   its writer and its three readers.
//!
//! # Key decision: one light crate
//! These pieces were written two or three times across the stages (xoshiro256++ in the
//! simulator and the Allan synthesiser, SplitMix64 in the models and the pipeline, duration
//! parsers in the simulator and the features, the atomic writer in mcap, report and export, two
//! `RateUnit` enums). They move here rather than into an existing stage because every stage
//! needs them and none should pull in another stage's heavy dependencies (polars, mcap, linfa)
//! to get them.
//!
//! ```
//! use driftfuse_core::{duration, units::PulseEquivalent};
//!
//! assert_eq!(duration::parse_ns("1.5s").unwrap(), 1_500_000_000);
//! assert_eq!(duration::format_ns(5_400_000_000_000), "90min");
//! let q = PulseEquivalent::from_arcsec(0.09).unwrap();
//! assert_eq!(q.deg(), 0.09 / 3600.0);
//! ```
#![deny(missing_docs)]

pub mod atomic;
pub mod cache;
pub mod duration;
pub mod rng;
pub mod simmeta;
pub mod units;
