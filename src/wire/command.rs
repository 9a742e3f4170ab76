//! What users send: curvature commands (WebSocket, `solve`, `POST /api/solve`, `play`
//! scripts) and `forward`'s displacement lines, parsed with errors that name the field.

use super::kind_of;
use serde_json::{Map, Value};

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

/// Parse a line as a JSON object.
pub fn parse_object(line: &str) -> Result<Map<String, Value>, ParseError> {
    match serde_json::from_str::<Value>(line) {
        Ok(Value::Object(o)) => Ok(o),
        Ok(v) => Err(ParseError::NotObject(kind_of(&v))),
        Err(e) => Err(ParseError::NotJson(e.to_string())),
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
            Some(a) if a.len() == 2 => [finite(&a[0], "kappa[0]", "1/m")?, finite(&a[1], "kappa[1]", "1/m")?],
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
        [finite(kv, "kappa", "1/m")?, 0.0]
    };
    let eps = match obj.get("eps") {
        None | Some(Value::Null) => None,
        Some(v) => Some(finite(v, "eps", "-")?),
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
