//! `xneck shaper ...` subcommands (filled by the shaper issue).

use clap::Subcommand;

/// Trajectory-shaping analyses.
#[derive(Debug, Subcommand)]
pub enum ShaperCmd {}

/// Runs one `xneck shaper` subcommand.
pub fn run(cmd: ShaperCmd) -> anyhow::Result<()> {
    match cmd {}
}
