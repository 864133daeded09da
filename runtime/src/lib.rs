//! The process side of xneck: fixed-size messages, the one place that names services, the
//! iceoryx2 layer (`ipc`), the ready/start/stop protocol (`control`), real-time settings, the
//! structured logs of a process (`logging`) and what every process main shares (`process`).
//!
//! The numeric cores (`xneck-common`, the plant, controller and shaper models) never depend on
//! this crate's IPC types; only the processes' `process.rs`/`process_cli.rs` and the launcher do.
#![warn(missing_docs)]

pub mod control;
pub mod gateway;
pub mod ipc;
pub mod latency;
pub mod logging;
pub mod messages;
pub mod process;
pub mod realtime;
pub mod services;
