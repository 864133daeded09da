//! The controller role without a control law: it plays a tension sequence (an identification
//! excitation, `xneck_plant::excitation`), answering every joint state with the sequence's
//! tensions at the state's tick time t_k = k / rate (not the state's own clock: a device's
//! nanosecond stamps round it, and a step's edge must fall on the same tick for every plant). The plant, or the bridge in front of real drives,
//! sees the same stream of answers as from the computed-torque controller, so an excitation
//! runs through every plant kind unchanged.

use crate::control::ControllerReport;
use xneck_common::TendonVector;
use xneck_runtime::ipc::{Inlet, IpcError, Outlet, monotonic_ns};
use xneck_runtime::messages::{JointState, TensionCommand};

/// The player's ports. Create `states` before `commands`: the plant takes a command publisher
/// as proof that the state subscriber exists.
#[derive(Debug)]
pub struct PlayerPorts {
    /// Where states come from.
    pub states: Inlet<JointState>,
    /// Where commands go.
    pub commands: Outlet<TensionCommand>,
}

impl PlayerPorts {
    /// Both ports have their partner: a plant publishing states and reading commands.
    pub fn connected(&self) -> bool {
        self.states.writers() > 0 && self.commands.readers() > 0
    }
}

/// Answers every state k with `tension_at(k / rate_hz)` until `stop()` or until no state
/// arrives for `idle` after the first one. The answer to state k is applied over (t_k, t_k+1], so the
/// plant's record holds, in row k + 1, the sequence's tension at t_k. No allocation per state.
pub fn play(
    mut tension_at: impl FnMut(f64) -> TendonVector,
    joints: usize,
    rate_hz: f64,
    ports: &PlayerPorts,
    idle: std::time::Duration,
    mut stop: impl FnMut() -> bool,
) -> Result<ControllerReport, IpcError> {
    let mut report = ControllerReport::default();
    let mut last_answered: Option<u64> = None;
    while !stop() {
        let Some(state) = ports.states.receive_within(idle)? else {
            if last_answered.is_some() {
                break;
            }
            continue;
        };
        if state.joints as usize != joints {
            report.states_rejected += 1;
            continue;
        }
        if last_answered.is_some_and(|last| state.seq <= last) {
            report.states_out_of_order += 1;
            continue;
        }
        let tensions = tension_at(state.seq as f64 / rate_hz);
        ports.commands.send(TensionCommand {
            seq: report.commands_sent,
            state_seq: state.seq,
            state_stamp_ns: state.publish_stamp_ns,
            publish_stamp_ns: monotonic_ns(),
            tension_n: [tensions[0], tensions[1]],
            q_rad: 0.0,
            q_d_rad: 0.0,
            flags: 0,
            reserved: 0,
        })?;
        report.commands_sent += 1;
        last_answered = Some(state.seq);
    }
    report.wait = ports.states.wait_report();
    Ok(report)
}
