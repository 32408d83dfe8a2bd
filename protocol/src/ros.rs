//! ROS 2 over rmw_zenoh, for an agent that drives a ROS 2 base (`claimnav agent --ros`) and a
//! sim whose robots behave like ROS 2 bases (`claimnav sim --ros`).
//!
//! rmw_zenoh (ROS 2's Zenoh middleware) speaks plain Zenoh. What it puts on the wire, and what
//! this module builds:
//! - a topic's data key: `<domain>/<topic without its leading slash>/<DDS type
//!   name>/<RIHS01 type hash>`, e.g.
//!   `0/robot_3/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45…` ([`data_key`]);
//! - payloads in CDR, little-endian, after the 4-byte encapsulation header `00 01 00 00`
//!   ([`encode`], [`decode`]);
//! - on every sample an attachment of 33 bytes: the publisher's sequence number (i64), the
//!   source timestamp (i64, ns), the publisher's 16-byte GID with its length (`0x10`) before
//!   it, in Zenoh's own serialisation ([`Attachment`]);
//! - liveliness tokens for the ROS graph (`ros2 node list`, `ros2 topic list`):
//!   `@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node>`,
//!   and for a publisher or subscription `…/<topic>/<DDS type name>/<type hash>/<QoS>`, every
//!   `/` inside a name written `%` ([`Entity`]).
//!
//! Pure: no I/O. The message types are the ROS ones (`geometry_msgs/msg/Twist`,
//! `nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseWithCovarianceStamped`) field for field;
//! their type hashes are the ones ROS 2 computes (checked in CI against the JSON type
//! descriptions ROS 2's Python wheels ship, and the bytes against `rclpy`'s serializer).

use serde::de::{DeserializeOwned, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A ROS 2 message type: its name and the RIHS01 hash ROS 2 computed from its description.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// `package/msg/Type`.
    pub name: &'static str,
    pub hash: &'static str,
}

impl RosType {
    /// The DDS name rmw_zenoh puts in keys: `package::msg::dds_::Type_`.
    pub fn dds_name(&self) -> String {
        let mut parts = self.name.split('/');
        let (pkg, kind, ty) = (
            parts.next().unwrap_or(""),
            parts.next().unwrap_or(""),
            parts.next().unwrap_or(""),
        );
        format!("{pkg}::{kind}::dds_::{ty}_")
    }
}

pub const TWIST: RosType = RosType {
    name: "geometry_msgs/msg/Twist",
    hash: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
};
pub const ODOMETRY: RosType = RosType {
    name: "nav_msgs/msg/Odometry",
    hash: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
};
pub const POSE_WITH_COVARIANCE_STAMPED: RosType = RosType {
    name: "geometry_msgs/msg/PoseWithCovarianceStamped",
    hash: "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
};

/// A ROS message this module can put on the wire.
pub trait RosMessage: Serialize + DeserializeOwned {
    const TYPE: RosType;
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// A time in seconds (non-negative, below 2^31 s; others are clamped).
    pub fn from_s(t_s: f64) -> Self {
        let t = if t_s.is_finite() {
            t_s.clamp(0.0, f64::from(i32::MAX))
        } else {
            0.0
        };
        let sec = t.floor();
        Self {
            sec: sec as i32,
            nanosec: (((t - sec) * 1e9) as u32).min(999_999_999),
        }
    }
    pub fn as_s(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self::from_yaw(0.0)
    }
}

impl Quaternion {
    /// A rotation about z by `yaw_rad`.
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let h = 0.5 * yaw_rad;
        Self {
            x: 0.0,
            y: 0.0,
            z: h.sin(),
            w: h.cos(),
        }
    }
    /// The rotation's yaw (about z), rad.
    pub fn yaw_rad(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y))
            .atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
    fn norm(&self) -> f64 {
        (self.x * self.x + self.y * self.y + self.z * self.z + self.w * self.w).sqrt()
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosPose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// A row-major 6×6 covariance (x, y, z, rotation about x, y, z), as ROS has it: 36 doubles,
/// no length on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple as _;
        let mut t = s.serialize_tuple(36)?;
        for x in &self.0 {
            t.serialize_element(x)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 doubles")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, x) in c.iter_mut().enumerate() {
                    *x = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: RosPose,
    pub covariance: Covariance,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Twist {
    /// A ground robot's command: forward speed, m/s, and turn rate, rad/s.
    pub fn planar(v_mps: f64, omega_radps: f64) -> Self {
        Self {
            linear: Vector3 {
                x: v_mps,
                ..Vector3::default()
            },
            angular: Vector3 {
                z: omega_radps,
                ..Vector3::default()
            },
        }
    }
    /// Refused: a non-finite component.
    pub fn validate(&self) -> Result<(), String> {
        let v = [
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z,
        ];
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err("a Twist with a non-finite component".into())
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    pub header: Header,
    pub pose: PoseWithCovariance,
}

impl RosMessage for Twist {
    const TYPE: RosType = TWIST;
}
impl RosMessage for Odometry {
    const TYPE: RosType = ODOMETRY;
}
impl RosMessage for PoseWithCovarianceStamped {
    const TYPE: RosType = POSE_WITH_COVARIANCE_STAMPED;
}

/// The CDR encapsulation header of a little-endian payload.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RosError {
    #[error("a ROS payload of {0} bytes (shorter than its 4-byte CDR header)")]
    Short(usize),
    #[error(
        "a ROS payload in encapsulation {0:02x}{1:02x} (only little-endian CDR, 0001, is read)"
    )]
    Encapsulation(u8, u8),
    #[error("a {ty} that does not decode: {why}")]
    Cdr { ty: &'static str, why: String },
    #[error("a {ty} with {extra} bytes after its end")]
    Trailing { ty: &'static str, extra: usize },
    #[error("an attachment of {0} bytes (rmw_zenoh's is 33)")]
    Attachment(usize),
    #[error("a ROS name {0:?}: {1}")]
    Name(String, &'static str),
}

/// The payload of a message: the encapsulation header, then the CDR body.
pub fn encode<M: RosMessage>(m: &M) -> Vec<u8> {
    let mut out = CDR_LE.to_vec();
    // Writing to a Vec cannot fail, and every field of these types has a CDR form.
    if let Ok(body) = cdr_encoding::to_vec::<M, byteorder::LittleEndian>(m) {
        out.extend_from_slice(&body);
    }
    out
}

/// A message from its payload: little-endian CDR only; at most 3 bytes of padding after it.
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M, RosError> {
    let ty = M::TYPE.name;
    if bytes.len() < 4 {
        return Err(RosError::Short(bytes.len()));
    }
    if bytes[0] != 0x00 || bytes[1] != 0x01 {
        return Err(RosError::Encapsulation(bytes[0], bytes[1]));
    }
    let body = &bytes[4..];
    let (m, used) = cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body).map_err(|e| {
        RosError::Cdr {
            ty,
            why: e.to_string(),
        }
    })?;
    let extra = body.len().saturating_sub(used);
    if extra > 3 {
        return Err(RosError::Trailing { ty, extra });
    }
    Ok(m)
}

/// rmw_zenoh's attachment on every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    /// Nanoseconds since the Unix epoch.
    pub source_timestamp_ns: i64,
    pub source_gid: [u8; 16],
}

impl Attachment {
    pub const LEN: usize = 33;

    /// Zenoh's serialisation of `(i64, i64, [u8; 16])`: two little-endian integers, then the
    /// array as a sequence (its length as a one-byte varint, then the bytes).
    pub fn to_bytes(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        b[0..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..33].copy_from_slice(&self.source_gid);
        b
    }

    pub fn from_bytes(b: &[u8]) -> Result<Self, RosError> {
        if b.len() != Self::LEN || b[16] != 16 {
            return Err(RosError::Attachment(b.len()));
        }
        let i64_at = |k: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[k..k + 8]);
            i64::from_le_bytes(w)
        };
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&b[17..33]);
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp_ns: i64_at(8),
            source_gid: gid,
        })
    }
}

/// A name ROS accepts and a Zenoh key can hold: `/`-separated tokens of letters, digits and
/// `_`, none empty, none starting with a digit.
fn check_name(name: &str, absolute: bool) -> Result<(), RosError> {
    let bad = |why| Err(RosError::Name(name.to_owned(), why));
    let rest = match name.strip_prefix('/') {
        Some(r) => r,
        None if absolute => return bad("must start with /"),
        None => name,
    };
    if rest.is_empty() {
        return if absolute && name == "/" {
            Ok(())
        } else {
            bad("is empty")
        };
    }
    for token in rest.split('/') {
        if token.is_empty() {
            return bad("has an empty part (// or a trailing /)");
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return bad("has a part starting with a digit");
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return bad("may hold only letters, digits, _ and /");
        }
    }
    Ok(())
}

/// A node's place in a ROS 2 graph: its domain, namespace (`/` or `/robot_3`) and name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosNode {
    pub domain: u32,
    pub namespace: String,
    pub name: String,
}

impl RosNode {
    /// Refused: a namespace or name ROS would not accept (named in the error).
    pub fn new(domain: u32, namespace: &str, name: &str) -> Result<Self, RosError> {
        check_name(namespace, true)?;
        check_name(name, false)?;
        if name.contains('/') {
            return Err(RosError::Name(name.to_owned(), "a node name has no /"));
        }
        if domain > 232 {
            return Err(RosError::Name(domain.to_string(), "a domain id is 0–232"));
        }
        Ok(Self {
            domain,
            namespace: namespace.trim_end_matches('/').to_owned(),
            name: name.to_owned(),
        })
    }

    /// A topic's fully qualified name: `topic` itself if it starts with `/`, else under the
    /// node's namespace.
    pub fn topic(&self, topic: &str) -> Result<String, RosError> {
        check_name(topic, false)?;
        Ok(if topic.starts_with('/') {
            topic.to_owned()
        } else {
            format!("{}/{topic}", self.namespace)
        })
    }
}

/// The namespace of robot `i` where claimnav names it (the sim's bases, `claimnav run --ros`):
/// `/robot_<i>`.
pub fn robot_namespace(i: usize) -> String {
    format!("/robot_{i}")
}

/// The data key of a topic (`fq_topic` fully qualified, from [`RosNode::topic`]).
pub fn data_key(domain: u32, fq_topic: &str, ty: RosType) -> String {
    format!(
        "{domain}/{}/{}/{}",
        fq_topic.trim_matches('/'),
        ty.dds_name(),
        ty.hash
    )
}

/// Every ROS 2 liveliness token of a domain.
pub fn graph_key(domain: u32) -> String {
    format!("@ros2_lv/{domain}/**")
}

/// rmw_zenoh's QoS in a token for the ROS default profile (reliable, volatile, keep last 10):
/// fields equal to rmw_zenoh's own defaults are left empty, its default depth is 42.
pub const QOS_DEFAULT_DEPTH_10: &str = "::,10:,:,:,,";

/// What a liveliness token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
}

/// One entity of the ROS graph, to announce with a liveliness token.
#[derive(Debug, Clone)]
pub struct Entity<'a> {
    pub node: &'a RosNode,
    /// The Zenoh session's id, as Zenoh writes it.
    pub session_id: &'a str,
    /// The node's id within the session, and this entity's (the node's own for the node).
    pub node_id: u32,
    pub entity_id: u32,
    pub kind: EntityKind,
    /// A publisher's or subscription's topic (fully qualified) and type.
    pub topic: Option<(&'a str, RosType)>,
}

fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

impl Entity<'_> {
    pub fn token_key(&self) -> String {
        let kind = match self.kind {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        };
        let ns = if self.node.namespace.is_empty() {
            "/"
        } else {
            &self.node.namespace
        };
        let mut k = format!(
            "@ros2_lv/{}/{}/{}/{}/{kind}/%/{}/{}",
            self.node.domain,
            self.session_id,
            self.node_id,
            self.entity_id,
            mangle(ns),
            self.node.name
        );
        if let Some((topic, ty)) = self.topic {
            k.push_str(&format!(
                "/{}/{}/{}/{QOS_DEFAULT_DEPTH_10}",
                mangle(topic),
                ty.dds_name(),
                ty.hash
            ));
        }
        k
    }
}

/// How the robot's ROS frame sits in the claimnav map: a point `p` of the ROS frame is
/// `R(yaw) p + (x, y)` in the map, a heading `h` is `h + yaw`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MapFrame {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl std::str::FromStr for MapFrame {
    type Err = String;
    /// `X,Y,YAW` (m, m, rad).
    fn from_str(s: &str) -> Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{s:?}: {e} (expected X,Y,YAW in m, m, rad)"))?;
        match v[..] {
            [x_m, y_m, yaw_rad] if v.iter().all(|x| x.is_finite()) => {
                Ok(Self { x_m, y_m, yaw_rad })
            }
            _ => Err(format!(
                "{s:?}: expected three finite numbers X,Y,YAW (m, m, rad)"
            )),
        }
    }
}

/// A robot's planar pose read off a ROS message, in the claimnav map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    pub stamp_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// Forward speed, m/s, where the message has it (Odometry), else `None`.
    pub v_mps: Option<f64>,
}

impl MapFrame {
    /// The pose in the map, or why it is refused: a frame other than `frame_id`, a non-finite
    /// number, an orientation that is not a unit quaternion, or one tilted off the floor.
    pub fn planar(
        &self,
        header: &Header,
        pose: &RosPose,
        frame_id: &str,
    ) -> Result<PlanarPose, String> {
        if header.frame_id != frame_id {
            return Err(format!(
                "a pose in frame {:?} (expected {frame_id:?})",
                header.frame_id
            ));
        }
        let (p, q) = (pose.position, pose.orientation);
        if ![p.x, p.y, p.z, q.x, q.y, q.z, q.w]
            .iter()
            .all(|x| x.is_finite())
        {
            return Err("a pose with a non-finite number".into());
        }
        if (q.norm() - 1.0).abs() > 0.01 {
            return Err(format!(
                "a pose whose orientation is no unit quaternion (norm {:.3})",
                q.norm()
            ));
        }
        if q.x.hypot(q.y) > 0.1 {
            return Err("a pose tilted off the floor (roll or pitch)".into());
        }
        let (s, c) = self.yaw_rad.sin_cos();
        Ok(PlanarPose {
            stamp_s: header.stamp.as_s(),
            x_m: self.x_m + c * p.x - s * p.y,
            y_m: self.y_m + s * p.x + c * p.y,
            heading_rad: q.yaw_rad() + self.yaw_rad,
            v_mps: None,
        })
    }

    /// An odometry message's pose in the map, with its forward speed.
    pub fn odometry(&self, odom: &Odometry, frame_id: &str) -> Result<PlanarPose, String> {
        let mut p = self.planar(&odom.header, &odom.pose.pose, frame_id)?;
        let v = odom.twist.twist.linear.x;
        if !v.is_finite() {
            return Err("odometry with a non-finite speed".into());
        }
        p.v_mps = Some(v);
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// rclpy's `serialize_message` of a Twist with linear.x 0.5 and angular.z −0.25 (ROS 2's
    /// Python wheels; CI checks every type against rclpy itself).
    const RCLPY_TWIST: &str = "00010000000000000000e03f0000000000000000000000000000000000000000000000000000000000000000000000000000d0bf";

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn a_twist_is_rclpys_52_bytes() {
        let b = encode(&Twist::planar(0.5, -0.25));
        assert_eq!(b.len(), 52);
        assert_eq!(hex(&b), RCLPY_TWIST);
        assert_eq!(decode::<Twist>(&b).unwrap(), Twist::planar(0.5, -0.25));
    }

    #[test]
    fn an_odometry_with_rclpys_frames_is_724_bytes_and_decodes_back() {
        let o = Odometry {
            header: Header {
                stamp: Time::from_s(12.25),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: RosPose {
                    position: Point {
                        x: 1.5,
                        y: -2.0,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(0.7),
                },
                covariance: Covariance([0.01; 36]),
            },
            twist: TwistWithCovariance {
                twist: Twist::planar(0.4, 0.1),
                covariance: Covariance::default(),
            },
        };
        let b = encode(&o);
        assert_eq!(b.len(), 724);
        assert_eq!(decode::<Odometry>(&b).unwrap(), o);
        let p = MapFrame::default().odometry(&o, "odom").unwrap();
        assert!((p.heading_rad - 0.7).abs() < 1e-12 && p.v_mps == Some(0.4));
    }

    #[test]
    fn broken_payloads_are_refused_never_a_panic() {
        let good = encode(&Odometry::default());
        assert!(matches!(decode::<Odometry>(&[]), Err(RosError::Short(0))));
        let mut be = good.clone();
        be[1] = 0x00;
        assert!(matches!(
            decode::<Odometry>(&be),
            Err(RosError::Encapsulation(0, 0))
        ));
        for cut in [5, 20, 40, good.len() - 1] {
            assert!(decode::<Odometry>(&good[..cut]).is_err(), "cut at {cut}");
        }
        let mut long = good.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(matches!(
            decode::<Odometry>(&long),
            Err(RosError::Trailing { extra: 8, .. })
        ));
        // A string length far past the end.
        let mut huge = good;
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<Odometry>(&huge).is_err());
    }

    #[test]
    fn keys_and_tokens_are_rmw_zenohs() {
        assert_eq!(TWIST.dds_name(), "geometry_msgs::msg::dds_::Twist_");
        let node = RosNode::new(0, "/robot_3", "claimnav_agent").unwrap();
        let cmd = node.topic("cmd_vel").unwrap();
        assert_eq!(cmd, "/robot_3/cmd_vel");
        assert_eq!(
            data_key(0, &cmd, TWIST),
            format!(
                "0/robot_3/cmd_vel/geometry_msgs::msg::dds_::Twist_/{}",
                TWIST.hash
            )
        );
        let e = Entity {
            node: &node,
            session_id: "a1b2",
            node_id: 0,
            entity_id: 2,
            kind: EntityKind::Publisher,
            topic: Some((&cmd, TWIST)),
        };
        assert_eq!(
            e.token_key(),
            format!(
                "@ros2_lv/0/a1b2/0/2/MP/%/%robot_3/claimnav_agent/%robot_3%cmd_vel/geometry_msgs::msg::dds_::Twist_/{}/::,10:,:,:,,",
                TWIST.hash
            )
        );
        let root = RosNode::new(7, "/", "base").unwrap();
        let n = Entity {
            node: &root,
            session_id: "ff",
            node_id: 1,
            entity_id: 1,
            kind: EntityKind::Node,
            topic: None,
        };
        assert_eq!(n.token_key(), "@ros2_lv/7/ff/1/1/NN/%/%/base");
        assert_eq!(root.topic("odom").unwrap(), "/odom");
        for bad in [
            "robot",
            "/robot//x",
            "/robot/",
            "/1robot",
            "/ro*bot",
            "/ro bot",
        ] {
            assert!(RosNode::new(0, bad, "n").is_err(), "{bad}");
        }
        assert!(node.topic("cmd_vel/**").is_err());
        assert!(RosNode::new(233, "/", "n").is_err());
    }

    #[test]
    fn the_attachment_is_33_bytes_and_reads_back() {
        let a = Attachment {
            sequence_number: 7,
            source_timestamp_ns: 1_700_000_000_123_456_789,
            source_gid: [9; 16],
        };
        let b = a.to_bytes();
        assert_eq!(b.len(), 33);
        assert_eq!(b[16], 16);
        assert_eq!(Attachment::from_bytes(&b).unwrap(), a);
        assert!(Attachment::from_bytes(&b[..32]).is_err());
    }

    #[test]
    fn implausible_poses_are_refused_with_the_reason() {
        let frame: MapFrame = "1.0, 2.0, 1.5707963267948966".parse().unwrap();
        let header = Header {
            stamp: Time::from_s(1.0),
            frame_id: "map".into(),
        };
        let pose = RosPose {
            position: Point {
                x: 1.0,
                y: 0.0,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(0.0),
        };
        let p = frame.planar(&header, &pose, "map").unwrap();
        assert!((p.x_m - 1.0).abs() < 1e-12 && (p.y_m - 3.0).abs() < 1e-12);
        assert!((p.heading_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(
            frame
                .planar(&header, &pose, "odom")
                .unwrap_err()
                .contains("frame")
        );
        let mut nan = pose;
        nan.position.x = f64::NAN;
        assert!(frame.planar(&header, &nan, "map").is_err());
        let mut skew = pose;
        skew.orientation.w = 2.0;
        assert!(
            frame
                .planar(&header, &skew, "map")
                .unwrap_err()
                .contains("unit")
        );
        assert!("1,2".parse::<MapFrame>().is_err());
        assert!("1,2,inf".parse::<MapFrame>().is_err());
    }
}
