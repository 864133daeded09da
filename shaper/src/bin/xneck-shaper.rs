//! `xneck-shaper`: publishes the reference of the controlled output for one run.

use clap::Parser;

fn main() -> anyhow::Result<()> {
    xneck_shaper::process_cli::main(xneck_shaper::process_cli::ShaperArgs::parse())
}
