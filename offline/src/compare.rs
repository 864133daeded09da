//! One rest-to-rest move under the same velocity, acceleration and jerk limits, planned five ways
//! and applied to the flexible load of Table I (`xneck shaper compare`):
//!
//! - the acceleration-limited profile (xneck's trapezoid, unshaped);
//! - xneck's jerk-limited profile: the trapezoid through the moving-average FIR of one period of
//!   the mode estimate (T_j = 1/f, jerk a_max/T_j);
//! - Ruckig's time-optimal jerk-limited profile (`rsruckig`) with the same limits, the jerk limit
//!   being the FIR's a_max·f;
//! - that profile followed by a ZV and by a ZVD shaper designed for the estimate.
//!
//! Each command moves the tool along y (the load's bending direction) one sample per period, as
//! Table I's moves do, and the figures come from the same trace reduction
//! ([`crate::table1::case_figures`]).

use crate::OfflineError;
use crate::table1::case_figures;
use rsruckig::prelude::{DataArrayOrVec, InputParameter, Ruckig, ThrowErrorHandler, Trajectory};
use serde::Serialize;
use xneck_plant::flexible::{FlexibleConfig, FlexibleLoad, FlexibleOutput, ToolPose};
use xneck_shaper::ShaperError;
use xneck_shaper::generator::{Shaper, ShaperInput, ShaperOutput, ShaperSetup, Shaping, Status};
use xneck_shaper::stage::{Impulses, ModeEstimate, ShaperKind};
use xneck_shaper::tool_move::{TABLE1_PERIOD_S, ToolMoveConfig};

/// Distance of the reference comparison, m.
pub const COMPARE_DISTANCE_M: f64 = 0.6;
/// Velocity limit of the reference comparison, m/s.
pub const COMPARE_MAX_VELOCITY_M_S: f64 = 0.8;
/// Acceleration limit of the reference comparison, m/s².
pub const COMPARE_MAX_ACCEL_M_S2: f64 = 2.0;

/// Longest `settle_s`, s.
pub const MAX_SETTLE_S: f64 = 600.0;

/// How a move is planned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Planner {
    /// xneck's trapezoid (acceleration-limited, unshaped).
    AccelerationLimited,
    /// xneck's trapezoid through the moving-average FIR of one period of the estimate.
    Fir,
    /// Ruckig's time-optimal jerk-limited profile.
    Ruckig,
    /// Ruckig's profile through a ZV shaper.
    RuckigZv,
    /// Ruckig's profile through a ZVD shaper.
    RuckigZvd,
}

impl Planner {
    /// Every planner, in the order of the table.
    pub const ALL: [Planner; 5] =
        [Planner::AccelerationLimited, Planner::Fir, Planner::Ruckig, Planner::RuckigZv, Planner::RuckigZvd];

    /// Name in the table and the plot.
    pub fn name(self) -> &'static str {
        match self {
            Planner::AccelerationLimited => "acceleration-limited",
            Planner::Fir => "FIR moving average",
            Planner::Ruckig => "Ruckig time-optimal",
            Planner::RuckigZv => "Ruckig + ZV",
            Planner::RuckigZvd => "Ruckig + ZVD",
        }
    }
}

/// Everything a comparison depends on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CompareSetup {
    /// The flexible load and its tool servo; the move bends it through `load.mode_y`.
    pub plant: FlexibleConfig,
    /// The mode the FIR, the jerk limit and the shapers are designed for.
    pub estimate: ModeEstimate,
    /// Length of the move along y, m.
    pub distance_m: f64,
    /// Velocity limit, m/s.
    pub max_velocity_m_s: f64,
    /// Acceleration limit, m/s².
    pub max_accel_m_s2: f64,
    /// Command and plant step period, s.
    pub period_s: f64,
    /// Simulated time after the longest move ends, s.
    pub settle_s: f64,
}

impl CompareSetup {
    /// The reference comparison (0.6 m, 0.8 m/s, 2 m/s²) on `plant`, designed for `estimate`, at
    /// Table I's period and settling time.
    pub fn new(plant: FlexibleConfig, estimate: ModeEstimate) -> Self {
        Self {
            plant,
            estimate,
            distance_m: COMPARE_DISTANCE_M,
            max_velocity_m_s: COMPARE_MAX_VELOCITY_M_S,
            max_accel_m_s2: COMPARE_MAX_ACCEL_M_S2,
            period_s: TABLE1_PERIOD_S,
            settle_s: crate::table1::SETTLE_S,
        }
    }

    /// The common jerk limit: the FIR's, a_max/T_j with T_j one period of the estimate, m/s³.
    pub fn max_jerk_m_s3(&self) -> f64 {
        self.max_accel_m_s2 * self.estimate.freq_hz
    }

    /// The quasi-static deflection under the acceleration limit, a_max/ω² of the plant's mode, m:
    /// the unit of the normalized figures.
    pub fn static_deflection_m(&self) -> f64 {
        let w = 2.0 * std::f64::consts::PI * self.plant.load.mode_y.freq_hz;
        self.max_accel_m_s2 / (w * w)
    }

    fn validate(&self) -> Result<(), OfflineError> {
        if self.distance_m.is_nan() || self.distance_m <= 0.0 {
            return Err(ShaperError::NotPositive { field: "distance_m", value: self.distance_m }.into());
        }
        let tool_move = ToolMoveConfig {
            target_m: [0.0, self.distance_m, 0.0],
            max_velocity_m_s: self.max_velocity_m_s,
            max_accel_m_s2: self.max_accel_m_s2,
            shaping: Shaping { mode: self.estimate, ..Shaping::default() },
            compensation: None,
        };
        tool_move.validate()?;
        ShaperSetup { period_s: self.period_s, ..ShaperSetup::default() }.validate()?;
        if !(0.0..=MAX_SETTLE_S).contains(&self.settle_s) {
            return Err(ShaperError::NotWithin {
                field: "settle_s",
                value: self.settle_s,
                min: 0.0,
                max: MAX_SETTLE_S,
            }
            .into());
        }
        self.plant.validate()?;
        Ok(())
    }
}

/// One planner's move on the load.
#[derive(Debug, Clone, Serialize)]
pub struct PlannerRun {
    /// Which planner.
    pub planner: Planner,
    /// Planned duration of the move (profile plus shaper delay), s.
    pub duration_s: f64,
    /// Largest tip error after the commanded motion ends, mm.
    pub vibration_mm: f64,
    /// Peak-to-peak residual tip oscillation over the static deflection a_max/ω²
    /// (2·vibration_mm/static_deflection_mm).
    pub residual: f64,
    /// Largest tip error during the commanded motion, mm.
    pub deformation_mm: f64,
    /// deformation_mm over the static deflection a_max/ω².
    pub deformation: f64,
    /// Largest commanded |velocity| over the samples, m/s.
    pub peak_velocity_m_s: f64,
    /// Largest commanded |acceleration| over the samples, m/s².
    pub peak_accel_m_s2: f64,
    /// Commanded (position m, velocity m/s, acceleration m/s²) after every period.
    #[serde(skip)]
    pub command: Vec<[f64; 3]>,
    /// The plant's outputs after every period.
    #[serde(skip)]
    pub trace: Vec<FlexibleOutput>,
}

/// The five planners side by side.
#[derive(Debug, Clone, Serialize)]
pub struct CompareReport {
    /// What was compared.
    pub setup: CompareSetup,
    /// The common jerk limit, m/s³.
    pub max_jerk_m_s3: f64,
    /// a_max/ω² of the plant's mode, mm: the unit of `residual` and `deformation`.
    pub static_deflection_mm: f64,
    /// One run per planner, in [`Planner::ALL`]'s order.
    pub runs: Vec<PlannerRun>,
}

/// Ruckig's time-optimal rest-to-rest profile of `setup`.
pub fn ruckig_profile(setup: &CompareSetup) -> Result<Trajectory<1>, OfflineError> {
    let mut input = InputParameter::<1>::new(None);
    input.target_position[0] = setup.distance_m;
    input.max_velocity[0] = setup.max_velocity_m_s;
    input.max_acceleration[0] = setup.max_accel_m_s2;
    input.max_jerk[0] = setup.max_jerk_m_s3();
    let mut trajectory = Trajectory::new(None);
    Ruckig::<1, ThrowErrorHandler>::new(None, setup.period_s)
        .calculate(&input, &mut trajectory)
        .map_err(|e| OfflineError::Planner(e.to_string()))?;
    Ok(trajectory)
}

/// (position, velocity, acceleration, jerk) of `trajectory` at `t`: the start before 0, the target
/// at rest from its end on.
pub fn ruckig_at(trajectory: &Trajectory<1>, t: f64) -> [f64; 4] {
    let t = t.clamp(0.0, trajectory.get_duration());
    let zero = || DataArrayOrVec::Stack([0.0]);
    let (mut p, mut v, mut a, mut j) = (zero(), zero(), zero(), zero());
    trajectory.at_time(
        t,
        &mut Some(&mut p),
        &mut Some(&mut v),
        &mut Some(&mut a),
        &mut Some(&mut j),
        &mut None,
    );
    if t >= trajectory.get_duration() {
        return [p[0], 0.0, 0.0, 0.0];
    }
    [p[0], v[0], a[0], j[0]]
}

/// A planner's command, sampled.
struct Command {
    /// (position, velocity, acceleration) after each period.
    samples: Vec<[f64; 3]>,
    /// Planned duration, s.
    duration_s: f64,
    /// The first sample at the target at rest, if within the samples.
    end: Option<usize>,
}

/// The command of `planner` over `samples` periods.
fn command(setup: &CompareSetup, planner: Planner, samples: usize) -> Result<Command, OfflineError> {
    let h = setup.period_s;
    let shaped_ruckig = |kind: Option<ShaperKind>| -> Result<_, OfflineError> {
        let trajectory = ruckig_profile(setup)?;
        let impulses = match kind {
            Some(kind) => Impulses::design(kind, &setup.estimate, 0.05)?,
            None => None,
        };
        let (times, amplitudes) = match &impulses {
            Some(i) => (i.times_s().to_vec(), i.amplitudes().to_vec()),
            None => (vec![0.0], vec![1.0]),
        };
        let duration = trajectory.get_duration() + impulses.as_ref().map_or(0.0, Impulses::duration_s);
        let mut out = Vec::with_capacity(samples);
        for k in 1..=samples {
            let mut sum = [0.0; 3];
            for (ti, ai) in times.iter().zip(&amplitudes) {
                let s = ruckig_at(&trajectory, k as f64 * h - ti);
                (0..3).for_each(|c| sum[c] += ai * s[c]);
            }
            out.push(sum);
        }
        let end = (1..=samples).position(|k| k as f64 * h >= duration);
        Ok(Command { samples: out, duration_s: duration, end })
    };
    let xneck = |kind: ShaperKind| -> Result<_, OfflineError> {
        let mut shaper = Shaper::<1>::new(ShaperSetup { period_s: h, ..ShaperSetup::default() })?;
        let input = ShaperInput {
            current_position: [0.0],
            target_position: [setup.distance_m],
            max_velocity: setup.max_velocity_m_s,
            max_acceleration: setup.max_accel_m_s2,
            shaping: Shaping { kind, mode: setup.estimate, ..Shaping::default() },
        };
        let mut out = ShaperOutput::default();
        let (mut samples_out, mut end) = (Vec::with_capacity(samples), None);
        for k in 0..samples {
            if shaper.update(&input, &mut out)? == Status::Finished && end.is_none() {
                end = Some(k);
            }
            samples_out.push([out.new_position[0], out.new_velocity[0], out.new_acceleration[0]]);
        }
        Ok(Command { samples: samples_out, duration_s: out.duration_s, end })
    };
    match planner {
        Planner::AccelerationLimited => xneck(ShaperKind::None),
        Planner::Fir => xneck(ShaperKind::Ma),
        Planner::Ruckig => shaped_ruckig(None),
        Planner::RuckigZv => shaped_ruckig(Some(ShaperKind::Zv)),
        Planner::RuckigZvd => shaped_ruckig(Some(ShaperKind::Zvd)),
    }
}

/// Plans the move of `setup` with every planner and runs each on the flexible load, from rest at
/// the origin, for the longest duration plus `settle_s`.
pub fn compare(setup: &CompareSetup) -> Result<CompareReport, OfflineError> {
    setup.validate()?;
    let longest = Planner::ALL
        .iter()
        .map(|p| command(setup, *p, 0).map(|c| c.duration_s))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .fold(0.0, f64::max);
    let samples = ((longest + setup.settle_s) / setup.period_s).ceil() as usize + 1;
    let unit_mm = 1e3 * setup.static_deflection_m();
    let mut runs = Vec::new();
    for planner in Planner::ALL {
        let Command { samples: command, duration_s, end } = command(setup, planner, samples)?;
        let mut plant = FlexibleLoad::new(setup.plant, ToolPose::default())?;
        let mut trace = Vec::with_capacity(samples);
        for c in &command {
            plant.step(&ToolPose { position_m: [0.0, c[0], 0.0], tilt_rad: [0.0; 2] }, setup.period_s)?;
            trace.push(plant.output());
        }
        let figures = case_figures(&trace, &[], end);
        let peak = |i: usize| command.iter().map(|c| c[i].abs()).fold(0.0, f64::max);
        runs.push(PlannerRun {
            planner,
            duration_s,
            vibration_mm: figures.vibration_mm,
            residual: 2.0 * figures.vibration_mm / unit_mm,
            deformation_mm: figures.deformation_mm,
            deformation: figures.deformation_mm / unit_mm,
            peak_velocity_m_s: peak(1),
            peak_accel_m_s2: peak(2),
            command,
            trace,
        });
    }
    Ok(CompareReport {
        setup: *setup,
        max_jerk_m_s3: setup.max_jerk_m_s3(),
        static_deflection_mm: unit_mm,
        runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_plant::flexible::ServoConfig;

    fn setup() -> CompareSetup {
        CompareSetup::new(
            FlexibleConfig { servo: ServoConfig::ideal(), ..Default::default() },
            ModeEstimate::default(),
        )
    }

    /// The time-optimal rest-to-rest duration under velocity, acceleration and jerk limits, in
    /// closed form: the acceleration phase reaches v_p in v_p/a + a/j if a is reached (v_p ≥ a²/j),
    /// else in 2·sqrt(v_p/j), covering v_p·t/2; v_p = v if two such phases fit in d.
    fn jerk_limited_duration(d: f64, v: f64, a: f64, j: f64) -> f64 {
        let ramp = |vp: f64| if vp >= a * a / j { vp / a + a / j } else { 2.0 * (vp / j).sqrt() };
        if v * ramp(v) <= d {
            return 2.0 * ramp(v) + (d - v * ramp(v)) / v;
        }
        // v_p·ramp(v_p) = d: a quadratic when a is reached, else v_p^{3/2} = d·sqrt(j)/2.
        let vp_a = 0.5 * a * (-a / j + (a * a / (j * j) + 4.0 * d / a).sqrt());
        let vp = if vp_a >= a * a / j { vp_a } else { (0.5 * d * j.sqrt()).powf(2.0 / 3.0) };
        2.0 * ramp(vp)
    }

    #[test]
    fn durations_follow_the_closed_forms_and_limits_hold() {
        let s = setup();
        let r = compare(&s).unwrap();
        let (d, v, a, j) = (s.distance_m, s.max_velocity_m_s, s.max_accel_m_s2, s.max_jerk_m_s3());
        let trapezoid = d / v + v / a;
        let run = |p: Planner| r.runs.iter().find(|x| x.planner == p).unwrap();
        assert!((run(Planner::AccelerationLimited).duration_s - trapezoid).abs() < 1e-12);
        assert!((run(Planner::Fir).duration_s - trapezoid - 1.0 / s.estimate.freq_hz).abs() < 1e-12);
        let ruckig = run(Planner::Ruckig).duration_s;
        assert!(ruckig >= trapezoid, "Ruckig {ruckig} s under the acceleration-limited bound");
        assert!((ruckig - jerk_limited_duration(d, v, a, j)).abs() < 1e-6, "Ruckig {ruckig} s");
        let zv = Impulses::design(ShaperKind::Zv, &s.estimate, 0.05).unwrap().unwrap().duration_s();
        assert!((run(Planner::RuckigZv).duration_s - ruckig - zv).abs() < 1e-12);
        // Ruckig's profile, evaluated finely, stays within the limits and ends at rest on the target.
        let trajectory = ruckig_profile(&s).unwrap();
        for k in 0..=20_000 {
            let [p, vel, acc, jerk] = ruckig_at(&trajectory, ruckig * k as f64 / 20_000.0);
            assert!(vel.abs() <= v * (1.0 + 1e-9) && acc.abs() <= a * (1.0 + 1e-9), "t {k}: {vel} {acc}");
            assert!(jerk.abs() <= j * (1.0 + 1e-9) && (-1e-9..=d + 1e-9).contains(&p), "t {k}: {jerk} {p}");
        }
        let [p, vel, acc, jerk] = ruckig_at(&trajectory, ruckig + 1.0);
        assert!((p - d).abs() < 1e-12 && [vel, acc, jerk] == [0.0; 3]);
        for run in &r.runs {
            assert!(run.peak_velocity_m_s <= v * (1.0 + 1e-9) && run.peak_accel_m_s2 <= a * (1.0 + 1e-9));
            let last = run.command.last().unwrap();
            assert!(
                (last[0] - d).abs() < 1e-12 && last[1] == 0.0,
                "{:?} ends at rest: {last:?}",
                run.planner
            );
        }
    }

    #[test]
    fn the_fir_leaves_far_less_vibration_than_the_trapezoid_and_ruckig() {
        let r = compare(&setup()).unwrap();
        let residual = |p: Planner| r.runs.iter().find(|x| x.planner == p).unwrap().residual;
        let (acc, fir, ruckig) =
            (residual(Planner::AccelerationLimited), residual(Planner::Fir), residual(Planner::Ruckig));
        assert!(fir < acc / 100.0, "FIR {fir} against acceleration-limited {acc}");
        assert!(fir < ruckig / 10.0, "FIR {fir} against Ruckig {ruckig}");
        assert!(residual(Planner::RuckigZvd) < ruckig / 10.0);
    }

    #[test]
    fn bad_setups_name_the_field() {
        let e = compare(&CompareSetup { distance_m: 0.0, ..setup() }).unwrap_err();
        assert_eq!(e.to_string(), "distance_m must be > 0 (got 0)");
        let e = compare(&CompareSetup { max_accel_m_s2: -2.0, ..setup() }).unwrap_err();
        assert_eq!(e.to_string(), "max_accel_m_s2 must be > 0 (got -2)");
        let e = compare(&CompareSetup { settle_s: -1.0, ..setup() }).unwrap_err();
        assert!(e.to_string().starts_with("settle_s must be within 0..="), "{e}");
    }
}
