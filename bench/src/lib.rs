//! Latency benchmarks (`xneck bench`): real runs of the process set measured against the bare
//! transport ping-pong (`xneck-pingpong`) in one invocation ([`latency`]), the real-time layout
//! both run in (by default the default experiment's, [`layout`]), the loads they run under
//! ([`load`]), the host's own timer lateness beside the plant's ([`host_timer`]), the
//! machine description every report starts with ([`Machine`]), and the report files
//! ([`report`]: `bench.json`, `bench.md`, PNG plots).
//!
//! Rules: every figure comes from a run of this code on the machine the report describes; the
//! report says which command produced it; nothing here asserts a timing.
#![warn(missing_docs)]

pub mod host_timer;
pub mod latency;
pub mod layout;
pub mod load;
pub mod report;

use serde::{Deserialize, Serialize};
pub use xneck_pingpong::{BenchError, CpuTime, seconds, transport};

/// The machine a report was measured on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// Logical CPUs available to the process.
    pub cores: usize,
    /// `model name` of the first CPU in /proc/cpuinfo.
    pub cpu_model: Option<String>,
    /// `uname -r` (/proc/sys/kernel/osrelease).
    pub kernel: String,
    /// cpu0's cpufreq governor, when the kernel exposes one.
    pub governor: Option<String>,
    /// /proc/loadavg when the benchmark started (other work on the machine shows here).
    pub load_average_start: String,
    /// /proc/loadavg when it ended.
    pub load_average_end: String,
    /// The command line, as given.
    pub command: String,
    /// Start, UTC (ISO 8601).
    pub started_utc: String,
}

fn read_trimmed(path: &str) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|s| s.trim().to_string())
}

impl Machine {
    /// Describes this machine now (call [`Self::finish`] at the end).
    pub fn describe() -> Self {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        });
        Self {
            cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            cpu_model,
            kernel: read_trimmed("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into()),
            governor: read_trimmed("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
            load_average_start: read_trimmed("/proc/loadavg").unwrap_or_default(),
            load_average_end: String::new(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            started_utc: utc_now(),
        }
    }

    /// Notes the load average at the end.
    pub fn finish(&mut self) {
        self.load_average_end = read_trimmed("/proc/loadavg").unwrap_or_default();
    }
}

/// Seconds since the Unix epoch.
pub fn unix_seconds() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

/// The current UTC time as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now() -> String {
    utc_format(unix_seconds())
}

/// `secs` since the Unix epoch as UTC `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_format(secs: u64) -> String {
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_format_of_known_dates() {
        for (secs, utc) in [
            (0, "1970-01-01T00:00:00Z"),
            (86_399, "1970-01-01T23:59:59Z"),
            // Leap days: a year divisible by 400 has one, one divisible by 100 only does not.
            (951_782_400, "2000-02-29T00:00:00Z"),
            (4_107_456_000, "2100-02-28T00:00:00Z"),
            (4_107_542_400, "2100-03-01T00:00:00Z"),
            (1_700_000_000, "2023-11-14T22:13:20Z"),
        ] {
            assert_eq!(utc_format(secs), utc, "{secs}");
        }
    }
}
