//! `xneck bench latency`: real runs of the process set (plant, controller, shaper) per rate and
//! wait strategy ([`run_process_set`]), their figures read from each run's [`RunSummary`], and
//! their comparison with the bare ping-pong.

use super::BenchError;
use super::host_timer::{self, TimerLateness, late_runs};
use super::layout::BenchLayout;
use super::load::{CpuHog, Load};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use xneck_pingpong::transport::{Mode, Transport, VariantResult};
use xneck_record::LatencySummary;
use xneck_run::experiment::{DEFAULT_EXPERIMENT, Experiment, ExperimentError};
use xneck_run::steal::HostSteal;
use xneck_run::supervisor::{ProcessReport, RunSummary, execute_with};
use xneck_runtime::ipc::{StopFlag, WaitStrategy};
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::realtime::{RealtimeGranted, RealtimeOptions};

/// CPU time of one process of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessCpu {
    /// plant, controller, …
    pub name: ProcessRole,
    /// User time (s).
    pub cpu_user_s: f64,
    /// System time (s).
    pub cpu_system_s: f64,
    /// Real-time settings the process got (its report's `realtime`), if it reported.
    pub realtime: Option<RealtimeGranted>,
}

/// One real run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencyVariant {
    /// What else the machine did during the run.
    pub load: Load,
    /// The sweep's round it belongs to (0 first; `--rounds`).
    #[serde(default)]
    pub round: u32,
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Every process's wait strategy.
    pub strategy: WaitStrategy,
    /// The real-time layout the run asked for (what each process got: `processes[].realtime`).
    #[serde(default)]
    pub layout: Option<BenchLayout>,
    /// Duration (s).
    pub duration_s: f64,
    /// The run's results directory.
    pub run_dir: PathBuf,
    /// completed, interrupted or failed.
    pub outcome: xneck_run::supervisor::RunOutcome,
    /// States the plant published.
    pub states_published: Option<u64>,
    /// Ticks without the answer to the previous state (the plant held its command).
    pub deadline_misses: Option<u64>,
    /// `deadline_misses / states_published`.
    pub deadline_miss_ratio: Option<f64>,
    /// Runs of misses lasting 1 ms or more (stalls, not late wake-ups) and the misses in them
    /// (the plant's `stalls`, `stall_misses`).
    #[serde(default)]
    pub stalls: Option<(u64, u64)>,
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
    /// The hypervisor's steal time during the run, per CPU (the summary's `host_steal`).
    #[serde(default)]
    pub host_steal: Option<HostSteal>,
    /// The plant's states published more than half a period after their tick, each tick of a
    /// stall counted (its report's `late_states`).
    #[serde(default)]
    pub late_states: Option<u64>,
    /// The same late states with each stall (a run of late ticks) counted once, from the
    /// record's stamps ([`late_runs`]); only from a complete record.
    #[serde(default)]
    pub late_stalls: Option<u64>,
    /// The host's own timer lateness on the plant's CPU, at the plant's priority and rate,
    /// measured right after the run for as long ([`host_timer`]).
    #[serde(default)]
    pub host_timer: Option<TimerLateness>,
    /// (s since the first state, interval − period µs) of the plant's ticks; plots only.
    #[serde(skip)]
    pub jitter_series: Vec<(f64, f64)>,
}

impl LatencyVariant {
    /// The figures of the run whose summary is `summary`, written in `run_dir`.
    pub fn from_summary(
        summary: &RunSummary,
        run_dir: &Path,
        load: Load,
        rate_hz: f64,
        strategy: WaitStrategy,
    ) -> Self {
        let plant_report =
            summary.processes.iter().find(|p| p.name == ProcessRole::Plant).and_then(|p| p.report.as_ref());
        let states_published = plant_report.and_then(ProcessReport::states_published);
        let deadline_misses = plant_report.and_then(ProcessReport::deadline_misses);
        let record = summary.record.as_ref();
        let jitter = record.and_then(|r| r.period_jitter.as_ref());
        Self {
            load,
            round: 0,
            rate_hz,
            strategy,
            layout: None,
            duration_s: summary.experiment.plant.duration_s,
            run_dir: run_dir.to_path_buf(),
            outcome: summary.outcome,
            states_published,
            deadline_misses,
            deadline_miss_ratio: match (deadline_misses, states_published) {
                (Some(m), Some(n)) if n > 0 => Some(m as f64 / n as f64),
                _ => None,
            },
            stalls: plant_report.and_then(ProcessReport::stalls),
            answer: record.and_then(|r| r.round_trip.answer.clone()),
            round_trip: record.and_then(|r| r.round_trip.at_plant.clone()),
            record_lag: record.and_then(|r| r.round_trip.record_lag.clone()),
            period_jitter: jitter.and_then(|j| j.deviation.clone()),
            longest_interval_us: jitter.map(|j| j.longest_interval_us),
            record_complete: summary.record_complete,
            leftover_files: summary.leftover_files.len(),
            processes: summary
                .processes
                .iter()
                .map(|p| ProcessCpu {
                    name: p.name,
                    cpu_user_s: p.cpu_user_s,
                    cpu_system_s: p.cpu_system_s,
                    realtime: p.report.as_ref().and_then(ProcessReport::realtime).cloned(),
                })
                .collect(),
            host_steal: summary.host_steal.clone(),
            late_states: match plant_report {
                Some(ProcessReport::Plant(r)) => Some(r.late_states),
                _ => None,
            },
            late_stalls: None,
            host_timer: None,
            jitter_series: Vec::new(),
        }
    }

    /// Whether the bare ping-pong row `bare` ran in this run's layout (its pinging side as the
    /// plant, its answering side as the controller): only then are the two compared.
    pub fn same_layout_as(&self, bare: &VariantResult) -> bool {
        self.layout.is_some_and(|l| l.transport() == bare.layout)
    }

    /// The strategy's name, and the load unless quiet (`event`, `event, hog`): a plot's legend.
    pub fn label(&self) -> String {
        match self.load {
            Load::Quiet => self.strategy.name().to_string(),
            load => format!("{}, {}", self.strategy.name(), load.name()),
        }
    }

    /// Reads the plant's states from the run's `joint_state.csv`: the tick intervals (for the
    /// jitter plot) and the late states.
    pub fn load_state_figures(&mut self) {
        let period_us = 1e6 / self.rate_hz;
        let Ok(mut reader) = csv::Reader::from_path(self.run_dir.join("joint_state.csv")) else { return };
        let Some(headers) = reader.headers().ok().cloned() else { return };
        let column = |name: &str| headers.iter().position(|c| c == name);
        let (Some(seq), Some(stamp)) = (column("seq"), column("publish_stamp_ns")) else { return };
        let states: Vec<(u64, u64)> = reader
            .records()
            .flatten()
            .filter_map(|r| Some((r.get(seq)?.parse().ok()?, r.get(stamp)?.parse().ok()?)))
            .collect();
        let Some(&(_, first)) = states.first() else { return };
        // A gap in the record would hide late states, and split or join stalls.
        if self.record_complete {
            self.late_stalls = Some(late_runs(&states, self.rate_hz).1);
        }
        self.jitter_series = states
            .windows(2)
            .map(|w| ((w[1].1 - first) as f64 * 1e-9, (w[1].1 as f64 - w[0].1 as f64) * 1e-3 - period_us))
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
                    && run.same_layout_as(b)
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

/// The real runs of `xneck bench latency`: the embedded default experiment once per rate and
/// wait strategy, in real time.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyPlan {
    /// The sweep runs once per load, in order.
    pub loads: Vec<Load>,
    /// Per load, the sweep runs this many rounds (1..=100), each every rate × strategy once:
    /// strategies compared over interleaved rounds, not one run each.
    pub rounds: u32,
    /// The CPU of [`Load::Hog`]'s busy thread.
    pub hog_cpu: usize,
    /// Control rates (Hz): `plant.rate_hz` and `controller.rate_hz`.
    pub rates: Vec<f64>,
    /// Wait strategies (`wait`, for every process and the recorder).
    pub strategies: Vec<WaitStrategy>,
    /// `plant.duration_s` (s).
    pub duration_s: f64,
    /// Real-time settings of the plant (`ping`), the controller (`echo`) and the shaper; the
    /// recorder, a thread of the launcher, stays on the normal scheduler.
    pub layout: BenchLayout,
    /// Parent directory of the runs' results.
    pub runs_dir: PathBuf,
    /// The `xneck` executable whose hidden subcommands run the processes.
    pub executable: PathBuf,
}

impl LatencyPlan {
    /// The experiment run at `rate_hz` with `strategy`, validated.
    pub fn experiment(&self, rate_hz: f64, strategy: WaitStrategy) -> Result<Experiment, BenchError> {
        let invalid = |e: ExperimentError| BenchError::Option(e.to_string());
        let mut experiment = Experiment::from_toml(DEFAULT_EXPERIMENT).map_err(invalid)?;
        experiment.name = format!("bench-{}-{}", strategy.name(), rate_hz as u64);
        experiment.wait = strategy;
        experiment.plant.rate_hz = rate_hz;
        experiment.plant.duration_s = self.duration_s;
        experiment.plant.realtime = self.layout.ping;
        experiment.controller.rate_hz = rate_hz;
        experiment.controller_realtime = self.layout.echo;
        experiment.shaper.realtime = self.layout.shaper;
        experiment.validate().map_err(invalid)?;
        Ok(experiment)
    }
}

/// The shaper's settings for a loop run with `looping`'s: SCHED_FIFO one priority below the
/// loop's (it must publish ahead of the plant, and a normal-priority shaper on two cores shared
/// with two FIFO loop threads fell up to 95 ms behind at 10 kHz; below them it never delays
/// them), memory locked as theirs, unpinned, no wake-up bound of its own. Without FIFO, none.
pub fn shaper_realtime(looping: &RealtimeOptions) -> RealtimeOptions {
    RealtimeOptions {
        fifo_priority: looping.fifo_priority.map(|p| p.saturating_sub(1).max(1)),
        lock_memory: looping.lock_memory && looping.fifo_priority.is_some(),
        ..RealtimeOptions::default()
    }
}

/// Runs every rate × strategy of `plan` (per load and round; rates outermost) through the run
/// supervisor until `stop` is set; `on_run` sees each run's figures as it ends.
pub fn run_process_set(
    plan: &LatencyPlan,
    stop: &StopFlag,
    mut on_run: impl FnMut(&LatencyVariant),
) -> Result<Vec<LatencyVariant>, BenchError> {
    let mut runs = Vec::new();
    for &load in &plan.loads {
        // Started before the load's first run and stopped after its last (also on an error).
        let _hog = match load {
            Load::Hog => Some(CpuHog::start(plan.hog_cpu)?),
            Load::Quiet => None,
        };
        for round in 0..plan.rounds {
            for &rate in &plan.rates {
                for &strategy in &plan.strategies {
                    if stop.is_set() {
                        return Ok(runs);
                    }
                    let mut v = run_one(plan, load, rate, strategy)?;
                    v.round = round;
                    runs.push(v);
                    on_run(runs.last().expect("just pushed"));
                }
            }
        }
    }
    Ok(runs)
}

/// The deadline misses of the runs of one load, rate and strategy, over every round of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Misses {
    /// Per round, in order: misses, or `None` where the plant did not report them.
    pub per_round: Vec<Option<u64>>,
    /// Misses and states published, summed over the rounds; `None` if a round did not report.
    pub total: Option<(u64, u64)>,
}

impl Misses {
    /// The runs of `runs` with this load, rate and strategy; `None` if there are none.
    pub fn of(runs: &[LatencyVariant], load: Load, rate_hz: f64, strategy: WaitStrategy) -> Option<Self> {
        let mut matching: Vec<&LatencyVariant> = runs
            .iter()
            .filter(|r| r.load == load && r.rate_hz == rate_hz && r.strategy == strategy)
            .collect();
        if matching.is_empty() {
            return None;
        }
        matching.sort_by_key(|r| r.round);
        let per_round: Vec<Option<u64>> = matching.iter().map(|r| r.deadline_misses).collect();
        let total = matching
            .iter()
            .try_fold((0, 0), |(m, n), r| Some((m + r.deadline_misses?, n + r.states_published?)));
        Some(Self { per_round, total })
    }

    /// Total misses over total states.
    pub fn ratio(&self) -> Option<f64> {
        self.total.and_then(|(m, n)| (n > 0).then(|| m as f64 / n as f64))
    }

    /// `m of n = q %`, with the rounds' misses when there are several.
    pub fn text(&self) -> String {
        let Some((m, n)) = self.total else { return "not reported".into() };
        let total = format!("{m} of {n} = {:.3} %", self.ratio().unwrap_or(f64::NAN) * 100.0);
        if self.per_round.len() < 2 {
            return total;
        }
        let rounds: Vec<String> =
            self.per_round.iter().map(|r| r.map_or("–".into(), |m| m.to_string())).collect();
        format!("{total} (rounds {})", rounds.join(" / "))
    }
}

/// The (load, rate) pairs of the runs, in the order they first ran.
pub fn load_rate_pairs(runs: &[LatencyVariant]) -> Vec<(Load, f64)> {
    let mut pairs: Vec<(Load, f64)> = Vec::new();
    for r in runs {
        if !pairs.contains(&(r.load, r.rate_hz)) {
            pairs.push((r.load, r.rate_hz));
        }
    }
    pairs
}

/// One real run of the sweep.
fn run_one(
    plan: &LatencyPlan,
    load: Load,
    rate: f64,
    strategy: WaitStrategy,
) -> Result<LatencyVariant, BenchError> {
    let experiment = plan.experiment(rate, strategy)?;
    // Earlier runs' files are still dirty in the page cache; the kernel's writeback of
    // them (non-preemptible here) stalled a pinned SCHED_FIFO plant for 20 ms. Flush now.
    nix::unistd::sync();
    let (run_dir, summary) = execute_with(
        &plan.executable,
        experiment,
        "xneck bench latency",
        &plan.runs_dir,
        Default::default(),
        &mut (),
    )
    .map_err(|e| BenchError::Run(format!("{e:#}")))?;
    let mut v = LatencyVariant::from_summary(&summary, &run_dir, load, rate, strategy);
    v.layout = Some(plan.layout);
    v.load_state_figures();
    // The same CPU, priority and rate as the plant, with the same load, right after the run.
    let duration = std::time::Duration::from_secs_f64(plan.duration_s);
    v.host_timer = Some(host_timer::measure(rate, duration, &plan.layout.ping)?);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_controller_node::control::ControllerReport;
    use xneck_plant_node::arm::PlantReport;
    use xneck_record::{PeriodJitter, RecordSummary, RoundTrip};
    use xneck_run::supervisor::{ProcessOutcome, RunOutcome};

    fn latency(samples: u64, p50_us: f64) -> Option<LatencySummary> {
        Some(LatencySummary {
            samples,
            p50_us,
            p99_us: p50_us + 10.0,
            p999_us: p50_us + 20.0,
            max_us: p50_us + 30.0,
            mean_us: p50_us + 1.0,
        })
    }

    fn outcome(name: ProcessRole, report: Option<ProcessReport>) -> ProcessOutcome {
        ProcessOutcome {
            name,
            host: None,
            exit: "exit status: 0".into(),
            success: true,
            cpu_user_s: 0.5,
            cpu_system_s: 0.25,
            restarts: 0,
            earlier_exits: Vec::new(),
            report,
        }
    }

    /// A real-time run's summary at 1 kHz for 2 s: 2001 states, 2 deadline misses.
    fn summary() -> RunSummary {
        let mut experiment = Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap();
        experiment.plant.duration_s = 2.0;
        let plant = PlantReport {
            states_published: 2001,
            deadline_misses: 2,
            stalls: 1,
            stall_misses: 2,
            longest_miss_run: 2,
            ..PlantReport::default()
        };
        let controller = ControllerReport { commands_sent: 2000, ..ControllerReport::default() };
        RunSummary {
            run_id: "bench-event-1000-1-1".into(),
            hosts: Vec::new(),
            params: experiment.role_params(std::path::Path::new(".")).unwrap().record(),
            experiment,
            outcome: RunOutcome::Completed,
            failed_process: None,
            error: None,
            faults: Vec::new(),
            processes: vec![
                outcome(ProcessRole::Plant, Some(ProcessReport::Plant(plant))),
                outcome(ProcessRole::Controller, Some(ProcessReport::Controller(controller))),
                outcome(ProcessRole::Shaper, None),
            ],
            leftover_files: Vec::new(),
            stale_runs_cleaned: Vec::new(),
            record_complete: true,
            record: Some(RecordSummary {
                run_id: "bench-event-1000-1-1".into(),
                complete: true,
                duration_s: 2.0,
                sim_time_s: Some([0.0, 2.0]),
                streams: Default::default(),
                round_trip: RoundTrip {
                    at_plant: latency(1998, 12.0),
                    answer: latency(2000, 10.0),
                    record_lag: latency(2000, 15.0),
                    unstamped: 0,
                },
                period_jitter: Some(PeriodJitter {
                    nominal_period_us: 1000.0,
                    deviation: latency(2000, 1.0),
                    longest_interval_us: 1004.0,
                }),
                deadline_misses: 2,
                deadline_misses_per_s: vec![1, 1],
                tracking: None,
                flexible: None,
                safe_mode_states: 0,
                files: Vec::new(),
            }),
            host_steal: Some(HostSteal { wall_s: 3.5, per_cpu_ms: vec![0.0, 20.0] }),
        }
    }

    #[test]
    fn figures_come_from_the_summary() {
        // Through summary.json's text, as a reader of a results directory gets it.
        let text = serde_json::to_string_pretty(&summary()).unwrap();
        let summary: RunSummary = serde_json::from_str(&text).unwrap();
        let v =
            LatencyVariant::from_summary(&summary, Path::new("r"), Load::Quiet, 1000.0, WaitStrategy::Event);
        assert_eq!(v.outcome, RunOutcome::Completed);
        assert_eq!((v.states_published, v.deadline_misses), (Some(2001), Some(2)));
        assert!((v.deadline_miss_ratio.unwrap() - 2.0 / 2001.0).abs() < 1e-12);
        assert_eq!(v.round_trip.as_ref().unwrap().p50_us, 12.0);
        assert_eq!(v.answer.as_ref().unwrap().p50_us, 10.0);
        assert_eq!(v.record_lag.as_ref().unwrap().p50_us, 15.0);
        assert_eq!(v.period_jitter.as_ref().unwrap().p50_us, 1.0);
        assert_eq!(v.longest_interval_us, Some(1004.0));
        assert_eq!(v.duration_s, 2.0);
        assert_eq!(v.processes.len(), 3);
        assert_eq!((v.processes[0].name, v.processes[0].cpu_user_s), (ProcessRole::Plant, 0.5));
        assert_eq!(v.processes[1].realtime, Some(RealtimeGranted::default()));
        assert_eq!(v.processes[2].realtime, None);
        assert_eq!(v.host_steal.as_ref().map(|h| h.per_cpu_ms.clone()), Some(vec![0.0, 20.0]));
        assert_eq!(v.stalls, Some((1, 2)), "both misses in one stall");
    }

    #[test]
    fn the_best_run_per_load_and_rate_has_the_fewest_misses_then_the_lowest_p50() {
        let run = |load, strategy, misses: Option<u64>, p50: f64| {
            let mut v = LatencyVariant::from_summary(&summary(), Path::new("r"), load, 1000.0, strategy);
            v.deadline_misses = misses;
            v.round_trip = latency(100, p50);
            v
        };
        let (event, busy, hybrid) = (WaitStrategy::Event, WaitStrategy::BusyPoll, WaitStrategy::Hybrid);
        let runs = [
            run(Load::Quiet, event, Some(3), 50.0),
            run(Load::Quiet, busy, Some(1), 90.0),
            run(Load::Quiet, hybrid, Some(1), 80.0),
            run(Load::Hog, event, None, 10.0),
            run(Load::Hog, busy, Some(7), 99.0),
        ];
        let best: Vec<(Load, WaitStrategy)> =
            crate::report::best_per_load_and_rate(&runs).iter().map(|v| (v.load, v.strategy)).collect();
        assert_eq!(best, [(Load::Quiet, hybrid), (Load::Hog, busy)]);
        assert_eq!(runs[4].label(), "busy-poll, hog");
        assert_eq!(runs[0].label(), "event");
    }

    #[test]
    fn a_run_without_a_plant_report_has_no_miss_ratio() {
        let mut s = summary();
        s.processes[0].report = None;
        s.record = None;
        let v = LatencyVariant::from_summary(&s, Path::new("r"), Load::Quiet, 1000.0, WaitStrategy::Event);
        assert_eq!((v.states_published, v.deadline_miss_ratio), (None, None));
        assert_eq!((v.round_trip, v.longest_interval_us), (None, None));
    }

    #[test]
    fn misses_add_up_over_the_rounds_and_a_round_without_a_report_leaves_no_total() {
        let run = |round, load, strategy, misses: Option<u64>| {
            let mut v = LatencyVariant::from_summary(&summary(), Path::new("r"), load, 1000.0, strategy);
            (v.round, v.deadline_misses, v.states_published) = (round, misses, Some(1000));
            v
        };
        let (auto, event, quiet, hog) = (WaitStrategy::Auto, WaitStrategy::Event, Load::Quiet, Load::Hog);
        let runs = [
            run(1, quiet, auto, Some(3)),
            run(0, quiet, auto, Some(5)),
            run(0, quiet, event, Some(2)),
            run(0, hog, auto, None),
            run(1, hog, auto, Some(1)),
        ];
        let m = Misses::of(&runs, quiet, 1000.0, auto).unwrap();
        assert_eq!((&m.per_round, m.total), (&vec![Some(5), Some(3)], Some((8, 2000))));
        assert_eq!(m.ratio(), Some(0.004));
        assert_eq!(
            Misses::of(&runs, quiet, 1000.0, auto).unwrap().text(),
            "8 of 2000 = 0.400 % (rounds 5 / 3)"
        );
        assert_eq!(Misses::of(&runs, quiet, 1000.0, event).unwrap().text(), "2 of 1000 = 0.200 %");
        let hogged = Misses::of(&runs, hog, 1000.0, auto).unwrap();
        assert_eq!((hogged.total, hogged.text()), (None, "not reported".to_string()));
        assert_eq!(Misses::of(&runs, quiet, 2000.0, auto), None);
        assert_eq!(load_rate_pairs(&runs), [(quiet, 1000.0), (hog, 1000.0)]);
    }

    #[test]
    fn the_shaper_runs_one_fifo_priority_below_the_loop_or_on_the_normal_scheduler_with_it() {
        let looping = |fifo_priority, lock_memory| RealtimeOptions {
            cpu: Some(1),
            fifo_priority,
            lock_memory,
            max_wakeup_latency_us: Some(0),
        };
        let shaper = shaper_realtime(&looping(Some(50), true));
        assert_eq!(
            shaper,
            RealtimeOptions { fifo_priority: Some(49), lock_memory: true, ..Default::default() }
        );
        assert_eq!(shaper_realtime(&looping(Some(1), false)).fifo_priority, Some(1));
        assert_eq!(shaper_realtime(&looping(None, true)), RealtimeOptions::default());
    }

    #[test]
    fn the_plan_sets_rate_strategy_and_duration() {
        let plan = LatencyPlan {
            loads: vec![Load::Quiet],
            rounds: 1,
            hog_cpu: 0,
            rates: vec![2000.0],
            strategies: vec![WaitStrategy::BusyPoll],
            duration_s: 0.5,
            layout: BenchLayout::given(
                RealtimeOptions::default(),
                RealtimeOptions { cpu: Some(1), ..RealtimeOptions::default() },
            ),
            runs_dir: "runs".into(),
            executable: "xneck".into(),
        };
        let e = plan.experiment(2000.0, WaitStrategy::BusyPoll).unwrap();
        assert_eq!((e.plant.rate_hz, e.controller.rate_hz, e.plant.duration_s), (2000.0, 2000.0, 0.5));
        assert_eq!((e.wait, e.controller_realtime.cpu), (WaitStrategy::BusyPoll, Some(1)));
        assert_eq!(e.name, "bench-busy-poll-2000");
        let e = plan.experiment(0.0, WaitStrategy::BusyPoll).unwrap_err().to_string();
        assert!(e.contains("rate_hz"), "{e}");
        // The default experiment's layout runs the process set as the default experiment does.
        let plan = LatencyPlan { layout: BenchLayout::default_experiment().unwrap(), ..plan };
        let (e, default) = (
            plan.experiment(2000.0, WaitStrategy::Auto).unwrap(),
            Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap(),
        );
        assert_eq!(e.plant.realtime, default.plant.realtime);
        assert_eq!(e.controller_realtime, default.controller_realtime);
        assert_eq!(e.shaper.realtime, default.shaper.realtime);
    }

    #[test]
    fn a_run_is_compared_with_bare_rows_of_its_own_layout_only() {
        use xneck_pingpong::transport::VariantResult;
        let layout = BenchLayout::default_experiment().unwrap();
        let mut run = LatencyVariant::from_summary(
            &summary(),
            Path::new("r"),
            Load::Quiet,
            1000.0,
            WaitStrategy::Event,
        );
        run.layout = Some(layout);
        let mut bare = VariantResult::planned(
            Transport::Iceoryx2(WaitStrategy::Event),
            Mode::Periodic { rate_hz: 1000.0 },
            0,
            RealtimeGranted::default(),
        );
        let mut h = xneck_runtime::latency::histogram();
        h.record(10_000).unwrap();
        bare.round_trip = xneck_runtime::latency::Distribution::of(&h);
        bare.layout = BenchLayout::normal().transport();
        assert!(!run.same_layout_as(&bare));
        assert!(overheads(std::slice::from_ref(&run), std::slice::from_ref(&bare)).is_empty());
        bare.layout = layout.transport();
        assert!(run.same_layout_as(&bare));
        assert_eq!(overheads(&[run], &[bare]).len(), 1);
    }
}
