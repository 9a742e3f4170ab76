//! The JSON a user sees, defined once: serde types of every message the command line, the
//! controller's telemetry and the server read or write (commands, q objects, `solve` and
//! `forward` lines, telemetry, `hello`, auth replies, errors, the feasible region, loop
//! figures), and the parsers of what users send, with errors that name the field.
//!
//! Field names here are the contract with the dashboard (`web/js/fields.js` reads the same
//! names, and its browser test fails when they drift). Imports run one way: this module uses
//! `model/` and `config` only; `model/`, `can/` and `sim/` never import it.

mod command;
mod messages;
mod output;
mod telemetry;

pub use command::{
    Command, EPS_RANGE, MAX_KAPPA, ParseError, ScriptError, ScriptLine, parse_command, parse_displacements,
    parse_object, parse_script,
};
pub use messages::{
    AuthReply, ErrorBody, ErrorMsg, FeasibilityDirection, FeasibilityLimits, Hello, LeaseLost, LoopReport,
    Percentiles as PercentilesJson, PlanarFeasibility, SpatialFeasibility, Stopped,
};
pub use output::{ForwardOutput, LineError, SolveLineError, SolveOutput, requested_resolver, solve_line, solve_object};
pub use telemetry::{CommandErrorJson, FaultJson, LoopJson, TelemetryJson};

use crate::model::Q;
use serde::Serialize;
use serde_json::Value;

/// q as JSON: planar `{"kappa": k, "eps": e}`, spatial `{"kappa": [kx, ky], "eps": e}`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QJson {
    /// Curvature [1/m]: a number (planar) or `[kappa_x, kappa_y]` (spatial).
    pub kappa: Value,
    /// Axial strain [-], compression positive.
    pub eps: f64,
}

impl From<&Q> for QJson {
    fn from(q: &Q) -> Self {
        let kappa = if q.m == 2 { Value::from(q.v[0]) } else { Value::from(vec![q.v[0], q.v[1]]) };
        QJson { kappa, eps: q.eps() }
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
