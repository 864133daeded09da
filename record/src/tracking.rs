//! Tracking figures of a computed-torque run. The target — the output the experiment moves — is
//! followed against its desired value: where the run controls it itself, from the recorded
//! commands (each carries q and q_d at the state it answers, so the figures are those of `xneck
//! simulate ctc`); where it controls a stand-in row q = J·α for it (stable inversion), y = T·α
//! of each recorded state against the y_d of the reference for that state (the figures of
//! `xneck run --offline` and `xneck simulate inversion`), and the controlled row's own figures,
//! q against q_d from the commands, apart.

use serde::{Deserialize, Serialize};
use xneck_common::MAX_JOINTS;
use xneck_runtime::messages::{COMMAND_SATURATED, JointState, Reference, TensionCommand};

/// Settling band as a fraction of the reference's move, and its floor (deg): the closed loop's
/// default stability criterion, so that the band is the one `xneck simulate ctc` reports.
const BAND_FRACTION: f64 = 0.02;
const BAND_FLOOR_DEG: f64 = 0.05;

/// States and references waiting for their partner in [`TargetJoin`]: far more than a poll
/// reads, or than the shaper runs ahead.
const JOIN_SLOTS: usize = 1 << 15;

/// What a run's tracking figures follow.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackedTarget {
    /// The controlled output is the target: q against q_d, from the commands.
    Controlled {
        /// Its name (`alpha2`, `gamma`, `row:…`).
        name: String,
    },
    /// The target y = T·α is moved through a stand-in controlled row (stable inversion): y of
    /// the states against the references' y_d; the row's q against q_d apart.
    ByRow {
        /// The target's name (`alpha1`).
        name: String,
        /// T, one entry per joint.
        row: Vec<f64>,
        /// What the figures call the controlled row, e.g. `q = J·α (via auto)`.
        controlled: String,
    },
    /// No desired value: the controller role plays tensions (an open-loop excitation), so the
    /// run has no tracking figures.
    Untracked,
}

impl Default for TrackedTarget {
    fn default() -> Self {
        Self::Controlled { name: "q".into() }
    }
}

/// How well one output followed its desired value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct OutputTracking {
    /// The output: the target's name (`alpha1`), or what the controlled row is called.
    pub output: String,
    /// Samples the figures are over (one per control step recorded).
    pub samples: u64,
    /// RMS of the error, desired − actual (deg).
    pub rms_error_deg: f64,
    /// Largest |error| (deg).
    pub max_error_deg: f64,
    /// |error| at the last sample (deg).
    pub final_error_deg: f64,
    /// 2 % of the desired value's move |end − start|, at least 0.05° (deg).
    pub settling_band_deg: f64,
    /// Simulated time of the last sample whose error was outside the band (0 if none was):
    /// the error stays inside from then on.
    pub settle_time_s: f64,
    /// The output at the last sample (deg).
    pub final_deg: f64,
}

/// The tracking figures of a computed-torque run, in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrackingSummary {
    /// The target, the output the experiment moves (`controller.output`; with `[inversion]`, its
    /// `target`), against its desired value.
    pub target: OutputTracking,
    /// With `[inversion]`: the controlled row q = J·α against its own reference q_d, apart
    /// from the target; `None` where the target is the controlled output.
    pub controlled_row: Option<OutputTracking>,
    /// Commands recorded.
    pub commands: u64,
    /// Some command hit a tension limit.
    pub saturated: bool,
    /// Commands that hit a tension limit.
    pub saturated_commands: u64,
    /// Time of the first saturated command (s).
    pub first_saturation_s: Option<f64>,
    /// Smallest commanded tension (N).
    pub min_tension_n: f64,
    /// Largest commanded tension (N).
    pub max_tension_n: f64,
}

/// Accumulates the [`OutputTracking`] figures of one output sample by sample.
#[derive(Debug, Default)]
struct ErrorTrack {
    samples: u64,
    sum_sq_rad: f64,
    max_rad: f64,
    first_desired: Option<f64>,
    last: Option<(f64, f64)>,
    /// (time, |error|) of every sample whose error exceeds that of every later one: the last
    /// time the error left any band is found here once the band is known (at the end).
    staircase: Vec<(f64, f64)>,
}

impl ErrorTrack {
    /// The output was `actual` where `desired` was wanted, at simulated time `time_s` (samples
    /// come in time order).
    fn push(&mut self, actual: f64, desired: f64, time_s: f64) {
        let error = (desired - actual).abs();
        self.samples += 1;
        self.sum_sq_rad += error * error;
        self.max_rad = self.max_rad.max(error);
        self.first_desired.get_or_insert(desired);
        self.last = Some((actual, desired));
        while self.staircase.last().is_some_and(|&(_, e)| e <= error) {
            self.staircase.pop();
        }
        self.staircase.push((time_s, error));
    }

    /// The figures under the name `output`, or `None` before the first sample.
    fn summary(&self, output: &str) -> Option<OutputTracking> {
        let ((actual, desired), first_desired) = (self.last?, self.first_desired?);
        let band_rad = (BAND_FRACTION * (desired - first_desired).abs()).max(BAND_FLOOR_DEG.to_radians());
        let settle_time_s =
            self.staircase.iter().rev().find(|&&(_, e)| e > band_rad).map_or(0.0, |&(t, _)| t);
        Some(OutputTracking {
            output: output.to_string(),
            samples: self.samples,
            rms_error_deg: (self.sum_sq_rad / self.samples as f64).sqrt().to_degrees(),
            max_error_deg: self.max_rad.to_degrees(),
            final_error_deg: (desired - actual).abs().to_degrees(),
            settling_band_deg: band_rad.to_degrees(),
            settle_time_s,
            final_deg: actual.to_degrees(),
        })
    }
}

/// One sample of the target: y of a state and the y_d of the reference for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSample {
    /// Simulated time of the state (s).
    pub time_s: f64,
    /// y = T·α (rad).
    pub y: f64,
    /// y_d (rad).
    pub y_d: f64,
}

/// Pairs each state with the reference of the same sequence number, whichever comes first;
/// fixed-size slots, no allocation per sample.
#[derive(Debug)]
pub struct TargetJoin {
    row: [f64; MAX_JOINTS],
    /// (seq, time, y) of states whose reference has not come yet.
    states: Vec<(u64, f64, f64)>,
    /// (seq, y_d) of references whose state has not come yet.
    references: Vec<(u64, f64)>,
}

impl TargetJoin {
    /// A join for the target y = `row`·α (entries past [`MAX_JOINTS`] are ignored).
    pub fn new(row: &[f64]) -> Self {
        let mut padded = [0.0; MAX_JOINTS];
        padded.iter_mut().zip(row).for_each(|(p, r)| *p = *r);
        Self {
            row: padded,
            states: vec![(u64::MAX, 0.0, 0.0); JOIN_SLOTS],
            references: vec![(u64::MAX, 0.0); JOIN_SLOTS],
        }
    }

    /// A recorded state: its target sample if its reference came already.
    pub fn on_state(&mut self, state: &JointState) -> Option<TargetSample> {
        let joints = (state.joints as usize).min(MAX_JOINTS);
        let y = self.row[..joints].iter().zip(&state.alpha_rad[..joints]).map(|(t, a)| t * a).sum();
        let slot = state.seq as usize % JOIN_SLOTS;
        match self.references[slot] {
            (seq, y_d) if seq == state.seq => {
                self.references[slot].0 = u64::MAX;
                Some(TargetSample { time_s: state.sim_time_s, y, y_d })
            }
            _ => {
                self.states[slot] = (state.seq, state.sim_time_s, y);
                None
            }
        }
    }

    /// A recorded reference: its target sample if its state came already.
    pub fn on_reference(&mut self, reference: &Reference) -> Option<TargetSample> {
        let slot = reference.seq as usize % JOIN_SLOTS;
        match self.states[slot] {
            (seq, time_s, y) if seq == reference.seq => {
                self.states[slot].0 = u64::MAX;
                Some(TargetSample { time_s, y, y_d: reference.y_d })
            }
            _ => {
                self.references[slot] = (reference.seq, reference.y_d);
                None
            }
        }
    }
}

/// Accumulates [`TrackingSummary`]: the commands, and the target's samples where it is not the
/// controlled output.
#[derive(Debug)]
pub struct Tracking {
    target: TrackedTarget,
    /// The controlled output's q against q_d, from the commands.
    controlled: ErrorTrack,
    /// The target's y against y_d ([`TrackedTarget::ByRow`] only).
    by_row: ErrorTrack,
    commands: u64,
    saturated: u64,
    first_saturation_s: Option<f64>,
    tension: Option<[f64; 2]>,
}

impl Tracking {
    /// Figures of `target`.
    pub fn new(target: TrackedTarget) -> Self {
        Self {
            target,
            controlled: ErrorTrack::default(),
            by_row: ErrorTrack::default(),
            commands: 0,
            saturated: 0,
            first_saturation_s: None,
            tension: None,
        }
    }

    /// One command, answering the state of simulated time `time_s`.
    pub fn push(&mut self, command: &TensionCommand, time_s: f64) {
        self.controlled.push(command.q_rad, command.q_d_rad, time_s);
        self.commands += 1;
        if command.flags & COMMAND_SATURATED != 0 {
            self.saturated += 1;
            self.first_saturation_s.get_or_insert(time_s);
        }
        let [lo, hi] = self.tension.unwrap_or([f64::INFINITY, f64::NEG_INFINITY]);
        let [f_l, f_r] = command.tension_n;
        self.tension = Some([lo.min(f_l).min(f_r), hi.max(f_l).max(f_r)]);
    }

    /// One sample of a target moved through a stand-in row ([`TargetJoin`]'s).
    pub fn push_target(&mut self, sample: &TargetSample) {
        self.by_row.push(sample.y, sample.y_d, sample.time_s);
    }

    /// The figures, or `None` when no command (or, with a stand-in row, no target sample) was
    /// recorded, or nothing is tracked.
    pub fn summary(&self) -> Option<TrackingSummary> {
        let [min_tension_n, max_tension_n] = self.tension?;
        let (target, controlled_row) = match &self.target {
            TrackedTarget::Untracked => return None,
            TrackedTarget::Controlled { name } => (self.controlled.summary(name)?, None),
            TrackedTarget::ByRow { name, controlled, .. } => {
                (self.by_row.summary(name)?, self.controlled.summary(controlled))
            }
        };
        Some(TrackingSummary {
            target,
            controlled_row,
            commands: self.commands,
            saturated: self.saturated > 0,
            saturated_commands: self.saturated,
            first_saturation_s: self.first_saturation_s,
            min_tension_n,
            max_tension_n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(q: f64, q_d: f64, flags: u32) -> TensionCommand {
        TensionCommand {
            seq: 0,
            state_seq: 0,
            state_stamp_ns: 0,
            publish_stamp_ns: 0,
            tension_n: [2.0 + q, 3.0],
            q_rad: q,
            q_d_rad: q_d,
            flags,
            reserved: 0,
        }
    }

    #[test]
    fn figures_of_a_known_error_sequence() {
        let mut tracking = Tracking::new(TrackedTarget::Controlled { name: "alpha2".into() });
        // A 1 rad move; errors 0.5, 0.1, 0.3, 0.01, 0.0 at t = 0..4; the band is 0.02 rad.
        for (t, (q, q_d, flags)) in
            [(-0.5, 0.0, 0), (0.4, 0.5, COMMAND_SATURATED), (0.7, 1.0, 0), (0.99, 1.0, 0), (1.0, 1.0, 0)]
                .into_iter()
                .enumerate()
        {
            tracking.push(&command(q, q_d, flags), t as f64);
        }
        let s = tracking.summary().unwrap();
        let t = &s.target;
        let rms = ((0.25 + 0.01 + 0.09 + 0.0001) / 5.0_f64).sqrt();
        assert_eq!((t.output.as_str(), t.samples), ("alpha2", 5));
        assert!((t.rms_error_deg - rms.to_degrees()).abs() < 1e-12, "{s:?}");
        assert!((t.max_error_deg - 0.5_f64.to_degrees()).abs() < 1e-12);
        assert!((t.settling_band_deg - 0.02_f64.to_degrees()).abs() < 1e-12);
        assert_eq!((t.settle_time_s, t.final_error_deg), (2.0, 0.0));
        assert_eq!(s.controlled_row, None, "the target is the controlled output");
        assert_eq!((s.saturated, s.saturated_commands, s.first_saturation_s), (true, 1, Some(1.0)));
        assert_eq!((s.min_tension_n, s.max_tension_n), (1.5, 3.0));
    }

    fn state(seq: u64, alpha: [f64; 2]) -> JointState {
        JointState::new(seq, seq as f64 * 1e-3, &alpha, &[0.0; 2], [10.0; 2])
    }

    fn reference(seq: u64, y_d: f64) -> Reference {
        Reference {
            seq,
            time_s: 0.0,
            publish_stamp_ns: 0,
            q_d: 9.0,
            q_d_dot: 0.0,
            q_d_dd: 0.0,
            y_d,
            flags: 0,
            reserved: 0,
        }
    }

    #[test]
    fn a_target_by_row_is_its_states_against_their_references_and_the_row_is_apart() {
        let mut join = TargetJoin::new(&[1.0, 0.0]);
        let mut tracking = Tracking::new(TrackedTarget::ByRow {
            name: "alpha1".into(),
            row: vec![1.0, 0.0],
            controlled: "q = J·α (via auto)".into(),
        });
        // Reference 0 before its state, state 1 before its reference; reference 2's state never
        // comes, and a reference of another number does not pair with state 3.
        let mut samples = Vec::new();
        samples.extend(join.on_reference(&reference(0, 0.5)));
        samples.extend(join.on_state(&state(0, [0.25, 7.0])));
        samples.extend(join.on_state(&state(1, [0.5, 7.0])));
        samples.extend(join.on_reference(&reference(1, 1.0)));
        samples.extend(join.on_reference(&reference(2, 1.0)));
        samples.extend(join.on_state(&state(3, [1.0, 7.0])));
        samples.extend(join.on_reference(&reference(3 + JOIN_SLOTS as u64, 1.0)));
        assert_eq!(
            samples,
            [
                TargetSample { time_s: 0.0, y: 0.25, y_d: 0.5 },
                TargetSample { time_s: 1e-3, y: 0.5, y_d: 1.0 }
            ]
        );
        assert_eq!(tracking.summary(), None, "no command yet");
        for sample in &samples {
            tracking.push_target(sample);
        }
        tracking.push(&command(2.0, 2.0, 0), 0.0);
        let s = tracking.summary().unwrap();
        assert_eq!((s.target.output.as_str(), s.target.samples), ("alpha1", 2));
        assert!((s.target.max_error_deg - 0.5_f64.to_degrees()).abs() < 1e-12, "{s:?}");
        assert!((s.target.final_deg - 0.5_f64.to_degrees()).abs() < 1e-12, "{s:?}");
        let row = s.controlled_row.unwrap();
        assert_eq!((row.output.as_str(), row.samples, row.max_error_deg), ("q = J·α (via auto)", 1, 0.0));
    }

    #[test]
    fn no_command_no_figures() {
        assert_eq!(Tracking::new(TrackedTarget::default()).summary(), None);
    }
}
