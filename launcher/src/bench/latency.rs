//! `xneck bench latency`: figures of real runs of the process set (plant, controller, shaper),
//! read from a run's `summary.json` (as a JSON value, so fields a newer launcher adds are picked
//! up without this module changing), and their comparison with the bare ping-pong.

use super::transport::{Mode, Transport, VariantResult};
use crate::recorder::LatencySummary;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use xneck_runtime::ipc::WaitStrategy;

/// CPU time of one process of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessCpu {
    /// plant, controller, …
    pub name: String,
    /// User time (s), if reported.
    pub cpu_user_s: Option<f64>,
    /// System time (s), if reported.
    pub cpu_system_s: Option<f64>,
    /// Where the figure came from: `summary` (the process outcome), `report` (the process's
    /// own report) or `not reported` (this build of the launcher does not measure it).
    pub source: String,
    /// Real-time settings the process got (its report's `realtime`), if reported.
    pub realtime: Option<Value>,
}

/// One real run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencyVariant {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Every process's wait strategy.
    pub strategy: WaitStrategy,
    /// Duration (s).
    pub duration_s: f64,
    /// The run's results directory.
    pub run_dir: PathBuf,
    /// completed, interrupted or failed.
    pub outcome: String,
    /// States the plant published.
    pub states_published: Option<u64>,
    /// Ticks without the answer to the previous state (the plant held its command).
    pub deadline_misses: Option<u64>,
    /// `deadline_misses / states_published`.
    pub deadline_miss_ratio: Option<f64>,
    /// State published → answer published (the controller's wake-up, read and compute).
    pub answer: Option<LatencySummary>,
    /// State published → its answer received by the plant: the loop's round trip.
    pub round_trip: Option<LatencySummary>,
    /// State published → answer read by the recorder (how far the record lags the loop).
    pub record_lag: Option<LatencySummary>,
    /// |tick interval − period| of the plant's published states.
    pub period_jitter: Option<LatencySummary>,
    /// Longest interval between two states (µs).
    pub longest_interval_us: Option<f64>,
    /// Every state in the record.
    pub record_complete: bool,
    /// Shared-memory files left (should be 0).
    pub leftover_files: usize,
    /// CPU time per process.
    pub processes: Vec<ProcessCpu>,
    /// (s since the first state, interval − period µs) of the plant's ticks; plots only.
    #[serde(skip)]
    pub jitter_series: Vec<(f64, f64)>,
}

fn percentiles(v: &Value) -> Option<LatencySummary> {
    serde_json::from_value(v.clone()).ok()
}

impl LatencyVariant {
    /// The figures of the run whose `summary.json` is `summary`, written in `run_dir`.
    pub fn from_summary(summary: &Value, run_dir: &Path, rate_hz: f64, strategy: WaitStrategy) -> Self {
        let record = &summary["record"];
        let processes = summary["processes"].as_array().cloned().unwrap_or_default();
        let plant_report = processes.iter().find(|p| p["name"] == "plant").map(|p| &p["report"]);
        let states_published = plant_report.and_then(|r| r["states_published"].as_u64());
        let deadline_misses = plant_report.and_then(|r| r["deadline_misses"].as_u64());
        let cpu = processes
            .iter()
            .map(|p| {
                let (user, system, source) = match (p["cpu_user_s"].as_f64(), p["cpu_system_s"].as_f64()) {
                    (Some(u), Some(s)) => (Some(u), Some(s), "summary"),
                    _ => match (p["report"]["cpu_user_s"].as_f64(), p["report"]["cpu_system_s"].as_f64()) {
                        (Some(u), Some(s)) => (Some(u), Some(s), "report"),
                        _ => (None, None, "not reported"),
                    },
                };
                ProcessCpu {
                    name: p["name"].as_str().unwrap_or("?").to_string(),
                    cpu_user_s: user,
                    cpu_system_s: system,
                    source: source.into(),
                    realtime: p["report"].get("realtime").cloned(),
                }
            })
            .collect();
        Self {
            rate_hz,
            strategy,
            duration_s: summary["experiment"]["plant"]["duration_s"].as_f64().unwrap_or(0.0),
            run_dir: run_dir.to_path_buf(),
            outcome: summary["outcome"].as_str().unwrap_or("?").to_string(),
            states_published,
            deadline_misses,
            deadline_miss_ratio: match (deadline_misses, states_published) {
                (Some(m), Some(n)) if n > 0 => Some(m as f64 / n as f64),
                _ => None,
            },
            answer: percentiles(&record["round_trip"]["answer"]),
            round_trip: percentiles(&record["round_trip"]["at_plant"]),
            record_lag: percentiles(&record["round_trip"]["record_lag"]),
            period_jitter: percentiles(&record["period_jitter"]["deviation"]),
            longest_interval_us: record["period_jitter"]["longest_interval_us"].as_f64(),
            record_complete: summary["record_complete"].as_bool().unwrap_or(false),
            leftover_files: summary["leftover_files"].as_array().map_or(0, Vec::len),
            processes: cpu,
            jitter_series: Vec::new(),
        }
    }

    /// Reads the plant's tick intervals from the run's `joint_state.csv` (for the jitter plot).
    pub fn load_jitter_series(&mut self) {
        let period_us = 1e6 / self.rate_hz;
        let Ok(mut reader) = csv::Reader::from_path(self.run_dir.join("joint_state.csv")) else { return };
        let Some(column) = reader.headers().ok().and_then(|h| h.iter().position(|c| c == "publish_stamp_ns"))
        else {
            return;
        };
        let stamps: Vec<u64> =
            reader.records().flatten().filter_map(|r| r.get(column).and_then(|v| v.parse().ok())).collect();
        let Some(&first) = stamps.first() else { return };
        self.jitter_series = stamps
            .windows(2)
            .map(|w| ((w[1] - first) as f64 * 1e-9, (w[1] as f64 - w[0] as f64) * 1e-3 - period_us))
            .collect();
    }
}

/// The loop's overhead over the bare ping-pong at one rate and strategy, at p50.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Overhead {
    /// Rate (Hz).
    pub rate_hz: f64,
    /// Wait strategy.
    pub strategy: WaitStrategy,
    /// Bare iceoryx2 ping-pong round trip p50 at this rate (µs), measured in the same invocation.
    pub bare_p50_us: f64,
    /// xneck's state → answer-read round trip p50 (µs).
    pub xneck_p50_us: f64,
    /// (xneck − bare) / bare (%).
    pub overhead_percent: f64,
}

/// Pairs every real run with the bare periodic ping-pong of the same rate and strategy.
pub fn overheads(runs: &[LatencyVariant], bare: &[VariantResult]) -> Vec<Overhead> {
    runs.iter()
        .filter_map(|run| {
            let xneck = run.round_trip.as_ref()?.p50_us;
            let b = bare.iter().find(|b| {
                b.transport == Transport::Iceoryx2(run.strategy)
                    && b.payload_size == 0
                    && b.mode == Mode::Periodic { rate_hz: run.rate_hz }
            })?;
            let bare_p50 = b.round_trip.as_ref()?.percentiles.p50_us;
            Some(Overhead {
                rate_hz: run.rate_hz,
                strategy: run.strategy,
                bare_p50_us: bare_p50,
                xneck_p50_us: xneck,
                overhead_percent: (xneck - bare_p50) / bare_p50 * 100.0,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_come_from_the_summary() {
        let summary = serde_json::json!({
            "outcome": "completed",
            "record_complete": true,
            "leftover_files": [],
            "experiment": {"plant": {"duration_s": 2.0}},
            "processes": [
                {"name": "plant", "report": {"states_published": 2001, "deadline_misses": 2,
                  "realtime": {"cpu": null}}, "cpu_user_s": 0.5, "cpu_system_s": 0.25},
                {"name": "controller", "report": {"commands_sent": 2000}}
            ],
            "record": {
                "round_trip": {
                    "at_plant": {"samples": 1998, "p50_us": 12.0, "p99_us": 22.0, "p999_us": 32.0, "max_us": 42.0, "mean_us": 13.0},
                    "answer": {"samples": 2000, "p50_us": 10.0, "p99_us": 20.0, "p999_us": 30.0, "max_us": 40.0, "mean_us": 11.0},
                    "record_lag": {"samples": 2000, "p50_us": 15.0, "p99_us": 25.0, "p999_us": 35.0, "max_us": 45.0, "mean_us": 16.0}
                },
                "period_jitter": {"deviation": {"samples": 2000, "p50_us": 1.0, "p99_us": 2.0, "p999_us": 3.0, "max_us": 4.0, "mean_us": 1.1}, "longest_interval_us": 1004.0}
            }
        });
        let v = LatencyVariant::from_summary(&summary, Path::new("r"), 1000.0, WaitStrategy::Event);
        assert_eq!(v.deadline_misses, Some(2));
        assert!((v.deadline_miss_ratio.unwrap() - 2.0 / 2001.0).abs() < 1e-12);
        assert_eq!(v.round_trip.as_ref().unwrap().p50_us, 12.0);
        assert_eq!(v.record_lag.as_ref().unwrap().p50_us, 15.0);
        assert_eq!(v.processes[0].source, "summary");
        assert_eq!(v.processes[1].source, "not reported");
        assert_eq!(v.duration_s, 2.0);
    }
}
