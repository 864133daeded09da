//! The controller as a process: answers every joint state with a tension command. The control
//! law ([`crate::ComputedTorque`]) knows nothing of this module.
//!
//! The reference is the rest-to-rest quintic of [`MoveConfig`], timed by the state's sequence
//! number (t = seq / rate), so a lockstep run computes exactly what the in-process simulation
//! computes. (The shaper process will publish references instead; not built yet.)

use crate::reference::{Quintic, Reference};
use crate::{ComputedTorque, ControllerConfig};
use serde::{Deserialize, Serialize};
use std::time::Duration;
use xneck_common::JointVector;
use xneck_common::ipc::{Inlet, IpcError, Outlet, WaitStrategy, monotonic_ns};
use xneck_common::messages::{COMMAND_SATURATED, JointState, TensionCommand};

/// The reference move: from the output's value in the first state to `target_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MoveConfig {
    /// Final value of the controlled output (deg). Default 10.
    pub target_deg: f64,
    /// Length of the quintic move from t = 0 (s). Default 1.
    pub move_time_s: f64,
}

impl Default for MoveConfig {
    fn default() -> Self {
        Self { target_deg: 10.0, move_time_s: 1.0 }
    }
}

/// Settings of the controller process.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerProcessConfig {
    /// The control law.
    pub controller: ControllerConfig,
    /// The reference move.
    pub reference: MoveConfig,
    /// How the controller waits for states. Default event.
    pub wait: WaitStrategy,
}

/// The controller's ports. Create `states` before `commands`: the plant takes a command
/// publisher as proof that the state subscriber exists.
#[derive(Debug)]
pub struct ControllerPorts {
    /// Where states come from.
    pub states: Inlet<JointState>,
    /// Where commands go.
    pub commands: Outlet<TensionCommand>,
}

/// What one controller run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ControllerReport {
    /// States answered.
    pub commands_sent: u64,
    /// Commands that hit a tension limit.
    pub saturated_commands: u64,
    /// States refused (wrong joint count, non-finite values).
    pub states_rejected: u64,
}

/// Answers states until `stop()` or until no state arrives for `idle` after the first one.
pub fn run<const N: usize>(
    controller: &mut ComputedTorque<N>,
    reference_move: &MoveConfig,
    ports: &ControllerPorts,
    idle: Duration,
    mut stop: impl FnMut() -> bool,
) -> Result<ControllerReport, IpcError> {
    let mut report = ControllerReport::default();
    let mut reference: Option<Quintic> = None;
    let period = controller.period_s();
    while !stop() {
        let Some(state) = ports.states.receive_within(idle)? else {
            if reference.is_some() {
                break;
            }
            continue;
        };
        let valid = state.joints as usize == N
            && state.alpha_rad.iter().chain(state.alpha_dot_rad_s.iter()).all(|v| v.is_finite());
        if !valid {
            report.states_rejected += 1;
            continue;
        }
        let alpha = JointVector::<N>::from_fn(|i, _| state.alpha_rad[i]);
        let alpha_dot = JointVector::<N>::from_fn(|i, _| state.alpha_dot_rad_s[i]);
        let quintic = *reference.get_or_insert(Quintic {
            from: controller.row().dot(&alpha),
            to: reference_move.target_deg.to_radians(),
            start_s: 0.0,
            duration_s: reference_move.move_time_s,
        });
        // Time from the sequence number, as the in-process loop does (no accumulated rounding).
        let wanted = quintic.sample(state.seq as f64 * period);
        let out = controller.step(&alpha, &alpha_dot, &wanted);
        let tensions = out.tensions();
        ports.commands.send(TensionCommand {
            seq: report.commands_sent,
            state_seq: state.seq,
            state_stamp_ns: state.publish_stamp_ns,
            publish_stamp_ns: monotonic_ns(),
            tension_n: [tensions[0], tensions[1]],
            q_rad: out.q,
            q_d_rad: wanted.position,
            flags: if out.saturated() { COMMAND_SATURATED } else { 0 },
            reserved: 0,
        })?;
        report.commands_sent += 1;
        report.saturated_commands += u64::from(out.saturated());
    }
    Ok(report)
}
