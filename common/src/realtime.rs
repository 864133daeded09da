//! Optional real-time settings for a process: CPU pinning, locked memory, SCHED_FIFO. Each is
//! tried when asked for; a refusal (no privilege, no such CPU) becomes a warning in the report
//! and the process carries on without it.

use serde::{Deserialize, Serialize};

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
}

/// What the process got.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RealtimeGranted {
    /// CPU the process is pinned to.
    pub cpu: Option<usize>,
    /// Memory is locked.
    pub memory_locked: bool,
    /// SCHED_FIFO priority in force.
    pub fifo_priority: Option<u8>,
    /// Why something asked for was not granted.
    pub warnings: Vec<String>,
}

/// Applies `options` to the calling thread (and, for memory, the process).
pub fn apply(options: &RealtimeOptions) -> RealtimeGranted {
    let mut granted = RealtimeGranted::default();
    if let Some(cpu) = options.cpu {
        let mut set = nix::sched::CpuSet::new();
        match set.set(cpu).and_then(|_| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)) {
            Ok(()) => granted.cpu = Some(cpu),
            Err(e) => granted.warnings.push(format!("CPU pinning to {cpu} refused: {e}")),
        }
    }
    if options.lock_memory {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => granted.memory_locked = true,
            Err(e) => granted.warnings.push(format!("mlockall refused: {e}")),
        }
    }
    if let Some(priority) = options.fifo_priority {
        use thread_priority::unix::{
            RealtimeThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy,
            thread_native_id,
        };
        let result = thread_priority::ThreadPriorityValue::try_from(priority.min(99))
            .map_err(|e| format!("{e:?}"))
            .and_then(|value| {
                set_thread_priority_and_policy(
                    thread_native_id(),
                    thread_priority::ThreadPriority::Crossplatform(value),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                )
                .map_err(|e| format!("{e:?}"))
            });
        match result {
            Ok(()) => granted.fifo_priority = Some(priority),
            Err(e) => granted.warnings.push(format!("SCHED_FIFO {priority} refused: {e}")),
        }
    }
    granted
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_nothing_changed() {
        assert_eq!(apply(&RealtimeOptions::default()), RealtimeGranted::default());
    }

    #[test]
    fn an_impossible_cpu_is_a_warning_not_a_failure() {
        let granted = apply(&RealtimeOptions { cpu: Some(100_000), ..Default::default() });
        assert_eq!(granted.cpu, None);
        assert_eq!(granted.warnings.len(), 1, "{:?}", granted.warnings);
    }
}
