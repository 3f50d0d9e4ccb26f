//! `driftfuse sim` (placeholder until its issue lands).

/// Flags of `driftfuse sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`driftfuse sim` is not built yet")
}
