//! The rmw_zenoh wire format of ROS 2 Jazzy, as far as a publisher and a subscriber need it
//! (docs/ros2.md, "Wire format"): the message types and their RIHS01 type hashes, the data key
//! expressions, the liveliness tokens of the graph, and the per-sample attachment.
//!
//! Pure functions, no Zenoh session: the bridge ([`super::Bridge`]) and the unit tests call
//! them alike.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The ROS 2 distribution whose wire format this module writes.
pub const DISTRO: &str = "jazzy";

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the Unix epoch (saturating past 2038).
    pub fn from_unix_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Frame id (empty: joint space).
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`: rad, rad/s and N m per joint.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Joint positions, rad.
    pub position: Vec<f64>,
    /// Joint velocities, rad/s.
    pub velocity: Vec<f64>,
    /// Joint torques, N m (elastomer force times moment arm).
    pub effort: Vec<f64>,
}

/// `control_msgs/msg/InterfaceValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InterfaceValue {
    /// Interface names.
    pub interface_names: Vec<String>,
    /// Their values, one per name.
    pub values: Vec<f64>,
}

/// `control_msgs/msg/DynamicJointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DynamicJointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// One entry per joint.
    pub interface_values: Vec<InterfaceValue>,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// Label.
    pub label: String,
    /// Size.
    pub size: u32,
    /// Stride.
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// Dimensions.
    pub dim: Vec<MultiArrayDimension>,
    /// Offset of the first element.
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`: one command value per joint, in the bridge's joint order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// Layout (ignored by the bridge except `data_offset`).
    pub layout: MultiArrayLayout,
    /// Values.
    pub data: Vec<f64>,
}

/// A payload error.
#[derive(Debug, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrError(String);

/// `msg` as a ROS 2 serialized message: the CDR little-endian encapsulation header, then the
/// CDR body.
pub fn to_cdr<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|e| CdrError(e.to_string()))
}

/// A ROS 2 serialized message (either CDR endianness) back to `T`.
pub fn from_cdr<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, CdrError> {
    cdr::deserialize(bytes).map_err(|e| CdrError(e.to_string()))
}

/// A field type of a type description (`type_description_interfaces/msg/FieldType`).
#[derive(Clone, Copy)]
enum Field {
    /// A primitive, by its type id.
    Prim(u8),
    /// An unbounded sequence of a primitive.
    PrimSeq(u8),
    /// A nested message.
    Nested(&'static str),
    /// An unbounded sequence of a nested message.
    NestedSeq(&'static str),
}

// type_description_interfaces/msg/FieldType ids; an unbounded sequence adds 144.
const NESTED: u8 = 1;
const INT32: u8 = 6;
const UINT32: u8 = 7;
const FLOAT64: u8 = 11;
const STRING: u8 = 17;
const UNBOUNDED_SEQUENCE: u8 = 144;

/// The fields of each message this module knows, as the `.msg` files of Jazzy declare them.
fn fields(type_name: &str) -> Option<&'static [(&'static str, Field)]> {
    use Field::*;
    Some(match type_name {
        "builtin_interfaces/msg/Time" => &[("sec", Prim(INT32)), ("nanosec", Prim(UINT32))],
        "std_msgs/msg/Header" => &[
            ("stamp", Nested("builtin_interfaces/msg/Time")),
            ("frame_id", Prim(STRING)),
        ],
        "sensor_msgs/msg/JointState" => &[
            ("header", Nested("std_msgs/msg/Header")),
            ("name", PrimSeq(STRING)),
            ("position", PrimSeq(FLOAT64)),
            ("velocity", PrimSeq(FLOAT64)),
            ("effort", PrimSeq(FLOAT64)),
        ],
        "control_msgs/msg/InterfaceValue" => &[
            ("interface_names", PrimSeq(STRING)),
            ("values", PrimSeq(FLOAT64)),
        ],
        "control_msgs/msg/DynamicJointState" => &[
            ("header", Nested("std_msgs/msg/Header")),
            ("joint_names", PrimSeq(STRING)),
            (
                "interface_values",
                NestedSeq("control_msgs/msg/InterfaceValue"),
            ),
        ],
        "std_msgs/msg/MultiArrayDimension" => &[
            ("label", Prim(STRING)),
            ("size", Prim(UINT32)),
            ("stride", Prim(UINT32)),
        ],
        "std_msgs/msg/MultiArrayLayout" => &[
            ("dim", NestedSeq("std_msgs/msg/MultiArrayDimension")),
            ("data_offset", Prim(UINT32)),
        ],
        "std_msgs/msg/Float64MultiArray" => &[
            ("layout", Nested("std_msgs/msg/MultiArrayLayout")),
            ("data", PrimSeq(FLOAT64)),
        ],
        "std_msgs/msg/String" => &[("data", Prim(STRING))],
        _ => return None,
    })
}

/// One type description in the JSON form the hash is taken over.
fn description_json(type_name: &str, fs: &[(&str, Field)]) -> String {
    let fields: Vec<String> = fs
        .iter()
        .map(|(name, f)| {
            let (id, nested) = match *f {
                Field::Prim(id) => (id, ""),
                Field::PrimSeq(id) => (id + UNBOUNDED_SEQUENCE, ""),
                Field::Nested(t) => (NESTED, t),
                Field::NestedSeq(t) => (NESTED + UNBOUNDED_SEQUENCE, t),
            };
            format!(
                "{{\"name\": \"{name}\", \"type\": {{\"type_id\": {id}, \"capacity\": 0, \
                 \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}"
            )
        })
        .collect();
    format!(
        "{{\"type_name\": \"{type_name}\", \"fields\": [{}]}}",
        fields.join(", ")
    )
}

/// The RIHS01 type hash of `type_name` (`pkg/msg/Name`), computed as rosidl does (REP 2016,
/// `rosidl_generator_type_description`): SHA-256 over the JSON of the type description and
/// every type it references (sorted by name), default values left out, with `", "` and
/// `": "` separators. `None` for a type this module does not know.
pub fn type_hash(type_name: &str) -> Option<String> {
    let main = fields(type_name)?;
    let mut refs = std::collections::BTreeSet::new();
    let mut todo = vec![main];
    while let Some(fs) = todo.pop() {
        for (_, f) in fs {
            if let Field::Nested(t) | Field::NestedSeq(t) = *f {
                if refs.insert(t) {
                    todo.push(fields(t)?);
                }
            }
        }
    }
    let referenced: Vec<String> = refs
        .iter()
        .map(|t| fields(t).map(|fs| description_json(t, fs)))
        .collect::<Option<_>>()?;
    let json = format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        description_json(type_name, main),
        referenced.join(", ")
    );
    let digest = Sha256::digest(json.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Some(format!("RIHS01_{hex}"))
}

/// The DDS-mangled type name rmw_zenoh puts in key expressions:
/// `sensor_msgs/msg/JointState` -> `sensor_msgs::msg::dds_::JointState_`.
pub fn dds_type_name(type_name: &str) -> String {
    match type_name.rsplit_once('/') {
        Some((pkg, name)) => format!("{}::dds_::{name}_", pkg.replace('/', "::")),
        None => type_name.to_string(),
    }
}

/// A fully qualified topic name (`/joint_states`, `/vlca_bridge/force_commands`), or a
/// private one (`~/force_commands`) under `node` in namespace `ns` (`/` for none).
pub fn qualify(topic: &str, ns: &str, node: &str) -> String {
    let base = if ns == "/" {
        String::new()
    } else {
        ns.trim_end_matches('/').to_string()
    };
    if let Some(rest) = topic.strip_prefix("~/") {
        format!("{base}/{node}/{rest}")
    } else if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{base}/{topic}")
    }
}

/// The data key expression of a topic: `<domain>/<topic without its leading slash>/<dds
/// type>/<type hash>`.
pub fn topic_keyexpr(domain: u32, fq_topic: &str, type_name: &str, hash: &str) -> String {
    format!(
        "{domain}/{}/{}/{hash}",
        fq_topic.trim_start_matches('/'),
        dds_type_name(type_name)
    )
}

/// A name inside a liveliness token: `/` becomes `%`, and the empty name is `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// The QoS part of a publisher's or subscriber's liveliness token for the default profile
/// (reliable, volatile, keep last 10): rmw_zenoh writes only what differs from that default,
/// so every field is empty.
pub const DEFAULT_QOS: &str = "::,:,:,:,,";

/// The node a token belongs to.
#[derive(Clone, Debug)]
pub struct NodeInfo {
    /// ROS domain id.
    pub domain: u32,
    /// The Zenoh session id, as its hex string.
    pub zid: String,
    /// Node id within the session.
    pub node_id: u32,
    /// Namespace (`/` for none).
    pub namespace: String,
    /// Node name.
    pub name: String,
}

/// The kind of entity of a liveliness token.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Entity {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl Entity {
    fn code(self) -> &'static str {
        match self {
            Entity::Node => "NN",
            Entity::Publisher => "MP",
            Entity::Subscription => "MS",
        }
    }
}

/// The liveliness token of the node itself (`entity_id` 0 in rmw_zenoh):
/// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/NN/<enclave>/<namespace>/<node>`.
pub fn node_token(n: &NodeInfo) -> String {
    format!(
        "@ros2_lv/{}/{}/{}/{}/{}/%/{}/{}",
        n.domain,
        n.zid,
        n.node_id,
        n.node_id,
        Entity::Node.code(),
        ns_token(&n.namespace),
        mangle(&n.name)
    )
}

fn ns_token(ns: &str) -> String {
    if ns == "/" {
        "%".into()
    } else {
        mangle(ns)
    }
}

/// The liveliness token of a publisher or subscription of node `n`: the node's part, then
/// `/<mangled topic>/<dds type>/<type hash>/<qos>`.
pub fn endpoint_token(
    n: &NodeInfo,
    entity_id: u32,
    kind: Entity,
    fq_topic: &str,
    type_name: &str,
    hash: &str,
) -> String {
    format!(
        "@ros2_lv/{}/{}/{}/{}/{}/%/{}/{}/{}/{}/{hash}/{DEFAULT_QOS}",
        n.domain,
        n.zid,
        n.node_id,
        entity_id,
        kind.code(),
        ns_token(&n.namespace),
        mangle(&n.name),
        mangle(fq_topic),
        dds_type_name(type_name)
    )
}

/// The per-sample attachment: the sequence number and the source timestamp (Unix ns) as
/// little-endian i64, then the 16-byte source GID as a sequence (a one-byte LEB128 length,
/// 16, then the bytes): what zenoh-cpp's `ext::Serializer` writes for rmw_zenoh's
/// `AttachmentData`, and what zenoh's own `ext` deserializer reads back.
pub fn attachment(sequence: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    let mut v = Vec::with_capacity(33);
    v.extend_from_slice(&sequence.to_le_bytes());
    v.extend_from_slice(&source_timestamp_ns.to_le_bytes());
    v.push(16);
    v.extend_from_slice(gid);
    v
}

/// An attachment back to (sequence, source timestamp ns, gid); `None` when it is not one.
pub fn parse_attachment(b: &[u8]) -> Option<(i64, i64, [u8; 16])> {
    if b.len() != 33 || b[16] != 16 {
        return None;
    }
    let seq = i64::from_le_bytes(b[0..8].try_into().ok()?);
    let ts = i64::from_le_bytes(b[8..16].try_into().ok()?);
    Some((seq, ts, b[17..33].try_into().ok()?))
}

/// A GID for entity `entity_id` of session `zid`: the first 16 bytes of SHA-256 over both
/// (rmw_zenoh too derives it from the entity's identity; its exact bytes are its own).
pub fn gid(zid: &str, entity_id: u32) -> [u8; 16] {
    let d = Sha256::new()
        .chain_update(zid.as_bytes())
        .chain_update(entity_id.to_le_bytes())
        .finalize();
    let mut g = [0u8; 16];
    g.copy_from_slice(&d[..16]);
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_hashes_match_the_published_ones() {
        // The values ROS 2 Jazzy's generated type descriptions carry (docs/ros2.md).
        assert_eq!(
            type_hash("std_msgs/msg/String").unwrap(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            type_hash("sensor_msgs/msg/JointState").unwrap(),
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
        );
        assert_eq!(
            type_hash("std_msgs/msg/Float64MultiArray").unwrap(),
            "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
        );
        assert!(type_hash("nav_msgs/msg/Odometry").is_none());
    }

    #[test]
    fn key_expressions_and_tokens() {
        let h = "RIHS01_x";
        assert_eq!(
            topic_keyexpr(0, "/joint_states", "sensor_msgs/msg/JointState", h),
            "0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_x"
        );
        assert_eq!(
            qualify("~/force_commands", "/", "vlca"),
            "/vlca/force_commands"
        );
        assert_eq!(
            qualify("joint_states", "/robot", "vlca"),
            "/robot/joint_states"
        );
        let n = NodeInfo {
            domain: 3,
            zid: "abc".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "vlca".into(),
        };
        assert_eq!(node_token(&n), "@ros2_lv/3/abc/0/0/NN/%/%/vlca");
        assert_eq!(
            endpoint_token(
                &n,
                2,
                Entity::Publisher,
                "/joint_states",
                "sensor_msgs/msg/JointState",
                h
            ),
            "@ros2_lv/3/abc/0/2/MP/%/%/vlca/%joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_x/::,:,:,:,,"
        );
    }

    #[test]
    fn cdr_and_attachment_round_trip() {
        let m = JointState {
            name: vec!["knee".into()],
            position: vec![0.5],
            ..Default::default()
        };
        let b = to_cdr(&m).unwrap();
        // Encapsulation: CDR little-endian.
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(from_cdr::<JointState>(&b).unwrap(), m);
        assert!(from_cdr::<JointState>(&b[..10]).is_err());
        let g = gid("abc", 1);
        let a = attachment(7, -1, &g);
        assert_eq!(parse_attachment(&a), Some((7, -1, g)));
        assert_eq!(parse_attachment(&a[..32]), None);
        assert_ne!(gid("abc", 1), gid("abc", 2));
    }
}
