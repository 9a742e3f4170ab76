//! The operator lease handed to ROS 2, and the ROS 2 node's way in.
//!
//! The operator holding the lease sends `{"type": "handover", "to": "ros2"}`: the lease
//! passes to ROS 2 ([`ROS2_HOLDER`]) and the controller holds, so ROS 2 starts from a hold
//! as a new operator does. Only with `ros2.enabled` and `ros2.commands`. From then on the
//! node's commands ([`AppState::ros2_command`]) pass the operator's parser and bounds
//! (`wire::parse_any_command`) and reach the controller through the same slot; every
//! other time they are ignored and counted. A console takes the lease back as from any
//! operator (`auth` with `take_over`), and a stop with the token holds the controller and
//! refuses ROS 2's commands until ROS 2 acknowledges with its own `pause`, as it refuses
//! a console operator's until its own `stop`. The controller's `command_timeout_ms`
//! holds a silent ROS 2 as it holds a silent console.

use super::state::AppState;
use crate::wire::parse_any_command;
use serde_json::{Map, Value};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::sync::Notify;

pub use super::auth::{Holder, ROS2_HOLDER};

/// Why a ROS 2 command moved nothing.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// ROS 2 does not hold the lease (or its commands are off): ignored.
    #[error("ROS 2 does not hold the lease")]
    NotGranted,
    /// A stop on the token holds the controller until ROS 2 sends `pause`.
    #[error("stopped by a client with the token: send pause to acknowledge, then command again")]
    Stopped,
    /// The command does not parse or is out of bounds.
    #[error("{0}")]
    Bad(String),
}

impl AppState {
    /// True when the configuration lets ROS 2 hold the lease.
    pub fn ros2_commands_on(&self) -> bool {
        let c = self.config();
        c.ros2.enabled && c.ros2.commands
    }

    /// Pass the lease of connection `conn` to ROS 2 and hold the controller; the reason
    /// when it cannot be.
    pub(super) fn hand_over_to_ros2(&self, conn: u64) -> Result<(), &'static str> {
        if !self.ros2_commands_on() {
            return Err("ROS 2 commands are off: set ros2.enabled and ros2.commands, then restart");
        }
        if !self.inner.lease.hand_over(conn, ROS2_HOLDER, Arc::new(Notify::new())) {
            return Err("handover needs the operator lease");
        }
        // A token stop the console had not acknowledged does not pass to ROS 2: the
        // handover holds the controller, and ROS 2 starts from that hold.
        let _ = self.inner.token_stopped.compare_exchange(conn, 0, Ordering::AcqRel, Ordering::Relaxed);
        self.hold();
        Ok(())
    }

    /// A ROS 2 command, as the operator's `command` message's object (`q`'s shape, `tip`
    /// or `displacements`), or why the message could not be read as one: checked by the
    /// operator's parser and passed to the controller while ROS 2 holds the lease.
    /// Counted either way (`/metrics`).
    pub fn ros2_command(&self, obj: Result<Map<String, Value>, String>) -> Result<(), Refused> {
        let counters = self.counters();
        if self.lease_holder() != Holder::Ros2 || !self.ros2_commands_on() {
            counters.ros2_ignored.fetch_add(1, Ordering::Relaxed);
            return Err(Refused::NotGranted);
        }
        let cfg = self.config();
        let parsed = obj.and_then(|o| {
            parse_any_command(&o, cfg.is_spatial(), cfg.n_sections(), cfg.n_tendons(), &["type"])
                .map_err(|e| e.to_string())
        });
        let c = match parsed {
            Ok(c) => c,
            Err(e) => {
                counters.ros2_rejected.fetch_add(1, Ordering::Relaxed);
                return Err(Refused::Bad(e));
            }
        };
        if self.inner.token_stopped.load(Ordering::Acquire) == ROS2_HOLDER {
            counters.ros2_rejected.fetch_add(1, Ordering::Relaxed);
            return Err(Refused::Stopped);
        }
        self.drive(c);
        counters.ros2_commands.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// ROS 2's `pause` (`state_command`): holds the controller while ROS 2 holds the lease,
    /// and acknowledges a token stop; ignored otherwise.
    pub fn ros2_pause(&self) -> Result<(), Refused> {
        if self.lease_holder() != Holder::Ros2 || !self.ros2_commands_on() {
            self.counters().ros2_ignored.fetch_add(1, Ordering::Relaxed);
            return Err(Refused::NotGranted);
        }
        self.hold();
        let _ = self.inner.token_stopped.compare_exchange(ROS2_HOLDER, 0, Ordering::AcqRel, Ordering::Relaxed);
        Ok(())
    }
}
