//! What every xneck process binary shares: its command line, its settings file, its run, node
//! and stop flag, the start handshake when the launcher supervises it, its real-time settings,
//! its report and how it fails (a [`FaultCause`] to the launcher and as the exit code).
//!
//! A process's `main` is one call of [`run_process`] (or [`run_standalone`] for a process that
//! is not part of a run, the fake device): the closure gets the validated settings and the
//! [`ProcessContext`], creates its ports on [`ProcessContext::node`] (inlets first) and hands
//! them to [`ProcessContext::serve`], which applies the real-time settings, does the handshake,
//! runs the loop with [`ProcessContext::should_stop`] as the per-cycle stop check and prints the
//! report.

use crate::control::{ControlError, FaultCause, Handshake, ProcessControl};
use crate::ipc::{Inlet, IpcError, Outlet, RunNode, StopFlag, WaitStrategy};
use crate::messages::{JointState, ProcessRole, TensionCommand};
use crate::realtime::{RealtimeGranted, RealtimeOptions};
use crate::services::{CONTROL_BUFFER, InvalidDomain, InvalidRunId, RunServices};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use xneck_common::settings::CheckedSettings;
use xneck_common::{ArmParams, ModelError};

/// `--config`: the settings file of a process.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SettingsArg {
    /// Settings (TOML, the keys of the process's config; unknown keys are errors); defaults
    /// otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// `--params`: the arm parameters of a process with a model.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ParamsArg {
    /// Arm parameters (TOML, as printed by `xneck params`); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
}

impl ParamsArg {
    /// The parameters of the file (the error names it), or the defaults without one.
    pub fn read(&self) -> Result<ArmParams, ProcessError> {
        let Some(path) = &self.params else { return Ok(ArmParams::default()) };
        let error = |detail: String| ProcessError::ConfigFile { path: path.clone(), detail };
        let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
        ArmParams::from_toml(&text).map_err(|e| error(e.to_string()))
    }
}

/// `--idle-ms`: when a process that follows the plant's states gives up on them.
#[derive(Debug, Clone, clap::Args)]
pub struct IdleArg {
    /// Exit when no state arrived for this long after the first one (ms; at most 86400000, one day).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(..=86_400_000))]
    pub idle_ms: u64,
}

impl IdleArg {
    /// The idle time-out.
    pub fn idle(&self) -> Duration {
        Duration::from_millis(self.idle_ms)
    }
}

/// Command-line options every process of a run takes.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// Run id: every service lives under xneck/<run-id>/.
    #[arg(long)]
    pub run_id: String,
    /// The iceoryx2 domain of this host's part of the run (separates the shared memory of two
    /// "hosts" on one machine; a gateway joins them); the default domain otherwise.
    #[arg(long)]
    pub ipc_domain: Option<String>,
    /// Started by `xneck run`: report ready and wait for its start message (otherwise begin as
    /// soon as every port is connected); the launcher's death stops it (its pid in
    /// XNECK_PARENT_PID, else the parent at start).
    #[arg(long)]
    pub supervised: bool,
    /// How long to wait for the other processes' ports and for the start message (ms;
    /// at most 3600000, one hour).
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(..=3_600_000))]
    pub ready_timeout_ms: u64,
    /// The settings file.
    #[command(flatten)]
    pub settings: SettingsArg,
}

/// Why a process could not set up or finish.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// Bad run id.
    #[error(transparent)]
    RunId(#[from] InvalidRunId),
    /// Bad iceoryx2 domain.
    #[error(transparent)]
    Domain(#[from] InvalidDomain),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The handshake failed.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// A settings or parameter file could not be read, parsed or validated.
    #[error("{path}: {detail}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// What went wrong (the TOML error names the key).
        detail: String,
    },
    /// The report could not be written.
    #[error("writing the report: {0}")]
    Report(String),
    /// The launcher's death could not be made this process's stop.
    #[error("watching the launcher: {0}")]
    Launcher(String),
}

/// Implements [`Fault`] for error types of one cause: `single_cause!(MyError => FaultCause::Setup)`.
#[macro_export]
macro_rules! single_cause {
    ($error:ty => $cause:expr) => {
        impl $crate::process::Fault for $error {
            fn fault_cause(&self) -> $crate::control::FaultCause {
                $cause
            }
        }
    };
}

/// An error that knows which [`FaultCause`] it is.
pub trait Fault: Error + Send + Sync + 'static {
    /// The cause reported to the launcher and used as the exit code.
    fn fault_cause(&self) -> FaultCause;
}

impl Fault for ControlError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            ControlError::Ipc(_) => FaultCause::Ipc,
            ControlError::NotConnected { .. }
            | ControlError::NoStart { .. }
            | ControlError::NotReady { .. } => FaultCause::Timeout,
        }
    }
}

impl Fault for ProcessError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            ProcessError::RunId(_)
            | ProcessError::Domain(_)
            | ProcessError::ConfigFile { .. }
            | ProcessError::Launcher(_) => FaultCause::Setup,
            ProcessError::Ipc(e) => e.fault_cause(),
            ProcessError::Control(e) => e.fault_cause(),
            ProcessError::Report(_) => FaultCause::Other,
        }
    }
}

single_cause!(IpcError => FaultCause::Ipc);

impl Fault for ModelError {
    fn fault_cause(&self) -> FaultCause {
        match self {
            // What the user configured: a joint count, a parameter file.
            ModelError::JointCount(_) | ModelError::Config(_) | ModelError::InvalidParameter { .. } => {
                FaultCause::Setup
            }
            _ => FaultCause::Model,
        }
    }
}

/// A process's error with its cause.
#[derive(Debug)]
pub struct ProcessFailure {
    /// What the launcher is told, and the exit code.
    pub cause: FaultCause,
    error: Box<dyn Error + Send + Sync>,
}

impl ProcessFailure {
    /// `error` as a failure of `cause`.
    pub fn new(cause: FaultCause, error: impl Into<Box<dyn Error + Send + Sync>>) -> Self {
        Self { cause, error: error.into() }
    }

    /// The process's exit code: the cause's code.
    pub fn exit_code(&self) -> ExitCode {
        ExitCode::from(u8::try_from(self.cause.code()).unwrap_or(1))
    }
}

impl std::fmt::Display for ProcessFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

impl Error for ProcessFailure {
    fn source(&self) -> Option<&(dyn Error + 'static)> {
        self.error.source()
    }
}

impl<E: Fault> From<E> for ProcessFailure {
    fn from(error: E) -> Self {
        Self::new(error.fault_cause(), error)
    }
}

/// A process's settings: a TOML file, checked before anything else happens.
pub trait ProcessSettings: serde::de::DeserializeOwned + Default + CheckedSettings {}

impl<T: serde::de::DeserializeOwned + Default + CheckedSettings> ProcessSettings for T {}

/// What a process prints when it ends: a report with the real-time settings it got.
pub trait PrintedReport: serde::Serialize + Default {
    /// Where the granted real-time settings go.
    fn realtime_mut(&mut self) -> &mut RealtimeGranted;
}

/// Implements [`PrintedReport`] for report types with a `realtime: RealtimeGranted` field.
#[macro_export]
macro_rules! process_reports {
    ($($report:ty),+ $(,)?) => {$(
        impl $crate::process::PrintedReport for $report {
            fn realtime_mut(&mut self) -> &mut $crate::realtime::RealtimeGranted {
                &mut self.realtime
            }
        }
    )+};
}

/// Reads a TOML settings file into `T` (unknown keys are errors when `T` denies them); the
/// defaults without a file.
pub fn read_toml<T: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<T, ProcessError> {
    let Some(path) = path else { return Ok(T::default()) };
    let error = |detail: String| ProcessError::ConfigFile { path: path.to_path_buf(), detail };
    let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
    toml::from_str(&text).map_err(|e| error(e.to_string()))
}

/// Reads and checks the settings of `--config`; a broken rule is a [`FaultCause::Setup`] that
/// names the file.
pub fn read_settings<C: ProcessSettings>(settings: &SettingsArg) -> Result<C, ProcessFailure> {
    let config: C = read_toml(settings.config.as_deref())?;
    config.check().map_err(|e| match &settings.config {
        Some(path) => ProcessFailure::new(FaultCause::Setup, format!("{}: {e}", path.display())),
        None => ProcessFailure::new(FaultCause::Setup, e),
    })?;
    match &settings.config {
        Some(path) => tracing::info!(source = %path.display(), "config loaded"),
        None => tracing::info!(source = "defaults", "config loaded"),
    }
    Ok(config)
}

/// The main of a process of a run: reads and checks its settings, joins the run as `role` and
/// calls `body`; a failure (or a panic) is reported to the launcher with its cause, printed,
/// and its cause's code is the exit code.
pub fn run_process<C: ProcessSettings>(
    args: &ProcessArgs,
    role: ProcessRole,
    body: impl FnOnce(&C, &mut ProcessContext) -> Result<(), ProcessFailure>,
) -> ExitCode {
    let _log = crate::logging::init_process(role.name(), Some(&args.run_id));
    let result = read_settings(&args.settings).and_then(|config| {
        let mut context = ProcessContext::new(args, role)?;
        guarded(|| body(&config, &mut context)).inspect_err(|f| context.report_fault(f.cause))
    });
    exit(role.name(), result)
}

/// The main of a process outside a run (no launcher handshake): reads and checks its settings
/// and calls `body`; a failure (or a panic) is printed and its cause's code is the exit code.
pub fn run_standalone<C: ProcessSettings>(
    name: &str,
    settings: &SettingsArg,
    body: impl FnOnce(&C) -> Result<(), ProcessFailure>,
) -> ExitCode {
    let _log = crate::logging::init_process(name, None);
    exit(name, read_settings(settings).and_then(|config| guarded(|| body(&config))))
}

/// `body`, with a panic turned into a [`FaultCause::Panic`] failure (the panic hook has already
/// printed where).
fn guarded(body: impl FnOnce() -> Result<(), ProcessFailure>) -> Result<(), ProcessFailure> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(body))
        .unwrap_or_else(|_| Err(ProcessFailure::new(FaultCause::Panic, "the process panicked")))
}

fn exit(name: &str, result: Result<(), ProcessFailure>) -> ExitCode {
    // The log writers' shutdown handshake spins (yielding) until the writer thread answers; a
    // SCHED_FIFO caller would hold that thread off a CPU they share.
    let _ = crate::realtime::normal_scheduling();
    let log_lines_dropped = crate::logging::lines_dropped();
    let Err(failure) = result else {
        tracing::info!(log_lines_dropped, "exit");
        return ExitCode::SUCCESS;
    };
    tracing::error!(cause = %failure.cause, error = %failure, log_lines_dropped, "exit with a fault");
    eprintln!("xneck-{name}: error ({}): {failure}", failure.cause);
    let mut source = failure.source();
    while let Some(e) = source {
        eprintln!("  caused by: {e}");
        source = e.source();
    }
    failure.exit_code()
}

/// Applies `options` for the process `name`; what was refused is printed as a warning (and is in
/// the report).
pub fn apply_realtime(name: &str, options: &RealtimeOptions) -> RealtimeGranted {
    let granted = crate::realtime::apply(options);
    for warning in &granted.warnings {
        tracing::warn!(process = name, "real-time setting refused: {warning}; continuing without it");
    }
    tracing::info!(
        cpu = granted.cpu.map(|c| c as i64).unwrap_or(-1),
        memory_locked = granted.memory_locked,
        fifo_priority = granted.fifo_priority.map(i64::from).unwrap_or(0),
        max_wakeup_latency_us = granted.max_wakeup_latency_us.map(i64::from).unwrap_or(-1),
        idle_poller_cpu = granted.idle_poller_cpu.map(|c| c as i64).unwrap_or(-1),
        "real-time settings applied (cpu -1: not pinned; fifo 0: normal scheduler; wake-up -1: no bound; idle poller -1: none)"
    );
    granted
}

/// Prints `report` as one JSON line on stdout.
pub fn print_report(report: &impl serde::Serialize) -> Result<(), ProcessError> {
    let json = serde_json::to_string(report).map_err(|e| ProcessError::Report(e.to_string()))?;
    println!("{json}");
    Ok(())
}

/// Environment variable: the pid of the launcher that started this process. A supervised
/// process stops when its parent is no longer this process ([`stop_with_launcher`]); without it
/// the parent at start is the reference, which misses a launcher that died before the child
/// looked. The launcher sets it on every process it spawns (its own `std::process::id()`).
pub const PARENT_PID_ENV: &str = "XNECK_PARENT_PID";

/// The launcher's pid from [`PARENT_PID_ENV`], if set to a pid.
pub fn launcher_pid_from_env() -> Option<u32> {
    std::env::var(PARENT_PID_ENV).ok()?.trim().parse().ok().filter(|&pid| pid > 0)
}

/// The launcher a supervised process stops with ([`stop_with_launcher`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Launcher {
    pid: nix::unistd::Pid,
}

impl Launcher {
    /// The launcher's pid.
    pub fn pid(&self) -> u32 {
        self.pid.as_raw().unsigned_abs()
    }

    /// Whether the launcher is gone: this process's parent is no longer it (one system call).
    pub fn is_gone(&self) -> bool {
        nix::unistd::getppid() != self.pid
    }
}

/// Makes the death of the launcher this process's stop: the kernel sends SIGTERM when the
/// parent (precisely: the parent's thread that spawned this process) exits (PR_SET_PDEATHSIG),
/// and SIGTERM sets `stop`, so the loop leaves by its normal stop path (the plant or bridge as on
/// any stop) within a cycle. `launcher` is the launcher's pid ([`launcher_pid_from_env`]); `None`
/// takes the parent now. A launcher that died before the signal was armed is caught here: the
/// parent is then no longer it, and `stop` is set at once.
///
/// Register `stop` for SIGTERM ([`StopFlag::on_termination_signals`]) before: SIGTERM's default
/// would end the process without its stop path.
pub fn stop_with_launcher(stop: &StopFlag, launcher: Option<u32>) -> Result<Launcher, ProcessError> {
    let parent = nix::unistd::getppid();
    let pid = match launcher {
        Some(pid) => nix::unistd::Pid::from_raw(
            i32::try_from(pid).map_err(|_| ProcessError::Launcher(format!("pid {pid} out of range")))?,
        ),
        None => parent,
    };
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
        .map_err(|e| ProcessError::Launcher(format!("PR_SET_PDEATHSIG: {e}")))?;
    let launcher = Launcher { pid };
    if launcher.is_gone() {
        tracing::warn!(
            launcher = launcher.pid(),
            parent = nix::unistd::getppid().as_raw(),
            "the launcher is gone: stopping"
        );
        stop.set();
    }
    Ok(launcher)
}

/// [`ProcessContext::should_stop`]'s reason for the stop flag, told apart when logged.
const SIGNAL: &str = "termination signal";

/// One process of a run.
#[derive(Debug)]
pub struct ProcessContext {
    role: ProcessRole,
    ready_timeout: Duration,
    stop: StopFlag,
    /// Supervised: the launcher whose death stops this process.
    launcher: Option<Launcher>,
    control: Option<ProcessControl>,
    /// Why [`Self::should_stop`] said stop.
    stop_reason: Option<&'static str>,
    /// The run's services.
    pub services: RunServices,
    // Declared last: dropped after the ports it created.
    /// The process's iceoryx2 node; create the ports on it.
    pub node: RunNode,
}

impl ProcessContext {
    /// Joins the run of `args` as `role`; registers SIGINT/SIGTERM. Supervised, the launcher's
    /// death stops the process ([`stop_with_launcher`], the launcher's pid from
    /// [`PARENT_PID_ENV`]); a launcher already gone makes [`Self::should_stop`] true at once.
    pub fn new(args: &ProcessArgs, role: ProcessRole) -> Result<Self, ProcessError> {
        let services = RunServices::new(&args.run_id)?.in_domain(args.ipc_domain.as_deref())?;
        // Before anything that takes time, and before the parent-death signal is armed: a SIGTERM
        // from here on sets the flag instead of ending the process on the spot.
        let stop = StopFlag::on_termination_signals()?;
        let launcher =
            args.supervised.then(|| stop_with_launcher(&stop, launcher_pid_from_env())).transpose()?;
        let node = RunNode::new(&services, role.name())?;
        let control = args.supervised.then(|| ProcessControl::new(&node, &services, role)).transpose()?;
        Ok(Self {
            role,
            ready_timeout: Duration::from_millis(args.ready_timeout_ms),
            stop,
            launcher,
            control,
            stop_reason: None,
            services,
            node,
        })
    }

    /// Applies `realtime`, waits for the partners (`connected`) and, supervised, for the start;
    /// then runs `run` and prints its report with the real-time settings granted. Stopped before
    /// the start: the default report.
    pub fn serve<R: PrintedReport, E>(
        &mut self,
        realtime: &RealtimeOptions,
        connected: impl Fn() -> bool,
        run: impl FnOnce(&mut Self) -> Result<R, E>,
    ) -> Result<(), ProcessFailure>
    where
        ProcessFailure: From<E>,
    {
        let granted = apply_realtime(self.role.name(), realtime);
        let mut report = match self.begin(connected)? {
            Handshake::Stopped => {
                tracing::info!(reason = self.stop_reason(), "stopped before the start");
                R::default()
            }
            Handshake::Started => {
                tracing::info!("start");
                let report = run(self);
                match &report {
                    Ok(_) => tracing::info!(reason = self.stop_reason(), "stop"),
                    Err(_) => tracing::warn!("stop: the loop failed"),
                }
                report?
            }
        };
        *report.realtime_mut() = granted;
        self.finish(&report)?;
        Ok(())
    }

    /// Waits until `connected()` (every port has its partner); supervised, also reports ready
    /// and waits for the launcher's start. `Stopped` means exit without running.
    pub fn begin(&mut self, connected: impl Fn() -> bool) -> Result<Handshake, ProcessError> {
        let supervised = self.control.is_some();
        let logged = std::cell::Cell::new(false);
        let connected = || {
            let connected = connected();
            if connected && !logged.replace(true) {
                tracing::info!("ports connected");
                if supervised {
                    tracing::info!("ready");
                }
            }
            connected
        };
        if let Some(control) = &mut self.control {
            return Ok(control.handshake(connected, self.ready_timeout, &self.stop)?);
        }
        let give_up = Instant::now() + self.ready_timeout;
        while !connected() {
            if self.stop.is_set() {
                return Ok(Handshake::Stopped);
            }
            if Instant::now() > give_up {
                let timeout_ms = self.ready_timeout.as_millis();
                return Err(ControlError::NotConnected { role: self.role, timeout_ms }.into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(Handshake::Started)
    }

    /// The per-cycle stop check: a termination signal (the launcher's death is one) or the
    /// launcher's stop message. No allocation, no system call.
    pub fn should_stop(&mut self) -> bool {
        if self.stop.is_set() {
            self.stop_reason = Some(SIGNAL);
        } else if self.control.as_mut().is_some_and(|c| c.stop_requested()) {
            self.stop_reason = Some("the launcher's stop");
        } else {
            return false;
        }
        true
    }

    /// Why the process stops: a signal, the launcher, or its loop ended by itself (its duration,
    /// an idle time-out).
    fn stop_reason(&self) -> &'static str {
        match self.stop_reason {
            Some(SIGNAL) => self.signal_reason(),
            Some(reason) => reason,
            None if self.stop.is_set() => self.signal_reason(),
            None => "the loop ended",
        }
    }

    /// What the stop flag stands for, asked when the stop is logged: the launcher's death, or a
    /// signal. (A dying launcher's spawning thread sends the signal; its pid goes a moment
    /// later, with its last thread.)
    fn signal_reason(&self) -> &'static str {
        match self.launcher {
            Some(launcher) if launcher.is_gone() => "the launcher is gone",
            _ => "termination signal",
        }
    }

    /// Supervised: the launcher whose death stops this process.
    pub fn launcher(&self) -> Option<Launcher> {
        self.launcher
    }

    /// Tells the launcher (if any) that this process failed.
    pub fn report_fault(&mut self, cause: FaultCause) {
        tracing::error!(cause = %cause, "fault");
        if let Some(control) = &mut self.control {
            control.report_fault(cause);
        }
    }

    /// Prints `report` (see [`print_report`]) after a short linger: iceoryx2 drops the samples a
    /// subscriber has not read once their publisher is gone, so the recorder gets 100 ms to
    /// drain before the ports go away.
    fn finish(&self, report: &impl serde::Serialize) -> Result<(), ProcessError> {
        std::thread::sleep(Duration::from_millis(100));
        print_report(report)
    }
}

/// The ports of whatever plays the plant — the simulator or a bridge to hardware: it publishes
/// joint states and consumes the tension commands that answer them. That is the whole contract.
#[derive(Debug)]
pub struct PlantPorts {
    /// Where states go.
    pub states: Outlet<JointState>,
    /// Where commands come from.
    pub commands: Inlet<TensionCommand>,
}

impl PlantPorts {
    /// Opens both on `node` (the command inlet first, as every process creates inlets first).
    pub fn open(node: &RunNode, run: &RunServices, wait: WaitStrategy) -> Result<Self, IpcError> {
        let commands = node.inlet(&run.tension_command(), CONTROL_BUFFER, wait)?;
        Ok(Self { states: node.outlet(&run.joint_state())?, commands })
    }

    /// Every port has its partner. A controller creates its inlets before its outlets, so a
    /// command publisher means its state subscriber exists and state 0 is not lost. Without
    /// commands (open loop) only the states need a reader.
    pub fn connected(&self, needs_commands: bool) -> bool {
        (!needs_commands || self.commands.writers() > 0) && self.states.readers() > 0
    }

    /// Waits until [`Self::connected`]; false after `timeout` or once `stop()` is true.
    pub fn wait_connected(
        &self,
        needs_commands: bool,
        timeout: Duration,
        stop: &mut impl FnMut() -> bool,
    ) -> bool {
        let give_up = Instant::now() + timeout;
        while !self.connected(needs_commands) {
            if Instant::now() > give_up || stop() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }
}
