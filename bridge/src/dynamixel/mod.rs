//! A Dynamixel Protocol 2.0 bus as a device link of the bridge (`docs/dynamixel.md`).
//!
//! - [`config`]: the bus's settings (port, baud, the servos winding the tendons, the sensor
//!   boards' registers), validated with errors naming the key.
//! - [`link`]: [`link::DynamixelLink`], the bridge's [`crate::link::DeviceLink`] over the
//!   `dynamixel2` crate on a `serial2` port: configure, activate, one Sync Write of Goal Current
//!   and one Fast Sync Read or Sync Read (+ a Bulk Read for boards outside the present block)
//!   per cycle, paced by the link itself (a polled bus has no device clock), deactivate.
//! - [`wire`]: the device side of Protocol 2.0 (instruction packets in, status packets out) and
//!   the link's reader of status packets and Fast Sync Read replies; the link writes its
//!   instructions with the `dynamixel2` crate.
//! - [`fake`]: `xneck-fake-dynamixel`, XM430-W350 control tables and sensor boards on one end of
//!   a pseudo-terminal, the simulated arm behind them, each packet paced by its bytes.
//! - [`units`]: what both ends and an in-process reference compute identically: tension ↔
//!   current units and Goal Current's rounding (error feedback or nearest), the encoders'
//!   counts, the velocity estimate, the tension loop.
//! - [`twin`]: [`twin::BusTwin`], the bus's quantization between the controller and the arm of
//!   an in-process run (`xneck run --offline` of a Dynamixel experiment).

pub mod config;
pub mod fake;
pub mod fake_cli;
pub mod link;
pub mod process_cli;
pub mod twin;
pub mod units;
pub mod wire;

use crate::link::DeviceFault;

/// Baud rates of Dynamixel's table that the link accepts (bps), up to 4 Mbps.
pub const BAUD_TABLE: [u32; 7] = [9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000];
/// Baud rate register values (address 8) of [`BAUD_TABLE`], in order.
pub const BAUD_REGISTER: [u8; 7] = [0, 1, 2, 3, 4, 5, 6];
/// Last address of a control table the link addresses.
pub const MAX_ADDRESS: u16 = 1023;

/// Model number of the XM430-W350 (address 0).
pub const XM430_W350: u16 = 1020;
/// Model number of the fake bus's joint-encoder board (a 14-bit AS5048-class sensor).
pub const ENCODER_BOARD: u16 = 0x5A00;
/// Model number of the fake bus's load-cell board.
pub const LOAD_CELL_BOARD: u16 = 0x5A01;

/// Model Number (2 bytes, EEPROM).
pub const MODEL_NUMBER: u16 = 0;
/// Firmware Version (1 byte).
pub const FIRMWARE_VERSION: u16 = 6;
/// ID (1 byte).
pub const ID: u16 = 7;
/// Baud Rate (1 byte).
pub const BAUD_RATE: u16 = 8;
/// Return Delay Time (1 byte, 2 µs units).
pub const RETURN_DELAY_TIME: u16 = 9;
/// Operating Mode (1 byte): 0 current control.
pub const OPERATING_MODE: u16 = 11;
/// Current Limit (2 bytes).
pub const CURRENT_LIMIT: u16 = 38;
/// Torque Enable (1 byte).
pub const TORQUE_ENABLE: u16 = 64;
/// Hardware Error Status (1 byte).
pub const HARDWARE_ERROR_STATUS: u16 = 70;
/// Bus Watchdog (1 byte, signed: 0 off, 1..=127 on in 20 ms units, -1 its error latched).
pub const BUS_WATCHDOG: u16 = 98;
/// Bus Watchdog -1: the servo heard nothing within its time and stopped; writing 0 clears it.
pub const WATCHDOG_ERROR: u8 = 0xFF;
/// Goal Current (2 bytes, signed, current units).
pub const GOAL_CURRENT: u16 = 102;
/// Present Current (2 bytes, signed): the first of the present block.
pub const PRESENT_CURRENT: u16 = 126;
/// Present Velocity (4 bytes, signed, 0.229 rev/min).
pub const PRESENT_VELOCITY: u16 = 128;
/// Present Position (4 bytes, signed, 4096 per revolution).
pub const PRESENT_POSITION: u16 = 132;
/// First byte of the block read every cycle (Present Current).
pub const PRESENT_FIRST: u16 = PRESENT_CURRENT;
/// Last byte of the block read every cycle (Present Position's last).
pub const PRESENT_LAST: u16 = 135;
/// Bytes of the present block.
pub const PRESENT_BYTES: u16 = PRESENT_LAST - PRESENT_FIRST + 1;
/// Operating Mode 0: current control.
pub const CURRENT_CONTROL: u8 = 0;

/// The bits of Hardware Error Status (address 70) of an X-series servo.
pub mod hardware_error {
    /// Input voltage out of the operating range.
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    /// Internal temperature past the limit.
    pub const OVERHEATING: u8 = 1 << 2;
    /// The motor's encoder failed.
    pub const MOTOR_ENCODER: u8 = 1 << 3;
    /// Electrical shock (or insufficient power).
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    /// A persistent load past the maximum output.
    pub const OVERLOAD: u8 = 1 << 5;
}

/// The cause in Hardware Error Status `status`, most serious first (several bits may be set;
/// the cause is the first of them in this order: electrical shock, overheating, overload,
/// input voltage, motor encoder).
pub fn hardware_fault(status: u8) -> DeviceFault {
    use hardware_error::*;
    [
        (ELECTRICAL_SHOCK, DeviceFault::ElectricalShock),
        (OVERHEATING, DeviceFault::Overheating),
        (OVERLOAD, DeviceFault::Overload),
        (INPUT_VOLTAGE, DeviceFault::InputVoltage),
        (MOTOR_ENCODER, DeviceFault::MotorEncoder),
    ]
    .into_iter()
    .find(|(bit, _)| status & bit != 0)
    .map_or(DeviceFault::Unknown, |(_, f)| f)
}

/// The wire time of `bytes` bytes at `baud` (10 bits a byte: start, 8 data, stop) (ns).
pub fn wire_ns(bytes: usize, baud: u32) -> u64 {
    (bytes as u64 * 10 * 1_000_000_000).div_ceil(u64::from(baud))
}
