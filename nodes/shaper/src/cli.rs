//! Command line of the shaper process, shared by the `xneck-shaper` binary and `xneck run`.

use crate::reference::{
    ShaperMode, ShaperPorts, ShaperProcessConfig, ShaperProcessError, ShaperReport, run_with_targets,
};
use crate::tool_pose::ToolShaperPorts;
use clap::Parser;
use std::process::ExitCode;
use std::time::Duration;
use xneck_runtime::control::FaultCause;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{
    Fault, IdleArg, ParamsArg, ProcessArgs, ProcessContext, ProcessFailure, run_process,
};
use xneck_runtime::services::{CONTROL_BUFFER, TARGET_BUFFER};

/// Command line of the shaper process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-shaper", about = "Reference trajectories for the controlled output over iceoryx2")]
pub struct ShaperArgs {
    /// Run, supervision, settings (keys of ShaperProcessConfig; `mode` picks references or tool
    /// poses).
    #[command(flatten)]
    pub process: ProcessArgs,
    /// The controller's model parameters (the inversion is designed on them).
    #[command(flatten)]
    pub params: ParamsArg,
    /// When to give up on the plant.
    #[command(flatten)]
    pub idle: IdleArg,
}

impl Fault for ShaperProcessError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            ShaperProcessError::Setting { .. } => FaultCause::Setup,
            ShaperProcessError::Shaper(_) | ShaperProcessError::Inversion(_) => FaultCause::Reference,
            ShaperProcessError::Ipc(_) => FaultCause::Ipc,
        }
    }
}

xneck_common::checked_settings!(ShaperProcessConfig);
xneck_runtime::process_reports!(ShaperReport);

/// How often a polled target inlet would look while waiting (the shaper never waits on it).
const TARGET_POLL: Duration = Duration::from_millis(1);

/// Runs the shaper process with `args`; prints its report as JSON on stdout.
pub fn main(args: ShaperArgs) -> ExitCode {
    run_process(&args.process, ProcessRole::Shaper, |config: &ShaperProcessConfig, context| {
        if config.mode == ShaperMode::ToolPose {
            return tool_pose(config, &args.idle, context);
        }
        // Designed before the handshake: the first state must not wait for the search.
        let inversion = config.inversion_plan(args.params.read()?)?;
        let services = &context.services;
        let ports = ShaperPorts {
            states: match config.poll_states_us {
                0 => context.node.inlet(&services.joint_state(), CONTROL_BUFFER, config.wait)?,
                us => context.node.polled_inlet(
                    &services.joint_state(),
                    CONTROL_BUFFER,
                    Duration::from_micros(us),
                )?,
            },
            references: context.node.outlet(&services.reference())?,
        };
        // Targets from outside (the rmw_zenoh export): looked at once per state, never waited
        // for, so no writer spends a notify on them.
        let targets = context.node.polled_inlet(&services.target(), TARGET_BUFFER, TARGET_POLL)?;
        let connected = || ports.states.writers() > 0 && ports.references.readers() > 0;
        context.serve(&config.realtime, connected, |context| {
            run_with_targets(config, inversion.as_ref(), &ports, Some(&targets), args.idle.idle(), || {
                context.should_stop()
            })
        })
    })
}

/// Tool-pose mode: flexible states in, tool poses out.
fn tool_pose(
    config: &ShaperProcessConfig,
    idle: &IdleArg,
    context: &mut ProcessContext,
) -> Result<(), ProcessFailure> {
    let ports = ToolShaperPorts {
        states: context.node.inlet(&context.services.flexible_state(), CONTROL_BUFFER, config.wait)?,
        poses: context.node.outlet(&context.services.tool_pose())?,
    };
    context.serve(
        &config.realtime,
        || ports.connected(),
        |context| crate::tool_pose::run(config, &ports, idle.idle(), || context.should_stop()),
    )
}
