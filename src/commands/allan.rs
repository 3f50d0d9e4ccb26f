//! `driftfuse allan` (placeholder until its issue lands).

/// Flags of `driftfuse allan`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`driftfuse allan` is not built yet")
}
