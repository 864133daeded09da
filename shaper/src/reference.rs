//! References of the controlled output for the computed-torque controller: the rest-to-rest move
//! an experiment asks for, sampled once per control period.
//!
//! [`ReferenceTrack`] yields sample k (time k·T) on its k-th call, allocation-free; the shaper
//! process publishes those samples, and [`SampledReference`] holds the same samples for an
//! in-process closed loop — so both compute bit-identical references.

use crate::error::{ShaperError, finite, positive, within};
use crate::generator::{Shaper, ShaperInput, ShaperOutput, ShaperSetup, Shaping};
use crate::profile::Trapezoid;
use crate::stage::{ModeEstimate, ShaperKind};
use serde::{Deserialize, Serialize};
use xneck_common::reference::{Quintic, ReferenceProfile, ReferenceSample};

/// The shape of the move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// Trapezoidal velocity smoothed by a moving average of length `jerk_time_s` (eq. 8–9):
    /// jerk bounded by a_max / T_j.
    #[default]
    JerkLimited,
    /// Fifth-order polynomial over `move_time_s` (the paper's Figs. 6–8 style).
    Quintic,
}

/// Largest `target_deg` in magnitude (deg): one turn.
pub const MAX_TARGET_DEG: f64 = 360.0;
/// Longest `move_time_s` (s): one day.
pub const MAX_MOVE_TIME_S: f64 = 86_400.0;
/// Largest `max_velocity_deg_s` (deg/s).
pub const MAX_VELOCITY_DEG_S: f64 = 1e4;
/// Largest `max_acceleration_deg_s2` (deg/s²).
pub const MAX_ACCELERATION_DEG_S2: f64 = 1e6;
/// Longest `jerk_time_s` (s): the moving average holds `jerk_time_s · rate` samples.
pub const MAX_JERK_TIME_S: f64 = 10.0;

/// The reference move of an experiment: from the output's value in the first state to
/// `target_deg`, starting at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReferenceConfig {
    /// jerk-limited or quintic. Default jerk-limited.
    pub profile: Profile,
    /// Final value of the controlled output (deg). Default 10; -360..=360.
    pub target_deg: f64,
    /// Quintic only: length of the move (s). Default 1; at most 86400 (one day).
    pub move_time_s: f64,
    /// Jerk-limited only: velocity limit (deg/s). Default 20; at most 1e4.
    pub max_velocity_deg_s: f64,
    /// Jerk-limited only: acceleration limit (deg/s²). Default 60; at most 1e6.
    pub max_acceleration_deg_s2: f64,
    /// Jerk-limited only: T_j, the moving average's length (s); the jerk is at most a_max / T_j
    /// (2·a_max / T_j when the cruise at v_max is shorter than T_j). Default 0.1; at most 10
    /// (its filter holds T_j / period samples).
    pub jerk_time_s: f64,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self {
            profile: Profile::JerkLimited,
            target_deg: 10.0,
            move_time_s: 1.0,
            max_velocity_deg_s: 20.0,
            max_acceleration_deg_s2: 60.0,
            jerk_time_s: 0.1,
        }
    }
}

impl ReferenceConfig {
    /// Checks the fields the profile uses; the error names the field.
    pub fn validate(&self) -> Result<(), ShaperError> {
        within("target_deg", self.target_deg, -MAX_TARGET_DEG, MAX_TARGET_DEG)?;
        match self.profile {
            Profile::Quintic => {
                positive("move_time_s", self.move_time_s)?;
                within("move_time_s", self.move_time_s, 0.0, MAX_MOVE_TIME_S)?;
            }
            Profile::JerkLimited => {
                positive("max_velocity_deg_s", self.max_velocity_deg_s)?;
                within("max_velocity_deg_s", self.max_velocity_deg_s, 0.0, MAX_VELOCITY_DEG_S)?;
                positive("max_acceleration_deg_s2", self.max_acceleration_deg_s2)?;
                within(
                    "max_acceleration_deg_s2",
                    self.max_acceleration_deg_s2,
                    0.0,
                    MAX_ACCELERATION_DEG_S2,
                )?;
                positive("jerk_time_s", self.jerk_time_s)?;
                within("jerk_time_s", self.jerk_time_s, 0.0, MAX_JERK_TIME_S)?;
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
enum Track {
    Quintic(Quintic),
    Shaped { shaper: Box<Shaper<1>>, input: ShaperInput<1>, output: ShaperOutput<1> },
}

/// The samples of one move at a fixed period: the k-th call to [`ReferenceTrack::next`] returns
/// the sample for t = k·T (k = 0 is the start, at rest).
#[derive(Debug, Clone)]
pub struct ReferenceTrack {
    track: Track,
    period_s: f64,
    next_index: u64,
    settle_time_s: f64,
}

impl ReferenceTrack {
    /// Plans the move of `config` from `from_rad`, sampled every `period_s`.
    pub fn new(config: &ReferenceConfig, from_rad: f64, period_s: f64) -> Result<Self, ShaperError> {
        config.validate()?;
        finite("from_rad", from_rad)?;
        positive("period_s", period_s)?;
        let to = config.target_deg.to_radians();
        let (track, settle_time_s) = match config.profile {
            Profile::Quintic => {
                let q = Quintic { from: from_rad, to, start_s: 0.0, duration_s: config.move_time_s };
                (Track::Quintic(q), q.settle_time_s())
            }
            Profile::JerkLimited => {
                let (v, a) =
                    (config.max_velocity_deg_s.to_radians(), config.max_acceleration_deg_s2.to_radians());
                let input = ShaperInput {
                    current_position: [from_rad],
                    target_position: [to],
                    max_velocity: v,
                    max_acceleration: a,
                    // A moving average of length T_j is the MA stage for a mode at 1/T_j, k = 1.
                    shaping: Shaping {
                        kind: ShaperKind::Ma,
                        mode: ModeEstimate { freq_hz: 1.0 / config.jerk_time_s, damping: 0.0 },
                        ..Shaping::default()
                    },
                };
                input.validate()?;
                let setup =
                    ShaperSetup { period_s, max_filter_duration_s: config.jerk_time_s + 2.0 * period_s };
                let shaper = Box::new(Shaper::new(setup)?);
                // The sampled move ends on the first sample after profile + filter.
                let end = Trapezoid::new((to - from_rad).abs(), v, a).duration_s() + config.jerk_time_s;
                (Track::Shaped { shaper, input, output: ShaperOutput::default() }, end + period_s)
            }
        };
        Ok(Self { track, period_s, next_index: 0, settle_time_s })
    }

    /// The next sample (t = k·T for the k-th call, k = 0 first). Allocates nothing.
    pub fn next_sample(&mut self) -> Result<ReferenceSample, ShaperError> {
        let k = self.next_index;
        self.next_index += 1;
        match &mut self.track {
            // Time from the index, as the controller's own loop does (no accumulated rounding).
            Track::Quintic(q) => Ok(q.sample(k as f64 * self.period_s)),
            Track::Shaped { input, .. } if k == 0 => {
                Ok(ReferenceSample { position: input.current_position[0], velocity: 0.0, acceleration: 0.0 })
            }
            Track::Shaped { shaper, input, output } => {
                shaper.update(input, output)?;
                Ok(ReferenceSample {
                    position: output.new_position[0],
                    velocity: output.new_velocity[0],
                    acceleration: output.new_acceleration[0],
                })
            }
        }
    }

    /// When the sampled move is at rest for good (s, an upper bound within one period).
    pub fn settle_time_s(&self) -> f64 {
        self.settle_time_s
    }

    /// The sample period (s).
    pub fn period_s(&self) -> f64 {
        self.period_s
    }
}

/// A track's samples, held for an in-process closed loop: `sample(t)` returns the sample of the
/// period t falls on (the last one after the end).
#[derive(Debug, Clone)]
pub struct SampledReference {
    samples: Vec<ReferenceSample>,
    period_s: f64,
    settle_time_s: f64,
}

impl SampledReference {
    /// The first `duration_s / period + 1` samples of `track`.
    pub fn record(mut track: ReferenceTrack, duration_s: f64) -> Result<Self, ShaperError> {
        let count = (duration_s / track.period_s).round() as usize + 1;
        let samples = (0..count).map(|_| track.next_sample()).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { samples, period_s: track.period_s, settle_time_s: track.settle_time_s })
    }
}

impl ReferenceProfile for SampledReference {
    fn sample(&self, time_s: f64) -> ReferenceSample {
        let k = (time_s / self.period_s).round().max(0.0) as usize;
        self.samples[k.min(self.samples.len() - 1)]
    }

    fn settle_time_s(&self) -> f64 {
        self.settle_time_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(config: &ReferenceConfig, period: f64, n: usize) -> Vec<ReferenceSample> {
        let mut track = ReferenceTrack::new(config, 0.05, period).unwrap();
        (0..n).map(|_| track.next_sample().unwrap()).collect()
    }

    #[test]
    fn jerk_limited_move_respects_its_limits_and_ends_at_rest_on_target() {
        let config = ReferenceConfig::default();
        let period = 1e-3;
        let track = ReferenceTrack::new(&config, 0.05, period).unwrap();
        let settle = track.settle_time_s();
        let s = samples(&config, period, (settle / period) as usize + 200);
        assert_eq!(s[0], ReferenceSample { position: 0.05, velocity: 0.0, acceleration: 0.0 });
        let (v, a) = (config.max_velocity_deg_s.to_radians(), config.max_acceleration_deg_s2.to_radians());
        assert!(
            s.iter()
                .all(|x| x.velocity.abs() <= v * (1.0 + 1e-12) && x.acceleration.abs() <= a * (1.0 + 1e-12))
        );
        // No acceleration steps: the jerk is bounded by a_max / T_j while the window sees one
        // acceleration edge, 2·a_max / T_j when a cruise shorter than T_j puts two in it (here).
        let jerk =
            s.windows(2).map(|w| (w[1].acceleration - w[0].acceleration).abs() / period).fold(0.0, f64::max);
        assert!(jerk <= 2.0 * a / config.jerk_time_s * (1.0 + 1e-9), "jerk {jerk}");
        assert!(jerk > a / config.jerk_time_s, "this move's cruise is shorter than T_j: jerk {jerk}");
        let after = &s[(settle / period).ceil() as usize..];
        let target = config.target_deg.to_radians();
        assert!(after.iter().all(|x| x.position == target && x.velocity == 0.0 && x.acceleration == 0.0));
        // Velocity integrates to position (trapezoidal rule, to the sampling error).
        let integrated: f64 = s.windows(2).map(|w| 0.5 * (w[0].velocity + w[1].velocity) * period).sum();
        assert!((0.05 + integrated - target).abs() < 1e-6, "{}", 0.05 + integrated - target);
    }

    #[test]
    fn quintic_track_samples_the_quintic_on_the_period_grid() {
        let config = ReferenceConfig { profile: Profile::Quintic, ..ReferenceConfig::default() };
        let q = Quintic { from: 0.05, to: 10f64.to_radians(), start_s: 0.0, duration_s: 1.0 };
        for (k, s) in samples(&config, 1e-3, 1500).iter().enumerate() {
            assert_eq!(*s, q.sample(k as f64 * 1e-3));
        }
    }

    #[test]
    fn sampled_reference_replays_the_track_bit_for_bit() {
        let config = ReferenceConfig::default();
        let replay =
            SampledReference::record(ReferenceTrack::new(&config, 0.05, 1e-3).unwrap(), 2.0).unwrap();
        for (k, s) in samples(&config, 1e-3, 2001).iter().enumerate() {
            assert_eq!(replay.sample(k as f64 * 1e-3), *s);
        }
        assert_eq!(replay.sample(5.0), replay.sample(2.0));
    }

    #[test]
    fn bad_settings_name_their_field() {
        let bad = ReferenceConfig { jerk_time_s: 0.0, ..ReferenceConfig::default() };
        assert_eq!(bad.validate().unwrap_err().to_string(), "jerk_time_s must be > 0 (got 0)");
        let bad =
            ReferenceConfig { profile: Profile::Quintic, move_time_s: -1.0, ..ReferenceConfig::default() };
        assert_eq!(bad.validate().unwrap_err().to_string(), "move_time_s must be > 0 (got -1)");
        let bad = ReferenceConfig { target_deg: f64::NAN, ..ReferenceConfig::default() };
        assert!(ReferenceTrack::new(&bad, 0.0, 1e-3).is_err());
    }
}
