//! Command line of the shaper process, shared by the `xneck-shaper` binary and `xneck run`.

use crate::process::{ShaperMode, ShaperPorts, ShaperProcessConfig, ShaperReport, run};
use crate::tool_process::ToolShaperPorts;
use anyhow::Result;
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use xneck_runtime::control::Handshake;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{ProcessArgs, ProcessContext, read_toml};
use xneck_runtime::services::CONTROL_BUFFER;

/// Command line of the shaper process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-shaper", about = "Reference trajectories for the controlled output over iceoryx2")]
pub struct ShaperArgs {
    /// Run, supervision.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Shaper settings (TOML, keys of ShaperProcessConfig; `mode` picks references or tool poses);
    /// defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Exit when no state arrived for this long after the first one (ms).
    #[arg(long, default_value_t = 2000)]
    pub idle_ms: u64,
}

/// Runs the shaper process with `args`; prints its report as JSON on stdout.
pub fn main(args: ShaperArgs) -> Result<()> {
    let config: ShaperProcessConfig = read_toml(args.config.as_deref())?;
    config.validate()?;
    let mut context = ProcessContext::new(&args.process, ProcessRole::Shaper)?;
    if config.mode == ShaperMode::ToolPose {
        return tool_pose(&config, &args, context);
    }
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
    let granted = context.apply_realtime(&config.realtime);
    if context.begin(|| ports.states.writers() > 0 && ports.references.readers() > 0)? == Handshake::Stopped {
        return Ok(context.finish(&ShaperReport { realtime: granted, ..Default::default() })?);
    }
    let result = run(&config, &ports, Duration::from_millis(args.idle_ms), || context.should_stop());
    let mut report = result.inspect_err(|_| context.report_fault(1))?;
    report.realtime = granted;
    Ok(context.finish(&report)?)
}

/// Tool-pose mode: flexible states in, tool poses out.
fn tool_pose(config: &ShaperProcessConfig, args: &ShaperArgs, mut context: ProcessContext) -> Result<()> {
    let services = &context.services;
    let ports = ToolShaperPorts {
        states: context.node.inlet(&services.flexible_state(), CONTROL_BUFFER, config.wait)?,
        poses: context.node.outlet(&services.tool_pose())?,
    };
    let granted = context.apply_realtime(&config.realtime);
    if context.begin(|| ports.connected())? == Handshake::Stopped {
        return Ok(context.finish(&ShaperReport { realtime: granted, ..Default::default() })?);
    }
    let idle = Duration::from_millis(args.idle_ms);
    let result = crate::tool_process::run(config, &ports, idle, || context.should_stop());
    let mut report = result.inspect_err(|_| context.report_fault(1))?;
    report.realtime = granted;
    Ok(context.finish(&report)?)
}
