//! The shaper roles as processes over `xneck-runtime`: the reference of the controlled output
//! published ahead of the plant ([`reference`]), the shaped tool poses of a flexible-load move
//! ([`tool_pose`]), and their command line ([`cli`], shared by the `xneck-shaper` binary and
//! `xneck run`). The shaping itself is `xneck-shaper`, which knows nothing of processes.
#![warn(missing_docs)]

pub mod cli;
pub mod reference;
pub mod tool_pose;
