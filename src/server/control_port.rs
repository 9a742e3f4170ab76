//! The server's view of the real-time controller: the [`ControlPort`] trait and what its
//! methods answer ([`SwapError`], [`LoopMetrics`]). Its implementations are
//! [`super::LiveControl`] (the real controller) and, for tests, `FakeControl`.
//!
//! The server never touches the control thread, the bus or the model's hot path directly:
//! it hands commands to a `ControlPort` and reads telemetry and metrics back. Every method
//! must return promptly (no waiting on the control cycle or the bus); the real controller's
//! adapter passes commands through its lock-free single-slot buffer and reads the latest
//! telemetry from its ring.

use crate::config::Config;
use crate::wire::Command;
use serde_json::Value;

/// Why a configuration could not be swapped into the running controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SwapError {
    /// The change cannot apply while the drives are enabled (tendon count, node ids,
    /// `rate_hz`): HTTP 409.
    #[error("{0}")]
    Conflict(String),
    /// The controller could not build its model from the configuration: HTTP 422.
    #[error("{0}")]
    Invalid(String),
}

/// The control loop's timing and bus counters, for `/metrics`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoopMetrics {
    /// Control rate \[Hz\].
    pub rate_hz: u32,
    /// Median wake-up jitter \[us\].
    pub jitter_p50_us: f64,
    /// 99th percentile wake-up jitter \[us\].
    pub jitter_p99_us: f64,
    /// Largest wake-up jitter \[us\].
    pub jitter_max_us: f64,
    /// Cycles that missed their deadline.
    pub overruns: u64,
    /// Cycles run.
    pub cycles: u64,
    /// CAN frames sent.
    pub frames_sent: u64,
    /// CAN frames received.
    pub frames_received: u64,
    /// Faults raised since start.
    pub faults: u64,
    /// The recording's state, for a controller that can record.
    pub recording: Option<RecordingMetrics>,
}

impl From<&crate::control::LoopStats> for LoopMetrics {
    /// The loop's own figures; `faults` and `recording` are the caller's to fill in.
    fn from(s: &crate::control::LoopStats) -> Self {
        LoopMetrics {
            rate_hz: s.rate_hz,
            jitter_p50_us: s.jitter.p50,
            jitter_p99_us: s.jitter.p99,
            jitter_max_us: s.jitter.max,
            overruns: s.overruns,
            cycles: s.cycles,
            frames_sent: s.frames_sent,
            frames_received: s.frames_received,
            ..LoopMetrics::default()
        }
    }
}

/// A recording's figures for `/metrics`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RecordingMetrics {
    /// Recording now.
    pub on: bool,
    /// Bytes written by the current (or last) recording.
    pub bytes: u64,
    /// Messages written.
    pub messages: u64,
    /// Records dropped.
    pub dropped: u64,
}

/// What the server needs from the controller. Every method returns promptly.
pub trait ControlPort: Send + Sync + 'static {
    /// A new operator command (already checked to be finite; the controller's input
    /// filter (35) clips it).
    fn command(&self, c: Command);
    /// Quick stop: hold the last configuration.
    fn stop(&self);
    /// Clear a fault; the controller resumes holding.
    fn reset(&self);
    /// The latest telemetry object (`"type": "telemetry"`).
    fn telemetry_json(&self) -> Value;
    /// The safety state: `"running"`, `"holding"`, `"fault"` or `"stopped"`.
    fn state(&self) -> &'static str;
    /// Apply a validated configuration at the next cycle boundary.
    fn swap_config(&self, cfg: Config) -> Result<(), SwapError>;
    /// Loop timing and bus counters.
    fn metrics(&self) -> LoopMetrics;
    /// The operator's clutch: out (tip deltas move nothing, the target follows the tip) or in.
    fn clutch(&self, engaged: bool) {
        let _ = engaged;
    }
    /// A shape sensor sample from a sensor client: q (already checked for shape and
    /// finiteness) at the sender's time `t` \[s\]. The controller's own gate judges it.
    /// `session` names the sender: each sender's `t` must increase (the controller
    /// rejects and counts a sample whose `t` does not).
    fn sensor(&self, q: crate::model::Q, t: f64, session: u64) {
        let _ = (q, t, session);
    }
    /// The operator dropped tracker `session`: its samples are ignored and the correction
    /// they built is taken away.
    fn drop_sensor(&self, session: u64) {
        let _ = session;
    }
    /// `GET /api/drives`: each drive's identity, NMT state and bring-up (`wire::Drives`).
    fn drives_json(&self) -> Value {
        serde_json::json!({ "drives": [] })
    }
    /// The latest telemetry snapshot and the wall clock at its cycle clock's zero \[ns since
    /// the Unix epoch\], for a controller that has them (the real one): what the ROS 2
    /// node publishes.
    fn snapshot(&self) -> Option<(crate::control::Telemetry, u64)> {
        None
    }
    /// The recorder, for a controller that can record (the real one).
    fn recorder(&self) -> Option<&crate::record::Recorder> {
        None
    }
}
