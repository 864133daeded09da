//! Computed-torque control of one output q = J·α of the n-X tendon arm (the paper's eqs. 5–9),
//! with the minimum-tension distribution over the two tendons.
//!
//! Pure numeric core: no IPC, no logging, no allocation on [`ComputedTorque::step`]. The process
//! that answers joint states with it is `xneck-controller-node`; the closed loop against the
//! simulated arm is `xneck-offline` (`closed_loop`), so that the controller never links plant
//! code and the plant never links the control law.
#![warn(missing_docs)]

mod config;
pub mod ctc;
pub mod distribution;
mod error;

pub use config::{ControllerConfig, MAX_RATE_HZ};
pub use ctc::{ComputedTorque, ControlOutput, TargetSample};
pub use error::ControllerError;
