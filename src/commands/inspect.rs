//! `driftfuse inspect` (placeholder until its issue lands).

/// Flags of `driftfuse inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`driftfuse inspect` is not built yet")
}
