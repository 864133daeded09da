//! The controller role as a process over `xneck-runtime`: answers every joint state with a
//! tension command ([`control`]) or with an excitation's tensions ([`player`]), and its command
//! line ([`cli`], shared by the `xneck-controller` binary and `xneck run`). The control law is `xneck-controller`, which
//! knows nothing of processes.
#![warn(missing_docs)]

pub mod cli;
pub mod control;
pub mod player;
