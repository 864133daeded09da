//! Plant simulators: the n-X tendon arm ([`arm`]) and the flexible load ([`flexible`]), the
//! command guard every plant role applies ([`guard`]), and their processes.
//!
//! Everything here steps on an injected `dt`; nothing reads the wall clock.
#![warn(missing_docs)]

pub mod arm;
pub mod flexible;
pub mod flexible_process;
pub mod guard;
pub mod integrate;
pub mod open_loop;
pub mod process;
pub mod process_cli;
