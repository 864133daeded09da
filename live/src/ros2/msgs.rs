//! The standard ROS 2 messages of a run's streams (the bag's and the rmw_zenoh export's), as
//! borrowed serde structs in the field order of their `.msg` definitions (plain CDR follows
//! declaration order), and those definitions as `ros2msg` schema text: the type, then each type
//! it uses after a line of 80 `=` and `MSG: <package>/<Type>`, as rosbag2 writes them; with each
//! type's REP-2011 type hash (`RIHS01_…`), which rmw_zenoh puts in its key expressions.

use serde::Serialize;

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second, 0..1e9.
    pub nanosec: u32,
}

impl Time {
    /// The stamp of a run-time `t` (s): rounded to the nanosecond; a negative or non-finite
    /// time becomes 0, one past the 32-bit seconds the largest stamp.
    pub fn from_seconds(t: f64) -> Self {
        Self::from_nanos(seconds_to_ns(t))
    }

    /// The stamp of `ns` nanoseconds.
    pub fn from_nanos(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64);
        Self { sec: sec as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }
}

/// A run-time `t` (s) in nanoseconds, rounded; negative or NaN: 0 (the saturating cast).
pub fn seconds_to_ns(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Header<'a> {
    /// When the sample is for, in the run's time.
    pub stamp: Time,
    /// The frame the data are in.
    pub frame_id: &'a str,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct JointStateMsg<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// Joint names.
    pub name: &'a [&'a str],
    /// Positions (rad), one per name or none.
    pub position: &'a [f64],
    /// Velocities (rad/s), one per name or none.
    pub velocity: &'a [f64],
    /// Efforts (here N), one per name or none.
    pub effort: &'a [f64],
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// The rotation by the rotation vector `v` (axis · angle, rad).
    pub fn from_rotation_vector(v: [f64; 3]) -> Self {
        let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if angle == 0.0 {
            return Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
        }
        let s = (angle / 2.0).sin() / angle;
        Self { x: v[0] * s, y: v[1] * s, z: v[2] * s, w: (angle / 2.0).cos() }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PoseStamped<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// The pose.
    pub pose: Pose,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Serialize)]
pub struct KeyValue {
    /// The value's name.
    pub key: &'static str,
    /// The value as text.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`'s levels.
pub mod level {
    /// Nothing to report.
    pub const OK: u8 = 0;
    /// Something needs attention.
    pub const WARN: u8 = 1;
    /// Something failed.
    pub const ERROR: u8 = 2;
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Serialize)]
pub struct DiagnosticStatus<'a> {
    /// [`level`]`::*` (a `byte`).
    pub level: u8,
    /// What is reported on.
    pub name: &'a str,
    /// A line for a person.
    pub message: String,
    /// Which hardware: here the run id.
    pub hardware_id: &'a str,
    /// The figures.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Serialize)]
pub struct DiagnosticArray<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// One status per thing reported on.
    pub status: Vec<DiagnosticStatus<'a>>,
}

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE: &str = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const KEY_VALUE: &str = "string key\nstring value\n";
const STATUS: &str = "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\n\
                      string hardware_id\ndiagnostic_msgs/KeyValue[] values\n";

/// A message type: its name, its `ros2msg` definition and its type hash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageType {
    /// `package/msg/Type`.
    pub name: &'static str,
    /// The type hash of REP-2011 (`RIHS01_` and the SHA-256 of the type description, as
    /// `rosidl` generates it for Humble's successors): constants, checked against rosbags'
    /// `Typestore.hash_rihs01` by `tests/peers/ros2/zenoh_peer.py`.
    pub type_hash: &'static str,
    /// The type's own definition.
    text: &'static str,
    /// The types it uses, each once, as `(package/Type, definition)`.
    uses: &'static [(&'static str, &'static str)],
}

impl MessageType {
    /// The `ros2msg` schema: the definition, then every type it uses.
    pub fn schema(&self) -> String {
        let mut schema = self.text.to_string();
        for (name, text) in self.uses {
            schema.push_str(&"=".repeat(80));
            schema.push_str("\nMSG: ");
            schema.push_str(name);
            schema.push('\n');
            schema.push_str(text);
        }
        schema
    }
}

const HEADER_USES: [(&str, &str); 2] = [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME)];

/// `sensor_msgs/msg/JointState`.
pub const JOINT_STATE: MessageType = MessageType {
    name: "sensor_msgs/msg/JointState",
    type_hash: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    text: "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    uses: &HEADER_USES,
};

/// `geometry_msgs/msg/PoseStamped`.
pub const POSE_STAMPED: MessageType = MessageType {
    name: "geometry_msgs/msg/PoseStamped",
    type_hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    text: "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    uses: &[
        HEADER_USES[0],
        HEADER_USES[1],
        ("geometry_msgs/Pose", POSE),
        ("geometry_msgs/Point", POINT),
        ("geometry_msgs/Quaternion", QUATERNION),
    ],
};

/// `diagnostic_msgs/msg/DiagnosticArray`.
pub const DIAGNOSTIC_ARRAY: MessageType = MessageType {
    name: "diagnostic_msgs/msg/DiagnosticArray",
    type_hash: "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    text: "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n",
    uses: &[
        HEADER_USES[0],
        HEADER_USES[1],
        ("diagnostic_msgs/DiagnosticStatus", STATUS),
        ("diagnostic_msgs/KeyValue", KEY_VALUE),
    ],
};

/// `std_msgs/msg/Float64` (the target input of the rmw_zenoh export).
pub const FLOAT64: MessageType = MessageType {
    name: "std_msgs/msg/Float64",
    type_hash: "RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a",
    text: "float64 data\n",
    uses: &[],
};

/// `std_msgs/msg/Float64`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Float64 {
    /// The value.
    pub data: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_round_to_the_nanosecond_and_saturate() {
        assert_eq!(Time::from_seconds(1.5), Time { sec: 1, nanosec: 500_000_000 });
        assert_eq!(Time::from_seconds(0.001), Time { sec: 0, nanosec: 1_000_000 });
        assert_eq!(Time::from_seconds(-1.0), Time { sec: 0, nanosec: 0 });
        assert_eq!(Time::from_seconds(f64::NAN), Time { sec: 0, nanosec: 0 });
        assert_eq!(Time::from_seconds(1e12).sec, i32::MAX);
    }

    #[test]
    fn a_rotation_vector_becomes_a_unit_quaternion() {
        let q = Quaternion::from_rotation_vector([0.0, 0.0, std::f64::consts::PI]);
        assert!((q.z - 1.0).abs() < 1e-15 && q.w.abs() < 1e-15, "{q:?}");
        assert_eq!(Quaternion::from_rotation_vector([0.0; 3]).w, 1.0);
    }

    #[test]
    fn type_hashes_are_rihs01_sha256_in_lower_hex() {
        for t in [JOINT_STATE, POSE_STAMPED, DIAGNOSTIC_ARRAY, FLOAT64] {
            let hex = t.type_hash.strip_prefix("RIHS01_").unwrap_or_else(|| panic!("{}", t.name));
            assert_eq!(hex.len(), 64, "{}", t.name);
            assert!(hex.chars().all(|c| c.is_ascii_digit() || ('a'..='f').contains(&c)), "{}", t.name);
        }
    }

    #[test]
    fn schemas_list_every_used_type_after_the_type() {
        let schema = POSE_STAMPED.schema();
        assert!(schema.starts_with("std_msgs/Header header\n"), "{schema}");
        for used in
            ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Point"]
        {
            assert_eq!(schema.matches(&format!("\nMSG: {used}\n")).count(), 1, "{used} in {schema}");
        }
    }
}
