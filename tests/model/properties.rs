//! Property tests over random designs (proptest): planar and spatial, 2 to 8 tendons,
//! 10 000 designs in all, some snapped to a coarse grid so that duplicate, centred and
//! collinear tendons (the degenerate faces of minimax) occur often.
//!
//! - exact `minimax` reaches clarabel's `minimax-lp` optimum within 1e-7 relative (plus ten
//!   times the LP's own relative residual: see `check_minimax`), with D tau = Km q to 1e-9
//!   and tau >= min_tension;
//! - forward(inverse(q)) = q_clip;
//! - forward kinematics with slack equals a brute-force search over slack sets (n <= 6).

use proptest::prelude::*;
use tendon_teleop::ResolverKind;
use tendon_teleop::config::{ManipulatorConfig, Position, TendonConfig};
use tendon_teleop::model::filter::{FilterLimits, InputFilter};
use tendon_teleop::model::{Manipulator, Q, Resolver};

#[derive(Debug, Clone)]
struct Design {
    man: Manipulator,
    /// Commands: curvature vector and eps.
    commands: Vec<([f64; 2], f64)>,
    lo: f64,
}

fn tendon(i: usize, position: Position, stiffness: f64, length: f64) -> TendonConfig {
    TendonConfig::new(format!("t{i}"), position, stiffness, length, i as u8 + 1)
}

fn full_rank(pos: &[[f64; 2]], spatial: bool) -> bool {
    if !spatial {
        return pos.iter().any(|p| (p[0] - pos[0][0]).abs() > 1e-5);
    }
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            for k in j + 1..pos.len() {
                let (a, b, c) = (pos[i], pos[j], pos[k]);
                let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                if cross.abs() > 1e-8 {
                    return true;
                }
            }
        }
    }
    false
}

fn design(spatial: bool) -> impl Strategy<Value = Design> {
    let n_range = if spatial { 3..=8usize } else { 2..=8usize };
    (
        n_range,
        proptest::collection::vec((-2.0e-3..2.0e-3f64, -2.0e-3..2.0e-3f64, 500.0..20000.0f64, 0.2..1.5f64), 8),
        (1e-5..1e-3f64, 50.0..3000.0f64, 0.02..0.1f64, 0.02..1.0f64),
        any::<bool>(),
        prop_oneof![3 => Just(0.0), 1 => 0.0..1.0f64],
        proptest::collection::vec((-150.0..150.0f64, -150.0..150.0f64, 0.0..0.3f64), 3),
    )
        .prop_filter_map("D must have full row rank", move |(n, ts, (kb, ka, lb, la), snap, lo, cmds)| {
            let q = |x: f64| if snap { (x / 5e-4).round() * 5e-4 } else { x };
            let pos: Vec<[f64; 2]> = ts[..n].iter().map(|t| [q(t.0), if spatial { q(t.1) } else { 0.0 }]).collect();
            if !full_rank(&pos, spatial) {
                return None;
            }
            let tendons = pos
                .iter()
                .zip(&ts)
                .enumerate()
                .map(|(i, (p, t))| {
                    tendon(i, if spatial { Position::Spatial(*p) } else { Position::Planar(p[0]) }, t.2, t.3)
                })
                .collect();
            let mc = ManipulatorConfig::single(kb, ka, lb, la, tendons);
            let commands = cmds.iter().map(|c| ([c.0, if spatial { c.1 } else { 0.0 }], c.2)).collect();
            Some(Design { man: Manipulator::from_manipulator(&mc), commands, lo })
        })
}

fn q_of(man: &Manipulator, k: [f64; 2], eps: f64) -> Q {
    if man.m == 2 { Q::planar(k[0], eps) } else { Q::spatial(k[0], k[1], eps) }
}

fn check_minimax(d: &Design) -> Result<(), TestCaseError> {
    let man = &d.man;
    let limits = FilterLimits { max_curvature: None, min_tension: d.lo, max_tension: None };
    let filter = InputFilter::new(man, limits);
    let mut exact = Resolver::new(ResolverKind::Minimax, man, d.lo).unwrap();
    let mut lp = Resolver::new(ResolverKind::MinimaxLp, man, d.lo).unwrap();
    for &(k, eps) in &d.commands {
        let q = filter.apply(&q_of(man, k, eps), |_| 0.0).q;
        let a = exact.resolve(man, &q, d.lo).map_err(|e| {
            TestCaseError::fail(format!(
                "minimax: {e} at {q:?}, positions {:?}, km {:?}, lo {}",
                &man.positions[..man.n],
                man.km,
                d.lo
            ))
        })?;
        let b = lp.resolve(man, &q, d.lo).map_err(|e| TestCaseError::fail(format!("lp: {e} at {q:?}")))?;
        let z = b.max_tension;
        // The LP meets D tau = Km q only to its feasibility tolerance, and where the feasible
        // set is nearly a point (every tendon on one side, the command at the edge) its
        // optimum moves by about as much: one such case, found once in 100 000, had the LP
        // 7.5e-8 (relative) infeasible and 1.1e-7 below the exact z*, whose tensions are
        // exact (all on the innermost tendon, the only feasible distribution). So the
        // bound widens by ten times the LP's own relative residual, nothing on a well-posed
        // design (1e-10 and below).
        let w = man.km_q(&q);
        let wmax = (0..man.m).map(|r| w[r].abs()).fold(1e-300, f64::max);
        let lp_dt = man.d_tau(&b.tensions);
        let lp_res = (0..man.m).map(|r| (lp_dt[r] - w[r]).abs()).fold(0.0, f64::max) / wmax;
        prop_assert!(
            (a.max_tension - z).abs() <= 1e-7 * z.abs().max(1e-6) + 10.0 * lp_res * z.abs(),
            "z* {} != LP {} at {:?} (LP residual {:e} relative)",
            a.max_tension,
            z,
            q,
            lp_res
        );
        let dt = man.d_tau(&a.tensions);
        let scale = (0..man.m).map(|r| w[r].abs()).fold(a.max_tension * 1e-3, f64::max);
        for r in 0..man.m {
            prop_assert!((dt[r] - w[r]).abs() <= 1e-9 * scale, "D tau {:?} != Km q {:?}", dt, w);
        }
        prop_assert!(a.tensions.iter().all(|t| *t >= d.lo), "tau {:?} below {}", &a.tensions[..], d.lo);
        prop_assert!(a.tensions.max() <= a.max_tension * (1.0 + 1e-12), "max tau above z*");
        // forward(inverse(q)) = q_clip: minimax tensions are >= 0.
        let y = man.displacements(&q, &a.tensions);
        let f = man.forward(&y);
        // Curvature components on the scale of |kappa|, strain on its own.
        for r in 0..man.m {
            // Rounding in Kb kappa = -sum p_i tau_i is relative to the moments that cancel.
            let moments: f64 = (0..man.n).map(|i| man.positions[i][0].hypot(man.positions[i][1]) * a.tensions[i]).sum();
            let s =
                if r == man.m - 1 { q.eps().abs().max(1e-6) } else { q.kappa_norm().max(moments / man.km[0]).max(1.0) };
            prop_assert!((f.q.v[r] - q.v[r]).abs() <= 1e-8 * s, "forward {:?} != q {:?}", f.q, q);
        }
    }
    Ok(())
}

/// The LCP by exhaustive search over which tendons carry tension.
fn brute_force_forward(man: &Manipulator, y: &[f64]) -> Vec<f64> {
    // Every candidate slack set, scored by its worst violation of tau >= 0 and
    // Cm tau - y >= 0 (relative); the LCP's unique solution is the one that violates nothing.
    let n = man.n;
    let ys = y.iter().fold(1e-12f64, |a, v| a.max(v.abs()));
    let mut best: Option<(f64, Vec<f64>)> = None;
    for mask in 0u32..(1 << n) {
        let idx: Vec<usize> = (0..n).filter(|i| mask & (1 << i) != 0).collect();
        let k = idx.len();
        let a = nalgebra::DMatrix::from_fn(k, k, |i, j| man.cm[idx[i]][idx[j]]);
        let b = nalgebra::DVector::from_fn(k, |i, _| y[idx[i]]);
        let x = if k == 0 { nalgebra::DVector::zeros(0) } else { a.cholesky().unwrap().solve(&b) };
        let mut tau = vec![0.0; n];
        for (i, &j) in idx.iter().enumerate() {
            tau[j] = x[i];
        }
        let cmax = (0..n).map(|i| man.cm[i][i]).fold(0.0, f64::max);
        let mut worst: f64 = 0.0;
        for i in 0..n {
            worst = worst.max(-tau[i] * cmax / ys);
            let w: f64 = (0..n).map(|j| man.cm[i][j] * tau[j]).sum::<f64>() - y[i];
            worst = worst.max(-w / ys);
        }
        if best.as_ref().is_none_or(|(b, _)| worst < *b) {
            best = Some((worst, tau));
        }
    }
    let (worst, tau) = best.unwrap();
    assert!(worst < 1e-9, "the LCP with SPD Cm always has a solution (best violation {worst})");
    tau
}

fn check_forward(d: &Design, ys: &[f64]) -> Result<(), TestCaseError> {
    let man = &d.man;
    if man.n > 6 {
        return Ok(());
    }
    let y: Vec<f64> = ys[..man.n].to_vec();
    let got = man.forward(&y);
    let want = brute_force_forward(man, &y);
    let s = want.iter().fold(1e-9f64, |a, v| a.max(v.abs()));
    for (g, w) in got.tensions.iter().zip(&want) {
        prop_assert!(
            (g - w).abs() <= 1e-9 * s,
            "forward {:?} != brute force {:?} for y {:?}",
            &got.tensions[..],
            want,
            y
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 5000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn planar_designs(d in design(false), ys in proptest::collection::vec(-0.01..0.02f64, 8)) {
        check_minimax(&d)?;
        check_forward(&d, &ys)?;
    }

    #[test]
    fn spatial_designs(d in design(true), ys in proptest::collection::vec(-0.01..0.02f64, 8)) {
        check_minimax(&d)?;
        check_forward(&d, &ys)?;
    }
}

/// The filter (35) with a tension ceiling is continuous and monotone in the commanded
/// strain, over random designs: at a fixed commanded curvature the filtered curvature does
/// not depend on eps at all (so a large eps never straightens the section), the filtered eps
/// never decreases as the command's grows, small changes of the command give small changes
/// of q, and q resolves within the ceiling.
fn check_filter_continuity(d: &Design, hi: f64) -> Result<(), TestCaseError> {
    let man = &d.man;
    let limits = FilterLimits { max_curvature: None, min_tension: d.lo, max_tension: Some(d.lo + hi) };
    let hi = d.lo + hi;
    let filter = InputFilter::new(man, limits);
    let mut inner = Resolver::new(ResolverKind::Minimax, man, d.lo).unwrap();
    let mut res = Resolver::new(ResolverKind::Minimax, man, d.lo).unwrap();
    let mut apply = |k: [f64; 2], e: f64| filter.apply(&q_of(man, k, e), |q| inner.peak(man, q, d.lo)).q;
    // Strains from below eps_min past anything feasible: 0.99, 1.6 (past zero length), 4.3e14.
    let strains = [-0.5, 0.0, 0.02, 0.1, 0.3, 0.99, 1.6, 1e3, 4.3e14, 1e300];
    // A ceiling the design cannot meet even straight (a random floor and off-centre tendons
    // can need more than `hi` at zero curvature) has no feasible point to clip to: skip it.
    let straight = apply([0.0, 0.0], -0.5);
    prop_assume!(res.peak(man, &straight, d.lo) <= hi * (1.0 + 1e-9));
    for &(k, e) in &d.commands {
        let qs: Vec<Q> = strains.iter().map(|&e| apply(k, e)).collect();
        let k0 = qs[0].kappa();
        let scale_k = k0[0].hypot(k0[1]).max(1e-6);
        for (q, e) in qs.iter().zip(strains) {
            let kq = q.kappa();
            // Exactly the same curvature at every strain (the curvature search never reads
            // eps); 1e-12 relative covers nothing but rounding.
            prop_assert!(
                (kq[0] - k0[0]).hypot(kq[1] - k0[1]) <= 1e-12 * scale_k,
                "kappa {kq:?} at eps {e} != {k0:?} at eps -0.5 (command {k:?})"
            );
            prop_assert!(q.eps().is_finite(), "eps {} at eps_des {e}", q.eps());
            let z = res.peak(man, q, d.lo);
            // Within the ceiling, to the filter's own tolerance (bisection ends 1e-12 relative).
            prop_assert!(z <= hi * (1.0 + 1e-9), "peak {z} > ceiling {hi} at {q:?} (eps_des {e})");
        }
        for w in qs.windows(2) {
            // Non-decreasing, up to the bisection's resolution of the interval's end (48
            // halvings of at most n hi / Ka, here below 1e-9 relative).
            let tol = 1e-9 * w[0].eps().abs().max(1e-6);
            prop_assert!(w[1].eps() >= w[0].eps() - tol, "eps went down: {:?} -> {:?}", w[0], w[1]);
        }
        // Continuity: a command changed by 1e-9 (relative) moves q by at most 1e-5 relative,
        // a Lipschitz bound of 1e4 on the scale of the command (the design's own slopes,
        // eps_min's Kb / (Ka d) and the ceiling's boundary, are far below it).
        let q = apply(k, e);
        let dk = 1e-9 * k[0].hypot(k[1]).max(1.0);
        for (kk, ee) in [([k[0] + dk, k[1]], e), ([k[0], k[1] - dk], e), (k, e + 1e-9)] {
            let p = apply(kk, ee);
            let sk = q.kappa_norm().max(1.0);
            let (a, b) = (p.kappa(), q.kappa());
            prop_assert!((a[0] - b[0]).hypot(a[1] - b[1]) <= 1e-5 * sk, "kappa jumps: {q:?} -> {p:?}");
            prop_assert!((p.eps() - q.eps()).abs() <= 1e-5 * q.eps().abs().max(1e-2), "eps jumps: {q:?} -> {p:?}");
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 150, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn filter_is_continuous_and_monotone_in_eps_planar(d in design(false), hi in 1.0..200.0f64) {
        check_filter_continuity(&d, hi)?;
    }

    #[test]
    fn filter_is_continuous_and_monotone_in_eps_spatial(d in design(true), hi in 1.0..200.0f64) {
        check_filter_continuity(&d, hi)?;
    }
}

/// The case proptest found once in 100 000: every tendon on one side, the command at the
/// edge of what they can hold, so the only feasible tensions put everything on the
/// innermost tendon. The exact minimax finds them exactly; the LP is off by its own
/// feasibility tolerance (7.5e-8 relative) and its optimum 1.1e-7 below, which the bound
/// of `check_minimax` now allows for and no more.
#[test]
fn a_feasible_set_of_one_point_exact_minimax_is_exact_and_the_lp_within_its_tolerance() {
    let xs = [0.0015, 0.002, 0.001, 0.0015, 0.0005];
    let tendons = xs.iter().enumerate().map(|(i, x)| tendon(i, Position::Planar(*x), 1000.0, 0.4)).collect();
    let mc = ManipulatorConfig::single(2.2797267947624983e-5, 50.0, 0.02, 0.02, tendons);
    let man = Manipulator::from_manipulator(&mc);
    let filter = InputFilter::new(&man, FilterLimits { max_curvature: None, min_tension: 0.0, max_tension: None });
    let q = filter.apply(&Q::planar(-0.015046861168441169, 0.20802785091947965), |_| 0.0).q;
    let a = Resolver::new(ResolverKind::Minimax, &man, 0.0).unwrap().resolve(&man, &q, 0.0).unwrap();
    let w = man.km_q(&q);
    // All on tendon 5 (x = 0.5 mm): sum x tau / sum tau = Kb kappa / Ka eps = 0.5 mm.
    assert_eq!(&a.tensions[..4], &[0.0; 4]);
    assert_eq!(a.tensions[4], w[1]);
    assert_eq!(a.max_tension, w[1]);
    let d = Design { man: man.clone(), commands: vec![([-0.015046861168441169, 0.0], 0.20802785091947965)], lo: 0.0 };
    check_minimax(&d).unwrap();
}
