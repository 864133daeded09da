//! The vocabulary of a process's settings: how it waits for its input ([`WaitStrategy`]), what it
//! asks of the scheduler ([`RealtimeOptions`]), and settings that check their own rules
//! ([`CheckedSettings`]). Data only, so that the settings of a plant or a controller can name them
//! without linking the IPC layer; `xneck-runtime` applies them.

use serde::{Deserialize, Serialize};

/// Settings that check every rule before use; the error names the field and the rule.
pub trait CheckedSettings {
    /// The first broken rule, if any.
    fn check(&self) -> Result<(), Box<dyn std::error::Error + Send + Sync>>;
}

/// Implements [`CheckedSettings`] for config types whose `validate()` checks every rule and
/// returns a `Result` with a `std::error::Error`.
#[macro_export]
macro_rules! checked_settings {
    ($($config:ty),+ $(,)?) => {$(
        impl $crate::settings::CheckedSettings for $config {
            fn check(&self) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
                self.validate().map(drop).map_err(Into::into)
            }
        }
    )+};
}

/// How a reader waits for the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Picks per reader from what it measures (the default): for a periodic stream, blocks
    /// (waiter flag set) until shortly before the predicted sample, then spins until it comes
    /// (flag clear: the writer skips the notify), like [`Self::Predictive`], but with the
    /// wake-up lead and the spin sized from the reader's own measured timer wake-up lateness
    /// and the stream's arrival lateness (the lead at most half the stream's period, the spin a
    /// quarter). While more than half of the samples still need a wake-up (an irregular stream,
    /// or wake-ups later than half a period) it blocks as [`Self::Event`] does, and tries again later,
    /// twice as late after each trial in a row that did not pay.
    #[default]
    Auto,
    /// Block on the event listener (a wake-up per sample).
    Event,
    /// Spin on the subscriber (lowest latency, burns a core; notifies are still sent).
    BusyPoll,
    /// Spin for up to 50 µs, then block on the listener.
    Hybrid,
    /// Like [`Self::Hybrid`], but the reader announces when it blocks (a waiter flag) and writers
    /// skip the notify while it spins: no system call on either side when the sample comes
    /// within the spin.
    WaiterFlag,
    /// Waiter flag, and the reader predicts the next sample from the last inter-arrival times:
    /// it blocks (flag set: an early sample wakes it) on a precise timer until a fixed 50 µs
    /// before the sample is due, then spins (flag clear: no notify) until 20 µs after it, then
    /// blocks again. Low latency of a spinning reader for periodic streams, no system call on
    /// the writer's side, without burning the whole period.
    Predictive,
    /// Block on a futex word in the run's shared memory beside the stream, which the writer
    /// bumps after each sample and wakes only while a reader sleeps on it: one system call on
    /// each side instead of iceoryx2's event socket (`sendto`, then `ppoll` and `recv`). No
    /// spin, so a reader at a higher priority on its writer's CPU never holds the writer off.
    Futex,
}

impl WaitStrategy {
    /// Every strategy, in the order of the documentation.
    pub const ALL: [WaitStrategy; 7] = [
        Self::Auto,
        Self::Event,
        Self::BusyPoll,
        Self::Hybrid,
        Self::WaiterFlag,
        Self::Predictive,
        Self::Futex,
    ];

    /// The name used in configuration files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Event => "event",
            Self::BusyPoll => "busy-poll",
            Self::Hybrid => "hybrid",
            Self::WaiterFlag => "waiter-flag",
            Self::Predictive => "predictive",
            Self::Futex => "futex",
        }
    }

    /// The strategy called `name` (as [`Self::name`] gives it).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The strategy of a reader pinned to the CPU its writer is pinned to: `auto` blocks as
    /// `futex` there, every other strategy is kept as asked. A spin on the writer's CPU cannot
    /// catch its sample: at the writer's SCHED_FIFO priority or above it holds the writer off
    /// the CPU until the spin ends, below it the writer runs first anyway.
    pub fn beside_its_writer(self) -> Self {
        match self {
            Self::Auto => Self::Futex,
            other => other,
        }
    }

    /// Announces when it blocks (a waiter flag), so writers may skip the notify.
    pub fn uses_waiter_flag(self) -> bool {
        matches!(self, Self::Auto | Self::WaiterFlag | Self::Predictive)
    }

    /// Predicts the next sample from the stream's inter-arrival times.
    pub fn predicts(self) -> bool {
        matches!(self, Self::Auto | Self::Predictive)
    }
}

/// What a process asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeOptions {
    /// Pin the process to this CPU (0-based). Default: not pinned.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page faults on the loop. Default false.
    pub lock_memory: bool,
    /// SCHED_FIFO at this priority (1..=99). Default: the normal scheduler.
    pub fifo_priority: Option<u8>,
    /// Bound the wake-up latency of every CPU's idle state to this many µs until the process
    /// exits (a PM QoS request: `/dev/cpu_dma_latency`, root only). 0 keeps idle CPUs polling
    /// instead of halting: in a VM a halted vCPU takes the hypervisor's wake-up path, which
    /// cost 40–100 µs per wake-up here (`docs/benchmarks.md`), at the
    /// price of idle CPUs running hot. Where no cpuidle driver is in use (PM QoS then changes
    /// nothing), 0 on a pinned process also starts an idle poller: a SCHED_IDLE thread that
    /// spins on that CPU whenever nothing else runs there. Typical: 0. Default: no request.
    pub max_wakeup_latency_us: Option<u32>,
}

impl RealtimeOptions {
    /// Both are pinned, to the same CPU.
    pub fn shares_cpu_with(&self, other: &RealtimeOptions) -> bool {
        self.cpu.is_some() && self.cpu == other.cpu
    }
}
