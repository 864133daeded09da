//! Command line of the bridge process, shared by the `xneck-bridge` binary and `xneck run`.

use crate::bridge::{BridgePorts, BridgeReport, run};
use crate::config::UdpPlantConfig;
use crate::link::UdpLink;
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use xneck_runtime::control::Handshake;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{ProcessArgs, ProcessContext, read_toml};

/// Command line of the bridge process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-bridge", about = "Bridge between the xneck processes (iceoryx2) and a device on UDP")]
pub struct BridgeArgs {
    /// Run, supervision.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Bridge settings (TOML, keys of UdpPlantConfig); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Runs the bridge process with `args`; prints its report as JSON on stdout.
pub fn main(args: BridgeArgs) -> Result<()> {
    let config: UdpPlantConfig = read_toml(args.config.as_deref())?;
    config.validate()?;
    let settings = config.settings()?;
    let local = config.bind_socket()?;
    let mut link =
        UdpLink::bind(local, config.device_socket_addr()?).with_context(|| format!("binding UDP {local}"))?;
    // The bridge plays the plant: same role, same ports.
    let mut context = ProcessContext::new(&args.process, ProcessRole::Plant)?;
    let ports = BridgePorts::open(&context.node, &context.services, config.wait)?;
    let granted = context.apply_realtime(&config.realtime);
    if context.begin(|| ports.connected(true))? == Handshake::Stopped {
        return Ok(context.finish(&BridgeReport { realtime: granted, ..Default::default() })?);
    }
    let result = run(&settings, &mut link, &ports, || context.should_stop());
    let mut report = result.inspect_err(|_| context.report_fault(1))?;
    report.realtime = granted;
    Ok(context.finish(&report)?)
}
