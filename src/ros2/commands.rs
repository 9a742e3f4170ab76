//! The command topics' messages as the operator's `command` objects: `servo_jp` as
//! `sections`, `servo_cp` as `tip`, `actuators/servo_jp` as `displacements`, so that each
//! passes the operator's parser, bounds and filter ([`crate::server::AppState::ros2_command`]).
//! A value that is not a finite number becomes JSON `null`, which the parser refuses.

use super::build::Names;
use super::msgs::{JointState, PoseStamped};
use serde_json::{Map, Value, json};

fn object(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(o) => o,
        _ => unreachable!("built as an object"),
    }
}

/// `names` given must be `expected`, in order (empty: positions in that order).
fn check_names(msg: &JointState, expected: &[String], what: &str) -> Result<(), String> {
    if !msg.name.is_empty() && msg.name != expected {
        let shown: Vec<&str> = msg.name.iter().take(16).map(|s| &s[..s.len().min(64)]).collect();
        return Err(format!("{what}: names must be empty or {expected:?} in that order, got {shown:?}"));
    }
    if msg.position.len() != expected.len() {
        return Err(format!("{what}: {} positions needed ({expected:?}), got {}", expected.len(), msg.position.len()));
    }
    Ok(())
}

/// `servo_jp`: q in `measured_js`'s order, as a `sections` command.
pub fn servo_jp(msg: &JointState, names: &Names, spatial: bool) -> Result<Map<String, Value>, String> {
    check_names(msg, &names.q, "servo_jp")?;
    let rows = if spatial { 3 } else { 2 };
    let sections: Vec<Value> = msg
        .position
        .chunks(rows)
        .map(|c| {
            let kappa = if spatial { json!([c[0], c[1]]) } else { json!(c[0]) };
            json!({ "kappa": kappa, "eps": c[rows - 1] })
        })
        .collect();
    Ok(object(json!({ "type": "command", "sections": sections })))
}

/// `actuators/servo_jp`: each tendon's displacement \[m\], as a `displacements` command.
pub fn actuators_servo_jp(msg: &JointState, names: &Names) -> Result<Map<String, Value>, String> {
    check_names(msg, &names.tendons, "actuators/servo_jp")?;
    Ok(object(json!({ "type": "command", "displacements": msg.position })))
}

/// `servo_cp`: the tip's target in the base frame (the orientation is ignored), as a `tip`
/// command; the frame must be the base's (or empty).
pub fn servo_cp(msg: &PoseStamped, names: &Names) -> Result<Map<String, Value>, String> {
    let frame = &msg.header.frame_id;
    if !frame.is_empty() && *frame != names.base {
        let shown: String = frame.chars().take(64).collect();
        return Err(format!("servo_cp: the frame must be {:?} (or empty), got {shown:?}", names.base));
    }
    let p = msg.pose.position;
    Ok(object(json!({ "type": "command", "tip": [p.x, p.y, p.z] })))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::wire::{Goal, parse_any_command};

    fn cfg(text: &str) -> Config {
        Config::from_toml_str(text).unwrap()
    }

    fn js(name: &[&str], position: &[f64]) -> JointState {
        JointState {
            name: name.iter().map(|s| s.to_string()).collect(),
            position: position.to_vec(),
            ..JointState::default()
        }
    }

    /// Each command topic's message parses as the operator's command of the same values;
    /// wrong names, counts, frames and values that are not numbers are refused.
    #[test]
    fn ros_commands_are_the_operators_commands() {
        let c = cfg(include_str!("../../config/two-section.toml"));
        let names = Names::of(&c);
        let spatial = c.is_spatial();
        let parse = |o: Map<String, Value>| {
            parse_any_command(&o, spatial, c.n_sections(), c.n_tendons(), &["type"]).map_err(|e| e.to_string())
        };
        let n = names.q.len();
        let q: Vec<f64> = (0..n).map(|i| if (i + 1) % 3 == 0 { 0.001 } else { i as f64 }).collect();
        let cmd = parse(servo_jp(&js(&[], &q), &names, spatial).unwrap()).unwrap();
        let Goal::Sections(s) = cmd.goal else { panic!("{cmd:?}") };
        assert_eq!(s.as_slice().len(), c.n_sections());
        assert_eq!(s.as_slice()[1].kappa, [3.0, 4.0]);
        assert_eq!(s.as_slice()[1].eps, Some(0.001));
        let named: Vec<&str> = names.q.iter().map(String::as_str).collect();
        assert!(servo_jp(&js(&named, &q), &names, spatial).is_ok());
        let mut wrong = named.clone();
        wrong.swap(0, 1);
        assert!(servo_jp(&js(&wrong, &q), &names, spatial).unwrap_err().contains("names must be"));
        assert!(servo_jp(&js(&[], &q[..n - 1]), &names, spatial).unwrap_err().contains("positions needed"));
        let mut bad = q.clone();
        bad[0] = f64::NAN;
        assert!(parse(servo_jp(&js(&[], &bad), &names, spatial).unwrap()).is_err(), "NaN is refused");
        bad[0] = 1e300;
        assert!(parse(servo_jp(&js(&[], &bad), &names, spatial).unwrap()).is_err(), "past the bound");

        let y: Vec<f64> = (0..c.n_tendons()).map(|i| i as f64 * 1e-4).collect();
        let cmd = parse(actuators_servo_jp(&js(&[], &y), &names).unwrap()).unwrap();
        let Goal::Tendons(t) = cmd.goal else { panic!("{cmd:?}") };
        assert_eq!(&t[..], &y[..]);
        bad = y.clone();
        bad[1] = f64::INFINITY;
        assert!(parse(actuators_servo_jp(&js(&[], &bad), &names).unwrap()).is_err());

        let mut p = PoseStamped::default();
        p.pose.position.z = 0.05;
        p.header.frame_id = names.base.clone();
        let cmd = parse(servo_cp(&p, &names).unwrap()).unwrap();
        assert_eq!(cmd.goal, Goal::Tip([0.0, 0.0, 0.05]));
        p.header.frame_id = "world".into();
        assert!(servo_cp(&p, &names).is_err());
        p.header.frame_id.clear();
        p.pose.position.x = 11.0;
        assert!(parse(servo_cp(&p, &names).unwrap()).is_err(), "past MAX_TIP");
    }
}
