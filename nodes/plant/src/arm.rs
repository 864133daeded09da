//! The arm plant as a process: publishes the arm's state, applies the tension commands that
//! answer it. The numeric core ([`xneck_plant::arm::ArmPlant`]) knows nothing of this; here it
//! is paced.
//!
//! - Lockstep: deterministic, as fast as possible. State k is published, the plant waits for the
//!   command answering k, holds it over one control period, publishes k+1. The sequence of
//!   floating-point operations is the in-process one, so results match it bit for bit.
//! - Real time: the plant is the clock. Tick k happens at an absolute deadline start + k·period;
//!   the command answering state k−1 must have arrived by then, else the plant holds the last
//!   command and counts a deadline miss.

use serde::Serialize;
use std::time::Duration;
use xneck_common::{ArmParams, TendonArm, TendonVector};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{Pacing, PlantConfig, PlantConfigError};
use xneck_plant::guard::{Admission, TensionLimits, Watchdog, WatchdogEvent};
use xneck_plant::sensors::{SensorConfigError, Sensors};
use xneck_runtime::ipc::{IpcError, WaitReport, monotonic_ns};
use xneck_runtime::messages::{JointState, STATE_HELD_COMMAND, STATE_SAFE_MODE, TensionCommand};
pub use xneck_runtime::process::PlantPorts;
use xneck_runtime::realtime::RealtimeGranted;

/// Why the plant stopped early.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// Bad settings.
    #[error(transparent)]
    Config(#[from] PlantConfigError),
    /// The model refused its parameters or found no initial equilibrium.
    #[error(transparent)]
    Model(#[from] xneck_common::ModelError),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// No controller connected within the answer time-out.
    #[error("no controller connected to the tension-command stream within {timeout_ms} ms")]
    NoController {
        /// The configured time-out.
        timeout_ms: f64,
    },
    /// The flexible load refused its settings or a command.
    #[error(transparent)]
    Flexible(#[from] xneck_plant::flexible::FlexibleError),
    /// No shaper connected to the tool-pose stream within the answer time-out.
    #[error("no shaper connected to the tool-pose stream within {timeout_ms} ms")]
    NoToolPoses {
        /// The configured time-out.
        timeout_ms: f64,
    },
    /// Lockstep: the tool pose for a tick did not arrive in time.
    #[error("no tool pose for tick {seq} arrived within {timeout_ms} ms")]
    NoPose {
        /// The tick left without its pose.
        seq: u64,
        /// The configured time-out.
        timeout_ms: f64,
    },
    /// Lockstep: the controller did not answer in time.
    #[error("no command answered state {seq} within {timeout_ms} ms")]
    NoAnswer {
        /// State left unanswered.
        seq: u64,
        /// The configured time-out.
        timeout_ms: f64,
    },
}

/// What one plant run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantReport {
    /// States published.
    pub states_published: u64,
    /// Commands applied.
    pub commands_applied: u64,
    /// Real time: ticks at which no answer to the previous state had arrived (held command).
    pub deadline_misses: u64,
    /// Answers to an earlier state that arrived after their deadline (real time).
    pub late_answers: u64,
    /// The late answers' round trip from their state's publication (µs): median and maximum.
    /// Above the period, the loop (e.g. a link between hosts) is slower than the rate.
    pub late_round_trip_p50_us: Option<f64>,
    /// See `late_round_trip_p50_us`.
    pub late_round_trip_max_us: Option<f64>,
    /// Commands answering a state not yet published.
    pub commands_rejected: u64,
    /// Commands with a NaN or infinite tension (dropped).
    pub commands_non_finite: u64,
    /// Commands outside [f_min_n, f_max_n]: clipped (`out_of_range = "clamp"`)...
    pub commands_clamped: u64,
    /// ... or dropped (`out_of_range = "reject"`).
    pub commands_out_of_range: u64,
    /// Commands the slew-rate limit held back.
    pub commands_slew_limited: u64,
    /// Real time: runs of consecutive deadline misses that lasted [`STALL`] or more — a stall of
    /// the host or of a process (on a VM mostly the hypervisor taking a vCPU away), not a late
    /// wake-up, which costs tens of µs.
    pub stalls: u64,
    /// The deadline misses within those runs (part of `deadline_misses`).
    pub stall_misses: u64,
    /// Real time: the longest run of consecutive deadline misses (ticks).
    pub longest_miss_run: u64,
    /// Real time: states published more than half a period after their tick — the plant itself
    /// was late (its CPU taken, by the host or another process). Their answers still count as
    /// on time within the catch-up window (a quarter period after the state), so a loop the
    /// host stops as a whole shows here, not in `deadline_misses`.
    #[serde(default)]
    pub late_states: u64,
    /// Times the watchdog applied the safe tensions (real time).
    pub watchdog_trips: u64,
    /// Times valid commands came back after a trip.
    pub watchdog_recoveries: u64,
    /// Ticks run on the safe tensions.
    pub safe_mode_ticks: u64,
    /// The state at which the watchdog first tripped.
    pub first_fault_seq: Option<u64>,
    /// Final simulated time (s).
    pub final_time_s: f64,
    /// Final joint angles (rad).
    pub final_alpha_rad: Vec<f64>,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
    /// How it waited for the controller's answers.
    pub wait: WaitReport,
}

/// Publishes state `seq` as the sensors read it (the encoders' angles, the recorded tensions;
/// the rates exact); returns its publish stamp (ns).
fn publish<const N: usize>(
    ports: &PlantPorts,
    plant: &ArmPlant<N>,
    sensors: &mut Sensors,
    seq: u64,
    applied: &TendonVector,
    flags: u32,
    answer_received_ns: u64,
) -> Result<u64, IpcError> {
    let s = plant.state();
    let (alpha, tensions) = (sensors.alpha(&s.alpha), sensors.tensions(applied));
    let mut msg = JointState::new(
        seq,
        plant.time_s(),
        alpha.as_slice(),
        s.alpha_dot.as_slice(),
        [tensions[0], tensions[1]],
    );
    msg.flags = flags;
    msg.answer_received_ns = answer_received_ns;
    msg.publish_stamp_ns = monotonic_ns();
    ports.states.send(msg)?;
    Ok(msg.publish_stamp_ns)
}

/// Sorts a command: the answer to `seq` within the limits (or clamped to them) is admitted (the
/// caller counts it applied once per tick, whichever admitted answer it applies); an answer to a
/// state not yet published, a late answer to an earlier one, a non-finite one and (with
/// `reject`) an out-of-range one are counted and dropped.
fn sort(
    cmd: &TensionCommand,
    seq: u64,
    limits: &TensionLimits,
    report: &mut PlantReport,
    late: &mut RoundTrips,
) -> Option<[f64; 2]> {
    if cmd.state_seq > seq {
        report.commands_rejected += 1;
        return None;
    }
    if cmd.state_seq < seq {
        report.late_answers += 1;
        late.record(monotonic_ns().saturating_sub(cmd.state_stamp_ns));
        return None;
    }
    let admission = limits.admit(cmd.tension_n);
    match admission {
        Admission::NonFinite => report.commands_non_finite += 1,
        Admission::OutOfRange => report.commands_out_of_range += 1,
        Admission::Clamped(_) => report.commands_clamped += 1,
        Admission::Accepted(_) => {}
    }
    admission.tensions()
}

/// Waits up to `answer_timeout_ms` for the answer to state `seq` (lockstep, and tick 0 in real
/// time); `None` when `stop()` ended the wait.
fn wait_for_answer(
    ports: &PlantPorts,
    seq: u64,
    limits: &TensionLimits,
    report: &mut PlantReport,
    late: &mut RoundTrips,
    stop: &mut impl FnMut() -> bool,
    config: &PlantConfig,
) -> Result<Option<[f64; 2]>, PlantError> {
    let timeout = Duration::from_secs_f64(config.answer_timeout_ms * 1e-3);
    loop {
        let Some(cmd) = ports.commands.receive_within(timeout)? else {
            if stop() {
                return Ok(None);
            }
            return Err(PlantError::NoAnswer { seq, timeout_ms: config.answer_timeout_ms });
        };
        if let Some(f) = sort(&cmd, seq, limits, report, late) {
            return Ok(Some(f));
        }
    }
}

/// `f` limited in its change from `applied` over one period (counted when it was).
fn slew(
    limits: &TensionLimits,
    applied: &TendonVector,
    f: [f64; 2],
    period: Duration,
    report: &mut PlantReport,
) -> TendonVector {
    let limited = limits.slew([applied[0], applied[1]], f, period.as_secs_f64());
    report.commands_slew_limited += u64::from(limited.is_some());
    TendonVector::from(limited.unwrap_or(f))
}

/// Runs the plant for `config.duration_s` of simulated time. `stop` is polled once per tick.
pub fn run<const N: usize>(
    config: &PlantConfig,
    params: ArmParams,
    ports: &PlantPorts,
    mut stop: impl FnMut() -> bool,
) -> Result<PlantReport, PlantError> {
    config.validate()?;
    let arm = TendonArm::<N>::new(params)?;
    let initial = TendonVector::from(config.initial_tension_n);
    let (mut plant, _) = ArmPlant::at_equilibrium(arm, &initial)?;
    let mut applied = initial;
    let mut report = PlantReport::default();
    let limits = config.limits();
    let mut watchdog = Watchdog::new(config.watchdog_periods);
    let substeps = config.steps_per_tick();
    let period = Duration::from_secs_f64(1.0 / config.rate_hz);
    let timeout = Duration::from_secs_f64(config.answer_timeout_ms * 1e-3);
    if !ports.wait_connected(config.open_loop_tension_n.is_none(), timeout, &mut stop) {
        return Err(PlantError::NoController { timeout_ms: config.answer_timeout_ms });
    }
    let mut sensors = Sensors::new(&config.sensors).map_err(sensor_error)?;
    let mut published_ns = publish(ports, &plant, &mut sensors, 0, &applied, 0, 0)?;
    report.states_published += 1;
    let mut second = SecondSummary::new(config.rate_hz);
    let mut runs = MissRuns::new(period);
    let mut late = RoundTrips::new();
    // Real time, closed loop: tick 0 waits for its answer as in lockstep (the controller's and
    // the shaper's first cycle is start-up, not a deadline), and the clock starts when it comes.
    let mut primed = None;
    if config.pacing == Pacing::RealTime && config.open_loop_tension_n.is_none() {
        primed = wait_for_answer(ports, 0, &limits, &mut report, &mut late, &mut stop, config)?
            .map(|f| (f, monotonic_ns()));
    }
    let clock = TickClock::start(period);
    for seq in 0..config.ticks() {
        if stop() {
            break;
        }
        let mut flags = 0;
        let mut answer_received_ns = 0;
        match (config.pacing, config.open_loop_tension_n) {
            (Pacing::Lockstep, Some(f)) => applied = TendonVector::from(f),
            (Pacing::RealTime, Some(f)) => {
                clock.sleep_until(seq + 1);
                applied = TendonVector::from(f);
            }
            (Pacing::Lockstep, None) => {
                if let Some(f) =
                    wait_for_answer(ports, seq, &limits, &mut report, &mut late, &mut stop, config)?
                {
                    report.commands_applied += 1;
                    applied = slew(&limits, &applied, f, period, &mut report);
                }
            }
            (Pacing::RealTime, None) => {
                // The controller has until the next tick to answer state `seq`. The plant waits
                // for the answer by the run's strategy, so the loop's round trip ends where it
                // is stamped, then sleeps out the tick; answers that come later in the tick are
                // taken at the tick (the newest one applies).
                let mut answer = None;
                if let Some((f, at_ns)) = primed.take() {
                    (answer, answer_received_ns) = (Some(f), at_ns);
                }
                while answer.is_none() {
                    let left_ns = clock.answer_end_ns(seq + 1, published_ns).saturating_sub(monotonic_ns());
                    if left_ns == 0 {
                        break;
                    }
                    let Some(cmd) = ports.commands.receive_within(Duration::from_nanos(left_ns))? else {
                        break;
                    };
                    answer = sort(&cmd, seq, &limits, &mut report, &mut late);
                    if answer.is_some() {
                        answer_received_ns = monotonic_ns();
                    }
                }
                clock.sleep_until(seq + 1);
                while let Some(cmd) = ports.commands.try_receive()? {
                    let later = sort(&cmd, seq, &limits, &mut report, &mut late);
                    if later.is_some() && answer.is_none() {
                        answer_received_ns = monotonic_ns();
                    }
                    answer = later.or(answer);
                }
                match answer {
                    Some(f) => {
                        report.commands_applied += 1;
                        if watchdog.answered() == WatchdogEvent::Recovered {
                            tracing::info!(seq, "watchdog recovered: safe mode left, commands apply again");
                        }
                        applied = slew(&limits, &applied, f, period, &mut report);
                    }
                    None => {
                        report.deadline_misses += 1;
                        flags = STATE_HELD_COMMAND;
                        if watchdog.missed() == WatchdogEvent::Tripped {
                            report.first_fault_seq.get_or_insert(seq);
                            tracing::warn!(
                                seq,
                                missed_periods = watchdog.limit(),
                                safe_left_n = config.safe_tension_n[0],
                                safe_right_n = config.safe_tension_n[1],
                                "watchdog tripped: safe mode entered"
                            );
                        }
                        if watchdog.tripped() {
                            applied = TendonVector::from(config.safe_tension_n);
                            flags |= STATE_SAFE_MODE;
                            report.safe_mode_ticks += 1;
                        }
                    }
                }
            }
        }
        // Simulated time advances over the period the answer is applied to, so a real-time run
        // without misses computes exactly what the lockstep run computes.
        for _ in 0..substeps {
            plant.step(&applied, config.step_s);
        }
        let round_trip_ns =
            (answer_received_ns != 0).then(|| answer_received_ns.saturating_sub(published_ns));
        published_ns = publish(ports, &plant, &mut sensors, seq + 1, &applied, flags, answer_received_ns)?;
        report.states_published += 1;
        let missed = flags & STATE_HELD_COMMAND != 0;
        if config.pacing == Pacing::RealTime {
            runs.tick(missed, &mut report);
            report.late_states += u64::from(clock.is_late(seq + 1, published_ns));
        }
        second.tick(missed, round_trip_ns);
    }
    runs.end(&mut report);
    second.finish();
    report.late_round_trip_p50_us = late.p50_ns().map(|ns| ns as f64 * 1e-3);
    report.late_round_trip_max_us = late.max_ns().map(|ns| ns as f64 * 1e-3);
    report.watchdog_trips = watchdog.trips();
    report.watchdog_recoveries = watchdog.recoveries();
    report.final_time_s = plant.time_s();
    report.final_alpha_rad = plant.state().alpha.iter().copied().collect();
    report.wait = ports.commands.wait_report();
    Ok(report)
}

/// A sensor setting refused (`validate` checks it first: only a config built around it lands here).
fn sensor_error(e: SensorConfigError) -> PlantError {
    PlantError::Config(PlantConfigError { field: "sensors", rule: e.rule, value: e.value })
}

/// A run of consecutive missed ticks this long or longer counts as a stall ([`PlantReport::stalls`]).
pub const STALL: Duration = Duration::from_millis(1);

/// Counts the runs of consecutive missed ticks, and the stalls among them.
struct MissRuns {
    /// Ticks a run needs to last [`STALL`].
    stall_ticks: u64,
    current: u64,
}

impl MissRuns {
    fn new(period: Duration) -> Self {
        Self { stall_ticks: STALL.as_nanos().div_ceil(period.as_nanos().max(1)).max(1) as u64, current: 0 }
    }

    fn tick(&mut self, missed: bool, report: &mut PlantReport) {
        if missed {
            self.current += 1;
            report.longest_miss_run = report.longest_miss_run.max(self.current);
        } else {
            self.end(report);
        }
    }

    /// Closes the current run (at an answered tick, or at the end of the loop).
    fn end(&mut self, report: &mut PlantReport) {
        if self.current >= self.stall_ticks {
            report.stalls += 1;
            report.stall_misses += self.current;
        }
        self.current = 0;
    }
}

/// The plant loop's figures over one second of ticks (rate_hz ticks: a second of simulated time,
/// of wall time in real time), logged as one `loop second` event when the second is full and for
/// the last, partial one. Fixed-size counters and a fixed log histogram of the round trip: a tick
/// costs a few additions, no allocation; only the once-per-second event formats anything.
pub(crate) struct SecondSummary {
    ticks_per_s: u64,
    second: u64,
    ticks: u64,
    misses: u64,
    round_trips: RoundTrips,
}

/// Round trips (ns) in a fixed log histogram: recording one costs a few operations and never
/// allocates, so the loop keeps it per tick.
pub(crate) struct RoundTrips {
    timed: u64,
    max_ns: u64,
    buckets: [u32; ROUND_TRIP_BUCKETS],
}

impl RoundTrips {
    pub(crate) fn new() -> Self {
        Self { timed: 0, max_ns: 0, buckets: [0; ROUND_TRIP_BUCKETS] }
    }

    pub(crate) fn record(&mut self, ns: u64) {
        self.timed += 1;
        self.max_ns = self.max_ns.max(ns);
        self.buckets[bucket(ns)] += 1;
    }

    /// The median, as its bucket's upper bound (never above the maximum).
    pub(crate) fn p50_ns(&self) -> Option<u64> {
        let half = self.timed.div_ceil(2);
        let mut seen = 0;
        let b = self.buckets.iter().position(|&n| {
            seen += u64::from(n);
            self.timed > 0 && seen >= half
        })?;
        Some(bucket_upper_ns(b).min(self.max_ns))
    }

    pub(crate) fn max_ns(&self) -> Option<u64> {
        (self.timed > 0).then_some(self.max_ns)
    }
}

/// Round-trip histogram buckets: one per value below 8 ns, then 8 per octave up to 2^64 ns (at
/// most 12.5 % wide).
const ROUND_TRIP_BUCKETS: usize = 62 * 8;

/// The bucket of `ns`: exact below 8 ns, then the octave and its next three bits.
fn bucket(ns: u64) -> usize {
    if ns < 8 {
        return ns as usize;
    }
    let octave = 63 - ns.leading_zeros() as usize;
    (octave - 2) * 8 + ((ns >> (octave - 3)) & 7) as usize
}

/// The largest value of bucket `b`.
fn bucket_upper_ns(b: usize) -> u64 {
    if b < 8 {
        return b as u64;
    }
    let (octave, sub) = (b / 8 + 2, (b % 8) as u128);
    // The top bucket ends at u64::MAX: computed wider so that its bound does not overflow.
    ((((8 + sub + 1) << (octave - 3)) - 1).min(u128::from(u64::MAX))) as u64
}

impl SecondSummary {
    /// A summary per `rate_hz` ticks.
    pub(crate) fn new(rate_hz: f64) -> Self {
        Self {
            ticks_per_s: (rate_hz.round() as u64).max(1),
            second: 0,
            ticks: 0,
            misses: 0,
            round_trips: RoundTrips::new(),
        }
    }

    /// One tick: whether it missed its deadline, and its round trip (ns) if it was timed.
    pub(crate) fn tick(&mut self, missed: bool, round_trip_ns: Option<u64>) {
        self.ticks += 1;
        self.misses += u64::from(missed);
        if let Some(ns) = round_trip_ns {
            self.round_trips.record(ns);
        }
        if self.ticks == self.ticks_per_s {
            self.emit();
        }
    }

    /// Logs the last, partial second (nothing if it has no tick).
    pub(crate) fn finish(&mut self) {
        if self.ticks > 0 {
            self.emit();
        }
    }

    fn emit(&mut self) {
        let us = |ns: u64| ns as f64 * 1e-3;
        tracing::info!(
            second = self.second,
            ticks = self.ticks,
            deadline_misses = self.misses,
            round_trip_p50_us = self.round_trips.p50_ns().map(us),
            round_trip_max_us = self.round_trips.max_ns().map(us),
            "loop second"
        );
        *self = Self { second: self.second + 1, ..Self::new(self.ticks_per_s as f64) };
    }
}

/// The real-time plant's tick deadlines, absolute from tick 0 (a late wake-up does not shift
/// the ticks after it).
pub(crate) struct TickClock {
    start_ns: u64,
    period_ns: u64,
    spin: Duration,
}

impl TickClock {
    /// Longest busy-wait before a tick: covers the timer's wake-up latency.
    const MAX_SPIN: Duration = Duration::from_micros(50);

    /// Tick 0 is now. Sets this thread's timer slack to 1 µs (a period may be 100 µs).
    pub(crate) fn start(period: Duration) -> Self {
        xneck_runtime::realtime::precise_timers();
        // A quarter period at most: a SCHED_FIFO thread that spins most of every period is
        // stopped by the kernel's RT throttle (sched_rt_runtime_us) for tens of ms a second.
        let spin = Self::MAX_SPIN.min(period / 4);
        Self { start_ns: monotonic_ns(), period_ns: period.as_nanos() as u64, spin }
    }

    /// CLOCK_MONOTONIC at tick `k` (ns).
    pub(crate) fn deadline_ns(&self, k: u64) -> u64 {
        self.start_ns + k * self.period_ns
    }

    /// Until when a wait for a message may block before tick `k`: its spin begins there.
    pub(crate) fn wait_end_ns(&self, k: u64) -> u64 {
        self.deadline_ns(k).saturating_sub(self.spin.as_nanos() as u64)
    }

    /// Until when the answer to the state published at `published_ns`, the one before tick `k`,
    /// is waited for: the start of the spin before tick `k`; on a tick already overdue (the plant
    /// stalled and is catching up), a quarter period after the state, so an overdue state's
    /// answer has a window of its own rather than only the plant's publish time (a near-certain
    /// miss, and one that depended on how fast the plant published). The plant still catches up
    /// whenever a tick's work takes less than three quarters of a period.
    pub(crate) fn answer_end_ns(&self, k: u64, published_ns: u64) -> u64 {
        self.wait_end_ns(k).max(published_ns + self.period_ns / 4)
    }

    /// The state of tick `k`, published at `published_ns`, went out more than half a period
    /// after the tick ([`PlantReport::late_states`]).
    pub(crate) fn is_late(&self, k: u64, published_ns: u64) -> bool {
        published_ns > self.deadline_ns(k) + self.period_ns / 2
    }

    /// Sleeps until tick `k`.
    pub(crate) fn sleep_until(&self, k: u64) {
        xneck_runtime::realtime::sleep_until_ns(self.deadline_ns(k), self.spin);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_of_misses_a_millisecond_long_are_stalls() {
        // 5 kHz: a stall is 5 missed ticks in a row or more.
        let mut runs = MissRuns::new(Duration::from_micros(200));
        let mut report = PlantReport::default();
        let ticks = "x.xxxx.xxxxx..xxxxxxx.x";
        for t in ticks.chars() {
            runs.tick(t == 'x', &mut report);
        }
        runs.end(&mut report);
        assert_eq!((report.stalls, report.stall_misses, report.longest_miss_run), (2, 12, 7));
        // An open run at the end of the loop counts too; at 1 kHz one missed tick is a stall.
        let mut runs = MissRuns::new(Duration::from_millis(1));
        let mut report = PlantReport::default();
        runs.tick(false, &mut report);
        runs.tick(true, &mut report);
        runs.end(&mut report);
        assert_eq!((report.stalls, report.stall_misses, report.longest_miss_run), (1, 1, 1));
    }

    #[test]
    fn an_overdue_tick_still_waits_a_quarter_period_for_its_answer() {
        let clock = TickClock { start_ns: 1_000_000, period_ns: 200_000, spin: Duration::from_micros(50) };
        // On time: the state of tick 3 goes out at tick 3; its answer is waited for until the
        // spin before tick 4.
        assert_eq!(clock.answer_end_ns(4, clock.deadline_ns(3) + 2_000), clock.deadline_ns(4) - 50_000);
        // Overdue: the state of tick 3 goes out 1 ms late, after tick 4 was due.
        let late = clock.deadline_ns(3) + 1_000_000;
        assert_eq!(clock.answer_end_ns(4, late), late + 50_000);
    }

    #[test]
    fn a_state_is_late_when_it_goes_out_more_than_half_a_period_after_its_tick() {
        let clock = TickClock { start_ns: 1_000_000, period_ns: 200_000, spin: Duration::from_micros(50) };
        assert!(!clock.is_late(3, clock.deadline_ns(3) + 100_000));
        assert!(clock.is_late(3, clock.deadline_ns(3) + 100_001));
        // A state that went out a period late is late for its own tick, not for the next.
        assert!(!clock.is_late(4, clock.deadline_ns(3) + 200_000));
    }

    #[test]
    fn round_trip_buckets_hold_their_values_within_an_eighth_of_an_octave() {
        for ns in [0, 1, 7, 8, 9, 15, 16, 1000, 12_345, 999_999, u64::MAX / 3, u64::MAX] {
            let b = bucket(ns);
            assert!(b < ROUND_TRIP_BUCKETS && ns <= bucket_upper_ns(b), "{ns}: bucket {b}");
            assert!(b == 0 || bucket_upper_ns(b - 1) < ns, "{ns}: bucket {b} is not the first to hold it");
            assert!(bucket_upper_ns(b) - ns <= ns / 8, "{ns}: bucket {b} too wide");
        }
    }

    #[test]
    fn a_second_of_ticks_counts_its_misses_and_round_trips() {
        let mut s = SecondSummary::new(4.0);
        for (missed, rt) in
            [(false, Some(10_000)), (true, None), (false, Some(20_000)), (false, Some(40_000))]
        {
            s.tick(missed, rt);
            if s.ticks == 3 {
                assert_eq!((s.misses, s.round_trips.timed, s.round_trips.max_ns()), (1, 2, Some(20_000)));
                // The median of {10, 20} µs: the bucket of 10 µs, at most 1/8 above it.
                let p50 = s.round_trips.p50_ns().unwrap();
                assert!((10_000..=11_250).contains(&p50), "{p50}");
            }
        }
        // The fourth tick completed the second: a fresh one starts.
        assert_eq!((s.second, s.ticks, s.misses, s.round_trips.p50_ns()), (1, 0, 0, None));
    }
}
