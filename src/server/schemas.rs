//! The JSON Schemas of the server's interface, generated from the types it serialises and
//! the types that describe what it parses ([`crate::wire::schema`]): one file per WebSocket
//! message type, named by its `type` (`hello.json`, `auth.json` for both directions,
//! `command.json`, `telemetry.json`, ...), and one per REST body under `rest/`. They are
//! committed under `docs/schema/` with the OpenAPI document (`openapi.json`);
//! `tests/server/schemas.rs` regenerates them and fails on any difference, and the test
//! suite checks every message its servers send against them.

use crate::config::ConfigIssue;
use crate::record::RecordingStatus;
use crate::wire::schema::{
    AuthRequest, ClutchMessage, CommandMessage, DropSensorMessage, HandoverRequest, RecordingRequest, ResetMessage,
    SensorMessage, SolveRequest, StopMessage,
};
use crate::wire::{
    AuthReply, ConfigKeys, ConfigSaved, Drives, ErrorBody, ErrorMsg, FaultJson, Feasibility, HandoverReply, Hello,
    LeaseLost, SolveOutput, Stopped, TelemetryJson, Workspace,
};
use schemars::generate::SchemaSettings;
use schemars::{JsonSchema, Schema, SchemaGenerator};
use serde_json::{Map, Value, json};
use std::borrow::Cow;

/// The telemetry message as the server sends it.
type Telemetry = TelemetryJson<'static, Vec<FaultJson<'static>>>;
/// A REST error body.
type RestError = ErrorBody<'static, Vec<ConfigIssue>>;
/// `PUT /api/config`'s answer.
type Saved = ConfigSaved<'static, ConfigDocument>;

/// The configuration document's schema, from the table of keys
/// ([`crate::config::reference::json_schema`]).
#[derive(serde::Serialize)]
pub struct ConfigDocument;

impl JsonSchema for ConfigDocument {
    fn schema_name() -> Cow<'static, str> {
        "Configuration".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let mut v = crate::config::reference::json_schema();
        v.as_object_mut().expect("an object").remove("$schema");
        Schema::try_from(v).expect("the configuration's schema is an object")
    }
}

/// A schema of the catalog: its file under `docs/schema/` and how to make it.
struct Entry {
    file: &'static str,
    make: fn(&mut SchemaGenerator) -> Schema,
}

/// Every schema: the WebSocket's messages (both ways), then the REST bodies.
const CATALOG: &[Entry] = &[
    Entry { file: "hello.json", make: |g| g.subschema_for::<Hello<'static>>() },
    Entry { file: "auth.json", make: auth },
    Entry { file: "command.json", make: |g| g.subschema_for::<CommandMessage>() },
    Entry { file: "stop.json", make: |g| g.subschema_for::<StopMessage>() },
    Entry { file: "reset.json", make: |g| g.subschema_for::<ResetMessage>() },
    Entry { file: "clutch.json", make: |g| g.subschema_for::<ClutchMessage>() },
    Entry { file: "drop_sensor.json", make: |g| g.subschema_for::<DropSensorMessage>() },
    Entry { file: "handover.json", make: handover },
    Entry { file: "sensor.json", make: |g| g.subschema_for::<SensorMessage>() },
    Entry { file: "telemetry.json", make: |g| g.subschema_for::<Telemetry>() },
    Entry { file: "error.json", make: |g| g.subschema_for::<ErrorMsg<'static>>() },
    Entry { file: "lease_lost.json", make: |g| g.subschema_for::<LeaseLost>() },
    Entry { file: "stopped.json", make: |g| g.subschema_for::<Stopped>() },
    Entry { file: "rest/config.json", make: |g| g.subschema_for::<ConfigDocument>() },
    Entry { file: "rest/config-saved.json", make: |g| g.subschema_for::<Saved>() },
    Entry { file: "rest/config-keys.json", make: |g| g.subschema_for::<ConfigKeys>() },
    Entry { file: "rest/error.json", make: |g| g.subschema_for::<RestError>() },
    Entry { file: "rest/solve-request.json", make: |g| g.subschema_for::<SolveRequest>() },
    Entry { file: "rest/solve.json", make: |g| g.subschema_for::<SolveOutput<'static>>() },
    Entry { file: "rest/feasibility.json", make: |g| g.subschema_for::<Feasibility>() },
    Entry { file: "rest/workspace.json", make: |g| g.subschema_for::<Workspace>() },
    Entry { file: "rest/drives.json", make: |g| g.subschema_for::<Drives>() },
    Entry { file: "rest/recording.json", make: |g| g.subschema_for::<RecordingStatus>() },
    Entry { file: "rest/recording-request.json", make: |g| g.subschema_for::<RecordingRequest>() },
];

/// `auth` goes both ways: the request a client sends, the reply it gets.
fn auth(g: &mut SchemaGenerator) -> Schema {
    let request = g.subschema_for::<AuthRequest>();
    let reply = g.subschema_for::<AuthReply>();
    schemars::json_schema!({
        "title": "auth",
        "description": "client -> server: the request (a token); server -> client: the reply (ok, role).",
        "oneOf": [request, reply],
    })
}

/// `handover` goes both ways too: the operator's request, the server's reply.
fn handover(g: &mut SchemaGenerator) -> Schema {
    let request = g.subschema_for::<HandoverRequest>();
    let reply = g.subschema_for::<HandoverReply>();
    schemars::json_schema!({
        "title": "handover",
        "description": "client -> server: the operator passes the lease to ROS 2; server -> client: the reply.",
        "oneOf": [request, reply],
    })
}

/// Every schema file of `docs/schema/` (its path there, its text) but `openapi.json`: each
/// a draft 2020-12 document of its own, the types it uses under `$defs`.
pub fn files() -> Vec<(&'static str, String)> {
    CATALOG
        .iter()
        .map(|e| {
            let mut g = SchemaSettings::draft2020_12().into_generator();
            let top = (e.make)(&mut g);
            // The type itself is a reference into the definitions: the document is its
            // definition, with the others beside it.
            let mut defs = g.take_definitions(true);
            let mut doc = match top.as_object().and_then(|o| o.get("$ref")).and_then(Value::as_str) {
                Some(r) => {
                    let name = r.rsplit('/').next().expect("a reference names its type").to_string();
                    defs.remove(&name).expect("the referenced type is defined")
                }
                None => top.to_value(),
            };
            let obj = doc.as_object_mut().expect("a schema object");
            let mut out = Map::new();
            out.insert("$schema".into(), json!("https://json-schema.org/draft/2020-12/schema"));
            out.insert("$id".into(), json!(format!("https://tendon-teleop.invalid/schema/{}", e.file)));
            out.append(obj);
            if !defs.is_empty() {
                out.insert("$defs".into(), Value::Object(defs));
            }
            let mut v = Value::Object(out);
            unescape(&mut v);
            (e.file, serde_json::to_string_pretty(&v).expect("a schema serialises") + "\n")
        })
        .collect()
}

/// How to make a body's schema.
type Body = fn(&mut SchemaGenerator) -> Schema;
/// One operation's bodies: path, method, request body, [(status, response body)].
type Operation = (&'static str, &'static str, Option<Body>, &'static [(&'static str, Body)]);
/// The request and response bodies of each REST path, for the OpenAPI document.
const REST: &[Operation] = &[
    ("/api/config", "get", None, &[("200", |g| g.subschema_for::<ConfigDocument>())]),
    ("/api/config", "put", Some(|g| g.subschema_for::<ConfigDocument>()), &[("200", |g| g.subschema_for::<Saved>())]),
    ("/api/config/keys", "get", None, &[("200", |g| g.subschema_for::<ConfigKeys>())]),
    ("/api/state", "get", None, &[("200", |g| g.subschema_for::<Telemetry>())]),
    (
        "/api/solve",
        "post",
        Some(|g| g.subschema_for::<SolveRequest>()),
        &[("200", |g| g.subschema_for::<SolveOutput<'static>>())],
    ),
    ("/api/feasibility", "get", None, &[("200", |g| g.subschema_for::<Feasibility>())]),
    ("/api/workspace", "get", None, &[("200", |g| g.subschema_for::<Workspace>())]),
    ("/api/drives", "get", None, &[("200", |g| g.subschema_for::<Drives>())]),
    ("/api/recording", "get", None, &[("200", |g| g.subschema_for::<RecordingStatus>())]),
    (
        "/api/openapi.json",
        "get",
        None,
        &[("200", |_| schemars::json_schema!({"type": "object", "required": ["openapi", "info", "paths"]}))],
    ),
    (
        "/api/recording",
        "post",
        Some(|g| g.subschema_for::<RecordingRequest>()),
        &[
            ("200", |g| g.subschema_for::<RecordingStatus>()),
            ("202", |g| g.subschema_for::<RecordingStatus>()),
            ("500", |g| g.subschema_for::<RecordingStatus>()),
        ],
    ),
];

/// Give the OpenAPI document (`doc`, as JSON) its bodies: every JSON request and response
/// a schema under `components/schemas`, every error response the REST error body.
pub fn add_bodies(doc: &mut Value) {
    let mut g =
        SchemaSettings::draft2020_12().with(|s| s.definitions_path = "/components/schemas".into()).into_generator();
    let error = g.subschema_for::<RestError>().to_value();
    for (path, method, request, responses) in REST {
        let op = &mut doc["paths"][*path][*method];
        assert!(op.is_object(), "the OpenAPI document has no {method} {path}");
        if let Some(r) = request {
            op["requestBody"]["content"]["application/json"]["schema"] = r(&mut g).to_value();
        }
        for (status, body) in *responses {
            op["responses"][*status]["content"]["application/json"]["schema"] = body(&mut g).to_value();
        }
    }
    for (_, item) in doc["paths"].as_object_mut().expect("paths").iter_mut() {
        for (_, op) in item.as_object_mut().expect("a path item").iter_mut() {
            let Some(responses) = op.get_mut("responses").and_then(Value::as_object_mut) else { continue };
            for (status, r) in responses.iter_mut() {
                let is_error = status.starts_with('4') || status.starts_with('5');
                if is_error && r["content"]["application/json"]["schema"].is_null() {
                    r["content"]["application/json"]["schema"] = error.clone();
                }
            }
        }
    }
    let mut all = doc["components"]["schemas"].as_object_mut().map(std::mem::take).unwrap_or_default();
    all.extend(g.take_definitions(true));
    doc["components"]["schemas"] = Value::Object(all);
    unescape(doc);
}

/// Doc comments escape brackets for rustdoc (`\[N\]`); a schema's reader wants `[N]`.
fn unescape(v: &mut Value) {
    match v {
        Value::String(s) if s.contains("\\[") || s.contains("\\]") => *s = s.replace("\\[", "[").replace("\\]", "]"),
        Value::Array(a) => a.iter_mut().for_each(unescape),
        Value::Object(o) => o.values_mut().for_each(unescape),
        _ => {}
    }
}
