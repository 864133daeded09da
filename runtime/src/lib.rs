//! The process side of xneck: fixed-size messages, the one place that names services, the
//! iceoryx2 layer (`ipc`) and its futex wake-up (`futex`), the ready/start/stop protocol (`control`), real-time settings, the
//! structured logs of a process (`logging`), what every process main shares (`process`) and the
//! latency distributions every report gives (`latency`).
//!
//! The algorithm crates (`xneck-common`, the plant, controller and shaper models, the offline
//! runs) never depend on this crate; the process nodes, the bridge, the run library and the
//! gateway do.
#![warn(missing_docs)]

pub mod control;
pub mod futex;
pub mod gateway;
pub mod ipc;
pub mod latency;
pub mod logging;
pub mod messages;
pub mod process;
pub mod realtime;
pub mod services;
