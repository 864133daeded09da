//! Command line of the controller process, shared by the `xneck-controller` binary and `xneck run`.

use crate::control::{ControllerPorts, ControllerProcessConfig, ControllerReport, run};
use crate::player::{PlayerPorts, play};
use clap::Parser;
use std::process::ExitCode;
use std::time::Duration;
use xneck_common::{TendonArm, with_joints};
use xneck_controller::ControllerError;
use xneck_plant::excitation::ExcitationConfig;
use xneck_runtime::control::FaultCause;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{IdleArg, ParamsArg, ProcessArgs, ProcessContext, ProcessFailure, run_process};
use xneck_runtime::services::{CONTROL_BUFFER, REFERENCE_BUFFER};

/// Command line of the controller process.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "xneck-controller",
    about = "Computed-torque controller answering joint states over iceoryx2"
)]
pub struct ControllerArgs {
    /// Run, supervision, settings ([controller], reference_wait_ms, wait, realtime).
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Number of X-joints of the arm (1..=8).
    #[arg(long, default_value_t = 2)]
    pub joints: usize,
    /// The controller's own model parameters.
    #[command(flatten)]
    pub params: ParamsArg,
    /// When to give up on the plant.
    #[command(flatten)]
    pub idle: IdleArg,
}

/// How often a controller missing a reference looks for it again.
const REFERENCE_POLL: Duration = Duration::from_micros(5);

/// A control law that refuses its settings or its model is the controller's fault.
fn controller_fault(e: ControllerError) -> ProcessFailure {
    ProcessFailure::new(FaultCause::Controller, e)
}

xneck_common::checked_settings!(ControllerProcessConfig);
xneck_runtime::process_reports!(ControllerReport);

/// Runs the controller process with `args`; prints its report as JSON on stdout.
pub fn main(args: ControllerArgs) -> ExitCode {
    run_process(&args.process, ProcessRole::Controller, |config: &ControllerProcessConfig, context| {
        let params = args.params.read()?;
        let services = &context.services;
        if let Some(excitation) = &config.excitation {
            return play_excitation(config, excitation, args.joints, context, args.idle.idle());
        }
        let ports = ControllerPorts {
            states: context.node.inlet(&services.joint_state(), CONTROL_BUFFER, config.wait)?,
            // The shaper runs ahead: references are waited for only when one is missing, so no
            // listener (the shaper spends no notify) and a short look-again interval.
            references: context.node.polled_inlet(&services.reference(), REFERENCE_BUFFER, REFERENCE_POLL)?,
            commands: context.node.outlet(&services.tension_command())?,
        };
        let reference_wait = Duration::from_secs_f64(config.reference_wait_ms * 1e-3);
        with_joints!(args.joints, N => {
            // Built before the handshake: an inversion's design searches and linearizes.
            let mut ctc = config.control_law::<N>(TendonArm::new(params)?).map_err(controller_fault)?;
            context.serve(
                &config.realtime,
                || ports.connected(),
                |context| {
                    run(&mut ctc, reference_wait, &ports, args.idle.idle(), || context.should_stop())
                        .map_err(ProcessFailure::from)
                },
            )
        })
    })
}

/// The controller role playing `excitation` (no reference, no model): every state answered with
/// the sequence's tensions at the state's time.
fn play_excitation(
    config: &ControllerProcessConfig,
    excitation: &ExcitationConfig,
    joints: usize,
    context: &mut ProcessContext,
    idle: Duration,
) -> Result<(), ProcessFailure> {
    let services = &context.services;
    let ports = PlayerPorts {
        states: context.node.inlet(&services.joint_state(), CONTROL_BUFFER, config.wait)?,
        commands: context.node.outlet(&services.tension_command())?,
    };
    let sequence = excitation.sequence();
    context.serve(
        &config.realtime,
        || ports.connected(),
        |context| {
            play(
                |t| sequence.tension_at(t),
                joints,
                config.controller.rate_hz,
                &ports,
                idle,
                || context.should_stop(),
            )
            .map_err(ProcessFailure::from)
        },
    )
}
