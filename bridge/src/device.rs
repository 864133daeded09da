//! The fake device: the simulated arm ([`ArmPlant`]) behind the UDP protocol, as a real
//! prototype's drive computer would be, with seeded impairments on what it sends and receives.
//!
//! - Lockstep: state k goes out, the device waits for a command answering k, holds it over one
//!   period, sends k+1. No answer within `resend_timeout_ms`: state k goes out again (a lost
//!   packet does not stall the run). The floating-point operations are the sim plant's, and f64
//!   values cross the wire unchanged, so results match the sim plant bit for bit.
//! - Real time: the device is the clock; tick k at start + k·period applies the newest valid
//!   command that arrived (answering any state up to k−1), else holds the last one.
//! - Watchdog (the plant's, `xneck_plant::guard::Watchdog`): `watchdog_periods` periods without
//!   a valid command (lockstep: re-sends of one state) switch to `safe_tension_n` and flag safe
//!   mode in every state; while in safe mode a lockstep device steps after each unanswered
//!   re-send period. A valid command ends it.

use crate::config::{ConfigError, broken, check_ms};
use crate::impair::{Impairer, Impairment, ImpairmentCounts};
use crate::link::PeerSocket;
use crate::protocol::{
    DecodeCounters, DecodeError, MAX_PACKET_BYTES, Packet, Payload, Role, STATE_HELD_COMMAND,
    STATE_SAFE_MODE, StatePayload,
};
use serde::{Deserialize, Serialize};
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};
use xneck_common::{ArmParams, TendonArm, TendonVector};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{Pacing, PlantConfig, PlantModel};
use xneck_plant::guard::{Watchdog, WatchdogEvent};
use xneck_plant::sensors::Sensors;
use xneck_runtime::realtime::RealtimeGranted;

/// Settings of the fake device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FakeDeviceConfig {
    /// The simulated arm, run as the sim plant runs it (its rules apply): `joints`, `pacing`,
    /// `rate_hz`, `step_s`, `duration_s`, `initial_tension_n`; the device watchdog's
    /// `watchdog_periods` (lockstep: re-sends of one state) and `safe_tension_n`; `realtime`.
    /// `model` must be the arm and `open_loop_tension_n` unset; the other keys play no part here
    /// (the bridge checks the commands). Default: the sim plant's defaults.
    pub plant: PlantConfig,
    /// Local IP address to bind. Default `127.0.0.1`.
    pub bind_address: String,
    /// Local UDP port (1..=65535). Default 47001.
    pub port: u16,
    /// The bridge, `ip:port`; datagrams from anywhere else are dropped. Default `127.0.0.1:47000`.
    pub host_address: String,
    /// Longest wait for the host's first hello (ms). Default 10000; (0, 3600000].
    pub host_timeout_ms: f64,
    /// Lockstep: re-send the current state after this long without its answer (ms). Default 20;
    /// (0, 3600000].
    pub resend_timeout_ms: f64,
    /// Seed of every impairment decision. Default 0.
    pub seed: u64,
    /// Impairments of what the device sends. Default none.
    pub impair_send: Impairment,
    /// Impairments of what the device receives. Default none.
    pub impair_receive: Impairment,
}

impl Default for FakeDeviceConfig {
    fn default() -> Self {
        Self {
            plant: PlantConfig::default(),
            bind_address: "127.0.0.1".into(),
            port: 47001,
            host_address: "127.0.0.1:47000".into(),
            host_timeout_ms: 10_000.0,
            resend_timeout_ms: 20.0,
            seed: 0,
            impair_send: Impairment::default(),
            impair_receive: Impairment::default(),
        }
    }
}

impl FakeDeviceConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.plant.validate()?;
        if self.plant.model != PlantModel::Arm {
            return Err(broken(
                "model",
                "must be \"arm\" (the device simulates the tendon arm)",
                "flexible-load",
            ));
        }
        if let Some(f) = self.plant.open_loop_tension_n {
            return Err(broken(
                "open_loop_tension_n",
                "must be unset (the device applies the host's commands)",
                f[0],
            ));
        }
        self.bind_socket()?;
        if self.port == 0 {
            return Err(broken("port", "must be 1..=65535 (the host sends to it)", self.port));
        }
        self.host_socket()?;
        check_ms("host_timeout_ms", self.host_timeout_ms)?;
        check_ms("resend_timeout_ms", self.resend_timeout_ms)?;
        for (section, imp) in [("impair_send", &self.impair_send), ("impair_receive", &self.impair_receive)] {
            // The section names the direction, the value the key within it.
            imp.validate().map_err(|e| broken(section, e.rule, format!("{} = {}", e.field, e.value)))?;
        }
        Ok(())
    }

    /// The local socket address.
    pub fn bind_socket(&self) -> Result<SocketAddr, ConfigError> {
        let ip: IpAddr = self
            .bind_address
            .parse()
            .map_err(|_| broken("bind_address", "must be an IP address", &self.bind_address))?;
        Ok(SocketAddr::new(ip, self.port))
    }

    /// The host's socket address.
    pub fn host_socket(&self) -> Result<SocketAddr, ConfigError> {
        match self.host_address.parse::<SocketAddr>() {
            Ok(a) if a.port() != 0 => Ok(a),
            _ => Err(broken("host_address", "must be ip:port with a port 1..=65535", &self.host_address)),
        }
    }
}

/// Why the fake device stopped early.
#[derive(Debug, thiserror::Error)]
pub enum FakeDeviceError {
    /// Bad settings.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The model refused its parameters or found no initial equilibrium.
    #[error(transparent)]
    Model(#[from] xneck_common::ModelError),
    /// The socket failed.
    #[error("fake device socket: {0}")]
    Io(#[from] std::io::Error),
    /// No hello from the host in time.
    #[error("no hello from the host within {timeout_ms} ms")]
    NoHost {
        /// The configured time-out.
        timeout_ms: f64,
    },
    /// The host expects another joint count.
    #[error("the host expects {host} joints, the device has {device}")]
    JointMismatch {
        /// In the host's hello.
        host: u8,
        /// Configured here.
        device: usize,
    },
}

/// The impairments injected, per direction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct InjectedImpairments {
    /// On what the device sent.
    pub send: ImpairmentCounts,
    /// On what the device received.
    pub receive: ImpairmentCounts,
}

/// What one fake-device run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FakeDeviceReport {
    /// Distinct states sent (0..=ticks).
    pub states_sent: u64,
    /// Lockstep: states sent again after the re-send time-out.
    pub states_resent: u64,
    /// Hellos from the host.
    pub hellos_received: u64,
    /// Valid commands received.
    pub commands_received: u64,
    /// Commands applied (each one held over one period).
    pub commands_applied: u64,
    /// Real time: commands applied that answered an earlier state than the newest.
    pub late_commands_applied: u64,
    /// Commands whose `seq` was not newer than the last one (duplicates, reordered, re-sent).
    pub commands_out_of_order: u64,
    /// Commands answering an older state than the one waited for (lockstep), or superseded.
    pub commands_stale: u64,
    /// Commands answering a state not sent yet.
    pub commands_future: u64,
    /// Commands with a negative tension.
    pub commands_rejected: u64,
    /// Lockstep: whether the final state got its answer (nothing is applied after it).
    pub final_state_answered: bool,
    /// Datagrams that failed to decode, per kind.
    pub decode_errors: DecodeCounters,
    /// Valid packets of a type a host does not send.
    pub unexpected_messages: u64,
    /// Datagrams from anyone but the host (dropped).
    pub foreign_packets: u64,
    /// Sends the operating system refused.
    pub send_errors: u64,
    /// Real time: ticks without a new valid command (previous command held).
    pub deadline_misses: u64,
    /// Times the device watchdog switched to safe tensions.
    pub watchdog_trips: u64,
    /// Times valid commands ended safe mode.
    pub watchdog_recoveries: u64,
    /// Periods stepped with the safe tensions.
    pub safe_mode_ticks: u64,
    /// What the impairments did.
    pub injected: InjectedImpairments,
    /// Final simulated time (s).
    pub final_time_s: f64,
    /// Final joint angles (rad).
    pub final_alpha_rad: Vec<f64>,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
}

/// The device's socket with its two impairers.
struct Wire {
    socket: PeerSocket,
    send: Impairer,
    receive: Impairer,
}

impl Wire {
    fn send(&mut self, packet: &Packet) -> std::io::Result<()> {
        let n = self.socket.encode(packet);
        let now = Instant::now();
        self.send.push(now, &self.socket.outbox[..n]);
        self.flush(now)
    }

    /// Sends every copy whose added latency has passed.
    fn flush(&mut self, now: Instant) -> std::io::Result<()> {
        while let Some(n) = self.send.pop_due(now, &mut self.socket.outbox) {
            self.socket.send_outbox(n)?;
        }
        Ok(())
    }

    /// Serves the link until `until`: due sends go out, received datagrams pass the receive
    /// impairments and are handed to `on_packet`, which ends the wait early by returning true.
    fn serve(
        &mut self,
        until: Instant,
        mut on_packet: impl FnMut(Result<Packet, DecodeError>) -> bool,
    ) -> std::io::Result<bool> {
        loop {
            let now = Instant::now();
            self.flush(now)?;
            let mut packet = [0u8; MAX_PACKET_BYTES];
            while let Some(n) = self.receive.pop_due(now, &mut packet) {
                if on_packet(Packet::decode(&packet[..n])) {
                    return Ok(true);
                }
            }
            let mut got = false;
            while let Some(datagram) = self.socket.try_receive()? {
                // Oversized datagrams are cut to the largest packet's size: still refused.
                self.receive.push(now, &datagram[..datagram.len().min(MAX_PACKET_BYTES)]);
                got = true;
            }
            if got {
                continue;
            }
            if now >= until {
                return Ok(false);
            }
            let wake = [self.send.next_release(), self.receive.next_release()]
                .into_iter()
                .flatten()
                .fold(until, Instant::min);
            self.socket.wait_readable(wake.saturating_duration_since(now))?;
        }
    }

    /// Sends what the impairments still hold, waiting out their latency.
    fn drain(&mut self) -> std::io::Result<()> {
        self.send.release_held(Instant::now());
        while let Some(due) = self.send.next_release() {
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
            self.flush(Instant::now())?;
        }
        Ok(())
    }
}

/// Bookkeeping of the commands received.
struct Commands {
    last_seq: Option<u64>,
    report: FakeDeviceReport,
}

impl Commands {
    /// Sorts one received packet while state `current` is the newest sent; returns the tensions
    /// and answered state of a valid command.
    fn sort(&mut self, packet: Result<Packet, DecodeError>, current: u64) -> Option<(TendonVector, u64)> {
        let r = &mut self.report;
        let packet = match packet {
            Ok(p) => p,
            Err(e) => {
                r.decode_errors.count(e);
                return None;
            }
        };
        let command = match packet.payload {
            Payload::Command(c) => c,
            Payload::Hello(h) if h.role == Role::Host => {
                r.hellos_received += 1;
                return None;
            }
            _ => {
                r.unexpected_messages += 1;
                return None;
            }
        };
        r.commands_received += 1;
        if self.last_seq.is_some_and(|l| packet.seq <= l) {
            r.commands_out_of_order += 1;
            return None;
        }
        self.last_seq = Some(packet.seq);
        if command.state_seq > current {
            r.commands_future += 1;
            return None;
        }
        if command.tension_n.iter().any(|f| *f < 0.0) {
            r.commands_rejected += 1;
            return None;
        }
        Some((TendonVector::new(command.tension_n[0], command.tension_n[1]), command.state_seq))
    }
}

/// Whether `event` is a trip of the device watchdog at state `seq`, which is then logged.
fn logged_trip(event: WatchdogEvent, seq: u64) -> bool {
    let tripped = event == WatchdogEvent::Tripped;
    if tripped {
        tracing::warn!(seq, "device watchdog tripped: safe mode entered");
    }
    tripped
}

/// Runs the device on `socket` (already bound) for `config.plant.duration_s` of simulated time,
/// talking to the host at `host`. `stop` is polled at least once per period.
pub fn run<const N: usize>(
    config: &FakeDeviceConfig,
    params: ArmParams,
    socket: UdpSocket,
    host: SocketAddr,
    mut stop: impl FnMut() -> bool,
) -> Result<FakeDeviceReport, FakeDeviceError> {
    config.validate()?;
    let plant_config = &config.plant;
    let arm = TendonArm::<N>::new(params)?;
    let initial = TendonVector::from(plant_config.initial_tension_n);
    let (mut plant, _) = ArmPlant::at_equilibrium(arm, &initial)?;
    let safe = TendonVector::from(plant_config.safe_tension_n);
    let mut wire = Wire {
        socket: PeerSocket::new(socket, host)?,
        // Two streams from one seed, so changing one direction's settings leaves the other's draws alone.
        send: Impairer::new(config.impair_send, config.seed),
        receive: Impairer::new(config.impair_receive, config.seed ^ 0x5EED_0FDE_C0DE),
    };
    let mut commands = Commands { last_seq: None, report: FakeDeviceReport::default() };
    let host_timeout = Duration::from_secs_f64(config.host_timeout_ms * 1e-3);
    let resend = Duration::from_secs_f64(config.resend_timeout_ms * 1e-3);
    let period = Duration::from_secs_f64(1.0 / plant_config.rate_hz);

    // Tick 0 waits for the host: state 0 must not go out before anyone listens.
    let mut hello = None;
    let give_up = Instant::now() + host_timeout;
    while hello.is_none() {
        if stop() || Instant::now() >= give_up {
            return Err(FakeDeviceError::NoHost { timeout_ms: config.host_timeout_ms });
        }
        let slice = (Instant::now() + Duration::from_millis(10)).min(give_up);
        wire.serve(slice, |p| match p {
            Ok(Packet { payload: Payload::Hello(h), .. }) if h.role == Role::Host => {
                hello = Some(h);
                true
            }
            other => commands.sort(other, 0).is_some(),
        })?;
    }
    if let Some(h) = hello
        && h.joints != 0
        && h.joints as usize != N
    {
        return Err(FakeDeviceError::JointMismatch { host: h.joints, device: N });
    }
    commands.report.hellos_received += 1;

    let substeps = plant_config.steps_per_tick();
    let ticks = plant_config.ticks();
    let start = Instant::now();
    let mut applied = initial;
    let mut watchdog = Watchdog::new(plant_config.watchdog_periods);
    let mut flags = 0;
    // The device's sensors: the encoders read every state sent, the tensions are recorded once
    // per tick (a re-sent state repeats its reading).
    let mut tension_sensor = Sensors::new(&plant_config.sensors).map_err(|e| {
        FakeDeviceError::Config(ConfigError { field: "sensors", rule: e.rule, value: e.value.to_string() })
    })?;
    let encoders = tension_sensor.clone();
    let send_state = |wire: &mut Wire, plant: &ArmPlant<N>, seq: u64, recorded: &TendonVector, flags: u32| {
        let s = plant.state();
        let alpha = encoders.alpha(&s.alpha);
        let state =
            StatePayload::new(flags, alpha.as_slice(), s.alpha_dot.as_slice(), [recorded[0], recorded[1]]);
        let stamp_ns = (plant.time_s() * 1e9).round() as u64;
        wire.send(&Packet { seq, stamp_ns, payload: Payload::State(state) })
    };
    let mut recorded = tension_sensor.tensions(&applied);
    send_state(&mut wire, &plant, 0, &recorded, flags)?;
    commands.report.states_sent += 1;
    let mut stopped = false;
    for seq in 0..=ticks {
        let last = seq == ticks;
        let mut answer = None;
        match plant_config.pacing {
            Pacing::Lockstep => {
                let mut resends = 0;
                loop {
                    let got = wire.serve(Instant::now() + resend, |p| match commands.sort(p, seq) {
                        Some((f, answers)) if answers == seq => {
                            answer = Some(f);
                            true
                        }
                        Some(_) => {
                            commands.report.commands_stale += 1;
                            false
                        }
                        None => false,
                    })?;
                    if got || stop() {
                        stopped = !got;
                        break;
                    }
                    resends += 1;
                    // Each unanswered re-send period is a missed period; once tripped, time goes
                    // on: one period per unanswered re-send period. Nothing follows the final
                    // state, so its silence trips nothing: it is re-sent up to the limit.
                    if last {
                        if resends >= watchdog.limit() {
                            break;
                        }
                    } else if watchdog.tripped() || logged_trip(watchdog.missed(), seq) {
                        break;
                    }
                    send_state(&mut wire, &plant, seq, &recorded, flags)?;
                    commands.report.states_resent += 1;
                }
            }
            Pacing::RealTime => {
                let tick = start + period * (seq as u32 + 1);
                let mut newest: Option<(TendonVector, u64)> = None;
                wire.serve(tick, |p| {
                    if let Some(valid) = commands.sort(p, seq) {
                        if newest.is_some() {
                            commands.report.commands_stale += 1;
                        }
                        newest = Some(valid);
                    }
                    false
                })?;
                if let Some((f, answers)) = newest {
                    answer = Some(f);
                    commands.report.late_commands_applied += u64::from(answers < seq);
                }
                stopped = stop();
            }
        }
        if last {
            commands.report.final_state_answered = answer.is_some();
            break;
        }
        if stopped {
            break;
        }
        flags = 0;
        match answer {
            Some(f) => {
                applied = f;
                commands.report.commands_applied += 1;
                if watchdog.answered() == WatchdogEvent::Recovered {
                    tracing::info!(seq, "device watchdog recovered: safe mode left, commands apply again");
                }
            }
            None => {
                // Lockstep gets here only tripped: the re-sends counted the missed periods.
                if plant_config.pacing == Pacing::RealTime {
                    commands.report.deadline_misses += 1;
                    flags |= STATE_HELD_COMMAND;
                    logged_trip(watchdog.missed(), seq);
                }
                if watchdog.tripped() {
                    applied = safe;
                }
            }
        }
        if watchdog.tripped() {
            flags |= STATE_SAFE_MODE;
            commands.report.safe_mode_ticks += 1;
        }
        for _ in 0..substeps {
            plant.step(&applied, plant_config.step_s);
        }
        recorded = tension_sensor.tensions(&applied);
        send_state(&mut wire, &plant, seq + 1, &recorded, flags)?;
        commands.report.states_sent += 1;
    }
    wire.drain()?;
    let mut report = commands.report;
    report.watchdog_trips = watchdog.trips();
    report.watchdog_recoveries = watchdog.recoveries();
    report.foreign_packets = wire.socket.foreign;
    report.send_errors = wire.socket.send_errors;
    report.injected = InjectedImpairments { send: wire.send.counts(), receive: wire.receive.counts() };
    report.final_time_s = plant.time_s();
    report.final_alpha_rad = plant.state().alpha.iter().copied().collect();
    Ok(report)
}
