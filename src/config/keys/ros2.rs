//! `[ros2]`: the server as a ROS 2 node (off by default).

use crate::config::key_kinds::{Key, Kind, Value, int, optional};

/// The longest namespace \[bytes\].
pub const NAMESPACE_BYTES: usize = 128;

/// Run the ROS 2 node.
pub const ENABLED: Key = optional(
    "ros2.enabled",
    "-",
    Kind::Bool,
    Value::Bool(false),
    "run the server as the ROS 2 node tendon_teleop (DDS on the machine's network); restart to change",
);
/// The DDS domain.
pub const DOMAIN_ID: Key =
    optional("ros2.domain_id", "-", int(0, 232), Value::Int(0), "DDS domain (ROS_DOMAIN_ID); restart to change");
/// The namespace of every topic but /tf and /diagnostics.
pub const NAMESPACE: Key = optional(
    "ros2.namespace",
    "-",
    Kind::Text { max_bytes: Some(NAMESPACE_BYTES) },
    Value::Str("/catheter"),
    "absolute ROS namespace of the topics, like /catheter (names of letters, digits and _); restart to change",
);
/// The publishing rate \[Hz\].
pub const RATE_HZ: Key =
    optional("ros2.rate_hz", "Hz", int(1, 1000), Value::Int(100), "publishing rate, at most controller.rate_hz");
/// Accept the command topics.
pub const COMMANDS: Key = optional(
    "ros2.commands",
    "-",
    Kind::Bool,
    Value::Bool(false),
    "accept servo_jp, servo_cp, actuators/servo_jp and state_command while the console has handed the lease to ROS 2; restart to change",
);
