//! What users send: curvature commands (WebSocket, `solve`, `POST /api/solve`, `play`
//! scripts) and `forward`'s displacement lines, parsed with errors that name the field.
//!
//! Every JSON text a user sends comes in through [`parse_object`], which refuses a key
//! repeated in any object at any depth (serde_json alone would keep the last one). Numbers
//! are refused outside physical bounds: |kappa| <= [`MAX_KAPPA`] per component and
//! [`EPS_RANGE`] for the strain, so no finite number an operator sends can overflow the
//! model downstream.

use super::kind_of;
use crate::model::{S_MAX, TendonVec};
use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};
use std::cell::RefCell;

/// Largest curvature component a command may give [1/m]: a bend radius of 1 um, far past
/// any catheter (the filter clips to `controller.max_curvature` anyway).
pub const MAX_KAPPA: f64 = 1e6;

/// Largest tendon displacement a tendon-space command may give \[m\] (the model then refuses
/// any that would pull a tendon past `controller.max_tension`).
pub const MAX_DISPLACEMENT: f64 = 1.0;

/// Largest |coordinate| of a tip target or a tip delta a command may give \[m\].
pub const MAX_TIP: f64 = 10.0;

/// Strains a command may give [-], compression positive: from -1 (stretched to twice its
/// length) up to, not including, 1 (compressed to zero length).
pub const EPS_RANGE: (f64, f64) = (-1.0, 1.0);

/// One section's part of a command.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SectionCommand {
    /// Curvature [1/m]; planar designs use `kappa[0]`.
    pub kappa: [f64; 2],
    /// Axial strain [-]; `None` = the configured default.
    pub eps: Option<f64>,
}

/// An operator's command, the one command type from the wire to the control step: what it
/// asks for ([`Goal`]) and the operator's sequence number.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// What the command asks for.
    pub goal: Goal,
    /// The operator's sequence number (0 when not given): kept with the command, and named
    /// in telemetry's `command_error` when the model cannot take it.
    pub seq: u64,
}

/// What a command asks for: a configuration in curvature space, tendon displacements, or a
/// place for the tip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Goal {
    /// Curvature space: each section's curvature and strain, base first.
    Sections(Sections),
    /// Tendon space (calibration, homing): each tendon's displacement target \[m\], positive
    /// = pulled in.
    Tendons(TendonVec),
    /// Task space: the tip's target \[m\] in the base frame (z along the straight
    /// manipulator); the controller's inverse kinematics finds q.
    Tip([f64; 3]),
    /// Task space: a master device's motion \[m\], scaled by `controller.motion_scale` and
    /// added to the current target (nothing while the clutch is out).
    TipDelta([f64; 3]),
}

/// The sections of a curvature command, base first: 1 to [`S_MAX`] of them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sections {
    len: u8,
    parts: [SectionCommand; S_MAX],
}

impl Sections {
    /// `parts`, base first (1 to [`S_MAX`] of them).
    pub fn new(parts: &[SectionCommand]) -> Sections {
        assert!((1..=S_MAX).contains(&parts.len()), "1 to {S_MAX} sections");
        let mut all = [SectionCommand::default(); S_MAX];
        all[..parts.len()].copy_from_slice(parts);
        Sections { len: parts.len() as u8, parts: all }
    }

    /// The sections, base first.
    pub fn as_slice(&self) -> &[SectionCommand] {
        &self.parts[..usize::from(self.len)]
    }
}

impl Command {
    /// A one-section curvature command.
    pub fn new(kappa: [f64; 2], eps: Option<f64>, seq: u64) -> Command {
        Command::of_sections(&[SectionCommand { kappa, eps }], seq)
    }

    /// A curvature command of `sections` (base first, 1 to [`S_MAX`] of them).
    pub fn of_sections(sections: &[SectionCommand], seq: u64) -> Command {
        Command { goal: Goal::Sections(Sections::new(sections)), seq }
    }

    /// A tendon-space command: displacement targets `y` \[m\], one per tendon.
    pub fn displacements(y: &[f64], seq: u64) -> Command {
        Command { goal: Goal::Tendons(TendonVec::from_slice(y)), seq }
    }

    /// A task-space command: the tip's target `p` \[m\].
    pub fn tip(p: [f64; 3], seq: u64) -> Command {
        Command { goal: Goal::Tip(p), seq }
    }

    /// A task-space command: the master's motion `d` \[m\], added to the current target.
    pub fn tip_delta(d: [f64; 3], seq: u64) -> Command {
        Command { goal: Goal::TipDelta(d), seq }
    }

    /// The sections of a curvature command (none for the other goals).
    pub fn sections(&self) -> &[SectionCommand] {
        match &self.goal {
            Goal::Sections(s) => s.as_slice(),
            _ => &[],
        }
    }

    /// Section `j` (0-based) of a curvature command; straight with the default strain past
    /// its sections or for the other goals.
    pub fn section(&self, j: usize) -> SectionCommand {
        self.sections().get(j).copied().unwrap_or_default()
    }

    /// True for a tip delta: incremental, so sent once and never repeated.
    pub fn is_tip_delta(&self) -> bool {
        matches!(self.goal, Goal::TipDelta(_))
    }

    /// q_des of this command under `model` (each section's eps defaulted when absent); for
    /// the goals that are not curvatures, the straight pose with the default strains.
    pub fn q_des(&self, model: &crate::model::Model) -> crate::model::Q {
        if model.man.k == 1 {
            let s = self.section(0);
            return model.q_des(s.kappa, s.eps);
        }
        let n = self.sections().len().max(1);
        model.q_of_sections((0..n).map(|j| {
            let s = self.section(j);
            (s.kappa, s.eps)
        }))
    }

    /// True when every number in it is finite.
    pub fn is_finite(&self) -> bool {
        match &self.goal {
            Goal::Tendons(y) => y.iter().all(|v| v.is_finite()),
            Goal::Tip(p) | Goal::TipDelta(p) => p.iter().all(|v| v.is_finite()),
            Goal::Sections(s) => {
                s.as_slice().iter().all(|s| s.kappa.iter().all(|k| k.is_finite()) && s.eps.is_none_or(f64::is_finite))
            }
        }
    }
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

/// A finite number, or an error naming `what`.
pub(super) fn finite(v: &Value, what: &str, unit: &str) -> Result<f64, ParseError> {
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

/// A curvature component: finite and within [`MAX_KAPPA`] [1/m].
pub(super) fn curvature(v: &Value, what: &str) -> Result<f64, ParseError> {
    within(finite(v, what, "1/m")?, what, MAX_KAPPA, "1/m")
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

/// Parse a command object's `kappa`, `eps` and (when `allowed` lists it) `seq`, for a
/// design of `k` sections; `allowed` lists the other keys the caller accepts (e.g. `type`,
/// `seq`, `t`). One section: `{"kappa": K, "eps": E}`, or the sections form with one entry.
/// Several: `{"sections": [{"kappa": K, "eps": E}, ...]}`, base first, one entry per
/// section, `eps` optional in each; errors name the field (`sections[1].kappa`).
pub fn parse_command(
    obj: &Map<String, Value>,
    spatial: bool,
    k: usize,
    allowed: &[&str],
) -> Result<Command, ParseError> {
    let seq = match obj.get("seq") {
        Some(v) if allowed.contains(&"seq") => {
            v.as_u64().ok_or_else(|| ParseError::Invalid("seq must be a non-negative integer".into()))?
        }
        _ => 0,
    };
    for key in obj.keys() {
        if key != "kappa" && key != "eps" && key != "sections" && !allowed.contains(&key.as_str()) {
            return Err(ParseError::UnknownField(key.clone()));
        }
    }
    let Some(list) = obj.get("sections") else {
        if k > 1 {
            return Err(ParseError::Invalid(format!(
                "this design has {k} sections: send {{\"sections\": [{{\"kappa\": ..., \"eps\": ...}}, ...]}}, base first"
            )));
        }
        let one = section_command(obj, spatial, "")?;
        return Ok(Command::new(one.kappa, one.eps, seq));
    };
    if let Some(key) = ["kappa", "eps"].iter().find(|key| obj.contains_key(**key)) {
        return Err(ParseError::Invalid(format!("give either \"sections\" or \"{key}\" at the top, not both")));
    }
    let Some(list) = list.as_array() else {
        return Err(ParseError::Invalid(format!("sections must be an array, got {}", kind_of(list))));
    };
    if list.len() != k {
        return Err(ParseError::Invalid(format!(
            "sections must have one entry per section of this design: {k}, got {}",
            list.len()
        )));
    }
    let mut parts = [SectionCommand::default(); S_MAX];
    for (j, entry) in list.iter().enumerate() {
        let prefix = format!("sections[{j}].");
        let Some(o) = entry.as_object() else {
            return Err(ParseError::Invalid(format!("sections[{j}] must be an object, got {}", kind_of(entry))));
        };
        if let Some(key) = o.keys().find(|key| *key != "kappa" && *key != "eps") {
            return Err(ParseError::UnknownField(format!("{prefix}{key}")));
        }
        parts[j] = section_command(o, spatial, &prefix)?;
    }
    Ok(Command::of_sections(&parts[..k], seq))
}

/// Parse a command object of either form: curvature ([`parse_command`]) or, with a
/// `displacements` key, tendon space: `{"displacements": [y_1, ..., y_n]}` \[m\], one per
/// tendon of the design's `n`, each finite and within [`MAX_DISPLACEMENT`].
pub fn parse_any_command(
    obj: &Map<String, Value>,
    spatial: bool,
    k: usize,
    n: usize,
    allowed: &[&str],
) -> Result<Command, ParseError> {
    for (key, delta) in [("tip", false), ("tip_delta", true)] {
        if let Some(v) = obj.get(key) {
            return parse_tip(obj, key, v, delta, allowed);
        }
    }
    let Some(v) = obj.get("displacements") else {
        return parse_command(obj, spatial, k, allowed);
    };
    let seq = match obj.get("seq") {
        Some(v) if allowed.contains(&"seq") => {
            v.as_u64().ok_or_else(|| ParseError::Invalid("seq must be a non-negative integer".into()))?
        }
        _ => 0,
    };
    for key in obj.keys() {
        if key != "displacements" && !allowed.contains(&key.as_str()) {
            return Err(if ["kappa", "eps", "sections"].contains(&key.as_str()) {
                ParseError::Invalid(format!("give either \"displacements\" or \"{key}\", not both"))
            } else {
                ParseError::UnknownField(key.clone())
            });
        }
    }
    let a = v.as_array().ok_or_else(|| {
        ParseError::Invalid(format!("displacements must be an array of {n} numbers [m], got {}", kind_of(v)))
    })?;
    if a.len() != n {
        return Err(ParseError::Invalid(format!("displacements must have one value per tendon: {n}, got {}", a.len())));
    }
    let mut y = [0.0; crate::model::N_MAX];
    for (i, x) in a.iter().enumerate() {
        let name = format!("displacements[{i}]");
        y[i] = within(finite(x, &name, "m")?, &name, MAX_DISPLACEMENT, "m")?;
    }
    Ok(Command::displacements(&y[..n], seq))
}

/// `{"tip": [x, y, z]}` or `{"tip_delta": [dx, dy, dz]}` [m], each finite and within [`MAX_TIP`].
fn parse_tip(
    obj: &Map<String, Value>,
    key: &str,
    v: &Value,
    delta: bool,
    allowed: &[&str],
) -> Result<Command, ParseError> {
    let seq = match obj.get("seq") {
        Some(v) if allowed.contains(&"seq") => {
            v.as_u64().ok_or_else(|| ParseError::Invalid("seq must be a non-negative integer".into()))?
        }
        _ => 0,
    };
    for k in obj.keys() {
        if k != key && !allowed.contains(&k.as_str()) {
            return Err(if ["kappa", "eps", "sections", "displacements", "tip", "tip_delta"].contains(&k.as_str()) {
                ParseError::Invalid(format!("give either \"{key}\" or \"{k}\", not both"))
            } else {
                ParseError::UnknownField(k.clone())
            });
        }
    }
    let a = match v.as_array() {
        Some(a) if a.len() == 3 => a,
        _ => return Err(ParseError::Invalid(format!("{key} must be an array of 3 numbers [x, y, z] [m]"))),
    };
    let mut p = [0.0; 3];
    for (i, x) in a.iter().enumerate() {
        let name = format!("{key}[{i}]");
        p[i] = within(finite(x, &name, "m")?, &name, MAX_TIP, "m")?;
    }
    Ok(if delta { Command::tip_delta(p, seq) } else { Command::tip(p, seq) })
}

/// One section's `kappa` and optional `eps` from `obj`, the fields named with `prefix`.
fn section_command(obj: &Map<String, Value>, spatial: bool, prefix: &str) -> Result<SectionCommand, ParseError> {
    let name = |f: &str| format!("{prefix}{f}");
    let Some(kv) = obj.get("kappa") else {
        return Err(if prefix.is_empty() {
            ParseError::Missing("kappa")
        } else {
            ParseError::Invalid(format!("missing field \"{}\"", name("kappa")))
        });
    };
    let kappa = match super::kappa_values(kv, spatial, &name("kappa"))? {
        (kx, Some(ky)) => [curvature(kx, &name("kappa[0]"))?, curvature(ky, &name("kappa[1]"))?],
        (kv, None) => [curvature(kv, &name("kappa"))?, 0.0],
    };
    let eps = match obj.get("eps") {
        None | Some(Value::Null) => None,
        Some(v) => {
            let en = name("eps");
            let e = finite(v, &en, "-")?;
            let (lo, hi) = EPS_RANGE;
            if !(lo..hi).contains(&e) {
                return Err(ParseError::Invalid(format!(
                    "{en} must be at least {lo} and below {hi} [-] (1 = compressed to zero length), got {e}"
                )));
            }
            Some(e)
        }
    };
    Ok(SectionCommand { kappa, eps })
}

/// Parse `{"displacements": [...]}` for a design of `n` tendons \[m\].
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
    /// When to send it, from the start \[s\].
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

/// The latest time a script line may have \[s\]: a day. `play` waits in real time and
/// `track` simulates until the last line's time; a later one is a mistake (`1e300`), never
/// a script to wait for.
pub const MAX_SCRIPT_T: f64 = 86_400.0;

/// Parse a `play` script: one JSON object a line (blank lines and `#` comments skipped),
/// times in [0, [`MAX_SCRIPT_T`]] and non-decreasing; errors name the line (`line 3: ...`).
/// A line may be a tendon-space command (`{"t": 0, "displacements": [...]}`, `n` values).
pub fn parse_script(text: &str, spatial: bool, k: usize, n: usize) -> Result<Vec<ScriptLine>, ScriptError> {
    let mut out: Vec<ScriptLine> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |error: ParseError| ScriptError { line: i + 1, error };
        let obj = parse_object(line).map_err(err)?;
        let t = obj.get("t").and_then(Value::as_f64).filter(|t| (0.0..=MAX_SCRIPT_T).contains(t));
        let Some(t) = t else {
            return Err(err(ParseError::Invalid(format!(
                "\"t\" must be a number of seconds in [0, {MAX_SCRIPT_T}] (a day)"
            ))));
        };
        if out.last().is_some_and(|l| l.t > t) {
            return Err(err(ParseError::Invalid("times must not decrease".into())));
        }
        let mut command = parse_any_command(&obj, spatial, k, n, &["t"]).map_err(err)?;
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
        let cmd = |s: &str, spatial: bool| parse_command(&parse_object(s).unwrap(), spatial, 1, &[]);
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
        assert_eq!(cmd(r#"{"kappa":1e6,"eps":-1}"#, false).unwrap().section(0).kappa[0], MAX_KAPPA);
        assert_eq!(cmd(r#"{"kappa":[-1e6,1e6],"eps":0.999}"#, true).unwrap().section(0).eps, Some(0.999));
    }
}

#[cfg(test)]
mod section_tests {
    use super::*;

    fn cmd(s: &str, spatial: bool, k: usize) -> Result<Command, String> {
        parse_command(&parse_object(s).unwrap(), spatial, k, &["seq"]).map_err(|e| e.to_string())
    }

    #[test]
    fn the_sections_form_names_the_bad_field() {
        let c = cmd(r#"{"sections":[{"kappa":10,"eps":0.01},{"kappa":-20}],"seq":4}"#, false, 2).unwrap();
        assert_eq!(
            (c.sections().len(), c.seq, c.section(0)),
            (2, 4, SectionCommand { kappa: [10.0, 0.0], eps: Some(0.01) })
        );
        assert_eq!(c.section(1), SectionCommand { kappa: [-20.0, 0.0], eps: None });
        let c = cmd(r#"{"sections":[{"kappa":[1,2]},{"kappa":[3,4],"eps":0.2}]}"#, true, 2).unwrap();
        assert_eq!(c.section(1).kappa, [3.0, 4.0]);
        // One section takes either form.
        assert_eq!(
            cmd(r#"{"sections":[{"kappa":5,"eps":0.1}]}"#, false, 1).unwrap(),
            cmd(r#"{"kappa":5,"eps":0.1}"#, false, 1).unwrap()
        );
        for (line, spatial, k, want) in [
            (r#"{"kappa":10}"#, false, 2, "this design has 2 sections"),
            (r#"{"sections":[{"kappa":10}]}"#, false, 2, "one entry per section of this design: 2, got 1"),
            (r#"{"sections":[{"kappa":1},{"kappa":2},{"kappa":3}]}"#, false, 2, "2, got 3"),
            (r#"{"sections":[{"kappa":1},{"kappa":[1,2]}]}"#, false, 2, "sections[1].kappa must be a number"),
            (r#"{"sections":[{"kappa":[1,2]},{"kappa":3}]}"#, true, 2, "sections[1].kappa must be an array"),
            (
                r#"{"sections":[{"kappa":[1,2]},{"kappa":[1,2,3]}]}"#,
                true,
                2,
                "sections[1].kappa must be [kappa_x, kappa_y] for this spatial design, got 3 values",
            ),
            (r#"{"sections":[{"kappa":[1,2]},{"kappa":[1,"a"]}]}"#, true, 2, "sections[1].kappa[1] must be a number"),
            (r#"{"sections":[{"kappa":1},{"eps":0.1}]}"#, false, 2, "missing field \"sections[1].kappa\""),
            (r#"{"sections":[{"kappa":1},{"kappa":1e307}]}"#, false, 2, "sections[1].kappa must be between"),
            (r#"{"sections":[{"kappa":1,"eps":1.5},{"kappa":1}]}"#, false, 2, "sections[0].eps must be at least"),
            (r#"{"sections":[{"kappa":1},{"kappa":1,"x":2}]}"#, false, 2, "unknown field \"sections[1].x\""),
            (r#"{"sections":[{"kappa":1},3]}"#, false, 2, "sections[1] must be an object"),
            (r#"{"sections":{"kappa":1}}"#, false, 2, "sections must be an array"),
            (r#"{"kappa":1,"sections":[{"kappa":1},{"kappa":2}]}"#, false, 2, "either \"sections\" or \"kappa\""),
        ] {
            let e = cmd(line, spatial, k).unwrap_err();
            assert!(e.contains(want), "{line}: {e}");
        }
    }

    #[test]
    fn tendon_space_commands_are_bounded_and_name_the_field() {
        let any = |s: &str| parse_any_command(&parse_object(s).unwrap(), true, 1, 4, &["type", "seq"]);
        let c = any(r#"{"type":"command","displacements":[0.001,0,-0.002,0],"seq":3}"#).unwrap();
        assert!(matches!(c.goal, Goal::Tendons(y) if y.len() == 4), "{c:?}");
        assert_eq!(c.seq, 3);
        assert!(c.is_finite());
        for (text, want) in [
            (r#"{"displacements":[0,0,0]}"#, "one value per tendon: 4, got 3"),
            (r#"{"displacements":[0,0,0,1.5]}"#, "displacements[3] must be between"),
            (r#"{"displacements":[0,0,"x",0]}"#, "displacements[2] must be a number"),
            (r#"{"displacements":[0,0,1e999,0]}"#, "not JSON"),
            (r#"{"displacements":5}"#, "must be an array of 4 numbers"),
            (r#"{"displacements":[0,0,0,0],"kappa":[1,0]}"#, "either \"displacements\" or \"kappa\""),
            (r#"{"displacements":[0,0,0,0],"x":1}"#, "unknown field"),
        ] {
            let e = match parse_object(text) {
                Ok(o) => parse_any_command(&o, true, 1, 4, &["type", "seq"]).unwrap_err().to_string(),
                Err(e) => e.to_string(),
            };
            assert!(e.contains(want), "{text}: {e}");
        }
    }

    /// A script time past a day (`1e300`, `1e12`: `play` and `track` would wait or simulate
    /// for ever) is refused naming its line; a day itself is a time.
    #[test]
    fn a_script_time_past_a_day_is_refused_naming_the_line() {
        let ok = "{\"t\": 0, \"kappa\": 1}\n{\"t\": 86400, \"kappa\": 2}\n";
        assert_eq!(parse_script(ok, false, 1, 3).unwrap().len(), 2);
        for late in ["1e300", "1e12", "86400.001", "-0.5"] {
            // Line 3, after a blank line 2.
            let text = format!("{{\"t\": 0, \"kappa\": 1}}\n\n{{\"t\": {late}, \"kappa\": 2}}\n");
            let e = parse_script(&text, false, 1, 3).unwrap_err();
            assert_eq!(e.line, 3, "{late}: {e}");
            assert!(e.to_string().contains("in [0, 86400] (a day)"), "{late}: {e}");
        }
    }
}
