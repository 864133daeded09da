//! Command line of the plant process, shared by the `xneck-plant` binary and `xneck run`.

use crate::arm::{PlantError, PlantPorts, PlantReport, run};
use crate::flexible::{FlexiblePlantReport, FlexiblePorts};
use clap::Parser;
use std::process::ExitCode;
use xneck_common::with_joints;
use xneck_plant::config::{PlantConfig, PlantModel};
use xneck_runtime::control::FaultCause;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{Fault, ParamsArg, ProcessArgs, ProcessContext, ProcessFailure, run_process};
use xneck_runtime::services::REFERENCE_BUFFER;

/// Command line of the plant process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-plant", about = "Simulated n-X tendon arm publishing its state over iceoryx2")]
pub struct PlantArgs {
    /// Run, supervision, settings (keys of PlantConfig).
    #[command(flatten)]
    pub process: ProcessArgs,
    /// The arm's parameters.
    #[command(flatten)]
    pub params: ParamsArg,
}

impl Fault for PlantError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            PlantError::Config(_) => FaultCause::Setup,
            PlantError::Model(e) => e.fault_cause(),
            PlantError::Flexible(_) => FaultCause::Model,
            PlantError::Ipc(_) => FaultCause::Ipc,
            PlantError::NoController { .. }
            | PlantError::NoToolPoses { .. }
            | PlantError::NoPose { .. }
            | PlantError::NoAnswer { .. } => FaultCause::Timeout,
        }
    }
}

xneck_runtime::process_reports!(PlantReport, FlexiblePlantReport);

/// Runs the plant process with `args`; prints its report as JSON on stdout.
pub fn main(args: PlantArgs) -> ExitCode {
    run_process(&args.process, ProcessRole::Plant, |config: &PlantConfig, context| {
        let params = args.params.read()?;
        if config.model == PlantModel::FlexibleLoad {
            return flexible(config, context);
        }
        let ports = PlantPorts::open(&context.node, &context.services, config.wait)?;
        let needs_commands = config.open_loop_tension_n.is_none();
        context.serve(&config.realtime, || ports.connected(needs_commands), |context| {
            with_joints!(config.joints, N => run::<N>(config, params, &ports, || context.should_stop()))
        })
    })
}

/// The flexible-load plant (`model = "flexible-load"`): tool poses in, load states out.
fn flexible(config: &PlantConfig, context: &mut ProcessContext) -> Result<(), ProcessFailure> {
    let ports = FlexiblePorts {
        states: context.node.outlet(&context.services.flexible_state())?,
        // Deep enough for the shaper's lead: no pose may be overwritten before its tick.
        commands: context.node.inlet(&context.services.tool_pose(), REFERENCE_BUFFER, config.wait)?,
    };
    context.serve(
        &config.realtime,
        || ports.connected(),
        |context| crate::flexible::run(config, &ports, || context.should_stop()),
    )
}
