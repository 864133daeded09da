//! Library side of the `xneck` tool: the pieces that the binary's subcommands and the
//! integration tests share.

pub mod bench;
pub mod experiment;
pub mod hosts;
pub mod plot;
pub mod recorder;
pub mod steal;
pub mod supervisor;
