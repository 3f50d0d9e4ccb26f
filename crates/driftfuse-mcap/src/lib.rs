//! MCAP ingest for driftfuse (stage 1): read MCAP logs into per-signal tables.
//!
//! Placeholder: the ingest issue fills this crate in.
#![deny(missing_docs)]

pub mod write;
