//! Tracking figures of the controlled output from the recorded commands: each command carries
//! the output q and its reference q_d at the state it answers, so the figures are those of
//! `xneck simulate ctc`, over the control steps the record holds.

use serde::{Deserialize, Serialize};
use xneck_runtime::messages::{COMMAND_SATURATED, TensionCommand};

/// Settling band as a fraction of the reference's move, and its floor (deg): the closed loop's
/// default stability criterion, so that the band is the one `xneck simulate ctc` reports.
const BAND_FRACTION: f64 = 0.02;
const BAND_FLOOR_DEG: f64 = 0.05;

/// How well the controlled output followed its reference, in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrackingSummary {
    /// Commands the figures are over (one per control step recorded).
    pub commands: u64,
    /// RMS of q_d − q (deg).
    pub rms_error_deg: f64,
    /// Largest |q_d − q| (deg).
    pub max_error_deg: f64,
    /// |q_d − q| at the last command (deg).
    pub final_error_deg: f64,
    /// 2 % of the reference's move |q_d(end) − q_d(start)|, at least 0.05° (deg).
    pub settling_band_deg: f64,
    /// Simulated time of the last command whose error was outside the band (0 if none was):
    /// the error stays inside from then on.
    pub settle_time_s: f64,
    /// Some command hit a tension limit.
    pub saturated: bool,
    /// Commands that hit a tension limit.
    pub saturated_commands: u64,
    /// Time of the first saturated command (s).
    pub first_saturation_s: Option<f64>,
    /// The output q at the last command (deg).
    pub final_q_deg: f64,
    /// Smallest commanded tension (N).
    pub min_tension_n: f64,
    /// Largest commanded tension (N).
    pub max_tension_n: f64,
}

/// Accumulates [`TrackingSummary`] command by command.
#[derive(Debug, Default)]
pub struct Tracking {
    commands: u64,
    sum_sq_rad: f64,
    max_rad: f64,
    first_q_d: Option<f64>,
    last: Option<(f64, f64)>,
    saturated: u64,
    first_saturation_s: Option<f64>,
    tension: Option<[f64; 2]>,
    /// (time, |error|) of every command whose error exceeds that of every later one: the last
    /// time the error left any band is found here once the band is known (at the end).
    staircase: Vec<(f64, f64)>,
}

impl Tracking {
    /// One command, answering the state of simulated time `time_s`.
    pub fn push(&mut self, command: &TensionCommand, time_s: f64) {
        let error = (command.q_d_rad - command.q_rad).abs();
        self.commands += 1;
        self.sum_sq_rad += error * error;
        self.max_rad = self.max_rad.max(error);
        self.first_q_d.get_or_insert(command.q_d_rad);
        self.last = Some((command.q_rad, command.q_d_rad));
        if command.flags & COMMAND_SATURATED != 0 {
            self.saturated += 1;
            self.first_saturation_s.get_or_insert(time_s);
        }
        let [lo, hi] = self.tension.unwrap_or([f64::INFINITY, f64::NEG_INFINITY]);
        let [f_l, f_r] = command.tension_n;
        self.tension = Some([lo.min(f_l).min(f_r), hi.max(f_l).max(f_r)]);
        while self.staircase.last().is_some_and(|&(_, e)| e <= error) {
            self.staircase.pop();
        }
        self.staircase.push((time_s, error));
    }

    /// The figures, or `None` when no command was recorded.
    pub fn summary(&self) -> Option<TrackingSummary> {
        let ((q, q_d), first_q_d, [min_tension_n, max_tension_n]) =
            (self.last?, self.first_q_d?, self.tension?);
        let band_rad = (BAND_FRACTION * (q_d - first_q_d).abs()).max(BAND_FLOOR_DEG.to_radians());
        let settle_time_s =
            self.staircase.iter().rev().find(|&&(_, e)| e > band_rad).map_or(0.0, |&(t, _)| t);
        Some(TrackingSummary {
            commands: self.commands,
            rms_error_deg: (self.sum_sq_rad / self.commands as f64).sqrt().to_degrees(),
            max_error_deg: self.max_rad.to_degrees(),
            final_error_deg: (q_d - q).abs().to_degrees(),
            settling_band_deg: band_rad.to_degrees(),
            settle_time_s,
            saturated: self.saturated > 0,
            saturated_commands: self.saturated,
            first_saturation_s: self.first_saturation_s,
            final_q_deg: q.to_degrees(),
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
        let mut tracking = Tracking::default();
        // A 1 rad move; errors 0.5, 0.1, 0.3, 0.01, 0.0 at t = 0..4; the band is 0.02 rad.
        for (t, (q, q_d, flags)) in
            [(-0.5, 0.0, 0), (0.4, 0.5, COMMAND_SATURATED), (0.7, 1.0, 0), (0.99, 1.0, 0), (1.0, 1.0, 0)]
                .into_iter()
                .enumerate()
        {
            tracking.push(&command(q, q_d, flags), t as f64);
        }
        let s = tracking.summary().unwrap();
        let rms = ((0.25 + 0.01 + 0.09 + 0.0001) / 5.0_f64).sqrt();
        assert!((s.rms_error_deg - rms.to_degrees()).abs() < 1e-12, "{s:?}");
        assert!((s.max_error_deg - 0.5_f64.to_degrees()).abs() < 1e-12);
        assert!((s.settling_band_deg - 0.02_f64.to_degrees()).abs() < 1e-12);
        assert_eq!((s.settle_time_s, s.final_error_deg), (2.0, 0.0));
        assert_eq!((s.saturated, s.saturated_commands, s.first_saturation_s), (true, 1, Some(1.0)));
        assert_eq!((s.min_tension_n, s.max_tension_n), (1.5, 3.0));
    }

    #[test]
    fn no_command_no_figures() {
        assert_eq!(Tracking::default().summary(), None);
    }
}
