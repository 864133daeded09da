//! The hypervisor's steal time: how long the host kept each of this virtual machine's CPUs from
//! running while the guest had work for it (`/proc/stat`, the `steal` column). On a VM a loop's
//! deadline misses follow it: a vCPU the host takes away for milliseconds stalls whatever
//! real-time thread it runs, and no priority inside the guest helps. Runs and benchmarks report
//! it so a reader can tell the host's stalls from the loop's own.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// `/proc/stat` counts in USER_HZ ticks, which Linux fixes at 100 per second for user space.
const USER_HZ_MS: f64 = 10.0;

/// The steal counters at one instant, to subtract from later ones.
#[derive(Debug, Clone)]
pub struct StealClock {
    at: Instant,
    ticks: Vec<u64>,
}

/// Steal time over an interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct HostSteal {
    /// The interval (s of wall time).
    pub wall_s: f64,
    /// Steal per CPU, in the order of `/proc/stat` (cpu0 first; ms, in steps of 10 ms).
    pub per_cpu_ms: Vec<f64>,
}

impl HostSteal {
    /// All CPUs' steal (ms).
    pub fn total_ms(&self) -> f64 {
        self.per_cpu_ms.iter().sum()
    }

    /// The share of the CPUs' wall time the host took (0..=1; 0 for an empty interval).
    pub fn share(&self) -> f64 {
        let cpu_ms = self.wall_s * 1e3 * self.per_cpu_ms.len() as f64;
        if cpu_ms > 0.0 { self.total_ms() / cpu_ms } else { 0.0 }
    }

    /// One line: `cpu0 10 ms, cpu1 30 ms of 6.4 s (0.31 %)`.
    pub fn text(&self) -> String {
        let cpus: Vec<String> =
            self.per_cpu_ms.iter().enumerate().map(|(i, ms)| format!("cpu{i} {ms:.0} ms")).collect();
        format!("{} of {:.1} s ({:.2} %)", cpus.join(", "), self.wall_s, 100.0 * self.share())
    }
}

impl StealClock {
    /// The counters now; `None` where `/proc/stat` is not there or not as expected.
    pub fn now() -> Option<Self> {
        let text = std::fs::read_to_string("/proc/stat").ok()?;
        Some(Self { at: Instant::now(), ticks: per_cpu_steal_ticks(&text)? })
    }

    /// The steal since `self`; `None` if the counters cannot be read again or the CPUs changed.
    pub fn since(&self) -> Option<HostSteal> {
        let later = Self::now()?;
        (later.ticks.len() == self.ticks.len()).then(|| HostSteal {
            wall_s: later.at.duration_since(self.at).as_secs_f64(),
            per_cpu_ms: later
                .ticks
                .iter()
                .zip(&self.ticks)
                .map(|(b, a)| b.saturating_sub(*a) as f64 * USER_HZ_MS)
                .collect(),
        })
    }
}

/// The `steal` field (the 8th number) of every `cpuN` line of `/proc/stat`.
fn per_cpu_steal_ticks(stat: &str) -> Option<Vec<u64>> {
    let ticks: Option<Vec<u64>> = stat
        .lines()
        .filter(|line| line.starts_with("cpu") && line.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .map(|line| line.split_ascii_whitespace().nth(8)?.parse().ok())
        .collect();
    ticks.filter(|t| !t.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_steal_column_of_each_cpu_line_is_read_and_the_total_line_skipped() {
        let stat = "cpu  100 0 50 9000 1 0 2 37 0 0\n\
                    cpu0 50 0 25 4500 1 0 1 12 0 0\n\
                    cpu1 50 0 25 4500 0 0 1 25 0 0\n\
                    intr 12345\nctxt 999\n";
        assert_eq!(per_cpu_steal_ticks(stat), Some(vec![12, 25]));
        // A kernel without the steal column (before 2.6.11) is not guessed at.
        assert_eq!(per_cpu_steal_ticks("cpu0 1 2 3 4 5 6 7\n"), None);
        assert_eq!(per_cpu_steal_ticks("intr 1\n"), None);
    }

    #[test]
    fn the_share_is_of_every_cpus_wall_time() {
        let steal = HostSteal { wall_s: 2.0, per_cpu_ms: vec![10.0, 30.0] };
        assert_eq!(steal.total_ms(), 40.0);
        assert!((steal.share() - 0.01).abs() < 1e-12);
        assert_eq!(steal.text(), "cpu0 10 ms, cpu1 30 ms of 2.0 s (1.00 %)");
        assert_eq!(HostSteal { wall_s: 0.0, per_cpu_ms: vec![0.0] }.share(), 0.0);
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn this_machine_has_a_steal_counter_for_every_cpu_it_may_run_on() {
        let clock = StealClock::now().expect("/proc/stat with a steal column");
        let usable = std::thread::available_parallelism().map_or(1, usize::from);
        assert!(clock.ticks.len() >= usable, "{} CPUs in /proc/stat, {usable} usable", clock.ticks.len());
        assert_eq!(clock.since().map(|s| s.per_cpu_ms.len()), Some(clock.ticks.len()));
    }
}
