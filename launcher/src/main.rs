//! `xneck`: the command-line tool of the xneck workspace.

mod cmd;
mod plot;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "xneck",
    version,
    about = "Soft-real-time control experiments on tendon-driven arms and flexible loads"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Trajectory shaping: sensitivity curves, Table I, identification.
    #[command(subcommand)]
    Shaper(cmd::shaper::ShaperCmd),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Shaper(c) => cmd::shaper::run(c),
    }
}
