//! Thin layer over iceoryx2: one node per process, and for every stream a publisher with the
//! notifier that wakes its readers ([`Outlet`]) or a subscriber with its listener ([`Inlet`]).
//!
//! Each run gets its own iceoryx2 file prefix (`xneck_<run-id>_`), so the shared-memory and node
//! files of a run can be found, checked for leaks and cleaned after a crash without touching any
//! other run. Sending and receiving allocate nothing; waiting blocks on the listener (no busy
//! polling) unless the [`WaitStrategy`] says otherwise.

use crate::services::{MAX_PUBLISHERS, MAX_SUBSCRIBERS, RECORDER_BUFFER, RunServices};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Failures of the IPC layer, with the service they concern.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Creating the node, a service or a port failed.
    #[error("iceoryx2 set-up of '{what}': {detail}")]
    Setup {
        /// Node or service name.
        what: String,
        /// iceoryx2's message.
        detail: String,
    },
    /// Sending or receiving failed at run time.
    #[error("iceoryx2 transfer on '{what}': {detail}")]
    Transfer {
        /// Service name.
        what: String,
        /// iceoryx2's message.
        detail: String,
    },
}

fn setup(what: &str, e: impl Debug) -> IpcError {
    IpcError::Setup { what: what.to_string(), detail: format!("{e:?}") }
}

/// How a reader waits for the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Block on the event listener (a futex wake-up per sample; the default).
    #[default]
    Event,
    /// Spin on the subscriber (lowest latency, burns a core; notifies are still sent).
    BusyPoll,
    /// Spin for up to 50 µs, then block on the listener.
    Hybrid,
}

/// How long [`WaitStrategy::Hybrid`] spins before it blocks.
const HYBRID_SPIN: Duration = Duration::from_micros(50);

/// The iceoryx2 file prefix of a run: every file the run creates starts with it.
pub fn file_prefix(run: &RunServices) -> String {
    format!("xneck_{}_", run.run_id())
}

fn run_config(run: &RunServices) -> Result<Config, IpcError> {
    let mut config = Config::global_config().clone();
    let prefix = file_prefix(run);
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| setup(&prefix, e))?;
    Ok(config)
}

/// Files of `run` still present in /dev/shm or under iceoryx2's root directory (for leak checks).
pub fn leftover_files(run: &RunServices) -> Vec<PathBuf> {
    let prefix = file_prefix(run);
    let root = PathBuf::from(Config::global_config().global.root_path().to_string());
    let mut found = Vec::new();
    let mut stack = vec![PathBuf::from("/dev/shm"), root];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if entry.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(path);
            }
        }
    }
    found
}

/// Ends a run's iceoryx2 domain once every process of the run has exited: removes what dead
/// processes left, then the domain's
/// node counter (iceoryx2 keeps that 16-byte segment on purpose, one per file prefix, so a
/// per-run prefix would otherwise leave one behind per run) and returns any other file of the
/// run still present — a leak, or a process that is still alive.
pub fn finish_run(run: &RunServices) -> Vec<PathBuf> {
    // A process killed with SIGKILL leaves its node and ports behind: iceoryx2 removes them once
    // it can tell the owner is dead.
    if let Ok(config) = run_config(run) {
        remove_dead_nodes(&config);
    }
    let suffix = Config::global_config().global.node.global_mgmt_suffix.to_string();
    let (counter, other): (Vec<PathBuf>, Vec<PathBuf>) =
        leftover_files(run).into_iter().partition(|p| p.to_string_lossy().ends_with(&suffix));
    if other.is_empty() {
        for path in counter {
            let _ = std::fs::remove_file(path);
        }
    }
    other
}

/// Cleans what crashed earlier runs left behind (any run id, not only the caller's): a run whose
/// files are all older than `min_age`, with dead nodes and no live one, is over, so every file
/// of it is removed (after iceoryx2's own dead-node cleanup). A run with a younger file is skipped: it
/// may be starting right now (a node being created can look dead for a moment). Returns the
/// run ids whose files were removed.
pub fn clean_stale_runs(min_age: Duration) -> Vec<String> {
    let root = PathBuf::from(Config::global_config().global.root_path().to_string());
    let mut candidates = std::collections::BTreeSet::new();
    let mut stack = vec![PathBuf::from("/dev/shm"), root];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            if entry.path().is_dir() {
                stack.push(entry.path());
                continue;
            }
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(rest) = name.strip_prefix("xneck_") else { continue };
            // The run id ends at one of the underscores; every split that is a valid id is tried
            // (a wrong one matches no node and leaves the files alone).
            for (i, _) in rest.match_indices('_') {
                if let Ok(run) = RunServices::new(&rest[..i]) {
                    candidates.insert(run.run_id().to_string());
                }
            }
        }
    }
    let young = |p: &PathBuf| {
        std::fs::metadata(p)
            .and_then(|m| m.modified())
            .map_or(true, |t| t.elapsed().unwrap_or_default() < min_age)
    };
    let mut cleaned = Vec::new();
    for id in candidates {
        let Ok(run) = RunServices::new(&id) else { continue };
        let Ok(config) = run_config(&run) else { continue };
        if leftover_files(&run).iter().any(young) {
            continue;
        }
        // Only a run with dead nodes and no live one is over. A candidate that is not a run
        // id (a longer split of a live run's file names) has no node at all: never touched.
        let Some(NodeCount { alive: 0, dead: 1.. }) = count_nodes(&config) else { continue };
        remove_dead_nodes(&config);
        for file in leftover_files(&run) {
            let _ = std::fs::remove_file(file);
        }
        cleaned.push(id);
    }
    cleaned
}

/// One process's node in a run.
#[derive(Debug)]
pub struct RunNode {
    node: Node<ipc::Service>,
    config: Config,
}

impl RunNode {
    /// Creates the node `name` in `run` after removing what dead nodes of the same run left behind.
    pub fn new(run: &RunServices, name: &str) -> Result<Self, IpcError> {
        // iceoryx2 warns about running without a config file; that is intended here.
        set_log_level_from_env_or(LogLevel::Error);
        let config = run_config(run)?;
        remove_dead_nodes(&config);
        let node_name = NodeName::new(name).map_err(|e| setup(name, e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            // Termination is the process's business ([`StopFlag`]): one atomic load per tick.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| setup(name, e))?;
        Ok(Self { node, config })
    }

    /// Removes the stale resources of dead nodes of this run; returns how many were removed.
    pub fn remove_dead_nodes(&self) -> usize {
        remove_dead_nodes(&self.config)
    }

    /// A writer on `service`.
    pub fn outlet<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
    ) -> Result<Outlet<T>, IpcError> {
        let (pubsub, event) = self.open::<T>(service)?;
        Ok(Outlet {
            publisher: pubsub.publisher_builder().create().map_err(|e| setup(service, e))?,
            notifier: event.notifier_builder().create().map_err(|e| setup(service, e))?,
            name: service.to_string(),
            service: pubsub,
        })
    }

    /// A reader on `service` keeping the `buffer` newest samples (older ones are overwritten).
    pub fn inlet<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
        buffer: usize,
        strategy: WaitStrategy,
    ) -> Result<Inlet<T>, IpcError> {
        let (pubsub, event) = self.open::<T>(service)?;
        Ok(Inlet {
            subscriber: pubsub
                .subscriber_builder()
                .buffer_size(buffer)
                .create()
                .map_err(|e| setup(service, e))?,
            listener: event.listener_builder().create().map_err(|e| setup(service, e))?,
            name: service.to_string(),
            strategy,
            service: pubsub,
        })
    }

    /// Both sides open the same QoS, so whichever process comes first creates the service.
    fn open<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
    ) -> Result<(PubSubService<T>, iceoryx2::service::port_factory::event::PortFactory<ipc::Service>), IpcError>
    {
        let name = ServiceName::new(service).map_err(|e| setup(service, e))?;
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            // The newest sample replaces the oldest in a full buffer: a control loop wants the
            // latest state, and the recorder's deep buffer makes overwrites (visible as sequence
            // gaps) a sign of a stalled recorder rather than normal operation.
            .enable_safe_overflow(true)
            .history_size(0)
            .subscriber_max_buffer_size(RECORDER_BUFFER)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(MAX_PUBLISHERS)
            .open_or_create()
            .map_err(|e| setup(service, e))?;
        let event =
            self.node.service_builder(&name).event().open_or_create().map_err(|e| setup(service, e))?;
        Ok((pubsub, event))
    }
}

#[derive(Debug, Clone, Copy)]
struct NodeCount {
    alive: usize,
    dead: usize,
}

/// The nodes of a run; `None` if they cannot be listed (then nothing may be deleted).
fn count_nodes(config: &Config) -> Option<NodeCount> {
    let mut count = NodeCount { alive: 0, dead: 0 };
    Node::<ipc::Service>::list(config, |state| {
        // Anything not known to be dead counts as alive: never delete what might be in use.
        match state {
            NodeState::Dead(_) => count.dead += 1,
            _ => count.alive += 1,
        }
        CallbackProgression::Continue
    })
    .ok()?;
    Some(count)
}

fn remove_dead_nodes(config: &Config) -> usize {
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(dead) = state
            && dead.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    });
    removed
}

type PubSubService<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

/// Publisher and the notifier that wakes its readers.
#[derive(Debug)]
pub struct Outlet<T: Debug + Copy + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    name: String,
    service: PubSubService<T>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Outlet<T> {
    /// Subscribers currently connected to this stream (recorder included).
    pub fn readers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes `value` and wakes the readers. Allocates nothing.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        let transfer =
            |e: &dyn Debug| IpcError::Transfer { what: self.name.clone(), detail: format!("{e:?}") };
        let sample = self.publisher.loan_uninit().map_err(|e| transfer(&e))?;
        sample.write_payload(value).send().map_err(|e| transfer(&e))?;
        self.notifier.notify().map_err(|e| transfer(&e))?;
        Ok(())
    }
}

/// Subscriber and the listener it waits on.
#[derive(Debug)]
pub struct Inlet<T: Debug + Copy + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    name: String,
    strategy: WaitStrategy,
    service: PubSubService<T>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Inlet<T> {
    /// Publishers currently connected to this stream.
    pub fn writers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The oldest unread sample, if any, without waiting.
    pub fn try_receive(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(sample) => Ok(sample.map(|s| *s.payload())),
            Err(e) => Err(IpcError::Transfer { what: self.name.clone(), detail: format!("{e:?}") }),
        }
    }

    /// The next sample, waiting up to `timeout` by the inlet's strategy; `None` on time-out or
    /// when a signal interrupted the wait.
    pub fn receive_within(&self, timeout: Duration) -> Result<Option<T>, IpcError> {
        let deadline = Instant::now() + timeout;
        let spin_until = match self.strategy {
            WaitStrategy::Event => Instant::now(),
            WaitStrategy::BusyPoll => deadline,
            WaitStrategy::Hybrid => (Instant::now() + HYBRID_SPIN).min(deadline),
        };
        loop {
            if let Some(value) = self.try_receive()? {
                return Ok(Some(value));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if now < spin_until {
                std::hint::spin_loop();
                continue;
            }
            // Wake-ups can be for a sample already consumed; loop re-checks the subscriber.
            match self.listener.timed_wait(|_| {}, deadline - now) {
                Ok(_) => {}
                // A signal ends the wait early so the caller can look at its stop flag.
                Err(ListenerWaitError::InterruptSignal) => return Ok(None),
                Err(e) => {
                    return Err(IpcError::Transfer { what: self.name.clone(), detail: format!("{e:?}") });
                }
            }
        }
    }
}

/// CLOCK_MONOTONIC in nanoseconds: the same clock in every process of one machine, so stamps
/// taken in two processes can be subtracted. (std's `Instant` reads it too but hides the value.)
pub fn monotonic_ns() -> u64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

/// Set once SIGINT or SIGTERM arrived; checking it is one atomic load (no system call).
#[derive(Debug, Clone)]
pub struct StopFlag(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl StopFlag {
    /// Registers for SIGINT and SIGTERM.
    pub fn on_termination_signals() -> Result<Self, IpcError> {
        let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, flag.clone()).map_err(|e| setup("signal handler", e))?;
        }
        Ok(Self(flag))
    }

    /// A flag no signal sets (tests, in-process runs).
    pub fn never() -> Self {
        Self(Default::default())
    }

    /// Whether termination was requested.
    pub fn is_set(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Requests termination from inside the process.
    pub fn set(&self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed)
    }
}
