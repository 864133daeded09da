//! The figures and plots of a flexible-load run (Table I) from the recorded streams: every
//! `FlexibleLoadState` is the plant's output after a period, every `ToolPoseCommand` a commanded
//! pose, and [`CaseMeter`] turns them into the figures `xneck shaper table1` prints.
//!
//! The poses do not say when the move is over; the shaper's move is over at its first pose on
//! the target with no tilt (tested in `xneck_offline::table1`), so with the move's target
//! ([`super::RecorderConfig::tool_target_m`]) the motion ends at the state that pose produced
//! (pose j is applied over tick j: state j + 1). Without a target the whole run is motion.
//!
//! The recorder drains the streams one after the other, and a fast (lockstep) run publishes
//! thousands of states while the poses are drained, so a state is held until the pose it applied
//! is recorded (at most [`MAX_HELD`] states: a run whose shaper stopped publishing still ends).

use super::RecorderError;
use super::plots::FlexibleTrace;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use xneck_offline::table1::{CaseFigures, CaseMeter};
use xneck_plant_node::flexible::output_of;
use xneck_runtime::messages::{FlexibleLoadState, ToolPoseCommand, tilt_from_rotation};

/// The tip-error plot's file name.
pub const TIP_ERROR_PNG: &str = "tip_error.png";
/// The tool-tilt plot's file name.
pub const TILT_PNG: &str = "tilt.png";

/// States held at most for their poses (the recorder's buffer of one stream).
pub const MAX_HELD: usize = 16384;

/// Accumulates a flexible-load run's figures and curves, sample by sample (bounded memory).
#[derive(Debug, Default)]
pub struct FlexibleRecord {
    target_m: Option<[f64; 3]>,
    meter: CaseMeter,
    /// The state the move's last pose produced, once that pose was recorded.
    end_state_seq: Option<u64>,
    /// The newest pose recorded.
    newest_pose: Option<u64>,
    /// States whose pose is not recorded yet, oldest first.
    held: VecDeque<FlexibleLoadState>,
    states: u64,
    trace: FlexibleTrace,
}

impl FlexibleRecord {
    /// A record of a move ending at `target_m` (m), if known.
    pub fn new(target_m: Option<[f64; 3]>) -> Self {
        Self { target_m, ..Self::default() }
    }

    /// A recorded pose. Poses are drained before states, so the pose a state applied is
    /// normally seen first.
    pub fn on_pose(&mut self, pose: &ToolPoseCommand) {
        let tilt_rad = tilt_from_rotation(pose.orientation_rad);
        self.meter.command(tilt_rad);
        self.trace.push_command(pose.time_s, tilt_rad);
        let at_rest = self.target_m == Some(pose.position_m) && tilt_rad == [0.0; 2];
        if at_rest && self.end_state_seq.is_none() {
            self.end_state_seq = Some(pose.seq + 1);
        }
        self.newest_pose = Some(pose.seq);
        self.release(false);
    }

    /// A recorded state: measured once the pose it applied is recorded.
    pub fn on_state(&mut self, state: &FlexibleLoadState) {
        self.held.push_back(*state);
        self.release(false);
    }

    /// Measures the held states whose poses are recorded (`all`: every held state).
    fn release(&mut self, all: bool) {
        while let Some(state) = self.held.front() {
            // State 0 applied no pose; state s applied pose s - 1.
            let pose_seen = state.seq.checked_sub(1).is_none_or(|pose| self.newest_pose >= Some(pose));
            if !(all || pose_seen || self.end_state_seq.is_some() || self.held.len() > MAX_HELD) {
                break;
            }
            let output = output_of(state);
            // A lost end state: the next one recorded ends the motion.
            self.meter.output(&output, self.end_state_seq.is_some_and(|end| state.seq >= end));
            self.trace.push_output(&output);
            self.states += 1;
            self.held.pop_front();
        }
    }

    /// Measures every held state, draws [`TIP_ERROR_PNG`] and [`TILT_PNG`] into `dir`, and
    /// returns the case figures and the files written (neither without a state).
    pub fn finish(&mut self, dir: &Path) -> Result<(Option<CaseFigures>, Vec<PathBuf>), RecorderError> {
        self.release(true);
        if self.states == 0 {
            return Ok((None, Vec::new()));
        }
        let figures = self.meter.figures();
        let end = self.meter.motion_ended().then_some(figures.motion_end_s);
        self.trace.save_tip_error(&dir.join(TIP_ERROR_PNG), end)?;
        self.trace.save_tilt(&dir.join(TILT_PNG))?;
        Ok((Some(figures), vec![TIP_ERROR_PNG.into(), TILT_PNG.into()]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_runtime::messages::rotation_from_tilt;

    fn pose(seq: u64, position_m: [f64; 3], tilt_rad: [f64; 2]) -> ToolPoseCommand {
        ToolPoseCommand {
            seq,
            time_s: (seq + 1) as f64,
            position_m,
            orientation_rad: rotation_from_tilt(tilt_rad),
        }
    }

    fn state(seq: u64, tip_error_m: f64) -> FlexibleLoadState {
        FlexibleLoadState {
            seq,
            sim_time_s: seq as f64,
            publish_stamp_ns: 0,
            tool_position_m: [0.0; 3],
            tool_orientation_rad: [0.0; 3],
            tip_position_m: [0.25, tip_error_m, 0.0],
            deflection_m: [tip_error_m, 0.0],
        }
    }

    fn figures(record: &mut FlexibleRecord, tag: &str) -> Option<CaseFigures> {
        let dir = std::env::temp_dir().join(format!("xneck-flexible-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (figures, files) = record.finish(&dir).unwrap();
        for file in &files {
            assert!(dir.join(file).is_file(), "{}", file.display());
        }
        std::fs::remove_dir_all(&dir).unwrap();
        figures
    }

    /// Poses 0..=2 (pose 1 on the target but tilted: still moving; pose 2 the target at rest)
    /// and states 0..=4, the poses first or last.
    fn record(poses_first: bool) -> CaseFigures {
        let target = [1.0, 2.0, 3.0];
        let mut record = FlexibleRecord::new(Some(target));
        let poses = [(0, [0.5; 3], [0.0, 0.0]), (1, target, [3e-3, -4e-3]), (2, target, [0.0; 2])];
        let states = [(0, 0.0), (1, 0.002), (2, 0.001), (3, 0.003), (4, 0.0005)];
        let send_poses = |record: &mut FlexibleRecord| {
            for (seq, position, tilt) in poses {
                record.on_pose(&pose(seq, position, tilt));
            }
        };
        if poses_first {
            send_poses(&mut record);
        }
        for (seq, error) in states {
            record.on_state(&state(seq, error));
        }
        if !poses_first {
            send_poses(&mut record);
        }
        figures(&mut record, if poses_first { "poses-first" } else { "states-first" }).unwrap()
    }

    #[test]
    fn the_motion_ends_at_the_state_the_first_pose_at_rest_produced_whatever_arrives_first() {
        for poses_first in [true, false] {
            let f = record(poses_first);
            assert_eq!((f.motion_end_s, f.tilt_max_mrad), (3.0, 5.0), "{poses_first}");
            assert!((f.deformation_mm - 3.0).abs() < 1e-12, "{f:?}");
            assert!((f.vibration_mm - 0.5).abs() < 1e-12, "{f:?}");
        }
    }

    #[test]
    fn without_a_target_the_whole_run_is_motion_and_without_states_no_figures() {
        let mut record = FlexibleRecord::new(None);
        assert_eq!(figures(&mut record, "empty"), None);
        record.on_pose(&pose(0, [0.0; 3], [0.0; 2]));
        record.on_state(&state(1, 0.002));
        let f = figures(&mut record, "no-target").unwrap();
        assert_eq!((f.vibration_mm, f.motion_end_s), (0.0, 0.0));
        assert!((f.deformation_mm - 2.0).abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn states_without_poses_are_held_no_longer_than_the_bound() {
        let mut record = FlexibleRecord::new(Some([1.0; 3]));
        for seq in 0..(MAX_HELD as u64 + 10) {
            record.on_state(&state(seq, 0.001));
        }
        assert_eq!(record.held.len(), MAX_HELD);
        assert_eq!(record.states, 10);
    }
}
