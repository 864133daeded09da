//! Computed-torque control of one output q = J·α of the n-X tendon arm (the paper's eqs. 5–9),
//! with the minimum-tension distribution over the two tendons.
//!
//! Pure numeric core: no IPC, no logging, no allocation on [`ComputedTorque::step`]. The closed
//! loop against the simulated arm lives in `xneck-plant` (`closed_loop`), which depends on this
//! crate, so that the controller never links plant code.
#![warn(missing_docs)]

mod config;
pub mod ctc;
pub mod distribution;
mod error;
pub mod process;
pub mod process_cli;

pub use config::{ControllerConfig, MAX_RATE_HZ};
pub use ctc::{ComputedTorque, ControlOutput, TargetSample};
pub use error::ControllerError;
