//! `ik`: task-space targets over JSON lines. Each input line `{"tip": [x, y, z]}` [m, base
//! frame: z along the straight manipulator] gets the line `solve` prints for the
//! configuration the inverse kinematics ([`crate::model::tip::ik`]) finds, plus `"tip"` (the
//! tip it reaches) and `"tip_error"` (its distance from the target) \[m\]; a target out of
//! reach gets the nearest tip found and `"tip_unreachable"` in `"clip"`. Successive lines
//! warm-start from the previous line's configuration (the first from straight), so a path of
//! lines is a continuous motion. A bad line gets `{"error": "...", "line": N}` and the batch
//! goes on.

use super::offline::{lines, write_error};
use crate::model::{Model, Q, tip};
use crate::wire::{SolveOutput, kind_of, parse_object};
use serde::Serialize;
use serde_json::Value;
use std::io::{BufRead, Write};

/// Largest |coordinate| of a target \[m\]: far beyond any catheter, small enough that every
/// distance stays exact to well below the reach tolerance.
pub const MAX_TIP: f64 = 10.0;

/// One output line: `solve`'s, with the tip reached and its error.
#[derive(Serialize)]
pub struct IkOutput<'a> {
    /// What `solve` prints for the configuration found.
    #[serde(flatten)]
    pub solve: SolveOutput<'a>,
    /// The tip of that configuration \[m\].
    pub tip: [f64; 3],
    /// Its distance from the target \[m\].
    pub tip_error: f64,
}

/// The target of one line: `{"tip": [x, y, z]}`, three finite numbers within [`MAX_TIP`].
pub fn parse_tip(line: &str) -> Result<[f64; 3], String> {
    let obj = parse_object(line).map_err(|e| e.to_string())?;
    if let Some(k) = obj.keys().find(|k| k.as_str() != "tip") {
        return Err(format!("unknown field {k:?}: a line is {{\"tip\": [x, y, z]}} [m]"));
    }
    let Some(v) = obj.get("tip") else {
        return Err("missing field \"tip\": a line is {\"tip\": [x, y, z]} [m]".into());
    };
    let a = match v.as_array() {
        Some(a) if a.len() == 3 => a,
        _ => return Err(format!("tip must be an array of 3 numbers [x, y, z] [m], got {}", describe(v))),
    };
    let mut p = [0.0; 3];
    for (i, x) in a.iter().enumerate() {
        let Some(x) = x.as_f64() else {
            return Err(format!("tip[{i}] must be a number [m], got {}", kind_of(x)));
        };
        if !(x.is_finite() && x.abs() <= MAX_TIP) {
            return Err(format!("tip[{i}] must be within +-{MAX_TIP} m, got {x}"));
        }
        p[i] = x;
    }
    Ok(p)
}

fn describe(v: &Value) -> String {
    match v.as_array() {
        Some(a) => format!("{} values", a.len()),
        None => kind_of(v).to_string(),
    }
}

/// `ik`: one target per input line -> one result (or error) line each; blank lines are
/// skipped, line numbers count from 1.
pub fn run_ik(model: &mut Model, input: impl BufRead, out: &mut impl Write) -> std::io::Result<()> {
    let kind = model.resolver.kind();
    let mut q: Q = model.q_des([0.0, 0.0], None);
    lines(input, out, |text, n, out| {
        let target = match parse_tip(text) {
            Ok(t) => t,
            Err(e) => return write_error(out, &e, n),
        };
        let r = tip::ik(model, target, &q);
        match model.solve(&r.q) {
            Ok(mut s) => {
                s.reasons |= r.reasons();
                q = r.q;
                let line = IkOutput { solve: SolveOutput::new(&s, kind), tip: r.tip, tip_error: r.error };
                serde_json::to_writer(&mut *out, &line)?;
                out.write_all(b"\n")
            }
            Err(e) => write_error(out, &e.to_string(), n),
        }
    })
}
