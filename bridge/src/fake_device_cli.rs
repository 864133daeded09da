//! Command line of the fake device, shared by the `xneck-fake-device` binary and `xneck run`.

use crate::device::{FakeDeviceConfig, run};
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use xneck_common::with_joints;
use xneck_runtime::ipc::StopFlag;
use xneck_runtime::process::read_toml;

/// Command line of the fake device.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "xneck-fake-device",
    about = "Simulated n-X tendon arm behind the xneck UDP device protocol"
)]
pub struct FakeDeviceArgs {
    /// Device settings (TOML, keys of FakeDeviceConfig); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Arm parameters (TOML, as printed by `xneck params`); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
}

/// Runs the fake device with `args`; prints its report as JSON on stdout.
pub fn main(args: FakeDeviceArgs) -> Result<()> {
    let config: FakeDeviceConfig = read_toml(args.config.as_deref())?;
    config.validate()?;
    let params = match &args.params {
        None => xneck_common::ArmParams::default(),
        Some(p) => xneck_common::ArmParams::from_toml(&std::fs::read_to_string(p)?)
            .with_context(|| format!("in {}", p.display()))?,
    };
    let local = config.bind_socket()?;
    let socket = std::net::UdpSocket::bind(local).with_context(|| format!("binding UDP {local}"))?;
    let host = config.host_socket()?;
    let stop_flag = StopFlag::on_termination_signals()?;
    let granted = xneck_runtime::realtime::apply(&config.realtime);
    for warning in &granted.warnings {
        eprintln!("xneck-fake-device: warning: {warning}; continuing without it");
    }
    let mut report = with_joints!(config.joints, N => {
        run::<N>(&config, params, socket, host, || stop_flag.is_set()).map_err(anyhow::Error::from)
    })?;
    report.realtime = granted;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
