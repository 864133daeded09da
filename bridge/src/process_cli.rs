//! Command line of the bridge process, shared by the `xneck-bridge` binary and (later) `xneck run`.

use crate::bridge::{BridgePorts, run};
use crate::config::UdpPlantConfig;
use crate::link::UdpLink;
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use xneck_common::ipc::{RunNode, StopFlag};
use xneck_common::services::{CONTROL_BUFFER, RunServices};

/// Command line of the bridge process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-bridge", about = "Bridge between the xneck processes (iceoryx2) and a device on UDP")]
pub struct BridgeArgs {
    /// Run id: every service lives under xneck/<run-id>/.
    #[arg(long)]
    pub run_id: String,
    /// Bridge settings (TOML, keys of UdpPlantConfig); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Reads a TOML settings file, or the defaults without one.
pub(crate) fn read_toml<T: serde::de::DeserializeOwned + Default>(path: Option<&PathBuf>) -> Result<T> {
    match path {
        None => Ok(T::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("in {}", p.display()))
        }
    }
}

/// Runs the bridge process with `args`; prints its report as JSON on stdout.
pub fn main(args: BridgeArgs) -> Result<()> {
    let config: UdpPlantConfig = read_toml(args.config.as_ref())?;
    config.validate()?;
    let settings = config.settings()?;
    let local = config.bind_socket()?;
    let mut link =
        UdpLink::bind(local, config.device_socket_addr()?).with_context(|| format!("binding UDP {local}"))?;
    let services = RunServices::new(&args.run_id)?;
    let node = RunNode::new(&services, "plant")?;
    // Inlets before outlets, as every process does.
    let commands = node.inlet(&services.tension_command(), CONTROL_BUFFER, config.wait)?;
    let ports = BridgePorts { states: node.outlet(&services.joint_state())?, commands };
    // SIGINT/SIGTERM end the loop within a device period; dropping the node removes its resources.
    let stop_flag = StopFlag::on_termination_signals()?;
    let granted = xneck_common::realtime::apply(&config.realtime);
    for warning in &granted.warnings {
        eprintln!("xneck-bridge: warning: {warning}; continuing without it");
    }
    let mut report = run(&settings, &mut link, &ports, || stop_flag.is_set())?;
    report.realtime = granted;
    // iceoryx2 drops the samples a subscriber has not read yet once their publisher is gone: give
    // the recorder a moment to drain before the ports go away.
    std::thread::sleep(std::time::Duration::from_millis(100));
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
