//! Command line of the controller process, shared by the `xneck-controller` binary and `xneck run`.

use crate::ComputedTorque;
use crate::process::{ControllerPorts, ControllerProcessConfig, run};
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use xneck_common::ipc::{RunNode, StopFlag};
use xneck_common::services::{CONTROL_BUFFER, RunServices};
use xneck_common::{ArmParams, TendonArm, with_joints};

/// Command line of the controller process.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "xneck-controller",
    about = "Computed-torque controller answering joint states over iceoryx2"
)]
pub struct ControllerArgs {
    /// Run id: every service lives under xneck/<run-id>/.
    #[arg(long)]
    pub run_id: String,
    /// Number of X-joints of the arm (1..=8).
    #[arg(long, default_value_t = 2)]
    pub joints: usize,
    /// Controller settings (TOML: [controller], [reference], wait); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The controller's own model parameters (TOML, as `xneck params` prints); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Exit when no state arrived for this long after the first one (ms).
    #[arg(long, default_value_t = 2000)]
    pub idle_ms: u64,
}

/// Runs the controller process with `args`; prints its report as JSON on stdout.
pub fn main(args: ControllerArgs) -> Result<()> {
    let config: ControllerProcessConfig = match &args.config {
        None => ControllerProcessConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("in {}", p.display()))?
        }
    };
    config.controller.validate()?;
    let params = match &args.params {
        None => ArmParams::default(),
        Some(p) => ArmParams::from_toml(&std::fs::read_to_string(p)?)
            .with_context(|| format!("in {}", p.display()))?,
    };
    let services = RunServices::new(&args.run_id)?;
    let node = RunNode::new(&services, "controller")?;
    let ports = ControllerPorts {
        states: node.inlet(&services.joint_state(), CONTROL_BUFFER, config.wait)?,
        commands: node.outlet(&services.tension_command())?,
    };
    let stop_flag = StopFlag::on_termination_signals()?;
    let idle = Duration::from_millis(args.idle_ms);
    let granted = xneck_common::realtime::apply(&config.realtime);
    for warning in &granted.warnings {
        eprintln!("xneck-controller: warning: {warning}; continuing without it");
    }
    let mut report = with_joints!(args.joints, N => {
        let mut ctc = ComputedTorque::<N>::new(TendonArm::new(params)?, &config.controller)?;
        run(&mut ctc, &config.reference, &ports, idle, || stop_flag.is_set()).map_err(anyhow::Error::from)
    })?;
    report.realtime = granted;
    // iceoryx2 drops the samples a subscriber has not read yet once their publisher is gone: give
    // the recorder a moment to drain before the ports go away.
    std::thread::sleep(std::time::Duration::from_millis(100));
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
