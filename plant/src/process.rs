//! The plant as a process: publishes the arm's state, applies the tension commands that answer
//! it. The numeric core ([`crate::arm::ArmPlant`]) knows nothing of this; here it is paced.
//!
//! - Lockstep: deterministic, as fast as possible. State k is published, the plant waits for the
//!   command answering k, holds it over one control period, publishes k+1. The sequence of
//!   floating-point operations is the in-process one, so results match it bit for bit.
//! - Real time: the plant is the clock. Tick k happens at an absolute deadline start + k·period;
//!   the command answering state k−1 must have arrived by then, else the plant holds the last
//!   command and counts a deadline miss.

use crate::arm::{ArmPlant, DEFAULT_STEP_S};
use crate::flexible::FlexibleConfig;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use xneck_common::ipc::{Inlet, IpcError, Outlet, WaitStrategy};
use xneck_common::messages::{JointState, STATE_HELD_COMMAND, TensionCommand};
use xneck_common::realtime::{RealtimeGranted, RealtimeOptions};
use xneck_common::{ArmParams, TendonArm, TendonVector};

/// How the plant paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pacing {
    /// Wait for each answer; no wall clock in the results.
    #[default]
    Lockstep,
    /// Absolute deadlines at `rate_hz`.
    RealTime,
}

/// Which plant the process simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantModel {
    /// The n-X tendon arm: publishes `JointState`, applies `TensionCommand`s.
    #[default]
    Arm,
    /// The flexible load on a tool servo ([`crate::flexible`], `[plant.flexible]`): publishes
    /// `FlexibleLoadState`, applies `ToolPoseCommand`s ([`crate::flexible_process`]).
    FlexibleLoad,
}

/// Settings of the plant process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// arm (default) or flexible-load. The arm-only settings (`joints`, `step_s`, the tensions)
    /// are ignored by the flexible load, which steps once per period on dt = 1/rate_hz.
    pub model: PlantModel,
    /// The flexible load (model = "flexible-load" only). Default the paper's beam on a 15 Hz servo.
    pub flexible: FlexibleConfig,
    /// Number of X-joints (1..=8). Default 2.
    pub joints: usize,
    /// Lockstep or real time. Default lockstep.
    pub pacing: Pacing,
    /// Control rate: states published per second (Hz). Default 1000; 1..=10000.
    pub rate_hz: f64,
    /// Integration step (s); the control period must be a whole number of steps. Default 1e-4.
    pub step_s: f64,
    /// Simulated duration (s). Default 3.
    pub duration_s: f64,
    /// Tensions before the first command (N); the arm starts at rest in their equilibrium.
    /// Default [10, 10].
    pub initial_tension_n: [f64; 2],
    /// Open loop: apply these tensions [f_L, f_R] (N) from t = 0 on and take no commands (no
    /// controller in the run; the paper's Fig. 2 step). Default none.
    pub open_loop_tension_n: Option<[f64; 2]>,
    /// Lockstep only: how long to wait for an answer before giving up (ms). Default 2000.
    pub answer_timeout_ms: f64,
    /// How the plant waits for commands. Default event.
    pub wait: WaitStrategy,
    /// CPU pinning, locked memory, SCHED_FIFO (each optional, with fallback). Default none.
    pub realtime: RealtimeOptions,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            model: PlantModel::Arm,
            flexible: FlexibleConfig::default(),
            joints: 2,
            pacing: Pacing::Lockstep,
            rate_hz: 1000.0,
            step_s: DEFAULT_STEP_S,
            duration_s: 3.0,
            initial_tension_n: [10.0, 10.0],
            open_loop_tension_n: None,
            answer_timeout_ms: 2000.0,
            wait: WaitStrategy::Event,
            realtime: RealtimeOptions::default(),
        }
    }
}

/// A plant setting that breaks its rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid plant setting `{field}`: {rule} (got {value})")]
pub struct PlantConfigError {
    /// Field name in the experiment file.
    pub field: &'static str,
    /// The rule.
    pub rule: &'static str,
    /// Offending value.
    pub value: f64,
}

impl PlantConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), PlantConfigError> {
        let err = |field, rule, value| Err(PlantConfigError { field, rule, value });
        if xneck_common::params::check_joint_count(self.joints).is_err() {
            return err("joints", "must be 1..=8", self.joints as f64);
        }
        if !(self.rate_hz >= 1.0 && self.rate_hz <= 10_000.0) {
            return err("rate_hz", "must be within 1..=10000", self.rate_hz);
        }
        if !(self.step_s > 0.0 && self.step_s.is_finite()) {
            return err("step_s", "must be > 0", self.step_s);
        }
        let steps = 1.0 / (self.rate_hz * self.step_s);
        if (steps - steps.round()).abs() > 1e-9 || steps.round() < 1.0 {
            return err(
                "step_s",
                "the control period 1/rate_hz must be a whole number of steps",
                self.step_s,
            );
        }
        if !(self.duration_s > 0.0 && self.duration_s.is_finite()) {
            return err("duration_s", "must be > 0", self.duration_s);
        }
        for f in self.initial_tension_n {
            if !(f >= 0.0 && f.is_finite()) {
                return err("initial_tension_n", "tensions must be finite and >= 0", f);
            }
        }
        for f in self.open_loop_tension_n.into_iter().flatten() {
            if !(f >= 0.0 && f.is_finite()) {
                return err("open_loop_tension_n", "tensions must be finite and >= 0", f);
            }
        }
        if let (PlantModel::FlexibleLoad, Some(f)) = (self.model, self.open_loop_tension_n) {
            return err("open_loop_tension_n", "must be unset with model = \"flexible-load\"", f[0]);
        }
        if !(self.answer_timeout_ms > 0.0 && self.answer_timeout_ms.is_finite()) {
            return err("answer_timeout_ms", "must be > 0", self.answer_timeout_ms);
        }
        Ok(())
    }

    /// Integration steps per control period.
    pub fn steps_per_tick(&self) -> usize {
        (1.0 / (self.rate_hz * self.step_s)).round() as usize
    }

    /// Control periods in the run.
    pub fn ticks(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }
}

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
    Flexible(#[from] crate::flexible::FlexibleError),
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
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PlantReport {
    /// States published.
    pub states_published: u64,
    /// Commands applied.
    pub commands_applied: u64,
    /// Real time: ticks at which no answer to the previous state had arrived (held command).
    pub deadline_misses: u64,
    /// Answers to an earlier state that arrived after their deadline (real time).
    pub late_answers: u64,
    /// Commands with non-finite or negative tensions, or answering a state not yet published.
    pub commands_rejected: u64,
    /// Final simulated time (s).
    pub final_time_s: f64,
    /// Final joint angles (rad).
    pub final_alpha_rad: Vec<f64>,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
}

/// The plant's ports.
#[derive(Debug)]
pub struct PlantPorts {
    /// Where states go.
    pub states: Outlet<JointState>,
    /// Where commands come from.
    pub commands: Inlet<TensionCommand>,
}

impl PlantPorts {
    /// Every port has its partner. A process creates its inlets before its outlets, so a
    /// command publisher means the controller's state subscriber exists and state 0 is not lost.
    /// In open loop only the states need a reader (the recorder).
    pub fn connected(&self, config: &PlantConfig) -> bool {
        (config.open_loop_tension_n.is_some() || self.commands.writers() > 0) && self.states.readers() > 0
    }
}

fn publish<const N: usize>(
    ports: &PlantPorts,
    plant: &ArmPlant<N>,
    seq: u64,
    applied: &TendonVector,
    flags: u32,
) -> Result<(), IpcError> {
    let s = plant.state();
    let mut msg = JointState::new(
        seq,
        plant.time_s(),
        s.alpha.as_slice(),
        s.alpha_dot.as_slice(),
        [applied[0], applied[1]],
    );
    msg.flags = flags;
    msg.publish_stamp_ns = xneck_common::ipc::monotonic_ns();
    ports.states.send(msg)
}

/// Sorts a command: the answer to `seq` with finite, non-negative tensions is applied (and
/// counted); a late answer to an earlier state and an invalid one are counted and dropped.
fn sort(cmd: &TensionCommand, seq: u64, report: &mut PlantReport) -> Option<TendonVector> {
    let valid = cmd.tension_n.iter().all(|f| f.is_finite() && *f >= 0.0);
    if !valid || cmd.state_seq > seq {
        report.commands_rejected += 1;
        None
    } else if cmd.state_seq < seq {
        report.late_answers += 1;
        None
    } else {
        report.commands_applied += 1;
        Some(TendonVector::new(cmd.tension_n[0], cmd.tension_n[1]))
    }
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
    let substeps = config.steps_per_tick();
    let period = Duration::from_secs_f64(1.0 / config.rate_hz);
    let timeout = Duration::from_secs_f64(config.answer_timeout_ms * 1e-3);
    wait_for_controller(config, ports, timeout, &mut stop)?;
    // Tick 0: every later tick is an absolute deadline from here (no drift from late wake-ups).
    let start = Instant::now();
    publish(ports, &plant, 0, &applied, 0)?;
    report.states_published += 1;
    for seq in 0..config.ticks() {
        if stop() {
            break;
        }
        let mut flags = 0;
        match (config.pacing, config.open_loop_tension_n) {
            (Pacing::Lockstep, Some(f)) => applied = TendonVector::from(f),
            (Pacing::RealTime, Some(f)) => {
                sleep_until(start + period * (seq as u32 + 1));
                applied = TendonVector::from(f);
            }
            (Pacing::Lockstep, None) => loop {
                let Some(cmd) = ports.commands.receive_within(timeout)? else {
                    if stop() {
                        break;
                    }
                    return Err(PlantError::NoAnswer { seq, timeout_ms: config.answer_timeout_ms });
                };
                if let Some(f) = sort(&cmd, seq, &mut report) {
                    applied = f;
                    break;
                }
            },
            (Pacing::RealTime, None) => {
                // The controller has until the next tick to answer state `seq`.
                sleep_until(start + period * (seq as u32 + 1));
                let mut answer = None;
                while let Some(cmd) = ports.commands.try_receive()? {
                    answer = sort(&cmd, seq, &mut report).or(answer);
                }
                match answer {
                    Some(f) => applied = f,
                    None => {
                        report.deadline_misses += 1;
                        flags = STATE_HELD_COMMAND;
                    }
                }
            }
        }
        // Simulated time advances over the period the answer is applied to, so a real-time run
        // without misses computes exactly what the lockstep run computes.
        for _ in 0..substeps {
            plant.step(&applied, config.step_s);
        }
        publish(ports, &plant, seq + 1, &applied, flags)?;
        report.states_published += 1;
    }
    report.final_time_s = plant.time_s();
    report.final_alpha_rad = plant.state().alpha.iter().copied().collect();
    Ok(report)
}

/// Waits until a controller is connected ([`PlantPorts::connected`]).
fn wait_for_controller(
    config: &PlantConfig,
    ports: &PlantPorts,
    timeout: Duration,
    stop: &mut impl FnMut() -> bool,
) -> Result<(), PlantError> {
    let give_up = Instant::now() + timeout;
    while !ports.connected(config) {
        if Instant::now() > give_up || stop() {
            return Err(PlantError::NoController { timeout_ms: timeout.as_secs_f64() * 1e3 });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// Sleeps to an absolute deadline; the last 100 µs are spun because the kernel's sleep overshoots.
pub(crate) fn sleep_until(deadline: Instant) {
    const SPIN: Duration = Duration::from_micros(100);
    let now = Instant::now();
    if deadline > now + SPIN {
        std::thread::sleep(deadline - now - SPIN);
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
}
