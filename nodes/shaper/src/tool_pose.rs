//! The shaper in tool-pose mode (`mode = "tool-pose"`): publishes the poses of a shaped tool move
//! (with its compensation tilt) to the flexible-load plant, a fixed number of samples ahead of it.
//!
//! The plant is the clock: on flexible state k the shaper publishes every pose up to k + lead.
//! Pose j is the one the plant applies over tick j: the move's (j+1)-th sample, for t = (j+1)·T.
//! The move starts from the tool position in the first state. Poses depend only on their index,
//! so lockstep and real-time runs publish the same poses — the ones `xneck shaper table1` steps
//! the load with in process.

use crate::reference::{ShaperProcessConfig, ShaperProcessError, ShaperReport};
use std::time::Duration;
use xneck_runtime::ipc::{Inlet, Outlet};
use xneck_runtime::messages::{FlexibleLoadState, ToolPoseCommand, rotation_from_tilt};
use xneck_shaper::tool_move::ToolMove;

/// The tool-pose shaper's ports.
#[derive(Debug)]
pub struct ToolShaperPorts {
    /// The flexible plant's states (the clock).
    pub states: Inlet<FlexibleLoadState>,
    /// Where the poses go.
    pub poses: Outlet<ToolPoseCommand>,
}

impl ToolShaperPorts {
    /// Every port has its partner.
    pub fn connected(&self) -> bool {
        self.states.writers() > 0 && self.poses.readers() > 0
    }
}

/// Publishes poses until `stop()` or until no state arrives for `idle` after the first.
/// `references_published` of the report counts the poses.
pub fn run(
    config: &ShaperProcessConfig,
    ports: &ToolShaperPorts,
    idle: Duration,
    mut stop: impl FnMut() -> bool,
) -> Result<ShaperReport, ShaperProcessError> {
    config.validate()?;
    let period = 1.0 / config.rate_hz;
    let mut report = ShaperReport::default();
    let mut motion: Option<ToolMove> = None;
    let mut next_seq = 0;
    while !stop() {
        let Some(state) = ports.states.receive_within(idle)? else {
            if motion.is_some() {
                break;
            }
            continue;
        };
        if !state.tool_position_m.iter().all(|p| p.is_finite()) {
            report.states_rejected += 1;
            continue;
        }
        report.states_seen += 1;
        let motion = match &mut motion {
            Some(m) => m,
            None => motion.insert(ToolMove::new(&config.tool_move, state.tool_position_m, period)?),
        };
        while next_seq <= state.seq + config.lead {
            let sample = motion.next_sample()?;
            if sample.finished && report.settle_time_s.is_none() {
                report.settle_time_s = Some((next_seq + 1) as f64 * period);
            }
            ports.poses.send(ToolPoseCommand {
                seq: next_seq,
                time_s: (next_seq + 1) as f64 * period,
                position_m: sample.position_m,
                orientation_rad: rotation_from_tilt(sample.tilt_rad),
            })?;
            next_seq += 1;
            report.references_published += 1;
        }
    }
    Ok(report)
}
