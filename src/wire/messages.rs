//! The server's session messages (`hello`, auth replies, errors, `lease_lost`), its REST
//! bodies (errors, the feasible region of `GET /api/feasibility`) and the `bench loop` report.

use schemars::JsonSchema;
use serde::Serialize;

/// `{"type": "hello", ...}`: the first message on every WebSocket.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "hello", extend("additionalProperties" = false))]
pub struct Hello<'a> {
    /// Always `"hello"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "hello"))]
    pub kind: &'static str,
    /// Always `"observer"`: authenticate to operate.
    #[schemars(extend("const" = "observer"))]
    pub role: &'static str,
    /// Tendon names, in tendon order.
    pub tendons: Vec<&'a str>,
    /// Control rate \[Hz\].
    pub rate_hz: u32,
    /// Telemetry rate \[Hz\].
    pub telemetry_hz: u32,
    /// The design is spatial (`kappa` is `[kx, ky]`).
    pub spatial: bool,
}

/// `{"type": "auth", "ok": ..., "role": ...}`: the answer to an auth message.
#[derive(Clone, Copy, Serialize, JsonSchema)]
#[schemars(title = "auth reply", extend("additionalProperties" = false))]
pub struct AuthReply {
    /// Always `"auth"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "auth"))]
    pub kind: &'static str,
    /// The token was accepted.
    pub ok: bool,
    /// `"operator"` (the lease is this connection's), `"sensor"` (a shape sensor session)
    /// or `"observer"` (the token was refused).
    #[schemars(extend("enum" = ["operator", "observer", "sensor"]))]
    pub role: &'static str,
}

impl AuthReply {
    /// The reply granting the lease.
    pub const OPERATOR: AuthReply = AuthReply { kind: "auth", ok: true, role: "operator" };
    /// The reply refusing the token.
    pub const OBSERVER: AuthReply = AuthReply { kind: "auth", ok: false, role: "observer" };
}

/// `{"type": "error", "code": ..., "message": ...}` on the WebSocket.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "error", extend("additionalProperties" = false))]
pub struct ErrorMsg<'a> {
    /// Always `"error"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "error"))]
    pub kind: &'static str,
    /// `bad_request`, `not_operator`, `lease_held`, `rate_limited`, `tip_delta_clipped`, ...
    #[schemars(extend("enum" = ERROR_CODES))]
    pub code: &'a str,
    /// What was wrong, for people.
    pub message: &'a str,
}

/// Every `code` an `error` message carries.
pub const ERROR_CODES: [&str; 12] = [
    "bad_request",
    "not_operator",
    "lease_held",
    "bad_token",
    "rate_limited",
    "stopped",
    "tip_delta_clipped",
    "sensor_disabled",
    "sensor_held",
    "no_sensor",
    "not_sensor",
    "handover_refused",
];

impl<'a> ErrorMsg<'a> {
    /// An error with this code and message.
    pub fn new(code: &'a str, message: &'a str) -> Self {
        ErrorMsg { kind: "error", code, message }
    }
}

/// `{"type": "lease_lost", ...}`: sent to an operator another one took the lease from.
#[derive(Clone, Copy, Serialize, JsonSchema)]
#[schemars(title = "lease_lost", extend("additionalProperties" = false))]
pub struct LeaseLost {
    /// Always `"lease_lost"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "lease_lost"))]
    pub kind: &'static str,
    /// Always `"observer"`.
    #[schemars(extend("const" = "observer"))]
    pub role: &'static str,
    /// What happened, for people.
    pub message: &'static str,
}

impl LeaseLost {
    /// The one lease-lost message.
    pub const MESSAGE: LeaseLost = LeaseLost {
        kind: "lease_lost",
        role: "observer",
        message: "another operator took over the lease; you are an observer now",
    };
}

/// `{"type": "handover", "ok": true, "to": "ros2", "role": "observer"}`: the answer to
/// the operator's handover; the connection is an observer now, and ROS 2 holds the lease.
#[derive(Clone, Copy, Serialize, JsonSchema)]
#[schemars(title = "handover reply", extend("additionalProperties" = false))]
pub struct HandoverReply {
    /// Always `"handover"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "handover"))]
    pub kind: &'static str,
    /// Always true (a refused handover is an `error`, `handover_refused`).
    #[schemars(extend("const" = true))]
    pub ok: bool,
    /// Who holds the lease now: `"ros2"`.
    #[schemars(extend("const" = "ros2"))]
    pub to: &'static str,
    /// This connection's role now: `"observer"`.
    #[schemars(extend("const" = "observer"))]
    pub role: &'static str,
}

impl HandoverReply {
    /// The one answer to an accepted handover.
    pub const TO_ROS2: HandoverReply = HandoverReply { kind: "handover", ok: true, to: "ros2", role: "observer" };
}

/// `{"type": "stopped", "by": "token"}`: the answer to a `stop` that carried the right
/// operator token from a connection that does not hold the lease (anyone with the token
/// may stop; the controller holds).
#[derive(Clone, Copy, Serialize, JsonSchema)]
#[schemars(title = "stopped", extend("additionalProperties" = false))]
pub struct Stopped {
    /// Always `"stopped"`.
    #[serde(rename = "type")]
    #[schemars(extend("const" = "stopped"))]
    pub kind: &'static str,
    /// How the stop was authorised: always `"token"`.
    #[schemars(extend("const" = "token"))]
    pub by: &'static str,
}

impl Stopped {
    /// The one answer to a token stop.
    pub const BY_TOKEN: Stopped = Stopped { kind: "stopped", by: "token" };
}

/// A REST error body: `{"error": "..."}`, with `"issues"` (key path and message each) on
/// an invalid configuration.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "REST error", extend("additionalProperties" = false))]
pub struct ErrorBody<'a, I: Serialize> {
    /// What was wrong.
    pub error: &'a str,
    /// The configuration's issues, when that is what was wrong.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub issues: Option<I>,
}

/// The answer of a `PUT /api/config` the server took: the configuration now in force, and
/// whether the change was written back to the configuration file (`server.persist_config`).
#[derive(Serialize, JsonSchema)]
#[schemars(title = "config saved", extend("additionalProperties" = false))]
pub struct ConfigSaved<'a, C: Serialize> {
    /// The configuration in force.
    pub config: &'a C,
    /// True when every value the change changed is in the `--config` file, so a restart
    /// keeps it; false when it lasts only until the server stops.
    pub persisted: bool,
    /// What happened to the file, for a person: where it was written, or why not.
    pub note: String,
}

/// What every feasibility answer carries.
#[derive(Clone, Copy, Serialize, JsonSchema)]
pub struct FeasibilityLimits {
    /// `controller.max_curvature` [1/m].
    pub max_curvature: f64,
    /// The strain used when a command gives none [-].
    pub default_eps: f64,
    /// The tension floor of the region \[N\].
    pub min_tension: f64,
}

/// `GET /api/feasibility` of a planar design: per sampled kappa [1/m], the strain range
/// that tensions within the floor can hold (eq. 33 generalised, Fig. 10); `eps_max` null =
/// unbounded, both null = not producible.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "planar feasibility", extend("additionalProperties" = false))]
pub struct PlanarFeasibility {
    /// Always false.
    #[schemars(extend("const" = false))]
    pub spatial: bool,
    /// Sampled curvatures [1/m], from -max to +max.
    pub kappa: Vec<f64>,
    /// Whether each is producible.
    pub producible: Vec<bool>,
    /// Least strain [-] (null where not producible).
    pub eps_min: Vec<Option<f64>>,
    /// Largest strain [-] (null = unbounded or not producible).
    pub eps_max: Vec<Option<f64>>,
    /// The limits of the region.
    #[serde(flatten)]
    pub limits: FeasibilityLimits,
}

/// One direction of a spatial design's feasible region.
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct FeasibilityDirection {
    /// Direction of the curvature vector from the x axis \[deg\].
    pub angle_deg: f64,
    /// Unit curvature direction `[cos, sin]`.
    pub direction: [f64; 2],
    /// Whether each sampled magnitude is producible.
    pub producible: Vec<bool>,
    /// Least strain [-] per magnitude.
    pub eps_min: Vec<Option<f64>>,
    /// Largest strain [-] per magnitude (null = unbounded).
    pub eps_max: Vec<Option<f64>>,
}

/// `GET /api/feasibility` of a spatial design: sampled directions, each over the same
/// curvature magnitudes.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "spatial feasibility", extend("additionalProperties" = false))]
pub struct SpatialFeasibility {
    /// Always true.
    #[schemars(extend("const" = true))]
    pub spatial: bool,
    /// Sampled curvature magnitudes [1/m], from 0 to max.
    pub kappa: Vec<f64>,
    /// The directions.
    pub directions: Vec<FeasibilityDirection>,
    /// The limits of the region.
    #[serde(flatten)]
    pub limits: FeasibilityLimits,
}

/// One section's feasible region: planar or spatial, as the design is.
#[derive(Serialize, JsonSchema)]
#[serde(untagged)]
pub enum SectionFeasibility {
    /// A planar design's.
    Planar(PlanarFeasibility),
    /// A spatial design's.
    Spatial(SpatialFeasibility),
}

/// `GET /api/feasibility` of a design of several sections: each section's own region,
/// base first.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "sections feasibility", extend("additionalProperties" = false))]
pub struct SectionsFeasibility {
    /// The design is spatial.
    pub spatial: bool,
    /// Each section's region, base first.
    pub sections: Vec<SectionFeasibility>,
}

/// The body of `GET /api/feasibility`: one section's region, or every section's.
#[derive(Serialize, JsonSchema)]
#[serde(untagged)]
#[schemars(title = "feasibility")]
pub enum Feasibility {
    /// A design of one section.
    One(SectionFeasibility),
    /// A design of several.
    Sections(SectionsFeasibility),
}

/// `GET /api/workspace`: sampled reachable tip positions for plotting.
#[derive(Clone, Serialize, JsonSchema)]
#[schemars(title = "workspace", extend("additionalProperties" = false))]
pub struct Workspace {
    /// Tip positions `[x, y, z]` \[m\] in the base frame (z along the straight manipulator).
    pub points: Vec<[f64; 3]>,
    /// The design is spatial (else every point has y = 0).
    pub spatial: bool,
    /// Sections of the design.
    pub sections: usize,
}

/// `GET /api/drives`: each drive's identity, NMT state and bring-up, tendon order.
#[derive(Clone, Serialize, JsonSchema)]
#[schemars(title = "drives", extend("additionalProperties" = false))]
pub struct Drives {
    /// One entry per tendon's drive.
    pub drives: Vec<DriveJson>,
}

/// One drive of `GET /api/drives`.
#[derive(Clone, Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct DriveJson {
    /// The tendon it pulls.
    pub tendon: String,
    /// CANopen node id.
    pub node: u8,
    /// The NMT state of its latest heartbeat: `boot_up`, `pre_operational`,
    /// `operational`, `stopped`, or null before one came.
    pub nmt_state: Option<&'static str>,
    /// The bring-up by SDO: `idle`, `working`, `done` or `failed`.
    pub bring_up: &'static str,
    /// The step under way or last done (0: NMT reset and boot-up).
    pub step: u16,
    /// Why the drive was refused (null unless `bring_up` is `failed`).
    pub error: Option<String>,
    /// What the drive reported of itself (null until its bring-up read it).
    pub identity: Option<DriveIdentity>,
    /// The homing offset in force \[counts\].
    pub homing_offset: i32,
    /// The position actual read at bring-up \[counts\].
    pub position_at_bring_up: i32,
}

/// A drive's identity: 0x1000, 0x1018:1-4, 0x1008.
#[derive(Clone, Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct DriveIdentity {
    /// 0x1000 device type (low 16 bits 0x0192: CiA 402).
    pub device_type: u32,
    /// 0x1018:1 vendor id.
    pub vendor_id: u32,
    /// 0x1018:2 product code.
    pub product_code: u32,
    /// 0x1018:3 revision number.
    pub revision: u32,
    /// 0x1018:4 serial number.
    pub serial: u32,
    /// 0x1008 manufacturer device name.
    pub name: String,
}

/// Percentiles of a timing \[us\].
#[derive(Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile (jitter only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p999: Option<f64>,
    /// Largest.
    pub max: f64,
}

/// The `bench loop` report: the controller on the virtual rig.
#[derive(Serialize)]
pub struct LoopReport {
    /// Control rate \[Hz\].
    pub rate_hz: u32,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that missed their deadline.
    pub overruns: u64,
    /// Wake-up jitter \[us\].
    pub jitter_us: Percentiles,
    /// Compute time per cycle \[us\].
    pub compute_us: Percentiles,
    /// `spin` or `sleep`.
    pub mode: &'static str,
    /// The thread ran under SCHED_FIFO.
    pub sched_fifo: bool,
    /// Memory was locked (mlockall).
    pub mlockall: bool,
    /// CAN frames sent.
    pub frames_sent: u64,
    /// CAN frames received.
    pub frames_received: u64,
    /// Faults raised during the run.
    pub faults: u64,
    /// With `--record`: what the recording cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingCost>,
    /// The whole process's CPU time over the run's wall time [% of one core].
    pub process_cpu_percent: f64,
    /// With `--ros2`: what the ROS 2 node cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Cost>,
}

/// What the ROS 2 node cost a `bench loop` run.
#[derive(Debug, Clone, Serialize)]
pub struct Ros2Cost {
    /// Its publishing rate \[Hz\].
    pub rate_hz: u32,
    /// The node's threads' CPU time (`ros2-node`, which builds and publishes, and
    /// `ros2-spin`) over the run's wall time [% of one core].
    pub node_cpu_percent: f64,
    /// RustDDS's own threads' (the participant's event loop, which sends and resends, and
    /// discovery) [% of one core].
    pub dds_cpu_percent: f64,
    /// Messages not sent because a reliable reader's window was full.
    pub dropped: u64,
}

/// What a recording cost a `bench loop` run.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingCost {
    /// Messages written.
    pub messages: u64,
    /// Records the controller could not hand over.
    pub dropped: u64,
    /// File size \[bytes\].
    pub bytes: u64,
    /// File size per minute of recording \[MB\].
    pub mb_per_minute: f64,
    /// The writer thread's CPU time over the run's wall time [% of one core].
    pub writer_cpu_percent: f64,
}
