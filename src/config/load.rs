//! Reading a configuration: TOML text or a file (a parse error names its line and column),
//! a whole JSON document as `PUT /api/config` takes it (every key `GET /api/config` returns
//! must be present; each missing one is an issue at its path), and a recording's JSON as a
//! file is read. Every loader ends in [`Config::validate`].

use super::error::{ConfigError, ConfigIssue, issue};
use super::schema::Config;

/// The compiled-in default configuration: the paper's Fig. 11 design on three drives at 1 kHz.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// The `[controller]` keys a JSON document may leave out (the feedback loop's: off).
const OPTIONAL_IN_JSON: &[&str] = &[
    "feedback",
    "feedback_gain",
    "feedback_limit",
    "sensor_timeout_ms",
    "sensor_max_rate",
    "sensor_max_error",
    "sensor_filter_ms",
    "feedback_deadband",
    "motion_scale",
    "max_tip_step",
    "ik_budget_us",
];

impl Config {
    /// The compiled-in default (`config/default.toml`).
    pub fn default_config() -> Config {
        Config::from_toml_str(DEFAULT_TOML).expect("config/default.toml is valid")
    }

    /// Parse and validate a TOML document.
    pub fn from_toml_str(s: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(s)
            .map_err(|e| ConfigError::Parse(issue("", at_line(s, e.span(), e.message()))))?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let msg = at_line(s, e.inner().span(), e.inner().message());
            ConfigError::Parse(issue(missing_path(if path == "." { "" } else { &path }, e.inner().message()), msg))
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parse and validate a whole JSON document with the TOML's keys and nesting: every key
    /// that [`Config`] serialises (what `GET /api/config` returns) must be present, so
    /// nothing is filled in from a default; each missing key is an issue at its path.
    pub fn from_json_str(s: &str) -> Result<Config, ConfigError> {
        if let Ok(doc) = serde_json::from_str::<serde_json::Value>(s) {
            let mut whole = serde_json::to_value(Config::default_config()).expect("a configuration serialises");
            if doc.pointer("/manipulator/sections").is_some() {
                sections_form(&mut whole);
            }
            if doc.pointer("/can/interfaces").is_some() {
                if let Some(can) = whole.get_mut("can").and_then(|c| c.as_object_mut()) {
                    can.remove("interface");
                    can.insert("interfaces".into(), serde_json::json!(["vcan0"]));
                }
            }
            // The plant's and the sensor loop's keys may be left out (their defaults: off).
            whole.as_object_mut().map(|o| o.remove("simulation"));
            if let Some(c) = whole.get_mut("controller").and_then(|c| c.as_object_mut()) {
                for k in OPTIONAL_IN_JSON {
                    c.remove(*k);
                }
            }
            let mut out = Vec::new();
            missing_keys(&whole, &doc, "", &mut out);
            if !out.is_empty() {
                return Err(ConfigError::Invalid(out));
            }
        }
        Self::from_recorded_json(s)
    }

    /// Parse and validate a JSON document as a file is read: the keys a TOML file may leave
    /// out take their documented defaults. A recording's `/config` is read so, so that a
    /// recording made before a key existed (`server.recordings_dir`) still replays.
    pub fn from_recorded_json(s: &str) -> Result<Config, ConfigError> {
        let mut de = serde_json::Deserializer::from_str(s);
        let cfg: Config = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let msg = e.inner().to_string();
            ConfigError::Parse(issue(missing_path(if path == "." { "" } else { &path }, &msg), msg))
        })?;
        de.end().map_err(|e| ConfigError::Parse(issue("", e.to_string())))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read, parse and validate a TOML file.
    pub fn load(path: &std::path::Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Io(format!("cannot read {}: {e}", path.display())))?;
        Self::from_toml_str(&text)
    }
}

/// Turn the complete one-section document `whole` into the several-section form's: its
/// four `[manipulator]` scalars become the keys every `[[manipulator.sections]]` entry needs.
fn sections_form(whole: &mut serde_json::Value) {
    let Some(m) = whole.get_mut("manipulator").and_then(|m| m.as_object_mut()) else { return };
    let mut section = serde_json::Map::new();
    for k in ["bending_stiffness", "axial_stiffness", "bending_length", "axial_length"] {
        if let Some(v) = m.remove(k) {
            section.insert(k.to_string(), v);
        }
    }
    m.insert("sections".into(), serde_json::Value::Array(vec![serde_json::Value::Object(section)]));
}

/// Push an issue for each key of `whole` (a complete document) that `doc` lacks, by its key
/// path; a missing table is one issue. Array elements (the tendons) are checked against the
/// first element of `whole`'s array. Shapes that differ are left to the typed parser.
fn missing_keys(whole: &serde_json::Value, doc: &serde_json::Value, path: &str, out: &mut Vec<ConfigIssue>) {
    use serde_json::Value;
    match (whole, doc) {
        (Value::Object(w), Value::Object(d)) => {
            for (k, wv) in w {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                match d.get(k) {
                    Some(dv) => missing_keys(wv, dv, &p, out),
                    None => out.push(issue(
                        p,
                        if wv.is_object() {
                            "missing table: PUT takes the whole document, every key GET /api/config returns"
                        } else {
                            "missing key: PUT takes the whole document, every key GET /api/config returns"
                        },
                    )),
                }
            }
        }
        (Value::Array(w), Value::Array(d)) => {
            if let Some(w0) = w.first().filter(|v| v.is_object()) {
                for (i, dv) in d.iter().enumerate() {
                    missing_keys(w0, dv, &format!("{path}[{i}]"), out);
                }
            }
        }
        _ => {}
    }
}

/// The key path of a parse error: `path`, extended by the key when `message` is serde's
/// "missing field `key`" (reported at the table that lacks it).
fn missing_path(path: &str, message: &str) -> String {
    let key = message.split_once("missing field `").and_then(|(_, r)| r.split_once('`')).map(|(k, _)| k);
    match key {
        Some(k) if path.is_empty() => k.to_string(),
        Some(k) => format!("{path}.{k}"),
        None => path.to_string(),
    }
}

/// `message` prefixed with the 1-based line and column of `span` in `text`
/// (`line 3, column 7: ...`), when known.
fn at_line(text: &str, span: Option<std::ops::Range<usize>>, message: &str) -> String {
    match span {
        Some(r) => {
            let before = &text.as_bytes()[..r.start.min(text.len())];
            let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
            let line_start = before.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            let column = 1 + String::from_utf8_lossy(&before[line_start..]).chars().count();
            format!("line {line}, column {column}: {message}")
        }
        None => message.to_string(),
    }
}
