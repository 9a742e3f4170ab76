//! What users send: curvature commands (WebSocket, `solve`, `POST /api/solve`, `play`
//! scripts) and `forward`'s displacement lines, parsed with errors that name the field.
//!
//! Every JSON text a user sends comes in through [`parse_object`], which refuses a key
//! repeated in any object at any depth (serde_json alone would keep the last one). Numbers
//! are refused outside physical bounds: |kappa| <= [`MAX_KAPPA`] per component and
//! [`EPS_RANGE`] for the strain, so no finite number an operator sends can overflow the
//! model downstream.

use super::kind_of;
use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};
use std::cell::RefCell;

/// Largest curvature component a command may give [1/m]: a bend radius of 1 um, far past
/// any catheter (the filter clips to `controller.max_curvature` anyway).
pub const MAX_KAPPA: f64 = 1e6;

/// Strains a command may give [-], compression positive: from -1 (stretched to twice its
/// length) up to, not including, 1 (compressed to zero length).
pub const EPS_RANGE: (f64, f64) = (-1.0, 1.0);

/// An operator's curvature command, the one command type from the wire to the control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Curvature [1/m]; planar designs use `kappa[0]`.
    pub kappa: [f64; 2],
    /// Axial strain [-]; `None` = the configured default.
    pub eps: Option<f64>,
    /// The operator's sequence number (echoed in telemetry; 0 when not given).
    pub seq: u64,
}

/// Why a line or message was refused; the text is what the user sees.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParseError {
    /// Not JSON at all.
    #[error("not JSON: {0}")]
    NotJson(String),
    /// JSON, but not an object.
    #[error("expected a JSON object, got {0}")]
    NotObject(&'static str),
    /// A key the message does not have.
    #[error("unknown field {0:?}")]
    UnknownField(String),
    /// A required key is absent.
    #[error("missing field \"{0}\"")]
    Missing(&'static str),
    /// A key given twice in one object (at any depth).
    #[error("duplicate field {0:?}")]
    Duplicate(String),
    /// A value of the wrong type, size or range; the text says which and why.
    #[error("{0}")]
    Invalid(String),
}

fn finite(v: &Value, what: &str, unit: &str) -> Result<f64, ParseError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        Some(_) => Err(ParseError::Invalid(format!("{what} must be a finite number [{unit}]"))),
        None => Err(ParseError::Invalid(format!("{what} must be a number [{unit}], got {}", kind_of(v)))),
    }
}

/// `x` within `[-max, max]` (positive containment: NaN fails).
fn within(x: f64, what: &str, max: f64, unit: &str) -> Result<f64, ParseError> {
    if (-max..=max).contains(&x) {
        Ok(x)
    } else {
        Err(ParseError::Invalid(format!("{what} must be between -{max:e} and {max:e} [{unit}], got {x:e}")))
    }
}

/// Parse a line as a JSON object; a key repeated in any object at any depth is refused.
pub fn parse_object(line: &str) -> Result<Map<String, Value>, ParseError> {
    let duplicate = RefCell::new(None);
    let mut de = serde_json::Deserializer::from_str(line);
    let parsed = UniqueKeys { duplicate: &duplicate }.deserialize(&mut de).and_then(|v| de.end().map(|()| v));
    if let Some(k) = duplicate.into_inner() {
        return Err(ParseError::Duplicate(k));
    }
    match parsed {
        Ok(Value::Object(o)) => Ok(o),
        Ok(v) => Err(ParseError::NotObject(kind_of(&v))),
        Err(e) => Err(ParseError::NotJson(e.to_string())),
    }
}

/// A serde seed that builds a [`Value`] like serde_json's own, but fails on the first key
/// repeated within one object, recording it in `duplicate`.
#[derive(Clone, Copy)]
struct UniqueKeys<'a> {
    duplicate: &'a RefCell<Option<String>>,
}

impl<'de> DeserializeSeed<'de> for UniqueKeys<'_> {
    type Value = Value;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for UniqueKeys<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, b: bool) -> Result<Value, E> {
        Ok(Value::Bool(b))
    }
    fn visit_i64<E>(self, x: i64) -> Result<Value, E> {
        Ok(Value::from(x))
    }
    fn visit_u64<E>(self, x: u64) -> Result<Value, E> {
        Ok(Value::from(x))
    }
    fn visit_f64<E>(self, x: f64) -> Result<Value, E> {
        Ok(Value::from(x))
    }
    fn visit_str<E>(self, s: &str) -> Result<Value, E> {
        Ok(Value::String(s.to_owned()))
    }
    fn visit_string<E>(self, s: String) -> Result<Value, E> {
        Ok(Value::String(s))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        self.deserialize(d)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut v = Vec::new();
        while let Some(x) = seq.next_element_seed(self)? {
            v.push(x);
        }
        Ok(Value::Array(v))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut o = Map::new();
        while let Some(k) = map.next_key::<String>()? {
            if o.contains_key(&k) {
                let e = de::Error::custom(format_args!("duplicate field {k:?}"));
                *self.duplicate.borrow_mut() = Some(k);
                return Err(e);
            }
            let v = map.next_value_seed(self)?;
            o.insert(k, v);
        }
        Ok(Value::Object(o))
    }
}

/// Parse a command object's `kappa`, `eps` and (when `allowed` lists it) `seq`; `allowed`
/// lists the other keys the caller accepts (e.g. `type`, `seq`, `t`).
pub fn parse_command(obj: &Map<String, Value>, spatial: bool, allowed: &[&str]) -> Result<Command, ParseError> {
    let seq = match obj.get("seq") {
        Some(v) if allowed.contains(&"seq") => {
            v.as_u64().ok_or_else(|| ParseError::Invalid("seq must be a non-negative integer".into()))?
        }
        _ => 0,
    };
    for k in obj.keys() {
        if k != "kappa" && k != "eps" && !allowed.contains(&k.as_str()) {
            return Err(ParseError::UnknownField(k.clone()));
        }
    }
    let kv = obj.get("kappa").ok_or(ParseError::Missing("kappa"))?;
    let kappa = if spatial {
        match kv.as_array() {
            Some(a) if a.len() == 2 => [
                within(finite(&a[0], "kappa[0]", "1/m")?, "kappa[0]", MAX_KAPPA, "1/m")?,
                within(finite(&a[1], "kappa[1]", "1/m")?, "kappa[1]", MAX_KAPPA, "1/m")?,
            ],
            Some(a) => {
                return Err(ParseError::Invalid(format!(
                    "kappa must be [kappa_x, kappa_y] for this spatial design, got {} values",
                    a.len()
                )));
            }
            None => {
                return Err(ParseError::Invalid(format!(
                    "kappa must be an array [kappa_x, kappa_y] [1/m] for this spatial design, got {}",
                    kind_of(kv)
                )));
            }
        }
    } else {
        if kv.is_array() {
            return Err(ParseError::Invalid("kappa must be a number [1/m]: this design is planar".into()));
        }
        [within(finite(kv, "kappa", "1/m")?, "kappa", MAX_KAPPA, "1/m")?, 0.0]
    };
    let eps = match obj.get("eps") {
        None | Some(Value::Null) => None,
        Some(v) => {
            let e = finite(v, "eps", "-")?;
            let (lo, hi) = EPS_RANGE;
            if !(lo..hi).contains(&e) {
                return Err(ParseError::Invalid(format!(
                    "eps must be at least {lo} and below {hi} [-] (1 = compressed to zero length), got {e}"
                )));
            }
            Some(e)
        }
    };
    Ok(Command { kappa, eps, seq })
}

/// Parse `{"displacements": [...]}` for a design of `n` tendons [m].
pub fn parse_displacements(line: &str, n: usize) -> Result<Vec<f64>, ParseError> {
    let obj = parse_object(line)?;
    if let Some(k) = obj.keys().find(|k| *k != "displacements") {
        return Err(ParseError::UnknownField(k.clone()));
    }
    let v = obj.get("displacements").ok_or(ParseError::Missing("displacements"))?;
    let a = v.as_array().ok_or_else(|| {
        ParseError::Invalid(format!("displacements must be an array of {n} numbers [m], got {}", kind_of(v)))
    })?;
    if a.len() != n {
        return Err(ParseError::Invalid(format!("displacements must have one value per tendon: {n}, got {}", a.len())));
    }
    a.iter().enumerate().map(|(i, x)| finite(x, &format!("displacements[{i}]"), "m")).collect()
}

/// One timed command of a `play` script: `{"t": 0.5, "kappa": 40.0, "eps": 0.1}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptLine {
    /// When to send it, from the start [s].
    pub t: f64,
    /// The command; its `seq` is the line's number among the commands, from 1.
    pub command: Command,
}

/// A `play` script line that could not be taken: its number (from 1) and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}: {error}")]
pub struct ScriptError {
    /// Line number in the script, from 1.
    pub line: usize,
    /// What is wrong with it.
    pub error: ParseError,
}

/// Parse a `play` script: one JSON object a line (blank lines and `#` comments skipped),
/// times non-decreasing; errors name the line (`line 3: ...`).
pub fn parse_script(text: &str, spatial: bool) -> Result<Vec<ScriptLine>, ScriptError> {
    let mut out: Vec<ScriptLine> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |error: ParseError| ScriptError { line: i + 1, error };
        let obj = parse_object(line).map_err(err)?;
        let t = obj.get("t").and_then(Value::as_f64).filter(|t| t.is_finite() && *t >= 0.0);
        let Some(t) = t else { return Err(err(ParseError::Invalid("\"t\" must be a number of seconds >= 0".into()))) };
        if out.last().is_some_and(|l| l.t > t) {
            return Err(err(ParseError::Invalid("times must not decrease".into())));
        }
        let mut command = parse_command(&obj, spatial, &["t"]).map_err(err)?;
        command.seq = out.len() as u64 + 1;
        out.push(ScriptLine { t, command });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_repeated_at_any_depth_is_refused() {
        let dup = |s: &str| parse_object(s).unwrap_err();
        // serde_json alone keeps the last "type": this message would have been a command.
        let e = dup(r#"{"type":"stop","type":"command","kappa":40}"#);
        assert_eq!(e, ParseError::Duplicate("type".into()));
        assert_eq!(e.to_string(), "duplicate field \"type\"");
        assert_eq!(dup(r#"{"kappa":1,"eps":0.1,"kappa":2}"#), ParseError::Duplicate("kappa".into()));
        assert_eq!(dup(r#"{"a":[{"x":1},{"y":2,"y":3}]}"#), ParseError::Duplicate("y".into()));
        assert_eq!(dup(r#"{"a":{"b":{"c":1,"c":1}}}"#), ParseError::Duplicate("c".into()));
        // The same key in different objects is no repeat; values parse as serde_json's own.
        let o = parse_object(r#"{"a":{"k":1},"b":{"k":[1.5,-2,true,null,"s"]},"k":18446744073709551615}"#).unwrap();
        let want: Value =
            serde_json::from_str(r#"{"a":{"k":1},"b":{"k":[1.5,-2,true,null,"s"]},"k":18446744073709551615}"#).unwrap();
        assert_eq!(Value::Object(o), want);
        // Trailing text and non-objects are refused as before.
        assert!(matches!(parse_object(r#"{"a":1} x"#), Err(ParseError::NotJson(_))));
        assert_eq!(parse_object("[1]"), Err(ParseError::NotObject("an array")));
    }

    #[test]
    fn numbers_past_the_physical_bounds_are_refused_naming_the_field() {
        let cmd = |s: &str, spatial: bool| parse_command(&parse_object(s).unwrap(), spatial, &[]);
        // 1e307 is finite; it used to overflow to inf in the filter and fault the drives.
        for (line, spatial, field) in [
            (r#"{"kappa":1e307}"#, false, "kappa must be between"),
            (r#"{"kappa":-1.000001e6}"#, false, "kappa must be between"),
            (r#"{"kappa":[0,1e307]}"#, true, "kappa[1] must be between"),
            (r#"{"kappa":[-2e6,0]}"#, true, "kappa[0] must be between"),
            (r#"{"kappa":50,"eps":1.6}"#, false, "eps must be at least -1 and below 1"),
            (r#"{"kappa":50,"eps":1}"#, false, "eps must be"),
            (r#"{"kappa":50,"eps":-1.5}"#, false, "eps must be"),
            (r#"{"kappa":50,"eps":4.3e14}"#, false, "eps must be"),
        ] {
            let e = cmd(line, spatial).unwrap_err().to_string();
            assert!(e.contains(field), "{line}: {e}");
        }
        // The bounds themselves are taken (MAX_KAPPA inclusive, EPS_RANGE half-open).
        assert_eq!(cmd(r#"{"kappa":1e6,"eps":-1}"#, false).unwrap().kappa[0], MAX_KAPPA);
        assert_eq!(cmd(r#"{"kappa":[-1e6,1e6],"eps":0.999}"#, true).unwrap().eps, Some(0.999));
    }
}
