//! The bridge process on a Dynamixel bus (`xneck-bridge --dynamixel`, `xneck run`'s
//! `__bridge-dynamixel`): [`DynamixelBridgeConfig`] in, the bridge loop over a
//! [`DynamixelLink`], deactivated (safe tensions, torque off) however the loop ends.

use super::config::{BusConfigError, DynamixelBridgeConfig};
use super::link::{DynamixelError, DynamixelLink};
use crate::bridge::{BridgeError, BridgePorts, BridgeReport, run};
use crate::config::BridgeSettings;
use crate::process_cli::BridgeArgs;
use std::process::ExitCode;
use xneck_runtime::control::FaultCause;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{ProcessFailure, run_process};

impl xneck_runtime::process::Fault for DynamixelError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            DynamixelError::Open { .. } => FaultCause::DeviceLink,
            _ => FaultCause::Setup,
        }
    }
}

xneck_runtime::single_cause!(BusConfigError => FaultCause::Setup);
xneck_common::checked_settings!(DynamixelBridgeConfig);

/// The bridge loop over `link` (as [`run`]); its report names each device's counts
/// ([`BridgeReport::servos`]).
pub fn run_on_bus(
    settings: &BridgeSettings,
    link: &mut DynamixelLink,
    ports: &BridgePorts,
    stop: impl FnMut() -> bool,
) -> Result<BridgeReport, BridgeError> {
    let report = run(settings, link, ports, stop)?;
    Ok(BridgeReport { servos: link.bus_counters().servos(), ..report })
}

/// Runs the bridge on a Dynamixel bus with `args` (settings: keys of
/// [`DynamixelBridgeConfig`]); prints the bridge's report as JSON on stdout.
pub fn main(args: BridgeArgs) -> ExitCode {
    run_process(&args.process, ProcessRole::Plant, |config: &DynamixelBridgeConfig, context| {
        let settings = config.settings()?;
        let mut link = DynamixelLink::open(config).map_err(ProcessFailure::from)?;
        let ports = BridgePorts::open(&context.node, &context.services, config.bridge.wait)?;
        let served = context.serve(
            &config.bridge.realtime,
            || ports.connected(true),
            |context| run_on_bus(&settings, &mut link, &ports, || context.should_stop()),
        );
        link.deactivate();
        served
    })
}
