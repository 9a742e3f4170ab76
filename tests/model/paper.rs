//! The model against the numbers the paper's text gives: Fig. 12 (a)-(d) on the simulated
//! three-tendon design of Fig. 11, eq. (33), eq. (19).

use crate::common::{catheter, fig11, fig12d};
use tendon_teleop::ResolverKind;
use tendon_teleop::model::filter::ClipReason;
use tendon_teleop::model::{Manipulator, Model, Q, Resolver};

/// Fig. 11: Kb = 1e-4 N m^2, Ka = 100 N, tendons at +1 mm (extensor), 0, -1 mm (flexor).
fn fig11_manipulator() -> Manipulator {
    Manipulator::from_config(&fig11())
}

fn tensions(man: &Manipulator, kind: ResolverKind, kappa: f64, eps: f64) -> Vec<f64> {
    let mut r = Resolver::new(kind, man, 0.0).unwrap();
    r.resolve(man, &Q::planar(kappa, eps), 0.0).unwrap().tensions.to_vec()
}

#[test]
fn min_norm_extensor_crosses_zero_at_66_7() {
    // Fig. 12(a): equal tensions F/3 at kappa = 0; the extensor crosses zero at
    // kappa_0 = (2 mm) Ka eps / (3 Kb) = 200/3 = 66.67 1/m.
    let man = fig11_manipulator();
    let t0 = tensions(&man, ResolverKind::MinNorm, 0.0, 0.1);
    for t in &t0 {
        assert!((t - 10.0 / 3.0).abs() < 1e-12, "{t0:?}");
    }
    let a = tensions(&man, ResolverKind::MinNorm, 60.0, 0.1)[0];
    let b = tensions(&man, ResolverKind::MinNorm, 70.0, 0.1)[0];
    let crossing = 60.0 - a * 10.0 / (b - a);
    assert!((crossing - 200.0 / 3.0).abs() < 1e-9, "zero crossing at {crossing}");
    assert!(tensions(&man, ResolverKind::MinNorm, 80.0, 0.1)[0] < 0.0);
}

#[test]
fn minimax_is_the_piecewise_solution_of_fig_12b() {
    // Fig. 12(b), F = Ka eps = 10 N, M = Kb kappa / (1 mm): for M <= F/2 flexor = centre =
    // (F + M)/3, extensor = (F - 2M)/3; for M >= F/2 extensor = 0, flexor = M, centre = F - M.
    let man = fig11_manipulator();
    for k in 0..=100 {
        let kappa = k as f64;
        let (f, m) = (10.0, 1e-4 * kappa / 1e-3);
        let want = if m <= f / 2.0 { [(f - 2.0 * m) / 3.0, (f + m) / 3.0, (f + m) / 3.0] } else { [0.0, f - m, m] };
        let got = tensions(&man, ResolverKind::Minimax, kappa, 0.1);
        for i in 0..3 {
            assert!((got[i] - want[i]).abs() < 1e-12 * f, "kappa {kappa}: {got:?} != {want:?}");
            assert!(got[i] >= 0.0, "no tension is ever negative");
        }
    }
}

#[test]
fn unique_two_tendon_solution_of_fig_12c_is_above_minimax() {
    // Fig. 12(c): the two outer tendons alone: flexor (F + M)/2, extensor (F - M)/2,
    // whose maximum exceeds the three-tendon minimax for every kappa > 0.
    let mut cfg = fig11();
    cfg.manipulator.tendons.remove(1);
    cfg.validate().unwrap();
    let two = Manipulator::from_config(&cfg);
    let three = fig11_manipulator();
    for k in 1..100 {
        let kappa = k as f64;
        let (f, m) = (10.0, 1e-4 * kappa / 1e-3);
        let got = tensions(&two, ResolverKind::Unique, kappa, 0.1);
        assert!((got[0] - (f - m) / 2.0).abs() < 1e-12 * f && (got[1] - (f + m) / 2.0).abs() < 1e-12 * f, "{got:?}");
        let mm = tensions(&three, ResolverKind::Minimax, kappa, 0.1);
        let max3 = mm.iter().cloned().fold(0.0, f64::max);
        assert!(got[1] > max3, "kappa {kappa}: unique max {} <= minimax max {max3}", got[1]);
    }
}

#[test]
fn fourth_tendon_lowers_the_maximum_of_fig_12d() {
    // Fig. 12(d): a fourth tendon at 0.85 mm lowers the minimax maximum further wherever
    // the antagonists share the load (M < F/2, kappa < 50 1/m); beyond, the lone flexor
    // must carry M = Kb kappa / 1 mm whatever the other tendons do.
    let three = fig11_manipulator();
    let four = Manipulator::from_config(&fig12d());
    for k in 0..=100 {
        let kappa = k as f64;
        let max =
            |man: &Manipulator| tensions(man, ResolverKind::Minimax, kappa, 0.1).iter().cloned().fold(0.0, f64::max);
        let (m3, m4) = (max(&three), max(&four));
        if kappa < 50.0 {
            assert!(m4 < m3 - 1e-3, "kappa {kappa}: {m4} not below {m3}");
        } else {
            assert!((m4 - 1e-4 * kappa / 1e-3).abs() < 1e-9 && (m3 - m4).abs() < 1e-9, "kappa {kappa}: {m4} vs {m3}");
        }
    }
}

#[test]
fn eps_min_has_the_slope_of_eq_33() {
    // Eq. (33): eps_min(kappa) = (Kb / Ka) (1 / d_max) kappa; fig11: 1e-3 m, so eps_min(100) = 10 %.
    let cfg = fig11();
    let model = Model::from_config(&cfg, None).unwrap();
    assert!((model.man.eps_min_slope(1e-3) - 1e-3).abs() < 1e-15);
    for kappa in [-100.0, -37.5, 0.0, 12.0, 100.0] {
        let (lo, hi) = model.filter.eps_range([kappa, 0.0]).unwrap();
        assert!((lo - 1e-3 * f64::abs(kappa)).abs() < 1e-15, "eps_min({kappa}) = {lo}");
        assert!(hi.is_infinite(), "a centroid tendon lets eps rise freely (eq. 34)");
    }
    // The filter raises eps to eps_min: kappa = 50, eps = 1 % -> 5 %.
    let mut model = model;
    let s = model.solve(&Q::planar(50.0, 0.01)).unwrap();
    assert!((s.q.eps() - 0.05).abs() < 1e-15 && s.q.v[0] == 50.0, "{:?}", s.q);
    assert!(s.reasons.contains(ClipReason::EPS_RAISED));
    // Catheter: (4.58e-4 / 2281) / 1.5 mm.
    let cat = Manipulator::from_config(&catheter());
    let d_max = cat.d_max_towards([1.0, 0.0]).unwrap();
    assert!((d_max - 1.5e-3).abs() < 1e-15);
    assert!((cat.eps_min_slope(d_max) - 4.58e-4 / 2281.0 / 1.5e-3).abs() < 1e-18);
}

#[test]
fn neutral_axis_of_eq_19() {
    // Eq. (19): x_na = (Kb / Ka) / d; the strain fields (16) + (17) cancel there.
    let man = fig11_manipulator();
    assert!((man.neutral_axis(1e-3) - 1e-3).abs() < 1e-15);
    let cat = Manipulator::from_config(&catheter());
    let x = cat.neutral_axis(1.5e-3);
    assert!((x - 4.58e-4 / 2281.0 / 1.5e-3).abs() < 1e-18, "catheter x_na = {x}");
    let (kb, ka, d, t) = (4.58e-4, 2281.0, 1.5e-3, 3.0);
    // (16) eps_b(x) = (d / Kb) x T and (17) eps_a = T / Ka sum to zero at x = -x_na.
    let strain = |x: f64| d / kb * x * t + t / ka;
    assert!(strain(-x).abs() < 1e-12 * t / ka);
}

#[test]
fn filter_clips_as_eq_35() {
    // Eq. (35) on a design whose tendons all lie at d < 0: only kappa > 0 is producible.
    let mut cfg = fig11();
    cfg.manipulator.tendons[0].position = tendon_teleop::config::Position::Planar(-0.0005);
    cfg.manipulator.tendons[1].position = tendon_teleop::config::Position::Planar(-0.001);
    cfg.manipulator.tendons[2].position = tendon_teleop::config::Position::Planar(-0.002);
    cfg.validate().unwrap();
    let mut model = Model::from_config(&cfg, None).unwrap();
    let s = model.solve(&Q::planar(-40.0, 0.1)).unwrap();
    assert_eq!(s.q.v[0], 0.0, "no flexor on that side: kappa clipped to 0");
    assert!(s.reasons.contains(ClipReason::DIRECTION));
    // No antagonistic pair: eps lowered to the largest feasible, here 0 at kappa = 0.
    assert_eq!(s.q.eps(), 0.0);
    // kappa = 40: eps between Kb k/(Ka 2 mm) = 0.02 and Kb k/(Ka 0.5 mm) = 0.08.
    let s = model.solve(&Q::planar(40.0, 0.1)).unwrap();
    assert!((s.q.eps() - 0.08).abs() < 1e-14, "{:?}", s.q);
    assert!(s.reasons.contains(ClipReason::EPS_LOWERED));
    let s = model.solve(&Q::planar(40.0, 0.001)).unwrap();
    assert!((s.q.eps() - 0.02).abs() < 1e-14, "{:?}", s.q);
}

#[test]
fn max_tension_shortens_the_curvature() {
    // With a 6 N ceiling minimax at eps = 10 % reaches it where max(M, (F + M)/3) = 6 N:
    // M = 6 N, kappa = 60 1/m.
    let mut cfg = fig11();
    cfg.controller.max_tension = Some(6.0);
    let mut model = Model::from_config(&cfg, None).unwrap();
    let s = model.solve(&Q::planar(90.0, 0.1)).unwrap();
    assert!((s.q.v[0] - 60.0).abs() < 1e-9, "{:?}", s.q);
    assert!(s.max_tension <= 6.0 + 1e-9);
    assert!(s.reasons.contains(ClipReason::MAX_TENSION));
    let s = model.solve(&Q::planar(30.0, 0.1)).unwrap();
    assert!(!s.reasons.any() && s.q.v[0] == 30.0);
}

#[test]
fn min_norm_past_66_7_goes_slack_in_forward_kinematics() {
    // The point of Fig. 12: displacements from min-norm at kappa = 90 leave the extensor
    // slack, so the section reaches a curvature other than the command; minimax does not.
    let man = fig11_manipulator();
    let q = Q::planar(90.0, 0.1);
    let tau = tensions(&man, ResolverKind::MinNorm, 90.0, 0.1);
    let y = man.displacements(&q, &tau);
    let fw = man.forward(&y);
    assert_eq!(fw.slack(), &[true, false, false]);
    assert!((fw.q.v[0] - 90.0).abs() > 1.0, "measured kappa {} should differ", fw.q.v[0]);
    let tau = tensions(&man, ResolverKind::Minimax, 90.0, 0.1);
    let fw = man.forward(&man.displacements(&q, &tau));
    assert!((fw.q.v[0] - 90.0).abs() < 1e-9 && (fw.q.v[1] - 0.1).abs() < 1e-12, "{:?}", fw.q);
}

#[test]
fn counts_follow_spec_section_4() {
    // counts = round(direction y gear counts_per_rev / (2 pi r)): 1 mm on fig11's drives
    // is 0.001 * 116 * 4000 / (2 pi 0.004) = 18462.0 counts.
    let man = fig11_manipulator();
    assert_eq!(man.count(0, 0.001), 18462);
    assert_eq!(man.count(2, -0.001), -18462);
    assert!((man.displacement_of_count(1, 18462) - 0.001).abs() < 1e-7);
}
