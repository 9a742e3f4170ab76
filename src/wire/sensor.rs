//! What a shape sensor client sends on the WebSocket: `{"type": "sensor", "q": {...},
//! "t": 12.5}`, a tracker's measured configuration at its own time `t` [s].
//!
//! `q` has the shape telemetry gives q ([`super::QJson`]): one section planar
//! `{"kappa": K, "eps": E}`, spatial `{"kappa": [kx, ky], "eps": E}`; several sections
//! `{"sections": [{"kappa": ..., "eps": ...}, ...]}`, base first, one entry per section
//! (a one-section design also takes the sections form with one entry, as commands do).
//! Unlike a command, every section's `eps` is required: a measurement has no default.
//! Numbers obey the command bounds ([`super::MAX_KAPPA`] per curvature component,
//! [`super::EPS_RANGE`] for the strain); `t` is a finite number >= 0. Errors name the
//! field (`q.sections[1].kappa[0]`). The controller's own gate then judges the sample's
//! plausibility; this parser only refuses what is malformed.

use super::command::{curvature, finite};
use super::{EPS_RANGE, ParseError, kappa_values, kind_of};
use crate::model::{Q, S_MAX};
use serde_json::{Map, Value};

/// The keys a sensor message has (`type` is the dispatcher's, not checked here).
const KEYS: [&str; 3] = ["type", "q", "t"];

/// Parse a sensor message (an object from [`super::parse_object`], which has refused
/// repeated keys) for a design of `k` sections, planar or `spatial`: its q and `t` \[s\].
pub fn parse_sensor(obj: &Map<String, Value>, spatial: bool, k: usize) -> Result<(Q, f64), ParseError> {
    if let Some(key) = obj.keys().find(|key| !KEYS.contains(&key.as_str())) {
        return Err(ParseError::UnknownField(key.clone()));
    }
    let qv = obj.get("q").ok_or(ParseError::Missing("q"))?;
    let tv = obj.get("t").ok_or(ParseError::Missing("t"))?;
    let t = finite(tv, "t", "s")?;
    if t < 0.0 {
        return Err(ParseError::Invalid(format!("t must be a time >= 0 [s], got {t}")));
    }
    let Some(q) = qv.as_object() else {
        return Err(ParseError::Invalid(format!("q must be an object, got {}", kind_of(qv))));
    };
    let sec_m = if spatial { 3 } else { 2 };
    if !(1..=S_MAX).contains(&k) {
        return Err(ParseError::Invalid(format!("a design of {k} sections takes no sensor samples")));
    }
    let mut out = Q::zeros_sections(k, sec_m);
    let Some(list) = q.get("sections") else {
        if k > 1 {
            return Err(ParseError::Invalid(format!(
                "q must be {{\"sections\": [{{\"kappa\": ..., \"eps\": ...}}, ...]}} for this design of {k} \
                 sections, base first"
            )));
        }
        out.set_section(0, &section(q, spatial, "q.")?);
        return Ok((out, t));
    };
    if let Some(key) = q.keys().find(|key| *key != "sections") {
        return Err(if key == "kappa" || key == "eps" {
            ParseError::Invalid(format!("q gives either \"sections\" or \"{key}\", not both"))
        } else {
            ParseError::UnknownField(format!("q.{key}"))
        });
    }
    let Some(list) = list.as_array() else {
        return Err(ParseError::Invalid(format!("q.sections must be an array, got {}", kind_of(list))));
    };
    if list.len() != k {
        return Err(ParseError::Invalid(format!(
            "q.sections must have one entry per section of this design: {k}, got {}",
            list.len()
        )));
    }
    for (j, entry) in list.iter().enumerate() {
        let Some(o) = entry.as_object() else {
            return Err(ParseError::Invalid(format!("q.sections[{j}] must be an object, got {}", kind_of(entry))));
        };
        out.set_section(j, &section(o, spatial, &format!("q.sections[{j}]."))?);
    }
    Ok((out, t))
}

/// One section's `{"kappa": ..., "eps": ...}`, its fields named with `prefix`.
fn section(o: &Map<String, Value>, spatial: bool, prefix: &str) -> Result<Q, ParseError> {
    let name = |f: &str| format!("{prefix}{f}");
    if let Some(key) = o.keys().find(|key| *key != "kappa" && *key != "eps") {
        return Err(ParseError::UnknownField(name(key)));
    }
    let missing = |f: &str| ParseError::Invalid(format!("missing field \"{}\"", name(f)));
    let kv = o.get("kappa").ok_or_else(|| missing("kappa"))?;
    let ev = o.get("eps").ok_or_else(|| missing("eps"))?;
    let eps = finite(ev, &name("eps"), "-")?;
    let (lo, hi) = EPS_RANGE;
    if !(lo..hi).contains(&eps) {
        return Err(ParseError::Invalid(format!(
            "{} must be at least {lo} and below {hi} [-] (1 = compressed to zero length), got {eps}",
            name("eps")
        )));
    }
    match kappa_values(kv, spatial, &name("kappa"))? {
        (kx, Some(ky)) => Ok(Q::spatial(curvature(kx, &name("kappa[0]"))?, curvature(ky, &name("kappa[1]"))?, eps)),
        (kv, None) => Ok(Q::planar(curvature(kv, &name("kappa"))?, eps)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{QJson, parse_object};

    fn parse(s: &str, spatial: bool, k: usize) -> Result<(Q, f64), String> {
        parse_sensor(&parse_object(s).map_err(|e| e.to_string())?, spatial, k).map_err(|e| e.to_string())
    }

    fn err(s: &str, spatial: bool, k: usize) -> String {
        parse(s, spatial, k).expect_err(s)
    }

    #[test]
    fn takes_the_shape_telemetry_gives_q() {
        let (q, t) = parse(r#"{"type":"sensor","q":{"kappa":40.5,"eps":0.01},"t":12.5}"#, false, 1).unwrap();
        assert_eq!((q, t), (Q::planar(40.5, 0.01), 12.5));
        let (q, t) = parse(r#"{"type":"sensor","q":{"kappa":[1,-2],"eps":0},"t":0}"#, true, 1).unwrap();
        assert_eq!((q, t), (Q::spatial(1.0, -2.0, 0.0), 0.0));
        // One section also takes the sections form, as a command does.
        let (q, _) = parse(r#"{"q":{"sections":[{"kappa":3,"eps":0.1}]},"t":1}"#, false, 1).unwrap();
        assert_eq!(q, Q::planar(3.0, 0.1));
        let (q, _) =
            parse(r#"{"q":{"sections":[{"kappa":[1,2],"eps":0.01},{"kappa":[3,4],"eps":0.02}]},"t":1}"#, true, 2)
                .unwrap();
        let mut want = Q::zeros_sections(2, 3);
        want.set_section(0, &Q::spatial(1.0, 2.0, 0.01));
        want.set_section(1, &Q::spatial(3.0, 4.0, 0.02));
        assert_eq!(q, want);
        // Round trip: telemetry's own q JSON parses back to the same q.
        let text = serde_json::json!({"type": "sensor", "q": QJson::from(&want), "t": 3.25}).to_string();
        assert_eq!(parse(&text, true, 2).unwrap(), (want, 3.25));
        // The bounds themselves are taken (MAX_KAPPA inclusive, EPS_RANGE half-open).
        assert_eq!(parse(r#"{"q":{"kappa":-1e6,"eps":-1},"t":0}"#, false, 1).unwrap().0, Q::planar(-1e6, -1.0));
    }

    #[test]
    fn refuses_a_wrong_shape_naming_the_field() {
        for (line, spatial, k, want) in [
            (
                r#"{"q":{"kappa":[1,2],"eps":0},"t":0}"#,
                false,
                1,
                "q.kappa must be a number [1/m]: this design is planar",
            ),
            (r#"{"q":{"kappa":1,"eps":0},"t":0}"#, true, 1, "q.kappa must be an array [kappa_x, kappa_y]"),
            (r#"{"q":{"kappa":[1,2,3],"eps":0},"t":0}"#, true, 1, "q.kappa must be [kappa_x, kappa_y]"),
            (r#"{"q":{"kappa":1,"eps":0},"t":0}"#, false, 2, "for this design of 2 sections"),
            (
                r#"{"q":{"sections":[{"kappa":1,"eps":0}]},"t":0}"#,
                false,
                2,
                "one entry per section of this design: 2, got 1",
            ),
            (
                r#"{"q":{"sections":[{"kappa":1,"eps":0},{"kappa":[1,2],"eps":0}]},"t":0}"#,
                false,
                2,
                "q.sections[1].kappa must be a number",
            ),
            (r#"{"q":{"sections":[{"kappa":1,"eps":0},3]},"t":0}"#, false, 2, "q.sections[1] must be an object"),
            (r#"{"q":{"sections":{"kappa":1}},"t":0}"#, false, 2, "q.sections must be an array"),
            (r#"{"q":{"kappa":1,"sections":[]},"t":0}"#, false, 2, "either \"sections\" or \"kappa\""),
            (r#"{"q":[1,0],"t":0}"#, false, 1, "q must be an object, got an array"),
            (r#"{"q":{"kappa":1},"t":0}"#, false, 1, "missing field \"q.eps\""),
            (r#"{"q":{"eps":0},"t":0}"#, false, 1, "missing field \"q.kappa\""),
            (
                r#"{"q":{"sections":[{"kappa":1,"eps":0},{"kappa":1}]},"t":0}"#,
                false,
                2,
                "missing field \"q.sections[1].eps\"",
            ),
            (r#"{"t":0}"#, false, 1, "missing field \"q\""),
            (r#"{"q":{"kappa":1,"eps":0}}"#, false, 1, "missing field \"t\""),
        ] {
            let e = err(line, spatial, k);
            assert!(e.contains(want), "{line}: {e}");
        }
    }

    #[test]
    fn refuses_numbers_out_of_bounds_and_unknown_or_repeated_keys() {
        for (line, spatial, k, want) in [
            (r#"{"q":{"kappa":1e307,"eps":0},"t":0}"#, false, 1, "q.kappa must be between"),
            (r#"{"q":{"kappa":[0,-1.000001e6],"eps":0},"t":0}"#, true, 1, "q.kappa[1] must be between"),
            (r#"{"q":{"kappa":"1","eps":0},"t":0}"#, false, 1, "q.kappa must be a number [1/m], got a string"),
            (r#"{"q":{"kappa":[null,0],"eps":0},"t":0}"#, true, 1, "q.kappa[0] must be a number [1/m], got null"),
            (r#"{"q":{"kappa":1,"eps":1},"t":0}"#, false, 1, "q.eps must be at least -1 and below 1"),
            (r#"{"q":{"kappa":1,"eps":-1.5},"t":0}"#, false, 1, "q.eps must be at least"),
            (
                r#"{"q":{"sections":[{"kappa":1,"eps":0},{"kappa":1,"eps":2}]},"t":0}"#,
                false,
                2,
                "q.sections[1].eps must be",
            ),
            (r#"{"q":{"kappa":1,"eps":0},"t":-0.001}"#, false, 1, "t must be a time >= 0 [s]"),
            (r#"{"q":{"kappa":1,"eps":0},"t":"now"}"#, false, 1, "t must be a number [s], got a string"),
            (r#"{"q":{"kappa":1,"eps":0},"t":0,"seq":1}"#, false, 1, "unknown field \"seq\""),
            (r#"{"q":{"kappa":1,"eps":0,"x":1},"t":0}"#, false, 1, "unknown field \"q.x\""),
            (r#"{"q":{"sections":[{"kappa":1,"eps":0}],"x":1},"t":0}"#, false, 1, "unknown field \"q.x\""),
            (
                r#"{"q":{"sections":[{"kappa":1,"eps":0},{"kappa":1,"eps":0,"y":0}]},"t":0}"#,
                false,
                2,
                "unknown field \"q.sections[1].y\"",
            ),
            (r#"{"q":{"kappa":1,"eps":0,"kappa":2},"t":0}"#, false, 1, "duplicate field \"kappa\""),
            (r#"{"q":{"kappa":1,"eps":0},"t":0,"t":1}"#, false, 1, "duplicate field \"t\""),
            // 1e999 is no finite number: the JSON text itself is refused.
            (r#"{"q":{"kappa":1e999,"eps":0},"t":0}"#, false, 1, "not JSON"),
        ] {
            let e = err(line, spatial, k);
            assert!(e.contains(want), "{line}: {e}");
        }
        // A non-finite value built in memory (serde_json holds none: it becomes null).
        let mut obj = parse_object(r#"{"q":{"kappa":1,"eps":0},"t":0}"#).unwrap();
        obj.insert("t".into(), Value::from(f64::INFINITY));
        assert_eq!(parse_sensor(&obj, false, 1).unwrap_err().to_string(), "t must be a number [s], got null");
    }
}
