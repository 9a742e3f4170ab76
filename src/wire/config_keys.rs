//! `GET /api/config/keys` and `tendon-teleop config-keys --json`: the table of keys
//! ([`crate::config::keys`]) as JSON, one object per key in the order of the document, so
//! the dashboard takes each key's unit, range and default from the server.

use crate::config::keys::{self, Absent, KEYS, Key, Kind};
use schemars::JsonSchema;
use serde::Serialize;
use serde_json::{Value, json};

/// `{"keys": [...]}`: every key of the configuration.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "config keys", extend("additionalProperties" = false))]
pub struct ConfigKeys {
    /// One entry per key, in the order of the document.
    pub keys: Vec<KeyJson>,
}

impl ConfigKeys {
    /// The whole table.
    pub fn table() -> ConfigKeys {
        ConfigKeys { keys: KEYS.iter().map(KeyJson::from).collect() }
    }
}

/// One key: what `docs/src/config-keys.md` says of it, and its bounds as numbers. Every entry
/// has every field; one that does not apply to the key's kind is null.
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct KeyJson {
    /// Its path (`controller.max_tip_step`; `manipulator.tendons[].stiffness` for every
    /// tendon; `controller.feedback_limit[0]` for a component).
    pub path: &'static str,
    /// Its unit (`-`: none).
    pub unit: &'static str,
    /// `float`, `int`, `natural`, `sign`, `choice`, `bool`, `text`, `texts` or `tables`.
    pub kind: &'static str,
    /// The least value (`float`, `int`, `natural`).
    pub min: Option<Value>,
    /// The greatest value (`float`, `int`).
    pub max: Option<Value>,
    /// True when `max` itself is excluded.
    pub max_excluded: bool,
    /// A word the key takes besides a number (`"auto"`, `"none"`).
    pub word: Option<&'static str>,
    /// The values of a `choice` (words) or a `sign` (1, -1).
    pub choices: Option<Vec<Value>>,
    /// The longest text \[bytes\] (`text`, `texts`), when limited.
    pub max_bytes: Option<usize>,
    /// The fewest entries of a list (`texts`, `tables`).
    pub min_items: Option<usize>,
    /// The most entries of a list, when limited.
    pub max_items: Option<usize>,
    /// True when a file may not leave it out.
    pub required: bool,
    /// What it is when left out, when that is a fixed value.
    pub default: Option<Value>,
    /// The values it takes, for a person (`[1e-6, 0.1]`).
    pub values: String,
    /// What it is when left out, for a person (`required`, `5e-3`, `the [drive] value`).
    pub left_out: String,
    /// What it is, in one line.
    pub doc: &'static str,
    /// True when a running server takes a change of it at the next cycle; false when the
    /// change needs a restart (`PUT /api/config` refuses it with 409).
    pub live: bool,
}

impl From<&Key> for KeyJson {
    fn from(k: &Key) -> Self {
        let mut j = KeyJson {
            path: k.path,
            unit: k.unit,
            kind: "",
            min: None,
            max: None,
            max_excluded: false,
            word: None,
            choices: None,
            max_bytes: None,
            min_items: None,
            max_items: None,
            required: k.absent == Absent::Required,
            default: match k.absent {
                Absent::Default(v) => Some(match v {
                    keys::Value::Float(x) => json!(x),
                    keys::Value::Int(x) => json!(x),
                    keys::Value::Str(s) => json!(s),
                    keys::Value::Bool(b) => json!(b),
                }),
                Absent::Required | Absent::PerDesign(_) => None,
            },
            values: k.range_text(),
            left_out: k.default_text(),
            doc: k.doc,
            live: k.applies_live(),
        };
        match k.kind {
            Kind::Float { lo, hi, open, word } => {
                (j.kind, j.min, j.max, j.max_excluded, j.word) =
                    ("float", Some(json!(lo)), Some(json!(hi)), open, word);
            }
            Kind::Int { lo, hi } => (j.kind, j.min, j.max) = ("int", Some(json!(lo)), Some(json!(hi))),
            Kind::Natural => (j.kind, j.min) = ("natural", Some(json!(0))),
            Kind::Sign => (j.kind, j.choices) = ("sign", Some(vec![json!(1), json!(-1)])),
            Kind::Choice(words) => (j.kind, j.choices) = ("choice", Some(words.iter().map(|w| json!(w)).collect())),
            Kind::Bool => j.kind = "bool",
            Kind::Text { max_bytes } => (j.kind, j.max_bytes) = ("text", max_bytes),
            Kind::Texts { min, max, max_bytes } => {
                (j.kind, j.min_items, j.max_items, j.max_bytes) = ("texts", Some(min), max, max_bytes);
            }
            Kind::Tables { min, max } => (j.kind, j.min_items, j.max_items) = ("tables", Some(min), Some(max)),
        }
        j
    }
}
