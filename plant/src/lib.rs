//! Plant simulators: the n-X tendon arm ([`arm`]) and the flexible load ([`flexible`]).
//!
//! Everything here steps on an injected `dt`; nothing reads the wall clock.
#![warn(missing_docs)]

pub mod arm;
pub mod flexible;
pub mod integrate;
pub mod open_loop;
pub mod process;
