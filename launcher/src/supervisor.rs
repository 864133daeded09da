//! The run supervisor: launches the process set of an experiment (plant, controller, shaper,
//! each its own process over iceoryx2), starts it once every port is connected, shows progress,
//! supervises it (restarts, stop on the first failure, Ctrl-C or the plant's end), and writes
//! `results/<run-id>/` with its [`RunSummary`].
//!
//! The processes are the running executable started with hidden subcommands (`__plant`,
//! `__controller`, `__shaper`, ...), so a single `cargo run` builds everything a run needs; the
//! standalone binaries run the same code. A caller other than `xneck` passes the executable that
//! has those subcommands (see [`execute_with`]).

use crate::experiment::{Experiment, ExperimentKind, Launch, RestartPolicy};
use crate::recorder::{RecordProgress, RecordSummary, RecorderConfig, RecorderThread};
use anyhow::{Context, Result};
use serde::Serialize;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use xneck_plant::process::{Pacing, PlantConfig};
use xneck_runtime::control::Conductor;
use xneck_runtime::ipc::{StopFlag, clean_stale_runs, finish_run};
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::services::RunServices;

/// How one process of the run ended.
#[derive(Debug, Serialize)]
pub struct ProcessOutcome {
    /// Role: plant, controller, shaper.
    pub name: &'static str,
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
    pub report: Option<serde_json::Value>,
}

/// `results/<run-id>/summary.json`.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    /// The run id (also the results directory's name).
    pub run_id: String,
    /// The experiment as run, defaults filled in.
    pub experiment: Experiment,
    /// completed, interrupted or failed.
    pub outcome: &'static str,
    /// The first process that failed (or never got ready), if any.
    pub failed_process: Option<&'static str>,
    /// What went wrong, if anything did.
    pub error: Option<String>,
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
}

struct Supervised {
    role: ProcessRole,
    child: Child,
    report_path: PathBuf,
    status: Option<ExitStatus>,
    cpu_s: [f64; 2],
    restarts: u32,
    earlier_exits: Vec<String>,
}

/// Launches, supervises and records one run of `experiment` under `results/<run-id>/`; returns
/// that directory and the summary written there. A failed process is in the summary, not an error.
/// The processes are this executable's hidden subcommands.
pub fn execute(experiment: Experiment, source: &str, results: &Path) -> Result<(PathBuf, RunSummary)> {
    execute_with(&std::env::current_exe()?, experiment, source, results)
}

/// [`execute`] with the processes started from `executable` (an `xneck` binary), for callers
/// that are not `xneck` themselves (tests, other tools).
pub fn execute_with(
    executable: &Path,
    experiment: Experiment,
    source: &str,
    results: &Path,
) -> Result<(PathBuf, RunSummary)> {
    experiment.validate()?;
    let stale_runs_cleaned = clean_stale_runs(Duration::from_secs(10));
    for id in &stale_runs_cleaned {
        eprintln!("cleaned the shared memory left by crashed run {id}");
    }
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let run_id = format!("{}-{stamp}-{}", experiment.name, std::process::id());
    let services = RunServices::new(&run_id)?;
    let out = results.join(&run_id);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let plant_config = experiment.plant_config();
    let launches = experiment.launches()?;
    let stop = StopFlag::on_termination_signals()?;
    let recorder = RecorderThread::start(
        &services,
        &out,
        RecorderConfig {
            nominal_period: (plant_config.pacing == Pacing::RealTime)
                .then(|| Duration::from_secs_f64(1.0 / plant_config.rate_hz)),
            ..RecorderConfig::default()
        },
    )?;
    // Before the processes: no Ready may be missed.
    let mut conductor = Conductor::new(&services)?;
    eprintln!(
        "run {run_id}: {} ({:?}, {} Hz, {} s) from {source}",
        experiment.name, plant_config.pacing, plant_config.rate_hz, plant_config.duration_s
    );
    let mut children = Vec::new();
    for launch in &launches {
        let path = out.join(format!("{}.toml", launch.role));
        std::fs::write(&path, &launch.config)?;
        children.push(spawn(executable, launch, &out, &run_id, &path, &experiment)?);
    }
    let timeout = Duration::from_millis(experiment.ready_timeout_ms);
    let roles: Vec<ProcessRole> = launches.iter().filter(|l| l.supervised).map(|l| l.role).collect();
    let mut error = None;
    let mut abandon = || {
        reap(&mut children);
        stop.is_set() || children.iter().any(|c| c.status.is_some())
    };
    let failed = match conductor.wait_ready(&roles, timeout, &mut abandon) {
        Ok(()) => {
            conductor.start()?;
            let limit = Duration::from_secs_f64(plant_config.duration_s * 20.0 + 60.0);
            let mut restarter = Restarter {
                executable,
                experiment: &experiment,
                launches: &launches,
                out: &out,
                run_id: &run_id,
                left: experiment.max_restarts,
            };
            let progress = recorder.progress();
            supervise(&mut children, &mut conductor, &stop, limit, &progress, &plant_config, &mut restarter)
        }
        Err(e) => {
            eprintln!("{e}: stopping the run");
            // A process that died while the others waited is the one to name.
            let failed = children
                .iter()
                .find(|c| c.status.is_some_and(|s| !s.success()))
                .map(|c| c.role.name())
                .or_else(|| match &e {
                    xneck_runtime::control::ControlError::NotReady { missing, .. } => {
                        missing.first().map(|r| r.name())
                    }
                    _ => None,
                });
            error = Some(e.to_string());
            let _ = conductor.stop();
            shut_down(&mut children);
            failed
        }
    };
    if let Some(name) = failed
        && error.is_none()
    {
        error = Some(format!("the {name} process exited with an error"));
    }
    for (role, code) in conductor.faults() {
        eprintln!("the {role} process reported fault {code}");
    }
    // After the processes: their 100 ms linger lets the recorder drain every stream first.
    let record = match recorder.finish() {
        Ok(record) => Some(record),
        Err(e) => {
            eprintln!("recorder: {e}");
            None
        }
    };
    drop(conductor);
    let leftover_files = finish_run(&services);
    let processes: Vec<ProcessOutcome> = children
        .iter()
        .map(|c| {
            let status = c.status.expect("every child is reaped");
            ProcessOutcome {
                name: c.role.name(),
                exit: status.to_string(),
                success: status.success(),
                cpu_user_s: c.cpu_s[0],
                cpu_system_s: c.cpu_s[1],
                restarts: c.restarts,
                earlier_exits: c.earlier_exits.clone(),
                report: std::fs::read_to_string(&c.report_path)
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok()),
            }
        })
        .collect();
    let outcome = match (failed, stop.is_set()) {
        (Some(_), _) => "failed",
        (None, true) => "interrupted",
        (None, false) => "completed",
    };
    let published = processes
        .iter()
        .find(|p| p.name == "plant")
        .and_then(|p| p.report.as_ref())
        .and_then(|r| r["states_published"].as_u64());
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
        experiment,
        outcome,
        failed_process: failed,
        error,
        processes,
        leftover_files,
        stale_runs_cleaned,
        record_complete,
        record,
    };
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok((out, summary))
}

fn spawn(
    executable: &Path,
    launch: &Launch,
    out: &Path,
    run_id: &str,
    config: &Path,
    experiment: &Experiment,
) -> Result<Supervised> {
    let role = launch.role;
    let report_path = out.join(format!("{role}_report.json"));
    let stdout = std::fs::File::create(&report_path)?;
    let mut command = Command::new(executable);
    command.arg(launch.subcommand).arg("--config").arg(config);
    if launch.supervised {
        let timeout = experiment.ready_timeout_ms.to_string();
        command.args(["--run-id", run_id, "--supervised", "--ready-timeout-ms", &timeout]);
    }
    if role == ProcessRole::Controller {
        command.args(["--joints", &experiment.plant.joints.to_string()]);
    }
    let child = command
        .stdout(Stdio::from(stdout))
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting the {role} process"))?;
    Ok(Supervised {
        role,
        child,
        report_path,
        status: None,
        cpu_s: [0.0; 2],
        restarts: 0,
        earlier_exits: Vec::new(),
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
/// total across the reap); returns the first one that failed in this call.
fn reap(children: &mut [Supervised]) -> Option<ProcessRole> {
    let mut failed = None;
    for c in children.iter_mut().filter(|c| c.status.is_none()) {
        let before = children_cpu_s();
        if let Ok(Some(status)) = c.child.try_wait() {
            let after = children_cpu_s();
            // Summed over the process's lives (a restarted one has several).
            c.cpu_s = [c.cpu_s[0] + after[0] - before[0], c.cpu_s[1] + after[1] - before[1]];
            c.status = Some(status);
            if !status.success() && failed.is_none() {
                failed = Some(c.role);
            }
        }
    }
    failed
}

/// Waits for every child. The end of the plant's run, the first failure, a Ctrl-C, or the time
/// limit stops the others: the stop message, then SIGTERM after 2 s, then
/// SIGKILL after 2 s more. Shows progress meanwhile. Returns the first failed process.
fn supervise(
    children: &mut [Supervised],
    conductor: &mut Conductor,
    stop: &StopFlag,
    limit: Duration,
    progress: &RecordProgress,
    plant: &PlantConfig,
    restarter: &mut Restarter,
) -> Option<&'static str> {
    let started = Instant::now();
    let mut failed = None;
    let mut stopping_since: Option<Instant> = None;
    let mut shown = Progress::new();
    loop {
        if let Some(role) = reap(children)
            && stopping_since.is_none()
        {
            let child = children.iter_mut().find(|c| c.role == role).expect("a reaped child");
            if !restarter.restart(child, conductor) {
                eprintln!("the {role} process exited with an error: stopping the others");
                failed = Some(role.name());
            }
        }
        if children.iter().all(|c| c.status.is_some()) {
            shown.finish();
            return failed;
        }
        // The plant's end is the run's end (a device behind a bridge ends first; the bridge
        // notices its silence and ends after it).
        let plant_finished = children.iter().any(|c| c.role == ProcessRole::Plant && c.status.is_some());
        if stopping_since.is_none()
            && (plant_finished || failed.is_some() || stop.is_set() || started.elapsed() > limit)
        {
            stopping_since = Some(Instant::now());
            let _ = conductor.stop();
        }
        match stopping_since.map(|t| t.elapsed()) {
            Some(t) if t > Duration::from_secs(4) => signal_all(children, nix::sys::signal::Signal::SIGKILL),
            Some(t) if t > Duration::from_secs(2) => signal_all(children, nix::sys::signal::Signal::SIGTERM),
            _ => {}
        }
        shown.show(progress, plant);
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Starts a dead controller or shaper again, per the experiment's restart policy.
struct Restarter<'a> {
    executable: &'a Path,
    experiment: &'a Experiment,
    launches: &'a [Launch],
    out: &'a Path,
    run_id: &'a str,
    left: u32,
}

impl Restarter<'_> {
    /// Restarts `child` (just reaped, failed) and starts it once it is ready; false if the
    /// policy does not allow it or the new process does not get ready.
    fn restart(&mut self, child: &mut Supervised, conductor: &mut Conductor) -> bool {
        let restartable = matches!(child.role, ProcessRole::Controller | ProcessRole::Shaper);
        if self.experiment.restart != RestartPolicy::OnFailure || self.left == 0 || !restartable {
            return false;
        }
        let Some(launch) = self.launches.iter().find(|l| l.role == child.role) else { return false };
        let exit = child.status.map(|s| s.to_string()).unwrap_or_default();
        let config = self.out.join(format!("{}.toml", child.role));
        let Ok(new) = spawn(self.executable, launch, self.out, self.run_id, &config, self.experiment) else {
            return false;
        };
        self.left -= 1;
        eprintln!("the {} process died ({exit}): restarted it ({} left)", child.role, self.left);
        child.earlier_exits.push(exit);
        child.restarts += 1;
        child.child = new.child;
        child.status = None;
        let timeout = Duration::from_millis(self.experiment.ready_timeout_ms);
        // The others run on meanwhile (the plant's watchdog holds safe tensions); a second
        // start message is ignored by the processes already running.
        conductor.wait_ready(&[child.role], timeout, || false).is_ok() && conductor.start().is_ok()
    }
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

/// The progress line on stderr: rewritten in place on a terminal, a line a second otherwise.
struct Progress {
    last: Instant,
    terminal: bool,
    printed: bool,
}

impl Progress {
    fn new() -> Self {
        Self { last: Instant::now(), terminal: std::io::stderr().is_terminal(), printed: false }
    }

    fn show(&mut self, progress: &RecordProgress, plant: &PlantConfig) {
        let every = if self.terminal { Duration::from_millis(200) } else { Duration::from_secs(1) };
        if self.last.elapsed() < every {
            return;
        }
        self.last = Instant::now();
        let line = format!(
            "  t = {:6.2} / {:.2} s   states {:>7}   deadline misses {}",
            progress.sim_time_s(),
            plant.duration_s,
            progress.states(),
            progress.deadline_misses()
        );
        if self.terminal {
            eprint!("\r{line}");
        } else {
            eprintln!("{line}");
        }
        self.printed = true;
    }

    fn finish(&self) {
        if self.terminal && self.printed {
            eprintln!();
        }
    }
}
