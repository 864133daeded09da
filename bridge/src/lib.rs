//! The hardware bridge: a real prototype in place of the simulated plant.
//!
//! Whatever publishes `JointState` on a run's `joint_state()` service and consumes
//! `TensionCommand` on `tension_command()` is a plant. The bridge ([`bridge::run`], binary
//! `xneck-bridge`) does that for a device reached over a [`link::DeviceLink`]; the UDP link speaks
//! the versioned protocol of [`protocol`] (`docs/bridge-protocol.md`). The fake device
//! ([`device::run`], binary `xneck-fake-device`) is the other end: the simulated arm behind the
//! same protocol, with seeded impairments, for tests and for trying a link before the hardware.
#![warn(missing_docs)]

pub mod bridge;
pub mod config;
pub mod device;
pub mod dynamixel;
pub mod fake_device_cli;
pub mod impair;
pub mod link;
pub mod process_cli;
pub use xneck_protocol as protocol;

/// Joints a state can carry (the messages' limit).
pub const MAX_JOINTS: usize = xneck_common::MAX_JOINTS;
const _: () = assert!(protocol::MAX_JOINTS == MAX_JOINTS, "the device protocol carries the messages' joints");
