//! The run's ROS 2 bag, `ros2/` in the run directory: `ros2_0.mcap` (MCAP profile `ros2`, one
//! CDR channel per topic with its `ros2msg` schema and `offered_qos_profiles`, the `rosbag2`
//! metadata record) and `metadata.yaml` (rosbag2's bag description, version 5: what rosbags and
//! every `ros2 bag` from Humble on open a bag directory by). Standard types only:
//!
//! | topic | type | from |
//! | --- | --- | --- |
//! | `/xneck/joint_states` | `sensor_msgs/msg/JointState` | joint states: `alpha_1`…, position α, velocity α̇ |
//! | `/xneck/tensions` | `sensor_msgs/msg/JointState` | joint states: `tendon_left`, `tendon_right`, effort = the applied tensions (N) |
//! | `/xneck/reference` | `sensor_msgs/msg/JointState` | references: `q` (the controlled output) and `y` (the target), position q_d, y_d |
//! | `/xneck/tool_pose` | `geometry_msgs/msg/PoseStamped` | commanded tool poses (frame `world`) |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | joint states, once per simulated second |
//!
//! Header stamps, log and publish times are the run's own (simulated or device) time, so
//! `ros2 bag play` replays a real-time run at its pace. The recorder writes it as it drains the
//! streams ([`Bag::on_state`], …); [`convert`] writes it from an existing record's CSV files.
//! The messages are encoded by `xneck_live::ros2`, which the rmw_zenoh export of a running run
//! shares (`xneck_gateway::ros2`).

pub mod convert;
pub use xneck_live::ros2::msgs;

use crate::RecorderError;
use crate::mcap_file::{McapFile, Schema};
use mcap::records::MessageHeader;
use msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time, level, seconds_to_ns};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use xneck_live::ros2::{
    Topic, encode, encode_joint_states, encode_reference, encode_tensions, encode_tool_pose,
    reference_stamp_ns, state_stamp_ns, tool_pose_stamp_ns,
};
use xneck_runtime::messages::{JointState, Reference, STATE_HELD_COMMAND, STATE_SAFE_MODE, ToolPoseCommand};

/// The bag's directory in the run directory.
pub const BAG_DIR: &str = "ros2";
/// The bag's MCAP file in [`BAG_DIR`] (rosbag2's `<bag>_0.mcap`).
pub const BAG_FILE: &str = "ros2_0.mcap";
/// rosbag2's description of the bag, in [`BAG_DIR`].
pub const METADATA_FILE: &str = "metadata.yaml";

/// The diagnostic status's name.
const HEALTH: &str = "xneck: loop";

/// What a publisher of the bag offered, in rosbag2's QoS YAML of bag version 5 (enums as
/// numbers: keep last 100, reliable, volatile, automatic liveliness; durations infinite).
const OFFERED_QOS: &str = "- history: 1\n  depth: 100\n  reliability: 1\n  durability: 2\n  deadline:\n    \
                           sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    \
                           nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: \
                           9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n";

/// The health of one simulated second, counted from its joint states.
#[derive(Debug, Default, Clone, Copy)]
struct Second {
    index: u64,
    states: u64,
    deadline_misses: u64,
    safe_mode_states: u64,
    last_time_s: f64,
    /// The last state of the second was in safe mode.
    safe_mode_at_end: bool,
}

/// The ROS 2 bag being written; see the module documentation.
pub struct Bag {
    mcap: McapFile,
    dir: PathBuf,
    run_id: String,
    channels: [Option<u16>; Topic::ALL.len()],
    counts: [u64; Topic::ALL.len()],
    /// Smallest and largest log time written (ns).
    span_ns: Option<[u64; 2]>,
    /// The CDR message being built (reused).
    cdr: Vec<u8>,
    second: Option<Second>,
    deadline_misses: u64,
    safe_mode_states: u64,
    /// The first write that failed: the recorder's drain callbacks cannot return it, so
    /// [`Bag::take_error`] does, and nothing is written after it.
    error: Option<RecorderError>,
}

impl std::fmt::Debug for Bag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bag").field("dir", &self.dir).field("counts", &self.counts).finish_non_exhaustive()
    }
}

impl Bag {
    /// Creates `run_dir/ros2/` and its MCAP file; `run_id` names the hardware in the diagnostics.
    pub fn create(run_dir: &Path, run_id: &str) -> Result<Self, RecorderError> {
        let dir = run_dir.join(BAG_DIR);
        std::fs::create_dir_all(&dir).map_err(|source| RecorderError::Io { path: dir.clone(), source })?;
        Ok(Self {
            mcap: McapFile::create(&dir.join(BAG_FILE), "ros2")?,
            dir,
            run_id: run_id.to_string(),
            channels: [None; Topic::ALL.len()],
            counts: [0; Topic::ALL.len()],
            span_ns: None,
            cdr: Vec::with_capacity(512),
            second: None,
            deadline_misses: 0,
            safe_mode_states: 0,
            error: None,
        })
    }

    /// A joint state: `/xneck/joint_states`, `/xneck/tensions`, and `/diagnostics` when it
    /// begins a new simulated second.
    pub fn on_state(&mut self, state: &JointState) {
        self.count_health(state);
        let stamp_ns = state_stamp_ns(state);
        encode_joint_states(&mut self.cdr, state);
        self.append(Topic::JointStates, stamp_ns);
        encode_tensions(&mut self.cdr, state);
        self.append(Topic::Tensions, stamp_ns);
    }

    /// A reference sample: `/xneck/reference`, stamped with the time it is for.
    pub fn on_reference(&mut self, reference: &Reference) {
        encode_reference(&mut self.cdr, reference);
        self.append(Topic::Reference, reference_stamp_ns(reference));
    }

    /// A commanded tool pose: `/xneck/tool_pose`, its rotation vector as a quaternion.
    pub fn on_tool_pose(&mut self, pose: &ToolPoseCommand) {
        encode_tool_pose(&mut self.cdr, pose);
        self.append(Topic::ToolPose, tool_pose_stamp_ns(pose));
    }

    /// Counts the state into its second; a state of a later second first publishes the
    /// diagnostics of the one before.
    fn count_health(&mut self, state: &JointState) {
        let index = state.sim_time_s.max(0.0) as u64;
        if let Some(second) = self.second.filter(|s| s.index != index) {
            self.write_health(&second);
            self.second = None;
        }
        let second = self.second.get_or_insert(Second { index, ..Second::default() });
        let missed = state.flags & STATE_HELD_COMMAND != 0;
        let safe = state.flags & STATE_SAFE_MODE != 0;
        second.states += 1;
        second.deadline_misses += u64::from(missed);
        second.safe_mode_states += u64::from(safe);
        second.last_time_s = state.sim_time_s;
        second.safe_mode_at_end = safe;
        self.deadline_misses += u64::from(missed);
        self.safe_mode_states += u64::from(safe);
    }

    /// One second's `/diagnostics` message, stamped with its last state's time: ERROR if a state
    /// was in safe mode (the watchdog), WARN if one missed its deadline, else OK. (Once a
    /// second, so its strings may allocate.)
    fn write_health(&mut self, second: &Second) {
        let (level, mut message) = if second.safe_mode_states > 0 {
            (level::ERROR, format!("watchdog: {} states in safe mode", second.safe_mode_states))
        } else if second.deadline_misses > 0 {
            (level::WARN, String::new())
        } else {
            (level::OK, "ok".to_string())
        };
        if second.deadline_misses > 0 {
            let sep = if message.is_empty() { "" } else { ", " };
            let _ = write!(message, "{sep}{} deadline misses", second.deadline_misses);
        }
        let value = |key, value: u64| KeyValue { key, value: value.to_string() };
        let status = DiagnosticStatus {
            level,
            name: HEALTH,
            message,
            hardware_id: &self.run_id,
            values: vec![
                value("second", second.index),
                value("states", second.states),
                value("deadline_misses", second.deadline_misses),
                value("safe_mode_states", second.safe_mode_states),
                value("deadline_misses_total", self.deadline_misses),
                value("safe_mode_states_total", self.safe_mode_states),
                KeyValue {
                    key: "watchdog",
                    value: if second.safe_mode_at_end { "safe mode" } else { "ok" }.to_string(),
                },
            ],
        };
        let stamp_ns = seconds_to_ns(second.last_time_s);
        let array = DiagnosticArray {
            header: Header { stamp: Time::from_nanos(stamp_ns), frame_id: "" },
            status: vec![status],
        };
        encode(&mut self.cdr, &array);
        self.append(Topic::Diagnostics, stamp_ns);
    }

    /// Writes the encoded message on `topic`'s channel (added at its first message).
    fn append(&mut self, topic: Topic, log_ns: u64) {
        if self.error.is_some() {
            return;
        }
        let i = topic.index();
        let channel = match self.channels[i] {
            Some(channel) => channel,
            None => match self.add_channel(topic) {
                Ok(channel) => *self.channels[i].insert(channel),
                Err(e) => {
                    self.error = Some(e);
                    return;
                }
            },
        };
        let header = MessageHeader {
            channel_id: channel,
            sequence: self.counts[i] as u32,
            log_time: log_ns,
            publish_time: log_ns,
        };
        if let Err(e) = self.mcap.write(&header, &self.cdr) {
            self.error = Some(e);
            return;
        }
        self.counts[i] += 1;
        let [first, last] = self.span_ns.unwrap_or([log_ns, log_ns]);
        self.span_ns = Some([first.min(log_ns), last.max(log_ns)]);
    }

    fn add_channel(&mut self, topic: Topic) -> Result<u16, RecorderError> {
        let message_type = topic.message_type();
        let text = message_type.schema();
        let schema = Schema { name: message_type.name, encoding: "ros2msg", data: text.as_bytes() };
        let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), OFFERED_QOS.to_string())]);
        self.mcap.add_typed_channel(&schema, topic.name(), "cdr", &metadata)
    }

    /// The first failed write since the last call, if any.
    pub fn take_error(&mut self) -> Result<(), RecorderError> {
        self.error.take().map_or(Ok(()), Err)
    }

    /// Closes the current MCAP chunk (see [`McapFile::flush`]).
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.take_error()?;
        self.mcap.flush()
    }

    /// Messages written per topic, topics without any left out.
    pub fn message_counts(&self) -> Vec<(&'static str, u64)> {
        Topic::ALL.iter().map(|t| (t.name(), self.counts[t.index()])).filter(|(_, n)| *n > 0).collect()
    }

    /// Publishes the last (partial) second's diagnostics, writes the `rosbag2` record and the
    /// MCAP summary, then `metadata.yaml`; returns the two files, relative to the run directory.
    pub fn finish(&mut self) -> Result<Vec<PathBuf>, RecorderError> {
        if let Some(second) = self.second.take() {
            self.write_health(&second);
        }
        self.take_error()?;
        let yaml = self.metadata_yaml();
        let record = mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([("serialized_metadata".to_string(), yaml.clone())]),
        };
        self.mcap.write_metadata(&record)?;
        self.mcap.finish()?;
        let path = self.dir.join(METADATA_FILE);
        std::fs::write(&path, yaml).map_err(|source| RecorderError::Io { path, source })?;
        Ok([BAG_FILE, METADATA_FILE].iter().map(|f| Path::new(BAG_DIR).join(f)).collect())
    }

    /// rosbag2's `metadata.yaml` (version 5), strings quoted as JSON (valid YAML).
    fn metadata_yaml(&self) -> String {
        let [first, last] = self.span_ns.unwrap_or([0, 0]);
        let (start, duration) = (first, last - first);
        let total: u64 = self.counts.iter().sum();
        let quote = |s: &str| serde_json::to_string(s).expect("a string always serializes");
        let mut y = String::new();
        let _ = writeln!(y, "rosbag2_bagfile_information:");
        let _ = writeln!(y, "  version: 5");
        let _ = writeln!(y, "  storage_identifier: mcap");
        let _ = writeln!(y, "  duration:\n    nanoseconds: {duration}");
        let _ = writeln!(y, "  starting_time:\n    nanoseconds_since_epoch: {start}");
        let _ = writeln!(y, "  message_count: {total}");
        let topics = self.message_counts();
        let _ = writeln!(y, "  topics_with_message_count:{}", if topics.is_empty() { " []" } else { "" });
        for topic in Topic::ALL.iter().filter(|t| self.counts[t.index()] > 0) {
            let _ = writeln!(y, "    - topic_metadata:");
            let _ = writeln!(y, "        name: {}", topic.name());
            let _ = writeln!(y, "        type: {}", topic.message_type().name);
            let _ = writeln!(y, "        serialization_format: cdr");
            let _ = writeln!(y, "        offered_qos_profiles: {}", quote(OFFERED_QOS));
            let _ = writeln!(y, "      message_count: {}", self.counts[topic.index()]);
        }
        let _ = writeln!(y, "  compression_format: \"\"");
        let _ = writeln!(y, "  compression_mode: \"\"");
        let _ = writeln!(y, "  relative_file_paths:\n    - {BAG_FILE}");
        let _ = writeln!(y, "  files:\n    - path: {BAG_FILE}");
        let _ = writeln!(y, "      starting_time:\n        nanoseconds_since_epoch: {start}");
        let _ = writeln!(y, "      duration:\n        nanoseconds: {duration}");
        let _ = writeln!(y, "      message_count: {total}");
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_live::ros2::CDR_LE;

    fn read(dir: &Path) -> Vec<(String, String, Vec<u8>, u64)> {
        let bytes = std::fs::read(dir.join(BAG_DIR).join(BAG_FILE)).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let schema = m.channel.schema.as_ref().unwrap();
                assert_eq!(
                    (schema.encoding.as_str(), m.channel.message_encoding.as_str()),
                    ("ros2msg", "cdr")
                );
                assert!(m.channel.metadata["offered_qos_profiles"].contains("reliability: 1"));
                (m.channel.topic.clone(), schema.name.clone(), m.data.to_vec(), m.log_time)
            })
            .collect()
    }

    #[test]
    fn a_joint_state_is_cdr_in_the_field_order_of_its_definition() {
        let dir = tempdir("cdr");
        let mut bag = Bag::create(&dir, "run-1").unwrap();
        let mut state = JointState::new(0, 1.25, &[0.5, -0.25], &[2.0, 3.0], [10.0, 20.0]);
        state.flags = STATE_HELD_COMMAND;
        bag.on_state(&state);
        bag.finish().unwrap();
        let messages = read(&dir);
        assert_eq!(messages.len(), 3, "joint states, tensions, the last second's diagnostics");
        let (topic, schema, data, log_time) = &messages[0];
        assert_eq!(
            (topic.as_str(), schema.as_str(), *log_time),
            ("/xneck/joint_states", "sensor_msgs/msg/JointState", 1_250_000_000)
        );
        let mut expected = CDR_LE.to_vec();
        expected.extend(1i32.to_le_bytes()); // stamp.sec
        expected.extend(250_000_000u32.to_le_bytes()); // stamp.nanosec
        expected.extend(1u32.to_le_bytes()); // frame_id: length with the NUL
        expected.extend([0, 0, 0, 0]); // its NUL, then padding to 4
        expected.extend(2u32.to_le_bytes()); // name[2]
        expected.extend(8u32.to_le_bytes());
        expected.extend(b"alpha_1\0");
        expected.extend(8u32.to_le_bytes());
        expected.extend(b"alpha_2\0");
        expected.extend(2u32.to_le_bytes()); // position[2] at offset 44: its doubles at 48, aligned
        expected.extend(0.5f64.to_le_bytes());
        expected.extend((-0.25f64).to_le_bytes());
        expected.extend(2u32.to_le_bytes()); // velocity[2] at 64, padding to 72
        expected.extend([0; 4]);
        expected.extend(2.0f64.to_le_bytes());
        expected.extend(3.0f64.to_le_bytes());
        expected.extend(0u32.to_le_bytes()); // effort[0]
        assert_eq!(data, &expected);
        assert_eq!(messages[2].0, "/diagnostics");
        let yaml = std::fs::read_to_string(dir.join(BAG_DIR).join(METADATA_FILE)).unwrap();
        assert!(yaml.contains("message_count: 3\n") && yaml.contains("name: /xneck/tensions\n"), "{yaml}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn diagnostics_come_once_per_simulated_second() {
        let dir = tempdir("health");
        let mut bag = Bag::create(&dir, "run-2").unwrap();
        for k in 0..2500u64 {
            let mut state = JointState::new(k, k as f64 * 1e-3, &[0.0], &[0.0], [1.0, 1.0]);
            state.flags = if k == 1200 { STATE_SAFE_MODE } else { 0 };
            bag.on_state(&state);
        }
        bag.finish().unwrap();
        let health: Vec<_> = read(&dir).into_iter().filter(|m| m.0 == "/diagnostics").collect();
        let stamps: Vec<u64> = health.iter().map(|m| m.3).collect();
        assert_eq!(stamps, [999_000_000, 1_999_000_000, 2_499_000_000]);
        // The level byte follows the header (stamp 8 bytes, frame_id 4 + 1 padded to 4, status count 4).
        let level_of = |data: &[u8]| data[4 + 8 + 8 + 4];
        assert_eq!(
            health.iter().map(|m| level_of(&m.2)).collect::<Vec<_>>(),
            [level::OK, level::ERROR, level::OK]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn tempdir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("xneck-ros2-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }
}
