//! Command line of the plant process, shared by the `xneck-plant` binary and `xneck run`.

use crate::process::{PlantConfig, PlantPorts, run};
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use xneck_common::ipc::{RunNode, StopFlag};
use xneck_common::services::{CONTROL_BUFFER, RunServices};
use xneck_common::with_joints;

/// Command line of the plant process.
#[derive(Debug, Clone, Parser)]
#[command(name = "xneck-plant", about = "Simulated n-X tendon arm publishing its state over iceoryx2")]
pub struct PlantArgs {
    /// Run id: every service lives under xneck/<run-id>/.
    #[arg(long)]
    pub run_id: String,
    /// Plant settings (TOML, keys of PlantConfig); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Arm parameters (TOML, as printed by `xneck params`); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
}

fn read_toml<T: serde::de::DeserializeOwned + Default>(path: Option<&PathBuf>) -> Result<T> {
    match path {
        None => Ok(T::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("in {}", p.display()))
        }
    }
}

/// Runs the plant process with `args`; prints its report as JSON on stdout.
pub fn main(args: PlantArgs) -> Result<()> {
    let config: PlantConfig = read_toml(args.config.as_ref())?;
    config.validate()?;
    let params = match &args.params {
        None => xneck_common::ArmParams::default(),
        Some(p) => xneck_common::ArmParams::from_toml(&std::fs::read_to_string(p)?)?,
    };
    let services = RunServices::new(&args.run_id)?;
    let node = RunNode::new(&services, "plant")?;
    let ports = PlantPorts {
        states: node.outlet(&services.joint_state())?,
        commands: node.inlet(&services.tension_command(), CONTROL_BUFFER, config.wait)?,
    };
    // SIGINT/SIGTERM end the loop at the next tick; dropping the node removes its resources.
    let stop_flag = StopFlag::on_termination_signals()?;
    let stop = || stop_flag.is_set();
    let granted = xneck_common::realtime::apply(&config.realtime);
    for warning in &granted.warnings {
        eprintln!("xneck-plant: warning: {warning}; continuing without it");
    }
    let mut report = with_joints!(config.joints, N => run::<N>(&config, params, &ports, stop).map_err(anyhow::Error::from))?;
    report.realtime = granted;
    // iceoryx2 drops the samples a subscriber has not read yet once their publisher is gone: give
    // the recorder a moment to drain before the ports go away.
    std::thread::sleep(std::time::Duration::from_millis(100));
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
