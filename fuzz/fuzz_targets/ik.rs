//! The inverse kinematics (`model::ik`) on arbitrary finite tip targets from start
//! configurations within a command's bounds, through the input filter, on the design
//! the first byte picks: no panic, a finite result that is feasible, and at most the
//! documented 20 filter calls.
#![no_main]

#[path = "designs.rs"]
mod designs;

use libfuzzer_sys::fuzz_target;
use tendon_teleop::model::{IkOptions, Q, ik};
use tendon_teleop::wire::{EPS_RANGE, MAX_KAPPA};

/// The next finite f64 of `data` (8 bytes little-endian; a non-finite one is skipped).
fn finite(data: &mut &[u8]) -> Option<f64> {
    while data.len() >= 8 {
        let (head, rest) = data.split_at(8);
        *data = rest;
        let v = f64::from_le_bytes(head.try_into().expect("8 bytes"));
        if v.is_finite() {
            return Some(v);
        }
    }
    None
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, mut rest)) = data.split_first() else { return };
    let (_, mut model) = designs::pick(selector);
    let m = model.m();
    let mut raw = Q::zeros_sections(model.man.k, m / model.man.k);
    // Within what a command may carry (the IK starts from the filtered last command): each
    // curvature component within MAX_KAPPA, each strain within EPS_RANGE.
    let per = m / model.man.k;
    for i in 0..m {
        let Some(v) = finite(&mut rest) else { return };
        raw.v[i] =
            if i % per == per - 1 { v.clamp(EPS_RANGE.0, EPS_RANGE.1 - 1e-9) } else { v.clamp(-MAX_KAPPA, MAX_KAPPA) };
    }
    let mut target = [0.0; 3];
    for t in &mut target {
        let Some(v) = finite(&mut rest) else { return };
        *t = v;
    }
    let (start, _) = model.filter_q(&raw);
    assert!(start.as_slice().iter().all(|v| v.is_finite()), "the filter of {raw:?} gives {start:?}");
    let r = ik(&mut model, target, &start);
    let max = IkOptions::default().max_iter;
    assert!(r.iterations <= max, "{} filter calls, more than {max}: {target:?} from {start:?}", r.iterations);
    assert!(r.q.as_slice().iter().all(|v| v.is_finite()), "{r:?}: {target:?} from {start:?}");
    assert!(r.tip.iter().all(|v| v.is_finite()), "{r:?}: {target:?} from {start:?}");
    // The distance is finite unless it truly exceeds f64::MAX (a target near it).
    let representable = target.iter().all(|t| t.abs() <= 1e300);
    assert!(r.error >= 0.0 && (r.error.is_finite() || !representable), "{r:?}: {target:?} from {start:?}");
    assert_eq!(r.reached, r.error <= IkOptions::default().tol);
});
