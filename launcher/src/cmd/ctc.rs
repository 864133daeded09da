//! `xneck simulate ctc`: closed-loop computed-torque simulation (filled by the controller issue).

use clap::Args;

/// Options of `xneck simulate ctc`.
#[derive(Debug, Args)]
pub struct CtcArgs {}

/// Runs the closed-loop simulation.
pub fn run(_args: CtcArgs) -> anyhow::Result<()> {
    anyhow::bail!("`xneck simulate ctc` is not available yet (controller issue)")
}
