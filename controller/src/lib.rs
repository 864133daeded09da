//! Computed-torque control of one output of the n-X tendon arm (filled by the controller issue).
#![warn(missing_docs)]
