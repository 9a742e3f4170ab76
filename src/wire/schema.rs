//! The JSON Schemas of what clients send: the WebSocket messages a console, a script or a
//! shape sensor sends (`auth`, `command`, `stop`, `reset`, `clutch`, `drop_sensor`,
//! `sensor`) and the bodies of `POST /api/solve` and `POST /api/recording`.
//!
//! The parsers ([`super::parse_any_command`], [`super::parse_sensor`]) and the server's session read these messages field by
//! field (so an error names the field); the types here describe, for a schema, exactly what
//! those parsers accept, with the same bounds ([`super::MAX_KAPPA`], [`EPS_RANGE`],
//! [`MAX_DISPLACEMENT`], [`MAX_TIP`]). What the server sends is described by the types it
//! serialises ([`super::TelemetryJson`], [`super::Hello`], ...). The server's catalog
//! (`server::schemas`) writes all of them to `docs/schema/`.

use super::{EPS_RANGE, MAX_DISPLACEMENT, MAX_TIP, kappa_schema as kappa};
use crate::model::{N_MAX, S_MAX};
use schemars::{JsonSchema, Schema, SchemaGenerator, json_schema};

/// An optional field that may be left out but is not null (the parsers refuse a null).
fn not_null(s: &mut Schema) {
    if let Some(serde_json::Value::Array(types)) = s.get_mut("type") {
        types.retain(|t| t != "null");
        if types.len() == 1 {
            let t = types.remove(0);
            s.insert("type".into(), t);
        }
    }
}

/// A tip position or step \[m\]: three coordinates, each within [`MAX_TIP`].
fn tip(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "type": "array",
        "items": {"type": "number", "minimum": -MAX_TIP, "maximum": MAX_TIP},
        "minItems": 3,
        "maxItems": 3,
    })
}

/// One displacement per tendon \[m\], each within [`MAX_DISPLACEMENT`].
fn displacements(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "type": "array",
        "items": {"type": "number", "minimum": -MAX_DISPLACEMENT, "maximum": MAX_DISPLACEMENT},
        "minItems": 2,
        "maxItems": N_MAX,
    })
}

/// `{"type": "auth", "token": ..., "take_over": false}`: ask for the operator lease (or,
/// with `"role": "sensor"` and the sensor token, open a shape sensor session).
#[derive(JsonSchema)]
#[schemars(title = "auth request", extend("additionalProperties" = false))]
pub struct AuthRequest {
    /// Always `"auth"`.
    #[schemars(rename = "type", extend("const" = "auth"))]
    pub kind: String,
    /// The operator token (or the sensor token).
    pub token: String,
    /// Take the lease from the operator who holds it (never with `"role": "sensor"`).
    pub take_over: Option<bool>,
    /// `"operator"` (left out: the same) or `"sensor"`.
    #[schemars(extend("enum" = ["operator", "sensor"]), transform = not_null)]
    pub role: Option<String>,
}

/// One section of a curvature command.
#[derive(JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SectionTarget {
    /// Curvature [1/m]: a number (planar) or `[kappa_x, kappa_y]` (spatial).
    #[schemars(schema_with = "kappa")]
    pub kappa: serde_json::Value,
    /// Axial strain [-], compression positive; left out or null = the configured default.
    #[schemars(range(min = EPS_RANGE.0), extend("exclusiveMaximum" = EPS_RANGE.1))]
    pub eps: Option<f64>,
}

/// A curvature command for a design of one section.
#[derive(JsonSchema)]
#[schemars(title = "curvature command", extend("additionalProperties" = false))]
pub struct CurvatureCommand {
    /// Always `"command"`.
    #[schemars(rename = "type", extend("const" = "command"))]
    pub kind: String,
    /// Curvature [1/m]: a number (planar) or `[kappa_x, kappa_y]` (spatial).
    #[schemars(schema_with = "kappa")]
    pub kappa: serde_json::Value,
    /// Axial strain [-], compression positive; left out or null = the configured default.
    #[schemars(range(min = EPS_RANGE.0), extend("exclusiveMaximum" = EPS_RANGE.1))]
    pub eps: Option<f64>,
    /// The operator's sequence number (named in telemetry's `command_error`).
    #[schemars(transform = not_null)]
    pub seq: Option<u64>,
}

/// A curvature command for every section, base first.
#[derive(JsonSchema)]
#[schemars(title = "sections command", extend("additionalProperties" = false))]
pub struct SectionsCommand {
    /// Always `"command"`.
    #[schemars(rename = "type", extend("const" = "command"))]
    pub kind: String,
    /// One entry per section of the design, base first.
    #[schemars(length(min = 1, max = S_MAX))]
    pub sections: Vec<SectionTarget>,
    /// The operator's sequence number.
    #[schemars(transform = not_null)]
    pub seq: Option<u64>,
}

/// A tendon-space command (calibration, homing): each tendon's displacement target \[m\],
/// positive = pulled in.
#[derive(JsonSchema)]
#[schemars(title = "displacements command", extend("additionalProperties" = false))]
pub struct DisplacementsCommand {
    /// Always `"command"`.
    #[schemars(rename = "type", extend("const" = "command"))]
    pub kind: String,
    /// One displacement per tendon of the design \[m\].
    #[schemars(schema_with = "displacements")]
    pub displacements: Vec<f64>,
    /// The operator's sequence number.
    #[schemars(transform = not_null)]
    pub seq: Option<u64>,
}

/// A task-space command: where the tip should be \[m\], base frame (z along the straight
/// manipulator).
#[derive(JsonSchema)]
#[schemars(title = "tip command", extend("additionalProperties" = false))]
pub struct TipCommand {
    /// Always `"command"`.
    #[schemars(rename = "type", extend("const" = "command"))]
    pub kind: String,
    /// The tip's target `[x, y, z]` \[m\].
    #[schemars(schema_with = "tip")]
    pub tip: [f64; 3],
    /// The operator's sequence number.
    #[schemars(transform = not_null)]
    pub seq: Option<u64>,
}

/// A task-space step: move the tip's target by this much \[m\] (clipped to
/// `controller.max_tip_step`; nothing while the clutch is out).
#[derive(JsonSchema)]
#[schemars(title = "tip delta command", extend("additionalProperties" = false))]
pub struct TipDeltaCommand {
    /// Always `"command"`.
    #[schemars(rename = "type", extend("const" = "command"))]
    pub kind: String,
    /// The step `[dx, dy, dz]` \[m\].
    #[schemars(schema_with = "tip")]
    pub tip_delta: [f64; 3],
    /// The operator's sequence number.
    #[schemars(transform = not_null)]
    pub seq: Option<u64>,
}

/// `{"type": "command", ...}`: the operator's command, one of five shapes.
#[derive(JsonSchema)]
#[schemars(title = "command", untagged)]
pub enum CommandMessage {
    /// Curvature and strain of the one section.
    Curvature(CurvatureCommand),
    /// Curvature and strain of every section.
    Sections(SectionsCommand),
    /// Tendon displacements.
    Displacements(DisplacementsCommand),
    /// A tip target.
    Tip(TipCommand),
    /// A tip step.
    TipDelta(TipDeltaCommand),
}

/// `{"type": "stop"}`: quick stop, hold. From the operator; or, with the operator token,
/// from any connection.
#[derive(JsonSchema)]
#[schemars(title = "stop", extend("additionalProperties" = false))]
pub struct StopMessage {
    /// Always `"stop"`.
    #[schemars(rename = "type", extend("const" = "stop"))]
    pub kind: String,
    /// The operator token, from a connection that does not hold the lease.
    #[schemars(transform = not_null)]
    pub token: Option<String>,
}

/// `{"type": "reset"}`: clear a fault (the operator only).
#[derive(JsonSchema)]
#[schemars(title = "reset", extend("additionalProperties" = false))]
pub struct ResetMessage {
    /// Always `"reset"`.
    #[schemars(rename = "type", extend("const" = "reset"))]
    pub kind: String,
}

/// `{"type": "clutch", "engaged": true|false}`: the operator's task-space clutch.
#[derive(JsonSchema)]
#[schemars(title = "clutch", extend("additionalProperties" = false))]
pub struct ClutchMessage {
    /// Always `"clutch"`.
    #[schemars(rename = "type", extend("const" = "clutch"))]
    pub kind: String,
    /// In (tip deltas move the target) or out (they move nothing).
    pub engaged: bool,
}

/// `{"type": "handover", "to": "ros2"}`: the operator passes the lease to the ROS 2
/// node's command topics (with `ros2.enabled` and `ros2.commands`); the controller holds.
#[derive(JsonSchema)]
#[schemars(title = "handover request", extend("additionalProperties" = false))]
pub struct HandoverRequest {
    /// Always `"handover"`.
    #[schemars(rename = "type", extend("const" = "handover"))]
    pub kind: String,
    /// Who takes the lease: always `"ros2"`.
    #[schemars(extend("const" = "ros2"))]
    pub to: String,
}

/// `{"type": "drop_sensor"}`: the operator closes the shape sensor's session.
#[derive(JsonSchema)]
#[schemars(title = "drop_sensor", extend("additionalProperties" = false))]
pub struct DropSensorMessage {
    /// Always `"drop_sensor"`.
    #[schemars(rename = "type", extend("const" = "drop_sensor"))]
    pub kind: String,
}

/// A sensor's q: one section as `{"kappa", "eps"}`, several as `{"sections": [...]}`.
#[derive(JsonSchema)]
#[schemars(untagged)]
pub enum SensedQ {
    /// One section.
    One(SensedSection),
    /// Several, base first.
    Sections(SensedSections),
}

/// One section as a sensor measured it.
#[derive(JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SensedSection {
    /// Curvature [1/m]: a number (planar) or `[kappa_x, kappa_y]` (spatial).
    #[schemars(schema_with = "kappa")]
    pub kappa: serde_json::Value,
    /// Axial strain [-].
    #[schemars(range(min = -1.0, max = 1.0))]
    pub eps: f64,
}

/// Every section as a sensor measured it.
#[derive(JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SensedSections {
    /// Base first.
    #[schemars(length(min = 1, max = S_MAX))]
    pub sections: Vec<SensedSection>,
}

/// `{"type": "sensor", "q": {...}, "t": ...}`: a shape sensor's sample (a sensor session
/// only).
#[derive(JsonSchema)]
#[schemars(title = "sensor", extend("additionalProperties" = false))]
pub struct SensorMessage {
    /// Always `"sensor"`.
    #[schemars(rename = "type", extend("const" = "sensor"))]
    pub kind: String,
    /// The measured configuration.
    pub q: SensedQ,
    /// The sensor's clock \[s\], increasing.
    #[schemars(range(min = 0.0))]
    pub t: f64,
}

/// `POST /api/solve`: one command object (a curvature command's fields, without `type`
/// and `seq`) and optionally the resolver to use.
#[derive(JsonSchema)]
#[schemars(title = "solve request", untagged)]
pub enum SolveRequest {
    /// Curvature and strain of the one section.
    Curvature(SolveCurvature),
    /// Curvature and strain of every section.
    Sections(SolveSections),
}

/// `POST /api/solve` for a design of one section.
#[derive(JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SolveCurvature {
    /// Curvature [1/m]: a number (planar) or `[kappa_x, kappa_y]` (spatial).
    #[schemars(schema_with = "kappa")]
    pub kappa: serde_json::Value,
    /// Axial strain [-], compression positive; left out or null = the configured default.
    #[schemars(range(min = EPS_RANGE.0), extend("exclusiveMaximum" = EPS_RANGE.1))]
    pub eps: Option<f64>,
    /// The resolver instead of the configured one.
    #[schemars(extend("enum" = resolvers_or_null()))]
    pub resolver: Option<String>,
}

/// `POST /api/solve` for every section, base first.
#[derive(JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SolveSections {
    /// One entry per section of the design, base first.
    #[schemars(length(min = 1, max = S_MAX))]
    pub sections: Vec<SectionTarget>,
    /// The resolver instead of the configured one.
    #[schemars(extend("enum" = resolvers_or_null()))]
    pub resolver: Option<String>,
}

/// The resolvers a solve may name, and null (the configured one).
fn resolvers_or_null() -> Vec<Option<&'static str>> {
    crate::config::ResolverKind::ALL.map(|r| Some(r.name())).into_iter().chain([None]).collect()
}

/// `POST /api/recording`: `{"action": "start", "path": "run.mcap"}` or `{"action": "stop"}`.
#[derive(JsonSchema)]
#[schemars(title = "recording request", extend("additionalProperties" = false))]
pub struct RecordingRequest {
    /// `"start"` or `"stop"`.
    #[schemars(extend("enum" = ["start", "stop"]))]
    pub action: String,
    /// A start's file name in `server.recordings_dir`, ending in `.mcap` (no `/`, no `..`).
    #[schemars(pattern(r"^[^/]+\.mcap$"), transform = not_null)]
    pub path: Option<String>,
}
