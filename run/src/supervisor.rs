//! The run supervisor: launches the process set of an experiment (plant, controller, shaper,
//! each its own process over iceoryx2), starts it once every port is connected, shows progress,
//! supervises it (restarts, stop on the first failure, Ctrl-C or the plant's end), and writes
//! `results/<run-id>/` with its [`RunSummary`].
//!
//! The processes are the running executable started with hidden subcommands (`__plant`,
//! `__controller`, `__shaper`, ...), so a single `cargo run` builds everything a run needs; the
//! standalone binaries run the same code. A caller other than `xneck` passes the executable that
//! has those subcommands (see [`execute_with`]).

use crate::experiment::{Experiment, ExperimentError, ExperimentKind, Launch, Program, RestartPolicy};
use crate::params::{ParamsRole, ResolvedRoles, RunParams};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::os::unix::process::ExitStatusExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use xneck_bridge::bridge::BridgeReport;
use xneck_bridge::device::FakeDeviceReport;
use xneck_bridge::dynamixel::fake::FakeDynamixelReport;
use xneck_common::with_joints;
use xneck_controller_node::control::ControllerReport;
use xneck_live::LiveConfig;
use xneck_plant::config::{Pacing, PlantConfig, PlantKind, PlantModel};
use xneck_plant_node::arm::{PlantReport, STALL};
use xneck_plant_node::flexible::FlexiblePlantReport;
use xneck_record::{OutputTracking, RecordSummary, RecorderConfig, RecorderThread, TrackedTarget};
use xneck_runtime::control::{Conductor, FaultCause, FaultRelay};
use xneck_runtime::gateway::{GATEWAY_EXECUTABLE, GatewayReport};
use xneck_runtime::ipc::{StopFlag, WaitReport, clean_stale_runs, finish_run};
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::realtime::RealtimeGranted;
use xneck_runtime::services::{InvalidDomain, InvalidRunId, RunServices};
use xneck_shaper_node::reference::ShaperReport;

/// The JSON report a process prints on stdout when it ends, by what the process is. In
/// `summary.json` it is the report object itself (no tag): the report types have disjoint
/// field sets and refuse unknown fields, so the object names its type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum ProcessReport {
    /// The arm plant (`plant.kind = "sim"`, `plant.model = "arm"`).
    Plant(PlantReport),
    /// The flexible load (`plant.model = "flexible-load"`).
    FlexiblePlant(FlexiblePlantReport),
    /// The hardware bridge playing the plant (`plant.kind = "udp"`).
    Bridge(BridgeReport),
    /// The controller.
    Controller(ControllerReport),
    /// The shaper (joint or tool-pose mode).
    Shaper(ShaperReport),
    /// The fake device behind the bridge.
    FakeDevice(FakeDeviceReport),
    /// The fake Dynamixel bus behind the bridge (`plant.kind = "dynamixel"`).
    FakeDynamixel(FakeDynamixelReport),
    /// A host's gateway of a run over `[hosts]`.
    Gateway(GatewayReport),
}

impl ProcessReport {
    /// States the process published as the plant, if it plays the plant.
    pub fn states_published(&self) -> Option<u64> {
        match self {
            Self::Plant(r) => Some(r.states_published),
            Self::FlexiblePlant(r) => Some(r.states_published),
            Self::Bridge(r) => Some(r.states_published),
            Self::Controller(_)
            | Self::Shaper(_)
            | Self::FakeDevice(_)
            | Self::FakeDynamixel(_)
            | Self::Gateway(_) => None,
        }
    }

    /// Real-time ticks without an answer in time, if the process plays the plant. (The bridge
    /// counts none: its device's are in the fake device's report.)
    pub fn deadline_misses(&self) -> Option<u64> {
        match self {
            Self::Plant(r) => Some(r.deadline_misses),
            Self::FlexiblePlant(r) => Some(r.deadline_misses),
            Self::Bridge(_)
            | Self::Controller(_)
            | Self::Shaper(_)
            | Self::FakeDevice(_)
            | Self::FakeDynamixel(_)
            | Self::Gateway(_) => None,
        }
    }

    /// The plant's runs of misses lasting [`STALL`] or more and the misses in them, if the
    /// process is the arm's simulated plant (the one that counts them).
    pub fn stalls(&self) -> Option<(u64, u64)> {
        match self {
            Self::Plant(r) => Some((r.stalls, r.stall_misses)),
            _ => None,
        }
    }

    /// The real-time settings the process was granted (a gateway asks for none).
    pub fn realtime(&self) -> Option<&RealtimeGranted> {
        match self {
            Self::Plant(r) => Some(&r.realtime),
            Self::FlexiblePlant(r) => Some(&r.realtime),
            Self::Bridge(r) => Some(&r.realtime),
            Self::Controller(r) => Some(&r.realtime),
            Self::Shaper(r) => Some(&r.realtime),
            Self::FakeDevice(r) => Some(&r.realtime),
            Self::FakeDynamixel(r) => Some(&r.realtime),
            Self::Gateway(_) => None,
        }
    }

    /// How the process waited for its loop input (plant: answers; controller: states).
    pub fn wait(&self) -> Option<&WaitReport> {
        match self {
            Self::Plant(r) => Some(&r.wait),
            Self::Controller(r) => Some(&r.wait),
            _ => None,
        }
    }

    /// Parses the report the process of `role` printed in `experiment`, as that process's type.
    pub fn parse(text: &str, role: ProcessRole, experiment: &Experiment) -> serde_json::Result<Self> {
        Ok(match role {
            ProcessRole::Plant if matches!(experiment.plant.kind, PlantKind::Udp | PlantKind::Dynamixel) => {
                Self::Bridge(serde_json::from_str(text)?)
            }
            ProcessRole::Plant if experiment.plant.model == PlantModel::FlexibleLoad => {
                Self::FlexiblePlant(serde_json::from_str(text)?)
            }
            ProcessRole::Controller => Self::Controller(serde_json::from_str(text)?),
            ProcessRole::Shaper => Self::Shaper(serde_json::from_str(text)?),
            ProcessRole::Device if experiment.plant.kind == PlantKind::Dynamixel => {
                Self::FakeDynamixel(serde_json::from_str(text)?)
            }
            ProcessRole::Device => Self::FakeDevice(serde_json::from_str(text)?),
            ProcessRole::Gateway => Self::Gateway(serde_json::from_str(text)?),
            ProcessRole::Plant | ProcessRole::Launcher | ProcessRole::Recorder => {
                Self::Plant(serde_json::from_str(text)?)
            }
        })
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum RunOutcome {
    /// The plant ran its duration and every process exited cleanly.
    Completed,
    /// Ctrl-C (or SIGTERM) stopped the run; no process failed.
    Interrupted,
    /// A process failed or never got ready (`failed_process`, `error`).
    Failed,
}

impl std::fmt::Display for RunOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Completed => "completed",
            Self::Interrupted => "interrupted",
            Self::Failed => "failed",
        })
    }
}

/// A fault a process reported on the control channel just before it exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct ReportedFault {
    /// The process that reported it.
    pub role: ProcessRole,
    /// Why it failed.
    pub cause: FaultCause,
}

/// How one process of the run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ProcessOutcome {
    /// Role: plant, controller, shaper, device, gateway.
    pub name: ProcessRole,
    /// The host it ran on, in a run over `[hosts]` (also its iceoryx2 domain); else none.
    pub host: Option<String>,
    /// Exit status as the OS reports it.
    pub exit: String,
    /// Exit code 0.
    pub success: bool,
    /// CPU time the process spent in user mode (s).
    pub cpu_user_s: f64,
    /// CPU time the process spent in the kernel (s). (The kernel splits a process's CPU time
    /// into user and system by tick sampling: the split is approximate, the sum is not.)
    pub cpu_system_s: f64,
    /// Times the launcher started it again after it died (`restart = "on-failure"`).
    pub restarts: u32,
    /// Exit statuses of its earlier lives, oldest first.
    pub earlier_exits: Vec<String>,
    /// The JSON report the process printed, if it got that far.
    pub report: Option<ProcessReport>,
}

/// `results/<run-id>/summary.json`; its JSON Schema is [`summary_schema`]
/// (`docs/summary.schema.json`, described in `docs/recording.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunSummary {
    /// The run id (also the results directory's name).
    pub run_id: String,
    /// The hosts of an experiment with `[hosts]` whose parts this launcher ran (all of them on
    /// this machine, or the one of `--host`); empty without `[hosts]`.
    pub hosts: Vec<String>,
    /// The experiment as run, defaults filled in: the experiment file's sections and keys.
    #[schemars(with = "serde_json::Map<String, serde_json::Value>")]
    pub experiment: Experiment,
    /// The parameter sets of the world (`plant.params`) and the model (`model.params`): each
    /// one's file and the SHA-256 of its resolved set.
    pub params: RunParams,
    /// completed, interrupted or failed.
    pub outcome: RunOutcome,
    /// The first process that failed (or never got ready), if any.
    pub failed_process: Option<ProcessRole>,
    /// What went wrong, if anything did.
    pub error: Option<String>,
    /// The faults the processes reported before exiting, in arrival order.
    pub faults: Vec<ReportedFault>,
    /// Every process, in start order.
    pub processes: Vec<ProcessOutcome>,
    /// Shared-memory files of the run still present after every process exited (should be none).
    pub leftover_files: Vec<PathBuf>,
    /// Runs of crashed earlier launches whose files were cleaned before this one started.
    pub stale_runs_cleaned: Vec<String>,
    /// Every state the plant published (joint states; load states for the flexible load) is in
    /// the record (recorder gap-free and its count equal to the plant's `states_published`).
    pub record_complete: bool,
    /// The recorder's summary: streams, sequence gaps, round-trip and jitter statistics, files.
    pub record: Option<RecordSummary>,
    /// How long the hypervisor kept this machine's CPUs from running, from the processes' start
    /// to their end (`/proc/stat`; none where it cannot be read). Misses on a virtual machine
    /// follow it.
    #[serde(default)]
    pub host_steal: Option<crate::steal::HostSteal>,
}

impl RunSummary {
    /// The samples the gateways lost, per gateway, stream and cause ("none" when they lost none).
    fn gateway_losses(&self) -> String {
        let mut parts = Vec::new();
        for p in &self.processes {
            let Some(ProcessReport::Gateway(report)) = &p.report else { continue };
            for s in &report.streams {
                let d = &s.dropped;
                let causes = [
                    (d.overwritten, "overwritten before export"),
                    (d.put_failed, "refused by Zenoh"),
                    (d.link, "lost on the link"),
                    (d.queue_full, "import queue full"),
                    (s.refused.total(), "refused (malformed or foreign)"),
                ];
                for (count, cause) in causes.into_iter().filter(|(count, _)| *count > 0) {
                    let host = p.host.as_deref().unwrap_or("?");
                    parts.push(format!("{host} {} {count} {cause}", s.stream));
                }
            }
        }
        if parts.is_empty() { "none".into() } else { parts.join(", ") }
    }

    /// The end-of-run lines for a person: one aligned `label  value` line per figure, the
    /// files written (in `out`, the run directory) last.
    pub fn human(&self, out: &Path) -> String {
        let mut lines: Vec<(&str, String)> = vec![("outcome", self.outcome.to_string())];
        if let Some(e) = &self.error {
            lines.push(("error", e.clone()));
        }
        let record = self.record.as_ref();
        if let Some(t) = record.and_then(|r| r.tracking.as_ref()) {
            let figures = |o: &OutputTracking| {
                format!(
                    "{}: rms {:.4} deg, max {:.4} deg, final {:.4} deg",
                    o.output, o.rms_error_deg, o.max_error_deg, o.final_error_deg
                )
            };
            lines.push(("tracking", figures(&t.target)));
            if let Some(row) = &t.controlled_row {
                lines.push(("controlled row", figures(row)));
            }
            lines.push((
                "settle time",
                format!("{:.3} s (band {:.3} deg)", t.target.settle_time_s, t.target.settling_band_deg),
            ));
            lines.push((
                "tensions",
                format!(
                    "{:.2}..{:.2} N, {} saturated commands",
                    t.min_tension_n, t.max_tension_n, t.saturated_commands
                ),
            ));
        }
        if let Some(f) = record.and_then(|r| r.flexible.as_ref()) {
            let end = if f.motion_end_s > 0.0 {
                format!("after the motion ends at {:.3} s", f.motion_end_s)
            } else {
                "the motion did not end within the run".into()
            };
            lines.push(("residual vibration", format!("{:.3} mm ({end})", f.vibration_mm)));
            lines.push((
                "peak deformation",
                format!("{:.3} mm during the motion (w_max {:.3} mm)", f.deformation_mm, f.w_max_mm),
            ));
            lines.push((
                "tilt",
                format!(
                    "max commanded {:.3} mrad, elastic |w| max {:.3} mm",
                    f.tilt_max_mrad, f.elastic_max_mm
                ),
            ));
        }
        for p in &self.processes {
            match &p.report {
                Some(ProcessReport::Plant(r)) => {
                    let alpha: Vec<String> =
                        r.final_alpha_rad.iter().map(|a| format!("{:.3}", a.to_degrees())).collect();
                    lines.push((
                        "final angles",
                        format!("[{}] deg at {:.3} s", alpha.join(", "), r.final_time_s),
                    ));
                    if let (Some(p50), Some(max)) = (r.late_round_trip_p50_us, r.late_round_trip_max_us) {
                        let period_us = 1e6 / self.experiment.plant.rate_hz;
                        let verdict = if r.late_answers > r.commands_applied && p50 > period_us {
                            format!(
                                ": most answers came after their deadline, later than the {period_us:.0} us \
                                 period — the loop (its link between hosts?) is too slow for this rate"
                            )
                        } else {
                            String::new()
                        };
                        lines.push((
                            "late answers",
                            format!(
                                "{} (round trip p50 {:.1} us, max {:.1} us){verdict}",
                                r.late_answers, p50, max
                            ),
                        ));
                    }
                }
                Some(ProcessReport::FlexiblePlant(r)) => {
                    lines.push(("final time", format!("{:.3} s", r.final_time_s)));
                }
                Some(ProcessReport::Bridge(r)) if !r.servos.is_empty() => {
                    let servos: Vec<String> = r
                        .servos
                        .iter()
                        .map(|s| {
                            format!(
                                "id {}: {} no reply, {} bad CRC, {} alerts",
                                s.id, s.no_reply, s.crc_errors, s.alerts
                            )
                        })
                        .collect();
                    lines.push(("bus devices", servos.join("; ")));
                }
                _ => {}
            }
        }
        if let Some(r) = record {
            lines.push((
                "deadline misses",
                format!("{} (safe-mode states {})", r.deadline_misses, r.safe_mode_states),
            ));
            // Lockstep: the plant waits for each answer and does not time it; the controller's
            // answer time is then the loop's figure.
            let latency = [("round trip", &r.round_trip.at_plant), ("answer", &r.round_trip.answer)];
            if let Some((label, Some(rt))) = latency.into_iter().find(|(_, l)| l.is_some()) {
                lines.push((
                    label,
                    format!("p50 {:.1} us, p99.9 {:.1} us, max {:.1} us", rt.p50_us, rt.p999_us, rt.max_us),
                ));
            }
        }
        let plant = self.processes.iter().find_map(|p| match &p.report {
            Some(ProcessReport::Plant(plant)) => Some(plant),
            _ => None,
        });
        if let Some(p) = plant.filter(|p| p.deadline_misses > 0) {
            lines.push((
                "stalls",
                format!(
                    "{} runs of misses lasting ≥ {} ms ({} of the misses; longest run {} ticks)",
                    p.stalls,
                    STALL.as_millis(),
                    p.stall_misses,
                    p.longest_miss_run
                ),
            ));
        }
        if let Some(p) = plant.filter(|p| p.late_states > 0) {
            lines.push((
                "plant late",
                format!(
                    "{} of {} states published over half a period after their tick (its CPU was taken)",
                    p.late_states, p.states_published
                ),
            ));
        }
        let granted: Vec<String> = self
            .processes
            .iter()
            .filter_map(|p| Some((p.name, p.report.as_ref()?.realtime()?)))
            .map(|(name, g)| {
                let mut got = Vec::new();
                if let Some(priority) = g.fifo_priority {
                    got.push(format!("FIFO {priority}"));
                }
                if let Some(cpu) = g.cpu {
                    got.push(format!("CPU {cpu}"));
                }
                if g.memory_locked {
                    got.push("memory locked".into());
                }
                if let Some(us) = g.max_wakeup_latency_us {
                    got.push(format!("idle wake-up ≤ {us} µs"));
                }
                if let Some(cpu) = g.idle_poller_cpu {
                    got.push(format!("idle poller on CPU {cpu}"));
                }
                if !g.warnings.is_empty() {
                    got.push(format!("{} refused", g.warnings.len()));
                }
                if got.is_empty() {
                    got.push("normal scheduling".into());
                }
                format!("{name} {}", got.join(" "))
            })
            .collect();
        if !granted.is_empty() {
            lines.push(("real time", granted.join(", ")));
        }
        let waits: Vec<String> = self
            .processes
            .iter()
            .filter_map(|p| Some((p.name, p.report.as_ref()?.wait()?)))
            .map(|(name, w)| format!("{name} {}", wait_text(w)))
            .collect();
        if !waits.is_empty() {
            lines.push(("waiting", waits.join(", ")));
        }
        if let Some(steal) = &self.host_steal {
            lines.push(("host steal", steal.text()));
        }
        if !self.hosts.is_empty() {
            let parts: Vec<String> = self
                .processes
                .iter()
                .map(|p| {
                    let exit = if p.success { "ok".to_string() } else { p.exit.clone() };
                    format!("{}@{} {exit}", p.name, p.host.as_deref().unwrap_or("?"))
                })
                .collect();
            lines.push(("processes", parts.join(", ")));
            lines.push(("gateway losses", self.gateway_losses()));
        }
        let restarts: u32 = self.processes.iter().map(|p| p.restarts).sum();
        let faults: Vec<String> = self.faults.iter().map(|f| format!("{} {}", f.role, f.cause)).collect();
        let faults = if faults.is_empty() { "none".to_string() } else { faults.join(", ") };
        lines.push(("restarts/faults", format!("{restarts} / {faults}")));
        let files =
            record.map_or_else(Vec::new, |r| r.files.iter().map(|f| f.display().to_string()).collect());
        lines.push(("files", format!("{}/ {}", out.display(), files.join(" "))));
        let width = lines.iter().map(|(label, _)| label.len()).max().unwrap_or(0);
        lines.iter().map(|(label, value)| format!("{label:<width$}  {value}\n")).collect()
    }
}

/// The JSON Schema (draft 2020-12) of `summary.json`, generated from [`RunSummary`].
pub fn summary_schema() -> schemars::Schema {
    schemars::schema_for!(RunSummary)
}

/// [`summary_schema`] as the text of `docs/summary.schema.json` (pretty, newline-terminated).
pub fn summary_schema_json() -> String {
    let mut text = serde_json::to_string_pretty(&summary_schema()).expect("a schema is plain JSON");
    text.push('\n');
    text
}

struct Supervised {
    role: ProcessRole,
    child: Child,
    report_path: PathBuf,
    status: Option<ExitStatus>,
    cpu_s: [f64; 2],
    restarts: u32,
    earlier_exits: Vec<String>,
    /// Its failure (non-zero exit) has been acted on: restarted, or the run stopped.
    failure_handled: bool,
}

/// Why a run could not be launched, or what the launcher itself failed at during it (after its
/// first spawn such a failure is in the summary instead: outcome `failed`, with this text).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The experiment breaks a rule.
    #[error(transparent)]
    Experiment(#[from] ExperimentError),
    /// `--host` (or `--run-id`) does not fit the experiment.
    #[error("--host {host}: {rule}")]
    Host {
        /// The host named (empty when none was).
        host: String,
        /// What is wrong with it.
        rule: String,
    },
    /// A split run's gateway executable is not there.
    #[error(
        "the gateway executable {} is missing: a run over [hosts] needs it (`cargo build -p xneck-gateway`, \
         or name it with --gateway)",
        path.display()
    )]
    GatewayMissing {
        /// Where it was looked for.
        path: PathBuf,
    },
    /// A file, directory or process could not be created.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file, directory or executable.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The run id is not a valid service name.
    #[error(transparent)]
    RunId(#[from] InvalidRunId),
    /// A host's iceoryx2 domain is not a valid name.
    #[error(transparent)]
    Domain(#[from] InvalidDomain),
    /// Shared memory could not be set up.
    #[error(transparent)]
    Ipc(#[from] xneck_runtime::ipc::IpcError),
    /// The ready/start/stop handshake failed.
    #[error(transparent)]
    Control(#[from] xneck_runtime::control::ControlError),
    /// The recorder could not start.
    #[error(transparent)]
    Recorder(#[from] xneck_record::RecorderError),
    /// Ctrl-C came before a live-view client subscribed.
    #[error("stopped before a live-view client subscribed; nothing was run")]
    NoLiveClient,
    /// A failure injected by [`RunOptions::inject`].
    #[error("injected: {0}")]
    Injected(&'static str),
    /// The launcher panicked during the run.
    #[error("the launcher panicked: {0}")]
    Panicked(String),
    /// `summary.json` could not be written.
    #[error("summary.json: {0}")]
    Summary(#[from] serde_json::Error),
}

impl RunError {
    fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.to_path_buf();
        move |source| Self::Io { what, path, source }
    }
}

type Result<T, E = RunError> = std::result::Result<T, E>;

/// Which part of a run this launcher runs, and how.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// The directory of the experiment file: its relative `plant.params` and `model.params`
    /// are read from there. Default: the current directory.
    pub experiment_dir: Option<PathBuf>,
    /// Serve the run's live view (the plant's host: where the recorder is).
    pub live: Option<LiveConfig>,
    /// Run only this host's part of an experiment with `[hosts]` (`xneck run --host`); default:
    /// every host's part on this machine, each in its own iceoryx2 domain.
    pub host: Option<String>,
    /// The run's id; default a new one. A host other than the plant's joins the run the plant's
    /// host printed.
    pub run_id: Option<String>,
    /// The gateway executable of a split run; default `xneck-gateway` beside the `xneck`
    /// executable.
    pub gateway: Option<PathBuf>,
    /// Fail the launcher itself at this stage of the run (the run guard's tests); default none.
    pub inject: Option<InjectedFault>,
    /// The processes print every event on stderr, not only warnings and errors.
    pub verbose: bool,
}

/// A failure of the launcher itself, injected at one stage of a run, to show that every path
/// after the first spawn stops every child, joins the recorder, removes the run's shared memory
/// and writes a failed `summary.json` with the cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum InjectedFault {
    /// A set-up step after the first process is spawned fails.
    SetupAfterSpawn,
    /// Spawning the last process fails.
    Spawn,
    /// The processes never report ready (the ready time-out passes at once).
    ReadyTimeout,
    /// The recorder fails while the run goes on.
    Recorder,
    /// The launcher panics while it supervises the run.
    Panic,
}

/// What a run tells the one who started it, as it goes (`xneck run` draws a progress bar from
/// it). Every method has a default that ignores the news; `()` ignores everything.
pub trait RunObserver {
    /// The run is set up and its processes are about to start.
    fn started(&mut self, _run: &RunStarted) {}
    /// The plant's progress, about five times a second (the plant's host only).
    fn progress(&mut self, _progress: &RunProgress) {}
    /// Every process has ended; the record is being finished.
    fn ended(&mut self) {}
}

impl RunObserver for () {}

/// A run about to start its processes.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStarted {
    /// The run id.
    pub run_id: String,
    /// Where it records (`results/<run-id>`).
    pub out: PathBuf,
    /// The experiment in a few words: name, pacing, rate, duration, hosts, source.
    pub description: String,
    /// The live view's address (`ws://…`), when it serves one.
    pub live_url: Option<String>,
    /// The run waits for a live-view client to subscribe before it starts.
    pub waits_for_live_client: bool,
    /// Simulated seconds the plant runs.
    pub duration_s: f64,
}

/// How far the plant of a running run is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunProgress {
    /// Simulated time of the newest recorded state (s).
    pub sim_time_s: f64,
    /// The run's simulated duration (s).
    pub duration_s: f64,
    /// States recorded so far.
    pub states: u64,
    /// Deadline misses the plant reported so far.
    pub deadline_misses: u64,
}

/// Launches, supervises and records one run of `experiment` under `results/<run-id>/`; returns
/// that directory and the summary written there. A failed process, and a failure of the launcher
/// after the first process started, are in the summary (outcome `failed`, with the cause), not an
/// error. The processes are this executable's hidden subcommands.
pub fn execute(
    experiment: Experiment,
    source: &str,
    results: &Path,
    options: RunOptions,
    observer: &mut dyn RunObserver,
) -> Result<(PathBuf, RunSummary)> {
    let executable =
        std::env::current_exe().map_err(RunError::io("finding", Path::new("this executable")))?;
    execute_with(&executable, experiment, source, results, options, observer)
}

/// The parts of a run this launcher starts: the hosts' iceoryx2 domains (`None`: the one default
/// domain of a run without `[hosts]`), and the plant's host's.
fn parts_here(experiment: &Experiment, host: Option<&str>) -> Result<(Vec<Option<String>>, Option<String>)> {
    let Some(placement) = experiment.placement()? else {
        if let Some(host) = host {
            let rule = "the experiment has no [hosts] (it runs on one host)".to_string();
            return Err(RunError::Host { host: host.to_string(), rule });
        }
        return Ok((vec![None], None));
    };
    let plant = Some(placement.plant_host().to_string());
    let hosts: Vec<String> = placement.hosts().map(str::to_string).collect();
    match host {
        None => Ok((hosts.into_iter().map(Some).collect(), plant)),
        Some(h) if hosts.iter().any(|x| x == h) => Ok((vec![Some(h.to_string())], plant)),
        Some(h) => Err(RunError::Host {
            host: h.to_string(),
            rule: format!("not a host of the experiment ({})", hosts.join(", ")),
        }),
    }
}

/// The gateway executable: `explicit`, or `xneck-gateway` beside `executable`.
fn gateway_executable(explicit: Option<&Path>, executable: &Path) -> Result<PathBuf> {
    let path = match explicit {
        Some(p) => p.to_path_buf(),
        None => executable.with_file_name(GATEWAY_EXECUTABLE),
    };
    match path.is_file() {
        true => Ok(path),
        false => Err(RunError::GatewayMissing { path }),
    }
}

/// What a run has started that must be stopped or removed on every way out: the children, the
/// handshake, the recorder thread, the run's shared memory in each of its domains. Its `Drop` does
/// all of it, so even a panic in the launcher's own ending leaves nothing behind; the normal
/// ending calls the same steps in order and keeps what they return for the summary.
struct RunGuard {
    children: Vec<Supervised>,
    conductor: Option<Conductor>,
    relay: Option<FaultRelay>,
    recorder: Option<RecorderThread>,
    domains: Vec<RunServices>,
}

impl RunGuard {
    /// Every child still running gets the stop message, then SIGTERM after 2 s, then SIGKILL
    /// after 2 s more; returns once every child is reaped.
    fn stop_children(&mut self) {
        if self.children.iter().any(|c| c.status.is_none())
            && let Some(conductor) = self.conductor.as_mut()
        {
            let _ = conductor.stop();
        }
        shut_down(&mut self.children);
    }

    /// Joins the recorder (after the processes: their linger lets it drain every stream first).
    fn finish_recorder(&mut self) -> Option<Result<RecordSummary, xneck_record::RecorderError>> {
        self.recorder.take().map(RecorderThread::finish)
    }

    /// Removes the run's shared memory; returns what could not be removed.
    fn remove_files(&mut self) -> Vec<PathBuf> {
        self.conductor = None;
        self.relay = None;
        self.domains.drain(..).flat_map(|run| finish_run(&run)).collect()
    }
}

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.stop_children();
        drop(self.finish_recorder());
        self.remove_files();
    }
}

/// [`execute`] with the processes started from `executable` (an `xneck` binary), for callers
/// that are not `xneck` themselves (tests, other tools). The children are spawned from the
/// calling thread, whose end is their parent's death (they stop on it): call it from a thread
/// that lives as long as the run.
pub fn execute_with(
    executable: &Path,
    experiment: Experiment,
    source: &str,
    results: &Path,
    options: RunOptions,
    observer: &mut dyn RunObserver,
) -> Result<(PathBuf, RunSummary)> {
    experiment.validate()?;
    // Once, before anything starts: every process of a role gets this set.
    let params = experiment.role_params(options.experiment_dir.as_deref().unwrap_or(Path::new(".")))?;
    let (domains, plant_domain) = parts_here(&experiment, options.host.as_deref())?;
    // The plant's host conducts the run: the handshake of every role, the recorder, the record.
    let conducts = domains.contains(&plant_domain);
    let gateway = match plant_domain {
        Some(_) => Some(gateway_executable(options.gateway.as_deref(), executable)?),
        None => None,
    };
    let run_id = match &options.run_id {
        Some(id) => id.clone(),
        None if conducts => {
            let stamp =
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
            format!("{}-{}-{}", experiment.name, stamp.as_secs(), std::process::id())
        }
        None => {
            return Err(RunError::Host {
                host: options.host.clone().unwrap_or_default(),
                rule: format!(
                    "give --run-id, the run id the plant's host ({}) printed",
                    plant_domain.as_deref().unwrap_or_default()
                ),
            });
        }
    };
    let services = RunServices::new(&run_id)?.in_domain(plant_domain.as_deref())?;
    let domain_services = domains
        .iter()
        .map(|d| -> Result<RunServices> { Ok(RunServices::new(&run_id)?.in_domain(d.as_deref())?) })
        .collect::<Result<Vec<_>>>()?;
    // A node being created looks dead for a moment (milliseconds): 2 s is far past that.
    let stale_runs_cleaned = clean_stale_runs(Duration::from_secs(2));
    for id in &stale_runs_cleaned {
        tracing::info!(run = %id, "cleaned the shared memory left by a crashed run");
    }
    let out = results.join(&run_id);
    std::fs::create_dir_all(&out).map_err(RunError::io("creating", &out))?;
    let _log = xneck_runtime::logging::log_run(&out.join("logs"), "launcher", Some(&run_id)).ok();
    write_params(&params, &out)?;
    let plant_config = experiment.plant_config();
    let target = tracked_target(&experiment)?;
    let mut launches = Vec::new();
    for domain in &domains {
        launches.extend(experiment.launches_on(domain.as_deref(), &run_id)?);
    }
    let stop = StopFlag::on_termination_signals()?;
    let live = options.live.clone().filter(|_| conducts);
    let mut guard = RunGuard {
        children: Vec::new(),
        conductor: None,
        relay: None,
        recorder: None,
        domains: domain_services,
    };
    guard.recorder = conducts
        .then(|| {
            RecorderThread::start(
                &services,
                &out,
                RecorderConfig {
                    nominal_period: (plant_config.pacing == Pacing::RealTime)
                        .then(|| Duration::from_secs_f64(1.0 / plant_config.rate_hz)),
                    tool_target_m: (experiment.kind == ExperimentKind::FlexibleLoad)
                        .then_some(experiment.tool_move.target_m),
                    target: target.clone(),
                    live: live.clone(),
                    fail_after: (options.inject == Some(InjectedFault::Recorder))
                        .then_some(Duration::from_millis(300)),
                    ..RecorderConfig::default()
                },
            )
        })
        .transpose()?;
    // Before the processes: no Ready may be missed.
    guard.conductor = conducts.then(|| Conductor::new(&services)).transpose()?;
    // Another host's launcher speaks for its processes that die without a word.
    guard.relay = match (conducts, domains.as_slice()) {
        (false, [domain]) => {
            Some(FaultRelay::new(&RunServices::new(&run_id)?.in_domain(domain.as_deref())?)?)
        }
        _ => None,
    };
    let hosts_note = match &options.host {
        Some(h) => format!(", host {h} of {}", experiment.hosts.len()),
        None if plant_domain.is_some() => format!(", {} hosts on this machine", experiment.hosts.len()),
        None => String::new(),
    };
    let live_handle = guard.recorder.as_ref().and_then(RecorderThread::live).cloned();
    observer.started(&RunStarted {
        run_id: run_id.clone(),
        out: out.clone(),
        description: format!(
            "{} ({:?}, {} Hz, {} s{hosts_note}) from {source}",
            experiment.name, plant_config.pacing, plant_config.rate_hz, plant_config.duration_s
        ),
        live_url: live_handle.as_ref().map(|h| h.url()),
        waits_for_live_client: live_handle.is_some() && live.as_ref().is_some_and(|l| l.wait_for_client),
        duration_s: plant_config.duration_s,
    });
    if let Some(handle) = &live_handle
        && live.as_ref().is_some_and(|l| l.wait_for_client)
        && !handle.wait_for_subscriber(|| stop.is_set())
    {
        drop(guard);
        return Err(RunError::NoLiveClient);
    }
    let programs = Programs { xneck: executable, gateway: gateway.as_deref(), verbose: options.verbose };
    let steal_clock = crate::steal::StealClock::now();
    let conducted = {
        let setting = Conduct {
            programs: &programs,
            experiment: &experiment,
            launches: &launches,
            out: &out,
            run_id: &run_id,
            plant: &plant_config,
            stop: &stop,
            inject: options.inject,
        };
        // A panic of the launcher while the run goes on ends the run as any failure does.
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| setting.run(&mut guard, observer)))
            .unwrap_or_else(|panic| Err(RunError::Panicked(panic_text(&*panic).to_string())))
    };
    let (failed, mut error) = match conducted {
        Ok(Conducted { failed, error }) => (failed, error),
        Err(e) => {
            tracing::error!("{e}: stopping the run");
            (None, Some(e.to_string()))
        }
    };
    guard.stop_children();
    observer.ended();
    let host_steal = steal_clock.and_then(|clock| clock.since());
    if let Some(name) = failed
        && error.is_none()
    {
        error = Some(format!("the {name} process exited with an error"));
    }
    let faults: Vec<ReportedFault> = guard
        .conductor
        .as_mut()
        .map(|c| c.faults().iter().map(|&(role, cause)| ReportedFault { role, cause }).collect())
        .unwrap_or_default();
    for f in &faults {
        tracing::warn!(role = %f.role, cause = %f.cause, "a process reported a fault");
    }
    let record = match guard.finish_recorder() {
        Some(Ok(record)) => Some(record),
        Some(Err(e)) => {
            tracing::error!("recorder: {e}");
            error.get_or_insert_with(|| format!("recorder: {e}"));
            None
        }
        None => None,
    };
    let leftover_files = guard.remove_files();
    let processes: Vec<ProcessOutcome> = guard
        .children
        .iter()
        .zip(&launches)
        .map(|(c, launch)| {
            let status = c.status.expect("every child is reaped");
            ProcessOutcome {
                name: c.role,
                host: launch.ipc_domain.clone(),
                exit: status.to_string(),
                success: status.success(),
                cpu_user_s: c.cpu_s[0],
                cpu_system_s: c.cpu_s[1],
                restarts: c.restarts,
                earlier_exits: c.earlier_exits.clone(),
                report: read_report(&c.report_path, c.role, &experiment),
            }
        })
        .collect();
    let outcome = match (failed.is_some() || error.is_some(), stop.is_set()) {
        (true, _) => RunOutcome::Failed,
        (false, true) => RunOutcome::Interrupted,
        (false, false) => RunOutcome::Completed,
    };
    let published = processes
        .iter()
        .find(|p| p.name == ProcessRole::Plant)
        .and_then(|p| p.report.as_ref())
        .and_then(ProcessReport::states_published);
    // The plant's state stream: joint states of the arm, load states of the flexible load.
    let state_stream = match experiment.kind {
        ExperimentKind::FlexibleLoad => "flexible_state",
        _ => "joint_state",
    };
    let record_complete = record
        .as_ref()
        .is_some_and(|r| r.complete && r.streams.get(state_stream).map(|s| s.samples) == published);
    let summary = RunSummary {
        run_id,
        hosts: domains.into_iter().flatten().collect(),
        experiment,
        params: params.record(),
        outcome,
        failed_process: failed,
        error,
        faults,
        processes,
        leftover_files,
        stale_runs_cleaned,
        record_complete,
        record,
        host_steal,
    };
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?).map_err(RunError::io("writing", &path))?;
    Ok((out, summary))
}

/// What the run's tracking figures follow: the controlled output, or with `[inversion]` its
/// target y = T·α, the controlled row q = J·α apart; nothing in an open-loop run.
fn tracked_target(experiment: &Experiment) -> Result<TrackedTarget> {
    if experiment.kind == ExperimentKind::OpenLoop {
        return Ok(TrackedTarget::Untracked);
    }
    let Some(inversion) = &experiment.inversion else {
        return Ok(TrackedTarget::Controlled { name: experiment.controller.output.to_string() });
    };
    let row = with_joints!(experiment.plant.joints, N => {
        inversion.target_row::<N>().map(|row| row.iter().copied().collect::<Vec<f64>>())
    })
    .map_err(ExperimentError::Inversion)?;
    Ok(TrackedTarget::ByRow {
        name: inversion.target.clone(),
        row,
        controlled: format!("q = J·α (via {})", inversion.via),
    })
}

/// Writes each role's resolved set into the run directory, where its processes read it.
fn write_params(params: &ResolvedRoles, out: &Path) -> Result<()> {
    for role in [ParamsRole::Plant, ParamsRole::Model] {
        let path = out.join(role.file_name());
        std::fs::write(&path, params.of(role).toml()).map_err(RunError::io("writing", &path))?;
    }
    Ok(())
}

/// A panic's message, when it has one.
fn panic_text(panic: &(dyn std::any::Any + Send)) -> &str {
    panic
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| panic.downcast_ref::<String>().map(String::as_str))
        .unwrap_or("")
}

/// What the conduct of a run needs, set up before its first process starts.
struct Conduct<'a> {
    programs: &'a Programs<'a>,
    experiment: &'a Experiment,
    launches: &'a [Launch],
    out: &'a Path,
    run_id: &'a str,
    plant: &'a PlantConfig,
    stop: &'a StopFlag,
    inject: Option<InjectedFault>,
}

/// How a run's conduct ended, when the launcher itself did not fail.
struct Conducted {
    /// The first process that failed or never got ready.
    failed: Option<ProcessRole>,
    /// What went wrong, when the handshake did.
    error: Option<String>,
}

impl Conduct<'_> {
    /// Spawns every process into `guard`, waits until all are ready, starts and supervises them.
    /// An error is a failure of the launcher; the caller stops whatever `guard` holds.
    fn run(&self, guard: &mut RunGuard, observer: &mut dyn RunObserver) -> Result<Conducted> {
        let last = self.launches.len().saturating_sub(1);
        for (i, launch) in self.launches.iter().enumerate() {
            let path = self.out.join(format!("{}.toml", launch.file_stem()));
            std::fs::write(&path, &launch.config).map_err(RunError::io("writing", &path))?;
            let programs = match self.inject {
                Some(InjectedFault::Spawn) if i == last && i > 0 => {
                    &Programs { xneck: Path::new("/nonexistent/xneck"), ..*self.programs }
                }
                _ => self.programs,
            };
            guard.children.push(spawn(programs, launch, self.out, self.run_id, &path, self.experiment)?);
            if self.inject == Some(InjectedFault::SetupAfterSpawn) {
                return Err(RunError::Injected("a set-up step after the first spawn failed"));
            }
        }
        let timeout = match self.inject {
            Some(InjectedFault::ReadyTimeout) => Duration::ZERO,
            _ => Duration::from_millis(self.experiment.ready_timeout_ms),
        };
        let RunGuard { children, conductor, relay, recorder, .. } = guard;
        let mut abandon = || {
            reap(children);
            self.stop.is_set() || children.iter().any(|c| c.status.is_some())
        };
        let ready = match conductor.as_mut() {
            Some(conductor) => conductor.wait_ready(&self.experiment.roles(), timeout, &mut abandon),
            None => Ok(()),
        };
        if let Err(e) = ready {
            tracing::warn!("{e}: stopping the run");
            // A process that died while the others waited is the one to name.
            let failed =
                children.iter().find(|c| c.status.is_some_and(|s| !s.success())).map(|c| c.role).or_else(
                    || match &e {
                        xneck_runtime::control::ControlError::NotReady { missing, .. } => {
                            missing.first().copied()
                        }
                        _ => None,
                    },
                );
            return Ok(Conducted { failed, error: Some(e.to_string()) });
        }
        if let Some(conductor) = conductor.as_mut() {
            conductor.start()?;
        }
        let limit = Duration::from_secs_f64(self.plant.duration_s * 20.0 + 60.0)
            + Duration::from_millis(self.experiment.ready_timeout_ms);
        let mut restarter = Restarter {
            programs: self.programs,
            experiment: self.experiment,
            launches: self.launches,
            out: self.out,
            run_id: self.run_id,
            left: self.experiment.max_restarts,
        };
        let mut watch = Supervision {
            conductor: conductor.as_mut(),
            relay: relay.as_mut(),
            recorder: recorder.as_ref(),
            stop: self.stop,
            limit,
            plant: self.plant,
            panic_after: (self.inject == Some(InjectedFault::Panic)).then_some(Duration::from_millis(300)),
        };
        watch.supervise(children, &mut restarter, observer)
    }
}

/// The report a process printed, if it printed one (a process killed early prints none); one
/// that does not parse as its type is named on stderr and left out.
fn read_report(path: &Path, role: ProcessRole, experiment: &Experiment) -> Option<ProcessReport> {
    let text = std::fs::read_to_string(path).ok().filter(|t| !t.trim().is_empty())?;
    ProcessReport::parse(&text, role, experiment)
        .inspect_err(
            |e| tracing::warn!(%role, path = %path.display(), "the process's report does not parse: {e}"),
        )
        .ok()
}

/// The executables a run starts its processes from.
#[derive(Clone, Copy)]
struct Programs<'a> {
    /// `xneck`, whose hidden subcommands are the roles.
    xneck: &'a Path,
    /// `xneck-gateway`, in a run over `[hosts]`.
    gateway: Option<&'a Path>,
    /// Their stderr shows every event.
    verbose: bool,
}

fn spawn(
    programs: &Programs,
    launch: &Launch,
    out: &Path,
    run_id: &str,
    config: &Path,
    experiment: &Experiment,
) -> Result<Supervised> {
    let role = launch.role;
    let report_path = out.join(format!("{}_report.json", launch.file_stem()));
    let stdout = std::fs::File::create(&report_path).map_err(RunError::io("creating", &report_path))?;
    let mut command = match launch.program {
        Program::Xneck(subcommand) => {
            let mut command = Command::new(programs.xneck);
            command.arg(subcommand);
            command
        }
        Program::Gateway => {
            let path =
                programs.gateway.ok_or(RunError::GatewayMissing { path: GATEWAY_EXECUTABLE.into() })?;
            Command::new(path)
        }
    };
    command.arg("--config").arg(config);
    if let Some(role) = launch.params {
        command.arg("--params").arg(out.join(role.file_name()));
    }
    command.env(xneck_runtime::logging::LOG_DIR_ENV, out.join("logs"));
    // Its parent's death is its stop (`stop_with_launcher`): the kernel's signal, and this pid
    // for a launcher that died before the child looked.
    command.env(xneck_runtime::process::PARENT_PID_ENV, std::process::id().to_string());
    if programs.verbose {
        command.env(xneck_runtime::logging::VERBOSE_ENV, "1");
    }
    if launch.supervised {
        let timeout = experiment.ready_timeout_ms.to_string();
        command.args(["--run-id", run_id, "--supervised", "--ready-timeout-ms", &timeout]);
        if let Some(domain) = &launch.ipc_domain {
            command.args(["--ipc-domain", domain]);
        }
    }
    if role == ProcessRole::Controller {
        command.args(["--joints", &experiment.plant.joints.to_string()]);
    }
    let child = command.stdout(Stdio::from(stdout)).stderr(Stdio::inherit()).spawn().map_err(|source| {
        RunError::Io { what: "starting the process", path: command.get_program().into(), source }
    })?;
    Ok(Supervised {
        role,
        child,
        report_path,
        status: None,
        cpu_s: [0.0; 2],
        restarts: 0,
        earlier_exits: Vec::new(),
        failure_handled: false,
    })
}

/// CPU time of the reaped children so far, [user, system] (s).
fn children_cpu_s() -> [f64; 2] {
    use nix::sys::resource::{UsageWho, getrusage};
    getrusage(UsageWho::RUSAGE_CHILDREN).map_or([0.0; 2], |u| {
        let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        [s(u.user_time()), s(u.system_time())]
    })
}

/// Reaps the children that exited (their CPU time is the growth of the reaped children's
/// total across the reap).
fn reap(children: &mut [Supervised]) {
    for c in children.iter_mut().filter(|c| c.status.is_none()) {
        let before = children_cpu_s();
        if let Ok(Some(status)) = c.child.try_wait() {
            let after = children_cpu_s();
            // Summed over the process's lives (a restarted one has several).
            c.cpu_s = [c.cpu_s[0] + after[0] - before[0], c.cpu_s[1] + after[1] - before[1]];
            c.status = Some(status);
        }
    }
}

/// The first reaped child whose failure has not been acted on yet, marked as acted on.
fn next_failure(children: &mut [Supervised]) -> Option<usize> {
    let i = children.iter().position(|c| !c.failure_handled && c.status.is_some_and(|s| !s.success()))?;
    children[i].failure_handled = true;
    Some(i)
}

/// How often the observer hears of the plant's progress.
const PROGRESS_EVERY: Duration = Duration::from_millis(200);

/// What [`Supervision::supervise`] watches besides the children.
struct Supervision<'a> {
    /// The run's handshake, on the plant's host; `None` on another host of a split run, whose
    /// processes end on the Stop that crosses from the plant's host.
    conductor: Option<&'a mut Conductor>,
    /// On another host of a split run: reports its processes killed by a signal.
    relay: Option<&'a mut FaultRelay>,
    /// The recorder (the plant's host): its progress is shown, and its early end fails the run.
    recorder: Option<&'a RecorderThread>,
    stop: &'a StopFlag,
    limit: Duration,
    plant: &'a PlantConfig,
    /// Panic this long after the start (an injected fault of the launcher).
    panic_after: Option<Duration>,
}

impl Supervision<'_> {
    /// Waits for every child. On the plant's host the end of the plant's run, the first failure
    /// (of a child, or a Fault from a process of another host), a Ctrl-C, or the time limit
    /// stops the others: the stop message, then SIGTERM after 2 s, then SIGKILL after 2 s more;
    /// on another host only a Ctrl-C or the time limit does (with SIGTERM), and a child killed
    /// by a signal is reported on the status stream. A recorder that ends early stops the run
    /// too. Tells `observer` the progress meanwhile. Returns the first failed process.
    fn supervise(
        &mut self,
        children: &mut [Supervised],
        restarter: &mut Restarter,
        observer: &mut dyn RunObserver,
    ) -> Result<Conducted> {
        let started = Instant::now();
        let mut failed = None;
        let mut error = None;
        let mut stopping_since: Option<Instant> = None;
        let mut shown = Instant::now();
        loop {
            if self.panic_after.is_some_and(|after| started.elapsed() > after) {
                panic!("injected: the launcher panics while it supervises the run");
            }
            reap(children);
            // Failures while stopping (a process killed by the escalation) are not the run's.
            while let Some(i) = next_failure(children)
                && stopping_since.is_none()
            {
                let role = children[i].role;
                let restarted = match self.conductor.as_deref_mut() {
                    Some(conductor) => restarter.restart(children, i, conductor, self.stop),
                    None => false,
                };
                if !restarted {
                    tracing::warn!(%role, "the process exited with an error: stopping the others");
                    failed = Some(role);
                    // Killed, it could not send its Fault: the plant's host must hear of it.
                    if let Some(relay) = self.relay.as_deref_mut()
                        && children[i].status.is_some_and(|s| s.signal().is_some())
                        && let Err(e) = relay.report(role, FaultCause::Killed)
                    {
                        tracing::warn!(%role, "reporting the killed process to the plant's host: {e}");
                    }
                    break;
                }
            }
            // A process of another host failed (its Fault, or its launcher's for it).
            if failed.is_none()
                && stopping_since.is_none()
                && let Some(conductor) = self.conductor.as_deref_mut()
                && let Some(&(role, cause)) =
                    conductor.faults().iter().find(|(role, _)| children.iter().all(|c| c.role != *role))
            {
                tracing::warn!(%role, %cause, "a process of another host failed: stopping the run");
                failed = Some(role);
            }
            // The recorder ends only when told to: an early end is its failure (the cause comes
            // with its join).
            if error.is_none()
                && stopping_since.is_none()
                && self.recorder.is_some_and(RecorderThread::has_ended)
            {
                tracing::error!("the recorder stopped: stopping the run");
                error = Some("the recorder stopped during the run".to_string());
            }
            if children.iter().all(|c| c.status.is_some()) {
                return Ok(Conducted { failed, error });
            }
            // The plant's end is the run's end (a device behind a bridge ends first; the bridge
            // notices its silence and ends after it).
            let plant_finished = children.iter().any(|c| c.role == ProcessRole::Plant && c.status.is_some());
            let conducted_end =
                self.conductor.is_some() && (plant_finished || failed.is_some() || error.is_some());
            if stopping_since.is_none()
                && (conducted_end || self.stop.is_set() || started.elapsed() > self.limit)
            {
                stopping_since = Some(Instant::now());
                match self.conductor.as_deref_mut() {
                    Some(conductor) => drop(conductor.stop()),
                    None => signal_all(children, nix::sys::signal::Signal::SIGTERM),
                }
            }
            match stopping_since.map(|t| t.elapsed()) {
                Some(t) if t > Duration::from_secs(4) => {
                    signal_all(children, nix::sys::signal::Signal::SIGKILL)
                }
                Some(t) if t > Duration::from_secs(2) => {
                    signal_all(children, nix::sys::signal::Signal::SIGTERM)
                }
                _ => {}
            }
            if let Some(recorder) = self.recorder
                && shown.elapsed() >= PROGRESS_EVERY
            {
                shown = Instant::now();
                let progress = recorder.progress();
                observer.progress(&RunProgress {
                    sim_time_s: progress.sim_time_s(),
                    duration_s: self.plant.duration_s,
                    states: progress.states(),
                    deadline_misses: progress.deadline_misses(),
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Starts a dead controller or shaper again, per the experiment's restart policy.
struct Restarter<'a> {
    programs: &'a Programs<'a>,
    experiment: &'a Experiment,
    launches: &'a [Launch],
    out: &'a Path,
    run_id: &'a str,
    left: u32,
}

impl Restarter<'_> {
    /// Restarts `children[index]` (just reaped, failed) and starts it once it is ready; false if
    /// the policy does not allow it or the new process does not get ready: within the ready
    /// time-out, before a Ctrl-C (`stop`), the plant's end or its own death.
    fn restart(
        &mut self,
        children: &mut [Supervised],
        index: usize,
        conductor: &mut Conductor,
        stop: &StopFlag,
    ) -> bool {
        let child = &mut children[index];
        let restartable = matches!(child.role, ProcessRole::Controller | ProcessRole::Shaper);
        if self.experiment.restart != RestartPolicy::OnFailure || self.left == 0 || !restartable {
            return false;
        }
        let Some(launch) = self.launches.iter().find(|l| l.role == child.role) else { return false };
        let exit = child.status.map(|s| s.to_string()).unwrap_or_default();
        let config = self.out.join(format!("{}.toml", launch.file_stem()));
        let Ok(new) = spawn(self.programs, launch, self.out, self.run_id, &config, self.experiment) else {
            return false;
        };
        self.left -= 1;
        tracing::warn!(role = %child.role, exit, restarts_left = self.left, "process died: restarted");
        child.earlier_exits.push(exit);
        child.restarts += 1;
        child.child = new.child;
        child.status = None;
        child.failure_handled = false;
        let role = child.role;
        let timeout = Duration::from_millis(self.experiment.ready_timeout_ms);
        // The others run on meanwhile (the plant's watchdog holds safe tensions); a second
        // start message is ignored by the processes already running.
        let abandon = || restart_abandoned(children, index, stop);
        conductor.wait_ready(&[role], timeout, abandon).is_ok() && conductor.start().is_ok()
    }
}

/// Whether the ready-wait of the restarted `children[index]` should give up: Ctrl-C, the plant
/// ended (the run is over), or the restarted process died again. Reaps the children.
fn restart_abandoned(children: &mut [Supervised], index: usize, stop: &StopFlag) -> bool {
    reap(children);
    stop.is_set()
        || children[index].status.is_some()
        || children.iter().any(|c| c.role == ProcessRole::Plant && c.status.is_some())
}

/// Stops every child still running (after a failed start) and reaps them.
fn shut_down(children: &mut [Supervised]) {
    let since = Instant::now();
    while children.iter().any(|c| c.status.is_none()) {
        reap(children);
        if since.elapsed() > Duration::from_secs(4) {
            signal_all(children, nix::sys::signal::Signal::SIGKILL);
        } else if since.elapsed() > Duration::from_secs(2) {
            signal_all(children, nix::sys::signal::Signal::SIGTERM);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn signal_all(children: &[Supervised], signal: nix::sys::signal::Signal) {
    for c in children.iter().filter(|c| c.status.is_none()) {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(c.child.id() as i32), signal);
    }
}

/// One reader's waiting in a few words: strategy, where its samples were found, and what `auto`
/// measured (e.g. `auto (97 % spun, 2 % woken; wake-ups 23 µs late, fell back 0×)`).
fn wait_text(w: &WaitReport) -> String {
    let total = (w.ready + w.spun + w.woken).max(1) as f64;
    let share = |n: u64| n as f64 / total * 100.0;
    let mut text =
        format!("{} ({:.0} % spun, {:.0} % woken", w.strategy.name(), share(w.spun), share(w.woken));
    if let Some(late) = w.auto_wake_late_us {
        text.push_str(&format!("; wake-ups {late:.0} µs late, fell back {}×", w.auto_fallbacks));
    }
    text.push(')');
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::DEFAULT_EXPERIMENT;
    use xneck_runtime::gateway::{Direction, Dropped, Refused, Stream, StreamReport, ZenohTransport};

    fn outcome(name: ProcessRole, report: ProcessReport) -> ProcessOutcome {
        ProcessOutcome {
            name,
            host: Some("robot".into()),
            exit: "exit status: 0".into(),
            success: true,
            cpu_user_s: 0.125,
            cpu_system_s: 0.0625,
            restarts: 1,
            earlier_exits: vec!["signal: 9 (SIGKILL)".into()],
            report: Some(report),
        }
    }

    /// A summary with every kind of report and some of every field.
    fn summary() -> RunSummary {
        let realtime = RealtimeGranted {
            cpu: Some(1),
            memory_locked: true,
            fifo_priority: None,
            max_wakeup_latency_us: None,
            idle_poller_cpu: Some(1),
            warnings: vec!["no".into()],
        };
        let plant = PlantReport {
            states_published: 3001,
            deadline_misses: 9,
            stalls: 1,
            stall_misses: 7,
            longest_miss_run: 7,
            late_states: 3,
            final_alpha_rad: vec![0.1, -0.2],
            first_fault_seq: Some(17),
            realtime: realtime.clone(),
            ..PlantReport::default()
        };
        let bridge = BridgeReport {
            fault: Some(xneck_bridge::bridge::BridgeFault::ControllerSilent { state_seq: 4 }),
            ..BridgeReport::default()
        };
        RunSummary {
            run_id: "default-1-2".into(),
            hosts: vec!["robot".into()],
            experiment: Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap(),
            params: Experiment::default().role_params(Path::new(".")).unwrap().record(),
            outcome: RunOutcome::Failed,
            failed_process: Some(ProcessRole::Controller),
            error: Some("the controller process exited with an error".into()),
            faults: vec![ReportedFault { role: ProcessRole::Controller, cause: FaultCause::Timeout }],
            processes: vec![
                outcome(ProcessRole::Plant, ProcessReport::Plant(plant)),
                outcome(ProcessRole::Plant, ProcessReport::FlexiblePlant(FlexiblePlantReport::default())),
                outcome(ProcessRole::Plant, ProcessReport::Bridge(bridge)),
                outcome(ProcessRole::Controller, ProcessReport::Controller(ControllerReport::default())),
                outcome(
                    ProcessRole::Shaper,
                    ProcessReport::Shaper(ShaperReport {
                        settle_time_s: Some(1.5),
                        ..ShaperReport::default()
                    }),
                ),
                outcome(ProcessRole::Device, ProcessReport::FakeDevice(FakeDeviceReport::default())),
                outcome(
                    ProcessRole::Gateway,
                    ProcessReport::Gateway(GatewayReport {
                        run_id: "default-1-2".into(),
                        ipc_domain: Some("robot".into()),
                        link_wait_ms: 12.5,
                        ended_by: "the run's stop".into(),
                        streams: vec![StreamReport {
                            stream: Stream::TensionCommand,
                            direction: Direction::Import,
                            key: "xneck/default-1-2/arm/tension".into(),
                            forwarded: 2998,
                            refused: Refused::default(),
                            dropped: Dropped { link: 2, queue_full: 1, ..Dropped::default() },
                        }],
                        zenoh_transport: ZenohTransport::LowLatency,
                        realtime: RealtimeGranted::default(),
                        zenoh_realtime: RealtimeGranted::default(),
                    }),
                ),
            ],
            leftover_files: vec!["/dev/shm/x".into()],
            stale_runs_cleaned: vec!["old-1-1".into()],
            record_complete: false,
            record: None,
            host_steal: Some(crate::steal::HostSteal { wall_s: 6.4, per_cpu_ms: vec![10.0, 30.0] }),
        }
    }

    #[test]
    fn the_end_of_run_names_the_hosts_steal_per_cpu_the_plants_stalls_and_its_late_states() {
        let text = summary().human(Path::new("/results/default-1-2"));
        let line = text.lines().find(|l| l.starts_with("host steal")).unwrap_or_default();
        assert!(line.ends_with("cpu0 10 ms, cpu1 30 ms of 6.4 s (0.31 %)"), "{text}");
        let stalls = text.lines().find(|l| l.starts_with("stalls")).unwrap_or_default();
        assert!(
            stalls.ends_with("1 runs of misses lasting ≥ 1 ms (7 of the misses; longest run 7 ticks)"),
            "{text}"
        );
        let late = text.lines().find(|l| l.starts_with("plant late")).unwrap_or_default();
        assert!(
            late.ends_with(
                "3 of 3001 states published over half a period after their tick (its CPU was taken)"
            ),
            "{text}"
        );
        let losses = text.lines().find(|l| l.starts_with("gateway losses")).unwrap_or_default();
        assert!(
            losses.ends_with(
                "robot tension-command 2 lost on the link, robot tension-command 1 import queue full"
            ),
            "{text}"
        );
        let quiet = RunSummary { host_steal: None, ..summary() }.human(Path::new("/r"));
        assert!(!quiet.contains("host steal"), "no line where /proc/stat could not be read");
    }

    #[test]
    fn the_summary_reads_back_equal_with_each_report_as_its_type() {
        let summary = summary();
        let text = serde_json::to_string_pretty(&summary).unwrap();
        let back: RunSummary = serde_json::from_str(&text).unwrap();
        assert_eq!(back, summary);
        // Today's key layout and names.
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(value["outcome"], "failed");
        assert_eq!(value["failed_process"], "controller");
        assert_eq!(value["processes"][0]["name"], "plant");
        assert_eq!(value["processes"][0]["report"]["states_published"], 3001);
        assert_eq!(value["faults"][0]["cause"], "timeout");
        assert_eq!(value["experiment"]["controller"]["output"], "alpha2");
    }

    #[test]
    fn the_summary_validates_against_its_schema() {
        let schema = serde_json::to_value(summary_schema()).unwrap();
        let validator = jsonschema::validator_for(&schema).unwrap();
        let value = serde_json::to_value(summary()).unwrap();
        assert!(
            validator.is_valid(&value),
            "{:?}",
            validator.iter_errors(&value).map(|e| e.to_string()).collect::<Vec<_>>()
        );
        let mut bad = value.clone();
        bad["outcome"] = "crashed".into();
        assert!(!validator.is_valid(&bad));
        let mut bad = value;
        bad["processes"][3]["report"]["colour"] = 1.into();
        assert!(!validator.is_valid(&bad), "an unknown report field is refused");
    }

    #[test]
    fn each_report_parses_as_its_role_and_experiment_say() {
        let mut experiment = Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap();
        let plant = serde_json::to_string(&PlantReport::default()).unwrap();
        assert!(matches!(
            ProcessReport::parse(&plant, ProcessRole::Plant, &experiment),
            Ok(ProcessReport::Plant(_))
        ));
        assert!(ProcessReport::parse(&plant, ProcessRole::Controller, &experiment).is_err());
        experiment.plant.kind = PlantKind::Udp;
        let bridge = serde_json::to_string(&BridgeReport::default()).unwrap();
        assert!(matches!(
            ProcessReport::parse(&bridge, ProcessRole::Plant, &experiment),
            Ok(ProcessReport::Bridge(_))
        ));
    }

    fn supervised(role: ProcessRole, command: &str) -> Supervised {
        Supervised {
            role,
            child: Command::new("sh").args(["-c", command]).spawn().unwrap(),
            report_path: PathBuf::new(),
            status: None,
            cpu_s: [0.0; 2],
            restarts: 0,
            earlier_exits: Vec::new(),
            failure_handled: false,
        }
    }

    fn wait_reaped(children: &mut [Supervised], index: usize) {
        while children[index].status.is_none() {
            reap(children);
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn end(mut children: Vec<Supervised>) {
        for c in &mut children {
            let _ = c.child.kill();
            let _ = c.child.wait();
        }
    }

    #[test]
    fn a_restart_gives_up_on_ctrl_c_the_plant_end_or_its_own_death() {
        let stop = StopFlag::never();
        let mut children = vec![
            supervised(ProcessRole::Plant, "exec sleep 30"),
            supervised(ProcessRole::Controller, "exec sleep 30"),
        ];
        assert!(!restart_abandoned(&mut children, 1, &stop));
        stop.set();
        assert!(restart_abandoned(&mut children, 1, &stop), "Ctrl-C");
        end(children);

        let stop = StopFlag::never();
        let mut children = vec![
            supervised(ProcessRole::Plant, "exec sleep 30"),
            supervised(ProcessRole::Controller, "exit 3"),
        ];
        wait_reaped(&mut children, 1);
        assert!(restart_abandoned(&mut children, 1, &stop), "the restarted process died");
        end(children);
        let mut children = vec![
            supervised(ProcessRole::Plant, "exit 0"),
            supervised(ProcessRole::Controller, "exec sleep 30"),
        ];
        wait_reaped(&mut children, 0);
        assert!(restart_abandoned(&mut children, 1, &stop), "the plant ended");
        end(children);
    }

    #[test]
    fn each_failure_is_acted_on_once() {
        let mut children = vec![
            supervised(ProcessRole::Plant, "exit 0"),
            supervised(ProcessRole::Controller, "exit 1"),
            supervised(ProcessRole::Shaper, "exit 2"),
        ];
        for i in 0..children.len() {
            wait_reaped(&mut children, i);
        }
        assert_eq!(next_failure(&mut children), Some(1));
        assert_eq!(next_failure(&mut children), Some(2));
        assert_eq!(next_failure(&mut children), None);
    }
}
