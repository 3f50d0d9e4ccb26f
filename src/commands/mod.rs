//! One module per subcommand: flags (clap `Args`) and a `run` that calls a library crate.

pub mod allan;
pub mod inspect;
pub mod sim;
