//! Latency benchmarks (`xneck bench`): the bare transport ping-pong ([`transport`]), the
//! machine description every report starts with ([`Machine`]), latency distributions
//! ([`Distribution`]) and the report files ([`report`]: `bench.json`, `bench.md`, PNG plots).
//!
//! Rules: every figure comes from a run of this code on the machine the report describes; the
//! report says which command produced it; nothing here asserts a timing.

pub mod latency;
pub mod load;
pub mod report;
pub mod transport;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// What the benchmark code can fail at.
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
    pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| Self::Io { what, source }
    }
}

/// Longest latency tracked (ns); longer ones are recorded as this.
const HIGHEST_TRACKED_NS: u64 = 60_000_000_000;

/// A nanosecond histogram from 1 ns to a minute at 3 significant digits.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HIGHEST_TRACKED_NS, 3).expect("valid HDR bounds and precision")
}

/// Percentiles of one latency distribution (µs, to HDR precision: 3 significant digits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Values recorded (with coordinated-omission correction: including the synthetic ones).
    pub samples: u64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// 99.99th percentile.
    pub p9999_us: f64,
    /// Largest value.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

/// A distribution: its percentiles and its complementary CDF for plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    /// The percentiles.
    pub percentiles: Percentiles,
    /// (latency µs, fraction of values above it), ascending latency; at most about 300 points
    /// (log-spaced in the fraction), the last one the maximum.
    pub ccdf: Vec<(f64, f64)>,
}

impl Distribution {
    /// The distribution of `h`, or `None` when it is empty.
    pub fn of(h: &Histogram<u64>) -> Option<Self> {
        if h.is_empty() {
            return None;
        }
        let us = |ns: u64| ns as f64 * 1e-3;
        let q = |quantile: f64| us(h.value_at_quantile(quantile));
        let percentiles = Percentiles {
            samples: h.len(),
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            p9999_us: q(0.9999),
            max_us: us(h.max()),
            mean_us: h.mean() * 1e-3,
        };
        // Fractions above: 1 down to 1/len, 40 points per decade.
        let mut ccdf = Vec::new();
        let floor = 1.0 / h.len() as f64;
        let mut above = 1.0_f64;
        while above >= floor {
            ccdf.push((q(1.0 - above), above));
            above /= 10f64.powf(1.0 / 40.0);
        }
        ccdf.push((us(h.max()), floor));
        Some(Self { percentiles, ccdf })
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distribution_of_known_values() {
        let mut h = histogram();
        for v in 1..=10_000u64 {
            h.record(v * 1000).unwrap();
        }
        let d = Distribution::of(&h).unwrap();
        assert_eq!(d.percentiles.samples, 10_000);
        assert!((d.percentiles.p50_us - 5000.0).abs() < 5.0, "{:?}", d.percentiles);
        assert!((d.percentiles.p9999_us - 9999.0).abs() < 10.0, "{:?}", d.percentiles);
        assert!(d.ccdf.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 >= w[1].1));
        assert_eq!(d.ccdf.last().unwrap().1, 1e-4);
        assert!(Distribution::of(&histogram()).is_none());
    }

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
