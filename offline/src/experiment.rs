//! An experiment's in-process run: the arm under the computed-torque controller (of the output,
//! or of a stand-in row by stable inversion), the open-loop tension step, or a tool move on the
//! flexible load, chosen by the plant settings. `xneck run
//! --offline` prints it, and a lockstep run of the process set reproduces it bit for bit.

use crate::OfflineError;
use crate::closed_loop::{ClosedLoopSettings, StabilityCriterion, simulate};
use crate::inversion;
use crate::table1::{self, CaseFigures, RunLength};
use serde::Serialize;
use xneck_common::inversion::{InversionPlan, InversionReference, InversionSettings};
use xneck_common::{ArmParams, TendonArm, TendonVector, with_joints};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{PlantConfig, PlantModel};
use xneck_plant::excitation::ExcitationConfig;
use xneck_plant::open_loop::tension_step;
use xneck_plant::signal_path::{Direct, SignalPath};
use xneck_shaper::reference::{ReferenceConfig, ReferenceTrack, SampledReference};
use xneck_shaper::tool_move::ToolMoveConfig;

/// The sections of an experiment that its in-process run reads.
#[derive(Debug, Clone, Copy)]
pub struct ExperimentParts<'a> {
    /// The plant: model, joints, pacing, duration, step, tensions.
    pub plant: &'a PlantConfig,
    /// The control law (computed-torque experiments).
    pub controller: &'a ControllerConfig,
    /// The reference move (computed-torque experiments).
    pub reference: &'a ReferenceConfig,
    /// The tool move (flexible-load experiments).
    pub tool_move: &'a ToolMoveConfig,
    /// Control a stand-in row for the target by stable inversion (the move of the target is
    /// `reference`, a quintic).
    pub inversion: Option<&'a InversionSettings>,
    /// Open-loop experiments: the tension sequence the controller role plays.
    pub excitation: Option<&'a ExcitationConfig>,
}

/// The parameter sets of an experiment's two roles; both the embedded defaults by default.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoleParams {
    /// The world: the simulated arm the experiment runs on.
    pub plant: ArmParams,
    /// What the controller and the stable inversion believe the arm is.
    pub model: ArmParams,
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

/// Runs the experiment of `parts` in this process: on the arm `params.plant`, under the
/// controller and inversion designed on `params.model`.
pub fn run(parts: &ExperimentParts<'_>, params: &RoleParams) -> Result<OfflineRun, OfflineError> {
    run_through(parts, params, &mut Direct)
}

/// [`run`] with `path` between the arm and the controller in the computed-torque loop (a
/// device's quantization: the reference is planned from the angles it gives of the first
/// state, as the shaper role plans it from the first state it sees). The other kinds of run
/// pass the signals directly.
pub fn run_through(
    parts: &ExperimentParts<'_>,
    params: &RoleParams,
    path: &mut dyn SignalPath,
) -> Result<OfflineRun, OfflineError> {
    if parts.plant.model == PlantModel::FlexibleLoad {
        let period_s = 1.0 / parts.plant.rate_hz;
        let run = table1::simulate(
            &parts.plant.flexible,
            parts.tool_move,
            period_s,
            RunLength::Ticks(parts.plant.ticks()),
        )?;
        let last = run.trace.last().ok_or(OfflineError::NoTick)?;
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
    with_joints!(parts.plant.joints, N => {
        let arm = TendonArm::<N>::new(params.plant)?;
        let model = TendonArm::<N>::new(params.model)?;
        let initial = TendonVector::from(parts.plant.initial_tension_n);
        if let Some(excitation) = parts.excitation {
            return Ok(played(arm, &initial, parts.plant, excitation)?);
        }
        if let Some(f) = parts.plant.open_loop_tension_n {
            let r = tension_step(&arm, &initial, &TendonVector::from(f), parts.plant.duration_s, parts.plant.step_s, usize::MAX)?;
            let last = r.samples.last().expect("the final sample");
            return Ok(OfflineRun { final_alpha_rad: last.state.alpha.iter().copied().collect(), closed_loop: None, flexible: None });
        }
        if let Some(settings) = parts.inversion {
            return by_inversion(&arm, &model, parts, settings);
        }
        let output = &parts.controller.output;
        let mut controller = ComputedTorque::new(model, parts.controller)?;
        let (mut plant, start) = ArmPlant::at_equilibrium(arm, &initial)?;
        let mut seen = start.alpha;
        path.angles(start.alpha.as_slice(), seen.as_mut_slice());
        let from = output.value(seen.as_slice())?;
        let track = ReferenceTrack::new(parts.reference, from, 1.0 / parts.plant.rate_hz)?;
        let reference = SampledReference::record(track, parts.plant.duration_s)?;
        let settings = ClosedLoopSettings {
            duration_s: parts.plant.duration_s,
            plant_step_s: parts.plant.step_s,
            criterion: StabilityCriterion::default(),
        };
        let s = simulate(&mut plant, &mut controller, &reference, &settings, path)?.summary;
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

/// The excitation as the process set plays it: every tick the controller role answers state k
/// with the sequence's tension at t_k = k / rate_hz, and the plant holds it over the tick.
fn played<const N: usize>(
    arm: TendonArm<N>,
    initial: &TendonVector,
    plant: &PlantConfig,
    excitation: &ExcitationConfig,
) -> Result<OfflineRun, xneck_common::ModelError> {
    let sequence = excitation.sequence();
    let (mut arm_plant, _) = ArmPlant::at_equilibrium(arm, initial)?;
    for k in 0..plant.ticks() {
        let tensions = sequence.tension_at(k as f64 / plant.rate_hz);
        for _ in 0..plant.steps_per_tick() {
            arm_plant.step(&tensions, plant.step_s);
        }
    }
    let final_alpha_rad = arm_plant.state().alpha.iter().copied().collect();
    Ok(OfflineRun { final_alpha_rad, closed_loop: None, flexible: None })
}

/// The inversion experiment as the process set runs it: the shaper's generator and the
/// controller's law, both designed on `model`, and the ticks of the plant `arm`, in one loop.
fn by_inversion<const N: usize>(
    arm: &TendonArm<N>,
    model: &TendonArm<N>,
    parts: &ExperimentParts<'_>,
    settings: &InversionSettings,
) -> Result<OfflineRun, OfflineError> {
    let (plant, controller) = (parts.plant, parts.controller);
    let target = settings.target_row::<N>()?;
    let target_rad = parts.reference.target_deg.to_radians();
    let plan = InversionPlan::new(model, &target, &settings.via_row::<N>()?, target_rad, controller.f_min_n)?;
    let mut ctc = ComputedTorque::for_inversion(model.clone(), controller, &plan, settings.outer_ki_per_s)?;
    let initial = TendonVector::from(plant.initial_tension_n);
    let (_, start) = ArmPlant::at_equilibrium(arm.clone(), &initial)?;
    let period = 1.0 / plant.rate_hz;
    let mut generator = InversionReference::new(
        &plan,
        start.alpha.as_slice(),
        target_rad,
        parts.reference.move_time_s,
        settings.preview_s,
        period,
    )?;
    let lead = generator.lead_steps() as usize;
    let steps = plant.ticks() as usize;
    let reference: Vec<_> = (0..=steps).map(|_| generator.next_sample()).collect();
    let samples =
        inversion::run(arm, &initial, &mut ctc, &target, steps, lead, plant.step_s, &|k| reference[k])?;
    let after_move_s = steps as f64 * period - lead as f64 * period;
    let summary = inversion::summarize(
        "inversion",
        plan.via.row::<N>()?.iter().copied().collect(),
        &samples,
        generator.y_start(),
        target_rad,
        after_move_s,
    );
    let last = samples.last().ok_or(OfflineError::NoTick)?;
    let rms_error_rad = summary.rms_error_deg.to_radians();
    Ok(OfflineRun {
        final_alpha_rad: last.state.alpha.iter().copied().collect(),
        closed_loop: Some(ClosedLoopVerdict {
            stable: summary.stable,
            diverged: summary.diverged,
            rms_error_rad,
            saturated: summary.saturated,
        }),
        flexible: None,
    })
}
