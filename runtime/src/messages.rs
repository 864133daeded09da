//! Payloads exchanged between the xneck processes over iceoryx2 shared memory.
//!
//! Every payload is `#[repr(C)]`, fixed-size (arrays sized for [`MAX_JOINTS`]) and free of
//! pointers, so it can live in shared memory and be read by another process or language. The
//! `type_name` carries a version: change the layout, bump the version, and processes built from
//! different layouts refuse to connect instead of misreading each other.
//!
//! Every payload is also `bytemuck::Pod` (no padding, checked by the derive): the same bytes
//! can go over a socket (the UDP bridge, the Zenoh gateway).
//!
//! Time stamps: `sim_time_s` is the plant's simulated time; `*_stamp_ns` are CLOCK_MONOTONIC
//! nanoseconds (comparable across processes on one machine) used only for latency statistics.

use iceoryx2::prelude::ZeroCopySend;
use xneck_common::MAX_JOINTS;

/// Joint-state flag: the plant held the previous command this tick (no answer arrived in time).
pub const STATE_HELD_COMMAND: u32 = 1 << 0;
/// Joint-state flag: the plant is applying its safe tensions (watchdog).
pub const STATE_SAFE_MODE: u32 = 1 << 1;

/// Plant → controller, recorder: the arm's state at one tick.
///
/// `Pod` (no padding, checked by the derive): the same bytes can go over a socket.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::JointState.v2")]
#[repr(C)]
pub struct JointState {
    /// Tick number, 0 first; gaps prove a lost sample.
    pub seq: u64,
    /// Simulated (or device) time of the state (s).
    pub sim_time_s: f64,
    /// Monotonic clock when published (ns).
    pub publish_stamp_ns: u64,
    /// Monotonic clock when the plant received the answer to the previous state (ns): with
    /// that state's `publish_stamp_ns`, the loop's round trip. 0: no answer in time, or the
    /// plant role does not measure it.
    pub answer_received_ns: u64,
    /// Active joints; entries past it are zero.
    pub joints: u32,
    /// `STATE_*` flags.
    pub flags: u32,
    /// α (rad).
    pub alpha_rad: [f64; MAX_JOINTS],
    /// α̇ (rad/s).
    pub alpha_dot_rad_s: [f64; MAX_JOINTS],
    /// Tensions applied over the step that led to this state, [f_L, f_R] (N).
    pub tension_n: [f64; 2],
}

/// Command flag: at least one tension was clipped to f_max.
pub const COMMAND_SATURATED: u32 = 1 << 0;
/// Command flag: the minimum-tension distribution could not hold f_min.
pub const COMMAND_BELOW_MIN: u32 = 1 << 1;

/// Controller → plant, recorder: the tensions answering one state (`Pod`, like [`JointState`]).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::TensionCommand.v1")]
#[repr(C)]
pub struct TensionCommand {
    /// Command number, 0 first.
    pub seq: u64,
    /// `seq` of the state this answers (the plant matches on it).
    pub state_seq: u64,
    /// `publish_stamp_ns` of that state, echoed for round-trip statistics.
    pub state_stamp_ns: u64,
    /// Monotonic clock when published (ns).
    pub publish_stamp_ns: u64,
    /// [f_L, f_R] (N).
    pub tension_n: [f64; 2],
    /// Controlled output q and its reference q_d (rad), for the record.
    pub q_rad: f64,
    /// Reference q_d (rad).
    pub q_d_rad: f64,
    /// `COMMAND_*` flags.
    pub flags: u32,
    /// Explicit padding so the layout has no hidden bytes.
    pub reserved: u32,
}

impl TensionCommand {
    /// The controller's answer time: its state published → this command published (ns); `None`
    /// when the stamps are missing (0) or out of order.
    pub fn answer_ns(&self) -> Option<u64> {
        let sent = self.state_stamp_ns;
        (sent != 0 && self.publish_stamp_ns >= sent).then(|| self.publish_stamp_ns - sent)
    }
}

/// Reference flag: the trajectory reached its target and holds it.
pub const REFERENCE_FINISHED: u32 = 1 << 0;
/// Reference flag: the target's y_d is at rest for good (the controller's outer integral on
/// the target runs only then).
pub const REFERENCE_TARGET_AT_REST: u32 = 1 << 1;

/// Shaper → controller: the reference of the controlled output at one time, and the desired
/// value of the target output it stands for (the same value when q is the target; under stable
/// inversion q's reference is computed from y_d).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::Reference.v3")]
#[repr(C)]
pub struct Reference {
    /// Sample number: the `seq` of the joint state it is for.
    pub seq: u64,
    /// Time the sample is for (s, simulated clock).
    pub time_s: f64,
    /// Monotonic clock when published (ns).
    pub publish_stamp_ns: u64,
    /// q_d (rad), q̇_d (rad/s), q̈_d (rad/s²).
    pub q_d: f64,
    /// q̇_d (rad/s).
    pub q_d_dot: f64,
    /// q̈_d (rad/s²).
    pub q_d_dd: f64,
    /// y_d, the desired value of the target output (rad).
    pub y_d: f64,
    /// `REFERENCE_*` flags.
    pub flags: u32,
    /// Explicit padding.
    pub reserved: u32,
}

/// Shaper → flexible-load plant: the commanded tool pose.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::ToolPoseCommand.v1")]
#[repr(C)]
pub struct ToolPoseCommand {
    /// Sample number: the plant applies it over tick `seq` (from state `seq` to `seq + 1`).
    pub seq: u64,
    /// Time the pose is for (s): the plant reaches it at the end of tick `seq`, (seq + 1)·T.
    pub time_s: f64,
    /// Tool position (m), world x, y, z.
    pub position_m: [f64; 3],
    /// Tool rotation (rad) about world x, y, z (small-angle vector).
    pub orientation_rad: [f64; 3],
}

/// An outside process → shaper: a new target for the controlled output (the rmw_zenoh export's
/// `/xneck/target`). The shaper checks it against its own limits before use: a target out of
/// them is refused and counted (`targets_refused` in its report), never applied; one in them
/// starts a new move from where the reference is, once the move under way has ended.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::Target.v1")]
#[repr(C)]
pub struct Target {
    /// Message number per sender, 0 first.
    pub seq: u64,
    /// Monotonic clock when published (ns).
    pub publish_stamp_ns: u64,
    /// The target of the controlled output (degrees, as an experiment's `reference.target_deg`).
    pub target_deg: f64,
}

/// Flexible-load plant → recorder: tool and beam state.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::FlexibleLoadState.v1")]
#[repr(C)]
pub struct FlexibleLoadState {
    /// Tick number.
    pub seq: u64,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Monotonic clock when published (ns).
    pub publish_stamp_ns: u64,
    /// Actual tool position (m) and rotation (rad) after the tool servo.
    pub tool_position_m: [f64; 3],
    /// Actual tool rotation (rad).
    pub tool_orientation_rad: [f64; 3],
    /// Tip position (m).
    pub tip_position_m: [f64; 3],
    /// Deflection w in the two transverse directions (m).
    pub deflection_m: [f64; 2],
}

/// The small-angle rotation vector (about world x, y, z, rad) of a tool tilt `[θ_y, θ_z]` (the
/// flexible-load convention: about z by θ_y, then about y by −θ_z): `[0, −θ_z, θ_y]`. Exact in
/// both directions (a negation), so a tilt survives the trip through the messages bit for bit.
pub fn rotation_from_tilt(tilt_rad: [f64; 2]) -> [f64; 3] {
    [0.0, -tilt_rad[1], tilt_rad[0]]
}

/// The tilt `[θ_y, θ_z]` of a small-angle rotation vector (its x component, a roll about the
/// load axis, does not tilt the load); the inverse of [`rotation_from_tilt`].
pub fn tilt_from_rotation(rotation_rad: [f64; 3]) -> [f64; 2] {
    [rotation_rad[2], -rotation_rad[1]]
}

/// What a run-control message asks or reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RunCommand {
    /// A process has all its ports connected and waits for `Start`.
    Ready = 1,
    /// Launcher → all: begin the experiment.
    Start = 2,
    /// Launcher → all (or plant → all at the end): stop and exit cleanly.
    Stop = 3,
    /// Any → launcher: something went wrong; `detail` says what.
    Fault = 4,
}

/// Which process sent a run-control message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
#[repr(u32)]
pub enum ProcessRole {
    /// The launcher.
    Launcher = 1,
    /// The plant (simulator or hardware bridge).
    Plant = 2,
    /// The computed-torque controller.
    Controller = 3,
    /// The trajectory shaper.
    Shaper = 4,
    /// The recorder.
    Recorder = 5,
    /// A device behind a bridge (the fake device; it speaks UDP, not this protocol).
    Device = 6,
    /// A host's gateway of a run split over hosts (`xneck-gateway`; it forwards this protocol).
    Gateway = 7,
}

/// Launcher ↔ processes: readiness, start, stop, faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("xneck::RunControl.v1")]
#[repr(C)]
pub struct RunControl {
    /// Message number per sender.
    pub seq: u64,
    /// [`RunCommand`] as u32.
    pub command: u32,
    /// [`ProcessRole`] of the sender as u32.
    pub sender: u32,
    /// Fault or detail code (0 = none).
    pub detail: u32,
    /// Explicit padding.
    pub reserved: u32,
}

impl ProcessRole {
    /// Lower-case name, as in reports.
    pub fn name(self) -> &'static str {
        match self {
            ProcessRole::Launcher => "launcher",
            ProcessRole::Plant => "plant",
            ProcessRole::Controller => "controller",
            ProcessRole::Shaper => "shaper",
            ProcessRole::Recorder => "recorder",
            ProcessRole::Device => "device",
            ProcessRole::Gateway => "gateway",
        }
    }
}

impl std::fmt::Display for ProcessRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl RunControl {
    /// A message from `sender`.
    pub fn new(seq: u64, command: RunCommand, sender: ProcessRole, detail: u32) -> Self {
        Self { seq, command: command as u32, sender: sender as u32, detail, reserved: 0 }
    }

    /// The command, if it is one this version knows.
    pub fn command(&self) -> Option<RunCommand> {
        [RunCommand::Ready, RunCommand::Start, RunCommand::Stop, RunCommand::Fault]
            .into_iter()
            .find(|c| *c as u32 == self.command)
    }

    /// The sender, if it is a role this version knows.
    pub fn sender(&self) -> Option<ProcessRole> {
        [
            ProcessRole::Launcher,
            ProcessRole::Plant,
            ProcessRole::Controller,
            ProcessRole::Shaper,
            ProcessRole::Recorder,
            ProcessRole::Device,
            ProcessRole::Gateway,
        ]
        .into_iter()
        .find(|r| *r as u32 == self.sender)
    }
}

impl JointState {
    /// A state message for the first `joints` entries of `alpha`, `alpha_dot`.
    pub fn new(seq: u64, sim_time_s: f64, alpha: &[f64], alpha_dot: &[f64], tension_n: [f64; 2]) -> Self {
        let mut msg = Self {
            seq,
            sim_time_s,
            publish_stamp_ns: 0,
            answer_received_ns: 0,
            joints: alpha.len() as u32,
            flags: 0,
            alpha_rad: [0.0; MAX_JOINTS],
            alpha_dot_rad_s: [0.0; MAX_JOINTS],
            tension_n,
        };
        msg.alpha_rad[..alpha.len()].copy_from_slice(alpha);
        msg.alpha_dot_rad_s[..alpha_dot.len()].copy_from_slice(alpha_dot);
        msg
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    /// The layouts are a wire contract: sizes change only with a version bump.
    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<JointState>(), 8 * 4 + 4 * 2 + 8 * 8 * 2 + 16);
        assert_eq!(size_of::<TensionCommand>(), 8 * 4 + 16 + 16 + 8);
        assert_eq!(size_of::<Reference>(), 8 * 7 + 8);
        assert_eq!(size_of::<RunControl>(), 24);
        assert_eq!(size_of::<Target>(), 24);
    }

    #[test]
    fn tilts_round_trip_through_the_rotation_vector() {
        let tilt = [0.1f64.sqrt(), -1e-300];
        assert_eq!(tilt_from_rotation(rotation_from_tilt(tilt)), tilt);
    }

    #[test]
    fn run_control_round_trips_its_enums() {
        let m = RunControl::new(3, RunCommand::Fault, ProcessRole::Controller, 7);
        assert_eq!(m.command(), Some(RunCommand::Fault));
        assert_eq!(m.sender(), Some(ProcessRole::Controller));
        let bad = RunControl { command: 99, sender: 42, ..m };
        assert_eq!((bad.command(), bad.sender()), (None, None));
    }

    #[test]
    fn joint_state_zero_fills_unused_joints() {
        let s = JointState::new(1, 0.5, &[0.1, 0.2], &[1.0, 2.0], [20.0, 10.0]);
        assert_eq!(s.joints, 2);
        assert_eq!(&s.alpha_rad[..3], &[0.1, 0.2, 0.0]);
        assert_eq!(s.alpha_dot_rad_s[7], 0.0);
    }
}
