//! The ROS 2 node against an independent peer: Eclipse Cyclone DDS's Python binding
//! (`tests/ros2/peer.py`, PyPI `cyclonedds`) with the names and types ROS 2 gives, and the
//! real `tendon-teleop serve` on the simulated drives.
//!
//! DDS discovers by multicast, and test traffic stays on loopback: each test moves its
//! own thread into a network namespace of its own (`unshare(CLONE_NEWNET)`: it needs
//! root, as CI has) with `lo` up, multicast on and 224.0.0.0/4 routed via `lo`, and
//! starts the server, the peer and its own WebSocket and HTTP clients from that thread,
//! so they all live there and nowhere else.
//!
//! - `topics`: every topic received and equal to telemetry; `ros_discovery_info` names the
//!   node; the state and diagnostics topics.
//! - `commands`: ignored before the grant and followed after it; a bad one moves nothing and
//!   is counted; the deadman; a token stop until ROS 2's `pause`; the lease taken back.

#[path = "../common/mod.rs"]
mod common;

mod commands;
mod rig;
mod topics;
