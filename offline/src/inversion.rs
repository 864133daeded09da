//! A non-minimum-phase output (α1, say) made to follow a move by stable inversion with preview:
//! computed-torque control of a minimum-phase output q = J·α whose reference is the stable
//! inverse of the desired y_d(t) (`xneck_common::inversion`), beside the paper's direct
//! computed-torque control of y on the same move (which clips and diverges).
//!
//! The loop is the one of [`crate::closed_loop`]: the controller sampled at its rate, the plant
//! integrated at its fine step under the held tensions. The y_d move starts `preview_s` after
//! t = 0 so that the anti-causal start of q (which moves before y_d does) fits in the run; every
//! time in the summary is counted from the start of the move.

use crate::OfflineError;
use serde::Serialize;
use std::cmp::Ordering;
use xneck_common::analysis::{ComplexPair, Tendon};
use xneck_common::inversion::{CausalFilter, InversionPlan, InversionReference, TargetedSample};
pub use xneck_common::inversion::{MID_MOVE_ABOVE_RAD, Via};
use xneck_common::{JointVector, ModelError, Output, TendonArm, TendonVector};
use xneck_controller::{ComputedTorque, ControllerConfig, TargetSample};
use xneck_plant::arm::{ArmPlant, ArmState};

/// The tracking tolerance of `within_tolerance_s`: 0.05°.
pub const TRACKING_TOLERANCE_RAD: f64 = 0.05 * std::f64::consts::PI / 180.0;
/// Settling band: 2 % of the step.
const BAND_FRACTION: f64 = 0.02;

/// One inversion experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct InversionExperiment {
    /// The target output y = T·α.
    pub target: Output,
    /// The controlled output.
    pub via: Via,
    /// Final value of y (rad); the move starts from y at rest under [f_min, f_min].
    pub target_rad: f64,
    /// Length of the quintic move of y (s).
    pub move_time_s: f64,
    /// Preview window H (s).
    pub preview_s: f64,
    /// Simulated time after the move starts (s).
    pub duration_s: f64,
    /// Plant integration step (s); must divide the control period.
    pub plant_step_s: f64,
    /// ki of the outer integral ξ̇ = (ki/G0)·(y_d − y) (1/s); 0 turns it off.
    pub outer_ki_per_s: f64,
    /// Gains, limits and rate of the computed-torque law (its `output` is replaced by the via
    /// row, or by the target for the direct run).
    pub controller: ControllerConfig,
}

/// The controller settings of the inversion runs: q's error poles at (s + 20)², kp = 400 /s²,
/// kd = 40 /s, no integral on q (the outer integral on y replaces it), tensions in [10, 50] N at
/// 1 kHz.
pub fn default_controller() -> ControllerConfig {
    ControllerConfig { kp_per_s2: 400.0, kd_per_s: 40.0, ki_per_s3: 0.0, ..ControllerConfig::default() }
}

/// One control step of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InversionSample<const N: usize> {
    /// Time from the start of the move (s; negative during the preview lead-in).
    pub time_s: f64,
    /// Plant state.
    pub state: ArmState<N>,
    /// Target y = T·α (rad).
    pub y: f64,
    /// Its desired value y_d (rad).
    pub y_d: f64,
    /// Controlled q (rad): J·α for the inversion run, y for the direct run.
    pub q: f64,
    /// Reference of q, outer integral included (rad).
    pub q_d: f64,
    /// Tensions held until the next step (N).
    pub tensions: TendonVector,
    /// A tension limit changed the command.
    pub saturated: bool,
}

/// Figures of one run (degrees, seconds from the start of the move, newtons).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InversionSummary {
    /// `inversion` or `direct`.
    pub method: String,
    /// The controlled row.
    pub via_row: Vec<f64>,
    /// Largest |y − y_d| over the run.
    pub max_error_deg: f64,
    /// RMS of y − y_d over the run.
    pub rms_error_deg: f64,
    /// |y − y_d| at the end.
    pub final_error_deg: f64,
    /// Largest excursion of y opposite to the move, from its start value (≥ 0).
    pub wrong_way_deg: f64,
    /// When y entered the 2 % band around its final value for good (None: never).
    pub settle_time_s: Option<f64>,
    /// When |y − y_d| came within [`TRACKING_TOLERANCE_RAD`] for good (None: never).
    pub within_tolerance_s: Option<f64>,
    /// Smallest commanded tension.
    pub tension_min_n: f64,
    /// Largest commanded tension.
    pub tension_max_n: f64,
    /// A limit clipped some command.
    pub saturated: bool,
    /// The first clipped command.
    pub first_saturation_s: Option<f64>,
    /// Finite, inside the joint range, unclipped over the last second, and inside the band at the
    /// end.
    pub stable: bool,
    /// The state became non-finite or a joint left its range (the run stops there).
    pub diverged: bool,
}

/// The inverse filter's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FilterFigures {
    /// The via row J.
    pub via_row: Vec<f64>,
    /// Why that row: `auto` (search) or `given`.
    pub via_source: String,
    /// Smallest damping ratio of J's zeros at the move's start, middle and end (auto only).
    pub via_min_damping: Option<f64>,
    /// Preview window H (s).
    pub preview_s: f64,
    /// Where the map was linearized: `start` or `middle`.
    pub linearized_at: String,
    /// The active tendon.
    pub tendon: Tendon,
    /// Zeros z_i of y/f_b (the filter's modes) as [re, im] (1/s).
    pub target_zeros: Vec<ComplexPair>,
    /// Zeros p_j of q/f_b as [re, im] (1/s).
    pub via_zeros: Vec<ComplexPair>,
    /// d0 = 1/G∞.
    pub d0: f64,
    /// G0, the static gain y/q.
    pub gain_static: f64,
    /// G∞, the high-frequency gain y/q.
    pub gain_infinity: f64,
    /// Wrong-way excursion of y predicted by the linear map for this preview: q_d through the
    /// exact linear y/q (deg).
    pub predicted_wrong_way_deg: f64,
    /// Largest |y − y_d| the linear map predicts (truncation and discretization) (deg).
    pub predicted_max_error_deg: f64,
}

/// Both runs on the same move.
#[derive(Debug, Clone)]
pub struct InversionRuns<const N: usize> {
    /// The filter and the map it came from.
    pub filter: FilterFigures,
    /// Inversion run: samples and figures.
    pub inversion: (Vec<InversionSample<N>>, InversionSummary),
    /// Direct computed-torque control of the target on the same move.
    pub direct: (Vec<InversionSample<N>>, InversionSummary),
}

fn invalid(field: &'static str, rule: &'static str, value: f64) -> OfflineError {
    OfflineError::Model(ModelError::InvalidParameter { field, rule, value })
}

/// Runs the inversion and the direct run. `plant` is the simulated arm, `model` the
/// controller's (the map is computed on the controller's model: it is all the controller knows).
pub fn simulate<const N: usize>(
    plant: &TendonArm<N>,
    model: &TendonArm<N>,
    experiment: &InversionExperiment,
) -> Result<InversionRuns<N>, OfflineError> {
    let e = experiment;
    for (field, value) in [("move_time_s", e.move_time_s), ("duration_s", e.duration_s)] {
        if !(value > 0.0 && value.is_finite()) {
            return Err(invalid(field, "must be > 0 and finite", value));
        }
    }
    if !(e.outer_ki_per_s >= 0.0 && e.outer_ki_per_s.is_finite()) {
        return Err(invalid("outer_ki_per_s", "must be >= 0 and finite", e.outer_ki_per_s));
    }
    if e.duration_s < e.move_time_s + 1.0 {
        return Err(invalid("duration_s", "must leave at least 1 s after the move", e.duration_s));
    }
    let target = e.target.row::<N>()?;
    let floor = e.controller.f_min_n;
    let rest = TendonVector::from_element(floor);
    let (_, start) = ArmPlant::at_equilibrium(plant.clone(), &rest)?;
    let plan = InversionPlan::new(model, &target, &e.via, e.target_rad, floor)?;
    let map = &plan.map;
    let via = plan.via.row::<N>()?;

    let period = e.controller.period_s();
    let mut generator = InversionReference::new(
        &plan,
        start.alpha.as_slice(),
        e.target_rad,
        e.move_time_s,
        e.preview_s,
        period,
    )?;
    let lead = generator.lead_steps() as usize;
    let lead_s = lead as f64 * period;
    let y_start = generator.y_start();
    let direction = (e.target_rad - y_start).signum();
    let steps = lead + (e.duration_s / period).round() as usize;
    let reference: Vec<TargetedSample> = (0..=steps).map(|_| generator.next_sample()).collect();

    let figures = {
        let mut linear = CausalFilter::new(&map.forward, period)?;
        let predicted: Vec<f64> =
            reference.iter().map(|r| map.y0 + linear.push(r.q.position - map.q0)).collect();
        let offset = predicted[0] - y_start;
        let wrong_way = predicted.iter().map(|y| -direction * (y - offset - y_start)).fold(0.0, f64::max);
        let max_error = predicted
            .iter()
            .zip(&reference)
            .map(|(y, r)| (y - offset - r.y_d.position).abs())
            .fold(0.0, f64::max);
        FilterFigures {
            via_row: via.iter().copied().collect(),
            via_source: if plan.via_searched { "auto" } else { "given" }.into(),
            via_min_damping: plan.via_min_damping,
            preview_s: lead_s,
            linearized_at: if plan.mid_move { "middle" } else { "start" }.into(),
            tendon: map.tendon,
            target_zeros: map.target_zeros.iter().map(|z| [z.re, z.im]).collect(),
            via_zeros: map.via_zeros.iter().map(|z| [z.re, z.im]).collect(),
            d0: map.d0(),
            gain_static: map.gain_static,
            gain_infinity: map.gain_infinity,
            predicted_wrong_way_deg: wrong_way.to_degrees(),
            predicted_max_error_deg: max_error.to_degrees(),
        }
    };

    let mut inverse_ctc =
        ComputedTorque::for_inversion(model.clone(), &e.controller, &plan, e.outer_ki_per_s)?;
    let inversion =
        run(plant, &rest, &mut inverse_ctc, &target, steps, lead, e.plant_step_s, &|k| reference[k])?;
    let direct_config = ControllerConfig { output: e.target.clone(), ..e.controller.clone() };
    let mut direct_ctc = ComputedTorque::new(model.clone(), &direct_config)?.with_hold_compensation();
    let direct = run(plant, &rest, &mut direct_ctc, &target, steps, lead, e.plant_step_s, &|k| {
        TargetedSample { q: reference[k].y_d, ..reference[k] }
    })?;
    let summary = |method: &str, row: Vec<f64>, samples: &[InversionSample<N>]| {
        summarize(method, row, samples, y_start, e.target_rad, e.duration_s)
    };
    Ok(InversionRuns {
        inversion: (inversion.clone(), summary("inversion", figures.via_row.clone(), &inversion)),
        direct: (direct.clone(), summary("direct", target.iter().copied().collect(), &direct)),
        filter: figures,
    })
}

/// One closed loop from rest under `rest`, `steps` control steps of `plant_step_s` substeps:
/// `reference(k)` gives q's reference and y_d at control step k; `lead` steps come before the
/// move.
#[allow(clippy::too_many_arguments)]
pub fn run<const N: usize>(
    arm: &TendonArm<N>,
    rest: &TendonVector,
    controller: &mut ComputedTorque<N>,
    target: &JointVector<N>,
    steps: usize,
    lead: usize,
    plant_step_s: f64,
    reference: &dyn Fn(usize) -> TargetedSample,
) -> Result<Vec<InversionSample<N>>, OfflineError> {
    let period = controller.period_s();
    let dt = plant_step_s;
    let substeps = (period / dt).round();
    if !(dt > 0.0 && dt <= period) || ((substeps * dt - period) / period).abs() > 1e-9 {
        return Err(invalid("plant_step_s", "must be > 0 and divide the control period 1/rate_hz", dt));
    }
    let (mut plant, _) = ArmPlant::at_equilibrium(arm.clone(), rest)?;
    let mut samples = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        let time = k as f64 * period;
        let state = *plant.state();
        let TargetedSample { q: q_ref, y_d: y_ref, target_at_rest } = reference(k);
        let goal = TargetSample { position: y_ref.position, at_rest: target_at_rest };
        let out = controller.step_toward(&state.alpha, &state.alpha_dot, &q_ref, &goal);
        samples.push(InversionSample {
            time_s: time - lead as f64 * period,
            state,
            y: target.dot(&state.alpha),
            y_d: y_ref.position,
            q: controller.row().dot(&state.alpha),
            q_d: q_ref.position + controller.outer_offset(),
            tensions: out.tensions(),
            saturated: out.saturated(),
        });
        if !physical(&state) || k == steps {
            break;
        }
        for _ in 0..substeps as usize {
            plant.step(&out.tensions(), dt);
        }
    }
    Ok(samples)
}

/// Finite, and every joint inside ±π (where the X-joint folds flat).
fn physical<const N: usize>(state: &ArmState<N>) -> bool {
    state.alpha_dot.iter().all(|v| v.is_finite())
        && state.alpha.iter().all(|a| a.abs() < std::f64::consts::PI)
}

/// The figures of one run's samples; times from the start of the move, `duration_s` the run's
/// length after it.
pub(crate) fn summarize<const N: usize>(
    method: &str,
    via_row: Vec<f64>,
    samples: &[InversionSample<N>],
    y_start: f64,
    y_end: f64,
    duration_s: f64,
) -> InversionSummary {
    let error = |s: &InversionSample<N>| (s.y - s.y_d).abs();
    let finite = |s: &InversionSample<N>| s.y.is_finite() && s.tensions.iter().all(|f| f.is_finite());
    let last = samples.last().expect("at least the first sample");
    let diverged = !physical(&last.state) || !samples.iter().all(finite);
    let max_error = samples.iter().map(error).fold(0.0, f64::max);
    let rms = (samples.iter().map(|s| error(s).powi(2)).sum::<f64>() / samples.len() as f64).sqrt();
    let direction = (y_end - y_start).signum();
    let wrong_way = samples.iter().map(|s| -direction * (s.y - y_start)).fold(0.0, f64::max);
    let band = BAND_FRACTION * (y_end - y_start).abs();
    // The first time after which `gap` stays within `limit` (a NaN counts as outside).
    let entered = |gap: &dyn Fn(&InversionSample<N>) -> f64, limit: f64| {
        let outside = |s: &InversionSample<N>| {
            !matches!(gap(s).abs().partial_cmp(&limit), Some(Ordering::Less | Ordering::Equal))
        };
        match samples.iter().rposition(outside) {
            None => samples.first().map(|s| s.time_s),
            Some(i) if i + 1 < samples.len() && !diverged => Some(samples[i + 1].time_s),
            Some(_) => None,
        }
    };
    let settle_time_s = entered(&|s| s.y - y_end, band);
    let within_tolerance_s = entered(&|s| s.y - s.y_d, TRACKING_TOLERANCE_RAD);
    let tensions = samples.iter().flat_map(|s| s.tensions.iter().copied());
    let [tension_min_n, tension_max_n] =
        tensions.fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], f| [lo.min(f), hi.max(f)]);
    let first_saturation_s = samples.iter().find(|s| s.saturated).map(|s| s.time_s);
    let window_start = duration_s - 1.0;
    let clipped_late = samples.iter().any(|s| s.time_s >= window_start && s.saturated);
    let stable =
        !diverged && !clipped_late && (last.y - y_end).abs() <= band && last.time_s >= duration_s - 1e-9;
    InversionSummary {
        method: method.into(),
        via_row,
        max_error_deg: max_error.to_degrees(),
        rms_error_deg: rms.to_degrees(),
        final_error_deg: error(last).to_degrees(),
        wrong_way_deg: wrong_way.to_degrees(),
        settle_time_s,
        within_tolerance_s,
        tension_min_n,
        tension_max_n,
        saturated: first_saturation_s.is_some(),
        first_saturation_s,
        stable,
        diverged,
    }
}
