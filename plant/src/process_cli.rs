//! Command line of the plant process, shared by the `xneck-plant` binary and `xneck run`.

use crate::flexible_process::{FlexiblePlantReport, FlexiblePorts};
use crate::process::{PlantConfig, PlantModel, PlantPorts, PlantReport, run};
use anyhow::Result;
use clap::Parser;
use std::path::PathBuf;
use xneck_common::with_joints;
use xneck_runtime::control::Handshake;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{ProcessArgs, ProcessContext, read_toml};
use xneck_runtime::services::REFERENCE_BUFFER;

/// Command line of the plant process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-plant", about = "Simulated n-X tendon arm publishing its state over iceoryx2")]
pub struct PlantArgs {
    /// Run, supervision.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Plant settings (TOML, keys of PlantConfig); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Arm parameters (TOML, as printed by `xneck params`); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
}

/// Runs the plant process with `args`; prints its report as JSON on stdout.
pub fn main(args: PlantArgs) -> Result<()> {
    let config: PlantConfig = read_toml(args.config.as_deref())?;
    config.validate()?;
    let params = match &args.params {
        None => xneck_common::ArmParams::default(),
        Some(p) => xneck_common::ArmParams::from_toml(&std::fs::read_to_string(p)?)?,
    };
    let mut context = ProcessContext::new(&args.process, ProcessRole::Plant)?;
    if config.model == PlantModel::FlexibleLoad {
        return flexible(&config, context);
    }
    let ports = PlantPorts::open(&context.node, &context.services, config.wait)?;
    let granted = context.apply_realtime(&config.realtime);
    if context.begin(|| ports.connected(config.open_loop_tension_n.is_none()))? == Handshake::Stopped {
        return Ok(context.finish(&PlantReport { realtime: granted, ..Default::default() })?);
    }
    let result = with_joints!(config.joints, N => {
        run::<N>(&config, params, &ports, || context.should_stop()).map_err(anyhow::Error::from)
    });
    let mut report = result.inspect_err(|_| context.report_fault(1))?;
    report.realtime = granted;
    Ok(context.finish(&report)?)
}

/// The flexible-load plant (`model = "flexible-load"`): tool poses in, load states out.
fn flexible(config: &PlantConfig, mut context: ProcessContext) -> Result<()> {
    let services = &context.services;
    let ports = FlexiblePorts {
        states: context.node.outlet(&services.flexible_state())?,
        // Deep enough for the shaper's lead: no pose may be overwritten before its tick.
        commands: context.node.inlet(&services.tool_pose(), REFERENCE_BUFFER, config.wait)?,
    };
    let granted = context.apply_realtime(&config.realtime);
    if context.begin(|| ports.connected())? == Handshake::Stopped {
        return Ok(context.finish(&FlexiblePlantReport { realtime: granted, ..Default::default() })?);
    }
    let result = crate::flexible_process::run(config, &ports, || context.should_stop());
    let mut report = result.inspect_err(|_| context.report_fault(1))?;
    report.realtime = granted;
    Ok(context.finish(&report)?)
}
