//! [`DynamixelLink`]: the bridge's [`DeviceLink`] on a Dynamixel Protocol 2.0 bus, through the
//! `dynamixel2` crate's [`Bus`] on a `serial2` port.
//!
//! The crate writes every instruction (framing, stuffing, CRC-16) and serves the set-up's
//! pings and writes. Three things of 0.9.1 keep it off the cycle's reads (`docs/dynamixel.md`):
//! its reads wait through `serial2`, whose time-outs have millisecond resolution (a 0.7 ms wait
//! polls for 0 ms); its Sync/Bulk Read calls wait a flat 34 ms for each reply (one silent servo
//! would cost 34 periods at 1 kHz) and `bulk_read_cb` writes entry `i` at offset `i`, not `5·i`;
//! its unstuffing misses the pattern in `FF FF FF FD FD` (Present Velocity -1 before a Present
//! Position whose low byte is `FD`). So the cycle writes its read instructions with
//! [`Bus::write_instruction`] and reads the replies with this crate's
//! [`super::wire::Decoder`] (the crate's CRC) after a nanosecond `ppoll` against the cycle's
//! deadline.
//!
//! Lifecycle: [`DynamixelLink::open`] configures (ping every id, check its model number, torque
//! off, Return Delay Time, Operating Mode 0 = current, Bus Watchdog cleared and set, one Fast
//! Sync Read to see that every device answers it); the bridge's first hello activates (Torque
//! Enable); every cycle one Sync Write of Goal Current (whole units, rounded by each actuator's
//! [`CurrentQuantizer`], its residual cleared on activate and deactivate) and one Fast Sync
//! Read (or Sync Read) of the present block (126–135) from the actuators and the boards whose
//! registers lie in it, plus one Bulk Read of the other boards; [`DynamixelLink::deactivate`] (also on drop) writes
//! the safe tensions, then turns the torque off.
//!
//! Pacing: lockstep polls again as soon as a command is written (the fake bus steps its arm on
//! each Goal Current write); real time polls at start + k·period (the link is the clock), so a
//! slow cycle skips ticks (counted). State k carries tick k and time k·period. A servo silent
//! past the deadline, a reply with a bad CRC: counted per id, no state that cycle (the bridge's
//! watchdog decides). The Alert bit: Hardware Error Status read and decoded, the safe tensions
//! applied, torque off, [`LinkError::Fault`] naming the id. Nothing on the cycle allocates.

use super::config::{ActuatorConfig, DynamixelBridgeConfig, Quantity, SensorConfig, TensionLoopConfig};
use super::units::{CurrentQuantizer, TensionLoop, VelocityFilter, units_to_tension};
use super::wire::{BROADCAST, Decoder, FastBlock, FastBlocks, Frame, WireError, instruction, status_error};
use super::{
    BUS_WATCHDOG, CURRENT_CONTROL, GOAL_CURRENT, HARDWARE_ERROR_STATUS, OPERATING_MODE, PRESENT_BYTES,
    PRESENT_FIRST, RETURN_DELAY_TIME, TORQUE_ENABLE, hardware_fault,
};
use crate::MAX_JOINTS;
use crate::bridge::ServoCounters;
use crate::link::{DeviceCommand, DeviceLink, DeviceState, LinkCounters, LinkError};
use crate::protocol::StatePayload;
use dynamixel2::instructions::{SyncWriteData, instruction_id, packet_id};
use dynamixel2::{Bus, TransferError};
use nix::poll::{PollFd, PollFlags, ppoll};
use serde::Serialize;
use std::io::ErrorKind;
use std::os::fd::AsFd;
use std::time::{Duration, Instant};
use xneck_plant::config::Pacing;

/// Devices on one bus the link handles (two actuators and up to 14 boards).
pub const MAX_DEVICES: usize = 16;
/// Lockstep: how long the bus must stay silent after a failed cycle before the next read.
const QUIET: Duration = Duration::from_millis(20);
/// Bytes of the bus's read and write buffers (the largest cycle packet is far shorter).
const BUFFER: usize = 512;

/// Why the link could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum DynamixelError {
    /// Bad settings.
    #[error(transparent)]
    Config(#[from] super::config::BusConfigError),
    /// The serial port did not open.
    #[error("dynamixel: opening serial port {port}: {source}")]
    Open {
        /// The path.
        port: String,
        /// The system's answer.
        source: std::io::Error,
    },
    /// A configured id did not answer its ping.
    #[error("dynamixel: id {id} ({what}) did not answer a ping: {detail}")]
    MissingId {
        /// The id.
        id: u8,
        /// Actuator or sensor board.
        what: &'static str,
        /// What the bus said.
        detail: String,
    },
    /// A device answered with another model number than configured.
    #[error("dynamixel: id {id} is model {found}, the settings say {expected}")]
    WrongModel {
        /// The id.
        id: u8,
        /// Configured.
        expected: u16,
        /// Answered.
        found: u16,
    },
    /// A configuration write or read failed.
    #[error("dynamixel: id {id}: {step}: {detail}")]
    Configure {
        /// The id.
        id: u8,
        /// The step (e.g. "Operating Mode 0").
        step: &'static str,
        /// What the bus said.
        detail: String,
    },
    /// More devices than the link handles.
    #[error("dynamixel: {devices} devices on the bus, at most {MAX_DEVICES}")]
    TooManyDevices {
        /// Configured.
        devices: usize,
    },
}

/// Per-id counts of what the bus did, and the cycle's time split.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct BusCounters {
    /// The ids, in read order (actuators first); the arrays below are indexed alike.
    pub ids: [u8; MAX_DEVICES],
    /// Devices in use.
    pub devices: usize,
    /// Replies that did not come within the cycle's deadline (a damaged one counts as a CRC
    /// error only).
    pub no_reply: [u64; MAX_DEVICES],
    /// Replies whose CRC failed (charged to the id whose reply was due).
    pub crc_errors: [u64; MAX_DEVICES],
    /// Replies with the Alert bit.
    pub alerts: [u64; MAX_DEVICES],
    /// Replies with a status error (instruction refused).
    pub status_errors: u64,
    /// Cycles that produced a state.
    pub cycles: u64,
    /// Cycles that produced none (a reply missing or damaged).
    pub failed_cycles: u64,
    /// Real time: ticks skipped because a cycle started a period or more late.
    pub ticks_skipped: u64,
    /// Reads or writes the port refused (a closed pty, an unplugged adapter): treated as silence.
    pub io_errors: u64,
    /// Sum and largest time of the Sync Writes (ns, the port's write call).
    pub write_ns: (u64, u64),
    /// Sum and largest time of the present block's reads (ns, instruction to last reply).
    pub sync_read_ns: (u64, u64),
    /// Sum and largest time from the present block's read instruction to the first byte of
    /// its replies (ns: the instruction's wire time, the return delay and the port's latency).
    pub first_reply_ns: (u64, u64),
    /// Sum and largest time from a state to its command (ns: the bridge, the controller and
    /// back).
    pub answer_ns: (u64, u64),
    /// Sum and largest time of the Bulk Reads (ns).
    pub bulk_read_ns: (u64, u64),
    /// Sum and largest lateness of a real-time cycle's start past its tick (ns).
    pub start_late_ns: (u64, u64),
    /// The present block is read with Fast Sync Read (configured, and every device of it
    /// answered one at configure), else with Sync Read.
    pub fast_sync_read: bool,
}

impl BusCounters {
    fn slot(&self, id: u8) -> Option<usize> {
        self.ids[..self.devices].iter().position(|&i| i == id)
    }

    /// Every device's counts, in read order.
    pub fn servos(&self) -> Vec<ServoCounters> {
        (0..self.devices)
            .map(|s| ServoCounters {
                id: self.ids[s],
                no_reply: self.no_reply[s],
                crc_errors: self.crc_errors[s],
                alerts: self.alerts[s],
            })
            .collect()
    }

    /// Missing replies of `id`.
    pub fn no_reply_of(&self, id: u8) -> u64 {
        self.slot(id).map_or(0, |s| self.no_reply[s])
    }

    /// CRC errors charged to `id`.
    pub fn crc_errors_of(&self, id: u8) -> u64 {
        self.slot(id).map_or(0, |s| self.crc_errors[s])
    }
}

/// Waits until `port` has bytes to read or `deadline` passed; false on time-out. A hung-up
/// port (the fake bus gone, an adapter unplugged) is an error.
fn wait_readable(port: &dynamixel2::serial2::SerialPort, deadline: Instant) -> std::io::Result<bool> {
    let now = Instant::now();
    if now >= deadline {
        return Ok(false);
    }
    let mut fds = [PollFd::new(port.as_fd(), PollFlags::POLLIN)];
    match ppoll(&mut fds, Some((deadline - now).into()), None) {
        Ok(0) | Err(nix::errno::Errno::EINTR) => Ok(false),
        Ok(_) => {
            let revents = fds[0].revents().unwrap_or(PollFlags::empty());
            if revents.contains(PollFlags::POLLIN) {
                Ok(true)
            } else {
                Err(std::io::Error::new(ErrorKind::BrokenPipe, "serial port hung up"))
            }
        }
        Err(e) => Err(e.into()),
    }
}

fn add(acc: &mut (u64, u64), ns: u64) {
    acc.0 += ns;
    acc.1 = acc.1.max(ns);
}

/// One register of a sensor board, placed in the read data of its board.
#[derive(Debug, Clone)]
struct Placed {
    slot: usize,
    /// Byte offset of the register in its slot's read data.
    at: usize,
    sensor: SensorConfig,
}

/// The link (see the module documentation).
#[derive(Debug)]
pub struct DynamixelLink {
    bus: Bus<[u8; BUFFER], [u8; BUFFER]>,
    pacing: Pacing,
    period: Duration,
    reply_timeout: Duration,
    setup_timeout_ms: u32,
    joints: usize,
    /// Per tendon: the actuator and its slot.
    actuators: [(ActuatorConfig, usize); 2],
    /// Slots read by the Sync Read (the first `sync`), then by the Bulk Read, with its
    /// (address, count).
    bulk: [(u16, u16); MAX_DEVICES],
    sync: usize,
    sensors: Vec<Placed>,
    load_cells: bool,
    gains: TensionLoopConfig,
    loops: [TensionLoop; 2],
    saturated: [bool; 2],
    /// Goal Current's rounding per tendon (the residual carried between cycles).
    quantizers: [CurrentQuantizer; 2],
    /// Read data per slot, and whether it came this cycle.
    data: [[u8; 16]; MAX_DEVICES],
    got: [bool; MAX_DEVICES],
    /// A reply this cycle failed its CRC (counted there, not as missing).
    damaged: [bool; MAX_DEVICES],
    velocity: VelocityFilter<MAX_JOINTS>,
    measured_n: [f64; 2],
    safe_tension_n: [f64; 2],
    active: bool,
    /// Real time: when tick 0 was; lockstep: whether a read is due.
    start: Instant,
    read_due: bool,
    tick: u64,
    counters: LinkCounters,
    bus_counters: BusCounters,
    /// The status packets' decoder (the crate writes the instructions).
    decoder: Box<Decoder>,
    /// The slots the current read instruction addressed.
    slots: std::ops::Range<usize>,
    /// When the first bytes of the current read's replies came.
    first_byte: Option<Instant>,
    /// When the last state was made (its command is due).
    state_at: Option<Instant>,
}

/// The instruction that reads the present block.
fn present_read(fast: bool) -> u8 {
    if fast { instruction::FAST_SYNC_READ } else { instruction::SYNC_READ }
}

impl DynamixelLink {
    /// Opens `config.dynamixel.port` (retrying until it exists, for `open_timeout_ms`) and
    /// configures every device; nothing is enabled yet. The error names the id.
    pub fn open(config: &DynamixelBridgeConfig) -> Result<Self, DynamixelError> {
        config.validate()?;
        let settings = config.settings()?;
        let bus_config = &config.dynamixel;
        let devices = bus_config.actuators.len() + bus_config.boards().count();
        if devices > MAX_DEVICES {
            return Err(DynamixelError::TooManyDevices { devices });
        }
        let give_up = Instant::now() + Duration::from_millis(u64::from(bus_config.open_timeout_ms));
        let bus = loop {
            match Bus::open_with_buffers(&bus_config.port, bus_config.baud, [0u8; BUFFER], [0u8; BUFFER]) {
                Ok(bus) => break bus,
                Err(e) if e.kind() == ErrorKind::NotFound && Instant::now() < give_up => {
                    std::thread::sleep(Duration::from_millis(10))
                }
                Err(source) => return Err(DynamixelError::Open { port: bus_config.port.clone(), source }),
            }
        };
        let mut bus_counters = BusCounters::default();
        let mut push = |id: u8| {
            bus_counters.ids[bus_counters.devices] = id;
            bus_counters.devices += 1;
            bus_counters.devices - 1
        };
        let left = bus_config.actuator(0).expect("validated: a left actuator").clone();
        let right = bus_config.actuator(1).expect("validated: a right actuator").clone();
        let (ls, rs) = (push(left.id), push(right.id));
        let mut bulk = [(0u16, 0u16); MAX_DEVICES];
        let in_sync: Vec<(u8, u16)> =
            bus_config.boards().filter(|(id, _)| bus_config.in_sync_read(*id)).collect();
        let outside: Vec<(u8, u16)> =
            bus_config.boards().filter(|(id, _)| !bus_config.in_sync_read(*id)).collect();
        let mut sensors = Vec::new();
        for (id, _) in in_sync.iter().chain(&outside) {
            let slot = push(*id);
            let registers = bus_config.sensors.iter().filter(|s| s.id == *id);
            let first = if slot < 2 + in_sync.len() {
                PRESENT_FIRST
            } else {
                let first = registers.clone().map(|s| s.address).min().unwrap_or(0);
                let end = registers.clone().map(|s| s.end()).max().unwrap_or(0);
                bulk[slot] = (first, end - first);
                first
            };
            for s in registers {
                sensors.push(Placed { slot, at: usize::from(s.address - first), sensor: s.clone() });
            }
        }
        if bulk.iter().any(|(_, count)| *count > 16) {
            let id = bus_counters.ids[bulk.iter().position(|(_, c)| *c > 16).unwrap_or(0)];
            return Err(DynamixelError::Configure {
                id,
                step: "registers of one board",
                detail: "must lie within 16 bytes of each other".into(),
            });
        }
        let period = settings.device_period;
        let mut link = Self {
            bus,
            pacing: config.pacing,
            period,
            // Lockstep has no deadline of its own: a reply late past the cycle's time-out would
            // be taken for the next cycle's, so lockstep waits as long as at set-up.
            reply_timeout: match config.pacing {
                Pacing::Lockstep => Duration::from_millis(u64::from(bus_config.setup_timeout_ms)),
                Pacing::RealTime => Duration::from_micros(u64::from(bus_config.reply_timeout_us)),
            },
            setup_timeout_ms: bus_config.setup_timeout_ms,
            joints: settings.joints,
            actuators: [(left, ls), (right, rs)],
            bulk,
            sync: 2 + in_sync.len(),
            sensors,
            load_cells: bus_config.has_load_cells(),
            gains: bus_config.tension_loop.clone(),
            loops: [TensionLoop::default(); 2],
            saturated: [false; 2],
            quantizers: [CurrentQuantizer::new(bus_config.current_rounding); 2],
            data: [[0; 16]; MAX_DEVICES],
            got: [false; MAX_DEVICES],
            damaged: [false; MAX_DEVICES],
            velocity: VelocityFilter::new(period.as_secs_f64(), bus_config.velocity_cutoff_hz),
            measured_n: [0.0; 2],
            safe_tension_n: settings.safe_tension_n,
            active: false,
            start: Instant::now(),
            read_due: false,
            tick: 0,
            counters: LinkCounters::default(),
            bus_counters,
            decoder: Box::default(),
            slots: 0..0,
            first_byte: None,
            state_at: None,
        };
        link.configure(config)?;
        Ok(link)
    }

    fn configure(&mut self, config: &DynamixelBridgeConfig) -> Result<(), DynamixelError> {
        let c = &config.dynamixel;
        let setup = Duration::from_millis(u64::from(c.setup_timeout_ms));
        let expected: Vec<(u8, u16, &'static str)> = c
            .actuators
            .iter()
            .map(|a| (a.id, a.model, "actuator"))
            .chain(c.boards().map(|(id, model)| (id, model, "sensor board")))
            .collect();
        for &(id, model, what) in &expected {
            let found =
                self.ping(id, setup).map_err(|detail| DynamixelError::MissingId { id, what, detail })?;
            if found != model {
                return Err(DynamixelError::WrongModel { id, expected: model, found });
            }
        }
        let delay = (c.return_delay_us / 2) as u8;
        for &(id, _, what) in &expected {
            if what == "actuator" {
                self.write_u8(id, TORQUE_ENABLE, 0, "Torque Enable 0", setup)?;
            }
            self.write_u8(id, RETURN_DELAY_TIME, delay, "Return Delay Time", setup)?;
            if what == "actuator" {
                self.write_u8(id, OPERATING_MODE, CURRENT_CONTROL, "Operating Mode 0 (current)", setup)?;
                // 0 first: it clears a Bus Watchdog error latched before (a host that died).
                self.write_u8(id, BUS_WATCHDOG, 0, "Bus Watchdog 0 (clear)", setup)?;
                self.write_u8(id, BUS_WATCHDOG, (c.bus_watchdog_ms / 20) as u8, "Bus Watchdog", setup)?;
            }
        }
        if c.fast_sync_read {
            self.bus_counters.fast_sync_read = self.probe_fast_sync_read()?;
        }
        Ok(())
    }

    /// One Fast Sync Read of the present block at configure: whether every device of it
    /// answered (if not, the cycle reads with Sync Read; the counts are as before it).
    fn probe_fast_sync_read(&mut self) -> Result<bool, DynamixelError> {
        let counts = (self.bus_counters, self.counters);
        self.bus_counters.fast_sync_read = true;
        let deadline = Instant::now() + Duration::from_millis(u64::from(self.setup_timeout_ms));
        let answered = match self.present_instruction() {
            Ok(()) => self.collect_fast(deadline),
            Err(_) => Ok(false),
        };
        (self.bus_counters, self.counters) = counts;
        let answered = answered.map_err(|e| DynamixelError::Configure {
            id: match e {
                LinkError::Fault { id, .. } => id,
                _ => self.bus_counters.ids[0],
            },
            step: "Fast Sync Read of the present block",
            detail: e.to_string(),
        })?;
        if !answered {
            self.drain();
            tracing::warn!(
                "dynamixel: a device did not answer Fast Sync Read; the cycle reads with Sync Read"
            );
        }
        Ok(answered)
    }

    /// Writes the read instruction of the present block (Fast Sync Read or Sync Read) to the
    /// actuators and the boards in it; the decoder is cleared for its replies.
    fn present_instruction(&mut self) -> Result<(), dynamixel2::WriteError> {
        let (ids, sync) = (self.bus_counters.ids, self.sync);
        let fast = self.bus_counters.fast_sync_read;
        self.bus.write_instruction(packet_id::BROADCAST, present_read(fast), 4 + sync, |b| {
            b[..2].copy_from_slice(&PRESENT_FIRST.to_le_bytes());
            b[2..4].copy_from_slice(&PRESENT_BYTES.to_le_bytes());
            b[4..4 + sync].copy_from_slice(&ids[..sync]);
        })?;
        self.counters.packets_sent += 1;
        self.decoder.clear();
        self.slots = 0..sync;
        self.first_byte = None;
        Ok(())
    }

    /// Pings `id`; its model number.
    fn ping(&mut self, id: u8, timeout: Duration) -> Result<u16, String> {
        self.bus.write_instruction(id, instruction_id::PING, 0, |_| ()).map_err(|e| e.to_string())?;
        self.counters.packets_sent += 1;
        let r =
            self.bus.read_status_response_deadline(Instant::now() + timeout).map_err(|e| e.to_string())?;
        self.counters.packets_received += 1;
        let p = r.parameters();
        if r.packet_id() != id || p.len() != 3 {
            return Err(format!("a reply from id {} with {} parameters", r.packet_id(), p.len()));
        }
        Ok(u16::from_le_bytes([p[0], p[1]]))
    }

    fn write_u8(
        &mut self,
        id: u8,
        address: u16,
        value: u8,
        step: &'static str,
        timeout: Duration,
    ) -> Result<(), DynamixelError> {
        let failed = |detail: String| DynamixelError::Configure { id, step, detail };
        self.bus
            .write_instruction(id, instruction_id::WRITE, 3, |b| {
                b[..2].copy_from_slice(&address.to_le_bytes());
                b[2] = value;
            })
            .map_err(|e| failed(e.to_string()))?;
        self.counters.packets_sent += 1;
        let r = self
            .bus
            .read_status_response_deadline(Instant::now() + timeout)
            .map_err(|e| failed(e.to_string()))?;
        self.counters.packets_received += 1;
        if r.packet_id() != id {
            return Err(failed(format!("the reply came from id {}", r.packet_id())));
        }
        Ok(())
    }

    /// The bus's counts so far.
    pub fn bus_counters(&self) -> &BusCounters {
        &self.bus_counters
    }

    /// Whether the torque is on.
    pub fn is_active(&self) -> bool {
        self.active
    }

    fn enable(&mut self, on: bool) -> Result<(), TransferError> {
        let ids = [self.actuators[0].0.id, self.actuators[1].0.id];
        let data = ids.map(|motor_id| SyncWriteData { motor_id, data: u8::from(on) });
        self.bus.sync_write_u8(TORQUE_ENABLE, &data)?;
        self.counters.packets_sent += 1;
        Ok(())
    }

    /// Activates: Torque Enable on both actuators; the first read is due now.
    pub fn activate(&mut self) -> Result<(), LinkError> {
        if let Err(e) = self.enable(true) {
            self.bus_counters.io_errors += 1;
            tracing::warn!(error = %e, "dynamixel: Torque Enable failed");
        }
        self.active = true;
        self.quantizers.iter_mut().for_each(CurrentQuantizer::reset);
        self.start = Instant::now();
        self.read_due = true;
        Ok(())
    }

    /// Deactivates (once): the safe tensions, then the torque off. Failures are logged (the
    /// bus may be gone); the servos' Bus Watchdog stops them regardless.
    pub fn deactivate(&mut self) {
        if !self.active {
            return;
        }
        self.active = false;
        // The safe tensions to the nearest unit, no residual of the run carried into them.
        self.quantizers.iter_mut().for_each(CurrentQuantizer::reset);
        let safe = self.safe_tension_n;
        if let Err(e) = self.write_tensions(safe) {
            tracing::warn!(error = %e, "dynamixel: the safe tensions did not go out");
        }
        if let Err(e) = self.enable(false) {
            tracing::warn!(error = %e, "dynamixel: Torque Enable 0 did not go out");
        }
        let b = &self.bus_counters;
        tracing::info!(
            ids = ?&b.ids[..b.devices],
            no_reply = ?&b.no_reply[..b.devices],
            crc_errors = ?&b.crc_errors[..b.devices],
            alerts = ?&b.alerts[..b.devices],
            cycles = b.cycles,
            failed_cycles = b.failed_cycles,
            ticks_skipped = b.ticks_skipped,
            "dynamixel: safe tensions applied, torque off"
        );
    }

    /// Goal Current for tensions `f` (N), through the tension loop where load cells are, rounded
    /// by the actuator's [`CurrentQuantizer`].
    fn write_tensions(&mut self, f: [f64; 2]) -> Result<(), dynamixel2::WriteError> {
        let dt = self.period.as_secs_f64();
        let mut units = [0i16; 2];
        for t in 0..2 {
            let a = &self.actuators[t].0;
            let target = if self.load_cells {
                self.loops[t].step(&self.gains, f[t], self.measured_n[t], dt, self.saturated[t])
            } else {
                f[t]
            };
            units[t] = self.quantizers[t].units(a, target);
            let limit = (a.current_limit_ma / a.current_unit_ma).floor() as i16;
            self.saturated[t] = units[t].abs() >= limit;
        }
        let data = [0, 1].map(|t| SyncWriteData { motor_id: self.actuators[t].0.id, data: units[t] as u16 });
        let began = Instant::now();
        let r = self.bus.sync_write_u16(GOAL_CURRENT, &data);
        add(&mut self.bus_counters.write_ns, began.elapsed().as_nanos() as u64);
        self.counters.packets_sent += 1;
        r
    }

    /// The next status packet from the port, waiting until `deadline`; `None` on time-out.
    fn next_status(&mut self, deadline: Instant) -> Result<Option<Frame>, std::io::Error> {
        loop {
            match self.decoder.next_frame() {
                Some(Ok(f)) if f.instruction == instruction::STATUS && f.params >= 1 => return Ok(Some(f)),
                Some(Ok(_)) => {
                    self.counters.packets_received += 1;
                    self.counters.unexpected_messages += 1;
                }
                Some(Err(WireError::Crc { id })) => {
                    self.counters.packets_received += 1;
                    self.counters.decode_errors.bad_crc += 1;
                    // Replies come in order: the damaged one is the first still due (the header's
                    // id may be damaged too), else the id in its header.
                    let due = self.slots.clone().find(|&s| !self.got[s] && !self.damaged[s]);
                    let slot = due.or_else(|| self.bus_counters.slot(id));
                    if let Some(s) = slot {
                        self.bus_counters.crc_errors[s] += 1;
                        self.damaged[s] = true;
                    }
                }
                Some(Err(WireError::BadLength)) => self.counters.decode_errors.bad_length += 1,
                None => {
                    if !self.fill(deadline)? {
                        return Ok(None);
                    }
                }
            }
        }
    }

    /// Reads what the port has into the decoder, waiting until `deadline`; false on time-out.
    fn fill(&mut self, deadline: Instant) -> Result<bool, std::io::Error> {
        if !wait_readable(self.bus.serial_port(), deadline)? {
            return Ok(false);
        }
        match self.bus.serial_port().read(self.decoder.space()) {
            Ok(n) => {
                self.first_byte.get_or_insert_with(Instant::now);
                self.decoder.filled(n)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) => {}
            Err(e) => return Err(e),
        }
        Ok(true)
    }

    /// Reads the one reply to a Fast Sync Read for `self.slots` until `deadline` and checks its
    /// blocks one by one: a block whose CRC fails is a CRC error of the device whose block it
    /// was, a block that did not come (the packet cut short at the deadline) a missing reply.
    /// Whether every block came; an Alert ends the cycle with a fault.
    fn collect_fast(&mut self, deadline: Instant) -> Result<bool, LinkError> {
        loop {
            match self.decoder.next_frame() {
                Some(Ok(f)) if f.id == BROADCAST && f.instruction == instruction::STATUS => break,
                // Its blocks say which one was damaged.
                Some(Err(WireError::Crc { id: BROADCAST })) => break,
                Some(Ok(_) | Err(WireError::Crc { .. })) => self.counters.unexpected_messages += 1,
                Some(Err(WireError::BadLength)) => self.counters.decode_errors.bad_length += 1,
                None => match self.fill(deadline) {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(_) => {
                        self.bus_counters.io_errors += 1;
                        std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                        break;
                    }
                },
            }
        }
        let mut alert = None;
        if !self.decoder.fast_reply().is_empty() {
            self.counters.packets_received += 1;
        }
        let blocks = FastBlocks::new(self.decoder.fast_reply(), usize::from(PRESENT_BYTES));
        for (slot, block) in self.slots.clone().zip(blocks) {
            match block {
                FastBlock::Damaged { .. } => {
                    self.bus_counters.crc_errors[slot] += 1;
                    self.counters.decode_errors.bad_crc += 1;
                    self.damaged[slot] = true;
                }
                FastBlock::Good { id, .. } if id != self.bus_counters.ids[slot] => {
                    self.counters.unexpected_messages += 1;
                }
                FastBlock::Good { error, .. } if error & !status_error::ALERT != 0 => {
                    self.bus_counters.status_errors += 1;
                }
                FastBlock::Good { error, id, data } => {
                    self.data[slot][..data.len()].copy_from_slice(data);
                    self.got[slot] = true;
                    if error & status_error::ALERT != 0 {
                        self.bus_counters.alerts[slot] += 1;
                        alert = alert.or(Some(id));
                    }
                }
            }
        }
        if let Some(id) = alert {
            return Err(self.fault(id));
        }
        let mut complete = true;
        for s in self.slots.clone() {
            if !self.got[s] {
                complete = false;
                if !self.damaged[s] {
                    self.bus_counters.no_reply[s] += 1;
                }
            }
        }
        Ok(complete)
    }

    /// Reads the replies to one read instruction for `self.slots` until `deadline`; whether
    /// all came. An Alert ends the cycle with a fault.
    fn collect(&mut self, deadline: Instant) -> Result<bool, LinkError> {
        let mut missing = self.slots.len();
        while missing > 0 {
            let frame = match self.next_status(deadline) {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(_) => {
                    self.bus_counters.io_errors += 1;
                    // A port that fails at once would spin: wait out the cycle.
                    std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                    break;
                }
            };
            self.counters.packets_received += 1;
            let slot = self.slots.clone().find(|&s| self.bus_counters.ids[s] == frame.id && !self.got[s]);
            let Some(slot) = slot else {
                self.counters.unexpected_messages += 1;
                continue;
            };
            let p = self.decoder.params(&frame);
            let (error, p) = (p[0], &p[1..]);
            if error & !status_error::ALERT != 0 {
                self.bus_counters.status_errors += 1;
                continue;
            }
            let expected =
                if slot < self.sync { usize::from(PRESENT_BYTES) } else { usize::from(self.bulk[slot].1) };
            if p.len() != expected {
                self.counters.decode_errors.bad_length += 1;
                continue;
            }
            self.data[slot][..expected].copy_from_slice(p);
            self.got[slot] = true;
            missing -= 1;
            if error & status_error::ALERT != 0 {
                self.bus_counters.alerts[slot] += 1;
                return Err(self.fault(frame.id));
            }
        }
        for s in self.slots.clone() {
            if !self.got[s] && !self.damaged[s] {
                self.bus_counters.no_reply[s] += 1;
            }
        }
        Ok(missing == 0)
    }

    /// The Alert of `id`: its Hardware Error Status, the safe tensions, torque off.
    fn fault(&mut self, id: u8) -> LinkError {
        let status = self.read_u8(id, HARDWARE_ERROR_STATUS).unwrap_or(0);
        let cause = hardware_fault(status);
        tracing::error!(id, status, %cause, "dynamixel: a servo raised its Alert");
        self.deactivate();
        LinkError::Fault { id, cause, status }
    }

    /// One register byte of `id`, read past the replies still due from the cycle (skipped).
    fn read_u8(&mut self, id: u8, address: u16) -> Option<u8> {
        let deadline = Instant::now() + Duration::from_millis(u64::from(self.setup_timeout_ms));
        self.bus
            .write_instruction(id, instruction_id::READ, 4, |b| {
                b[..2].copy_from_slice(&address.to_le_bytes());
                b[2..4].copy_from_slice(&1u16.to_le_bytes());
            })
            .ok()?;
        self.counters.packets_sent += 1;
        self.decoder.clear();
        self.slots = 0..0;
        while let Ok(Some(frame)) = self.next_status(deadline) {
            self.counters.packets_received += 1;
            let p = self.decoder.params(&frame);
            if frame.id == id && p.len() == 2 {
                return Some(p[1]);
            }
        }
        None
    }

    /// One read cycle: the Sync Read, the Bulk Read; the state if every reply came.
    fn read_cycle(&mut self) -> Result<Option<DeviceState>, LinkError> {
        self.got = [false; MAX_DEVICES];
        self.damaged = [false; MAX_DEVICES];
        let deadline = Instant::now() + self.reply_timeout;
        let began = Instant::now();
        let (ids, sync) = (self.bus_counters.ids, self.sync);
        let mut complete = match self.present_instruction() {
            Ok(()) if self.bus_counters.fast_sync_read => self.collect_fast(deadline)?,
            Ok(()) => self.collect(deadline)?,
            Err(_) => {
                self.bus_counters.io_errors += 1;
                std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                false
            }
        };
        add(&mut self.bus_counters.sync_read_ns, began.elapsed().as_nanos() as u64);
        if let Some(first) = self.first_byte {
            add(
                &mut self.bus_counters.first_reply_ns,
                first.saturating_duration_since(began).as_nanos() as u64,
            );
        }
        let devices = self.bus_counters.devices;
        if complete && devices > sync {
            let began = Instant::now();
            let bulk = self.bulk;
            let sent = self.bus.write_instruction(
                packet_id::BROADCAST,
                instruction_id::BULK_READ,
                5 * (devices - sync),
                |b| {
                    for (i, slot) in (sync..devices).enumerate() {
                        let e = &mut b[5 * i..5 * i + 5];
                        e[0] = ids[slot];
                        e[1..3].copy_from_slice(&bulk[slot].0.to_le_bytes());
                        e[3..5].copy_from_slice(&bulk[slot].1.to_le_bytes());
                    }
                },
            );
            self.counters.packets_sent += 1;
            complete = match sent {
                Ok(()) => {
                    self.decoder.clear();
                    self.slots = sync..devices;
                    self.collect(deadline)?
                }
                Err(_) => {
                    self.bus_counters.io_errors += 1;
                    false
                }
            };
            add(&mut self.bus_counters.bulk_read_ns, began.elapsed().as_nanos() as u64);
        }
        if !complete {
            self.bus_counters.failed_cycles += 1;
            if self.pacing == Pacing::Lockstep {
                self.drain();
            }
            return Ok(None);
        }
        self.bus_counters.cycles += 1;
        self.state_at = Some(Instant::now());
        Ok(Some(self.state()))
    }

    /// Lockstep, after a cycle whose replies did not all come: reads until the bus has been
    /// quiet for [`QUIET`], so that a reply later than the wait (a stalled fake bus, a loaded
    /// host) is not taken for the next cycle's after the next Goal Current moved the arm.
    fn drain(&mut self) {
        self.slots = 0..0;
        let give_up = Instant::now() + Duration::from_millis(u64::from(self.setup_timeout_ms));
        while Instant::now() < give_up {
            match self.next_status((Instant::now() + QUIET).min(give_up)) {
                Ok(Some(_)) => self.counters.packets_received += 1,
                _ => break,
            }
        }
    }

    /// The state of this cycle's read data.
    fn state(&mut self) -> DeviceState {
        let mut alpha = [0.0; MAX_JOINTS];
        let mut cells = [0.0; 2];
        for p in &self.sensors {
            let value = p.sensor.value(p.sensor.decode(&self.data[p.slot][p.at..]));
            match p.sensor.quantity {
                Quantity::JointAngle => alpha[p.sensor.index] = value,
                Quantity::TendonTension => cells[p.sensor.index] = value,
            }
        }
        let rate = self.velocity.update(&alpha);
        let tension = if self.load_cells {
            cells
        } else {
            [0, 1].map(|t| {
                let (a, slot) = &self.actuators[t];
                let units = i16::from_le_bytes([self.data[*slot][0], self.data[*slot][1]]);
                units_to_tension(a, units)
            })
        };
        self.measured_n = tension;
        let j = self.joints;
        DeviceState {
            seq: self.tick,
            device_time_ns: self.tick * self.period.as_nanos() as u64,
            state: StatePayload::new(0, &alpha[..j], &rate[..j], tension),
        }
    }
}

impl DeviceLink for DynamixelLink {
    fn send_command(&mut self, command: &DeviceCommand) -> Result<(), LinkError> {
        if !self.active {
            return Ok(());
        }
        if let Some(at) = self.state_at.take() {
            add(&mut self.bus_counters.answer_ns, at.elapsed().as_nanos() as u64);
        }
        if self.write_tensions(command.command.tension_n).is_err() {
            self.bus_counters.io_errors += 1;
            self.counters.send_errors += 1;
        }
        if self.pacing == Pacing::Lockstep {
            self.read_due = true;
            self.tick += 1;
        }
        Ok(())
    }

    fn send_hello(&mut self, _joints: u8, _period_us: u32) -> Result<(), LinkError> {
        // The first hello is the start: the bridge is connected and waits for state 0.
        if !self.active && self.tick == 0 && !self.read_due {
            self.activate()?;
        }
        Ok(())
    }

    fn poll_state(&mut self, timeout: Duration) -> Result<Option<DeviceState>, LinkError> {
        let now = Instant::now();
        let due = match self.pacing {
            _ if !self.active => None,
            Pacing::Lockstep => self.read_due.then_some(now),
            Pacing::RealTime => Some(self.start + self.period * self.tick as u32),
        };
        let Some(due) = due else {
            std::thread::sleep(timeout);
            return Ok(None);
        };
        if due > now + timeout {
            std::thread::sleep(timeout);
            return Ok(None);
        }
        std::thread::sleep(due.saturating_duration_since(now));
        if self.pacing == Pacing::RealTime {
            let late = Instant::now().saturating_duration_since(due);
            add(&mut self.bus_counters.start_late_ns, late.as_nanos() as u64);
            let skip = (late.as_nanos() / self.period.as_nanos().max(1)) as u64;
            self.bus_counters.ticks_skipped += skip;
            self.tick += skip;
        }
        let state = self.read_cycle()?;
        match self.pacing {
            Pacing::Lockstep => self.read_due = state.is_none(),
            Pacing::RealTime => self.tick += 1,
        }
        Ok(state.map(|s| DeviceState { seq: s.seq, ..s }))
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}

impl Drop for DynamixelLink {
    fn drop(&mut self) {
        self.deactivate();
    }
}
