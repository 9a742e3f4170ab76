//! The JSON a user sees, defined once: serde types of every message the command line, the
//! controller's telemetry and the server read or write (commands, q objects, `solve` and
//! `forward` lines, telemetry, `hello`, auth replies, errors, the feasible region, loop
//! figures, the table of configuration keys), and the parsers of what users send, with
//! errors that name the field.
//!
//! Field names here are the contract with the dashboard (`web/js/fields.js` reads the same
//! names, and its browser test fails when they drift). Imports run one way: this module uses
//! `model/` and `config` only; `model/`, `can/` and `sim/` never import it.

mod command;
mod config_keys;
mod messages;
mod output;
pub mod schema;
mod sensor;
mod telemetry;

pub use command::{
    Command, EPS_RANGE, Goal, MAX_DISPLACEMENT, MAX_KAPPA, MAX_SCRIPT_T, MAX_TIP, ParseError, ScriptError, ScriptLine,
    SectionCommand, Sections, parse_any_command, parse_command, parse_displacements, parse_object, parse_script,
};
pub use config_keys::{ConfigKeys, KeyJson};
pub use messages::{
    AuthReply, ConfigSaved, DriveIdentity, DriveJson, Drives, ERROR_CODES, ErrorBody, ErrorMsg, Feasibility,
    FeasibilityDirection, FeasibilityLimits, HandoverReply, Hello, LeaseLost, LoopReport,
    Percentiles as PercentilesJson, PlanarFeasibility, RecordingCost, Ros2Cost, SectionFeasibility,
    SectionsFeasibility, SpatialFeasibility, Stopped, Workspace,
};
pub use output::{ForwardOutput, LineError, SolveLineError, SolveOutput, requested_resolver, solve_line, solve_object};
pub use sensor::parse_sensor;
pub use telemetry::{
    CommandErrorJson, FaultJson, LoopJson, RECORDING_STATES, RecordingBrief, SensorJson, TelemetryJson,
};

use crate::model::Q;
use schemars::JsonSchema;
use serde::Serialize;
use serde_json::Value;

/// One section's q as JSON: planar `{"kappa": k, "eps": e}`, spatial `{"kappa": [kx, ky], "eps": e}`.
#[derive(Clone, Debug, PartialEq, Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct SectionQJson {
    /// Curvature [1/m]: a number (planar) or `[kappa_x, kappa_y]` (spatial).
    #[schemars(schema_with = "kappa_schema")]
    pub kappa: Value,
    /// Axial strain [-], compression positive.
    pub eps: f64,
}

/// q as JSON: one section as [`SectionQJson`]; several as `{"sections": [...]}`, base first.
#[derive(Clone, Debug, PartialEq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum QJson {
    /// One section.
    One(SectionQJson),
    /// Several sections, base first.
    #[schemars(extend("additionalProperties" = false))]
    Sections {
        /// Each section's q.
        sections: Vec<SectionQJson>,
    },
}

impl From<&Q> for QJson {
    fn from(q: &Q) -> Self {
        let sm = q.sec_m();
        let one = |s: &Q| {
            let kappa = if sm == 2 { Value::from(s.v[0]) } else { Value::from(vec![s.v[0], s.v[1]]) };
            SectionQJson { kappa, eps: s.eps() }
        };
        if q.k <= 1 {
            QJson::One(one(q))
        } else {
            QJson::Sections { sections: (0..q.k).map(|j| one(&q.section(j, sm))).collect() }
        }
    }
}

/// A section's `kappa` \[1/m\] as a JSON Schema: a number (planar design) or
/// `[kappa_x, kappa_y]` (spatial), each component within [`MAX_KAPPA`].
pub fn kappa_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
    let component = schemars::json_schema!({"type": "number", "minimum": -MAX_KAPPA, "maximum": MAX_KAPPA});
    schemars::json_schema!({
        "oneOf": [
            component,
            {"type": "array", "items": component, "minItems": 2, "maxItems": 2},
        ]
    })
}

/// A section's `kappa` in the design's shape: `(kappa_x, Some(kappa_y))` of a spatial
/// `[kappa_x, kappa_y]`, `(kappa, None)` of a planar number (not yet checked as numbers);
/// else the error that says what it is instead. `name` is the field's full name.
pub(crate) fn kappa_values<'a>(
    kv: &'a Value,
    spatial: bool,
    name: &str,
) -> Result<(&'a Value, Option<&'a Value>), ParseError> {
    if !spatial {
        if kv.is_array() {
            return Err(ParseError::Invalid(format!("{name} must be a number [1/m]: this design is planar")));
        }
        return Ok((kv, None));
    }
    match kv.as_array() {
        Some(a) if a.len() == 2 => Ok((&a[0], Some(&a[1]))),
        Some(a) => Err(ParseError::Invalid(format!(
            "{name} must be [kappa_x, kappa_y] for this spatial design, got {} values",
            a.len()
        ))),
        None => Err(ParseError::Invalid(format!(
            "{name} must be an array [kappa_x, kappa_y] [1/m] for this spatial design, got {}",
            kind_of(kv)
        ))),
    }
}

/// What kind of JSON value `v` is, for error messages ("a string", "an array", ...).
pub fn kind_of(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn q_json_of_one_section_and_of_several() {
        let one = serde_json::to_value(QJson::from(&Q::planar(40.0, 0.1))).unwrap();
        assert_eq!(one, serde_json::json!({"kappa": 40.0, "eps": 0.1}));
        let mut q = Q::zeros_sections(2, 3);
        q.set_section(0, &Q::spatial(1.0, 2.0, 0.01));
        q.set_section(1, &Q::spatial(3.0, 4.0, 0.02));
        let two = serde_json::to_value(QJson::from(&q)).unwrap();
        assert_eq!(
            two,
            serde_json::json!({"sections": [{"kappa": [1.0, 2.0], "eps": 0.01}, {"kappa": [3.0, 4.0], "eps": 0.02}]})
        );
    }
}
