//! `xneck run [EXPERIMENT.toml]`: launches the process set (plant and controller, each its own
//! process over iceoryx2), supervises it, stops it cleanly on Ctrl-C, and writes
//! `results/<run-id>/`.
//!
//! The processes are this same executable started with hidden subcommands (`__plant`,
//! `__controller`), so a single `cargo run` builds everything a run needs; the standalone
//! `xneck-plant` and `xneck-controller` binaries run the same code.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use xneck_common::ipc::{StopFlag, WaitStrategy, finish_run};
use xneck_common::services::RunServices;
use xneck_controller::ControllerConfig;
use xneck_controller::process::{ControllerProcessConfig, MoveConfig};
use xneck_launcher::recorder::{RecordSummary, RecorderConfig, RecorderThread};
use xneck_plant::process::{Pacing, PlantConfig};

/// The experiment `xneck run` uses without an argument.
const DEFAULT_EXPERIMENT: &str = include_str!("../../../experiments/default.toml");

/// One experiment file: what each process runs.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Experiment {
    /// Short name; the run id starts with it.
    pub name: String,
    /// How every process waits for its input. Default event.
    pub wait: WaitStrategy,
    /// The plant process.
    pub plant: PlantConfig,
    /// The control law.
    pub controller: ControllerConfig,
    /// The reference move.
    pub reference: MoveConfig,
    /// Real-time settings of the controller process (the plant's are in `[plant.realtime]`).
    pub controller_realtime: xneck_common::realtime::RealtimeOptions,
}

impl Experiment {
    /// Parses and validates; errors name the field.
    pub fn from_toml(text: &str) -> Result<Self> {
        let experiment: Self = toml::from_str(text)?;
        experiment.plant.validate()?;
        experiment.controller.validate()?;
        if experiment.name.is_empty() || RunServices::new(&experiment.name).is_err() {
            bail!("invalid `name` '{}': use 1 to 40 characters from [A-Za-z0-9_-]", experiment.name);
        }
        if experiment.name.len() > 40 {
            bail!("invalid `name`: at most 40 characters (it prefixes the run id)");
        }
        Ok(experiment)
    }
}

/// Options of `xneck run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Experiment file (see experiments/); the embedded default experiment otherwise.
    experiment: Option<PathBuf>,
    /// Parent directory of the run's results.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

/// How one process of the run ended.
#[derive(Debug, Serialize)]
pub struct ProcessOutcome {
    /// Role: plant, controller, shaper.
    pub name: &'static str,
    /// Exit status as the OS reports it.
    pub exit: String,
    /// Exit code 0.
    pub success: bool,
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
    /// The first process that failed, if any.
    pub failed_process: Option<&'static str>,
    /// Every process, in start order.
    pub processes: Vec<ProcessOutcome>,
    /// Shared-memory files of the run still present after every process exited (should be none).
    pub leftover_files: Vec<PathBuf>,
    /// Every joint state the plant published is in the record (recorder gap-free and its count
    /// equal to the plant's `states_published`).
    pub record_complete: bool,
    /// The recorder's summary: streams, sequence gaps, round-trip and jitter statistics, files.
    pub record: Option<RecordSummary>,
}

struct Supervised {
    name: &'static str,
    child: Child,
    report_path: PathBuf,
    status: Option<ExitStatus>,
}

/// Runs one experiment.
pub fn run(args: RunArgs) -> Result<()> {
    let (text, source) = match &args.experiment {
        None => (DEFAULT_EXPERIMENT.to_string(), "embedded default".to_string()),
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.display().to_string(),
        ),
    };
    let experiment = Experiment::from_toml(&text).with_context(|| format!("in experiment {source}"))?;
    let (out, summary) = execute(experiment, &source, &args.results)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    eprintln!("wrote {}", out.join("summary.json").display());
    if let Some(name) = summary.failed_process {
        bail!("process '{name}' failed; see {}", out.display());
    }
    Ok(())
}

/// Launches, supervises and records one run of `experiment` under `results/<run-id>/`; returns
/// that directory and the summary written there. A failed process is in the summary, not an error.
pub fn execute(experiment: Experiment, source: &str, results: &Path) -> Result<(PathBuf, RunSummary)> {
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let run_id = format!("{}-{stamp}-{}", experiment.name, std::process::id());
    let services = RunServices::new(&run_id)?;
    let out = results.join(&run_id);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let plant_config = PlantConfig { wait: experiment.wait, ..experiment.plant.clone() };
    let controller_config = ControllerProcessConfig {
        controller: experiment.controller.clone(),
        reference: experiment.reference,
        wait: experiment.wait,
        realtime: experiment.controller_realtime,
    };
    let plant_toml = out.join("plant.toml");
    let controller_toml = out.join("controller.toml");
    std::fs::write(&plant_toml, toml::to_string(&plant_config)?)?;
    std::fs::write(&controller_toml, toml::to_string(&controller_config)?)?;

    let stop = StopFlag::on_termination_signals()?;
    let recorder = RecorderThread::start(
        &services,
        &out,
        RecorderConfig {
            nominal_period: (plant_config.pacing == Pacing::RealTime)
                .then(|| Duration::from_secs_f64(1.0 / plant_config.rate_hz)),
            wait: experiment.wait,
            ..RecorderConfig::default()
        },
    )?;
    eprintln!(
        "run {run_id}: {} ({:?}, {} Hz, {} s) from {source}",
        experiment.name, plant_config.pacing, plant_config.rate_hz, plant_config.duration_s
    );
    let joints = plant_config.joints.to_string();
    // Inlets before outlets: start the controller first so the plant finds it connected.
    let mut children = vec![
        spawn(
            "controller",
            &out,
            &["__controller", "--run-id", &run_id, "--joints", &joints, "--config", path(&controller_toml)],
        )?,
        spawn("plant", &out, &["__plant", "--run-id", &run_id, "--config", path(&plant_toml)])?,
    ];
    let failed =
        supervise(&mut children, &stop, Duration::from_secs_f64(plant_config.duration_s * 20.0 + 60.0));
    // After the processes: their 100 ms linger lets the recorder drain every stream first.
    let record = match recorder.finish() {
        Ok(record) => Some(record),
        Err(e) => {
            eprintln!("recorder: {e}");
            None
        }
    };
    let leftover_files = finish_run(&services);
    let processes: Vec<ProcessOutcome> = children
        .iter()
        .map(|c| {
            let status = c.status.expect("supervise waits for every child");
            ProcessOutcome {
                name: c.name,
                exit: status.to_string(),
                success: status.success(),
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
    let record_complete = record
        .as_ref()
        .is_some_and(|r| r.complete && r.streams.get("joint_state").map(|s| s.samples) == published);
    let summary = RunSummary {
        run_id,
        experiment,
        outcome,
        failed_process: failed,
        processes,
        leftover_files,
        record_complete,
        record,
    };
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok((out, summary))
}

fn path(p: &Path) -> &str {
    p.to_str().expect("results paths are UTF-8")
}

fn spawn(name: &'static str, out: &Path, args: &[&str]) -> Result<Supervised> {
    let report_path = out.join(format!("{name}_report.json"));
    let stdout = std::fs::File::create(&report_path)?;
    let child = Command::new(std::env::current_exe()?)
        .args(args)
        .stdout(Stdio::from(stdout))
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting the {name} process"))?;
    Ok(Supervised { name, child, report_path, status: None })
}

/// Waits for every child. The end of the plant's run (any child exiting), the first failure, a
/// Ctrl-C, or the time limit stops the others (SIGTERM, then SIGKILL after 2 s). Returns the name
/// of the first failed process.
fn supervise(children: &mut [Supervised], stop: &StopFlag, limit: Duration) -> Option<&'static str> {
    let started = Instant::now();
    let mut failed = None;
    let mut terminating_since: Option<Instant> = None;
    loop {
        for c in children.iter_mut().filter(|c| c.status.is_none()) {
            if let Ok(Some(status)) = c.child.try_wait() {
                c.status = Some(status);
                if !status.success() && failed.is_none() && terminating_since.is_none() {
                    eprintln!("{} exited with {status}: stopping the others", c.name);
                    failed = Some(c.name);
                }
            }
        }
        if children.iter().all(|c| c.status.is_some()) {
            return failed;
        }
        let one_finished = children.iter().any(|c| c.status.is_some());
        let must_stop = one_finished || stop.is_set() || started.elapsed() > limit;
        if must_stop && terminating_since.is_none() {
            terminating_since = Some(Instant::now());
            for c in children.iter().filter(|c| c.status.is_none()) {
                signal(&c.child, nix::sys::signal::Signal::SIGTERM);
            }
        }
        if terminating_since.is_some_and(|t| t.elapsed() > Duration::from_secs(2)) {
            for c in children.iter().filter(|c| c.status.is_none()) {
                signal(&c.child, nix::sys::signal::Signal::SIGKILL);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn signal(child: &Child, signal: nix::sys::signal::Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), signal);
}
