//! Optional real-time settings for a process: CPU pinning, locked memory, SCHED_FIFO, a bound
//! on the CPUs' idle-state wake-up latency. Each is tried when asked for; a refusal (no
//! privilege, no such CPU) becomes a warning in the report and the process carries on without it.

use serde::{Deserialize, Serialize};

pub use xneck_common::settings::RealtimeOptions;

/// CLOCK_MONOTONIC in nanoseconds: the same clock in every process of one machine, so stamps
/// taken in two processes can be subtracted. (std's `Instant` reads it too but hides the value.)
pub fn monotonic_ns() -> u64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

/// What the process got.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RealtimeGranted {
    /// CPU the process is pinned to.
    pub cpu: Option<usize>,
    /// Memory is locked.
    pub memory_locked: bool,
    /// SCHED_FIFO priority in force.
    pub fifo_priority: Option<u8>,
    /// The idle-state wake-up latency bound in force (µs), held until the process exits.
    #[serde(default)]
    pub max_wakeup_latency_us: Option<u32>,
    /// The CPU an idle poller keeps from halting (a bound of 0 on a kernel without a cpuidle
    /// driver, where the PM QoS request cannot: see [`apply`]), until the process exits.
    #[serde(default)]
    pub idle_poller_cpu: Option<usize>,
    /// Why something asked for was not granted.
    pub warnings: Vec<String>,
}

/// Applies `options` to the calling thread (and, for memory, the process).
pub fn apply(options: &RealtimeOptions) -> RealtimeGranted {
    let mut granted = RealtimeGranted::default();
    if let Some(cpu) = options.cpu {
        match pin_to(cpu) {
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
    if let Some(latency_us) = options.max_wakeup_latency_us {
        match hold_wakeup_latency(latency_us) {
            Ok(()) => granted.max_wakeup_latency_us = Some(latency_us),
            Err(e) => granted.warnings.push(format!("wake-up latency bound of {latency_us} µs refused: {e}")),
        }
        // Without a cpuidle driver the idle loop always halts, whatever PM QoS asks: a bound of
        // 0 (keep polling) then needs a thread of its own that polls the pinned CPU when
        // nothing else runs there.
        if let (0, Some(cpu)) = (latency_us, granted.cpu)
            && !has_cpuidle_driver()
        {
            match start_idle_poller(cpu) {
                Ok(()) => granted.idle_poller_cpu = Some(cpu),
                Err(e) => granted.warnings.push(format!("idle poller on CPU {cpu} refused: {e}")),
            }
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

/// The PM QoS requests of this process: the kernel keeps a request while its file is open.
static WAKEUP_LATENCY_REQUESTS: std::sync::Mutex<Vec<std::fs::File>> = std::sync::Mutex::new(Vec::new());

/// Asks the kernel to keep every CPU's idle-state exit latency ≤ `latency_us` for the rest of
/// the process's life.
fn hold_wakeup_latency(latency_us: u32) -> Result<(), String> {
    use std::io::Write;
    let value = i32::try_from(latency_us).map_err(|_| format!("{latency_us} µs is above i32::MAX"))?;
    let path = "/dev/cpu_dma_latency";
    let mut file = std::fs::OpenOptions::new().write(true).open(path).map_err(|e| format!("{path}: {e}"))?;
    file.write_all(&value.to_ne_bytes()).map_err(|e| format!("{path}: {e}"))?;
    WAKEUP_LATENCY_REQUESTS.lock().unwrap_or_else(|e| e.into_inner()).push(file);
    Ok(())
}

/// Where the kernel names the cpuidle driver in use (`none`: the idle loop halts).
const CPUIDLE_DRIVER: &str = "/sys/devices/system/cpu/cpuidle/current_driver";

/// Whether idle states are chosen by a cpuidle driver, which honours PM QoS. Without one (no
/// such file, or `none`: e.g. a KVM guest without `cpuidle-haltpoll`) an idle CPU executes
/// HLT, and in a VM a halted vCPU leaves its physical CPU to the host: the next timer wake-up
/// takes the hypervisor's path and finds the caches and predictors cold.
fn has_cpuidle_driver() -> bool {
    std::fs::read_to_string(CPUIDLE_DRIVER).is_ok_and(|d| !matches!(d.trim(), "" | "none"))
}

/// Starts a thread at SCHED_IDLE pinned to `cpu` that polls for the rest of the process's life
/// (what `idle=poll` does for the whole machine): it runs only while nothing else is runnable
/// there, so the CPU never halts, and any thread that wakes on that CPU takes it at once. It
/// costs the CPU's idle time, as polling idle states do.
fn start_idle_poller(cpu: usize) -> Result<(), String> {
    let (started, outcome) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name(format!("idle-poll-{cpu}"))
        .stack_size(64 * 1024)
        .spawn(move || {
            let ready = pin_to(cpu).and_then(|()| idle_scheduling());
            let failed = ready.is_err();
            let _ = started.send(ready);
            if failed {
                return;
            }
            loop {
                std::hint::spin_loop();
            }
        })
        .map_err(|e| e.to_string())?;
    outcome.recv().map_err(|e| e.to_string())?
}

/// Pins the calling thread to `cpu`.
fn pin_to(cpu: usize) -> Result<(), String> {
    let mut set = nix::sched::CpuSet::new();
    set.set(cpu)
        .and_then(|_| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set))
        .map_err(|e| e.to_string())
}

/// Puts the calling thread on SCHED_IDLE: below every other thread of its CPU.
fn idle_scheduling() -> Result<(), String> {
    use thread_priority::unix::{
        NormalThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
    };
    let idle = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle);
    // SCHED_IDLE has one priority, 0 (the crate's minimum for it).
    set_thread_priority_and_policy(thread_native_id(), thread_priority::ThreadPriority::Min, idle)
        .map_err(|e| format!("{e:?}"))
}

/// Puts the calling thread on the normal scheduler (SCHED_OTHER) at nice 0. A thread inherits its
/// creator's policy: a busy thread started from a SCHED_FIFO thread would otherwise never yield
/// its CPU to a process of the same priority.
pub fn normal_scheduling() -> Result<(), String> {
    use thread_priority::unix::{
        NormalThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
    };
    use thread_priority::{ThreadPriority, ThreadPriorityValue};
    let normal = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other);
    // The crate maps its 0..=99 scale onto nice 19..=-20 (0 is nice 19): the value that is nice 0.
    let nice_0 = (0..=99u8)
        .filter_map(|p| ThreadPriorityValue::try_from(p).ok().map(ThreadPriority::Crossplatform))
        .find(|p| p.to_posix(normal).is_ok_and(|nice| nice == 0))
        .ok_or("no priority of the thread-priority crate maps to nice 0")?;
    set_thread_priority_and_policy(thread_native_id(), nice_0, normal).map_err(|e| format!("{e:?}"))
}

/// Undoes what the calling thread inherited from its creator: the normal scheduler at nice 0 and
/// every CPU of the machine. For a process started from a real-time thread (the bench's echo,
/// spawned by its pinging side) before it applies its own settings.
pub fn reset_inherited() -> Result<(), String> {
    normal_scheduling()?;
    let mut all = nix::sched::CpuSet::new();
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    for cpu in 0..cpus.min(nix::sched::CpuSet::count()) {
        all.set(cpu).map_err(|e| e.to_string())?;
    }
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &all).map_err(|e| e.to_string())
}

/// [`reset_inherited`], then [`apply`] `options`: the settings of a process started from a
/// real-time thread, which are its own and not its creator's. A failed reset is a warning.
pub fn apply_own(options: &RealtimeOptions) -> RealtimeGranted {
    let reset = reset_inherited();
    let mut granted = apply(options);
    if let Err(e) = reset {
        granted.warnings.push(format!("resetting the scheduling inherited from the parent: {e}"));
    }
    granted
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute: a late wake-up does not
/// shift the next deadline; signals resume the sleep). The last `spin` before the deadline is
/// busy-waited, since a timer fires late by the scheduler's wake-up latency.
pub fn sleep_until_ns(deadline_ns: u64, spin: std::time::Duration) {
    use nix::time::{ClockId, ClockNanosleepFlags, clock_nanosleep};
    let wake_ns = deadline_ns.saturating_sub(spin.as_nanos() as u64);
    let ts = nix::sys::time::TimeSpec::new((wake_ns / 1_000_000_000) as _, (wake_ns % 1_000_000_000) as _);
    while let Err(nix::errno::Errno::EINTR) =
        clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts)
    {}
    while monotonic_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// Sets the calling thread's timer slack to 1 µs (a normal thread's default is 50 µs, by which
/// the kernel may delay every sleep of a thread that keeps a period of 100 µs).
pub fn precise_timers() {
    // PR_SET_TIMERSLACK cannot fail for a valid value; a refusal would only leave the default.
    let _ = nix::sys::prctl::set_timerslack(1_000);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_a_real_time_creator_leaves_is_undone() {
        std::thread::spawn(|| {
            // FIFO where the machine allows it (CI runs as root), and one CPU.
            let _ = apply(&RealtimeOptions { cpu: Some(0), fifo_priority: Some(10), ..Default::default() });
            reset_inherited().unwrap();
            let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
            let fields: Vec<&str> = stat.rsplit_once(')').unwrap().1.split_whitespace().collect();
            // Fields 19 (nice) and 41 (policy; 0 = SCHED_OTHER) of proc(5).
            assert_eq!((fields[16], fields[38]), ("0", "0"), "{stat}");
            let set = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)).unwrap();
            let cpus = std::thread::available_parallelism().unwrap().get();
            assert!((0..cpus).all(|c| set.is_set(c).unwrap()), "every CPU again");
        })
        .join()
        .unwrap();
    }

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

    #[test]
    fn a_wakeup_latency_bound_is_held_by_the_kernel_or_refused_with_the_reason() {
        let too_large =
            apply(&RealtimeOptions { max_wakeup_latency_us: Some(u32::MAX), ..Default::default() });
        assert_eq!(too_large.max_wakeup_latency_us, None);
        assert!(too_large.warnings[0].contains("above i32::MAX"), "{:?}", too_large.warnings);

        let granted = apply(&RealtimeOptions { max_wakeup_latency_us: Some(0), ..Default::default() });
        if granted.max_wakeup_latency_us.is_none() {
            // Not root, or no PM QoS device: the warning names the file.
            assert!(granted.warnings[0].contains("/dev/cpu_dma_latency"), "{:?}", granted.warnings);
            return;
        }
        // Reading the device gives the bound in force: this process's request holds it at 0.
        let value = std::fs::read("/dev/cpu_dma_latency").unwrap();
        assert_eq!(i32::from_ne_bytes(value[..4].try_into().unwrap()), 0);
    }

    #[test]
    fn a_bound_of_0_on_a_pinned_cpu_keeps_it_polling_where_no_cpuidle_driver_can() {
        let options = RealtimeOptions { cpu: Some(0), max_wakeup_latency_us: Some(0), ..Default::default() };
        let granted = std::thread::spawn(move || apply(&options)).join().unwrap();
        // The threads of this process named as the poller: (policy, allowed CPUs), from proc(5).
        let pollers: Vec<(String, String)> = std::fs::read_dir("/proc/self/task")
            .unwrap()
            .filter_map(|task| {
                let dir = task.ok()?.path();
                (std::fs::read_to_string(dir.join("comm")).ok()?.trim() == "idle-poll-0").then_some(())?;
                let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
                let policy = stat.rsplit_once(')')?.1.split_whitespace().nth(38)?.to_string();
                let status = std::fs::read_to_string(dir.join("status")).ok()?;
                let cpus =
                    status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?.trim().to_string();
                Some((policy, cpus))
            })
            .collect();
        if has_cpuidle_driver() {
            // PM QoS keeps the CPU polling: no thread of its own.
            assert_eq!((granted.idle_poller_cpu, pollers.len()), (None, 0), "{granted:?}");
        } else {
            assert_eq!(granted.idle_poller_cpu, Some(0), "{granted:?}");
            // One poller, at SCHED_IDLE (5), on CPU 0 only.
            assert_eq!(pollers, [("5".to_string(), "0".to_string())]);
        }
        // Not pinned: nothing to poll.
        let unpinned = apply(&RealtimeOptions { max_wakeup_latency_us: Some(0), ..Default::default() });
        assert_eq!(unpinned.idle_poller_cpu, None);
    }

    #[test]
    fn sleeps_to_the_deadline_and_not_before() {
        precise_timers();
        for spin_us in [0, 30] {
            let deadline = monotonic_ns() + 2_000_000;
            sleep_until_ns(deadline, std::time::Duration::from_micros(spin_us));
            assert!(monotonic_ns() >= deadline, "woke before the deadline (spin {spin_us} µs)");
        }
    }
}
