//! The bare transport ping-pong of `xneck bench transport` ([`transport`]): no model, no
//! controller, the same fixed-size messages over iceoryx2 (each wait strategy), UDP, a Unix
//! socket and — through the gateway crate's links — Zenoh; the CPU time a side spent
//! ([`CpuTime`]). A crate of its own so that the gateway links these loops without the report
//! and plot code of the benchmarks.
//!
//! Rules: every figure comes from a run of this code on the machine the report describes; nothing
//! here asserts a timing.
#![warn(missing_docs)]

pub mod transport;

use serde::{Deserialize, Serialize};
use std::time::Duration;

/// What a benchmark can fail at.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A file or socket operation.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The iceoryx2 layer.
    #[error(transparent)]
    Ipc(#[from] xneck_runtime::ipc::IpcError),
    /// The answering process misbehaved (did not start, connect, or report).
    #[error("echo process: {0}")]
    Echo(String),
    /// A bad option.
    #[error("invalid benchmark option: {0}")]
    Option(String),
    /// Writing a report file or plot.
    #[error("report: {0}")]
    Report(String),
    /// A real run of the process set could not be launched or recorded.
    #[error("run: {0}")]
    Run(String),
    /// A link implemented outside this crate (Zenoh, in the gateway crate) failed.
    #[error("link: {0}")]
    Link(String),
}

impl BenchError {
    /// Maps an OS error of `what` (a file, a socket) into [`Self::Io`].
    pub fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| Self::Io { what, source }
    }
}

/// CPU time of the calling thread (`RUSAGE_THREAD`) or process, user and system (s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CpuTime {
    /// User time (s).
    pub user_s: f64,
    /// System time (s).
    pub system_s: f64,
}

impl CpuTime {
    /// The calling thread's CPU time so far.
    pub fn thread() -> Self {
        Self::of(nix::sys::resource::UsageWho::RUSAGE_THREAD)
    }

    /// The process's CPU time so far.
    pub fn process() -> Self {
        Self::of(nix::sys::resource::UsageWho::RUSAGE_SELF)
    }

    fn of(who: nix::sys::resource::UsageWho) -> Self {
        let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        nix::sys::resource::getrusage(who)
            .map(|u| Self { user_s: s(u.user_time()), system_s: s(u.system_time()) })
            .unwrap_or_default()
    }

    /// `self − earlier`.
    pub fn since(self, earlier: Self) -> Self {
        Self { user_s: self.user_s - earlier.user_s, system_s: self.system_s - earlier.system_s }
    }
}

/// A duration from seconds given on the command line (> 0, finite).
pub fn seconds(s: f64, what: &str) -> Result<Duration, BenchError> {
    if s > 0.0 && s.is_finite() {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(BenchError::Option(format!("{what} must be > 0 s (got {s})")))
    }
}
