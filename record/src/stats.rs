//! Loop statistics from the recorded stamps: state→command round trips, the plant's period
//! jitter and its deadline misses. Latencies go into HDR histograms (3 significant digits).

use hdrhistogram::Histogram;
use serde::Serialize;
use std::time::Duration;
use xneck_runtime::messages::{JointState, STATE_HELD_COMMAND, STATE_SAFE_MODE, TensionCommand};

/// Percentiles of one latency distribution, in microseconds (to HDR precision).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct LatencySummary {
    /// Values recorded.
    pub samples: u64,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest value.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

/// Longest latency or interval tracked (ns); longer ones count as this (a stall, anyway).
const HIGHEST_TRACKED_NS: u64 = 60_000_000_000;

/// A nanosecond histogram from 1 ns to a minute at 3 significant digits (~0.2 MB).
pub fn nanosecond_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HIGHEST_TRACKED_NS, 3).expect("valid HDR bounds and precision")
}

/// The summary of `histogram`, or `None` when it is empty.
pub fn summarize(histogram: &Histogram<u64>) -> Option<LatencySummary> {
    let us = |ns: u64| ns as f64 * 1e-3;
    (!histogram.is_empty()).then(|| LatencySummary {
        samples: histogram.len(),
        p50_us: us(histogram.value_at_quantile(0.5)),
        p99_us: us(histogram.value_at_quantile(0.99)),
        p999_us: us(histogram.value_at_quantile(0.999)),
        max_us: us(histogram.max()),
        mean_us: histogram.mean() * 1e-3,
    })
}

/// Round trips of one run, as written to `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RoundTrip {
    /// `answer_received_ns` of each state − the previous state's `publish_stamp_ns`: state
    /// published → its answer received by the plant, the loop's round trip (a real-time plant
    /// measures it; states without an answer in time are deadline misses and not in it).
    pub at_plant: Option<LatencySummary>,
    /// `publish_stamp_ns − state_stamp_ns` of each command: state published → answer published.
    pub answer: Option<LatencySummary>,
    /// Recorder's arrival stamp − `state_stamp_ns`: how far the record lags the loop (the
    /// recorder drains its streams every `poll_interval`, so this is mostly that interval).
    pub record_lag: Option<LatencySummary>,
    /// Commands whose stamps were missing (0) or out of order, left out of both.
    pub unstamped: u64,
}

/// Deviation of the plant's tick intervals from the nominal period.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct PeriodJitter {
    /// The nominal period (µs).
    pub nominal_period_us: f64,
    /// |interval − period| over successive states (µs).
    pub deviation: Option<LatencySummary>,
    /// Longest interval between successive states (µs).
    pub longest_interval_us: f64,
}

/// Accumulates the loop statistics sample by sample.
#[derive(Debug)]
pub struct LoopStats {
    at_plant: Histogram<u64>,
    answer: Histogram<u64>,
    record_lag: Histogram<u64>,
    unstamped: u64,
    nominal_period_ns: Option<u64>,
    jitter: Histogram<u64>,
    longest_interval_ns: u64,
    previous_state: Option<(u64, u64)>,
    deadline_misses: u64,
    misses_per_s: Vec<u64>,
    safe_mode_states: u64,
    newest_round_trip_ns: Option<u64>,
}

impl LoopStats {
    /// Statistics for a plant ticking at `nominal_period` (`None`: lockstep, no jitter).
    pub fn new(nominal_period: Option<Duration>) -> Self {
        Self {
            at_plant: nanosecond_histogram(),
            answer: nanosecond_histogram(),
            record_lag: nanosecond_histogram(),
            unstamped: 0,
            nominal_period_ns: nominal_period.map(|p| p.as_nanos() as u64),
            jitter: nanosecond_histogram(),
            longest_interval_ns: 0,
            previous_state: None,
            deadline_misses: 0,
            misses_per_s: Vec::new(),
            safe_mode_states: 0,
            newest_round_trip_ns: None,
        }
    }

    /// One joint state; returns the deviation of its tick interval from the nominal period
    /// (ns) when it measures one.
    pub fn on_state(&mut self, state: &JointState) -> Option<u64> {
        let missed = u64::from(state.flags & STATE_HELD_COMMAND != 0);
        self.deadline_misses += missed;
        // Simulated seconds: a run's length, so the list stays as short as the run.
        let second = state.sim_time_s.max(0.0) as usize;
        if self.misses_per_s.len() <= second {
            self.misses_per_s.resize(second + 1, 0);
        }
        self.misses_per_s[second] += missed;
        self.safe_mode_states += u64::from(state.flags & STATE_SAFE_MODE != 0);
        let mut deviation = None;
        self.newest_round_trip_ns = None;
        // Only successive ticks of one publisher life measure one period.
        if let Some((seq, stamp)) = self.previous_state
            && state.seq == seq + 1
            && state.publish_stamp_ns >= stamp
        {
            let interval = state.publish_stamp_ns - stamp;
            self.longest_interval_ns = self.longest_interval_ns.max(interval);
            if state.answer_received_ns != 0 && state.answer_received_ns >= stamp {
                let round_trip = state.answer_received_ns - stamp;
                self.at_plant.saturating_record(round_trip);
                self.newest_round_trip_ns = Some(round_trip);
            }
            if let Some(period) = self.nominal_period_ns {
                deviation = Some(interval.abs_diff(period));
                self.jitter.saturating_record(interval.abs_diff(period));
            }
        }
        self.previous_state = Some((state.seq, state.publish_stamp_ns));
        deviation
    }

    /// One tension command, read by the recorder at `arrival_ns`.
    pub fn on_command(&mut self, command: &TensionCommand, arrival_ns: u64) {
        match command.answer_ns() {
            Some(answer) if arrival_ns >= command.publish_stamp_ns => {
                self.answer.saturating_record(answer);
                self.record_lag.saturating_record(arrival_ns - command.state_stamp_ns);
            }
            _ => self.unstamped += 1,
        }
    }

    /// The loop round trip the newest state measured (ns), if it measured one.
    pub fn newest_round_trip_ns(&self) -> Option<u64> {
        self.newest_round_trip_ns
    }

    /// States that carried [`STATE_HELD_COMMAND`].
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Deadline misses per second of simulated time (second k: states with k ≤ t < k + 1).
    pub fn misses_per_s(&self) -> &[u64] {
        &self.misses_per_s
    }

    /// States that carried [`STATE_SAFE_MODE`].
    pub fn safe_mode_states(&self) -> u64 {
        self.safe_mode_states
    }

    /// The latency histograms with their titles, loop round trip first (for the latency plot).
    pub fn latency_histograms(&self) -> [(&'static str, &Histogram<u64>); 3] {
        [
            ("State published -> answer received by the plant (loop round trip)", &self.at_plant),
            ("State published -> command published (controller answer)", &self.answer),
            ("State published -> command read by the recorder (record lag)", &self.record_lag),
        ]
    }

    /// Round-trip figures.
    pub fn round_trip(&self) -> RoundTrip {
        RoundTrip {
            at_plant: summarize(&self.at_plant),
            answer: summarize(&self.answer),
            record_lag: summarize(&self.record_lag),
            unstamped: self.unstamped,
        }
    }

    /// Jitter figures, when a nominal period was given.
    pub fn period_jitter(&self) -> Option<PeriodJitter> {
        self.nominal_period_ns.map(|period| PeriodJitter {
            nominal_period_us: period as f64 * 1e-3,
            deviation: summarize(&self.jitter),
            longest_interval_us: self.longest_interval_ns as f64 * 1e-3,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(state_stamp_ns: u64, publish_stamp_ns: u64) -> TensionCommand {
        TensionCommand {
            seq: 0,
            state_seq: 0,
            state_stamp_ns,
            publish_stamp_ns,
            tension_n: [0.0; 2],
            q_rad: 0.0,
            q_d_rad: 0.0,
            flags: 0,
            reserved: 0,
        }
    }

    fn state(seq: u64, stamp: u64, flags: u32) -> JointState {
        let mut s = JointState::new(seq, 0.0, &[0.0], &[0.0], [0.0; 2]);
        s.publish_stamp_ns = stamp;
        s.flags = flags;
        s
    }

    /// Within HDR's 3 significant digits.
    fn close(actual: f64, expected: f64) -> bool {
        (actual - expected).abs() <= expected * 1e-3 + 1e-9
    }

    #[test]
    fn answer_percentiles_of_known_latencies() {
        let mut stats = LoopStats::new(None);
        // Answers taking 1, 2, …, 1000 µs, read 5 µs after being published.
        for i in 1..=1000u64 {
            let sent = 1_000_000_000 + i * 10_000_000;
            stats.on_command(&command(sent, sent + i * 1000), sent + i * 1000 + 5000);
        }
        let rt = stats.round_trip();
        let answer = rt.answer.unwrap();
        assert_eq!(answer.samples, 1000);
        assert!(close(answer.p50_us, 500.0), "{answer:?}");
        assert!(close(answer.p99_us, 990.0), "{answer:?}");
        assert!(close(answer.p999_us, 999.0), "{answer:?}");
        assert!(close(answer.max_us, 1000.0), "{answer:?}");
        assert!(close(answer.mean_us, 500.5), "{answer:?}");
        let lag = rt.record_lag.unwrap();
        assert!(close(lag.p50_us, 505.0) && close(lag.max_us, 1005.0), "{lag:?}");
        assert_eq!(rt.unstamped, 0);
    }

    #[test]
    fn unstamped_commands_are_counted_not_measured() {
        let mut stats = LoopStats::new(None);
        stats.on_command(&command(0, 10), 20);
        stats.on_command(&command(50, 40), 60);
        let rt = stats.round_trip();
        assert_eq!((rt.answer, rt.unstamped), (None, 2));
    }

    #[test]
    fn jitter_measures_successive_ticks_only() {
        let mut stats = LoopStats::new(Some(Duration::from_micros(1000)));
        // Ticks 0..=3 at 1000, 1010, 990 µs intervals; then a restart (seq 0) far later.
        let stamps = [0u64, 1_000_000, 2_010_000, 3_000_000];
        for (seq, stamp) in stamps.iter().enumerate() {
            stats.on_state(&state(seq as u64, *stamp, 0));
        }
        stats.on_state(&state(0, 90_000_000, STATE_HELD_COMMAND));
        stats.on_state(&state(2, 92_000_000, STATE_HELD_COMMAND | STATE_SAFE_MODE));
        let jitter = stats.period_jitter().unwrap();
        let deviation = jitter.deviation.unwrap();
        assert_eq!(deviation.samples, 3);
        assert!(close(deviation.max_us, 10.0) && close(deviation.p50_us, 10.0), "{deviation:?}");
        assert!(close(jitter.longest_interval_us, 1010.0));
        assert_eq!((stats.deadline_misses(), stats.safe_mode_states()), (2, 1));
    }

    #[test]
    fn the_plant_round_trip_pairs_each_answer_with_the_state_it_answers() {
        let mut stats = LoopStats::new(Some(Duration::from_micros(100)));
        // State k published at k·100 µs; the answer to it received 20 + k µs later, carried by
        // state k + 1. State 3 carries no answer (a miss), and after a gap nothing is paired.
        for seq in 0..6u64 {
            let mut s = state(seq, 1_000_000 + seq * 100_000, 0);
            if seq > 0 && seq != 3 {
                s.answer_received_ns = 1_000_000 + (seq - 1) * 100_000 + (20 + seq - 1) * 1000;
            }
            stats.on_state(&s);
        }
        let mut after_gap = state(9, 1_900_000, 0);
        after_gap.answer_received_ns = 1_850_000;
        stats.on_state(&after_gap);
        let at_plant = stats.round_trip().at_plant.unwrap();
        assert_eq!(at_plant.samples, 4, "{at_plant:?}");
        assert!(close(at_plant.p50_us, 21.0) && close(at_plant.max_us, 24.0), "{at_plant:?}");
    }

    #[test]
    fn misses_are_counted_per_simulated_second() {
        let mut stats = LoopStats::new(None);
        for (seq, (t, flags)) in
            [(0.2, STATE_HELD_COMMAND), (0.9, 0), (2.5, STATE_HELD_COMMAND), (2.99, STATE_HELD_COMMAND)]
                .into_iter()
                .enumerate()
        {
            let mut s = state(seq as u64, seq as u64 * 1000, flags);
            s.sim_time_s = t;
            stats.on_state(&s);
        }
        assert_eq!(stats.misses_per_s(), [1, 0, 2]);
    }

    #[test]
    fn lockstep_has_no_jitter() {
        assert_eq!(LoopStats::new(None).period_jitter(), None);
    }
}
