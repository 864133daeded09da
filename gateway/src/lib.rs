//! The gateway of a run split over hosts: on each host it forwards the run's iceoryx2 services
//! that cross to another host to Zenoh, under readable keys `xneck/<run-id>/<service>` (the
//! service names of `xneck_runtime::services`), and the services that come from another host
//! back from Zenoh. Every sample carries a small header (`wire`): a sample of the wrong type,
//! version or size is refused and counted, never applied.
//!
//! The plant, controller and shaper stay on iceoryx2 only; Zenoh and its threads live in this
//! process. [`ros2`] (binary `xneck-ros2`) publishes a running run on ROS 2 over rmw_zenoh. `docs/distributed.md` describes the design, the trust model and what is not done yet.
#![warn(missing_docs)]

pub mod bench;
pub mod config;
pub mod gateway;
pub mod ros2;
pub mod watch;
pub mod wire;

pub use config::{GatewayConfig, Stream, check};
pub use gateway::run;
pub use xneck_runtime::gateway::GatewayReport;

use xneck_runtime::control::FaultCause;
use xneck_runtime::ipc::IpcError;

/// Why a gateway could not start or forward.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// A setting breaks its rule.
    #[error(transparent)]
    Config(#[from] xneck_runtime::gateway::GatewaySettingError),
    /// This host's iceoryx2 side failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Zenoh refused a configuration, a declaration or a transfer.
    #[error("zenoh, {what}: {detail}")]
    Zenoh {
        /// The key expression, configuration key or step.
        what: String,
        /// Zenoh's message.
        detail: String,
    },
    /// Exported streams found no reader on another host in time.
    #[error(
        "no reader on another host for {} within {timeout_ms} ms (is the other host's gateway running, and do listen/connect name each other?)",
        names(streams)
    )]
    NoPeer {
        /// The streams still without a reader.
        streams: Vec<Stream>,
        /// `link_timeout_ms`.
        timeout_ms: u64,
    },
    /// No plant of the run to export published on this host in time (`xneck-ros2`).
    #[error(
        "no plant of run {run_id} publishes in iceoryx2 domain {domain} within {wait_s} s (is the run going, and are --run-id and --ipc-domain its?)"
    )]
    NoRun {
        /// The run id asked for.
        run_id: String,
        /// The iceoryx2 domain looked in.
        domain: String,
        /// `wait_for_run_s`.
        wait_s: f64,
    },
    /// A stream's thread could not be started.
    #[error("starting a stream thread: {0}")]
    Thread(String),
    /// A stream's thread panicked.
    #[error("a stream thread panicked")]
    Panicked,
}

/// The environment variable Zenoh 1.10 reads its runtimes' layout from (RON), once, when its
/// first runtime starts.
pub const ZENOH_RUNTIME_ENV: &str = "ZENOH_RUNTIME";

/// The gateway's layout of Zenoh's runtimes: every one handed over to the receiving runtime,
/// with one worker thread. The worker that polls the link's socket then runs the receive and the
/// subscriber's callback itself; with Zenoh's default layout (five runtimes, two receiving
/// workers) a sample woke the runtime the link was opened on, which woke a receiving worker,
/// which woke the other one: two extra thread hops each way (`docs/distributed.md`, "Where the
/// time goes").
pub const ONE_ZENOH_WORKER: &str = "(rx: (worker_threads: 1), net: (handover: rx), acc: (handover: rx), tx: (handover: rx), app: (handover: rx))";

/// Sets [`ZENOH_RUNTIME_ENV`] to [`ONE_ZENOH_WORKER`] unless the user set it. Call it first in
/// `main`, while the process has one thread.
pub fn one_zenoh_worker_unless_set() {
    if std::env::var_os(ZENOH_RUNTIME_ENV).is_none() {
        #[allow(unsafe_code)]
        // SAFETY: called first in `main`, before any other thread exists that could read the
        // environment at the same time.
        unsafe {
            std::env::set_var(ZENOH_RUNTIME_ENV, ONE_ZENOH_WORKER);
        }
    }
}

fn names(streams: &[Stream]) -> String {
    streams.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
}

impl xneck_runtime::process::Fault for GatewayError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            GatewayError::Config(_) | GatewayError::Thread(_) => FaultCause::Setup,
            GatewayError::Ipc(_) => FaultCause::Ipc,
            GatewayError::NoPeer { .. } | GatewayError::NoRun { .. } => FaultCause::Timeout,
            GatewayError::Zenoh { .. } => FaultCause::Other,
            GatewayError::Panicked => FaultCause::Panic,
        }
    }
}
