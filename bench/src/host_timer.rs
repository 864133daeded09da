//! The host's own timer lateness on the loop's CPU (cyclictest's measure, `cyclictest -m -p P
//! -a CPU -i PERIOD`): a thread with the plant's pinning, priority and memory lock sleeping to
//! absolute deadlines at the loop's rate, beside which a run's late states are judged.
//!
//! Two counts, as for the plant's states ([`late_runs`]): `late_ticks` counts every deadline the
//! thread woke more than half a period after (a stall of several periods counts each period it
//! covered, as the plant's `late_states` counts each catch-up tick), `late_stalls` one per late
//! wake-up with the overrun periods skipped (cyclictest's count).

use crate::BenchError;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use xneck_runtime::latency::{Distribution, histogram};
use xneck_runtime::realtime::{RealtimeGranted, RealtimeOptions, monotonic_ns, sleep_until_ns};

/// What the timer thread saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimerLateness {
    /// Rate (Hz) of its deadlines.
    pub rate_hz: f64,
    /// Measured time (s).
    pub duration_s: f64,
    /// Wake-ups (one per deadline it slept to; overrun deadlines are skipped).
    pub wake_ups: u64,
    /// Deadlines passed by more than half a period when it woke (every period of a stall).
    pub late_ticks: u64,
    /// Wake-ups more than half a period late (one per stall).
    pub late_stalls: u64,
    /// Wake-up − deadline of every wake-up.
    pub lateness: Option<Distribution>,
    /// The real-time settings the thread got.
    pub realtime: RealtimeGranted,
}

/// Runs the timer thread for `duration` at `rate_hz` with `realtime` (on a thread of its own:
/// the caller keeps its scheduling). No allocation inside the loop.
pub fn measure(
    rate_hz: f64,
    duration: Duration,
    realtime: &RealtimeOptions,
) -> Result<TimerLateness, BenchError> {
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("bench-timer".into())
            .spawn_scoped(scope, || timer_thread(rate_hz, duration, realtime))
            .map_err(BenchError::io("starting the timer thread"))?
            .join()
            .map_err(|_| BenchError::Run("the timer thread panicked".into()))
    })
}

fn timer_thread(rate_hz: f64, duration: Duration, realtime: &RealtimeOptions) -> TimerLateness {
    let granted = xneck_runtime::realtime::apply(realtime);
    let period = (1e9 / rate_hz).round() as u64;
    let mut lateness = histogram();
    let (mut wake_ups, mut late_ticks, mut late_stalls) = (0, 0, 0);
    let start = monotonic_ns() + 1_000_000;
    let end = start + duration.as_nanos() as u64;
    let mut deadline = start;
    while deadline < end {
        sleep_until_ns(deadline, Duration::ZERO);
        let woke = monotonic_ns();
        let late = woke.saturating_sub(deadline);
        lateness.saturating_record(late.max(1));
        wake_ups += 1;
        // Deadlines from this one up to the last one more than half a period before the wake-up.
        let passed = if late > period / 2 { (late - period / 2 - 1) / period + 1 } else { 0 };
        late_ticks += passed;
        late_stalls += u64::from(passed > 0);
        // The next deadline not yet passed (cyclictest skips the overrun periods).
        deadline += period * (late / period + 1);
    }
    TimerLateness {
        rate_hz,
        duration_s: duration.as_secs_f64(),
        wake_ups,
        late_ticks,
        late_stalls,
        lateness: Distribution::of(&lateness),
        realtime: granted,
    }
}

/// (late ticks, late stalls) of a run's published states: tick k is late when its state went
/// out more than half a period after start + k·period, a stall is a run of consecutive late
/// ticks. `stamps` are (seq, publish stamp ns); the start is where every state's tick would lie
/// if the earliest of them (relative to its tick) was on time — the plant publishes at or just
/// after its tick, never before. Tick 0 (start-up) is left out, as the plant leaves it out.
pub fn late_runs(stamps: &[(u64, u64)], rate_hz: f64) -> (u64, u64) {
    let period = 1e9 / rate_hz;
    let offset = |&(seq, ns): &(u64, u64)| ns as f64 - seq as f64 * period;
    let ticks: Vec<&(u64, u64)> = stamps.iter().filter(|(seq, _)| *seq > 0).collect();
    let Some(start) = ticks.iter().map(|s| offset(s)).reduce(f64::min) else { return (0, 0) };
    let (mut late, mut stalls, mut previous_late) = (0, 0, false);
    for s in ticks {
        let is_late = offset(s) - start > period / 2.0;
        late += u64::from(is_late);
        stalls += u64::from(is_late && !previous_late);
        previous_late = is_late;
    }
    (late, stalls)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stall_of_three_periods_is_three_late_ticks_and_one_stall() {
        let period = 100_000; // 10 kHz
        let mut stamps: Vec<(u64, u64)> = (1..=20).map(|k| (k, 5_000 + k * period + 300)).collect();
        // Ticks 5..=7 held up together, published on catch-up; tick 12 alone 60 µs late.
        for k in 5..=7 {
            stamps[k as usize - 1].1 = 5_000 + 8 * period;
        }
        stamps[11].1 += 60_000;
        assert_eq!(late_runs(&stamps, 10_000.0), (4, 2));
        assert_eq!(late_runs(&[], 10_000.0), (0, 0));
    }
}
