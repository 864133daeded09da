//! Command line of the controller process, shared by the `xneck-controller` binary and `xneck run`.

use crate::ComputedTorque;
use crate::process::{ControllerPorts, ControllerProcessConfig, ControllerReport, run};
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use xneck_common::{ArmParams, TendonArm, with_joints};
use xneck_runtime::control::Handshake;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{ProcessArgs, ProcessContext, read_toml};
use xneck_runtime::services::{CONTROL_BUFFER, REFERENCE_BUFFER};

/// Command line of the controller process.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "xneck-controller",
    about = "Computed-torque controller answering joint states over iceoryx2"
)]
pub struct ControllerArgs {
    /// Run, supervision.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Number of X-joints of the arm (1..=8).
    #[arg(long, default_value_t = 2)]
    pub joints: usize,
    /// Controller settings (TOML: [controller], reference_wait_ms, wait); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The controller's own model parameters (TOML, as `xneck params` prints); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Exit when no state arrived for this long after the first one (ms).
    #[arg(long, default_value_t = 2000)]
    pub idle_ms: u64,
}

/// How often a controller missing a reference looks for it again.
const REFERENCE_POLL: Duration = Duration::from_micros(5);

/// Runs the controller process with `args`; prints its report as JSON on stdout.
pub fn main(args: ControllerArgs) -> Result<()> {
    let config: ControllerProcessConfig = read_toml(args.config.as_deref())?;
    config.validate()?;
    let params = match &args.params {
        None => ArmParams::default(),
        Some(p) => ArmParams::from_toml(&std::fs::read_to_string(p)?)
            .with_context(|| format!("in {}", p.display()))?,
    };
    let mut context = ProcessContext::new(&args.process, ProcessRole::Controller)?;
    let services = &context.services;
    let ports = ControllerPorts {
        states: context.node.inlet(&services.joint_state(), CONTROL_BUFFER, config.wait)?,
        // The shaper runs ahead: references are waited for only when one is missing, so no
        // listener (the shaper spends no notify) and a short look-again interval.
        references: context.node.polled_inlet(&services.reference(), REFERENCE_BUFFER, REFERENCE_POLL)?,
        commands: context.node.outlet(&services.tension_command())?,
    };
    let granted = context.apply_realtime(&config.realtime);
    if context.begin(|| ports.connected())? == Handshake::Stopped {
        return Ok(context.finish(&ControllerReport { realtime: granted, ..Default::default() })?);
    }
    let idle = Duration::from_millis(args.idle_ms);
    let reference_wait = Duration::from_secs_f64(config.reference_wait_ms * 1e-3);
    let result = with_joints!(args.joints, N => {
        let mut ctc = ComputedTorque::<N>::new(TendonArm::new(params)?, &config.controller)?;
        run(&mut ctc, reference_wait, &ports, idle, || context.should_stop()).map_err(anyhow::Error::from)
    });
    let mut report = result.inspect_err(|_| context.report_fault(1))?;
    report.realtime = granted;
    Ok(context.finish(&report)?)
}
