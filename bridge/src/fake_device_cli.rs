//! Command line of the fake device, shared by the `xneck-fake-device` binary and `xneck run`.

use crate::device::{FakeDeviceConfig, FakeDeviceError, FakeDeviceReport, run};
use clap::Parser;
use std::process::ExitCode;
use xneck_common::with_joints;
use xneck_runtime::control::FaultCause;
use xneck_runtime::ipc::StopFlag;
use xneck_runtime::process::{
    Fault, ParamsArg, ProcessFailure, SettingsArg, apply_realtime, launcher_pid_from_env, print_report,
    run_standalone, stop_with_launcher,
};

/// Command line of the fake device.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "xneck-fake-device",
    about = "Simulated n-X tendon arm behind the xneck UDP device protocol"
)]
pub struct FakeDeviceArgs {
    /// Device settings (keys of FakeDeviceConfig).
    #[command(flatten)]
    pub settings: SettingsArg,
    /// The arm's parameters.
    #[command(flatten)]
    pub params: ParamsArg,
}

impl Fault for FakeDeviceError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            FakeDeviceError::Config(_) | FakeDeviceError::JointMismatch { .. } => FaultCause::Setup,
            FakeDeviceError::Model(e) => e.fault_cause(),
            FakeDeviceError::Io(_) => FaultCause::DeviceLink,
            FakeDeviceError::NoHost { .. } => FaultCause::Timeout,
        }
    }
}

xneck_common::checked_settings!(FakeDeviceConfig);
xneck_runtime::process_reports!(FakeDeviceReport);

/// Runs the fake device with `args`; prints its report as JSON on stdout.
pub fn main(args: FakeDeviceArgs) -> ExitCode {
    run_standalone("fake-device", &args.settings, |config: &FakeDeviceConfig| {
        let params = args.params.read()?;
        let local = config.bind_socket()?;
        let socket = std::net::UdpSocket::bind(local)
            .map_err(|e| ProcessFailure::new(FaultCause::Setup, format!("binding UDP {local}: {e}")))?;
        let host = config.host_socket()?;
        let stop = StopFlag::on_termination_signals()?;
        // Started by a launcher: its death is this process's stop.
        if let Some(launcher) = launcher_pid_from_env() {
            stop_with_launcher(&stop, Some(launcher))?;
        }
        let granted = apply_realtime("fake-device", &config.plant.realtime);
        let mut report = with_joints!(config.plant.joints, N => {
            run::<N>(config, params, socket, host, || stop.is_set()).map_err(ProcessFailure::from)
        })?;
        report.realtime = granted;
        Ok(print_report(&report)?)
    })
}
