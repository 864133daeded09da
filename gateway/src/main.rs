//! `xneck-gateway --config FILE`: forwards a run's streams between this host and the others
//! until SIGINT/SIGTERM or the run's Stop; prints its report as one JSON line on stdout.

use clap::Parser;
use std::process::ExitCode;
use xneck_gateway::GatewayConfig;
use xneck_runtime::ipc::StopFlag;
use xneck_runtime::process::{
    ProcessFailure, SettingsArg, launcher_pid_from_env, print_report, run_standalone, stop_with_launcher,
};

/// Command line of the gateway.
#[derive(Debug, Parser)]
#[command(name = "xneck-gateway", about = "Forwards a run's iceoryx2 streams that cross hosts over Zenoh")]
struct Args {
    /// The gateway's settings (TOML: run_id, export, import, listen, connect, ...).
    #[command(flatten)]
    settings: SettingsArg,
}

fn main() -> ExitCode {
    xneck_gateway::one_zenoh_worker_unless_set();
    let args = Args::parse();
    run_standalone("gateway", &args.settings, |config: &GatewayConfig| {
        let run = xneck_gateway::check(config)?;
        let stop = StopFlag::on_termination_signals()?;
        // Started by a launcher: its death is this process's stop.
        if let Some(launcher) = launcher_pid_from_env() {
            stop_with_launcher(&stop, Some(launcher))?;
        }
        let report = xneck_gateway::run(config, &run, &stop)?;
        print_report(&report)?;
        Ok::<(), ProcessFailure>(())
    })
}
