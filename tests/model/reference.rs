//! The model against the independent reference implementation (tests/model/data/reference.jsonl,
//! numpy/scipy with HiGHS and NNLS; see tests/model/data/REFERENCE.md): 40 designs, planar and
//! spatial, 2 to 8 tendons, five commands each.

use serde_json::Value;
use tendon_teleop::ResolverKind;
use tendon_teleop::config::{ManipulatorConfig, Position, TendonConfig};
use tendon_teleop::model::filter::{FilterLimits, InputFilter};
use tendon_teleop::model::{Manipulator, Q, Resolver};

fn design(v: &Value) -> ManipulatorConfig {
    let tendons = v["tendons"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(i, t)| {
            TendonConfig::new(
                format!("t{i}"),
                serde_json::from_value::<Position>(t["position"].clone()).unwrap(),
                t["stiffness"].as_f64().unwrap(),
                t["length"].as_f64().unwrap(),
                i as u8 + 1,
            )
        })
        .collect();
    ManipulatorConfig::single(
        v["bending_stiffness"].as_f64().unwrap(),
        v["axial_stiffness"].as_f64().unwrap(),
        v["bending_length"].as_f64().unwrap(),
        v["axial_length"].as_f64().unwrap(),
        tendons,
    )
}

fn q_of(v: &Value, m: usize) -> Q {
    let eps = v["eps"].as_f64().unwrap();
    if m == 2 {
        Q::planar(v["kappa"].as_f64().unwrap(), eps)
    } else {
        Q::spatial(v["kappa"][0].as_f64().unwrap(), v["kappa"][1].as_f64().unwrap(), eps)
    }
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn close(a: f64, b: f64, scale: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * scale
}

struct Case {
    man: Manipulator,
    case: Value,
    line: usize,
}

fn cases() -> Vec<Case> {
    let text = include_str!("data/reference.jsonl");
    let mut out = Vec::new();
    for (line, l) in text.lines().enumerate() {
        let v: Value = serde_json::from_str(l).unwrap();
        let man = Manipulator::from_manipulator(&design(&v["design"]));
        for c in v["cases"].as_array().unwrap() {
            out.push(Case { man: man.clone(), case: c.clone(), line });
        }
    }
    assert_eq!(out.len(), 200, "40 designs x 5 cases");
    out
}

#[test]
fn filter_matches_reference() {
    // Reference tolerance for filter outputs: 1e-9 relative.
    for c in cases() {
        let f = InputFilter::new(&c.man, FilterLimits::NONE);
        let q_des = q_of(&c.case["command"], c.man.m);
        let want = q_of(&c.case["q"], c.man.m);
        let got = f.apply(&q_des, |_| 0.0).q;
        for r in 0..c.man.m {
            let scale = want.v[r].abs().max(1e-12);
            assert!(close(got.v[r], want.v[r], scale, 1e-9), "line {}: q {:?} != {:?}", c.line, got, want);
        }
    }
}

#[test]
fn minimax_matches_reference() {
    // Reference: max_tension 1e-9 relative; least-norm minimax tensions 1e-6 of max_tension.
    for c in cases() {
        let mut res = Resolver::new(ResolverKind::Minimax, &c.man, 0.0).unwrap();
        let q = q_of(&c.case["q"], c.man.m);
        let r = res.resolve(&c.man, &q, 0.0).unwrap();
        let mm = &c.case["minimax"];
        let z = mm["max_tension"].as_f64().unwrap();
        assert!(close(r.max_tension, z, z, 1e-9), "line {}: z* {} != {}", c.line, r.max_tension, z);
        let want = vec_of(&mm["tensions"]);
        for (i, (g, w)) in r.tensions.iter().zip(&want).enumerate() {
            assert!(close(*g, *w, z, 1e-6), "line {}: tau[{i}] {:?} != {:?}", c.line, &r.tensions[..], want);
        }
        let y = c.man.displacements(&q, &r.tensions);
        let y_ref = vec_of(&mm["displacements"]);
        let ys = y_ref.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (g, w) in y.iter().zip(&y_ref) {
            assert!(close(*g, *w, ys, 1e-6), "line {}: y {:?} != {:?}", c.line, &y[..], y_ref);
        }
    }
}

#[test]
fn min_norm_matches_reference() {
    // Reference tolerance: 1e-9 relative.
    for c in cases() {
        let mut res = Resolver::new(ResolverKind::MinNorm, &c.man, 0.0).unwrap();
        let q = q_of(&c.case["q"], c.man.m);
        let r = res.resolve(&c.man, &q, 0.0).unwrap();
        let want = vec_of(&c.case["min_norm"]["tensions"]);
        let s = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (g, w) in r.tensions.iter().zip(&want) {
            assert!(close(*g, *w, s, 1e-9), "line {}: {:?} != {:?}", c.line, &r.tensions[..], want);
        }
        let y = c.man.cm_tau(&r.tensions);
        let y_ref = vec_of(&c.case["min_norm"]["displacements"]);
        let ys = y_ref.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (g, w) in y.iter().zip(&y_ref) {
            assert!(close(*g, *w, ys, 1e-9), "line {}: y {:?} != {:?}", c.line, &y[..], y_ref);
        }
    }
}

#[test]
fn forward_with_slack_matches_reference() {
    // Reference tolerance: 1e-9 relative; slack = tension exactly zero.
    for c in cases() {
        let fw = &c.case["forward"];
        let y = vec_of(&fw["displacements"]);
        let got = c.man.forward(&y);
        let want = vec_of(&fw["tensions"]);
        let s = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (g, w) in got.tensions.iter().zip(&want) {
            assert!(close(*g, *w, s, 1e-9), "line {}: {:?} != {:?}", c.line, &got.tensions[..], want);
        }
        let slack: Vec<bool> = fw["slack"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
        assert_eq!(got.slack(), &slack[..], "line {}", c.line);
        let q = q_of(&fw["q"], c.man.m);
        for r in 0..c.man.m {
            assert!(close(got.q.v[r], q.v[r], q.v[r].abs().max(1e-9), 1e-9), "line {}: {:?} != {:?}", c.line, got.q, q);
        }
    }
}
