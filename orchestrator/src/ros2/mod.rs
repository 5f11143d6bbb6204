//! `formation run … --ros2 [ENDPOINT]`: the run as ROS 2 sees it over rmw_zenoh, ROS 2's Zenoh
//! middleware, with nothing of ROS built in. Every robot's pose is a
//! `geometry_msgs/msg/PoseStamped` on `/formation/<ROBOT>/pose`, their frames a
//! `tf2_msgs/msg/TFMessage` on `/tf` and the simulated time a `rosgraph_msgs/msg/Clock` on
//! `/clock`, in rmw_zenoh's keys, tokens and attachments ([`wire`]) and ROS's encoding
//! ([`cdr`]), published by a [`bridge::Bridge`] beside the recorder (docs/ros2.md).

pub mod bridge;
pub mod cdr;
pub mod wire;
