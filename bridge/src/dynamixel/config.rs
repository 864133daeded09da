//! Settings of the Dynamixel bus ([`DynamixelConfig`], the experiment's `[dynamixel]`) and of
//! the bridge process on it ([`DynamixelBridgeConfig`]: the bus-independent `[bridge]` keys plus
//! the bus). Every rule's error names its key (`actuators[1].id`, `sensors[0].address`, …).

use super::{BAUD_TABLE, MAX_ADDRESS, PRESENT_FIRST, PRESENT_LAST, XM430_W350};
use crate::config::{BridgeSettings, ConfigError, UdpPlantConfig};
use serde::{Deserialize, Serialize};

/// A Dynamixel setting that breaks its rule: the key (with its list index), the rule, the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid setting `{key}`: {rule} (got {value})")]
pub struct BusConfigError {
    /// The key, e.g. `dynamixel.actuators[1].id`.
    pub key: String,
    /// The rule.
    pub rule: &'static str,
    /// The offending value, as written.
    pub value: String,
}

fn bad(key: impl Into<String>, rule: &'static str, value: impl ToString) -> BusConfigError {
    BusConfigError { key: key.into(), rule, value: value.to_string() }
}

impl From<ConfigError> for BusConfigError {
    fn from(e: ConfigError) -> Self {
        bad(format!("bridge.{}", e.field), e.rule, e.value)
    }
}

/// Which tendon a winch pulls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Tendon {
    /// f_L, the first tension.
    Left,
    /// f_R, the second tension.
    Right,
}

impl Tendon {
    /// Index into `[f_L, f_R]`.
    pub fn index(self) -> usize {
        match self {
            Tendon::Left => 0,
            Tendon::Right => 1,
        }
    }
}

/// What a sensor register measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quantity {
    /// α of joint `index` (rad, after `scale` and `offset`).
    JointAngle,
    /// The tension of tendon `index` (0 left, 1 right) (N, after `scale` and `offset`).
    TendonTension,
}

/// How Goal Current's whole units are taken from the wanted (fractional) current, per actuator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CurrentRounding {
    /// Error feedback (first-order noise shaping, as a sigma-delta modulator): each cycle the
    /// wanted units plus the residual carried from the cycle before, rounded to the nearest
    /// unit; the new residual is carried on (held to ±1 unit; cleared on activate, deactivate
    /// and whenever the current limit clamps). The applied current's running mean is the wanted
    /// one and its rounding error moves to high frequency (alternating units at up to half the
    /// cycle rate), far above the arm's modes.
    #[default]
    ErrorFeedback,
    /// Each cycle the nearest unit on its own: a change of less than half a unit (0.12 N with
    /// the default winch) never reaches the arm.
    Nearest,
}

/// One servo in current control (XM430-W350 by default) winding one tendon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Bus id, 0..=252, unique on the bus. Default 1.
    pub id: u8,
    /// The tendon its winch pulls. Default left.
    pub tendon: Tendon,
    /// Winch (spool) radius r_w (m), > 0. Default 0.02 (one current unit, 2.69 mA, is then
    /// 0.24 N of tension; the current limit 285 N).
    pub winch_radius_m: f64,
    /// Torque per current k_t (N·m/A), > 0: tension f → current f·r_w/k_t. Default 1.78 (the
    /// XM430-W350's stall torque over stall current at 12 V, 4.1 N·m / 2.3 A).
    pub torque_constant_nm_per_a: f64,
    /// One unit of Goal/Present Current (mA), > 0. Default 2.69 (X-series).
    pub current_unit_ma: f64,
    /// +1 when positive current winds the tendon in, -1 when it pays it out. Default 1.
    pub direction: i8,
    /// Largest current the link commands (mA), > 0 and at most 32767 units. Default 3209
    /// (the XM430-W350's Current Limit, 1193 units).
    pub current_limit_ma: f64,
    /// Model number the servo must answer a ping with. Default 1020 (XM430-W350).
    pub model: u16,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self {
            id: 1,
            tendon: Tendon::Left,
            winch_radius_m: 0.02,
            torque_constant_nm_per_a: 1.78,
            current_unit_ma: 2.69,
            direction: 1,
            current_limit_ma: 3209.0,
            model: XM430_W350,
        }
    }
}

/// One register of a sensor board (a joint encoder, a load cell) answering Protocol 2.0 with a
/// control table of its own: value = raw · `scale` + `offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Bus id of the board, 0..=252; one board may carry several registers. Default 11.
    pub id: u8,
    /// Model number the board must answer a ping with. Default 0x5A00 (the fake bus's encoder
    /// board).
    pub model: u16,
    /// First byte of the register in the board's control table (0..=1023). Default 132 (the
    /// X-series' Present Position, so the board joins the actuators' Sync Read).
    pub address: u16,
    /// Register width (1, 2 or 4 bytes, little-endian). Default 2.
    pub bytes: u8,
    /// Two's complement (true) or unsigned (false). Default false.
    pub signed: bool,
    /// What it measures. Default joint angle.
    pub quantity: Quantity,
    /// The joint (0..joints) or tendon (0 left, 1 right) it measures. Default 0.
    pub index: usize,
    /// Units per count (rad or N), finite and nonzero. Default 2π/16384 (a 14-bit encoder).
    pub scale: f64,
    /// Value at zero counts (rad or N), finite. Default -π (counts 8192 read α = 0).
    pub offset: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            id: 11,
            model: super::ENCODER_BOARD,
            address: super::PRESENT_POSITION,
            bytes: 2,
            signed: false,
            quantity: Quantity::JointAngle,
            index: 0,
            scale: std::f64::consts::TAU / 16384.0,
            offset: -std::f64::consts::PI,
        }
    }
}

impl SensorConfig {
    /// The register's value for `raw` counts.
    pub fn value(&self, raw: i64) -> f64 {
        raw as f64 * self.scale + self.offset
    }

    /// The counts a register holds for `value`: rounded to the nearest count, saturated to the
    /// register's range.
    pub fn counts(&self, value: f64) -> i64 {
        let bits = 8 * u32::from(self.bytes);
        let (lo, hi) = if self.signed {
            (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
        } else {
            (0, (1i64 << bits) - 1)
        };
        let raw = ((value - self.offset) / self.scale).round();
        if raw.is_nan() { 0 } else { (raw.clamp(lo as f64, hi as f64)) as i64 }
    }

    /// What a board reading `value` reports: [`Self::value`] of [`Self::counts`].
    pub fn quantize(&self, value: f64) -> f64 {
        self.value(self.counts(value))
    }

    /// The raw counts in the register's little-endian bytes.
    pub fn decode(&self, bytes: &[u8]) -> i64 {
        let mut word = [0u8; 8];
        let n = usize::from(self.bytes);
        word[..n].copy_from_slice(&bytes[..n]);
        let raw = u64::from_le_bytes(word);
        if self.signed {
            let shift = 64 - 8 * n as u32;
            ((raw << shift) as i64) >> shift
        } else {
            raw as i64
        }
    }

    /// One past the register's last byte.
    pub fn end(&self) -> u16 {
        self.address + u16::from(self.bytes)
    }
}

/// The tension loop on the load cells (where `sensors` has tendon tensions): per period,
/// i = (f_cmd + kp·e + ∫ki·e dt)·r_w/k_t with e = f_cmd − f_measured, the integral held to
/// ±`max_correction_n` and frozen while the current saturates (anti-windup).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TensionLoopConfig {
    /// Proportional gain (N of correction per N of error, dimensionless), ≥ 0. Default 0.5.
    pub kp: f64,
    /// Integral gain (N of correction per N·s of error, 1/s), ≥ 0. Default 50.
    pub ki_per_s: f64,
    /// Largest correction the integral may hold (N), > 0. Default 20.
    pub max_correction_n: f64,
}

impl Default for TensionLoopConfig {
    fn default() -> Self {
        Self { kp: 0.5, ki_per_s: 50.0, max_correction_n: 20.0 }
    }
}

/// The Dynamixel Protocol 2.0 bus: the serial port, the servos winding the tendons, the sensor
/// boards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamixelConfig {
    /// Serial port (a USB adapter such as the U2D2, `/dev/ttyUSB0`; the fake bus's pty link).
    /// Default `/dev/ttyUSB0`.
    pub port: String,
    /// Baud rate, one of Dynamixel's table up to 4 Mbps: 9600, 57600, 115200, 1000000, 2000000,
    /// 3000000, 4000000. Default 4000000.
    pub baud: u32,
    /// Return Delay Time written to every device at configure (µs, even, 0..=508). Default 0.
    pub return_delay_us: u16,
    /// Bus Watchdog written to every actuator at configure (ms, a multiple of 20, 0 = off,
    /// at most 2540): a servo with its torque on that hears no instruction for longer stops
    /// (Goal Current 0, refused until cleared). In lockstep it must outlast the link's longest
    /// silence, a missing reply's wait and the drain after it (2 × `setup_timeout_ms`).
    /// Default 500.
    pub bus_watchdog_ms: u16,
    /// Real time: longest wait for a cycle's replies (µs, 1..=1000000): a servo silent past it
    /// is a missing reply (counted; the bridge's watchdog decides). Lockstep waits
    /// `setup_timeout_ms` instead (a reply later than the wait would be taken for the next
    /// cycle's). Default 700.
    pub reply_timeout_us: u32,
    /// Longest wait for one reply while configuring, and for a cycle's replies in lockstep
    /// (ms, 1..=10000). Default 100.
    pub setup_timeout_ms: u32,
    /// How long to retry opening `port` until it exists (ms, 0..=60000: the fake bus creates
    /// its link when it starts). Default 5000.
    pub open_timeout_ms: u32,
    /// Cut-off of the low-pass on the encoders' finite difference that gives α̇ (Hz, > 0);
    /// none: the raw difference. Default 200.
    pub velocity_cutoff_hz: Option<f64>,
    /// The tension loop on the load cells (used only with tendon-tension sensors).
    pub tension_loop: TensionLoopConfig,
    /// How Goal Current is rounded to whole current units: `"error-feedback"` (the residual
    /// carried to the next cycle, so the mean current is the wanted one) or `"nearest"` (each
    /// cycle on its own). Default error-feedback.
    pub current_rounding: CurrentRounding,
    /// Read the present block with Fast Sync Read (0x8A: one status packet for every device,
    /// 20 bytes fewer on the wire per cycle with 4 devices) where every device of it answers
    /// one at configure (X-series firmware v45 on); else, or false, Sync Read. Default true.
    pub fast_sync_read: bool,
    /// The servos, one per tendon. Default ids 1 (left) and 2 (right).
    pub actuators: Vec<ActuatorConfig>,
    /// The sensor registers: one joint angle per joint, tendon tensions optional. Default two
    /// encoder boards, ids 11 (α₁) and 12 (α₂).
    pub sensors: Vec<SensorConfig>,
}

impl Default for DynamixelConfig {
    fn default() -> Self {
        Self {
            port: "/dev/ttyUSB0".into(),
            baud: 4_000_000,
            return_delay_us: 0,
            bus_watchdog_ms: 500,
            reply_timeout_us: 700,
            setup_timeout_ms: 100,
            open_timeout_ms: 5000,
            velocity_cutoff_hz: Some(200.0),
            tension_loop: TensionLoopConfig::default(),
            current_rounding: CurrentRounding::ErrorFeedback,
            fast_sync_read: true,
            actuators: vec![
                ActuatorConfig { id: 1, tendon: Tendon::Left, ..ActuatorConfig::default() },
                ActuatorConfig { id: 2, tendon: Tendon::Right, ..ActuatorConfig::default() },
            ],
            sensors: vec![
                SensorConfig { id: 11, index: 0, ..SensorConfig::default() },
                SensorConfig { id: 12, index: 1, ..SensorConfig::default() },
            ],
        }
    }
}

impl DynamixelConfig {
    /// Checks every rule for an arm of `joints` joints; the error names the key (`dynamixel.…`).
    pub fn validate(&self, joints: usize) -> Result<(), BusConfigError> {
        let k = |key: &str| format!("dynamixel.{key}");
        if self.port.is_empty() {
            return Err(bad(k("port"), "must name a serial port", "\"\""));
        }
        if !BAUD_TABLE.contains(&self.baud) {
            return Err(bad(
                k("baud"),
                "must be one of Dynamixel's baud rates the link supports: 9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000",
                self.baud,
            ));
        }
        if self.return_delay_us > 508 || !self.return_delay_us.is_multiple_of(2) {
            return Err(bad(k("return_delay_us"), "must be even and within 0..=508", self.return_delay_us));
        }
        if self.bus_watchdog_ms > 2540 || !self.bus_watchdog_ms.is_multiple_of(20) {
            return Err(bad(
                k("bus_watchdog_ms"),
                "must be a multiple of 20 within 0..=2540 (0 = off)",
                self.bus_watchdog_ms,
            ));
        }
        if !(1..=1_000_000).contains(&self.reply_timeout_us) {
            return Err(bad(k("reply_timeout_us"), "must be within 1..=1000000", self.reply_timeout_us));
        }
        if !(1..=10_000).contains(&self.setup_timeout_ms) {
            return Err(bad(k("setup_timeout_ms"), "must be within 1..=10000", self.setup_timeout_ms));
        }
        if self.open_timeout_ms > 60_000 {
            return Err(bad(k("open_timeout_ms"), "must be within 0..=60000", self.open_timeout_ms));
        }
        if let Some(hz) = self.velocity_cutoff_hz
            && !(hz > 0.0 && hz.is_finite())
        {
            return Err(bad(k("velocity_cutoff_hz"), "must be > 0 and finite (or unset)", hz));
        }
        let t = &self.tension_loop;
        for (key, v) in [("tension_loop.kp", t.kp), ("tension_loop.ki_per_s", t.ki_per_s)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(bad(k(key), "must be >= 0 and finite", v));
            }
        }
        if !(t.max_correction_n > 0.0 && t.max_correction_n.is_finite()) {
            return Err(bad(
                k("tension_loop.max_correction_n"),
                "must be > 0 and finite",
                t.max_correction_n,
            ));
        }
        let mut ids: Vec<(u8, String)> = Vec::new();
        let mut tendons = [None::<usize>; 2];
        for (i, a) in self.actuators.iter().enumerate() {
            let key = |f: &str| k(&format!("actuators[{i}].{f}"));
            if a.id > 252 {
                return Err(bad(key("id"), "must be within 0..=252", a.id));
            }
            if let Some((_, first)) = ids.iter().find(|(id, _)| *id == a.id) {
                return Err(bad(key("id"), "must be unique on the bus", format!("{} (also {first})", a.id)));
            }
            ids.push((a.id, key("id")));
            if let Some(first) = tendons[a.tendon.index()] {
                return Err(bad(
                    key("tendon"),
                    "one actuator per tendon",
                    format!("{:?} (also actuators[{first}])", a.tendon).to_lowercase(),
                ));
            }
            tendons[a.tendon.index()] = Some(i);
            for (f, v) in [
                ("winch_radius_m", a.winch_radius_m),
                ("torque_constant_nm_per_a", a.torque_constant_nm_per_a),
                ("current_unit_ma", a.current_unit_ma),
                ("current_limit_ma", a.current_limit_ma),
            ] {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(bad(key(f), "must be > 0 and finite", v));
                }
            }
            if a.current_limit_ma / a.current_unit_ma > 32767.0 {
                return Err(bad(
                    key("current_limit_ma"),
                    "must be at most 32767 current units",
                    a.current_limit_ma,
                ));
            }
            if a.direction != 1 && a.direction != -1 {
                return Err(bad(key("direction"), "must be 1 or -1", a.direction));
            }
        }
        for (tendon, name) in [(0, "left"), (1, "right")] {
            if tendons[tendon].is_none() {
                return Err(bad(
                    k("actuators"),
                    "every tendon needs an actuator (left and right)",
                    format!("none for the {name} tendon"),
                ));
            }
        }
        let mut angles = vec![None::<usize>; joints];
        let mut cells = [None::<usize>; 2];
        for (i, s) in self.sensors.iter().enumerate() {
            let key = |f: &str| k(&format!("sensors[{i}].{f}"));
            if s.id > 252 {
                return Err(bad(key("id"), "must be within 0..=252", s.id));
            }
            if let Some((_, first)) = ids.iter().find(|(id, f)| *id == s.id && f.contains("actuators")) {
                return Err(bad(
                    key("id"),
                    "must not be an actuator's id",
                    format!("{} (also {first})", s.id),
                ));
            }
            if !matches!(s.bytes, 1 | 2 | 4) {
                return Err(bad(key("bytes"), "must be 1, 2 or 4", s.bytes));
            }
            if s.address > MAX_ADDRESS || s.end() > MAX_ADDRESS + 1 {
                return Err(bad(
                    key("address"),
                    "the register must lie within the control table's 0..=1023",
                    s.address,
                ));
            }
            if !(s.scale != 0.0 && s.scale.is_finite()) {
                return Err(bad(key("scale"), "must be finite and nonzero", s.scale));
            }
            if !s.offset.is_finite() {
                return Err(bad(key("offset"), "must be finite", s.offset));
            }
            for (j, other) in self.sensors[..i].iter().enumerate() {
                if other.id == s.id && s.address < other.end() && other.address < s.end() {
                    return Err(bad(
                        key("address"),
                        "must not overlap another register of the same board",
                        format!(
                            "{}..{} (sensors[{j}] is {}..{})",
                            s.address,
                            s.end(),
                            other.address,
                            other.end()
                        ),
                    ));
                }
                if other.id == s.id && other.model != s.model {
                    return Err(bad(
                        key("model"),
                        "one board, one model number",
                        format!("{} (sensors[{j}] has {})", s.model, other.model),
                    ));
                }
            }
            let slot = match s.quantity {
                Quantity::JointAngle => angles.get_mut(s.index),
                Quantity::TendonTension => cells.get_mut(s.index),
            };
            let Some(slot) = slot else {
                return Err(bad(
                    key("index"),
                    "must name a joint (0..joints) or a tendon (0 left, 1 right)",
                    s.index,
                ));
            };
            if let Some(first) = slot.replace(i) {
                return Err(bad(
                    key("index"),
                    "one register per quantity",
                    format!("{} (also sensors[{first}])", s.index),
                ));
            }
        }
        if let Some(j) = angles.iter().position(Option::is_none) {
            return Err(bad(
                k("sensors"),
                "every joint needs an angle sensor",
                format!("none for joint {j}"),
            ));
        }
        if cells.iter().any(Option::is_some) && cells.iter().any(Option::is_none) {
            return Err(bad(
                k("sensors"),
                "load cells on both tendons or on none",
                "one tendon-tension sensor",
            ));
        }
        Ok(())
    }

    /// The actuator pulling tendon `t` (0 left, 1 right). Validated settings have one.
    pub fn actuator(&self, t: usize) -> Option<&ActuatorConfig> {
        self.actuators.iter().find(|a| a.tendon.index() == t)
    }

    /// Whether every register of board `id` lies within the actuators' present block
    /// (126..=135), so that the board joins their Sync Read.
    pub fn in_sync_read(&self, id: u8) -> bool {
        self.sensors
            .iter()
            .filter(|s| s.id == id)
            .all(|s| s.address >= PRESENT_FIRST && s.end() <= PRESENT_LAST + 1)
    }

    /// The distinct sensor board ids, in order of first mention.
    pub fn boards(&self) -> impl Iterator<Item = (u8, u16)> + '_ {
        self.sensors
            .iter()
            .enumerate()
            .filter(|(i, s)| !self.sensors[..*i].iter().any(|o| o.id == s.id))
            .map(|(_, s)| (s.id, s.model))
    }

    /// Whether the load cells close a tension loop.
    pub fn has_load_cells(&self) -> bool {
        self.sensors.iter().any(|s| s.quantity == Quantity::TendonTension)
    }
}

/// The bridge process on a Dynamixel bus: the bus-independent keys of `[bridge]` (joints,
/// period, time-outs, watchdog, tension limits, wait, realtime; its UDP addresses play no part)
/// and the bus.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamixelBridgeConfig {
    /// The bridge loop's settings (as for a UDP device).
    pub bridge: UdpPlantConfig,
    /// The bus.
    pub dynamixel: DynamixelConfig,
    /// Lockstep (poll again as soon as the command is written) or real time (poll at
    /// start + k·period: the link is the clock). Default lockstep.
    pub pacing: xneck_plant::config::Pacing,
}

impl DynamixelBridgeConfig {
    /// Checks every rule; the error names the key.
    pub fn validate(&self) -> Result<(), BusConfigError> {
        self.settings()?;
        self.dynamixel.validate(self.bridge.joints)?;
        let bus = &self.dynamixel;
        if self.pacing == xneck_plant::config::Pacing::Lockstep
            && bus.bus_watchdog_ms != 0
            && u32::from(bus.bus_watchdog_ms) <= 2 * bus.setup_timeout_ms
        {
            return Err(bad(
                "dynamixel.bus_watchdog_ms",
                "in lockstep must be 0 or longer than the link's longest silence, 2 × setup_timeout_ms (a missing reply's wait and the drain after it)",
                bus.bus_watchdog_ms,
            ));
        }
        Ok(())
    }

    /// The bridge loop's settings, validated.
    pub fn settings(&self) -> Result<BridgeSettings, BusConfigError> {
        Ok(self.bridge.settings()?)
    }
}
