//! The fake bus (`xneck-fake-dynamixel`): XM430-W350 control tables (the subset the link uses,
//! model number 1020) for the actuators and control tables of their own for the sensor boards
//! (14-bit joint encoders, load cells), on one end of a pseudo-terminal pair, with the
//! simulated arm ([`ArmPlant`]) behind them: Goal Current → winch torque k_t·i → tendon tension
//! k_t·i/r_w; the encoders read α, the load cells the applied tension, each in its register's
//! counts ([`SensorConfig::counts`]).
//!
//! - Pacing of the bytes: an instruction's replies go out when a real bus would have finished
//!   them: the instruction's wire time at the baud rate, then per reply the device's Return
//!   Delay Time (register 9, 2 µs units) and the reply's own wire time (10 bits a byte).
//! - Lockstep: the arm steps one period on each Sync Write of Goal Current while both
//!   actuators' torque is on; after `ticks` steps the next such write answers the final state
//!   and the bus ends. Real time: the arm steps at start + k·period (start: the Torque Enable),
//!   holding the newest Goal Current (a period without a write is a deadline miss).
//! - Seeded impairments: a reply dropped, a reply's CRC damaged (each with a probability), an
//!   Alert raised by one servo at one tick (its Hardware Error Status set, its torque off, the
//!   Alert bit in each of its replies from then on).
//! - It ends after the final tick, on `stop`, or when the host has been silent for
//!   `idle_timeout_ms` after its first instruction.

use super::config::{BusConfigError, DynamixelConfig, Quantity};
use super::units::{tension_to_units, units_to_tension};
use super::wire::{
    BROADCAST, Decoder, FAST_HEADER, Frame, MAX_PACKET, WireError, encode_fast_block, encode_fast_header,
    encode_status, instruction, status_error,
};
use super::{
    BUS_WATCHDOG, CURRENT_LIMIT, FIRMWARE_VERSION, GOAL_CURRENT, HARDWARE_ERROR_STATUS, ID, MODEL_NUMBER,
    OPERATING_MODE, PRESENT_CURRENT, PRESENT_POSITION, PRESENT_VELOCITY, RETURN_DELAY_TIME, TORQUE_ENABLE,
    WATCHDOG_ERROR, wire_ns,
};
use crate::config::check_ms;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use serde::{Deserialize, Serialize};
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use xneck_common::{ArmParams, TendonArm, TendonVector};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{Pacing, PlantConfig, PlantModel};
use xneck_runtime::realtime::RealtimeGranted;

/// Bytes of each device's control table.
const TABLE: usize = 1024;

/// A servo's Alert, injected at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlertInjection {
    /// The actuator that raises it. Default 1.
    pub id: u8,
    /// The tick (arm period) from which on it is raised. Default 100.
    pub at_tick: u64,
    /// Hardware Error Status it latches (bits: 0 input voltage, 2 overheating, 3 motor encoder,
    /// 4 electrical shock, 5 overload), nonzero. Default 0x20 (overload).
    pub hardware_error_status: u8,
}

impl Default for AlertInjection {
    fn default() -> Self {
        Self { id: 1, at_tick: 100, hardware_error_status: super::hardware_error::OVERLOAD }
    }
}

/// What the fake bus does wrong, drawn from `seed`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BusImpairment {
    /// Probability that a reply is not sent (per reply), 0..=1. Default 0.
    pub drop_reply: f64,
    /// Probability that a reply goes out with a damaged CRC (per reply), 0..=1. Default 0.
    pub bad_crc: f64,
    /// Only replies from this id are impaired (none: any). Default none.
    pub only_id: Option<u8>,
    /// A servo's Alert. Default none.
    pub alert: Option<AlertInjection>,
}

/// Settings of the fake bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FakeDynamixelConfig {
    /// The simulated arm as the sim plant runs it: `joints`, `pacing`, `rate_hz`, `step_s`,
    /// `duration_s`, `initial_tension_n`, `realtime`. `model` must be the arm.
    pub plant: PlantConfig,
    /// The bus: the same section as the link's. `port` is where the fake puts a symbolic link
    /// to its pty's device end (replacing an old link there); the actuators' and sensors' ids,
    /// models, registers and units are the devices it plays.
    pub dynamixel: DynamixelConfig,
    /// Longest wait for the host's first instruction (ms). Default 10000; (0, 3600000].
    pub host_timeout_ms: f64,
    /// After the first instruction, this long without one ends the run (ms). Default 2000;
    /// (0, 3600000].
    pub idle_timeout_ms: f64,
    /// Pace each packet by its bytes at the baud rate plus the return delay. Default true.
    pub pace_bytes: bool,
    /// Whether the devices answer Fast Sync Read (0x8A), as X-series servos do from firmware
    /// v45; false: they ignore it, as an older firmware or a board without it would. Default
    /// true.
    pub fast_sync_read: bool,
    /// Seed of the impairments. Default 0.
    pub seed: u64,
    /// Impairments. Default none.
    pub impair: BusImpairment,
}

impl Default for FakeDynamixelConfig {
    fn default() -> Self {
        Self {
            plant: PlantConfig::default(),
            dynamixel: DynamixelConfig::default(),
            host_timeout_ms: 10_000.0,
            idle_timeout_ms: 2_000.0,
            pace_bytes: true,
            fast_sync_read: true,
            seed: 0,
            impair: BusImpairment::default(),
        }
    }
}

impl FakeDynamixelConfig {
    /// Checks every rule; the error names the key.
    pub fn validate(&self) -> Result<(), BusConfigError> {
        let plant = |e: xneck_plant::config::PlantConfigError| BusConfigError {
            key: format!("plant.{}", e.field),
            rule: e.rule,
            value: e.value.to_string(),
        };
        self.plant.validate().map_err(plant)?;
        // Its own keys, named as they are (the conversion from ConfigError is the bridge's).
        let own = |e: crate::config::ConfigError| BusConfigError {
            key: e.field.into(),
            rule: e.rule,
            value: e.value,
        };
        if self.plant.model != PlantModel::Arm {
            return Err(BusConfigError {
                key: "plant.model".into(),
                rule: "must be \"arm\" (the bus drives the tendon arm)",
                value: "flexible-load".into(),
            });
        }
        self.dynamixel.validate(self.plant.joints)?;
        check_ms("host_timeout_ms", self.host_timeout_ms).map_err(own)?;
        check_ms("idle_timeout_ms", self.idle_timeout_ms).map_err(own)?;
        for (key, p) in
            [("impair.drop_reply", self.impair.drop_reply), ("impair.bad_crc", self.impair.bad_crc)]
        {
            if !(0.0..=1.0).contains(&p) {
                return Err(BusConfigError {
                    key: key.into(),
                    rule: "must be within 0..=1",
                    value: p.to_string(),
                });
            }
        }
        if let Some(a) = self.impair.alert {
            if !self.dynamixel.actuators.iter().any(|x| x.id == a.id) {
                return Err(BusConfigError {
                    key: "impair.alert.id".into(),
                    rule: "must be an actuator's id",
                    value: a.id.to_string(),
                });
            }
            if a.hardware_error_status == 0 {
                return Err(BusConfigError {
                    key: "impair.alert.hardware_error_status".into(),
                    rule: "must be nonzero",
                    value: "0".into(),
                });
            }
        }
        Ok(())
    }
}

/// Why the fake bus stopped early.
#[derive(Debug, thiserror::Error)]
pub enum FakeDynamixelError {
    /// Bad settings.
    #[error(transparent)]
    Config(#[from] BusConfigError),
    /// The model refused its parameters or found no equilibrium.
    #[error(transparent)]
    Model(#[from] xneck_common::ModelError),
    /// The pty failed.
    #[error("fake dynamixel bus: {0}")]
    Io(#[from] std::io::Error),
    /// No instruction from the host in time.
    #[error("no instruction from the host within {timeout_ms} ms")]
    NoHost {
        /// The configured time-out.
        timeout_ms: f64,
    },
}

impl From<nix::Error> for FakeDynamixelError {
    fn from(e: nix::Error) -> Self {
        Self::Io(e.into())
    }
}

/// The wire time the fake bus accounted, per kind (ns, summed over the run).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WireTime {
    /// Instructions (host → devices).
    pub instructions_ns: u64,
    /// Replies (devices → host).
    pub replies_ns: u64,
    /// Return delays (turnaround before each reply).
    pub return_delay_ns: u64,
    /// Sync Writes' share of `instructions_ns`.
    pub sync_write_ns: u64,
    /// Read instructions' share of `instructions_ns` (Sync and Bulk Read).
    pub read_instructions_ns: u64,
    /// Replies later than their wire-time schedule by more than 50 µs (the pty or the scheduler).
    pub late_replies: u64,
}

/// What one fake-bus run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FakeDynamixelReport {
    /// Instruction packets decoded.
    pub instructions: u64,
    /// Pings, Reads, Writes, Sync Reads, Sync Writes, Bulk Reads.
    pub pings: u64,
    /// Reads.
    pub reads: u64,
    /// Writes.
    pub writes: u64,
    /// Sync Reads.
    pub sync_reads: u64,
    /// Fast Sync Reads.
    pub fast_sync_reads: u64,
    /// Sync Writes.
    pub sync_writes: u64,
    /// Bulk Reads.
    pub bulk_reads: u64,
    /// Instructions whose CRC failed (dropped unanswered).
    pub crc_errors: u64,
    /// Status packets sent.
    pub replies_sent: u64,
    /// Replies dropped by the impairment.
    pub replies_dropped: u64,
    /// Replies sent with a damaged CRC.
    pub replies_damaged: u64,
    /// Replies that carried the Alert bit.
    pub alert_replies: u64,
    /// Bus Watchdog errors: an actuator with its torque on heard no instruction for longer than
    /// its Bus Watchdog (98) and stopped (Goal Current 0, Bus Watchdog -1).
    pub bus_watchdog_errors: u64,
    /// Goal Current writes an actuator refused while its Bus Watchdog error was latched.
    pub goal_writes_refused: u64,
    /// Arm periods stepped.
    pub ticks: u64,
    /// Lockstep: the final state got its answer.
    pub final_state_answered: bool,
    /// Real time: periods stepped without a new Goal Current.
    pub deadline_misses: u64,
    /// Goal Current of the actuators (units, tendon order) when the run ended.
    pub final_goal_units: [i16; 2],
    /// Torque Enable of the actuators (tendon order) when the run ended.
    pub final_torque: [bool; 2],
    /// The wire time accounted.
    pub wire: WireTime,
    /// Final simulated time (s).
    pub final_time_s: f64,
    /// Final joint angles (rad).
    pub final_alpha_rad: Vec<f64>,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
}

/// The pseudo-terminal the fake bus serves: its controlling end, the device end kept open (so
/// the host may close and reopen it), and the device end's path.
#[derive(Debug)]
pub struct FakePty {
    master: OwnedFd,
    _slave: OwnedFd,
    path: PathBuf,
    link: Option<PathBuf>,
}

impl FakePty {
    /// A new raw pty; with `link`, a symbolic link there to its device end (an old file there
    /// replaced).
    pub fn open(link: Option<&Path>) -> Result<Self, FakeDynamixelError> {
        use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
        let pty = nix::pty::openpty(None, None)?;
        let mut t = tcgetattr(&pty.slave)?;
        cfmakeraw(&mut t);
        tcsetattr(&pty.slave, SetArg::TCSANOW, &t)?;
        let path = nix::unistd::ttyname(&pty.slave)?;
        if let Some(link) = link {
            match std::fs::remove_file(link) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e.into()),
            }
            std::os::unix::fs::symlink(&path, link)?;
        }
        Ok(Self { master: pty.master, _slave: pty.slave, path, link: link.map(Path::to_path_buf) })
    }

    /// The device end's path (`/dev/pts/N`).
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FakePty {
    fn drop(&mut self) {
        if let Some(link) = &self.link {
            let _ = std::fs::remove_file(link);
        }
    }
}

/// splitmix64: the impairments' draws.
#[derive(Debug)]
struct Draws(u64);

impl Draws {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One device's control table.
#[derive(Debug)]
struct Device {
    id: u8,
    actuator: Option<usize>,
    table: Box<[u8; TABLE]>,
}

impl Device {
    fn new(id: u8, model: u16, actuator: Option<usize>, current_limit_units: u16) -> Self {
        let mut table = Box::new([0u8; TABLE]);
        table[MODEL_NUMBER as usize..2].copy_from_slice(&model.to_le_bytes());
        table[FIRMWARE_VERSION as usize] = 48;
        table[ID as usize] = id;
        table[super::BAUD_RATE as usize] = 1;
        // The X-series' default Return Delay Time: 250 · 2 µs.
        table[RETURN_DELAY_TIME as usize] = 250;
        if actuator.is_some() {
            table[OPERATING_MODE as usize] = 3;
            table[CURRENT_LIMIT as usize..][..2].copy_from_slice(&current_limit_units.to_le_bytes());
        }
        Self { id, actuator, table }
    }

    fn set(&mut self, address: u16, bytes: &[u8]) {
        self.table[address as usize..][..bytes.len()].copy_from_slice(bytes);
    }

    fn u8_at(&self, address: u16) -> u8 {
        self.table[address as usize]
    }

    fn i16_at(&self, address: u16) -> i16 {
        i16::from_le_bytes([self.table[address as usize], self.table[address as usize + 1]])
    }

    fn torque(&self) -> bool {
        self.u8_at(TORQUE_ENABLE) == 1
    }

    fn alert(&self) -> bool {
        self.actuator.is_some() && self.u8_at(HARDWARE_ERROR_STATUS) != 0
    }

    /// Bus Watchdog (98) -1: the error is latched until 0 is written there.
    fn watchdog_error(&self) -> bool {
        self.actuator.is_some() && self.u8_at(BUS_WATCHDOG) == WATCHDOG_ERROR
    }

    /// Checks a write of `len` bytes at `address`: an error number, or 0.
    fn write_error(&self, address: u16, len: usize) -> u8 {
        let end = usize::from(address) + len;
        if end > TABLE || address < 7 || (address..address + len as u16).contains(&HARDWARE_ERROR_STATUS) {
            status_error::ACCESS
        } else if self.actuator.is_some() && address < TORQUE_ENABLE && self.torque() {
            // EEPROM with the torque on.
            status_error::ACCESS
        } else if self.watchdog_error() && (address..address + len as u16).contains(&GOAL_CURRENT) {
            // The goal values are read-only while the Bus Watchdog error is latched.
            status_error::DATA_RANGE
        } else {
            0
        }
    }
}

/// The bus's devices, the arm and the bookkeeping.
struct Bus<'a, const N: usize> {
    config: &'a FakeDynamixelConfig,
    devices: Vec<Device>,
    /// Per tendon: the index of its actuator in `devices`.
    tendon: [usize; 2],
    arm: TendonArm<N>,
    plant: ArmPlant<N>,
    rest_lengths: TendonVector,
    last_position: [i32; 2],
    report: FakeDynamixelReport,
    draws: Draws,
    out: [u8; 2 * MAX_PACKET],
    /// A Goal Current Sync Write came since the last real-time step.
    written: bool,
    /// When the last instruction packet came (the Bus Watchdog's clock).
    heard: Option<Instant>,
    done: bool,
}

impl<const N: usize> Bus<'_, N> {
    fn device(&mut self, id: u8) -> Option<&mut Device> {
        self.devices.iter_mut().find(|d| d.id == id)
    }

    fn started(&self) -> bool {
        self.tendon.iter().all(|&d| self.devices[d].torque())
    }

    /// The tensions the winches pull now (0 with the torque off).
    fn applied(&self) -> TendonVector {
        let f = |t: usize| {
            let d = &self.devices[self.tendon[t]];
            let a = &self.config.dynamixel.actuators[d.actuator.unwrap_or(0)];
            if d.torque() { units_to_tension(a, d.i16_at(GOAL_CURRENT)) } else { 0.0 }
        };
        TendonVector::new(f(0), f(1))
    }

    /// The present values of every table from the arm.
    fn refresh(&mut self) {
        let applied = self.applied();
        let period = 1.0 / self.config.plant.rate_hz;
        let lengths = self.arm.tendon_lengths(&self.plant.state().alpha);
        for t in 0..2 {
            let index = self.tendon[t];
            let a = &self.config.dynamixel.actuators[self.devices[index].actuator.unwrap_or(0)];
            let d = &mut self.devices[index];
            let current = if d.torque() { d.i16_at(GOAL_CURRENT) } else { 0 };
            // The winch turns as its tendon shortens: 4096 counts a turn, 0.229 rev/min a unit.
            let turns = (self.rest_lengths[t] - lengths[t]) / (std::f64::consts::TAU * a.winch_radius_m);
            let position = (turns * 4096.0).round() as i32 * i32::from(a.direction);
            let rpm = f64::from(position - self.last_position[t]) / 4096.0 / period * 60.0;
            self.last_position[t] = position;
            d.set(PRESENT_CURRENT, &current.to_le_bytes());
            d.set(PRESENT_VELOCITY, &((rpm / 0.229).round() as i32).to_le_bytes());
            d.set(PRESENT_POSITION, &position.to_le_bytes());
        }
        let alpha = self.plant.state().alpha;
        for s in &self.config.dynamixel.sensors {
            let value = match s.quantity {
                Quantity::JointAngle => alpha[s.index],
                Quantity::TendonTension => applied[s.index],
            };
            let counts = s.counts(value).to_le_bytes();
            if let Some(d) = self.devices.iter_mut().find(|d| d.id == s.id) {
                d.set(s.address, &counts[..usize::from(s.bytes)]);
            }
        }
    }

    /// Present Current and the load cells after a Goal Current or Torque Enable write: the
    /// current loop is ideal, so both follow at once (position and velocity wait for the arm).
    fn refresh_currents(&mut self) {
        let applied = self.applied();
        for t in 0..2 {
            let d = &mut self.devices[self.tendon[t]];
            let current = if d.torque() { d.i16_at(GOAL_CURRENT) } else { 0 };
            d.set(PRESENT_CURRENT, &current.to_le_bytes());
        }
        for s in &self.config.dynamixel.sensors {
            if s.quantity == Quantity::TendonTension {
                let counts = s.counts(applied[s.index]).to_le_bytes();
                if let Some(d) = self.devices.iter_mut().find(|d| d.id == s.id) {
                    d.set(s.address, &counts[..usize::from(s.bytes)]);
                }
            }
        }
    }

    /// Steps the arm one period on the tensions applied now.
    fn step(&mut self) {
        let applied = self.applied();
        for _ in 0..self.config.plant.steps_per_tick() {
            self.plant.step(&applied, self.config.plant.step_s);
        }
        self.report.ticks += 1;
        if let Some(a) = self.config.impair.alert
            && self.report.ticks >= a.at_tick
            && let Some(d) = self.device(a.id)
            && d.u8_at(HARDWARE_ERROR_STATUS) == 0
        {
            d.set(HARDWARE_ERROR_STATUS, &[a.hardware_error_status]);
            // A hardware error turns the torque off (the X-series' shutdown).
            d.set(TORQUE_ENABLE, &[0]);
            tracing::warn!(id = a.id, status = a.hardware_error_status, "fake bus: Alert raised");
        }
        self.refresh();
    }

    /// The Bus Watchdog at `now`: an actuator with its torque on and Bus Watchdog 1..=127 that
    /// has heard no instruction packet for longer than that many 20 ms stops: Goal Current 0,
    /// Bus Watchdog -1 (the e-manual's Bus Watchdog Error; cleared by writing 0 there).
    fn watch(&mut self, now: Instant) {
        let Some(heard) = self.heard else { return };
        let mut tripped = false;
        for t in 0..2 {
            let d = &mut self.devices[self.tendon[t]];
            let units = d.u8_at(BUS_WATCHDOG);
            if d.torque()
                && (1..=127).contains(&units)
                && now.saturating_duration_since(heard) > Duration::from_millis(20 * u64::from(units))
            {
                d.set(BUS_WATCHDOG, &[WATCHDOG_ERROR]);
                d.set(GOAL_CURRENT, &0i16.to_le_bytes());
                self.report.bus_watchdog_errors += 1;
                tripped = true;
                tracing::warn!(id = d.id, silent_ms = units as u64 * 20, "fake bus: Bus Watchdog error");
            }
        }
        if tripped {
            self.refresh_currents();
        }
    }

    /// A Sync Write of Goal Current: lockstep steps (or, after the final tick, ends).
    fn on_goal(&mut self) {
        self.written = true;
        if self.config.plant.pacing == Pacing::Lockstep && self.started() {
            if self.report.ticks == self.config.plant.ticks() {
                self.report.final_state_answered = true;
                self.done = true;
            } else {
                self.step();
            }
        }
    }
}

/// Waits until `t`: sleeps to within 200 µs, then spins (the timer's slack would blur the
/// bytes' pacing).
fn wait_until(t: Instant) {
    let now = Instant::now();
    if t > now + Duration::from_micros(300) {
        std::thread::sleep(t - now - Duration::from_micros(200));
    }
    while Instant::now() < t {
        std::hint::spin_loop();
    }
}

/// The replies one instruction asks for: (device index, address, count, kind) in order.
#[derive(Debug, Clone, Copy)]
enum Reply {
    /// Model number and firmware.
    Ping(usize),
    /// `count` bytes at `address`.
    Data(usize, u16, u16),
    /// No parameters, with this error number.
    Empty(usize, u8),
}

/// Serves the bus on `pty` until the final tick, `stop()` or the host's silence.
pub fn run<const N: usize>(
    config: &FakeDynamixelConfig,
    params: ArmParams,
    pty: &FakePty,
    mut stop: impl FnMut() -> bool,
) -> Result<FakeDynamixelReport, FakeDynamixelError> {
    config.validate()?;
    let plant_config = &config.plant;
    let arm = TendonArm::<N>::new(params)?;
    let initial = TendonVector::from(plant_config.initial_tension_n);
    let (plant, _) = ArmPlant::at_equilibrium(arm.clone(), &initial)?;
    let c = &config.dynamixel;
    let mut devices = Vec::new();
    for (i, a) in c.actuators.iter().enumerate() {
        let mut d =
            Device::new(a.id, a.model, Some(i), (a.current_limit_ma / a.current_unit_ma).floor() as u16);
        d.set(GOAL_CURRENT, &tension_to_units(a, initial[a.tendon.index()]).to_le_bytes());
        devices.push(d);
    }
    for (id, model) in c.boards() {
        devices.push(Device::new(id, model, None, 0));
    }
    let tendon = [0, 1].map(|t| {
        devices
            .iter()
            .position(|d| d.actuator.is_some_and(|a| c.actuators[a].tendon.index() == t))
            .unwrap_or(0)
    });
    let rest_lengths = arm.tendon_lengths(&plant.state().alpha);
    let mut bus = Bus {
        config,
        devices,
        tendon,
        arm,
        plant,
        rest_lengths,
        last_position: [0; 2],
        report: FakeDynamixelReport::default(),
        draws: Draws(config.seed),
        out: [0; 2 * MAX_PACKET],
        written: false,
        heard: None,
        done: false,
    };
    bus.refresh();
    let period = Duration::from_secs_f64(1.0 / plant_config.rate_hz);
    let mut decoder = Decoder::default();
    let mut heard: Option<Instant> = None;
    let began = Instant::now();
    let mut start: Option<Instant> = None;
    let mut replies = Vec::with_capacity(32);
    while !bus.done && !stop() {
        let now = Instant::now();
        match heard {
            None if now - began > Duration::from_secs_f64(config.host_timeout_ms * 1e-3) => {
                return Err(FakeDynamixelError::NoHost { timeout_ms: config.host_timeout_ms });
            }
            Some(h) if now - h > Duration::from_secs_f64(config.idle_timeout_ms * 1e-3) => break,
            _ => {}
        }
        bus.watch(now);
        // Real time: the arm's clock, from the Torque Enable on.
        if plant_config.pacing == Pacing::RealTime {
            if start.is_none() && bus.started() {
                start = Some(now);
            }
            if let Some(s) = start {
                while bus.report.ticks < plant_config.ticks()
                    && s + period * (bus.report.ticks as u32 + 1) <= now
                {
                    if !std::mem::take(&mut bus.written) {
                        bus.report.deadline_misses += 1;
                    }
                    bus.step();
                }
                if bus.report.ticks == plant_config.ticks() {
                    break;
                }
            }
        }
        let wake = match start {
            Some(s) => (s + period * (bus.report.ticks as u32 + 1)).saturating_duration_since(now),
            None => Duration::from_millis(10),
        }
        .min(Duration::from_millis(10));
        let mut fds = [PollFd::new(pty.master.as_fd(), PollFlags::POLLIN)];
        let ms = (wake.as_micros().div_ceil(1000)) as u16;
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(0) | Err(nix::errno::Errno::EINTR) => continue,
            Ok(_) => {}
            Err(e) => return Err(e.into()),
        }
        let n = match nix::unistd::read(&pty.master, decoder.space()) {
            Ok(n) => n,
            // The device end closed by everyone (cannot happen while we hold it) or a signal.
            Err(nix::errno::Errno::EIO | nix::errno::Errno::EAGAIN | nix::errno::Errno::EINTR) => continue,
            Err(e) => return Err(e.into()),
        };
        let arrived = Instant::now();
        decoder.filled(n);
        while let Some(frame) = decoder.next_frame() {
            heard = Some(arrived);
            let frame = match frame {
                Ok(f) => f,
                Err(WireError::Crc { .. } | WireError::BadLength) => {
                    bus.report.crc_errors += 1;
                    continue;
                }
            };
            bus.report.instructions += 1;
            bus.watch(arrived);
            bus.heard = Some(arrived);
            replies.clear();
            execute(&mut bus, &frame, decoder.params(&frame), &mut replies);
            send_replies(&mut bus, pty, &frame, &replies, arrived)?;
            if bus.done {
                break;
            }
        }
    }
    let mut report = bus.report;
    report.final_goal_units = bus.tendon.map(|d| bus.devices[d].i16_at(GOAL_CURRENT));
    report.final_torque = bus.tendon.map(|d| bus.devices[d].torque());
    report.final_time_s = bus.plant.time_s();
    report.final_alpha_rad = bus.plant.state().alpha.iter().copied().collect();
    Ok(report)
}

/// Carries out one instruction; the replies it asks for, in order.
fn execute<const N: usize>(bus: &mut Bus<'_, N>, frame: &Frame, p: &[u8], replies: &mut Vec<Reply>) {
    let index = |bus: &Bus<'_, N>, id: u8| bus.devices.iter().position(|d| d.id == id);
    let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
    let unicast = frame.id != BROADCAST;
    let this = index(bus, frame.id);
    match frame.instruction {
        instruction::PING => {
            bus.report.pings += 1;
            if unicast {
                replies.extend(this.map(Reply::Ping));
            } else {
                replies.extend((0..bus.devices.len()).map(Reply::Ping));
            }
        }
        instruction::READ => {
            bus.report.reads += 1;
            if let Some(d) = this.filter(|_| p.len() == 4) {
                let (address, count) = (u16_at(0), u16_at(2));
                if usize::from(address) + usize::from(count) <= TABLE && count <= 256 {
                    replies.push(Reply::Data(d, address, count));
                } else {
                    replies.push(Reply::Empty(d, status_error::ACCESS));
                }
            } else if let Some(d) = this {
                replies.push(Reply::Empty(d, status_error::DATA_LENGTH));
            }
        }
        instruction::WRITE => {
            bus.report.writes += 1;
            if let Some(d) = this {
                let error = if p.len() < 3 {
                    status_error::DATA_LENGTH
                } else {
                    bus.devices[d].write_error(u16_at(0), p.len() - 2)
                };
                if error == 0 {
                    bus.devices[d].set(u16_at(0), &p[2..]);
                    if matches!(u16_at(0), TORQUE_ENABLE | GOAL_CURRENT) {
                        bus.refresh_currents();
                    }
                } else if error == status_error::DATA_RANGE {
                    bus.report.goal_writes_refused += 1;
                }
                replies.push(Reply::Empty(d, error));
            }
        }
        instruction::SYNC_WRITE if p.len() >= 4 => {
            bus.report.sync_writes += 1;
            let (address, count) = (u16_at(0), usize::from(u16_at(2)));
            for entry in p[4..].chunks_exact(1 + count) {
                let Some(d) = index(bus, entry[0]) else { continue };
                match bus.devices[d].write_error(address, count) {
                    0 => bus.devices[d].set(address, &entry[1..]),
                    status_error::DATA_RANGE => bus.report.goal_writes_refused += 1,
                    _ => {}
                }
            }
            if address == GOAL_CURRENT || address == TORQUE_ENABLE {
                bus.refresh_currents();
            }
            if address == GOAL_CURRENT && count == 2 {
                bus.on_goal();
            }
        }
        instruction::SYNC_READ | instruction::FAST_SYNC_READ
            if p.len() >= 4 && (frame.instruction == instruction::SYNC_READ || bus.config.fast_sync_read) =>
        {
            if frame.instruction == instruction::SYNC_READ {
                bus.report.sync_reads += 1;
            } else {
                bus.report.fast_sync_reads += 1;
            }
            let (address, count) = (u16_at(0), u16_at(2));
            for &id in &p[4..] {
                replies.extend(index(bus, id).map(|d| Reply::Data(d, address, count)));
            }
        }
        instruction::BULK_READ => {
            bus.report.bulk_reads += 1;
            for e in p.chunks_exact(5) {
                let (address, count) = (u16::from_le_bytes([e[1], e[2]]), u16::from_le_bytes([e[3], e[4]]));
                replies.extend(index(bus, e[0]).map(|d| Reply::Data(d, address, count)));
            }
        }
        _ => {
            if let Some(d) = this.filter(|_| unicast) {
                replies.push(Reply::Empty(d, status_error::INSTRUCTION));
            }
        }
    }
}

/// Sends `replies` to `frame`, each when a real bus would have finished it.
fn send_replies<const N: usize>(
    bus: &mut Bus<'_, N>,
    pty: &FakePty,
    frame: &Frame,
    replies: &[Reply],
    arrived: Instant,
) -> Result<(), FakeDynamixelError> {
    let baud = bus.config.dynamixel.baud;
    let instruction_ns = wire_ns(frame.wire_bytes, baud);
    let w = &mut bus.report.wire;
    w.instructions_ns += instruction_ns;
    match frame.instruction {
        instruction::SYNC_WRITE => w.sync_write_ns += instruction_ns,
        instruction::SYNC_READ | instruction::FAST_SYNC_READ | instruction::BULK_READ => {
            w.read_instructions_ns += instruction_ns
        }
        _ => {}
    }
    let mut at = arrived + Duration::from_nanos(instruction_ns);
    let mut params = [0u8; 256];
    // A Fast Sync Read's replies are the blocks of one packet: the first carries its header,
    // each goes on from the CRC of the ones before it.
    let fast = frame.instruction == instruction::FAST_SYNC_READ;
    let mut fast_crc = 0;
    for (slot, reply) in replies.iter().enumerate() {
        let (d, n, mut error) = match *reply {
            Reply::Ping(d) => {
                let t = &bus.devices[d].table;
                params[..3].copy_from_slice(&[t[0], t[1], t[FIRMWARE_VERSION as usize]]);
                (d, 3, 0)
            }
            Reply::Data(d, address, count) => {
                let (a, c) = (usize::from(address), usize::from(count).min(256));
                if a + c > TABLE {
                    // A block of a Fast Sync Read keeps its width: zeros under the error.
                    params[..c].fill(0);
                    (d, if fast { c } else { 0 }, status_error::ACCESS)
                } else {
                    params[..c].copy_from_slice(&bus.devices[d].table[a..a + c]);
                    (d, c, 0)
                }
            }
            Reply::Empty(d, error) => (d, 0, error),
        };
        let device = &bus.devices[d];
        if device.alert() {
            error |= status_error::ALERT;
        }
        let id = device.id;
        let delay_ns = u64::from(device.u8_at(RETURN_DELAY_TIME)) * 2_000;
        let len = if fast {
            let head = if slot == 0 {
                fast_crc = encode_fast_header(&mut bus.out, replies.len(), n);
                FAST_HEADER
            } else {
                0
            };
            let (k, next) = encode_fast_block(&mut bus.out[head..], fast_crc, error, id, &params[..n]);
            fast_crc = next;
            head + k
        } else {
            encode_status(&mut bus.out, id, error, &params[..n])
        };
        let reply_ns = wire_ns(len, baud);
        let w = &mut bus.report.wire;
        w.return_delay_ns += delay_ns;
        w.replies_ns += reply_ns;
        at += Duration::from_nanos(delay_ns + reply_ns);
        let impaired = bus.config.impair.only_id.is_none_or(|only| only == id);
        let i = bus.config.impair;
        if impaired && i.drop_reply > 0.0 && bus.draws.uniform() < i.drop_reply {
            bus.report.replies_dropped += 1;
            if fast {
                // The devices behind a silent one in a Fast Sync Read never hear their turn.
                break;
            }
            continue;
        }
        if impaired && i.bad_crc > 0.0 && bus.draws.uniform() < i.bad_crc {
            // A Fast Sync Read's block: its last data byte (its CRC goes on into the next
            // block's); a status packet: its CRC.
            bus.out[if fast { len - 3 } else { len - 1 }] ^= 0x5A;
            bus.report.replies_damaged += 1;
        }
        if error & status_error::ALERT != 0 {
            bus.report.alert_replies += 1;
        }
        if bus.config.pace_bytes {
            if Instant::now() > at + Duration::from_micros(50) {
                bus.report.wire.late_replies += 1;
            }
            wait_until(at);
        }
        let mut sent = 0;
        while sent < len {
            match nix::unistd::write(&pty.master, &bus.out[sent..len]) {
                Ok(k) => sent += k,
                Err(nix::errno::Errno::EINTR | nix::errno::Errno::EAGAIN) => {}
                Err(e) => return Err(e.into()),
            }
        }
        bus.report.replies_sent += 1;
    }
    Ok(())
}
