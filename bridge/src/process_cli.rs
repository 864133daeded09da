//! Command line of the bridge process, shared by the `xneck-bridge` binary and `xneck run`.

use crate::bridge::{BridgeError, BridgePorts, BridgeReport, run};
use crate::config::{ConfigError, UdpPlantConfig};
use crate::link::UdpLink;
use clap::Parser;
use std::process::ExitCode;
use xneck_runtime::control::FaultCause;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{Fault, ProcessArgs, ProcessFailure, run_process};

/// Command line of the bridge process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-bridge", about = "Bridge between the xneck processes (iceoryx2) and a device on UDP")]
pub struct BridgeArgs {
    /// Run, supervision, settings (keys of UdpPlantConfig).
    #[command(flatten)]
    pub process: ProcessArgs,
}

impl Fault for BridgeError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            BridgeError::Config(_) => FaultCause::Setup,
            BridgeError::Ipc(_) => FaultCause::Ipc,
            BridgeError::Link(_) | BridgeError::NoDevice { .. } => FaultCause::DeviceLink,
            BridgeError::NoController { .. } => FaultCause::Timeout,
        }
    }
}

xneck_runtime::single_cause!(ConfigError => FaultCause::Setup);
xneck_common::checked_settings!(UdpPlantConfig);
xneck_runtime::process_reports!(BridgeReport);

/// Runs the bridge process with `args`; prints its report as JSON on stdout.
pub fn main(args: BridgeArgs) -> ExitCode {
    // The bridge plays the plant: same role, same ports.
    run_process(&args.process, ProcessRole::Plant, |config: &UdpPlantConfig, context| {
        let settings = config.settings()?;
        let local = config.bind_socket()?;
        let mut link = UdpLink::bind(local, config.device_socket_addr()?)
            .map_err(|e| ProcessFailure::new(FaultCause::Setup, format!("binding UDP {local}: {e}")))?;
        let ports = BridgePorts::open(&context.node, &context.services, config.wait)?;
        context.serve(
            &config.realtime,
            || ports.connected(true),
            |context| run(&settings, &mut link, &ports, || context.should_stop()),
        )
    })
}
