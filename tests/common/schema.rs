//! Every message a test's server sends, checked against `docs/schema/`: a WebSocket
//! message against the schema its `type` names ([`check_ws`], called by
//! [`super::next_event`] on everything the suite reads), a REST body against the OpenAPI
//! document's schema of its path, method and status, or the REST error body for a status
//! the document does not list ([`check_rest`], called by the server fixture's `http`).

use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Where the schemas are.
pub const SCHEMA_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/schema");

type Cache = Mutex<HashMap<String, Option<Arc<jsonschema::Validator>>>>;

fn cache() -> &'static Cache {
    static C: OnceLock<Cache> = OnceLock::new();
    C.get_or_init(Default::default)
}

fn load(file: &str) -> Option<Value> {
    let text = std::fs::read_to_string(format!("{SCHEMA_DIR}/{file}")).ok()?;
    Some(serde_json::from_str(&text).unwrap_or_else(|e| panic!("docs/schema/{file}: {e}")))
}

/// The validator of `key`, made once by `make` (None: there is no schema).
fn validator(key: &str, make: impl FnOnce() -> Option<Value>) -> Option<Arc<jsonschema::Validator>> {
    if let Some(v) = cache().lock().unwrap().get(key) {
        return v.clone();
    }
    let v = make().map(|s| Arc::new(jsonschema::validator_for(&s).unwrap_or_else(|e| panic!("{key}: {e}"))));
    cache().lock().unwrap().insert(key.to_string(), v.clone());
    v
}

fn errors(v: &jsonschema::Validator, value: &Value) -> Vec<String> {
    v.iter_errors(value).map(|e| format!("{} at {}", e, e.instance_path())).collect()
}

/// Why `value` does not validate against `docs/schema/{file}` (empty: it does).
pub fn body_errors(file: &str, value: &Value) -> Vec<String> {
    let v = validator(file, || load(file)).unwrap_or_else(|| panic!("no docs/schema/{file}"));
    errors(&v, value)
}

/// Why the WebSocket message `m` does not validate against the schema of its `type`.
pub fn ws_errors(m: &Value) -> Vec<String> {
    let Some(t) = m["type"].as_str().filter(|t| t.chars().all(|c| c.is_ascii_lowercase() || c == '_')) else {
        return vec![format!("no string \"type\": {m}")];
    };
    let file = format!("{t}.json");
    match validator(&file, || load(&file)) {
        Some(v) => errors(&v, m),
        None => vec![format!("no schema docs/schema/{file} for the message type {t:?}")],
    }
}

/// Panic unless the server's WebSocket message `m` validates against its schema.
pub fn check_ws(m: &Value) {
    let e = ws_errors(m);
    assert!(e.is_empty(), "the server sent a message its schema refuses: {e:?}\n{m}");
}

fn openapi() -> &'static Value {
    static D: OnceLock<Value> = OnceLock::new();
    D.get_or_init(|| load("openapi.json").expect("docs/schema/openapi.json"))
}

/// Panic unless a JSON response (`content_type`) to `method path` with `status` validates:
/// against the OpenAPI document's schema for it, or, for an error status the document
/// does not list, against the REST error body.
pub fn check_rest(method: &str, path: &str, status: u16, content_type: Option<&str>, body: &str) {
    if !content_type.is_some_and(|c| c.starts_with("application/json")) {
        return;
    }
    let path = path.split('?').next().unwrap_or(path);
    let Ok(value) = serde_json::from_str::<Value>(body) else {
        panic!("{method} {path} answered {status} with a JSON content type and a body that is not JSON: {body}");
    };
    let doc = openapi();
    let op = &doc["paths"][path][method.to_ascii_lowercase()];
    let schema = &op["responses"][status.to_string()]["content"]["application/json"]["schema"];
    let key = format!("{method} {path} {status}");
    let v = if schema.is_object() {
        validator(&key, || {
            let mut s = schema.clone();
            s["components"] = doc["components"].clone();
            s["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
            Some(s)
        })
    } else if status >= 400 {
        validator("rest/error.json", || load("rest/error.json"))
    } else if op.is_object() {
        panic!("{method} {path} answered {status} with JSON, and the OpenAPI document has no body for it: {body}");
    } else {
        None
    };
    if let Some(v) = v {
        let e = errors(&v, &value);
        assert!(e.is_empty(), "{method} {path} answered {status} with a body its schema refuses: {e:?}\n{body}");
    }
}
