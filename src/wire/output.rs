//! What the offline tools write, one JSON line per input line: `solve` (and
//! `POST /api/solve`), `forward`, and the error line of a bad input.

use super::QJson;
use super::command::{ParseError, parse_command, parse_object};
use crate::config::ResolverKind;
use crate::model::{Model, Solution};
use schemars::JsonSchema;
use serde::Serialize;
use serde_json::{Map, Value};

/// The output of `solve` (and `POST /api/solve`) for one command.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "solve", extend("additionalProperties" = false))]
pub struct SolveOutput<'a> {
    /// The command as given (strain defaulted).
    pub q_des: QJson,
    /// The filtered configuration driven to (eq. 35).
    pub q: QJson,
    /// The filter changed the command.
    pub clipped: bool,
    /// Why: `max_curvature`, `producible`, `eps_min`, `max_tension`, ...
    pub clip: Vec<&'static str>,
    /// Tendon tensions \[N\].
    pub tensions: &'a [f64],
    /// The largest of them \[N\].
    pub max_tension: f64,
    /// Tendon displacements (eqs. 28-29) \[m\].
    pub displacements: &'a [f64],
    /// Motor targets \[counts\].
    pub counts: &'a [i32],
    /// The resolver's name.
    #[schemars(extend("enum" = ResolverKind::ALL.map(ResolverKind::name)))]
    pub resolver: &'static str,
}

impl<'a> SolveOutput<'a> {
    /// The JSON shape of a solution.
    pub fn new(s: &'a Solution, resolver: ResolverKind) -> Self {
        SolveOutput {
            q_des: (&s.q_des).into(),
            q: (&s.q).into(),
            clipped: s.reasons.any(),
            clip: s.reasons.names().collect(),
            tensions: &s.tensions,
            max_tension: s.max_tension,
            displacements: &s.displacements,
            counts: s.counts(),
            resolver: resolver.name(),
        }
    }
}

/// Why a `solve` line has no solution: a bad line, or a command the resolver cannot take.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolveLineError {
    /// The line is not a valid command.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// The resolver found no tensions.
    #[error("{0}")]
    Resolve(String),
}

/// Solve one JSON command line (`{"kappa": 80.0, "eps": 0.05}`) with `model`.
pub fn solve_line(model: &mut Model, line: &str) -> Result<Solution, SolveLineError> {
    solve_object(model, &parse_object(line)?, &[])
}

/// Solve a command object with `model`; `allowed` names the other keys the caller takes.
pub fn solve_object(model: &mut Model, obj: &Map<String, Value>, allowed: &[&str]) -> Result<Solution, SolveLineError> {
    let cmd = parse_command(obj, model.man.sec_m == 3, model.man.k, allowed)?;
    let q_des = cmd.q_des(model);
    model.solve(&q_des).map_err(|e| SolveLineError::Resolve(e.to_string()))
}

/// The resolver a command object asks for with `"resolver": "min-norm"`, if any.
pub fn requested_resolver(obj: &Map<String, Value>) -> Result<Option<ResolverKind>, ParseError> {
    match obj.get("resolver") {
        None | Some(Value::Null) => Ok(None),
        Some(Value::String(name)) => ResolverKind::from_name(name).map(Some).ok_or_else(|| {
            ParseError::Invalid(format!("unknown resolver {name:?}: expected minimax, min-norm, minimax-lp or unique"))
        }),
        Some(v) => Err(ParseError::Invalid(format!("resolver must be a string, got {}", super::kind_of(v)))),
    }
}

/// The output of `forward` for one displacement line.
#[derive(Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct ForwardOutput<'a> {
    /// The configuration the displacements produce.
    pub q: QJson,
    /// Tendon tensions \[N\], zero on slack tendons.
    pub tensions: &'a [f64],
    /// Which tendons are slack.
    pub slack: &'a [bool],
}

/// The line a bad input line gets: `{"error": "...", "line": N}`.
#[derive(Serialize)]
pub struct LineError<'a> {
    /// What is wrong.
    pub error: &'a str,
    /// The input line's number, from 1.
    pub line: usize,
}
