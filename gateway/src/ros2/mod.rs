//! A running run on ROS 2 over rmw_zenoh (binary `xneck-ros2`): it attaches to the run's iceoryx2
//! services on this host, as the recorder does (polled readers: no writer ever wakes it), and
//! publishes what it reads on Zenoh exactly as an rmw_zenoh node would, decimated to
//! `ros2_rate_hz` per second of the run's time:
//!
//! | topic | type | from |
//! | --- | --- | --- |
//! | `/xneck/joint_states` | `sensor_msgs/msg/JointState` | joint states |
//! | `/xneck/tensions` | `sensor_msgs/msg/JointState` | joint states (efforts: the applied tensions) |
//! | `/xneck/reference` | `sensor_msgs/msg/JointState` | references (q_d, y_d) |
//! | `/xneck/tool_pose` | `geometry_msgs/msg/PoseStamped` | commanded tool poses (flexible-load runs) |
//!
//! The messages are the bag's (`xneck_live::ros2`, the same CDR bytes for the same sample); the
//! keys, liveliness tokens and attachments follow rmw_zenoh's design ([`keys`]). It subscribes to
//! one input, `/xneck/target` (`std_msgs/msg/Float64`, degrees): each target read is handed to the
//! shaper on the run's `target` stream, and the shaper checks it against its limits (one out of
//! them is refused and counted in its report, never applied). The export ends with the run (its
//! Stop, or its plant gone), on SIGINT/SIGTERM, and prints a [`Ros2Report`].
//!
//! It is not on the real-time path: a process of its own at normal priority, reading with
//! polled subscribers (a writer spends nothing on it but the sample's one more delivery).

pub mod keys;

use crate::GatewayError;
use keys::{Durability, EntityKind, NodeToken, Qos, Reliability};
use serde::{Deserialize, Serialize};
use std::sync::mpsc::{Receiver, TrySendError, sync_channel};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use xneck_live::ros2::msgs::{FLOAT64, MessageType};
use xneck_live::ros2::{
    Topic, decode_float64, encode_joint_states, encode_reference, encode_tensions, encode_tool_pose,
};
use xneck_runtime::gateway::GatewaySettingError;
use xneck_runtime::ipc::{Inlet, RunNode, StopFlag, monotonic_ns};
use xneck_runtime::messages::{JointState, Reference, RunCommand, RunControl, Target, ToolPoseCommand};
use xneck_runtime::services::{CONTROL_MESSAGES, RunServices};
use zenoh::Wait;

/// The input topic: a target for the reference (degrees).
pub const TARGET_TOPIC: &str = "/xneck/target";
/// The topics published, in [`Topic::index`] order of the first four.
pub const PUBLISHED: [Topic; 4] = [Topic::JointStates, Topic::Tensions, Topic::Reference, Topic::ToolPose];
/// Largest `ros2_rate_hz`.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// How often the export looks at the run's streams.
const POLL: Duration = Duration::from_millis(1);
/// How long the run's plant must be gone before the export ends: a plant's publisher may be
/// briefly absent while the run starts (a stage of the launch, a restarted process).
const PLANT_GONE: Duration = Duration::from_secs(1);
/// Targets that may wait between Zenoh's callback and the export's thread.
const TARGET_QUEUE: usize = 16;
/// The QoS of every publisher and of the subscription (in their tokens): reliable, volatile,
/// keep last 10 (ROS 2's default profile).
const QOS: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 10 };

/// Settings of the export.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    /// The run to export (as `xneck run` printed it, or gave it with `--run-id`). Required.
    pub run_id: String,
    /// The run's iceoryx2 domain on this host (a host's name in a run over `[hosts]`); default
    /// none: the machine's one domain.
    pub ipc_domain: Option<String>,
    /// `ROS_DOMAIN_ID`: the first chunk of every key. Default 0; 0..=232.
    pub ros_domain_id: u32,
    /// The ROS 2 node's name. Default `xneck`.
    pub node_name: String,
    /// Messages per topic per second of the run's time, at most (Hz). Default 100; > 0 and ≤ 1000.
    pub ros2_rate_hz: f64,
    /// Zenoh endpoints to connect to: rmw_zenoh's router. Default `tcp/localhost:7447` (where
    /// `ros2 run rmw_zenoh_cpp rmw_zenohd` listens).
    pub connect: Vec<String>,
    /// Zenoh endpoints to listen on (other peers may connect here). Default none.
    pub listen: Vec<String>,
    /// How long to wait for the run's plant to publish (s). Default 30; > 0.
    pub wait_for_run_s: f64,
    /// Take targets on `/xneck/target`. Default true.
    pub targets: bool,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            run_id: String::new(),
            ipc_domain: None,
            ros_domain_id: 0,
            node_name: "xneck".into(),
            ros2_rate_hz: 100.0,
            connect: vec!["tcp/localhost:7447".into()],
            listen: Vec::new(),
            wait_for_run_s: 30.0,
            targets: true,
        }
    }
}

fn setting(field: &'static str, rule: String) -> GatewayError {
    GatewayError::Config(GatewaySettingError { field, rule })
}

impl Ros2Config {
    /// Checks every rule (Zenoh's endpoint syntax included); returns the run's services on this
    /// host. The error names the field.
    pub fn validate(&self) -> Result<RunServices, GatewayError> {
        let run = RunServices::new(&self.run_id).map_err(|e| setting("run_id", e.to_string()))?;
        let run =
            run.in_domain(self.ipc_domain.as_deref()).map_err(|e| setting("ipc_domain", e.to_string()))?;
        if self.ros_domain_id > 232 {
            return Err(setting("ros_domain_id", format!("must be 0..=232 (got {})", self.ros_domain_id)));
        }
        keys::check_node_name(&self.node_name).map_err(|e| setting("node_name", e.to_string()))?;
        if !(self.ros2_rate_hz > 0.0 && self.ros2_rate_hz <= MAX_RATE_HZ) {
            return Err(setting(
                "ros2_rate_hz",
                format!("must be > 0 and <= {MAX_RATE_HZ} (got {})", self.ros2_rate_hz),
            ));
        }
        if !(self.wait_for_run_s > 0.0 && self.wait_for_run_s.is_finite()) {
            return Err(setting(
                "wait_for_run_s",
                format!("must be > 0 and finite (got {})", self.wait_for_run_s),
            ));
        }
        for (field, endpoints) in [("connect", &self.connect), ("listen", &self.listen)] {
            if let Some(bad) = endpoints.iter().find(|e| e.parse::<zenoh::config::EndPoint>().is_err()) {
                return Err(setting(field, xneck_runtime::gateway::not_an_endpoint(bad)));
            }
        }
        Ok(run)
    }
}

/// What one export did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Report {
    /// The run.
    pub run_id: String,
    /// `ROS_DOMAIN_ID`.
    pub ros_domain_id: u32,
    /// The Zenoh session's id (the tokens' session id).
    pub session_id: String,
    /// Messages published per topic, `(topic, count)`.
    pub published: Vec<(String, u64)>,
    /// Samples of the run read (joint states, references, tool poses), published or not.
    pub samples_read: u64,
    /// Targets read on `/xneck/target` and handed to the shaper (which may still refuse them).
    pub targets_forwarded: u64,
    /// Samples on `/xneck/target` that were no `std_msgs/msg/Float64` in CDR (dropped).
    pub targets_malformed: u64,
    /// Targets dropped because the export's queue was full.
    pub targets_dropped: u64,
    /// What ended the export.
    pub ended_by: String,
}

/// One published topic: its Zenoh publisher, its token, its sequence and decimation state.
struct Publication {
    topic: Topic,
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; keys::GID_LEN],
    sequence: i64,
    /// The run time (s) of the last sample published.
    last_s: Option<f64>,
}

impl Publication {
    /// Whether a sample of run time `t` is due at `period` (s).
    fn due(&self, t: f64, period: f64) -> bool {
        Self::due_at(self.last_s, t, period)
    }

    /// Whether a sample of run time `t` is due at `period` after one at `last_s`; a time that
    /// went back starts again. A hair of tolerance: samples on a period grid must not slip by
    /// one for rounding.
    fn due_at(last_s: Option<f64>, t: f64, period: f64) -> bool {
        last_s.is_none_or(|last| t - last >= period * (1.0 - 1e-9) || t < last)
    }

    fn put(&mut self, t: f64, cdr: &[u8]) -> Result<(), GatewayError> {
        self.sequence += 1;
        let now_ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
        let attachment = keys::attachment(self.sequence, now_ns, &self.gid);
        self.publisher
            .put(cdr.to_vec())
            .attachment(attachment.to_vec())
            .wait()
            .map_err(|e| zenoh_error(self.topic.name(), e))?;
        self.last_s = Some(t);
        Ok(())
    }
}

fn zenoh_error(what: impl Into<String>, e: impl std::fmt::Display) -> GatewayError {
    GatewayError::Zenoh { what: what.into(), detail: e.to_string() }
}

/// The Zenoh session's settings: a peer (as rmw_zenoh's sessions are) connecting to `connect`
/// and listening on `listen`, without multicast scouting; gossip finds the other peers.
fn zenoh_config(config: &Ros2Config) -> Result<zenoh::Config, GatewayError> {
    let mut z = zenoh::Config::default();
    let mut set = |key: &str, value: String| z.insert_json5(key, &value).map_err(|e| zenoh_error(key, e));
    set("mode", "\"peer\"".into())?;
    let json = |list: &Vec<String>| serde_json::to_string(list).unwrap_or_default();
    set("connect/endpoints", json(&config.connect))?;
    set("listen/endpoints", json(&config.listen))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into())?;
    Ok(z)
}

/// The run's streams this export reads.
struct RunPorts {
    states: Inlet<JointState>,
    references: Inlet<Reference>,
    poses: Inlet<ToolPoseCommand>,
    control: Inlet<RunControl>,
    targets: Option<xneck_runtime::ipc::Outlet<Target>>,
}

/// Exports the run of `config` until it ends or `stop`; see the module documentation.
pub fn run(config: &Ros2Config, stop: &StopFlag) -> Result<Ros2Report, GatewayError> {
    let run = config.validate()?;
    let node = RunNode::new(&run, "ros2")?;
    let every = POLL;
    let ports = RunPorts {
        // Buffers of one: only the newest sample of each period is published.
        states: node.polled_inlet(&run.joint_state(), 1, every)?,
        references: node.polled_inlet(&run.reference(), 1, every)?,
        poses: node.polled_inlet(&run.tool_pose(), 1, every)?,
        control: node.polled_inlet(&run.control(), CONTROL_MESSAGES, every)?,
        targets: if config.targets { Some(node.outlet(&run.target())?) } else { None },
    };
    let waited = Instant::now();
    while ports.states.writers() == 0 && ports.poses.writers() == 0 {
        if stop.is_set() {
            return Ok(Ros2Report {
                run_id: run.run_id().into(),
                ended_by: "stop request".into(),
                ..Default::default()
            });
        }
        if waited.elapsed().as_secs_f64() > config.wait_for_run_s {
            return Err(GatewayError::NoRun {
                run_id: run.run_id().into(),
                domain: run.domain().unwrap_or("(the default)").into(),
                wait_s: config.wait_for_run_s,
            });
        }
        std::thread::sleep(POLL);
    }
    let session =
        zenoh::open(zenoh_config(config)?).wait().map_err(|e| zenoh_error("opening the session", e))?;
    let result = export(config, &run, &ports, &session, stop);
    let closed = session.close().wait().map_err(|e| zenoh_error("closing the session", e));
    let report = result?;
    closed?;
    Ok(report)
}

fn export(
    config: &Ros2Config,
    run: &RunServices,
    ports: &RunPorts,
    session: &zenoh::Session,
    stop: &StopFlag,
) -> Result<Ros2Report, GatewayError> {
    let session_id = session.zid().to_string();
    let zid_bytes = session.zid().to_le_bytes();
    let node = NodeToken {
        domain_id: config.ros_domain_id,
        session_id: &session_id,
        node_id: 0,
        enclave: "",
        namespace: "",
        name: &config.node_name,
    };
    let liveliness =
        |key: String| session.liveliness().declare_token(key.clone()).wait().map_err(|e| zenoh_error(key, e));
    let _node_token = liveliness(node.node_key())?;
    let key_of = |topic: &str, t: MessageType| {
        keys::topic_key(config.ros_domain_id, topic, t.name, t.type_hash)
            .map_err(|e| setting("topic", e.to_string()))
    };
    let mut publications = Vec::new();
    for (i, topic) in PUBLISHED.into_iter().enumerate() {
        let entity_id = 10 + i as u32;
        let t = topic.message_type();
        let key = key_of(topic.name(), t)?;
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        let token_key = node
            .entity_key(entity_id, EntityKind::Publisher, topic.name(), t.name, t.type_hash, &QOS)
            .map_err(|e| setting("topic", e.to_string()))?;
        publications.push(Publication {
            topic,
            publisher,
            _token: liveliness(token_key)?,
            gid: keys::gid(zid_bytes, entity_id),
            sequence: 0,
            last_s: None,
        });
    }
    let (sender, targets) = sync_channel::<Option<f64>>(TARGET_QUEUE);
    let dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let _target_input = if ports.targets.is_some() {
        let key = key_of(TARGET_TOPIC, FLOAT64)?;
        let dropped = dropped.clone();
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let value = decode_float64(&sample.payload().to_bytes()).ok();
                if let Err(TrySendError::Full(_)) = sender.try_send(value) {
                    dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        let token_key = node
            .entity_key(20, EntityKind::Subscription, TARGET_TOPIC, FLOAT64.name, FLOAT64.type_hash, &QOS)
            .map_err(|e| setting("topic", e.to_string()))?;
        Some((subscriber, liveliness(token_key)?))
    } else {
        None
    };
    let mut report = Ros2Report {
        run_id: run.run_id().into(),
        ros_domain_id: config.ros_domain_id,
        session_id: session_id.clone(),
        ..Default::default()
    };
    eprintln!(
        "ros2: run {} on ROS_DOMAIN_ID {} as node /{} (zenoh session {session_id}), {} Hz per topic{}",
        run.run_id(),
        config.ros_domain_id,
        config.node_name,
        config.ros2_rate_hz,
        if ports.targets.is_some() { ", targets on /xneck/target" } else { "" }
    );
    report.ended_by = pump(config, ports, &mut publications, &targets, &mut report, stop)?.into();
    report.targets_dropped = dropped.load(std::sync::atomic::Ordering::Relaxed);
    report.published = publications.iter().map(|p| (p.topic.name().to_string(), p.sequence as u64)).collect();
    Ok(report)
}

/// Reads the run's streams and publishes each topic's due sample until the run ends; returns
/// what ended it.
fn pump(
    config: &Ros2Config,
    ports: &RunPorts,
    publications: &mut [Publication],
    targets: &Receiver<Option<f64>>,
    report: &mut Ros2Report,
    stop: &StopFlag,
) -> Result<&'static str, GatewayError> {
    let period = 1.0 / config.ros2_rate_hz;
    let mut cdr = Vec::with_capacity(512);
    let mut target_seq = 0;
    let mut plant_seen = false;
    let mut plant_gone_since: Option<Instant> = None;
    loop {
        if stop.is_set() {
            return Ok("stop request");
        }
        while let Some(control) = ports.control.try_receive()? {
            if control.command() == Some(RunCommand::Stop) {
                return Ok("the run's stop");
            }
        }
        let plant_writes = ports.states.writers() + ports.poses.writers() > 0;
        if plant_writes {
            plant_gone_since = None;
        } else if plant_seen && plant_gone_since.get_or_insert_with(Instant::now).elapsed() >= PLANT_GONE {
            return Ok("the run's plant exited");
        }
        plant_seen |= plant_writes;
        if let Some(state) = ports.states.try_receive()? {
            report.samples_read += 1;
            let t = state.sim_time_s;
            for (i, encode) in
                [(0, encode_joint_states as fn(&mut Vec<u8>, &JointState)), (1, encode_tensions)]
            {
                if publications[i].due(t, period) {
                    encode(&mut cdr, &state);
                    publications[i].put(t, &cdr)?;
                }
            }
        }
        if let Some(reference) = ports.references.try_receive()? {
            report.samples_read += 1;
            if publications[2].due(reference.time_s, period) {
                encode_reference(&mut cdr, &reference);
                publications[2].put(reference.time_s, &cdr)?;
            }
        }
        if let Some(pose) = ports.poses.try_receive()? {
            report.samples_read += 1;
            if publications[3].due(pose.time_s, period) {
                encode_tool_pose(&mut cdr, &pose);
                publications[3].put(pose.time_s, &cdr)?;
            }
        }
        while let Ok(target) = targets.try_recv() {
            match (target, &ports.targets) {
                (Some(target_deg), Some(outlet)) => {
                    outlet.send(Target { seq: target_seq, publish_stamp_ns: monotonic_ns(), target_deg })?;
                    target_seq += 1;
                    report.targets_forwarded += 1;
                    eprintln!("ros2: target {target_deg} deg handed to the shaper");
                }
                _ => report.targets_malformed += 1,
            }
        }
        std::thread::sleep(POLL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule_of(config: Ros2Config) -> String {
        match config.validate() {
            Err(GatewayError::Config(e)) => format!("{}: {}", e.field, e.rule),
            other => panic!("expected a setting error, got {other:?}"),
        }
    }

    #[test]
    fn settings_out_of_their_rules_are_named() {
        let d = || Ros2Config { run_id: "run-1".into(), ..Ros2Config::default() };
        assert!(d().validate().is_ok());
        assert!(rule_of(Ros2Config::default()).starts_with("run_id: "));
        assert_eq!(
            rule_of(Ros2Config { ros2_rate_hz: 0.0, ..d() }),
            "ros2_rate_hz: must be > 0 and <= 1000 (got 0)"
        );
        assert!(rule_of(Ros2Config { ros2_rate_hz: f64::NAN, ..d() }).starts_with("ros2_rate_hz: "));
        assert_eq!(
            rule_of(Ros2Config { ros_domain_id: 233, ..d() }),
            "ros_domain_id: must be 0..=232 (got 233)"
        );
        assert!(rule_of(Ros2Config { node_name: "x-neck".into(), ..d() }).starts_with("node_name: `x-neck`"));
        assert!(rule_of(Ros2Config { connect: vec!["localhost".into()], ..d() }).starts_with("connect: "));
        assert!(rule_of(Ros2Config { wait_for_run_s: 0.0, ..d() }).starts_with("wait_for_run_s: "));
        let unknown = toml::from_str::<Ros2Config>("run_id = \"r\"\nrate_hz = 5.0\n").unwrap_err();
        assert!(unknown.to_string().contains("unknown field `rate_hz`"), "{unknown}");
    }

    #[test]
    fn the_keys_of_the_published_topics_carry_their_types_and_hashes() {
        let key = |topic: Topic| {
            let t = topic.message_type();
            keys::topic_key(0, topic.name(), t.name, t.type_hash).unwrap()
        };
        assert_eq!(
            key(Topic::JointStates),
            "0/xneck/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
        );
        assert_eq!(
            key(Topic::ToolPose),
            "0/xneck/tool_pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        );
        assert_eq!(
            keys::topic_key(3, TARGET_TOPIC, FLOAT64.name, FLOAT64.type_hash).unwrap(),
            "3/xneck/target/std_msgs::msg::dds_::Float64_/RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a"
        );
    }

    #[test]
    fn decimation_passes_one_sample_per_period_of_run_time() {
        let due = |last_s: Option<f64>, t: f64| Publication::due_at(last_s, t, 0.01);
        assert!(due(None, 0.0));
        assert!(!due(Some(0.0), 0.009));
        assert!(due(Some(0.0), 0.01));
        assert!(due(Some(0.5), 0.1), "a run time that went back (a new run) starts again");
    }
}
