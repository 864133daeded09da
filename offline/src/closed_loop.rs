//! Closed loop in process: the arm plant integrated at its fine step, the computed-torque
//! controller sampled at its own rate with a zero-order hold on the tensions. Deterministic:
//! time is the step count, nothing reads a clock.
//!
//! It lives here, beside the other offline experiments, so that neither the controller crate
//! nor the plant crate links the other.

use xneck_common::reference::{Quintic, ReferenceProfile, ReferenceSample};
use xneck_common::{JointVector, TendonArm, TendonVector};
use xneck_controller::{ComputedTorque, ControllerError};
use xneck_plant::arm::{ArmPlant, ArmState};
use xneck_plant::signal_path::{Direct, SignalPath};

/// One record per control step: the state measured, the reference, the command then held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosedLoopSample<const N: usize> {
    /// Simulated time (s).
    pub time_s: f64,
    /// Plant state at that time.
    pub state: ArmState<N>,
    /// Measured output q = J·α (rad).
    pub q: f64,
    /// The reference at that time.
    pub reference: ReferenceSample,
    /// Tensions commanded and held until the next control step (N).
    pub tensions: TendonVector,
    /// A tension limit changed the command.
    pub saturated: bool,
}

/// When a run counts as stable.
///
/// The closed loop is stable when the whole run stays finite and inside the joints' range
/// (|α_i| < `joint_limit_rad`), and over the last `window_s` of the run (which must start after
/// the reference has come to rest) no tension limit is hit and the tracking error stays inside
/// the settling band (`band_fraction` of the move, at least `band_floor_rad`). Under computed-torque control q follows its reference exactly as long as
/// the tensions are free; an unstable zero dynamics (the other joints running away) then shows
/// as tensions growing until they saturate, after which q leaves the band. Joints left free are
/// not required to be at rest: a stable zero dynamics may still ring slowly (its figure is
/// reported as the window's largest joint rate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StabilityCriterion {
    /// Length of the final window (s). Default 1.
    pub window_s: f64,
    /// Settling band as a fraction of |q_end − q_start|. Default 0.02 (the usual 2 % band).
    pub band_fraction: f64,
    /// Smallest settling band (rad). Default 0.05°.
    pub band_floor_rad: f64,
    /// End of each joint's range (rad). Default π, where the X-joint folds flat: past it the
    /// motion is no longer physical, even if q later comes back to its reference.
    pub joint_limit_rad: f64,
}

impl Default for StabilityCriterion {
    fn default() -> Self {
        Self {
            window_s: 1.0,
            band_fraction: 0.02,
            band_floor_rad: 0.05_f64.to_radians(),
            joint_limit_rad: std::f64::consts::PI,
        }
    }
}

/// How long and how finely to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosedLoopSettings {
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Plant integration step (s); must divide the control period.
    pub plant_step_s: f64,
    /// The stability decision.
    pub criterion: StabilityCriterion,
}

/// What a run did, in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSummary<const N: usize> {
    /// The [`StabilityCriterion`] holds.
    pub stable: bool,
    /// Some state or tension became non-finite, or a joint left its range.
    pub diverged: bool,
    /// RMS of q_d − q over the whole run (rad).
    pub rms_error_rad: f64,
    /// Largest |q_d − q| over the whole run (rad).
    pub max_error_rad: f64,
    /// Largest |q_d − q| in the final window (rad).
    pub window_max_error_rad: f64,
    /// The settling band the final window was held to (rad).
    pub band_rad: f64,
    /// Largest joint rate in the final window (rad/s).
    pub window_max_rate_rad_s: f64,
    /// A tension limit was hit at some control step.
    pub saturated: bool,
    /// A tension limit was hit in the final window.
    pub saturated_in_window: bool,
    /// Time of the first saturated control step (s).
    pub first_saturation_s: Option<f64>,
    /// α at the end (rad).
    pub final_alpha: JointVector<N>,
    /// Smallest and largest commanded tension over the run (N).
    pub tension_range_n: [f64; 2],
}

/// A finished run: every control-step sample and the summary.
#[derive(Debug, Clone)]
pub struct ClosedLoopRun<const N: usize> {
    /// One sample per control step, t = 0 first.
    pub samples: Vec<ClosedLoopSample<N>>,
    /// Verdict and figures.
    pub summary: ClosedLoopSummary<N>,
}

fn invalid(field: &'static str, rule: &'static str, value: f64) -> ControllerError {
    ControllerError::InvalidSetting { field, rule, value }
}

/// Runs `controller` against `plant` following `reference` for `settings.duration_s`, through
/// `path` (what the controller is given of the state, what the arm gets of the tensions; the
/// samples keep the arm's true state and the tensions commanded).
pub fn simulate<const N: usize>(
    plant: &mut ArmPlant<N>,
    controller: &mut ComputedTorque<N>,
    reference: &dyn ReferenceProfile,
    settings: &ClosedLoopSettings,
    path: &mut dyn SignalPath,
) -> Result<ClosedLoopRun<N>, ControllerError> {
    let period = controller.period_s();
    let dt = settings.plant_step_s;
    if !(dt > 0.0 && dt <= period) {
        return Err(invalid("plant_step_s", "must be > 0 and <= the control period", dt));
    }
    let substeps = (period / dt).round();
    if ((substeps * dt - period) / period).abs() > 1e-9 {
        return Err(invalid("plant_step_s", "must divide the control period 1/rate_hz", dt));
    }
    let window_start = settings.duration_s - settings.criterion.window_s;
    if !(settings.criterion.window_s > 0.0 && window_start >= reference.settle_time_s()) {
        return Err(invalid(
            "duration_s",
            "must leave the stability window after the reference comes to rest",
            settings.duration_s,
        ));
    }
    let control_steps = (settings.duration_s / period).round() as usize;
    let mut samples = Vec::with_capacity(control_steps + 1);
    for k in 0..=control_steps {
        // Time from the step count, so that no rounding drift accumulates.
        let time_s = k as f64 * period;
        let state = *plant.state();
        let reference_now = reference.sample(time_s);
        let (mut alpha, mut rate) = (state.alpha, state.alpha_dot);
        path.measure(
            state.alpha.as_slice(),
            state.alpha_dot.as_slice(),
            alpha.as_mut_slice(),
            rate.as_mut_slice(),
        );
        let command = controller.step(&alpha, &rate, &reference_now);
        samples.push(ClosedLoopSample {
            time_s,
            state,
            q: command.q,
            reference: reference_now,
            tensions: command.tensions(),
            saturated: command.saturated(),
        });
        if k == control_steps {
            break;
        }
        let f = command.tensions();
        let applied = TendonVector::from(path.apply([f[0], f[1]]));
        for _ in 0..substeps as usize {
            plant.step(&applied, dt);
        }
    }
    let move_span =
        (reference.sample(reference.settle_time_s()).position - reference.sample(0.0).position).abs();
    let summary = summarize(&samples, window_start, move_span, &settings.criterion);
    Ok(ClosedLoopRun { samples, summary })
}

fn summarize<const N: usize>(
    samples: &[ClosedLoopSample<N>],
    window_start_s: f64,
    move_span: f64,
    criterion: &StabilityCriterion,
) -> ClosedLoopSummary<N> {
    let error = |s: &ClosedLoopSample<N>| (s.reference.position - s.q).abs();
    let physical = |s: &ClosedLoopSample<N>| {
        let finite = s.state.alpha_dot.iter().chain(s.tensions.iter()).all(|v| v.is_finite());
        // NaN fails the comparison, so this also requires finite angles.
        finite && s.state.alpha.iter().all(|a| a.abs() < criterion.joint_limit_rad)
    };
    let window = || samples.iter().filter(|s| s.time_s >= window_start_s - 1e-12);
    let max_of = |values: &mut dyn Iterator<Item = f64>| values.fold(0.0_f64, |m, v| m.max(v));
    // f64::max ignores NaN, so the maxima below hide it: non-finite runs are caught here.
    let diverged = !samples.iter().all(physical);
    let rms_error_rad = (samples.iter().map(|s| error(s).powi(2)).sum::<f64>() / samples.len() as f64).sqrt();
    let max_error_rad = max_of(&mut samples.iter().map(error));
    let window_max_error_rad = max_of(&mut window().map(error));
    let window_max_rate_rad_s = max_of(&mut window().map(|s| s.state.alpha_dot.amax()));
    let saturated_in_window = window().any(|s| s.saturated);
    let first_saturation_s = samples.iter().find(|s| s.saturated).map(|s| s.time_s);
    let band_rad = (criterion.band_fraction * move_span).max(criterion.band_floor_rad);
    let tensions = samples.iter().flat_map(|s| s.tensions.iter().copied());
    let tension_range_n =
        tensions.fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], f| [lo.min(f), hi.max(f)]);
    let stable = !diverged && !saturated_in_window && window_max_error_rad <= band_rad;
    ClosedLoopSummary {
        stable,
        diverged,
        rms_error_rad,
        max_error_rad,
        window_max_error_rad,
        band_rad,
        window_max_rate_rad_s,
        saturated: first_saturation_s.is_some(),
        saturated_in_window,
        first_saturation_s,
        final_alpha: samples.last().expect("at least the t = 0 sample").state.alpha,
        tension_range_n,
    }
}

/// A rest-to-rest experiment as in the paper's Figs. 6–8.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestToRest {
    /// Final value of the output (rad); the motion starts from the output's value at rest.
    pub target_rad: f64,
    /// Length of the quintic move, starting at t = 0 (s).
    pub move_time_s: f64,
    /// Duration, step and stability decision.
    pub settings: ClosedLoopSettings,
}

/// Runs `experiment` with the plant `arm` starting at rest in the equilibrium of
/// [f_min, f_min] (the tensions the controller holds at rest).
pub fn rest_to_rest<const N: usize>(
    arm: TendonArm<N>,
    controller: &mut ComputedTorque<N>,
    experiment: &RestToRest,
) -> Result<ClosedLoopRun<N>, ControllerError> {
    if !(experiment.move_time_s > 0.0 && experiment.move_time_s.is_finite()) {
        return Err(invalid("move_time_s", "must be > 0 and finite", experiment.move_time_s));
    }
    let rest = TendonVector::from_element(controller.limits().min_n);
    let (mut plant, start) = ArmPlant::at_equilibrium(arm, &rest)?;
    let reference = Quintic {
        from: controller.row().dot(&start.alpha),
        to: experiment.target_rad,
        start_s: 0.0,
        duration_s: experiment.move_time_s,
    };
    simulate(&mut plant, controller, &reference, &experiment.settings, &mut Direct)
}
