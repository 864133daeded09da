//! The settings of a plant run: which plant, how it is paced, the tensions it starts from and
//! the rules every command passes (range, slew, watchdog). Shared by the plant process, the
//! bridge, the fake device and the in-process twin.

use crate::arm::DEFAULT_STEP_S;
pub use crate::error::PlantConfigError;
use crate::flexible::FlexibleConfig;
use crate::guard::{RangePolicy, TensionLimits};
use crate::sensors::SensorConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use xneck_common::params::first_broken_rule;
use xneck_common::settings::{RealtimeOptions, WaitStrategy};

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
    /// `FlexibleLoadState`, applies `ToolPoseCommand`s (the flexible plant process).
    FlexibleLoad,
}

/// What plays the plant in an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantKind {
    /// This simulator.
    #[default]
    Sim,
    /// A device on UDP behind `xneck-bridge` (settings in the experiment's `[bridge]`).
    Udp,
    /// Dynamixel Protocol 2.0 servos and sensor boards on a serial bus behind the bridge
    /// (settings in the experiment's `[bridge]` and `[dynamixel]`, `docs/dynamixel.md`).
    Dynamixel,
}

/// Largest `rate_hz` of a plant (Hz).
pub const MAX_RATE_HZ: f64 = 10_000.0;
/// Longest `duration_s` of a run (s): one day.
pub const MAX_DURATION_S: f64 = 86_400.0;
/// Longest `answer_timeout_ms` (ms): one minute.
pub const MAX_ANSWER_TIMEOUT_MS: f64 = 60_000.0;
/// Longest watchdog delay, `watchdog_periods / rate_hz` (s): one hour.
pub const MAX_WATCHDOG_S: f64 = 3_600.0;

/// Settings of the plant process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// sim (this simulator) or udp (a device behind the bridge). Default sim.
    pub kind: PlantKind,
    /// arm (default) or flexible-load. The arm-only settings (`joints`, `step_s`, the tensions)
    /// are ignored by the flexible load, which steps once per period on dt = 1/rate_hz.
    pub model: PlantModel,
    /// The flexible load (model = "flexible-load" only). Default the paper's beam on a 15 Hz servo.
    pub flexible: FlexibleConfig,
    /// Number of X-joints (1..=8). Default 2.
    pub joints: usize,
    /// The world's arm parameters (TOML, as `xneck params` prints), in an experiment: the file
    /// of the simulated arm or the fake device, relative to the experiment file; `xneck run`
    /// reads it once and hands the process the resolved set (`--params`), so a process's own
    /// settings never carry it (a process ignores it). Default: none, the embedded defaults.
    pub params: Option<PathBuf>,
    /// Lockstep or real time. Default lockstep.
    pub pacing: Pacing,
    /// Control rate: states published per second (Hz). Default 1000; 1..=10000.
    pub rate_hz: f64,
    /// Integration step (s); the control period must be a whole number of steps (so at most
    /// 1/rate_hz ≤ 1 s). Default 1e-4.
    pub step_s: f64,
    /// Simulated duration (s). Default 3; at most 86400 (one day).
    pub duration_s: f64,
    /// Tensions before the first command (N); the arm starts at rest in their equilibrium.
    /// Default [10, 10].
    pub initial_tension_n: [f64; 2],
    /// Open loop: apply these tensions [f_L, f_R] (N) from t = 0 on and take no commands (no
    /// controller in the run; the paper's Fig. 2 step). Default none.
    pub open_loop_tension_n: Option<[f64; 2]>,
    /// Lockstep only: how long to wait for an answer before giving up (ms). Default 2000; at
    /// most 60000 (one minute, as the controller's `reference_wait_ms`, which lockstep runs take
    /// from it).
    pub answer_timeout_ms: f64,
    /// Smallest tension applied (N), ≥ 0. Default 0.
    pub f_min_n: f64,
    /// Largest tension applied (N), > f_min_n. Default 100.
    pub f_max_n: f64,
    /// Commanded tensions outside [f_min_n, f_max_n]: clamp or reject (counted). Default clamp.
    pub out_of_range: RangePolicy,
    /// Largest tension change per second (N/s), applied per control period. Default none.
    pub slew_limit_n_per_s: Option<f64>,
    /// Real time: consecutive periods without a valid command before the watchdog applies
    /// `safe_tension_n` (≥ 1, at most an hour of periods: 3600·rate_hz); it resumes with the
    /// next valid command. Default 50.
    pub watchdog_periods: u32,
    /// Tensions the watchdog applies (N), within [f_min_n, f_max_n]. Default [10, 10].
    pub safe_tension_n: [f64; 2],
    /// What the arm's sensors do to the published angles and the recorded tensions (encoder
    /// counts, tension noise). Default exact.
    pub sensors: SensorConfig,
    /// How the plant waits for commands. Default auto.
    pub wait: WaitStrategy,
    /// CPU pinning, locked memory, SCHED_FIFO (each optional, with fallback). Default none.
    pub realtime: RealtimeOptions,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            kind: PlantKind::Sim,
            model: PlantModel::Arm,
            flexible: FlexibleConfig::default(),
            joints: 2,
            params: None,
            pacing: Pacing::Lockstep,
            rate_hz: 1000.0,
            step_s: DEFAULT_STEP_S,
            duration_s: 3.0,
            initial_tension_n: [10.0, 10.0],
            open_loop_tension_n: None,
            answer_timeout_ms: 2000.0,
            f_min_n: 0.0,
            f_max_n: 100.0,
            out_of_range: RangePolicy::Clamp,
            slew_limit_n_per_s: None,
            watchdog_periods: 50,
            safe_tension_n: [10.0, 10.0],
            sensors: SensorConfig::default(),
            wait: WaitStrategy::default(),
            realtime: RealtimeOptions::default(),
        }
    }
}

impl PlantConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), PlantConfigError> {
        let err = |field, rule, value| Err(PlantConfigError { field, rule, value });
        if xneck_common::params::check_joint_count(self.joints).is_err() {
            return err("joints", "must be 1..=8", self.joints as f64);
        }
        let steps = 1.0 / (self.rate_hz * self.step_s);
        let timing = [
            ("rate_hz", self.rate_hz),
            ("step_s", self.step_s),
            ("duration_s", self.duration_s),
            ("answer_timeout_ms", self.answer_timeout_ms),
        ];
        let rules = [
            (
                "rate_hz",
                self.rate_hz,
                (1.0..=MAX_RATE_HZ).contains(&self.rate_hz),
                "must be within 1..=10000",
            ),
            ("step_s", self.step_s, self.step_s > 0.0, "must be > 0"),
            (
                "step_s",
                self.step_s,
                (steps - steps.round()).abs() <= 1e-9 && steps.round() >= 1.0,
                "the control period 1/rate_hz must be a whole number of steps",
            ),
            ("duration_s", self.duration_s, self.duration_s > 0.0, "must be > 0"),
            (
                "duration_s",
                self.duration_s,
                self.duration_s <= MAX_DURATION_S,
                "must be at most 86400 (one day)",
            ),
            ("answer_timeout_ms", self.answer_timeout_ms, self.answer_timeout_ms > 0.0, "must be > 0"),
            (
                "answer_timeout_ms",
                self.answer_timeout_ms,
                self.answer_timeout_ms <= MAX_ANSWER_TIMEOUT_MS,
                "must be at most 60000 (one minute)",
            ),
            (
                "watchdog_periods",
                self.watchdog_periods as f64,
                self.watchdog_periods as f64 <= MAX_WATCHDOG_S * self.rate_hz,
                "must be at most 3600 s (one hour) of periods: watchdog_periods <= 3600 * rate_hz",
            ),
        ];
        if let Some((field, rule, value)) = first_broken_rule(&timing, &rules) {
            return err(field, rule, value);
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
        if self.watchdog_periods == 0 {
            return err("watchdog_periods", "must be >= 1", 0.0);
        }
        if let Err(e) = self.sensors.validate() {
            return Err(PlantConfigError { field: sensor_key(e.field), rule: e.rule, value: e.value });
        }
        self.limits().validate(self.safe_tension_n)
    }

    /// The range and slew rules applied to commands.
    pub fn limits(&self) -> TensionLimits {
        TensionLimits {
            f_min_n: self.f_min_n,
            f_max_n: self.f_max_n,
            out_of_range: self.out_of_range,
            slew_limit_n_per_s: self.slew_limit_n_per_s,
        }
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

xneck_common::checked_settings!(PlantConfig);

/// The key of a sensor setting within `[plant]`.
fn sensor_key(field: &'static str) -> &'static str {
    match field {
        "encoder_counts_per_rev" => "sensors.encoder_counts_per_rev",
        "tension_noise_n" => "sensors.tension_noise_n",
        "seed" => "sensors.seed",
        _ => "sensors",
    }
}
