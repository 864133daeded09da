//! Experiment files: what each process of a run does, validated as a whole, and the same
//! experiment in one process ([`Experiment::offline`]): no IPC, no wall clock, deterministic —
//! a lockstep run of the process set reproduces it bit for bit.

use crate::table1::{self, CaseFigures, RunLength};
use anyhow::{Context as _, Result, bail};
use serde::{Deserialize, Serialize};
use xneck_common::ipc::WaitStrategy;
use xneck_common::messages::ProcessRole;
use xneck_common::realtime::RealtimeOptions;
use xneck_common::services::RunServices;
use xneck_common::{ArmParams, Output, TendonArm, TendonVector, with_joints};
use xneck_controller::process::ControllerProcessConfig;
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_plant::arm::ArmPlant;
use xneck_plant::closed_loop::{ClosedLoopSettings, StabilityCriterion, simulate};
use xneck_plant::open_loop::tension_step;
use xneck_plant::process::{Pacing, PlantConfig, PlantModel};
use xneck_shaper::process::{ShaperMode, ShaperProcessConfig};
use xneck_shaper::reference::{ReferenceConfig, ReferenceTrack, SampledReference};
use xneck_shaper::tool_move::ToolMoveConfig;

/// The experiment `xneck run` uses without an argument.
pub const DEFAULT_EXPERIMENT: &str = include_str!("../../experiments/default.toml");

/// Settings of the shaper process (the move itself is `[reference]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShaperSection {
    /// Reference samples published ahead of the plant (1..=32). Default 8.
    pub lead: u64,
    /// CPU pinning, locked memory, SCHED_FIFO of the shaper process. Default none.
    pub realtime: RealtimeOptions,
}

impl Default for ShaperSection {
    fn default() -> Self {
        Self { lead: ShaperProcessConfig::default().lead, realtime: RealtimeOptions::default() }
    }
}

/// What kind of experiment, hence which processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExperimentKind {
    /// Computed-torque control of one output: plant, controller, shaper.
    #[default]
    ComputedTorque,
    /// A tension step with no controller (`plant.open_loop_tension_n`): the plant alone.
    OpenLoop,
    /// A shaped tool move on the flexible load (Table I, `plant.model = "flexible-load"`,
    /// `[tool_move]`): the shaper in tool-pose mode and the flexible plant, no controller.
    FlexibleLoad,
}

impl ExperimentKind {
    /// The processes of the run, in start order (inlets before outlets: the plant last).
    pub fn processes(self) -> &'static [ProcessRole] {
        match self {
            ExperimentKind::ComputedTorque => {
                &[ProcessRole::Shaper, ProcessRole::Controller, ProcessRole::Plant]
            }
            ExperimentKind::OpenLoop => &[ProcessRole::Plant],
            ExperimentKind::FlexibleLoad => &[ProcessRole::Shaper, ProcessRole::Plant],
        }
    }
}

/// One experiment file: what each process runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Experiment {
    /// Short name; the run id starts with it.
    pub name: String,
    /// computed-torque (default), open-loop or flexible-load.
    pub kind: ExperimentKind,
    /// How every process waits for its input. Default event.
    pub wait: WaitStrategy,
    /// How long the processes may take to connect and report ready (ms). Default 10000.
    pub ready_timeout_ms: u64,
    /// The plant process.
    pub plant: PlantConfig,
    /// The control law.
    pub controller: ControllerConfig,
    /// The reference move the shaper publishes.
    pub reference: ReferenceConfig,
    /// The tool move the shaper publishes (flexible-load only). Default Table I's case 1.
    pub tool_move: ToolMoveConfig,
    /// The shaper process.
    pub shaper: ShaperSection,
    /// Real-time settings of the controller process (the plant's are in `[plant.realtime]`).
    pub controller_realtime: RealtimeOptions,
}

impl Default for Experiment {
    fn default() -> Self {
        Self {
            name: String::new(),
            kind: ExperimentKind::default(),
            wait: WaitStrategy::default(),
            ready_timeout_ms: 10_000,
            plant: PlantConfig::default(),
            controller: ControllerConfig::default(),
            reference: ReferenceConfig::default(),
            tool_move: ToolMoveConfig::default(),
            shaper: ShaperSection::default(),
            controller_realtime: RealtimeOptions::default(),
        }
    }
}

impl Experiment {
    /// Parses and validates; errors name the field.
    pub fn from_toml(text: &str) -> Result<Self> {
        let experiment: Self = toml::from_str(text)?;
        experiment.validate()?;
        Ok(experiment)
    }

    /// Checks every section and the rules between them; errors name the field.
    pub fn validate(&self) -> Result<()> {
        self.plant.validate()?;
        self.controller_config().validate()?;
        self.shaper_config().validate()?;
        if self.name.is_empty() || self.name.len() > 40 || RunServices::new(&self.name).is_err() {
            bail!("invalid `name` '{}': use 1 to 40 characters from [A-Za-z0-9_-]", self.name);
        }
        let flexible = self.kind == ExperimentKind::FlexibleLoad;
        if flexible != (self.plant.model == PlantModel::FlexibleLoad) {
            bail!(
                "`kind = \"flexible-load\"` and `plant.model = \"flexible-load\"` go together: set both or neither"
            );
        }
        if flexible {
            self.plant.flexible.validate().context("in `plant.flexible`")?;
        }
        if !flexible && self.controller.rate_hz != self.plant.rate_hz {
            bail!(
                "invalid `controller.rate_hz` {}: must equal `plant.rate_hz` {} (one command per state)",
                self.controller.rate_hz,
                self.plant.rate_hz
            );
        }
        let open_loop = self.kind == ExperimentKind::OpenLoop;
        if open_loop != self.plant.open_loop_tension_n.is_some() {
            bail!("`kind = \"open-loop\"` and `plant.open_loop_tension_n` go together: set both or neither");
        }
        if !(100..=600_000).contains(&self.ready_timeout_ms) {
            bail!("invalid `ready_timeout_ms` {}: must be within 100..=600000", self.ready_timeout_ms);
        }
        Ok(())
    }

    /// What the plant process runs.
    pub fn plant_config(&self) -> PlantConfig {
        PlantConfig { wait: self.wait, ..self.plant.clone() }
    }

    /// What the controller process runs. In real time a reference later than a quarter period
    /// is not waited for (the shaper runs ahead; it is late only when starved).
    pub fn controller_config(&self) -> ControllerProcessConfig {
        let reference_wait_ms = match self.plant.pacing {
            Pacing::Lockstep => self.plant.answer_timeout_ms,
            Pacing::RealTime => 250.0 / self.plant.rate_hz,
        };
        ControllerProcessConfig {
            controller: self.controller.clone(),
            reference_wait_ms,
            wait: self.wait,
            realtime: self.controller_realtime,
        }
    }

    /// What the shaper process runs.
    pub fn shaper_config(&self) -> ShaperProcessConfig {
        ShaperProcessConfig {
            mode: match self.kind {
                ExperimentKind::FlexibleLoad => ShaperMode::ToolPose,
                _ => ShaperMode::Reference,
            },
            output: self.controller.output.clone(),
            rate_hz: self.plant.rate_hz,
            lead: self.shaper.lead,
            reference: self.reference,
            tool_move: self.tool_move,
            wait: self.wait,
            realtime: self.shaper.realtime,
        }
    }
}

/// The closed-loop verdict of an in-process run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClosedLoopVerdict {
    /// The controlled output stayed in its band after the move, without saturation.
    pub stable: bool,
    /// Left the joint range or went non-finite.
    pub diverged: bool,
    /// RMS of q_d − q over the run (rad).
    pub rms_error_rad: f64,
    /// Some command hit a tension limit.
    pub saturated: bool,
}

/// What an in-process run of a flexible-load experiment gave: the final state the plant
/// process reports and the case figures of Table I.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlexibleOutcome {
    /// w_max, vibration, deformation, … over the run.
    pub figures: CaseFigures,
    /// Final simulated time (s).
    pub final_time_s: f64,
    /// Final actual tool position (m).
    pub final_tool_position_m: [f64; 3],
    /// Final actual tool tilt `[θ_y, θ_z]` (rad).
    pub final_tilt_rad: [f64; 2],
    /// Final load tip position (m).
    pub final_tip_m: [f64; 3],
    /// Final elastic tip deflection along y and z (m).
    pub final_deflection_m: [f64; 2],
}

/// What an in-process run of an experiment gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OfflineRun {
    /// Joint angles at the end (rad); empty for the flexible load.
    pub final_alpha_rad: Vec<f64>,
    /// Computed-torque experiments only.
    pub closed_loop: Option<ClosedLoopVerdict>,
    /// Flexible-load experiments only.
    pub flexible: Option<FlexibleOutcome>,
}

impl Experiment {
    /// Runs the experiment in this process: the plant at rest in the equilibrium of
    /// `plant.initial_tension_n`, then either the open-loop tensions or the controller
    /// answering each state with the reference the shaper would publish for it. `params` is
    /// the arm of plant and controller. A flexible-load experiment steps the tool move on the
    /// flexible load from rest at the origin for the run's ticks ([`crate::table1::simulate`]).
    pub fn offline(&self, params: ArmParams) -> Result<OfflineRun> {
        self.validate()?;
        if self.kind == ExperimentKind::FlexibleLoad {
            let period_s = 1.0 / self.plant.rate_hz;
            let run = table1::simulate(
                &self.plant.flexible,
                &self.tool_move,
                period_s,
                RunLength::Ticks(self.plant.ticks()),
            )?;
            let last = run.trace.last().context("the run has no tick: raise `plant.duration_s`")?;
            return Ok(OfflineRun {
                final_alpha_rad: Vec::new(),
                closed_loop: None,
                flexible: Some(FlexibleOutcome {
                    figures: run.figures,
                    final_time_s: last.time_s,
                    final_tool_position_m: last.tool.position_m,
                    final_tilt_rad: last.tool.tilt_rad,
                    final_tip_m: last.tip_m,
                    final_deflection_m: last.deflection_m,
                }),
            });
        }
        with_joints!(self.plant.joints, N => {
            let arm = TendonArm::<N>::new(params)?;
            let initial = TendonVector::from(self.plant.initial_tension_n);
            if let Some(f) = self.plant.open_loop_tension_n {
                let r = tension_step(&arm, &initial, &TendonVector::from(f), self.plant.duration_s, self.plant.step_s, usize::MAX)?;
                let last = r.samples.last().expect("the final sample");
                return Ok(OfflineRun { final_alpha_rad: last.state.alpha.iter().copied().collect(), closed_loop: None, flexible: None });
            }
            let output: Output = self.controller.output.parse()?;
            let mut controller = ComputedTorque::new(arm.clone(), &self.controller)?;
            let (mut plant, start) = ArmPlant::at_equilibrium(arm, &initial)?;
            let from = output.value(start.alpha.as_slice())?;
            let track = ReferenceTrack::new(&self.reference, from, 1.0 / self.plant.rate_hz)?;
            let reference = SampledReference::record(track, self.plant.duration_s)?;
            let settings = ClosedLoopSettings {
                duration_s: self.plant.duration_s,
                plant_step_s: self.plant.step_s,
                criterion: StabilityCriterion::default(),
            };
            let s = simulate(&mut plant, &mut controller, &reference, &settings)?.summary;
            Ok(OfflineRun {
                final_alpha_rad: s.final_alpha.iter().copied().collect(),
                closed_loop: Some(ClosedLoopVerdict {
                    stable: s.stable,
                    diverged: s.diverged,
                    rms_error_rad: s.rms_error_rad,
                    saturated: s.saturated,
                }),
                flexible: None,
            })
        })
    }
}
