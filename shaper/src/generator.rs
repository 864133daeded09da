//! The ruckig-like online generator: shaped rest-to-rest straight moves in N dimensions, one sample per
//! call to [`Shaper::update`].

use crate::error::{ShaperError, finite, in_range, positive};
use crate::filter::{Kin, StageFilter};
use crate::profile::Trapezoid;
use crate::stage::{ModeEstimate, ShaperKind, Stage};
use serde::{Deserialize, Serialize};

/// How many modes the filters can be cascaded for.
pub const MAX_MODES: usize = 2;

/// Decided once, before any move: the sample period and the buffer capacity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShaperSetup {
    /// Sample period T_e, s. Default 0.004 (the paper's controller).
    pub period_s: f64,
    /// Longest single shaping stage the buffers hold, s. Default 2.0 (a 0.5 Hz mode with k = 1 or
    /// a 3-hump EI down to 1 Hz).
    pub max_filter_duration_s: f64,
}

impl Default for ShaperSetup {
    fn default() -> Self {
        Self { period_s: 0.004, max_filter_duration_s: 2.0 }
    }
}

impl ShaperSetup {
    /// Checks both durations are > 0.
    pub fn validate(&self) -> Result<(), ShaperError> {
        positive("period_s", self.period_s)?;
        positive("max_filter_duration_s", self.max_filter_duration_s)?;
        Ok(())
    }
}

/// The shaper choice and the mode estimates it is designed for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Shaping {
    /// Filter kind. Default `ma` (the paper's jerk-limited profile).
    pub kind: ShaperKind,
    /// Estimate of the (first) mode to cancel. Default 2.2 Hz, ξ = 0.001.
    pub mode: ModeEstimate,
    /// Optional second mode: a second stage of the same kind is cascaded. Default none.
    pub second_mode: Option<ModeEstimate>,
    /// k of eq. 9 for the moving average (T_j = k/f). Default 1.
    pub fir_periods: u32,
    /// Vibration tolerance of the EI shaper. Default 0.05.
    pub ei_tolerance: f64,
}

impl Default for Shaping {
    fn default() -> Self {
        Self {
            kind: ShaperKind::Ma,
            mode: ModeEstimate::default(),
            second_mode: None,
            fir_periods: 1,
            ei_tolerance: 0.05,
        }
    }
}

impl Shaping {
    /// Unshaped: the acceleration-limited profile.
    pub fn none() -> Self {
        Self { kind: ShaperKind::None, ..Self::default() }
    }

    /// Checks the modes, `fir_periods ≥ 1` and `ei_tolerance` in [0, 0.5).
    pub fn validate(&self) -> Result<(), ShaperError> {
        if self.kind.needs_mode() {
            self.mode.validate()?;
            if let Some(m) = &self.second_mode {
                m.validate()?;
            }
        }
        if self.fir_periods == 0 {
            return Err(ShaperError::NotPositive { field: "fir_periods", value: 0.0 });
        }
        in_range("ei_tolerance", self.ei_tolerance, 0.0, 0.5)?;
        Ok(())
    }

    /// The designed stages, one per mode (none for `ShaperKind::None`).
    pub fn stages(&self) -> Result<[Option<Stage>; MAX_MODES], ShaperError> {
        self.validate()?;
        if !self.kind.needs_mode() {
            return Ok([None; MAX_MODES]);
        }
        let design = |m: &ModeEstimate| Stage::design(self.kind, m, self.fir_periods, self.ei_tolerance);
        Ok([Some(design(&self.mode)?), self.second_mode.as_ref().map(design).transpose()?])
    }
}

/// What the caller wants: a rest-to-rest straight move from `current_position` to `target_position`.
///
/// `current_position` is read when a move is planned: on the first call and on the first call with a
/// changed target, limit or shaping once the previous move has finished. During a move it is not read,
/// so the caller need not copy the output back into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaperInput<const N: usize> {
    /// Where the move starts (at rest).
    pub current_position: [f64; N],
    /// Where the move ends (at rest).
    pub target_position: [f64; N],
    /// Limit on the path velocity before shaping, units/s (shaping never raises it).
    pub max_velocity: f64,
    /// Limit on the path acceleration before shaping, units/s² (the moving average and positive impulse
    /// shapers never raise it).
    pub max_acceleration: f64,
    /// Shaper and mode estimates.
    pub shaping: Shaping,
}

impl<const N: usize> ShaperInput<N> {
    /// Checks every number: finite positions, positive limits, valid shaping.
    pub fn validate(&self) -> Result<(), ShaperError> {
        for (&c, &t) in self.current_position.iter().zip(&self.target_position) {
            finite("current_position", c)?;
            finite("target_position", t)?;
        }
        positive("max_velocity", self.max_velocity)?;
        positive("max_acceleration", self.max_acceleration)?;
        self.shaping.validate()
    }

    fn same_move(&self, other: &Self) -> bool {
        self.target_position == other.target_position
            && self.max_velocity == other.max_velocity
            && self.max_acceleration == other.max_acceleration
            && self.shaping == other.shaping
    }
}

/// Whether the move is still being output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Status {
    /// More samples follow.
    Working,
    /// At the target, at rest; later calls with the same input repeat this sample.
    Finished,
}

/// One output sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaperOutput<const N: usize> {
    /// Shaped reference position.
    pub new_position: [f64; N],
    /// Its velocity.
    pub new_velocity: [f64; N],
    /// Its acceleration.
    pub new_acceleration: [f64; N],
    /// Time since the move started, s.
    pub time_s: f64,
    /// Duration of the shaped move (profile plus shaping delay), s.
    pub duration_s: f64,
    /// Working or Finished.
    pub status: Status,
}

impl<const N: usize> Default for ShaperOutput<N> {
    fn default() -> Self {
        Self {
            new_position: [0.0; N],
            new_velocity: [0.0; N],
            new_acceleration: [0.0; N],
            time_s: 0.0,
            duration_s: 0.0,
            status: Status::Finished,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Plan<const N: usize> {
    input: ShaperInput<N>,
    start: [f64; N],
    direction: [f64; N],
    profile: Trapezoid,
    stages: usize,
    step: u64,
    duration_s: f64,
    /// The first sample time from which the filtered output is the target exactly (mathematically): the
    /// first sample at or after the profile's end plus the stage durations.
    end_s: f64,
    finished: bool,
}

/// The generator. Allocates its buffers in [`Shaper::new`]; [`Shaper::update`] never allocates.
#[derive(Debug, Clone)]
pub struct Shaper<const N: usize> {
    setup: ShaperSetup,
    filters: [StageFilter; MAX_MODES],
    plan: Option<Plan<N>>,
}

impl<const N: usize> Shaper<N> {
    /// Allocates the filter buffers for stages up to `setup.max_filter_duration_s`.
    pub fn new(setup: ShaperSetup) -> Result<Self, ShaperError> {
        setup.validate()?;
        let probe = Stage::MovingAverage { duration_s: setup.max_filter_duration_s };
        let capacity = StageFilter::span(&probe, setup.period_s);
        let filter = StageFilter::new(&probe, setup.period_s, capacity, [0.0; 3]);
        Ok(Self { setup, filters: [filter.clone(), filter], plan: None })
    }

    /// The set-up this generator was built with.
    pub fn setup(&self) -> &ShaperSetup {
        &self.setup
    }

    /// Designs the stages, loads them into `filters` and plans the profile.
    fn plan_move(
        filters: &mut [StageFilter; MAX_MODES],
        setup: &ShaperSetup,
        input: &ShaperInput<N>,
    ) -> Result<Plan<N>, ShaperError> {
        let stages = input.shaping.stages()?;
        for stage in stages.iter().flatten() {
            if StageFilter::span(stage, setup.period_s) > filters[0].capacity() {
                return Err(ShaperError::Capacity {
                    needed_s: stage.duration_s(),
                    capacity_s: setup.max_filter_duration_s,
                });
            }
        }
        let mut delta = [0.0; N];
        for (d, (t, c)) in delta.iter_mut().zip(input.target_position.iter().zip(&input.current_position)) {
            *d = t - c;
        }
        let distance = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
        let direction = delta.map(|d| if distance > 0.0 { d / distance } else { 0.0 });
        let profile = Trapezoid::new(distance, input.max_velocity, input.max_acceleration);
        let mut count = 0;
        let mut duration_s = profile.duration_s();
        for (filter, stage) in filters.iter_mut().zip(stages.iter().flatten()) {
            filter.load(stage, setup.period_s, [0.0; 3]);
            duration_s += stage.duration_s();
            count += 1;
        }
        let period = setup.period_s;
        let end_s = (profile.duration_s() / period).ceil() * period + (duration_s - profile.duration_s());
        Ok(Plan {
            input: *input,
            start: input.current_position,
            direction,
            profile,
            stages: count,
            step: 0,
            duration_s,
            end_s,
            finished: false,
        })
    }

    /// Computes the next sample (one period after the previous one) into `output`.
    pub fn update(
        &mut self,
        input: &ShaperInput<N>,
        output: &mut ShaperOutput<N>,
    ) -> Result<Status, ShaperError> {
        let plan = match &mut self.plan {
            Some(plan) if plan.input.same_move(input) => plan,
            current => {
                input.validate()?;
                if current.as_ref().is_some_and(|p| !p.finished) {
                    return Err(ShaperError::MoveInProgress);
                }
                current.insert(Self::plan_move(&mut self.filters, &self.setup, input)?)
            }
        };
        output.duration_s = plan.duration_s;
        if !plan.finished {
            plan.step += 1;
            let t = plan.step as f64 * self.setup.period_s;
            let mut k: Kin = plan.profile.sample(t);
            for filter in &mut self.filters[..plan.stages] {
                k = filter.push(k);
            }
            output.time_s = t;
            plan.finished = t >= plan.end_s - 1e-9 * self.setup.period_s;
            if !plan.finished {
                for i in 0..N {
                    output.new_position[i] = plan.start[i] + plan.direction[i] * k[0];
                    output.new_velocity[i] = plan.direction[i] * k[1];
                    output.new_acceleration[i] = plan.direction[i] * k[2];
                }
                output.status = Status::Working;
                return Ok(Status::Working);
            }
        }
        // Exactly the target (start + direction·distance could differ from it in the last bit).
        output.new_position = plan.input.target_position;
        output.new_velocity = [0.0; N];
        output.new_acceleration = [0.0; N];
        output.status = Status::Finished;
        Ok(Status::Finished)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn input3(target: [f64; 3], kind: ShaperKind, freq_hz: f64) -> ShaperInput<3> {
        ShaperInput {
            current_position: [0.1, -0.2, 0.3],
            target_position: target,
            max_velocity: 0.5,
            max_acceleration: 2.0,
            shaping: Shaping { kind, mode: ModeEstimate { freq_hz, damping: 0.01 }, ..Shaping::default() },
        }
    }

    fn run<const N: usize>(input: &ShaperInput<N>) -> (Vec<ShaperOutput<N>>, Shaper<N>) {
        let mut shaper = Shaper::new(ShaperSetup::default()).unwrap();
        let mut out = ShaperOutput::default();
        let mut samples = Vec::new();
        while shaper.update(input, &mut out).unwrap() == Status::Working {
            samples.push(out);
            assert!(samples.len() < 100_000);
        }
        samples.push(out);
        (samples, shaper)
    }

    proptest! {
        #[test]
        fn moves_reach_the_exact_target_at_rest_and_stay_on_the_line(
            t in prop::array::uniform3(-2.0f64..2.0), k in 0usize..8, f in 1.0f64..20.0,
        ) {
            let input = input3(t, ShaperKind::ALL[k], f);
            let (samples, _) = run(&input);
            let last = samples.last().unwrap();
            prop_assert_eq!(last.new_position, t);
            prop_assert_eq!(last.new_velocity, [0.0; 3]);
            // Finished within two periods after the theoretical end (one to reach a sample after the
            // profile's end, one to reach a sample after the fractional filter delay).
            prop_assert!(last.time_s >= last.duration_s && last.time_s - last.duration_s <= 0.008 + 1e-9);
            let d: Vec<f64> = (0..3).map(|i| t[i] - input.current_position[i]).collect();
            let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            for s in &samples {
                let p: Vec<f64> = (0..3).map(|i| s.new_position[i] - input.current_position[i]).collect();
                // Distance from the line through the start along d.
                let along = p.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>() / len.max(1e-300);
                let off = p.iter().zip(&d).map(|(a, b)| (a - along * b / len).powi(2)).sum::<f64>().sqrt();
                prop_assert!(off < 1e-9, "off the line by {}", off);
                prop_assert!(along >= -1e-9 && along <= len + 1e-9);
            }
        }
    }

    #[test]
    fn fir_profile_is_jerk_limited_and_longer_by_tj() {
        let f = 2.2;
        let one_d = |kind| ShaperInput {
            current_position: [0.0],
            target_position: [0.6],
            max_velocity: 0.5,
            max_acceleration: 1.0,
            shaping: Shaping { kind, mode: ModeEstimate { freq_hz: f, damping: 0.0 }, ..Shaping::default() },
        };
        let (raw, _) = run(&one_d(ShaperKind::None));
        let (fir, _) = run(&one_d(ShaperKind::Ma));
        let tj = 1.0 / f;
        assert!((fir.last().unwrap().duration_s - raw.last().unwrap().duration_s - tj).abs() < 1e-12);
        // Acceleration changes by at most a_max·T_e/T_j per sample (jerk a_max/T_j), no steps.
        let max_da = fir
            .windows(2)
            .map(|w| (w[1].new_acceleration[0] - w[0].new_acceleration[0]).abs())
            .fold(0.0, f64::max);
        assert!(max_da <= 1.0 * 0.004 / tj * (1.0 + 1e-9), "max Δa {max_da}");
        assert!(fir.iter().all(|s| s.new_acceleration[0].abs() <= 1.0 + 1e-12));
    }

    #[test]
    fn invalid_inputs_give_clear_errors() {
        let mut shaper = Shaper::<3>::new(ShaperSetup::default()).unwrap();
        let mut out = ShaperOutput::default();
        let mut bad = input3([1.0, 0.0, 0.0], ShaperKind::Zvd, 2.0);
        bad.max_velocity = -1.0;
        let e = shaper.update(&bad, &mut out).unwrap_err();
        assert_eq!(e.to_string(), "max_velocity must be > 0 (got -1)");
        bad.max_velocity = 0.5;
        bad.target_position[1] = f64::NAN;
        assert_eq!(
            shaper.update(&bad, &mut out).unwrap_err().to_string(),
            "target_position must be finite (got NaN)"
        );
        bad.target_position[1] = 0.0;
        bad.shaping.mode.freq_hz = 0.0;
        assert_eq!(shaper.update(&bad, &mut out).unwrap_err().to_string(), "freq_hz must be > 0 (got 0)");
        bad.shaping.mode.freq_hz = 2.0;
        bad.shaping.mode.damping = -0.1;
        assert_eq!(
            shaper.update(&bad, &mut out).unwrap_err().to_string(),
            "damping must be in [0, 1) (got -0.1)"
        );
        bad.shaping.mode.damping = 0.0;
        bad.shaping.mode.freq_hz = 0.1;
        assert!(matches!(shaper.update(&bad, &mut out), Err(ShaperError::Capacity { .. })));
        assert!(Shaper::<1>::new(ShaperSetup { period_s: 0.0, ..ShaperSetup::default() }).is_err());
    }

    #[test]
    fn a_changed_target_during_a_move_is_refused_then_accepted_after() {
        let mut shaper = Shaper::<3>::new(ShaperSetup::default()).unwrap();
        let mut out = ShaperOutput::default();
        let a = input3([1.0, 0.0, 0.0], ShaperKind::Zv, 3.0);
        shaper.update(&a, &mut out).unwrap();
        let mut b = a;
        b.target_position = [0.0; 3];
        assert_eq!(shaper.update(&b, &mut out), Err(ShaperError::MoveInProgress));
        while shaper.update(&a, &mut out).unwrap() == Status::Working {}
        b.current_position = out.new_position;
        assert_eq!(shaper.update(&b, &mut out), Ok(Status::Working));
    }
}
