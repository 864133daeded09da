//! rmw_zenoh's names on Zenoh (`docs/design.md` of ros2/rmw_zenoh, "Topic and Service name
//! mapping to Zenoh key expressions" and "Graph Cache"): the key expression of a topic's data,
//! the liveliness tokens of a node and of its publishers and subscriptions, the compact QoS of a
//! token, and the attachment of each sample. Pure functions: the golden tests below are the
//! design document's examples.

/// The hermetic prefix of rmw_zenoh's liveliness tokens.
pub const ADMIN_SPACE: &str = "@ros2_lv";
/// rmw_zenoh's default history depth (a QoS of this depth leaves the depth out of the token).
pub const DEFAULT_DEPTH: usize = 42;
/// Bytes of a ROS 2 GID (`RMW_GID_STORAGE_SIZE` from Iron on).
pub const GID_LEN: usize = 16;
/// Bytes of the attachment: the sequence number and the source timestamp (each a little-endian
/// `int64`), the GID's length as a LEB128 byte (16), the GID.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

/// Why a name has no rmw_zenoh form.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{name}` {rule}")]
pub struct NameError {
    /// The name.
    pub name: String,
    /// The rule it breaks.
    pub rule: &'static str,
}

/// The DDS name of a ROS 2 type, as rmw_zenoh puts it in its keys:
/// `sensor_msgs/msg/JointState` → `sensor_msgs::msg::dds_::JointState_`.
pub fn dds_type_name(type_name: &str) -> Result<String, NameError> {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [package, kind @ ("msg" | "srv" | "action"), name]
            if !package.is_empty() && !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric()) =>
        {
            Ok(format!("{package}::{kind}::dds_::{name}_"))
        }
        _ => Err(NameError { name: type_name.into(), rule: "is not a ROS 2 type name (package/msg/Type)" }),
    }
}

/// A fully qualified topic name: `/` then `/`-separated tokens of `[A-Za-z0-9_]`, none empty
/// and none starting with a digit (the ROS 2 name rules, without `~` and substitutions).
pub fn check_topic(topic: &str) -> Result<(), NameError> {
    let rule =
        "is not a fully qualified ROS 2 topic name (/name/..., [A-Za-z0-9_], no token starting with a digit)";
    let Some(rest) = topic.strip_prefix('/') else { return Err(NameError { name: topic.into(), rule }) };
    let good = |token: &str| {
        token.chars().next().is_some_and(|c| !c.is_ascii_digit())
            && token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    };
    if rest.split('/').all(good) { Ok(()) } else { Err(NameError { name: topic.into(), rule }) }
}

/// A node name: `[A-Za-z_][A-Za-z0-9_]*`.
pub fn check_node_name(name: &str) -> Result<(), NameError> {
    let good = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if good {
        Ok(())
    } else {
        Err(NameError { name: name.into(), rule: "is not a ROS 2 node name ([A-Za-z_][A-Za-z0-9_]*)" })
    }
}

/// The key expression of a topic's (or service's) data:
/// `<domain_id>/<fully qualified name without its leading />/<DDS type name>/<type hash>`.
pub fn topic_key(domain_id: u32, topic: &str, type_name: &str, type_hash: &str) -> Result<String, NameError> {
    check_topic(topic)?;
    Ok(format!("{domain_id}/{}/{}/{type_hash}", &topic[1..], dds_type_name(type_name)?))
}

/// A name in a liveliness token: each `/` becomes `%`; an empty name is `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() { "%".into() } else { name.replace('/', "%") }
}

/// What a liveliness token stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A message publisher (`MP`).
    Publisher,
    /// A message subscription (`MS`).
    Subscription,
    /// A service server (`SS`).
    ServiceServer,
    /// A service client (`SC`).
    ServiceClient,
}

impl EntityKind {
    /// The token's code.
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
            EntityKind::ServiceServer => "SS",
            EntityKind::ServiceClient => "SC",
        }
    }
}

/// `RMW_QOS_POLICY_RELIABILITY_*`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Retried until delivered (rmw_zenoh's default).
    Reliable = 1,
    /// May be dropped.
    BestEffort = 2,
}

/// `RMW_QOS_POLICY_DURABILITY_*`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Late subscribers get history.
    TransientLocal = 1,
    /// Only samples published after a subscriber joined (rmw_zenoh's default).
    Volatile = 2,
}

/// The QoS a token carries: keep last `depth`, automatic liveliness, infinite deadline,
/// lifespan and lease (rmw_zenoh's defaults for those).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// History depth (keep last).
    pub depth: usize,
}

impl Qos {
    /// rmw_zenoh's compact form (its `qos_to_keyexpr`): `reliability:durability:history,depth:
    /// deadline s,ns:lifespan s,ns:liveliness,lease s,ns`, each field empty where it equals
    /// rmw_zenoh's default (reliable, volatile, keep last 42, infinite, automatic).
    pub fn key(&self) -> String {
        let reliability = if self.reliability == Reliability::Reliable {
            String::new()
        } else {
            (self.reliability as u8).to_string()
        };
        let durability = if self.durability == Durability::Volatile {
            String::new()
        } else {
            (self.durability as u8).to_string()
        };
        let depth = if self.depth == DEFAULT_DEPTH { String::new() } else { self.depth.to_string() };
        format!("{reliability}:{durability}:,{depth}:,:,:,,")
    }
}

/// The node an entity belongs to, in the tokens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeToken<'a> {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The Zenoh session's id (its hex form).
    pub session_id: &'a str,
    /// The node's id within the session.
    pub node_id: u32,
    /// The SROS enclave ("" if none).
    pub enclave: &'a str,
    /// The namespace ("" or "/" if none).
    pub namespace: &'a str,
    /// The node's name.
    pub name: &'a str,
}

impl NodeToken<'_> {
    fn prefix(&self, entity_id: u32, kind: EntityKind) -> String {
        let namespace = if self.namespace == "/" { "" } else { self.namespace };
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{}/{}/{}/{}",
            self.domain_id,
            self.session_id,
            self.node_id,
            kind.code(),
            mangle(self.enclave),
            mangle(namespace),
            mangle(self.name)
        )
    }

    /// The node's own token (its entity id is its node id).
    pub fn node_key(&self) -> String {
        self.prefix(self.node_id, EntityKind::Node)
    }

    /// The token of a publisher, subscription, service server or client of this node.
    pub fn entity_key(
        &self,
        entity_id: u32,
        kind: EntityKind,
        topic: &str,
        type_name: &str,
        type_hash: &str,
        qos: &Qos,
    ) -> Result<String, NameError> {
        check_topic(topic)?;
        Ok(format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity_id, kind),
            mangle(topic),
            mangle(&dds_type_name(type_name)?),
            mangle(type_hash),
            qos.key()
        ))
    }
}

/// The attachment rmw_zenoh puts on every sample and reads back (`AttachmentData`): zenoh-ext's
/// serialization of the sequence number (`int64`), the source timestamp (`int64`, ns since the
/// epoch) and the GID (a 16-byte array: its length, then the bytes).
pub fn attachment(
    sequence_number: i64,
    source_timestamp_ns: i64,
    gid: &[u8; GID_LEN],
) -> [u8; ATTACHMENT_LEN] {
    let mut out = [0u8; ATTACHMENT_LEN];
    out[..8].copy_from_slice(&sequence_number.to_le_bytes());
    out[8..16].copy_from_slice(&source_timestamp_ns.to_le_bytes());
    out[16] = GID_LEN as u8; // LEB128 of 16: one byte
    out[17..].copy_from_slice(gid);
    out
}

/// An entity's GID: the session's 16-byte Zenoh id with the entity id added to its first 8
/// bytes (little endian), unique per entity of the session. (rmw_zenoh hashes the entity's token
/// with XXH3-128; a GID is opaque to the subscribers, which only compare GIDs.)
pub fn gid(session_id: [u8; GID_LEN], entity_id: u32) -> [u8; GID_LEN] {
    let mut gid = session_id;
    let mut low = [0u8; 8];
    low.copy_from_slice(&gid[..8]);
    let mixed = u64::from_le_bytes(low).wrapping_add(u64::from(entity_id));
    gid[..8].copy_from_slice(&mixed.to_le_bytes());
    gid
}

#[cfg(test)]
mod tests {
    use super::*;

    const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
    const ADD_TWO_INTS_HASH: &str = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a";

    /// The design document's examples of data keys (`demo_nodes_cpp`).
    #[test]
    fn data_keys_are_the_design_documents() {
        assert_eq!(
            topic_key(0, "/chatter", "std_msgs/msg/String", STRING_HASH).unwrap(),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            topic_key(0, "/robot1/chatter", "std_msgs/msg/String", STRING_HASH).unwrap(),
            "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            topic_key(2, "/add_two_ints", "example_interfaces/srv/AddTwoInts", ADD_TWO_INTS_HASH).unwrap(),
            "2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
        );
    }

    /// The design document's examples of liveliness tokens.
    #[test]
    fn liveliness_tokens_are_the_design_documents() {
        let node = |session_id, name| NodeToken {
            domain_id: 2,
            session_id,
            node_id: 0,
            enclave: "",
            namespace: "",
            name,
        };
        let listener = node("aac3178e146ba6f1fc6e6a4085e77f21", "listener");
        assert_eq!(listener.node_key(), "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener");
        let depth =
            |depth| Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth };
        assert_eq!(
            listener
                .entity_key(
                    10,
                    EntityKind::Subscription,
                    "/chatter",
                    "std_msgs/msg/String",
                    STRING_HASH,
                    &depth(10)
                )
                .unwrap(),
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
        );
        let talker = node("8b20917502ee955ac4476e0266340d5c", "talker");
        assert_eq!(
            talker
                .entity_key(
                    10,
                    EntityKind::Publisher,
                    "/chatter",
                    "std_msgs/msg/String",
                    STRING_HASH,
                    &depth(7)
                )
                .unwrap(),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        let server = node("f9980ee0495eaafb3e38f0d19e2eae12", "add_two_ints_server");
        assert_eq!(
            server
                .entity_key(
                    10,
                    EntityKind::ServiceServer,
                    "/add_two_ints",
                    "example_interfaces/srv/AddTwoInts",
                    ADD_TWO_INTS_HASH,
                    &depth(10)
                )
                .unwrap(),
            "@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,"
        );
        let client = node("e1dc8d1b45ae8717fce78689cc655685", "add_two_ints_client");
        assert_eq!(
            client
                .entity_key(
                    10,
                    EntityKind::ServiceClient,
                    "/add_two_ints",
                    "example_interfaces/srv/AddTwoInts",
                    ADD_TWO_INTS_HASH,
                    &depth(10)
                )
                .unwrap(),
            "@ros2_lv/2/e1dc8d1b45ae8717fce78689cc655685/0/10/SC/%/%/add_two_ints_client/%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,"
        );
    }

    #[test]
    fn qos_fields_other_than_the_defaults_are_written() {
        let qos =
            Qos { reliability: Reliability::BestEffort, durability: Durability::TransientLocal, depth: 42 };
        assert_eq!(qos.key(), "2:1:,:,:,:,,");
    }

    #[test]
    fn a_namespace_is_mangled_into_the_tokens() {
        let node = NodeToken {
            domain_id: 0,
            session_id: "ab",
            node_id: 1,
            enclave: "",
            namespace: "/lab/arm",
            name: "xneck",
        };
        assert_eq!(node.node_key(), "@ros2_lv/0/ab/1/1/NN/%/%lab%arm/xneck");
        assert_eq!(NodeToken { namespace: "/", ..node }.node_key(), "@ros2_lv/0/ab/1/1/NN/%/%/xneck");
    }

    #[test]
    fn bad_names_are_refused_naming_the_rule() {
        assert_eq!(
            dds_type_name("JointState").unwrap_err().to_string(),
            "`JointState` is not a ROS 2 type name (package/msg/Type)"
        );
        for topic in ["chatter", "/", "/a//b", "/1a", "/a b", "/a/"] {
            assert!(check_topic(topic).is_err(), "{topic}");
        }
        assert!(check_topic("/xneck/joint_states").is_ok());
        assert!(check_node_name("xneck_2").is_ok());
        assert!(
            check_node_name("2x").is_err() && check_node_name("").is_err() && check_node_name("a-b").is_err()
        );
    }

    #[test]
    fn the_attachment_is_two_int64_then_the_gid_with_its_length() {
        let gid = gid([7; GID_LEN], 3);
        assert_eq!(gid[0], 10);
        let bytes = attachment(5, -2, &gid);
        assert_eq!(&bytes[..8], &5i64.to_le_bytes());
        assert_eq!(&bytes[8..16], &(-2i64).to_le_bytes());
        assert_eq!(bytes[16], 16);
        assert_eq!(&bytes[17..], &gid);
    }
}
