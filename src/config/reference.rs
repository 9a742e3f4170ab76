//! The table of keys ([`super::keys`]) for a reader: each key's values and default as
//! text, the key a concrete path names, and the whole reference in Markdown (what
//! `tendon-teleop config-keys` prints and `docs/src/config-keys.md` holds).

use super::keys::{Absent, KEYS, Key, Kind, Value};

impl Key {
    /// The values it takes, as the reference writes them: `[1e-6, 0.1]`, `"off" or "integral"`.
    pub fn range_text(&self) -> String {
        let quoted = |w: &[&str]| w.iter().map(|w| format!("\"{w}\"")).collect::<Vec<_>>().join(", ");
        let bytes = |b: Option<usize>| b.map_or(String::new(), |b| format!(" of 1 to {b} bytes"));
        match self.kind {
            Kind::Float { lo, hi, open, word } => {
                let r = format!("[{}, {}{}", bound(lo), bound(hi), if open { ")" } else { "]" });
                match word {
                    Some(w) => format!("{r} or \"{w}\""),
                    None => r,
                }
            }
            Kind::Int { lo, hi } => format!("[{lo}, {hi}]"),
            Kind::Natural => "a whole number from 0".into(),
            Kind::Sign => "+1 or -1".into(),
            Kind::Choice(words) => quoted(words),
            Kind::Bool => "true or false".into(),
            Kind::Text { max_bytes } => format!("a text{}", bytes(max_bytes)),
            Kind::Texts { min, max, max_bytes } => match max {
                Some(max) => format!("{min} to {max} texts{}", bytes(max_bytes)),
                None => format!("{min} or more texts{}", bytes(max_bytes)),
            },
            Kind::Tables { min, max } => format!("{min} to {max} tables"),
        }
    }

    /// What it is when left out, as the reference writes it: `required`, `5e-3`, `"off"`.
    pub fn default_text(&self) -> String {
        match self.absent {
            Absent::Required => "required".into(),
            Absent::Default(v) => v.text(),
            Absent::PerDesign(what) => what.into(),
        }
    }
}

impl Value {
    /// The value as the reference writes it.
    pub fn text(&self) -> String {
        match *self {
            Value::Float(v) => bound(v),
            Value::Int(v) => v.to_string(),
            Value::Str(s) => format!("\"{s}\""),
            Value::Bool(b) => b.to_string(),
        }
    }
}

/// A number as the reference and the validation messages write it (`1e-3`, `0.5`, `100`).
pub fn bound(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && !(1e-2..1e5).contains(&a) { format!("{x:e}") } else { format!("{x}") }
}

/// The key a concrete path names: `manipulator.tendons[2].stiffness` is
/// `manipulator.tendons[].stiffness`, `can.interfaces[1]` is `can.interfaces`,
/// `controller.feedback_limit[0]` itself.
pub fn key_of(path: &str) -> Option<&'static Key> {
    let find = |p: &str| KEYS.iter().find(|k| k.path == p);
    if let Some(k) = find(path) {
        return Some(k);
    }
    // Every index becomes "[]"; a trailing one (an entry of a list of texts or a table of
    // a list) names the list itself.
    let mut general = String::with_capacity(path.len());
    let mut rest = path;
    while let Some(open) = rest.find('[') {
        let Some(close) = rest[open..].find(']') else { break };
        let inside = &rest[open + 1..open + close];
        general.push_str(&rest[..open]);
        general.push_str(if inside.chars().all(|c| c.is_ascii_digit()) { "[]" } else { &rest[open..=open + close] });
        rest = &rest[open + close + 1..];
    }
    general.push_str(rest);
    find(&general).or_else(|| general.strip_suffix("[]").and_then(find))
}

/// The configuration reference, in Markdown: what `tendon-teleop config-keys` prints and
/// `docs/src/config-keys.md` holds.
pub fn markdown() -> String {
    let mut s = String::from(
        "# Configuration keys\n\n\
         Every key of the configuration file (TOML; `GET /api/config` and `PUT /api/config` use the same\n\
         keys and nesting as JSON), with its unit, the values it takes and what it is when a file leaves it\n\
         out. Ranges include both ends unless written `)`; NaN and the infinities are in none.\n\
         `tendons[].stiffness` is the key of every tendon; `feedback_limit[0]` is the first component of\n\
         a pair. `required` keys may not be left out; `PUT /api/config` takes the whole document, every\n\
         key `GET /api/config` returns.\n\n\
         This page is generated from the table in `src/config/keys.rs` (`tendon-teleop config-keys`), the\n\
         one the validation, the defaults and the dashboard (`GET /api/config/keys`) read.\n\n\
         *Applies*: `live`, a change by `PUT /api/config` takes effect at the next control cycle (the\n\
         tendon targets move to it at `controller.max_tendon_speed`, never in a jump); `restart`, a\n\
         running server refuses the change (409, naming the key) and a restart with the new file applies\n\
         it. A tendon's `position` changes live, but not from a number (planar) to a pair (spatial).\n\n\
         | key | unit | values | left out | applies | what it is |\n\
         |---|---|---|---|---|---|\n",
    );
    for k in KEYS {
        let applies = if k.applies_live() { "live" } else { "restart" };
        s.push_str(&format!(
            "| `{}` | {} | {} | {} | {applies} | {} |\n",
            k.path,
            k.unit,
            k.range_text(),
            k.default_text(),
            k.doc
        ));
    }
    s
}

/// The configuration document (`GET /api/config`, the body of `PUT /api/config`) as a
/// JSON Schema, from the same table: each key's type and range, its unit and line of doc
/// as its description, no key outside the table. A key a file may leave out may be absent
/// (the document the server answers has every key whose default is fixed).
pub fn json_schema() -> serde_json::Value {
    use serde_json::{Map, Value as J, json};
    let mut root = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "configuration",
        "description": "The configuration: the TOML file's keys and nesting, as JSON. Units and ranges are the \
                        table's (the book's configuration keys).",
        "type": "object",
        "additionalProperties": false,
        "required": ["manipulator", "drive", "controller", "can", "server"],
        "properties": {},
    });
    // The object (a table, or a list's element) a path's parent names, made on the way.
    fn table<'a>(mut node: &'a mut J, parts: &[&str]) -> &'a mut J {
        for p in parts {
            let (name, list) = match p.strip_suffix("[]") {
                Some(n) => (n, true),
                None => (*p, false),
            };
            let props = node["properties"].as_object_mut().expect("a table has properties");
            let child = props
                .entry(name.to_string())
                .or_insert_with(|| json!({"type": "object", "additionalProperties": false, "properties": {}}));
            node = if list { &mut child["items"] } else { child };
            if node.is_null() {
                *node = json!({"type": "object", "additionalProperties": false, "properties": {}});
            }
        }
        node
    }
    for k in KEYS {
        let mut parts: Vec<&str> = k.path.split('.').collect();
        let last = parts.pop().expect("a path has a key");
        let mut s = key_schema(k);
        let unit = if k.unit == "-" { String::new() } else { format!(" [{}]", k.unit) };
        let desc = format!("{}{unit}; {}", k.doc, k.range_text());
        let parent = table(&mut root, &parts);
        let props = parent["properties"].as_object_mut().expect("a table has properties");
        if let Some((name, i)) = last.strip_suffix(']').and_then(|l| l.split_once('[')) {
            // One component of a pair: `name[0]`, `name[1]`.
            let i: usize = i.parse().expect("a component index");
            s["description"] = J::String(desc);
            let pair = props.entry(name.to_string()).or_insert_with(
                || json!({"type": "array", "minItems": 2, "maxItems": 2, "prefixItems": [true, true], "items": false}),
            );
            pair["prefixItems"][i] = s;
            continue;
        }
        s["description"] = J::String(desc);
        if last == "position" {
            // A planar offset, or [x, y] in a spatial design: each coordinate in the range.
            let c = s.clone();
            s = json!({"description": c["description"], "oneOf": [
                {"type": c["type"], "minimum": c["minimum"], "maximum": c["maximum"]},
                {"type": "array", "minItems": 2, "maxItems": 2,
                 "items": {"type": c["type"], "minimum": c["minimum"], "maximum": c["maximum"]}},
            ]});
        }
        match props.get_mut(last) {
            // A list of tables made by one of its keys (`sections[].name`) before the list's own row.
            Some(existing) => {
                let mut merged: Map<String, J> = s.as_object().cloned().unwrap_or_default();
                for (key, v) in existing.as_object().cloned().unwrap_or_default() {
                    merged.entry(key).or_insert(v);
                }
                *existing = J::Object(merged);
            }
            None => {
                props.insert(last.to_string(), s);
            }
        }
        if k.absent == Absent::Required && !(parts == ["manipulator"] && last != "tendons") {
            let req = parent.as_object_mut().expect("a table").entry("required").or_insert_with(|| json!([]));
            req.as_array_mut().expect("required is a list").push(J::String(last.to_string()));
        }
    }
    // One section's four scalars, or the sections: never both, one of them always.
    let scalars = ["bending_stiffness", "axial_stiffness", "bending_length", "axial_length"];
    root["properties"]["manipulator"]["oneOf"] = json!([{"required": scalars}, {"required": ["sections"]}]);
    root
}

/// One key's value as a JSON Schema: type and range.
fn key_schema(k: &Key) -> serde_json::Value {
    use serde_json::json;
    match k.kind {
        Kind::Float { lo, hi, open, word } => {
            let mut n = json!({"type": "number", "minimum": lo});
            n[if open { "exclusiveMaximum" } else { "maximum" }] = json!(hi);
            match word {
                Some(w) => json!({"oneOf": [n, {"const": w}]}),
                None => n,
            }
        }
        Kind::Int { lo, hi } => json!({"type": "integer", "minimum": lo, "maximum": hi}),
        Kind::Natural => json!({"type": "integer", "minimum": 0}),
        Kind::Sign => json!({"enum": [1, -1]}),
        Kind::Choice(words) => json!({"enum": words}),
        Kind::Bool => json!({"type": "boolean"}),
        Kind::Text { max_bytes } => {
            let mut s = json!({"type": "string", "minLength": 1});
            if let Some(b) = max_bytes {
                s["maxLength"] = json!(b);
            }
            s
        }
        Kind::Texts { min, max, max_bytes } => {
            let mut item = json!({"type": "string", "minLength": 1});
            if let Some(b) = max_bytes {
                item["maxLength"] = json!(b);
            }
            let mut s = json!({"type": "array", "items": item, "minItems": min});
            if let Some(m) = max {
                s["maxItems"] = json!(m);
            }
            s
        }
        Kind::Tables { min, max } => json!({"type": "array", "minItems": min, "maxItems": max}),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concrete_paths_name_their_keys() {
        let p = |s: &str| key_of(s).map(|k| k.path);
        assert_eq!(p("manipulator.tendons[2].stiffness"), Some("manipulator.tendons[].stiffness"));
        assert_eq!(p("manipulator.tendons[12]"), Some("manipulator.tendons"));
        assert_eq!(p("manipulator.sections[1].max_curvature"), Some("manipulator.sections[].max_curvature"));
        assert_eq!(p("can.interfaces[3]"), Some("can.interfaces"));
        assert_eq!(p("controller.feedback_limit[1]"), Some("controller.feedback_limit[1]"));
        assert_eq!(p("controller.max_tip_step"), Some("controller.max_tip_step"));
        assert_eq!(p("controller.no_such_key"), None);
    }

    /// How the reference writes values: as the validation messages do.
    #[test]
    fn values_read_as_the_messages_write_them() {
        use crate::config::keys::{controller, drive, server};
        assert_eq!(controller::MAX_TIP_STEP.range_text(), "[1e-6, 0.1]");
        assert_eq!(controller::MAX_TIP_STEP.default_text(), "5e-3");
        assert_eq!(controller::AXIAL_STRAIN.range_text(), "[0, 1) or \"auto\"");
        assert_eq!(drive::HOMING_OFFSET.range_text(), "[-1073741824, 1073741824]");
        assert_eq!(drive::GEAR_RATIO.default_text(), "required");
        assert_eq!(server::RECORDINGS_DIR.range_text(), "a text of 1 to 4096 bytes");
        assert_eq!(server::RECORDINGS_DIR.default_text(), "\"recordings\"");
    }

    /// `docs/src/config-keys.md` is what the table renders, so the two cannot drift.
    #[test]
    fn the_reference_in_docs_is_the_table() {
        let doc = include_str!("../../docs/src/config-keys.md");
        assert!(
            doc == markdown(),
            "docs/src/config-keys.md differs from the table in src/config/keys.rs: regenerate it with \
             `cargo run -q -- config-keys > docs/src/config-keys.md`"
        );
    }
}
