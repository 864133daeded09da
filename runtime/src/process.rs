//! What every xneck process binary shares: its run, node and stop flag, the start handshake
//! when the launcher supervises it, its real-time settings and its report.
//!
//! A process's `main` parses its command line, builds a [`ProcessContext`], creates its ports
//! on [`ProcessContext::node`] (inlets first), calls [`ProcessContext::begin`], runs its loop
//! with [`ProcessContext::should_stop`] as the per-cycle stop check, and ends with
//! [`ProcessContext::finish`].

use crate::control::{ControlError, Handshake, ProcessControl};
use crate::ipc::{Inlet, IpcError, Outlet, RunNode, StopFlag, WaitStrategy};
use crate::messages::{JointState, ProcessRole, TensionCommand};
use crate::realtime::{RealtimeGranted, RealtimeOptions};
use crate::services::{CONTROL_BUFFER, InvalidRunId, RunServices};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Command-line options every process takes.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// Run id: every service lives under xneck/<run-id>/.
    #[arg(long)]
    pub run_id: String,
    /// Started by `xneck run`: report ready and wait for its start message (otherwise begin as
    /// soon as every port is connected).
    #[arg(long)]
    pub supervised: bool,
    /// How long to wait for the other processes' ports and for the start message (ms).
    #[arg(long, default_value_t = 10_000)]
    pub ready_timeout_ms: u64,
}

/// Why a process could not set up or finish.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// Bad run id.
    #[error(transparent)]
    RunId(#[from] InvalidRunId),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The handshake failed.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// A settings file could not be read or parsed.
    #[error("{path}: {detail}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// What went wrong (the TOML error names the key).
        detail: String,
    },
    /// The report could not be written.
    #[error("writing the report: {0}")]
    Report(String),
}

/// Reads a TOML settings file into `T` (unknown keys are errors when `T` denies them); the
/// defaults without a file.
pub fn read_toml<T: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<T, ProcessError> {
    let Some(path) = path else { return Ok(T::default()) };
    let error = |detail: String| ProcessError::ConfigFile { path: path.to_path_buf(), detail };
    let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
    toml::from_str(&text).map_err(|e| error(e.to_string()))
}

/// One process of a run.
#[derive(Debug)]
pub struct ProcessContext {
    role: ProcessRole,
    ready_timeout: Duration,
    stop: StopFlag,
    control: Option<ProcessControl>,
    /// The run's services.
    pub services: RunServices,
    // Declared last: dropped after the ports it created.
    /// The process's iceoryx2 node; create the ports on it.
    pub node: RunNode,
}

impl ProcessContext {
    /// Joins the run of `args` as `role`; registers SIGINT/SIGTERM.
    pub fn new(args: &ProcessArgs, role: ProcessRole) -> Result<Self, ProcessError> {
        let services = RunServices::new(&args.run_id)?;
        let node = RunNode::new(&services, role.name())?;
        let control = args.supervised.then(|| ProcessControl::new(&node, &services, role)).transpose()?;
        Ok(Self {
            role,
            ready_timeout: Duration::from_millis(args.ready_timeout_ms),
            stop: StopFlag::on_termination_signals()?,
            control,
            services,
            node,
        })
    }

    /// Applies real-time settings; what was refused is printed as a warning (and in the report).
    pub fn apply_realtime(&self, options: &RealtimeOptions) -> RealtimeGranted {
        let granted = crate::realtime::apply(options);
        for warning in &granted.warnings {
            eprintln!("xneck-{}: warning: {warning}; continuing without it", self.role);
        }
        granted
    }

    /// Waits until `connected()` (every port has its partner); supervised, also reports ready
    /// and waits for the launcher's start. `Stopped` means exit without running.
    pub fn begin(&mut self, connected: impl Fn() -> bool) -> Result<Handshake, ProcessError> {
        if let Some(control) = &mut self.control {
            return Ok(control.handshake(connected, self.ready_timeout, &self.stop)?);
        }
        let give_up = Instant::now() + self.ready_timeout;
        while !connected() {
            if self.stop.is_set() {
                return Ok(Handshake::Stopped);
            }
            if Instant::now() > give_up {
                let timeout_ms = self.ready_timeout.as_millis();
                return Err(ControlError::NotConnected { role: self.role, timeout_ms }.into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(Handshake::Started)
    }

    /// The per-cycle stop check: a termination signal or the launcher's stop message. No
    /// allocation, no system call.
    pub fn should_stop(&mut self) -> bool {
        self.stop.is_set() || self.control.as_mut().is_some_and(|c| c.stop_requested())
    }

    /// Tells the launcher (if any) that this process failed.
    pub fn report_fault(&mut self, code: u32) {
        if let Some(control) = &mut self.control {
            control.report_fault(crate::control::FaultCause::from_code(code));
        }
    }

    /// Prints `report` as one JSON line on stdout, after a short linger: iceoryx2 drops the
    /// samples a subscriber has not read once their publisher is gone, so the recorder gets
    /// 100 ms to drain before the ports go away.
    pub fn finish(self, report: &impl serde::Serialize) -> Result<(), ProcessError> {
        std::thread::sleep(Duration::from_millis(100));
        let json = serde_json::to_string(report).map_err(|e| ProcessError::Report(e.to_string()))?;
        println!("{json}");
        Ok(())
    }
}

/// The ports of whatever plays the plant — the simulator or a bridge to hardware: it publishes
/// joint states and consumes the tension commands that answer them. That is the whole contract.
#[derive(Debug)]
pub struct PlantPorts {
    /// Where states go.
    pub states: Outlet<JointState>,
    /// Where commands come from.
    pub commands: Inlet<TensionCommand>,
}

impl PlantPorts {
    /// Opens both on `node` (the command inlet first, as every process creates inlets first).
    pub fn open(node: &RunNode, run: &RunServices, wait: WaitStrategy) -> Result<Self, IpcError> {
        let commands = node.inlet(&run.tension_command(), CONTROL_BUFFER, wait)?;
        Ok(Self { states: node.outlet(&run.joint_state())?, commands })
    }

    /// Every port has its partner. A controller creates its inlets before its outlets, so a
    /// command publisher means its state subscriber exists and state 0 is not lost. Without
    /// commands (open loop) only the states need a reader.
    pub fn connected(&self, needs_commands: bool) -> bool {
        (!needs_commands || self.commands.writers() > 0) && self.states.readers() > 0
    }

    /// Waits until [`Self::connected`]; false after `timeout` or once `stop()` is true.
    pub fn wait_connected(
        &self,
        needs_commands: bool,
        timeout: Duration,
        stop: &mut impl FnMut() -> bool,
    ) -> bool {
        let give_up = Instant::now() + timeout;
        while !self.connected(needs_commands) {
            if Instant::now() > give_up || stop() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }
}
