//! `xneck watch`: runs `xneck-watch` (the gateway crate's watcher, which links Zenoh) from beside
//! this executable with the same arguments, so a monitoring host has one tool to learn.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::os::unix::process::CommandExt;

/// Arguments of `xneck watch`: those of `xneck-watch` (`xneck watch --help` prints them).
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Passed to xneck-watch: --connect ENDPOINT [--run-id ID] [--window-s S] [--duration-s S]
    /// [--wait-s S] [--link-lost-s S] [--json] [--live [ADDR]] [--live-rate-hz HZ].
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

/// Replaces this process with `xneck-watch ARGS`.
pub fn watch(args: WatchArgs) -> Result<()> {
    let watcher =
        std::env::current_exe().context("locating the xneck executable")?.with_file_name("xneck-watch");
    if !watcher.exists() {
        bail!(
            "{} is missing: the watcher is built with the gateway (`cargo build -p xneck-gateway`, or --release)",
            watcher.display()
        );
    }
    let error = std::process::Command::new(&watcher).args(&args.args).exec();
    Err(error).with_context(|| format!("starting {}", watcher.display()))
}
