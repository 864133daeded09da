//! Plant simulators: the n-X tendon arm ([`arm`]) and the flexible load ([`flexible`]), the
//! settings of a plant run ([`config`]) and the command guard every plant role applies
//! ([`guard`]). The processes that pace them are `xneck-plant-node`.
//!
//! Everything here steps on an injected `dt`; nothing reads the wall clock.
#![warn(missing_docs)]

pub mod arm;
pub mod config;
mod error;
pub mod excitation;
pub mod flexible;
pub mod guard;
pub mod integrate;
pub mod open_loop;
pub mod sensors;
pub mod signal_path;
