//! The WebSocket message parser on arbitrary text: `parse_object`, then, as the server
//! dispatches it, `parse_any_command` (an operator's command) and `parse_sensor` (a shape
//! tracker's sample) for the design the first byte picks; an accepted command then goes
//! through the model as the control thread would take it (filter, resolver, displacements;
//! a tip target through the inverse kinematics), which must not panic and, when it
//! resolves, gives finite numbers. The same text as a `solve` line, a `forward` line and a
//! `play` script, which share the parsers.
#![no_main]

#[path = "designs.rs"]
mod designs;

use libfuzzer_sys::fuzz_target;
use tendon_teleop::model::{IkOptions, Q, ik};
use tendon_teleop::wire::{
    Goal, parse_any_command, parse_displacements, parse_object, parse_script, parse_sensor, solve_line,
};

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(rest) else { return };
    let (cfg, mut model) = designs::pick(selector);
    let (spatial, k, n) = (cfg.is_spatial(), cfg.n_sections(), cfg.n_tendons());
    let _ = parse_script(text, spatial, k, n);
    let _ = parse_displacements(text, n);
    if let Ok(s) = solve_line(&mut model, text) {
        assert!(s.tensions.iter().chain(s.displacements.iter()).all(|v| v.is_finite()), "{text:?}: {s:?}");
    }
    let Ok(obj) = parse_object(text) else { return };
    if let Ok((q, t)) = parse_sensor(&obj, spatial, k) {
        assert!(t.is_finite() && q.as_slice().iter().all(|v| v.is_finite()), "{text:?}: {q:?} at {t}");
        assert_eq!(q.m, model.m(), "{text:?}: the sample has the design's dimension");
    }
    let Ok(c) = parse_any_command(&obj, spatial, k, n, &["type", "seq"]) else { return };
    assert!(c.is_finite(), "{text:?}: {c:?}");
    if let Goal::Tendons(y) = &c.goal {
        assert_eq!(y.len(), n, "{text:?}: one displacement per tendon");
        if let Ok(s) = model.solve_displacements(y) {
            assert!(s.tensions.iter().all(|v| v.is_finite()), "{text:?}: {s:?}");
        }
    } else if let Goal::Tip(p) | Goal::TipDelta(p) = c.goal {
        let (start, _) = model.filter_q(&model.q_des([0.0; 2], None));
        let r = ik(&mut model, p, &start);
        assert!(r.q.as_slice().iter().all(|v| v.is_finite()), "{text:?}: {r:?}");
        let max = IkOptions::default().max_iter;
        assert!(r.iterations <= max, "{text:?}: {} filter calls, more than {max}", r.iterations);
    } else {
        let q_des: Q = c.q_des(&model);
        if let Ok(s) = model.solve(&q_des) {
            assert!(s.q.as_slice().iter().all(|v| v.is_finite()), "{text:?}: {s:?}");
            assert!(s.tensions.iter().chain(s.displacements.iter()).all(|v| v.is_finite()), "{text:?}: {s:?}");
        }
    }
});
