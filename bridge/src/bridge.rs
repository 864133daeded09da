//! The bridge loop: device states in, `JointState` out; `TensionCommand` in, checked commands to
//! the device out. Bus-independent: the device is any [`DeviceLink`].
//!
//! One thread, following the protocol's rhythm: drain what the device sent (publishing each new
//! state), then wait for the controller's answer to the newest state (or the watchdog's
//! deadline) by the run's wait strategy, for at most one device period at a time, so states keep
//! being published while the controller is slow or silent, then wait for the device again.
//! Nothing here allocates, locks or logs per cycle (`tests/no_allocation.rs` drives
//! [`BridgeLoop::cycle`] over in-memory ports and counts; over the run's iceoryx2 ports the only
//! allocations are iceoryx2 0.10's, one `Rc` per sample it loans).
//!
//! - A state newer than the last published one is published (gaps counted); the same one again
//!   (device re-send or duplicate) re-sends the answer already given, if any, so a lost command
//!   cannot stall a lockstep device; an older one is counted and dropped.
//! - A command is forwarded only if its `seq` is newer than the last one, it answers the newest
//!   unanswered state, its tensions are finite, within [f_min, f_max] (or clamped) and slew
//!   limited. When it arrived goes into the next published state (`answer_received_ns`): with
//!   the answered state's `publish_stamp_ns`, the loop's round trip, as the sim plant stamps it.
//! - Host watchdog: a state unanswered for `watchdog_periods` device periods trips it: the safe
//!   tensions go out (answering that state, and every later one the controller leaves
//!   unanswered for half a period), until a valid command returns.

use crate::config::{BridgeSettings, ConfigError};
use crate::link::{DeviceCommand, DeviceLink, DeviceState, LinkCounters, LinkError};
use crate::protocol::{COMMAND_HOST_SAFE, CommandPayload, STATE_HELD_COMMAND, STATE_SAFE_MODE};
use serde::Serialize;
use std::ops::ControlFlow;
use std::time::{Duration, Instant};
use xneck_plant::guard::{Admission, Watchdog, WatchdogEvent};
use xneck_runtime::ipc::{IpcError, monotonic_ns};
use xneck_runtime::messages::{self, JointState, TensionCommand};
use xneck_runtime::realtime::RealtimeGranted;

/// Why the bridge stopped early.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Bad settings.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The device link failed for good.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// No controller connected in time.
    #[error("no controller connected to the tension-command stream within {timeout_ms} ms")]
    NoController {
        /// The configured time-out.
        timeout_ms: f64,
    },
    /// The device sent no state in time.
    #[error("no state from the device within {timeout_ms} ms of the first hello")]
    NoDevice {
        /// The configured time-out.
        timeout_ms: f64,
    },
}

/// A fault the bridge handled (the first one is kept in the report).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum BridgeFault {
    /// The controller left state `state_seq` unanswered past the watchdog; safe tensions went out.
    ControllerSilent {
        /// The unanswered state.
        state_seq: u64,
    },
    /// The device reported its own safe mode in state `state_seq`.
    DeviceSafeMode {
        /// The first state flagged.
        state_seq: u64,
    },
}

/// What one bridge run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BridgeReport {
    /// Datagrams, foreign sources and decode errors per kind, from the link.
    pub link: LinkCounters,
    /// Hellos sent before the first state.
    pub hellos_sent: u64,
    /// Valid states from the device.
    pub states_received: u64,
    /// States published as `JointState`.
    pub states_published: u64,
    /// States with the newest published `seq` again (re-sent or duplicated).
    pub states_duplicate: u64,
    /// States older than the newest published one (reordered).
    pub states_out_of_order: u64,
    /// Sequence numbers skipped between published states (states lost on the way).
    pub states_missing: u64,
    /// States with a joint count other than the configured one (dropped).
    pub states_wrong_joints: u64,
    /// Published states the device flagged as in its safe mode.
    pub states_device_safe_mode: u64,
    /// Commands received from the controller.
    pub commands_received: u64,
    /// Commands sent to the device (watchdog and re-sends not included).
    pub commands_forwarded: u64,
    /// Answers sent again because the device re-sent the state they answer.
    pub commands_retransmitted: u64,
    /// Commands whose `seq` was not newer than the previous one.
    pub commands_rejected_out_of_order: u64,
    /// Commands answering an older state, or one already answered.
    pub commands_rejected_stale: u64,
    /// Commands answering a state not published yet.
    pub commands_rejected_future: u64,
    /// Commands with a non-finite tension.
    pub commands_rejected_non_finite: u64,
    /// Commands outside [f_min, f_max] under the reject policy.
    pub commands_rejected_out_of_range: u64,
    /// Commands clipped to [f_min, f_max] under the clamp policy.
    pub commands_clamped: u64,
    /// Commands (watchdog ones included) changed by the slew limit.
    pub commands_slew_limited: u64,
    /// Times the host watchdog tripped.
    pub watchdog_trips: u64,
    /// Times valid commands returned after a trip.
    pub watchdog_recoveries: u64,
    /// Safe-tension commands the watchdog sent.
    pub safe_commands_sent: u64,
    /// The host watchdog was still tripped at the end.
    pub watchdog_tripped_at_end: bool,
    /// The first fault handled.
    pub fault: Option<BridgeFault>,
    /// `seq` of the last published state.
    pub last_state_seq: Option<u64>,
    /// Device time of the last published state (s).
    pub final_time_s: f64,
    /// Joint angles of the last published state (rad).
    pub final_alpha_rad: Vec<f64>,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
    /// Per device of a bus (a Dynamixel bus's servos and sensor boards, in read order): what
    /// the bus did; empty for a UDP device.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub servos: Vec<ServoCounters>,
}

/// What one device of a bus did over a run, named by its bus id.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ServoCounters {
    /// The device's bus id.
    pub id: u8,
    /// Its replies that did not come within their cycle.
    pub no_reply: u64,
    /// Its replies whose CRC failed.
    pub crc_errors: u64,
    /// Its replies that carried the Alert bit.
    pub alerts: u64,
}

/// The bridge's ports: those of the plant role (the command inlet is created first).
pub use xneck_runtime::process::PlantPorts as BridgePorts;

/// What a [`BridgeLoop`] cycle does with its ports: publish a state, take a command. The run's
/// are the iceoryx2 [`BridgePorts`]; a test can drive cycles over in-memory ones.
pub trait LoopPorts {
    /// Publishes `state` to the controller.
    fn publish_state(&self, state: JointState) -> Result<(), IpcError>;
    /// The oldest unread command, without waiting.
    fn try_take_command(&self) -> Result<Option<TensionCommand>, IpcError>;
    /// The next command, waiting up to `timeout` (by the run's wait strategy).
    fn take_command_within(&self, timeout: Duration) -> Result<Option<TensionCommand>, IpcError>;
}

impl LoopPorts for BridgePorts {
    fn publish_state(&self, state: JointState) -> Result<(), IpcError> {
        self.states.send(state)
    }

    fn try_take_command(&self) -> Result<Option<TensionCommand>, IpcError> {
        self.commands.try_receive()
    }

    fn take_command_within(&self, timeout: Duration) -> Result<Option<TensionCommand>, IpcError> {
        self.commands.receive_within(timeout)
    }
}

/// The newest published state still waiting for its answer.
#[derive(Debug, Clone, Copy)]
struct Pending {
    seq: u64,
    /// When the oldest state unanswered since the last forwarded command was published.
    first_at: Instant,
    /// When this one was published.
    latest_at: Instant,
}

#[derive(Debug)]
struct Bridge<'a> {
    settings: &'a BridgeSettings,
    report: BridgeReport,
    newest: Option<DeviceState>,
    pending: Option<Pending>,
    last_sent: Option<DeviceCommand>,
    last_controller_seq: Option<u64>,
    next_wire_seq: u64,
    watchdog: Watchdog,
    /// When the answer to the newest state came (0: none yet): stamped into the next state.
    answer_received_ns: u64,
}

impl Bridge<'_> {
    fn on_state(
        &mut self,
        s: &DeviceState,
        link: &mut impl DeviceLink,
        ports: &impl LoopPorts,
    ) -> Result<(), BridgeError> {
        let r = &mut self.report;
        r.states_received += 1;
        if s.state.joints as usize != self.settings.joints {
            r.states_wrong_joints += 1;
            return Ok(());
        }
        let last = self.newest.map(|n| n.seq);
        match last {
            Some(last) if s.seq < last => r.states_out_of_order += 1,
            Some(last) if s.seq == last => {
                r.states_duplicate += 1;
                if let Some(answer) = self.last_sent.filter(|c| c.command.state_seq == s.seq) {
                    link.send_command(&answer)?;
                    r.commands_retransmitted += 1;
                }
            }
            _ => {
                r.states_missing += last.map_or(0, |l| s.seq - l - 1);
                self.publish(s, ports)?;
                let now = Instant::now();
                let first_at = self.pending.map_or(now, |p| p.first_at);
                self.pending = Some(Pending { seq: s.seq, first_at, latest_at: now });
                self.newest = Some(*s);
            }
        }
        Ok(())
    }

    fn publish(&mut self, s: &DeviceState, ports: &impl LoopPorts) -> Result<(), IpcError> {
        let j = s.state.joints as usize;
        let mut msg = JointState::new(
            s.seq,
            s.device_time_ns as f64 * 1e-9,
            &s.state.alpha_rad[..j],
            &s.state.alpha_dot_rad_s[..j],
            s.state.tension_n,
        );
        if s.state.flags & STATE_HELD_COMMAND != 0 {
            msg.flags |= messages::STATE_HELD_COMMAND;
        }
        if s.state.flags & STATE_SAFE_MODE != 0 {
            msg.flags |= messages::STATE_SAFE_MODE;
            self.report.states_device_safe_mode += 1;
            self.report.fault.get_or_insert(BridgeFault::DeviceSafeMode { state_seq: s.seq });
        }
        msg.answer_received_ns = std::mem::take(&mut self.answer_received_ns);
        msg.publish_stamp_ns = monotonic_ns();
        ports.publish_state(msg)?;
        self.report.states_published += 1;
        Ok(())
    }

    fn on_command(&mut self, c: &TensionCommand, link: &mut impl DeviceLink) -> Result<(), BridgeError> {
        let received_ns = monotonic_ns();
        let r = &mut self.report;
        r.commands_received += 1;
        if self.last_controller_seq.is_some_and(|l| c.seq <= l) {
            r.commands_rejected_out_of_order += 1;
            return Ok(());
        }
        self.last_controller_seq = Some(c.seq);
        let newest = self.newest.map(|n| n.seq);
        if newest.is_none_or(|n| c.state_seq > n) {
            r.commands_rejected_future += 1;
            return Ok(());
        }
        let Some(pending) = self.pending.filter(|p| p.seq == c.state_seq) else {
            r.commands_rejected_stale += 1;
            return Ok(());
        };
        let admission = self.settings.limits.admit(c.tension_n);
        match admission {
            Admission::NonFinite => r.commands_rejected_non_finite += 1,
            Admission::OutOfRange => r.commands_rejected_out_of_range += 1,
            Admission::Clamped(_) => r.commands_clamped += 1,
            Admission::Accepted(_) => {}
        }
        let Some(f) = admission.tensions() else { return Ok(()) };
        self.send(pending.seq, f, 0, link)?;
        self.report.commands_forwarded += 1;
        self.answer_received_ns = received_ns;
        if self.watchdog.answered() == WatchdogEvent::Recovered {
            tracing::info!(
                state_seq = pending.seq,
                "host watchdog recovered: safe mode left, commands forwarded again"
            );
        }
        Ok(())
    }

    /// The watchdog's deadline passed for `pending`: safe tensions answer it.
    fn on_silence(&mut self, pending: Pending, link: &mut impl DeviceLink) -> Result<(), BridgeError> {
        if !self.watchdog.tripped() {
            // The deadline was the whole limit after the oldest unanswered state.
            self.watchdog.missed_periods(self.watchdog.limit());
            self.report.fault.get_or_insert(BridgeFault::ControllerSilent { state_seq: pending.seq });
            tracing::warn!(
                state_seq = pending.seq,
                missed_periods = self.watchdog.limit(),
                "host watchdog tripped: safe mode entered"
            );
        }
        self.send(pending.seq, self.settings.safe_tension_n, COMMAND_HOST_SAFE, link)?;
        self.report.safe_commands_sent += 1;
        Ok(())
    }

    /// Slew-limits `f` against the last tensions sent (or the newest measured ones) and sends it.
    fn send(
        &mut self,
        state_seq: u64,
        mut f: [f64; 2],
        flags: u32,
        link: &mut impl DeviceLink,
    ) -> Result<(), BridgeError> {
        let from = match (self.last_sent, self.newest) {
            (Some(c), _) => c.command.tension_n,
            (None, Some(s)) => s.state.tension_n,
            (None, None) => f,
        };
        if let Some(limited) = self.settings.limits.slew(from, f, self.settings.device_period.as_secs_f64()) {
            self.report.commands_slew_limited += 1;
            f = limited;
        }
        let command = DeviceCommand {
            seq: self.next_wire_seq,
            command: CommandPayload { state_seq, tension_n: f, flags },
        };
        self.next_wire_seq += 1;
        link.send_command(&command)?;
        self.last_sent = Some(command);
        self.pending = None;
        Ok(())
    }

    fn deadline(&self, p: &Pending) -> Instant {
        let period = self.settings.device_period;
        if self.watchdog.tripped() {
            p.latest_at + period / 2
        } else {
            p.first_at + period * self.watchdog.limit()
        }
    }
}

/// Bridges `link` to `ports` until `stop()`, or until the device has been silent for the idle
/// time-out after its first state. `stop` is polled at least once per device period.
pub fn run<L: DeviceLink>(
    settings: &BridgeSettings,
    link: &mut L,
    ports: &BridgePorts,
    mut stop: impl FnMut() -> bool,
) -> Result<BridgeReport, BridgeError> {
    if !ports.wait_connected(true, settings.connect_timeout, &mut stop) {
        return Err(BridgeError::NoController { timeout_ms: settings.connect_timeout.as_secs_f64() * 1e3 });
    }
    let mut bridge = BridgeLoop::new(settings, link);
    while !stop() {
        if bridge.cycle(link, ports)?.is_break() {
            break;
        }
    }
    Ok(bridge.finish(link))
}

/// The bridge loop between two cycles: [`run`] is [`BridgeLoop::new`] once the ports are
/// connected, [`BridgeLoop::cycle`] until `stop()` or the idle time-out, then
/// [`BridgeLoop::finish`]. Public so that a test can drive single cycles over any
/// [`DeviceLink`] and [`LoopPorts`].
#[derive(Debug)]
pub struct BridgeLoop<'a> {
    b: Bridge<'a>,
    period_us: u32,
    started: Instant,
    next_hello: Instant,
    /// The link's received-packet count when it last changed, and when.
    heard: (u64, Instant),
    /// The device is lost after a watchdog's worth of silent periods, restored by its next packet.
    lost_after: Duration,
    link_lost: bool,
    /// While idle, wake this often to look at `stop` and the timers.
    slice: Duration,
}

impl<'a> BridgeLoop<'a> {
    /// A loop starting now, before the first hello, over `link` (read for its counters only).
    pub fn new(settings: &'a BridgeSettings, link: &impl DeviceLink) -> Self {
        let b = Bridge {
            settings,
            report: BridgeReport::default(),
            newest: None,
            pending: None,
            last_sent: None,
            last_controller_seq: None,
            next_wire_seq: 0,
            watchdog: Watchdog::new(settings.watchdog_periods),
            answer_received_ns: 0,
        };
        let started = Instant::now();
        Self {
            b,
            period_us: (settings.device_period.as_micros()).min(u32::MAX as u128) as u32,
            started,
            next_hello: started,
            heard: (link.counters().packets_received, started),
            lost_after: settings.device_period * settings.watchdog_periods,
            link_lost: false,
            slice: settings.device_period.max(Duration::from_millis(1)).min(Duration::from_millis(10)),
        }
    }

    /// One cycle: the link's liveness and the hellos; every state the device sent (each new one
    /// published); then, with a state waiting for its answer, the controller's command (guarded
    /// and sent to the device) or, past the watchdog's deadline, the safe tensions, waiting for
    /// at most one slice; with none waiting, the commands nobody waits for, then the device's
    /// next state, waiting for at most one slice. `Break` once the device has been silent for
    /// the idle time-out. Allocates nothing itself (see the module documentation).
    pub fn cycle(
        &mut self,
        link: &mut impl DeviceLink,
        ports: &impl LoopPorts,
    ) -> Result<ControlFlow<()>, BridgeError> {
        let (settings, b) = (self.b.settings, &mut self.b);
        let now = Instant::now();
        let received = link.counters().packets_received;
        if received != self.heard.0 {
            if std::mem::take(&mut self.link_lost) {
                tracing::info!(silent_ms = (now - self.heard.1).as_secs_f64() * 1e3, "device link restored");
            }
            self.heard = (received, now);
        } else if b.newest.is_some() && !self.link_lost && now - self.heard.1 > self.lost_after {
            self.link_lost = true;
            tracing::warn!(silent_ms = (now - self.heard.1).as_secs_f64() * 1e3, "device link lost");
        }
        if b.newest.is_none() {
            if now >= self.next_hello {
                link.send_hello(settings.joints as u8, self.period_us)?;
                b.report.hellos_sent += 1;
                self.next_hello = now + settings.hello_interval;
            }
            if now - self.started > settings.connect_timeout {
                return Err(BridgeError::NoDevice {
                    timeout_ms: settings.connect_timeout.as_secs_f64() * 1e3,
                });
            }
        } else if now - self.heard.1 > settings.idle_timeout {
            return Ok(ControlFlow::Break(()));
        }
        while let Some(s) = link.poll_state(Duration::ZERO)? {
            b.on_state(&s, link, ports)?;
        }
        match b.pending {
            Some(p) => {
                let deadline = b.deadline(&p);
                let now = Instant::now();
                if now >= deadline {
                    b.on_silence(p, link)?;
                } else if let Some(c) = ports.take_command_within(deadline.min(now + self.slice) - now)? {
                    b.on_command(&c, link)?;
                }
            }
            None => {
                // Answers nobody waits for (late, repeated) are counted here.
                while let Some(c) = ports.try_take_command()? {
                    b.on_command(&c, link)?;
                }
                let wait = if b.newest.is_none() {
                    self.next_hello.saturating_duration_since(now).min(self.slice)
                } else {
                    self.slice
                };
                if let Some(s) = link.poll_state(wait)? {
                    b.on_state(&s, link, ports)?;
                }
            }
        }
        Ok(ControlFlow::Continue(()))
    }

    /// The run's report, with the link's counters.
    pub fn finish(self, link: &impl DeviceLink) -> BridgeReport {
        let b = self.b;
        let mut report = b.report;
        report.link = link.counters();
        report.watchdog_trips = b.watchdog.trips();
        report.watchdog_recoveries = b.watchdog.recoveries();
        report.watchdog_tripped_at_end = b.watchdog.tripped();
        if let Some(s) = b.newest {
            report.last_state_seq = Some(s.seq);
            report.final_time_s = s.device_time_ns as f64 * 1e-9;
            report.final_alpha_rad = s.state.alpha_rad[..s.state.joints as usize].to_vec();
        }
        report
    }
}
