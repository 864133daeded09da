//! The plant roles as processes over `xneck-runtime`: the simulated arm ([`arm`]) and the
//! flexible load ([`flexible`]), each paced in lockstep or in real time, and their command line
//! ([`cli`], shared by the `xneck-plant` binary and `xneck run`). The models themselves are
//! `xneck-plant`, which knows nothing of processes.
#![warn(missing_docs)]

pub mod arm;
pub mod cli;
pub mod flexible;
