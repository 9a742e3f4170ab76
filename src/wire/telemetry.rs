//! The telemetry message every client gets at `telemetry_hz` (and `GET /api/state`, and
//! `play`'s output lines). Built on the reader's side, never on the real-time thread.

use super::{ForwardOutput, QJson};
use schemars::JsonSchema;
use serde::Serialize;

/// `{"type": "telemetry", ...}`: one snapshot of the controller.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "telemetry", extend("additionalProperties" = false))]
pub struct TelemetryJson<'a, F: Serialize> {
    /// Always `"telemetry"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "telemetry"))]
    pub kind: &'static str,
    /// Time since the controller started \[s\].
    pub t: f64,
    /// Cycle number.
    pub seq: u64,
    /// `init`, `enabling`, `holding`, `running`, `fault` or `stopped`.
    #[schemars(extend("enum" = ["init", "enabling", "holding", "running", "fault", "stopped"]))]
    pub state: &'static str,
    /// The latest command's configuration.
    pub q_des: QJson,
    /// The filtered configuration being driven to.
    pub q: QJson,
    /// The filter changed the command.
    pub clipped: bool,
    /// Resolved tensions \[N\].
    pub tensions: &'a [f64],
    /// Tendon displacement targets \[m\].
    pub displacements: &'a [f64],
    /// Motor targets sent \[counts\].
    pub counts_cmd: &'a [i32],
    /// Drive positions reported \[counts\].
    pub counts_actual: &'a [i32],
    /// The homing offset of each drive in force \[counts\]: the counts of the straight
    /// pose (`drive.homing_offset`, or the position at enable with `drive.homing = "offset"`).
    pub homing_offsets: &'a [i32],
    /// The section as measured: forward kinematics of what the drives report (or the
    /// simulated catheter), in the shape of a `forward` line.
    pub measured: ForwardOutput<'a>,
    /// Faults since the last enable.
    pub faults: F,
    /// The latest command the model could not take, held without a fault (null when none).
    pub command_error: Option<CommandErrorJson>,
    /// Loop timing.
    #[serde(rename = "loop")]
    pub loop_: LoopJson,
    /// The outer loop on the shape sensor: `"off"` or `"integral"`.
    #[schemars(extend("enum" = ["off", "integral"]))]
    pub feedback: &'static str,
    /// The correction feedback adds to the operator's filtered q, in q's shape (null when
    /// feedback is off).
    pub q_correction: Option<QJson>,
    /// The shape sensor as the controller hears it.
    pub sensor: SensorJson,
    /// Why `q` differs from `q_des` (the filter's reasons, and `tip_unreachable`).
    pub clip: Vec<&'static str>,
    /// The tip of `q` \[m\], base frame (z along the straight manipulator).
    pub tip: [f64; 3],
    /// The task-space target being followed \[m\] (null: none).
    pub tip_target: Option<[f64; 3]>,
    /// The tip of `measured.q` \[m\].
    pub tip_measured: [f64; 3],
    /// The operator's clutch: `"engaged"` or `"out"` (tip deltas move nothing).
    #[schemars(extend("enum" = ["engaged", "out"]))]
    pub clutch: &'static str,
    /// Tip deltas clipped to `controller.max_tip_step` so far.
    pub tip_clipped: u64,
    /// Filter calls the inverse kinematics made this cycle (0: none); replay makes the same
    /// in the same cycle.
    pub ik_calls: u32,
    /// A solve of the inverse kinematics is under way: the cycle's budget
    /// (`controller.ik_budget_us`) stopped it and it goes on at the next cycle; `q` is its
    /// best feasible configuration so far.
    pub ik_solving: bool,
    /// Who holds the operator lease: null (nobody), `"console"` (an operator on the
    /// WebSocket) or `"ros2"` (the ROS 2 node's command topics). The server's telemetry
    /// always has it; `play`'s lines and recordings do not.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(extend("enum" = ["console", "ros2", null]))]
    pub lease: Option<Option<&'static str>>,
    /// The recording, when the controller can record (the server's; not `play`'s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingBrief>,
}

/// Every state of the recorder (`GET /api/recording`'s `state`, telemetry's `recording.state`).
pub const RECORDING_STATES: [&str; 5] = ["off", "starting", "recording", "stopping", "failed"];

/// `recording` in telemetry: the recording's state, size and duration (the path and the
/// counters in full are `GET /api/recording`'s, with the token).
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct RecordingBrief {
    /// `"off"`, `"starting"`, `"recording"`, `"stopping"` or `"failed"`.
    #[schemars(extend("enum" = RECORDING_STATES))]
    pub state: &'static str,
    /// Bytes written to the file so far.
    pub bytes: u64,
    /// Seconds since the recording started (of the last one, when off).
    pub seconds: f64,
    /// Records the controller could not hand over.
    pub dropped: u64,
}

/// `sensor`: the shape sensor's state in telemetry.
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SensorJson {
    /// `"none"` (never heard), `"live"`, or `"silent"` (past `controller.sensor_timeout_ms`:
    /// the correction holds).
    #[schemars(extend("enum" = ["none", "live", "silent"]))]
    pub state: &'static str,
    /// Where the last accepted sample came from: `"simulated"` or `"websocket"` (null: none).
    #[schemars(extend("enum" = ["simulated", "websocket", null]))]
    pub source: Option<&'static str>,
    /// The last accepted sample's q (null: none).
    pub q: Option<QJson>,
    /// Samples accepted.
    pub accepted: u64,
    /// Samples rejected: not finite, implausibly fast (`controller.sensor_max_rate`), too
    /// far from the model's prediction (`controller.sensor_max_error`), or with a `t` that
    /// did not increase.
    pub rejected: u64,
    /// The feedback correction sits at `controller.feedback_limit` in some component: the
    /// sensor asks for more than the loop may correct (the console warns).
    pub at_limit: bool,
    /// The address of the tracker's WebSocket session while one is authenticated (the
    /// server fills it in; null: none).
    pub address: Option<String>,
}

/// `loop`: the real-time loop's rate and timing.
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct LoopJson {
    /// Control rate \[Hz\].
    pub rate_hz: u32,
    /// 99th percentile wake-up jitter \[us\].
    pub jitter_p99_us: f64,
    /// Cycles that missed their deadline.
    pub overruns: u64,
}

/// One fault in telemetry: `{"name", "node", "tendon", "code", "seq"}`.
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct FaultJson<'a> {
    /// `heartbeat_lost`, `emcy`, `drive_fault`, `following_error`, `bus_error`, ...
    pub name: &'static str,
    /// Drive node id (0 = not a drive's).
    pub node: u8,
    /// The drive's tendon name, when it is one.
    pub tendon: Option<&'a str>,
    /// EMCY or SDO abort code, else 0.
    pub code: u32,
    /// Cycle it was raised in.
    pub seq: u64,
    /// One line for the operator: what happened, to which drive (e.g. "node 2: SDO write
    /// of 0x60C2:1 (interpolation time period) aborted: object does not exist (0x06020000)").
    pub message: String,
    /// A `bus_error`'s kind: `bus_off`, `error_passive`, `no_ack`, `protocol`,
    /// `tx_queue_full`, `controller`, `error_frame`, `io`, `closed`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kind: Option<&'static str>,
}

/// `command_error`: `{"seq", "message"}`, a command the model could not take (targets held).
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct CommandErrorJson {
    /// The command's operator sequence number (0 when it gave none).
    pub seq: u64,
    /// Why it could not be taken.
    pub message: String,
}
