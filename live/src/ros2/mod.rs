//! A run's streams as standard ROS 2 messages in CDR: one encoding for the run's ROS 2 bag
//! (`xneck_record::ros2`) and the rmw_zenoh export of a running run (`xneck_gateway::ros2`), so
//! both carry the same bytes for the same sample.
//!
//! | topic | type | from |
//! | --- | --- | --- |
//! | `/xneck/joint_states` | `sensor_msgs/msg/JointState` | joint states: `alpha_1`…, position α, velocity α̇ |
//! | `/xneck/tensions` | `sensor_msgs/msg/JointState` | joint states: `tendon_left`, `tendon_right`, effort = the applied tensions (N) |
//! | `/xneck/reference` | `sensor_msgs/msg/JointState` | references: `q` (the controlled output) and `y` (the target), position q_d, y_d |
//! | `/xneck/tool_pose` | `geometry_msgs/msg/PoseStamped` | commanded tool poses (frame `world`) |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | the bag's once-a-second health (`xneck_record::ros2`) |
//!
//! Header stamps are the run's own (simulated or device) time. Each encoder writes the 4-byte
//! encapsulation header (plain CDR, little endian) and the message into a reused buffer:
//! nothing is allocated once the buffer has grown to the message's size.

pub mod msgs;

use byteorder::LittleEndian;
use msgs::{
    DIAGNOSTIC_ARRAY, Header, JOINT_STATE, JointStateMsg, MessageType, POSE_STAMPED, Point, Pose,
    PoseStamped, Quaternion, Time, seconds_to_ns,
};
use serde::Serialize;
use xneck_common::MAX_JOINTS;
use xneck_runtime::messages::{JointState, Reference, ToolPoseCommand};

/// The CDR encapsulation header: plain CDR, little endian, no options.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// The CDR encapsulation header: plain CDR, big endian, no options.
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// The joint names of `/xneck/joint_states`: the paper's α₁, α₂, …
pub const JOINT_NAMES: [&str; MAX_JOINTS] =
    ["alpha_1", "alpha_2", "alpha_3", "alpha_4", "alpha_5", "alpha_6", "alpha_7", "alpha_8"];
/// The names of `/xneck/tensions`.
pub const TENDON_NAMES: [&str; 2] = ["tendon_left", "tendon_right"];
/// The names of `/xneck/reference`: the controlled output and the target output.
pub const REFERENCE_NAMES: [&str; 2] = ["q", "y"];
/// The frame of the tool pose.
pub const WORLD: &str = "world";

/// A topic of a run's ROS 2 streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `/xneck/joint_states`.
    JointStates,
    /// `/xneck/tensions`.
    Tensions,
    /// `/xneck/reference`.
    Reference,
    /// `/xneck/tool_pose`.
    ToolPose,
    /// `/diagnostics`.
    Diagnostics,
}

impl Topic {
    /// Every topic, in the order of [`Topic::index`].
    pub const ALL: [Topic; 5] =
        [Topic::JointStates, Topic::Tensions, Topic::Reference, Topic::ToolPose, Topic::Diagnostics];

    /// The fully qualified topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::JointStates => "/xneck/joint_states",
            Topic::Tensions => "/xneck/tensions",
            Topic::Reference => "/xneck/reference",
            Topic::ToolPose => "/xneck/tool_pose",
            Topic::Diagnostics => "/diagnostics",
        }
    }

    /// Its message type.
    pub fn message_type(self) -> MessageType {
        match self {
            Topic::JointStates | Topic::Tensions | Topic::Reference => JOINT_STATE,
            Topic::ToolPose => POSE_STAMPED,
            Topic::Diagnostics => DIAGNOSTIC_ARRAY,
        }
    }

    /// Its place in [`Topic::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The encapsulation header, then `message` in plain CDR, into `cdr` (cleared first).
pub fn encode(cdr: &mut Vec<u8>, message: &impl Serialize) {
    cdr.clear();
    cdr.extend_from_slice(&CDR_LE);
    // Alignment counts from the writer's start: the bytes after the encapsulation header.
    cdr_encoding::to_writer::<_, LittleEndian, _>(&mut *cdr, message)
        .expect("a message of fixed-length sequences into a Vec always encodes");
}

/// The stamp of a joint state (ns of the run's time).
pub fn state_stamp_ns(state: &JointState) -> u64 {
    seconds_to_ns(state.sim_time_s)
}

fn header(stamp_ns: u64, frame_id: &str) -> Header<'_> {
    Header { stamp: Time::from_nanos(stamp_ns), frame_id }
}

/// `/xneck/joint_states` of `state` into `cdr`.
pub fn encode_joint_states(cdr: &mut Vec<u8>, state: &JointState) {
    let n = (state.joints as usize).min(MAX_JOINTS);
    let message = JointStateMsg {
        header: header(state_stamp_ns(state), ""),
        name: &JOINT_NAMES[..n],
        position: &state.alpha_rad[..n],
        velocity: &state.alpha_dot_rad_s[..n],
        effort: &[],
    };
    encode(cdr, &message);
}

/// `/xneck/tensions` of `state` (the tensions applied over the step to it) into `cdr`.
pub fn encode_tensions(cdr: &mut Vec<u8>, state: &JointState) {
    let message = JointStateMsg {
        header: header(state_stamp_ns(state), ""),
        name: &TENDON_NAMES,
        position: &[],
        velocity: &[],
        effort: &state.tension_n,
    };
    encode(cdr, &message);
}

/// The stamp of a reference sample: the time it is for (ns).
pub fn reference_stamp_ns(reference: &Reference) -> u64 {
    seconds_to_ns(reference.time_s)
}

/// `/xneck/reference` of `reference` into `cdr`.
pub fn encode_reference(cdr: &mut Vec<u8>, reference: &Reference) {
    let message = JointStateMsg {
        header: header(reference_stamp_ns(reference), ""),
        name: &REFERENCE_NAMES,
        position: &[reference.q_d, reference.y_d],
        velocity: &[],
        effort: &[],
    };
    encode(cdr, &message);
}

/// The stamp of a tool pose: the time it is for (ns).
pub fn tool_pose_stamp_ns(pose: &ToolPoseCommand) -> u64 {
    seconds_to_ns(pose.time_s)
}

/// `/xneck/tool_pose` of `pose` (its rotation vector as a quaternion) into `cdr`.
pub fn encode_tool_pose(cdr: &mut Vec<u8>, pose: &ToolPoseCommand) {
    let [x, y, z] = pose.position_m;
    let message = PoseStamped {
        header: header(tool_pose_stamp_ns(pose), WORLD),
        pose: Pose {
            position: Point { x, y, z },
            orientation: Quaternion::from_rotation_vector(pose.orientation_rad),
        },
    };
    encode(cdr, &message);
}

/// Why a CDR message was not read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Fewer bytes than the message needs.
    #[error("a CDR {what} needs {needed} bytes (got {got})")]
    Short {
        /// The type.
        what: &'static str,
        /// Bytes it needs.
        needed: usize,
        /// Bytes there are.
        got: usize,
    },
    /// An encapsulation other than plain CDR (either byte order).
    #[error("CDR encapsulation {0:02x?} is not plain CDR (00 00 or 00 01, then 00 00)")]
    Encapsulation([u8; 4]),
}

/// A `std_msgs/msg/Float64` in CDR (either byte order; trailing bytes, as a padded sample has
/// them, are ignored).
pub fn decode_float64(bytes: &[u8]) -> Result<f64, CdrError> {
    let needed = 4 + 8;
    let Some((head, body)) = bytes.split_first_chunk::<4>() else {
        return Err(CdrError::Short { what: "std_msgs/msg/Float64", needed, got: bytes.len() });
    };
    let Some(data) = body.first_chunk::<8>() else {
        return Err(CdrError::Short { what: "std_msgs/msg/Float64", needed, got: bytes.len() });
    };
    match *head {
        CDR_LE => Ok(f64::from_le_bytes(*data)),
        CDR_BE => Ok(f64::from_be_bytes(*data)),
        other => Err(CdrError::Encapsulation(other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msgs::Float64;

    #[test]
    fn a_float64_round_trips_and_bad_bytes_are_named() {
        let mut cdr = Vec::new();
        encode(&mut cdr, &Float64 { data: -12.5 });
        assert_eq!(cdr.len(), 12);
        assert_eq!(decode_float64(&cdr), Ok(-12.5));
        let mut be = CDR_BE.to_vec();
        be.extend(3.25f64.to_be_bytes());
        assert_eq!(decode_float64(&be), Ok(3.25));
        assert_eq!(
            decode_float64(&cdr[..7]).unwrap_err().to_string(),
            "a CDR std_msgs/msg/Float64 needs 12 bytes (got 7)"
        );
        let mut xcdr = cdr.clone();
        xcdr[1] = 0x07;
        assert!(matches!(decode_float64(&xcdr), Err(CdrError::Encapsulation(_))));
    }

    #[test]
    fn the_reference_names_the_output_and_the_target() {
        let reference = Reference {
            seq: 3,
            time_s: 0.003,
            publish_stamp_ns: 0,
            q_d: 0.5,
            q_d_dot: 0.0,
            q_d_dd: 0.0,
            y_d: 0.25,
            flags: 0,
            reserved: 0,
        };
        let mut cdr = Vec::new();
        encode_reference(&mut cdr, &reference);
        let n = cdr.len();
        // position[2] = [q_d, y_d] (its doubles aligned), then the counts of the empty velocity
        // and effort.
        assert_eq!(&cdr[n - 24..n - 16], &0.5f64.to_le_bytes());
        assert_eq!(&cdr[n - 16..n - 8], &0.25f64.to_le_bytes());
        assert_eq!(&cdr[n - 8..], &[0u8; 8]);
    }
}
