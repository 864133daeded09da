//! Command line of the fake Dynamixel bus, shared by the `xneck-fake-dynamixel` binary and
//! `xneck run` (`__fake-dynamixel`).

use super::fake::{FakeDynamixelConfig, FakeDynamixelError, FakeDynamixelReport, FakePty, run};
use clap::Parser;
use std::path::Path;
use std::process::ExitCode;
use xneck_common::with_joints;
use xneck_runtime::control::FaultCause;
use xneck_runtime::ipc::StopFlag;
use xneck_runtime::process::{
    Fault, ParamsArg, ProcessFailure, SettingsArg, apply_realtime, launcher_pid_from_env, print_report,
    run_standalone, stop_with_launcher,
};

/// Command line of the fake Dynamixel bus.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "xneck-fake-dynamixel",
    about = "XM430-W350 servos and sensor boards on a pseudo-terminal (Dynamixel Protocol 2.0), the simulated arm behind them"
)]
pub struct FakeDynamixelArgs {
    /// Bus settings (keys of FakeDynamixelConfig); `dynamixel.port` is where the pty's link goes.
    #[command(flatten)]
    pub settings: SettingsArg,
    /// The arm's parameters.
    #[command(flatten)]
    pub params: ParamsArg,
}

impl Fault for FakeDynamixelError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            FakeDynamixelError::Config(_) => FaultCause::Setup,
            FakeDynamixelError::Model(e) => e.fault_cause(),
            FakeDynamixelError::Io(_) => FaultCause::DeviceLink,
            FakeDynamixelError::NoHost { .. } => FaultCause::Timeout,
        }
    }
}

xneck_common::checked_settings!(FakeDynamixelConfig);
xneck_runtime::process_reports!(FakeDynamixelReport);

/// Runs the fake bus with `args`; prints its report as JSON on stdout.
pub fn main(args: FakeDynamixelArgs) -> ExitCode {
    run_standalone("fake-dynamixel", &args.settings, |config: &FakeDynamixelConfig| {
        let params = args.params.read()?;
        let pty = FakePty::open(Some(Path::new(&config.dynamixel.port)))?;
        tracing::info!(link = config.dynamixel.port, pty = %pty.path().display(), "fake dynamixel bus up");
        let stop = StopFlag::on_termination_signals()?;
        if let Some(launcher) = launcher_pid_from_env() {
            stop_with_launcher(&stop, Some(launcher))?;
        }
        let granted = apply_realtime("fake-dynamixel", &config.plant.realtime);
        let mut report = with_joints!(config.plant.joints, N => {
            run::<N>(config, params, &pty, || stop.is_set()).map_err(ProcessFailure::from)
        })?;
        report.realtime = granted;
        Ok(print_report(&report)?)
    })
}
