//! rmw_zenoh's wire contract, as a ROS 2 node on `rmw_zenoh_cpp` reads it (its design document,
//! ros2/rmw_zenoh `docs/design.md`, and `liveliness_utils.cpp`, `attachment_helpers.cpp`,
//! `qos.cpp`): the key a topic's samples travel under, the liveliness tokens that put a node and
//! its publishers in the ROS graph, the QoS written into them, the publisher's GID and the
//! attachment every sample carries. The format of rmw_zenoh 0.2.4 and later (ROS 2 Jazzy) and
//! 0.6 (Kilted); Jazzy's 0.2.0 to 0.2.3 wrote another attachment, and Humble no type hashes.

/// A message type as rmw_zenoh names it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageType {
    /// ROS's name: `geometry_msgs/msg/PoseStamped`.
    pub ros: &'static str,
    /// The DDS name of the type support: `geometry_msgs::msg::dds_::PoseStamped_`.
    pub dds: &'static str,
    /// Its type hash (REP 2011, RIHS01: SHA-256 of its type description).
    pub hash: &'static str,
}

/// `geometry_msgs/msg/PoseStamped`; the hash is the type support's (ros-geometry-msgs 5.5.1,
/// Kilted, and 5.3.6, Jazzy: `share/geometry_msgs/msg/PoseStamped.json`), read back from
/// rclpy's type support by tests/py/ros2_check.py.
pub const POSE_STAMPED: MessageType = MessageType {
    ros: "geometry_msgs/msg/PoseStamped",
    dds: "geometry_msgs::msg::dds_::PoseStamped_",
    hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
};

/// `tf2_msgs/msg/TFMessage`; no tf2_msgs is on PyPI, so the hash is computed by REP 2011's
/// rule from `transforms: geometry_msgs/TransformStamped[]` and TransformStamped's shipped
/// description (ros-geometry-msgs 5.5.1), as tests/py/ros2_check.py does again; it is also
/// the hash in ZettaScale's rmw_zenoh examples (`%tf/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369…`).
pub const TF_MESSAGE: MessageType = MessageType {
    ros: "tf2_msgs/msg/TFMessage",
    dds: "tf2_msgs::msg::dds_::TFMessage_",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};

/// `rosgraph_msgs/msg/Clock`; the hash as for [`POSE_STAMPED`] (ros-rosgraph-msgs 2.3.0
/// and 2.0.3).
pub const CLOCK: MessageType = MessageType {
    ros: "rosgraph_msgs/msg/Clock",
    dds: "rosgraph_msgs::msg::dds_::Clock_",
    hash: "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
};

/// A publisher's QoS as rmw_zenoh writes it into its token (`qos_to_keyexpr`):
/// `reliability:durability:history,depth:deadline:lifespan:liveliness,lease`, each field left
/// empty where it is rmw_zenoh's default (reliable, volatile, keep-last 42, infinite times,
/// automatic liveliness).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Qos {
    pub best_effort: bool,
    /// Keep-last depth.
    pub depth: u32,
}

/// What a ROS 2 node's default publisher is (`rclcpp::QoS(10)`): reliable, keep-last 10.
pub const DEFAULT_QOS: Qos = Qos {
    best_effort: false,
    depth: 10,
};
/// tf2_ros's broadcaster (`DynamicBroadcasterQoS`): reliable, keep-last 100.
pub const TF_QOS: Qos = Qos {
    best_effort: false,
    depth: 100,
};
/// The clock's (`rclcpp::ClockQoS`, what a node with use_sim_time subscribes with):
/// best effort, keep-last 1.
pub const CLOCK_QOS: Qos = Qos {
    best_effort: true,
    depth: 1,
};

impl Qos {
    pub fn keyexpr(&self) -> String {
        // rmw's enums: RMW_QOS_POLICY_RELIABILITY_BEST_EFFORT = 2
        let reliability = if self.best_effort { "2" } else { "" };
        format!("{reliability}::,{}:,:,:,,", self.depth)
    }
}

/// `/` → `%`, as in every name a token carries.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// A topic a node publishes.
#[derive(Debug, Clone, PartialEq)]
pub struct Topic {
    /// Fully qualified: `/formation/RL/pose`.
    pub name: String,
    pub kind: MessageType,
    pub qos: Qos,
}

impl Topic {
    /// The key its samples travel under: `<domain>/<name without its leading />/<DDS type>/<hash>`
    /// (the slashes inside the name stay key levels).
    pub fn data_key(&self, domain: u32) -> String {
        let name = self.name.strip_prefix('/').unwrap_or(&self.name);
        let name = name.strip_suffix('/').unwrap_or(name);
        format!("{domain}/{name}/{}/{}", self.kind.dds, self.kind.hash)
    }
}

/// The node a run's topics belong to, in the ROS graph of `domain`, on the Zenoh session `zid`.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    pub domain: u32,
    /// The session's id as Zenoh writes it (lower-case hex, no leading zeros).
    pub zid: String,
    /// Its entity id (nodes and their publishers draw from one counter).
    pub id: u32,
    /// Namespace, `/` for none.
    pub namespace: String,
    pub name: String,
}

/// What rmw_zenoh's tokens all start with (a hermetic chunk: `**` does not match it).
const ADMIN_SPACE: &str = "@ros2_lv";
/// The enclave of a node that sets none (rcl's `/`).
const ENCLAVE: &str = "%";

impl Node {
    /// `@ros2_lv/<domain>/<zid>/<nid>/<id>/NN/<enclave>/<namespace>/<name>`.
    pub fn token(&self) -> String {
        self.entity(self.id, "NN")
    }

    fn entity(&self, id: u32, kind: &str) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{id}/{kind}/{ENCLAVE}/{}/{}",
            self.domain,
            self.zid,
            self.id,
            mangle(&self.namespace),
            self.name
        )
    }

    /// A publisher's token: the node's, kind `MP` with the publisher's entity id, and the
    /// topic's mangled name, DDS type, hash and QoS.
    pub fn publisher_token(&self, id: u32, topic: &Topic) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.entity(id, "MP"),
            mangle(&topic.name),
            topic.kind.dds,
            topic.kind.hash,
            topic.qos.keyexpr()
        )
    }
}

/// A publisher's GID: the XXH3-128 hash of its token, low 64 bits then high, little-endian.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// The attachment of a sample (33 bytes): its sequence number (from 1 per publisher) and the
/// time it was sent (ns since the Unix epoch), each an i64 little-endian, the GID's length
/// (16, one byte) and the publisher's GID.
pub fn attachment(sequence: i64, sent_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut a = [0u8; 33];
    a[..8].copy_from_slice(&sequence.to_le_bytes());
    a[8..16].copy_from_slice(&sent_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

/// Whether `name` is a legal ROS 2 name token (a part of a topic name): letters, digits and
/// underscores, not starting with a digit, no double underscore, not ending in one.
pub fn legal_token(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !name.contains("__")
        && !name.ends_with('_')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> Node {
        Node {
            domain: 0,
            zid: "3f1c9a0e5b7d4c2a8e6f0b1d2c3a4b5e".into(),
            id: 0,
            namespace: "/".into(),
            name: "formation_bridge".into(),
        }
    }

    fn pose() -> Topic {
        Topic {
            name: "/formation/RL/pose".into(),
            kind: POSE_STAMPED,
            qos: DEFAULT_QOS,
        }
    }

    #[test]
    fn a_topic_s_key_is_domain_name_type_and_hash() {
        assert_eq!(
            pose().data_key(0),
            "0/formation/RL/pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        );
        let tf = Topic {
            name: "/tf".into(),
            kind: TF_MESSAGE,
            qos: TF_QOS,
        };
        assert_eq!(
            tf.data_key(7),
            "7/tf/tf2_msgs::msg::dds_::TFMessage_/\
             RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
        );
    }

    #[test]
    fn tokens_are_rmw_zenoh_s_and_the_qos_leaves_its_defaults_empty() {
        // rmw_zenoh's design.md has `::,7:,:,:,,` for a reliable keep-last-7 talker
        assert_eq!(
            Qos {
                best_effort: false,
                depth: 7
            }
            .keyexpr(),
            "::,7:,:,:,,"
        );
        assert_eq!(CLOCK_QOS.keyexpr(), "2::,1:,:,:,,");
        assert_eq!(
            node().token(),
            "@ros2_lv/0/3f1c9a0e5b7d4c2a8e6f0b1d2c3a4b5e/0/0/NN/%/%/formation_bridge"
        );
        assert_eq!(
            node().publisher_token(1, &pose()),
            "@ros2_lv/0/3f1c9a0e5b7d4c2a8e6f0b1d2c3a4b5e/0/1/MP/%/%/formation_bridge/\
             %formation%RL%pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8/::,10:,:,:,,"
        );
        let clock = Topic {
            name: "/clock".into(),
            kind: CLOCK,
            qos: CLOCK_QOS,
        };
        let n = Node {
            namespace: "/formation".into(),
            ..node()
        };
        assert_eq!(
            n.publisher_token(3, &clock),
            "@ros2_lv/0/3f1c9a0e5b7d4c2a8e6f0b1d2c3a4b5e/0/3/MP/%/%formation/formation_bridge/\
             %clock/rosgraph_msgs::msg::dds_::Clock_/\
             RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564/2::,1:,:,:,,"
        );
    }

    #[test]
    fn a_gid_is_the_xxh3_128_of_the_token_and_the_attachment_33_bytes() {
        // python-xxhash 4.1.0: xxh3_128(token).intdigest().to_bytes(16, "little"), which
        // rmw_zenoh's simplified_XXH3_128bits gives byte for byte
        let g = gid(&node().publisher_token(1, &pose()));
        let want: [u8; 16] = 0x_d4d39629_180ef4a3_1d5b5abc_0d5fdb5e_u128.to_le_bytes();
        assert_eq!(g, want);
        assert_eq!(
            gid(""),
            0x99aa06d3014798d86001c324468d497f_u128.to_le_bytes()
        );
        let a = attachment(1, 1_700_000_000_000_000_500, &g);
        let hex: String = a.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "0100000000000000f4012a36fe9c9717105edb5f0dbc5a5b1da3f40e182996d3d4"
        );
    }

    #[test]
    fn every_robot_name_is_a_legal_ros_name_for_any_team() {
        // 1000 followers, ten times the limit, so a raised limit keeps the check
        let team = formation_tasks::Roster::new(10 * formation_tasks::limits::MAX_FOLLOWERS);
        let mut names = 0;
        for role in team.processes() {
            if let Some(robot) = role.robot() {
                let name = robot.name();
                assert!(legal_token(&name), "{name}");
                names += 1;
            }
        }
        assert!(names > 2000, "{names} robots");
        for bad in ["1RL", "R L", "RL_", "R__L", "", "R/L", "RÉ"] {
            assert!(!legal_token(bad), "{bad:?}");
        }
    }
}
