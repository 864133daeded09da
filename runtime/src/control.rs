//! The run-control protocol between the launcher and the processes of a run.
//!
//! ```text
//! launcher                                  each process (plant, controller, shaper)
//!   subscribes to `status`, creates `control`
//!   spawns the processes ─────────────────▶ creates its ports, waits until each has its partner
//!                        ◀───────────────── Ready
//!   every role Ready (else: time-out error
//!   naming the missing roles)
//!   Start ───────────────────────────────▶ begins; checks for Stop once per cycle
//!   Stop (end of run, Ctrl-C, a dead child) ▶ leaves its loop, reports, exits 0
//!                        ◀───────────────── Fault (an error, just before exiting non-zero)
//! ```
//!
//! A process waits for Start only when supervised ([`ProcessControl::handshake`]); started by
//! hand it begins as soon as its ports are connected (start the plant last then).

use crate::ipc::{Inlet, IpcError, Outlet, RunNode, StopFlag, WaitStrategy};
use crate::messages::{ProcessRole, RunCommand, RunControl};
use crate::services::{CONTROL_MESSAGES, RunServices};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Why a process failed: the `detail` of its Fault message, and its exit code.
///
/// The codes are part of the run-control protocol (`RunControl.v1`) and of the processes'
/// command-line contract (`docs/processes.md`); a code this version does not know decodes as
/// [`FaultCause::Unknown`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FaultCause {
    /// Anything not listed below.
    Other,
    /// The settings, the parameters or the ports could not be set up.
    Setup,
    /// A partner process was missing or silent past its time-out (handshake, lockstep answer).
    Timeout,
    /// Shared memory failed while running.
    Ipc,
    /// The plant model refused its parameters, found no equilibrium or failed a step.
    Model,
    /// The control law refused its model or settings.
    Controller,
    /// The shaper could not plan its move.
    Reference,
    /// The link to the device failed, or the device stayed silent.
    DeviceLink,
    /// The process panicked.
    Panic,
    /// It ended by a signal without a word (killed, crashed): reported for it by the launcher
    /// of its host, when that host does not conduct the run.
    Killed,
    /// A code this version does not know (sent by a newer process).
    Unknown(u32),
}

impl FaultCause {
    /// Every known cause, in code order.
    pub const KNOWN: [FaultCause; 10] = [
        FaultCause::Other,
        FaultCause::Setup,
        FaultCause::Timeout,
        FaultCause::Ipc,
        FaultCause::Model,
        FaultCause::Controller,
        FaultCause::Reference,
        FaultCause::DeviceLink,
        FaultCause::Panic,
        FaultCause::Killed,
    ];

    /// The wire code, also the process's exit code (1..=9; never 0, which means success; 10,
    /// [`FaultCause::Killed`], is never an exit code: only a launcher sends it).
    pub fn code(self) -> u32 {
        match self {
            FaultCause::Other => 1,
            FaultCause::Setup => 2,
            FaultCause::Timeout => 3,
            FaultCause::Ipc => 4,
            FaultCause::Model => 5,
            FaultCause::Controller => 6,
            FaultCause::Reference => 7,
            FaultCause::DeviceLink => 8,
            FaultCause::Panic => 9,
            FaultCause::Killed => 10,
            FaultCause::Unknown(code) => code,
        }
    }

    /// The cause of wire code `code`; [`FaultCause::Unknown`] for a code not in [`Self::KNOWN`].
    pub fn from_code(code: u32) -> Self {
        Self::KNOWN.into_iter().find(|c| c.code() == code).unwrap_or(FaultCause::Unknown(code))
    }

    /// Lower-case name, as in summary.json.
    pub fn name(self) -> &'static str {
        match self {
            FaultCause::Other => "other",
            FaultCause::Setup => "setup",
            FaultCause::Timeout => "timeout",
            FaultCause::Ipc => "ipc",
            FaultCause::Model => "model",
            FaultCause::Controller => "controller",
            FaultCause::Reference => "reference",
            FaultCause::DeviceLink => "device-link",
            FaultCause::Panic => "panic",
            FaultCause::Killed => "killed",
            FaultCause::Unknown(_) => "unknown",
        }
    }
}

impl std::fmt::Display for FaultCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultCause::Unknown(code) => write!(f, "unknown ({code})"),
            known => f.write_str(known.name()),
        }
    }
}

/// Why a handshake did not complete.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A process's ports found no partner in time.
    #[error(
        "{role}: not every port was connected within {timeout_ms} ms (is every process of the run started?)"
    )]
    NotConnected {
        /// The waiting process.
        role: ProcessRole,
        /// The configured time-out.
        timeout_ms: u128,
    },
    /// The launcher sent no Start in time.
    #[error("{role}: no start message within {timeout_ms} ms")]
    NoStart {
        /// The waiting process.
        role: ProcessRole,
        /// The configured time-out.
        timeout_ms: u128,
    },
    /// Some processes never reported Ready (launcher side).
    #[error("{} did not report ready within {timeout_ms} ms", names(missing))]
    NotReady {
        /// The roles that did not report.
        missing: Vec<ProcessRole>,
        /// The configured time-out.
        timeout_ms: u128,
    },
}

fn names(roles: &[ProcessRole]) -> String {
    let names: Vec<String> = roles.iter().map(|r| format!("the {r} process")).collect();
    names.join(", ")
}

/// How a handshake ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handshake {
    /// Start received: run.
    Started,
    /// Stop, or a termination signal, came first: exit without running.
    Stopped,
}

/// A process's side of the protocol.
#[derive(Debug)]
pub struct ProcessControl {
    role: ProcessRole,
    control: Inlet<RunControl>,
    status: Outlet<RunControl>,
    seq: u64,
    stop_seen: bool,
}

impl ProcessControl {
    /// Subscribes to the launcher's control stream and opens the status stream.
    pub fn new(node: &RunNode, run: &RunServices, role: ProcessRole) -> Result<Self, IpcError> {
        Ok(Self {
            role,
            control: node.inlet(&run.control(), CONTROL_MESSAGES, WaitStrategy::Event)?,
            status: node.outlet(&run.status())?,
            seq: 0,
            stop_seen: false,
        })
    }

    fn send(&mut self, command: RunCommand, detail: u32) -> Result<(), IpcError> {
        self.status.send(RunControl::new(self.seq, command, self.role, detail))?;
        self.seq += 1;
        Ok(())
    }

    /// Waits until `connected()` holds (every port of the process has its partner) and the status
    /// stream has a reader, reports Ready, then waits for Start. Both waits are bounded by
    /// `timeout`; the stop flag ends them.
    ///
    /// The status reader is the launcher's on the launcher's host, which subscribes before it
    /// spawns anyone; on another host of a split run it is that host's gateway, whose threads
    /// open their ports in any order: a Ready sent before the gateway reads status would be
    /// lost (the stream keeps no history).
    pub fn handshake(
        &mut self,
        connected: impl Fn() -> bool,
        timeout: Duration,
        stop: &StopFlag,
    ) -> Result<Handshake, ControlError> {
        let timeout_ms = timeout.as_millis();
        let give_up = Instant::now() + timeout;
        while !(connected() && self.status.readers() > 0) {
            if stop.is_set() {
                return Ok(Handshake::Stopped);
            }
            if Instant::now() > give_up {
                return Err(ControlError::NotConnected { role: self.role, timeout_ms });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.send(RunCommand::Ready, 0)?;
        let give_up = Instant::now() + timeout;
        loop {
            if stop.is_set() {
                return Ok(Handshake::Stopped);
            }
            let now = Instant::now();
            if now > give_up {
                return Err(ControlError::NoStart { role: self.role, timeout_ms });
            }
            let wait = (give_up - now).min(Duration::from_millis(50));
            match self.control.receive_within(wait)?.and_then(|m| m.command()) {
                Some(RunCommand::Start) => return Ok(Handshake::Started),
                Some(RunCommand::Stop) => {
                    self.stop_seen = true;
                    return Ok(Handshake::Stopped);
                }
                _ => {}
            }
        }
    }

    /// Whether the launcher asked to stop. One non-blocking read: call it once per cycle.
    pub fn stop_requested(&mut self) -> bool {
        while !self.stop_seen {
            match self.control.try_receive() {
                Ok(Some(m)) => self.stop_seen = m.command() == Some(RunCommand::Stop),
                // A broken control stream means the launcher is gone: stop.
                Err(_) => self.stop_seen = true,
                Ok(None) => break,
            }
        }
        self.stop_seen
    }

    /// Tells the launcher this process failed (best effort: it is about to exit anyway).
    pub fn report_fault(&mut self, cause: FaultCause) {
        let _ = self.send(RunCommand::Fault, cause.code());
    }
}

/// The status-stream voice of a launcher on a host that does not conduct the run (`xneck run
/// --host`, not the plant's): a process of its host killed by a signal cannot send its Fault,
/// so the launcher sends it in its name, and the plant's host names the role.
#[derive(Debug)]
pub struct FaultRelay {
    status: Outlet<RunControl>,
    seq: u64,
    // Declared last: dropped after the port it created.
    _node: RunNode,
}

impl FaultRelay {
    /// Opens the status stream of `run` (this host's domain).
    pub fn new(run: &RunServices) -> Result<Self, IpcError> {
        let node = RunNode::new(run, "launcher-relay")?;
        Ok(Self { status: node.outlet(&run.status())?, seq: 0, _node: node })
    }

    /// Reports that `role` failed with `cause`.
    pub fn report(&mut self, role: ProcessRole, cause: FaultCause) -> Result<(), IpcError> {
        self.status.send(RunControl::new(self.seq, RunCommand::Fault, role, cause.code()))?;
        self.seq += 1;
        Ok(())
    }
}

/// The launcher's side of the protocol.
#[derive(Debug)]
pub struct Conductor {
    control: Outlet<RunControl>,
    status: Inlet<RunControl>,
    seq: u64,
    faults: Vec<(ProcessRole, FaultCause)>,
    // Declared last: dropped after the ports it created.
    _node: RunNode,
}

impl Conductor {
    /// Opens both streams of `run`; create it before spawning the processes, so no Ready is lost.
    pub fn new(run: &RunServices) -> Result<Self, IpcError> {
        let node = RunNode::new(run, "launcher")?;
        Ok(Self {
            status: node.inlet(&run.status(), CONTROL_MESSAGES, WaitStrategy::Event)?,
            control: node.outlet(&run.control())?,
            seq: 0,
            faults: Vec::new(),
            _node: node,
        })
    }

    fn send(&mut self, command: RunCommand) -> Result<(), IpcError> {
        self.control.send(RunControl::new(self.seq, command, ProcessRole::Launcher, 0))?;
        self.seq += 1;
        Ok(())
    }

    /// Waits until every role of `expected` reported Ready, or `timeout`, or `abandon()` (a
    /// child died, Ctrl-C) — then the error names the roles still missing.
    pub fn wait_ready(
        &mut self,
        expected: &[ProcessRole],
        timeout: Duration,
        mut abandon: impl FnMut() -> bool,
    ) -> Result<(), ControlError> {
        let mut missing = expected.to_vec();
        let give_up = Instant::now() + timeout;
        while !missing.is_empty() {
            if Instant::now() > give_up || abandon() {
                return Err(ControlError::NotReady { missing, timeout_ms: timeout.as_millis() });
            }
            if let Some(message) = self.status.receive_within(Duration::from_millis(20))? {
                self.note(&message);
                if message.command() == Some(RunCommand::Ready) {
                    missing.retain(|r| Some(*r) != message.sender());
                    if let Some(role) = message.sender() {
                        tracing::info!(process = %role, "ready");
                    }
                }
            }
        }
        Ok(())
    }

    fn note(&mut self, message: &RunControl) {
        if let (Some(RunCommand::Fault), Some(role)) = (message.command(), message.sender()) {
            tracing::error!(process = %role, cause = %FaultCause::from_code(message.detail), "fault");
            self.faults.push((role, FaultCause::from_code(message.detail)));
        }
    }

    /// Tells every process to begin.
    pub fn start(&mut self) -> Result<(), IpcError> {
        tracing::info!("start");
        self.send(RunCommand::Start)
    }

    /// Tells every process to leave its loop and exit.
    pub fn stop(&mut self) -> Result<(), IpcError> {
        tracing::info!("stop");
        self.send(RunCommand::Stop)
    }

    /// Faults reported so far (role, cause), reading any that are waiting.
    pub fn faults(&mut self) -> &[(ProcessRole, FaultCause)] {
        while let Ok(Some(message)) = self.status.try_receive() {
            self.note(&message);
        }
        &self.faults
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(tag: &str) -> RunServices {
        RunServices::new(&format!("ctl-{tag}-{}", std::process::id())).unwrap()
    }

    #[test]
    fn ready_start_stop_round_trip() {
        let services = run("rt");
        let mut conductor = Conductor::new(&services).unwrap();
        let s = services.clone();
        let process = std::thread::spawn(move || {
            let node = RunNode::new(&s, "plant").unwrap();
            let mut control = ProcessControl::new(&node, &s, ProcessRole::Plant).unwrap();
            let started = control.handshake(|| true, Duration::from_secs(10), &StopFlag::never()).unwrap();
            assert_eq!(started, Handshake::Started);
            while !control.stop_requested() {
                std::thread::sleep(Duration::from_millis(1));
            }
            control.report_fault(FaultCause::DeviceLink);
        });
        conductor.wait_ready(&[ProcessRole::Plant], Duration::from_secs(10), || false).unwrap();
        conductor.start().unwrap();
        conductor.stop().unwrap();
        process.join().unwrap();
        let give_up = Instant::now() + Duration::from_secs(5);
        while conductor.faults().is_empty() && Instant::now() < give_up {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(conductor.faults(), &[(ProcessRole::Plant, FaultCause::DeviceLink)]);
        drop(conductor);
        assert!(crate::ipc::finish_run(&services).is_empty());
    }

    #[test]
    fn ready_waits_for_a_reader_of_the_status_stream() {
        let services = run("late-reader");
        let s = services.clone();
        let process = std::thread::spawn(move || {
            let node = RunNode::new(&s, "controller").unwrap();
            let mut control = ProcessControl::new(&node, &s, ProcessRole::Controller).unwrap();
            control.handshake(|| true, Duration::from_secs(10), &StopFlag::never()).unwrap()
        });
        // Every port of the process has its partner, but no one reads its status yet (the
        // gateway of its host is still opening its ports): a Ready sent now would be lost.
        std::thread::sleep(Duration::from_millis(200));
        let mut conductor = Conductor::new(&services).unwrap();
        conductor.wait_ready(&[ProcessRole::Controller], Duration::from_secs(10), || false).unwrap();
        conductor.stop().unwrap();
        assert_eq!(process.join().unwrap(), Handshake::Stopped);
        drop(conductor);
        assert!(crate::ipc::finish_run(&services).is_empty());
    }

    #[test]
    fn fault_codes_round_trip_and_unknown_codes_decode() {
        for cause in FaultCause::KNOWN {
            assert_eq!(FaultCause::from_code(cause.code()), cause);
            assert_ne!(cause.code(), 0, "0 is success");
        }
        assert_eq!(FaultCause::from_code(0), FaultCause::Unknown(0));
        assert_eq!(FaultCause::from_code(u32::MAX), FaultCause::Unknown(u32::MAX));
        assert_eq!(FaultCause::Unknown(77).code(), 77);
    }

    #[test]
    fn fault_causes_serialize_in_kebab_case() {
        let json = serde_json::to_string(&[FaultCause::DeviceLink, FaultCause::Unknown(42)]).unwrap();
        assert_eq!(json, r#"["device-link",{"unknown":42}]"#);
        for cause in FaultCause::KNOWN {
            assert_eq!(serde_json::to_string(&cause).unwrap(), format!("\"{}\"", cause.name()));
        }
        let back: Vec<FaultCause> = serde_json::from_str(&json).unwrap();
        assert_eq!(back, [FaultCause::DeviceLink, FaultCause::Unknown(42)]);
    }

    #[test]
    fn a_missing_process_is_named() {
        let services = run("missing");
        let mut conductor = Conductor::new(&services).unwrap();
        let e = conductor
            .wait_ready(&[ProcessRole::Shaper], Duration::from_millis(100), || false)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "the shaper process did not report ready within 100 ms");
        drop(conductor);
        assert!(crate::ipc::finish_run(&services).is_empty());
    }

    #[test]
    fn unconnected_ports_time_out_with_the_role() {
        let services = run("unconnected");
        let node = RunNode::new(&services, "shaper").unwrap();
        let mut control = ProcessControl::new(&node, &services, ProcessRole::Shaper).unwrap();
        let e = control.handshake(|| false, Duration::from_millis(50), &StopFlag::never()).unwrap_err();
        assert!(matches!(e, ControlError::NotConnected { role: ProcessRole::Shaper, .. }), "{e}");
        drop((control, node));
        assert!(crate::ipc::finish_run(&services).is_empty());
    }
}
