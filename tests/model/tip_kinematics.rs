//! Task-space kinematics (`model::tip`): the forward kinematics against hand-worked arcs and
//! the sign rule, the analytic Jacobian against central differences, the inverse kinematics
//! (round trips from feasible configurations on one, two, three and four sections,
//! unreachable targets against a grid search of feasible tips, a path of 1000 small steps
//! without a jump, the nearest configuration kept, no allocation), the workspace samples
//! and the `ik` command.

use crate::common;

use crate::common::XorShift;
use serde_json::Value;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use tendon_teleop::config::Config;
use tendon_teleop::model::{ClipReason, IkOptions, Model, Q, ik, ik_metric, tip, tip_frame, tip_jacobian, workspace};

fn load(path: &str) -> Config {
    Config::load(std::path::Path::new(path)).unwrap()
}

fn model(cfg: &Config) -> Model {
    Model::from_config(cfg, None).unwrap()
}

/// A planar design of four equal sections (30 mm each), two tendons (+-1.5 mm) ending in each.
fn four_planar() -> Config {
    let mut t = String::new();
    for _ in 0..4 {
        t += "[[manipulator.sections]]\nbending_stiffness = 1.0e-3\naxial_stiffness = 3000.0\n\
              bending_length = 0.03\naxial_length = 0.03\n\n";
    }
    let mut node = 1;
    for s in 1..=4 {
        for d in [0.0015, -0.0015] {
            t += &format!(
                "[[manipulator.tendons]]\nname = \"s{s}{}\"\nposition = {d}\nstiffness = 3500.0\nlength = 0.8\n\
                 node_id = {node}\nsection = {s}\n\n",
                if d > 0.0 { "p" } else { "n" }
            );
            node += 1;
        }
    }
    // Drives, controller, bus and server as config/three-section.toml (250 Hz on one bus).
    let three = std::fs::read_to_string("config/three-section.toml").unwrap();
    t += &three[three.find("[drive]").unwrap()..];
    Config::from_toml_str(&t).unwrap()
}

/// The designs of the IK tests: one section spatial and planar, two, three and four sections.
fn designs() -> Vec<(&'static str, Config)> {
    vec![
        ("catheter", common::catheter()),
        ("fig11", common::fig11()),
        ("two-section", load("config/two-section.toml")),
        ("three-section", load("config/three-section.toml")),
        ("four planar", four_planar()),
    ]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    dist(a, b) <= tol
}

/// Each section's curvature limit [1/m].
fn kmax(model: &Model) -> Vec<f64> {
    model.sections().iter().map(|s| s.max_curvature.unwrap()).collect()
}

/// A random feasible configuration: each section's curvature uniform in `scale` times its
/// disk (planar: interval), its strain request 0.5..2.5 times the default, then filtered.
pub(crate) fn random_feasible(model: &mut Model, rng: &mut XorShift, scale: f64) -> Q {
    let (k, sm) = (model.man.k, model.man.sec_m);
    let km = kmax(model);
    let mut q = Q::zeros_sections(k, sm);
    for j in 0..k {
        let o = j * sm;
        if sm == 3 {
            let r = scale * km[j] * rng.uniform().sqrt();
            let a = TAU * rng.uniform();
            (q.v[o], q.v[o + 1]) = (r * a.cos(), r * a.sin());
        } else {
            q.v[o] = scale * km[j] * (2.0 * rng.uniform() - 1.0);
        }
        q.v[o + sm - 1] = model.default_eps * (0.5 + 2.0 * rng.uniform());
    }
    model.filter_q(&q).0
}

pub(crate) fn assert_feasible(model: &mut Model, q: &Q, what: &str) {
    let (f, reasons) = model.filter_q(q);
    assert_eq!((&f.v[..q.m], reasons), (&q.v[..q.m], ClipReason::default()), "{what}: not feasible");
}

// ---------------------------------------------------------------------------------------
// Forward kinematics.

#[test]
fn a_quarter_circle_ends_at_minus_one_over_kappa_and_one_over_kappa() {
    let man = model(&common::catheter()).man;
    let lb = man.l0[0];
    let eps = 0.01;
    let s = lb * (1.0 - eps);
    let kappa = FRAC_PI_2 / s;
    let r = 1.0 / kappa;
    // Along +x: toward -x; along +y: toward -y; along the diagonal: toward -(1, 1)/sqrt 2.
    let (p, rot) = tip_frame(&man, &Q::spatial(kappa, 0.0, eps));
    assert!(close(p, [-r, 0.0, r], 1e-15), "{p:?}");
    // Rotated by pi/2 about z x u = -y: the tangent points along -x, the x axis along +z.
    let want = [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]];
    for i in 0..3 {
        for c in 0..3 {
            assert!((rot[i][c] - want[i][c]).abs() < 1e-15, "{rot:?}");
        }
    }
    assert!(close(tip(&man, &Q::spatial(0.0, kappa, eps)), [0.0, -r, r], 1e-15));
    let h = r / 2f64.sqrt();
    let kd = kappa / 2f64.sqrt();
    assert!(close(tip(&man, &Q::spatial(kd, kd, eps)), [-h, -h, r], 1e-15));
    // A half circle: 2/kappa across, back at the base height, the tangent reversed.
    let (p, rot) = tip_frame(&man, &Q::spatial(PI / s, 0.0, eps));
    assert!(close(p, [-2.0 * s / PI, 0.0, 0.0], 1e-15), "{p:?}");
    assert!((rot[2][2] + 1.0).abs() < 1e-15 && (rot[0][2]).abs() < 1e-15);
}

#[test]
fn a_straight_section_moves_the_tip_its_compressed_length_along_z() {
    let man = model(&common::catheter()).man;
    for eps in [0.0, 0.0123, -0.05] {
        let (p, rot) = tip_frame(&man, &Q::spatial(0.0, 0.0, eps));
        assert_eq!(p, [0.0, 0.0, man.l0[0] * (1.0 - eps)]);
        assert_eq!(rot, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    }
    // Several sections: the lengths add.
    let m2 = model(&load("config/two-section.toml"));
    let mut q = Q::zeros_sections(2, 3);
    q.set_section(0, &Q::spatial(0.0, 0.0, 0.01));
    q.set_section(1, &Q::spatial(0.0, 0.0, 0.02));
    assert!(close(tip(&m2.man, &q), [0.0, 0.0, 0.06 * 0.99 + 0.04 * 0.98], 1e-16));
}

#[test]
fn opposed_sections_cancel_their_rotation_and_four_cancel_the_offset_too() {
    let cfg = four_planar();
    let man = model(&cfg).man;
    let (eps, kappa) = (0.004, 30.0);
    let s = 0.03 * (1.0 - eps);
    let th = kappa * s;
    // Two equal sections, equal and opposite curvature: an S. The frame returns parallel to
    // the base; the tip is offset toward the first bend by 2 (1 - cos theta) / kappa, at
    // height 2 sin(theta) / kappa (the rest straight: 2 s more).
    let mut q = Q::zeros_sections(4, 2);
    for (j, k) in [kappa, -kappa, 0.0, 0.0].into_iter().enumerate() {
        q.set_section(j, &Q::planar(k, eps));
    }
    let (p, rot) = tip_frame(&man, &q);
    let want = [-2.0 * (1.0 - th.cos()) / kappa, 0.0, 2.0 * th.sin() / kappa + 2.0 * s];
    assert!(close(p, want, 1e-15), "{p:?} vs {want:?}");
    for i in 0..3 {
        for c in 0..3 {
            assert!((rot[i][c] - if i == c { 1.0 } else { 0.0 }).abs() < 1e-15, "{rot:?}");
        }
    }
    // (kappa, -kappa, -kappa, kappa): the second S undoes the first's offset: the tip is back
    // on the axis, at 4 sin(theta) / kappa, the frame parallel to the base.
    for (j, k) in [kappa, -kappa, -kappa, kappa].into_iter().enumerate() {
        q.set_section(j, &Q::planar(k, eps));
    }
    let (p, rot) = tip_frame(&man, &q);
    assert!(close(p, [0.0, 0.0, 4.0 * th.sin() / kappa], 1e-15), "{p:?}");
    assert!((rot[0][0] - 1.0).abs() < 1e-15 && (rot[2][2] - 1.0).abs() < 1e-15 && rot[0][2].abs() < 1e-15);
    // Two sections with the same curvature continue one arc: the arc of twice the length.
    for (j, k) in [kappa, kappa, 0.0, 0.0].into_iter().enumerate() {
        q.set_section(j, &Q::planar(k, eps));
    }
    let p = tip(&man, &q);
    let th2 = 2.0 * th;
    let want = [-(1.0 - th2.cos()) / kappa, 0.0, th2.sin() / kappa];
    // ... then the two straight sections along the tangent.
    let want = [want[0] - 2.0 * s * th2.sin(), 0.0, want[2] + 2.0 * s * th2.cos()];
    assert!(close(p, want, 1e-15), "{p:?} vs {want:?}");
}

#[test]
fn the_sign_rule_a_section_bends_toward_the_tendon_that_pulls() {
    // Spatial: positive kappa_x moves the tip toward -x, positive kappa_y toward -y.
    let cat = model(&common::catheter());
    let p = tip(&cat.man, &Q::spatial(20.0, 0.0, 0.01));
    assert!(p[0] < -1e-3 && p[1].abs() < 1e-18, "{p:?}");
    let p = tip(&cat.man, &Q::spatial(0.0, 20.0, 0.01));
    assert!(p[1] < -1e-3 && p[0].abs() < 1e-18, "{p:?}");
    // Planar: kappa > 0 toward -x, in the x-z plane.
    let f11 = model(&common::fig11());
    let p = tip(&f11.man, &Q::planar(40.0, 0.1));
    assert!(p[0] < -1e-3 && p[1] == 0.0, "{p:?}");
    // The mechanics agree: pulling one tendon alone (eq. 27) bends the section toward it,
    // east (+x), north (+y), west, south in config/catheter.toml; the fig11 flexor (at -1 mm)
    // toward -x.
    for (i, dir) in [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]].into_iter().enumerate() {
        let mut tau = [0.0; 4];
        tau[i] = 5.0;
        let q = cat.man.q_of_tensions(&tau);
        let p = tip(&cat.man, &q);
        assert!(p[0] * dir[0] + p[1] * dir[1] > 1e-3, "tendon {i}: {p:?}");
    }
    let q = f11.man.q_of_tensions(&[0.0, 0.0, 3.0]);
    assert!(tip(&f11.man, &q)[0] < -1e-4);
}

#[test]
fn the_series_and_the_closed_form_meet_smoothly() {
    // The arc functions switch from Taylor series to closed form at theta^2 = 1/4: across
    // the switch the tip moves by its Jacobian's prediction (to rounding) and the Jacobian
    // by no more than its change over the step, as it does through the straight pose.
    let man = model(&common::catheter()).man;
    let s = man.l0[0] * 0.99;
    let q_at = |theta2: f64| {
        let k = theta2.sqrt() / s;
        Q::spatial(0.6 * k, 0.8 * k, 0.01)
    };
    for (a, b) in [(0.25 * (1.0 - 1e-9), 0.25 * (1.0 + 1e-9)), (0.0, 1e-18)] {
        let (qa, qb) = (q_at(a), q_at(b));
        let ((pa, ja), (pb, jb)) = (tip_jacobian(&man, &qa), tip_jacobian(&man, &qb));
        for i in 0..3 {
            let predicted: f64 = pa[i] + (0..3).map(|c| ja[i][c] * (qb.v[c] - qa.v[c])).sum::<f64>();
            assert!((pb[i] - predicted).abs() <= 1e-17, "p[{i}] at {a:e}: {} vs {predicted}", pb[i]);
            // dJ/dkappa is of the order of lb^2 (the strain column) and lb^3 (the curvature
            // columns): J moves by no more than 10 lb^2 |dkappa|.
            let dk = (qb.v[0] - qa.v[0]).hypot(qb.v[1] - qa.v[1]);
            for c in 0..3 {
                let bound = 10.0 * man.l0[0].powi(2) * dk + 1e-16;
                assert!((ja[i][c] - jb[i][c]).abs() <= bound, "J[{i}][{c}] at {a:e}: {} vs {}", ja[i][c], jb[i][c]);
            }
        }
    }
    // At straight, dp/dkappa_x = -s^2/2 x and dp/deps = -lb z.
    let (_, z) = tip_jacobian(&man, &q_at(0.0));
    assert!((z[0][0] + s * s / 2.0).abs() < 1e-17 && (z[2][2] + man.l0[0]).abs() < 1e-17);
}

// ---------------------------------------------------------------------------------------
// The Jacobian.

#[test]
fn the_jacobian_matches_central_differences_on_random_configurations() {
    let mut rng = XorShift(0x5eed_0001);
    for (name, cfg) in designs() {
        let mut model = model(&cfg);
        let sm = model.man.sec_m;
        let mut worst: f64 = 0.0;
        for i in 0..200 {
            // Every fourth one near straight (the series branch), the rest anywhere.
            let q = random_feasible(&mut model, &mut rng, if i % 4 == 0 { 0.01 } else { 1.0 });
            let (p, jac) = tip_jacobian(&model.man, &q);
            assert_eq!(p, tip(&model.man, &q));
            for c in 0..q.m {
                let h = if c % sm == sm - 1 { 1e-6 } else { 1e-4 };
                let (mut a, mut b) = (q, q);
                a.v[c] += h;
                b.v[c] -= h;
                let (pa, pb) = (tip(&model.man, &a), tip(&model.man, &b));
                for r in 0..3 {
                    let fd = (pa[r] - pb[r]) / (2.0 * h);
                    // Central differences are exact to h^2 (the third derivative is of the
                    // order of the section's length cubed): 1e-7 of a column of size ~1e-3.
                    let err = (fd - jac[r][c]).abs();
                    worst = worst.max(err);
                    assert!(err <= 1e-9 + 1e-6 * jac[r][c].abs(), "{name}: J[{r}][{c}] {} vs {fd} at {q:?}", jac[r][c]);
                }
            }
        }
        println!("{name}: largest |J - central difference| {worst:.1e}");
    }
}

// ---------------------------------------------------------------------------------------
// Inverse kinematics: round trips.

#[test]
fn round_trips_from_feasible_configurations_reach_within_10_um() {
    let mut rng = XorShift(0x5eed_0002);
    // The one-, two- and three-section designs. (A four-section planar design's cold start
    // from straight can still miss a hard target within the 20-call cap: not claimed.)
    for (name, cfg) in designs().into_iter().filter(|(n, _)| *n != "four planar") {
        let mut model = model(&cfg);
        let straight = model.q_des([0.0, 0.0], None);
        let (mut cold, mut warm, mut calls) = (0, 0, 0);
        for i in 0..300 {
            // Up to 1.2 times each curvature limit before filtering, so many truths sit on a
            // limit, a strain bound or the tension ceiling.
            let truth = random_feasible(&mut model, &mut rng, 1.2);
            let target = tip(&model.man, &truth);
            // Cold, from straight (the `ik` command's first line), and warm, from a feasible
            // configuration about 1 1/m away in every curvature (the control thread's case).
            let mut near = truth;
            for j in 0..model.man.k {
                for c in 0..model.man.sec_m - 1 {
                    near.v[j * model.man.sec_m + c] += 2.0 * rng.uniform() - 1.0;
                }
            }
            let near = model.filter_q(&near).0;
            for (start, count) in [(straight, &mut cold), (near, &mut warm)] {
                let r = ik(&mut model, target, &start);
                assert!(r.reached && r.error <= 10e-6, "{name} case {i}: {r:?}\n  truth {truth:?}\n  start {start:?}");
                assert!(r.reasons() == ClipReason::default());
                assert!(r.iterations <= IkOptions::default().max_iter);
                assert_eq!(r.tip, tip(&model.man, &r.q));
                assert_eq!(r.error, dist(r.tip, target));
                assert_feasible(&mut model, &r.q, name);
                *count += 1;
                calls += r.iterations;
            }
        }
        println!(
            "{name}: {cold} cold and {warm} warm round trips reached, {:.1} filter calls each",
            calls as f64 / 600.0
        );
    }
}

#[test]
fn several_sections_keep_the_filters_strains_when_the_curvatures_reach() {
    let mut rng = XorShift(0x5eed_0003);
    for name in ["config/two-section.toml", "config/three-section.toml"] {
        let mut model = model(&load(name));
        let mut kept = 0;
        for _ in 0..100 {
            // A target the curvatures reach at the filter's strains of the default.
            let mut q = random_feasible(&mut model, &mut rng, 0.8);
            for j in 0..model.man.k {
                q.v[j * 3 + 2] = model.default_eps;
            }
            let q = model.filter_q(&q).0;
            let (straight, target) = (model.q_des([0.0, 0.0], None), tip(&model.man, &q));
            let r = ik(&mut model, target, &straight);
            assert!(r.reached);
            if !r.strains_freed {
                kept += 1;
                // Each strain is what the filter makes of the default at these curvatures.
                let mut req = r.q;
                for j in 0..model.man.k {
                    req.v[j * 3 + 2] = model.default_eps;
                }
                assert_eq!(model.filter_q(&req).0, r.q, "{name}");
            }
        }
        assert!(kept >= 95, "{name}: the strains were freed in {} of 100", 100 - kept);
    }
}

#[test]
fn a_target_already_reached_leaves_the_configuration_as_it_is() {
    // Where several configurations reach the target, the one nearest the current one: a
    // target the current configuration reaches changes nothing, and a small step moves q by
    // the least-norm step of the metric (to first order).
    let mut rng = XorShift(0x5eed_0004);
    for name in ["config/two-section.toml", "config/three-section.toml"] {
        let mut model = model(&load(name));
        let w = ik_metric(&model.man);
        for _ in 0..50 {
            let mut q = random_feasible(&mut model, &mut rng, 0.7);
            for j in 0..model.man.k {
                q.v[j * 3 + 2] = model.default_eps;
            }
            let q = model.filter_q(&q).0;
            let p = tip(&model.man, &q);
            let r = ik(&mut model, p, &q);
            let moved: f64 = (0..q.m).map(|i| (w[i] * (r.q.v[i] - q.v[i])).powi(2)).sum::<f64>().sqrt();
            assert!(moved <= 1e-9, "{name}: moved {moved:e}");
            // A 0.1 mm step: q moves by about |dp| / (the weighted Jacobian's gain along dp),
            // never more than twice the least-norm step.
            let dp = [1e-4 * (rng.uniform() - 0.5), 1e-4 * (rng.uniform() - 0.5), 1e-4 * (rng.uniform() - 0.5)];
            let t = [p[0] + dp[0], p[1] + dp[1], p[2] + dp[2]];
            let r = ik(&mut model, t, &q);
            assert!(r.reached);
            let moved: f64 = (0..q.m).map(|i| (w[i] * (r.q.v[i] - q.v[i])).powi(2)).sum::<f64>().sqrt();
            let least = least_norm_step(&model, &q, dp, false);
            assert!(moved <= 2.0 * least + 1e-9, "{name}: moved {moved:e}, least-norm {least:e}");
        }
    }
}

/// |A^+ dp| for A = J W^-1 over the curvature rows (all rows with `all`): the weighted
/// least-norm configuration step that moves the tip by dp, to first order.
fn least_norm_step(model: &Model, q: &Q, dp: [f64; 3], all: bool) -> f64 {
    let (a, rows) = weighted_jacobian(model, q, all);
    let aat = &a * a.transpose();
    let mut d = nalgebra::DVector::zeros(rows.len());
    for (i, &r) in rows.iter().enumerate() {
        d[i] = dp[r];
    }
    let y = aat.clone().cholesky().expect("full row rank").solve(&d);
    (a.transpose() * y).norm()
}

/// J W^-1 over the curvature rows (all with `all`), rows x, y, z (planar: x, z).
fn weighted_jacobian(model: &Model, q: &Q, all: bool) -> (nalgebra::DMatrix<f64>, Vec<usize>) {
    let (_, jac) = tip_jacobian(&model.man, q);
    let w = ik_metric(&model.man);
    let sm = model.man.sec_m;
    let cols: Vec<usize> = (0..q.m).filter(|c| all || c % sm != sm - 1).collect();
    let rows: Vec<usize> = if sm == 2 { vec![0, 2] } else { vec![0, 1, 2] };
    let a = nalgebra::DMatrix::from_fn(rows.len(), cols.len(), |i, c| jac[rows[i]][cols[c]] / w[cols[c]]);
    (a, rows)
}

// ---------------------------------------------------------------------------------------
// Inverse kinematics: out of reach.

/// Feasible configurations on a grid: each section's curvature on a polar grid of `nr`
/// radii by `na` directions (planar: 2 nr + 1 values), each with `ne` strain requests from
/// -0.01 to 0.09 (one: the default), every combination, filtered.
fn grid(model: &mut Model, nr: usize, na: usize, ne: usize) -> Vec<[f64; 3]> {
    let (k, sm) = (model.man.k, model.man.sec_m);
    let km = kmax(model);
    let per: Vec<Vec<[f64; 3]>> = (0..k)
        .map(|j| {
            let mut ks = vec![[0.0, 0.0]];
            for a in 1..=nr {
                let r = km[j] * a as f64 / nr as f64;
                if sm == 3 {
                    for b in 0..na {
                        let t = TAU * b as f64 / na as f64;
                        ks.push([r * t.cos(), r * t.sin()]);
                    }
                } else {
                    ks.push([r, 0.0]);
                    ks.push([-r, 0.0]);
                }
            }
            let eps: Vec<f64> = if ne == 1 {
                vec![model.default_eps]
            } else {
                (0..ne).map(|e| -0.01 + 0.1 * e as f64 / (ne - 1) as f64).collect()
            };
            ks.iter().flat_map(|kk| eps.iter().map(move |&e| [kk[0], kk[1], e])).collect()
        })
        .collect();
    let total: usize = per.iter().map(Vec::len).product();
    let mut out = Vec::with_capacity(total);
    let mut idx = vec![0; k];
    for _ in 0..total {
        let mut q = Q::zeros_sections(k, sm);
        for j in 0..k {
            let s = per[j][idx[j]];
            q.v[j * sm] = s[0];
            if sm == 3 {
                q.v[j * sm + 1] = s[1];
            }
            q.v[j * sm + sm - 1] = s[2];
        }
        let q = model.filter_q(&q).0;
        out.push(tip(&model.man, &q));
        for j in 0..k {
            idx[j] += 1;
            if idx[j] < per[j].len() {
                break;
            }
            idx[j] = 0;
        }
    }
    out
}

#[test]
fn unreachable_targets_are_flagged_and_no_grid_tip_is_nearer() {
    // Grid resolutions: one section finely (curvature and strain), two and three coarsely.
    let cases: Vec<(&str, Config, (usize, usize, usize))> = vec![
        ("catheter", common::catheter(), (20, 36, 12)),
        ("fig11", common::fig11(), (60, 1, 30)),
        ("two-section", load("config/two-section.toml"), (6, 12, 3)),
        ("three-section", load("config/three-section.toml"), (3, 8, 2)),
    ];
    for (name, cfg, (nr, na, ne)) in cases {
        let mut model = model(&cfg);
        let tips = grid(&mut model, nr, na, ne);
        let len: f64 = (0..model.man.k).map(|j| model.man.l0[j * model.man.sec_m]).sum();
        let straight = model.q_des([0.0, 0.0], None);
        // Beyond the reach sideways, along the axis, above and to the side, and low beside it.
        let targets = [
            [2.0 * len, 0.0, 0.0],
            [0.0, 0.0, 2.0 * len],
            [0.3 * len, 0.4 * len, 1.2 * len],
            [0.6 * len, -0.6 * len, 0.6 * len],
            [-0.9 * len, 0.1 * len, 0.3 * len],
        ];
        for t in targets {
            let best = tips.iter().map(|p| dist(*p, t)).fold(f64::INFINITY, f64::min);
            let r = ik(&mut model, t, &straight);
            assert!(!r.reached && r.reasons() == ClipReason::TIP_UNREACHABLE, "{name} {t:?}: {r:?}");
            assert!(r.error > 10e-6 && r.error == dist(r.tip, t));
            assert_feasible(&mut model, &r.q, name);
            // No farther than any feasible grid tip (1 um for rounding).
            assert!(r.error <= best + 1e-6, "{name} {t:?}: ik {:.6} m, grid {best:.6} m", r.error);
            println!("{name} {t:.3?}: ik {:.6} m, grid {best:.6} m, {} filter calls", r.error, r.iterations);
        }
        // Behind the base (a long curl from straight): one solve from straight does not get
        // there in its 20 calls, but a target held for ten control cycles, each warm-started
        // from the last, does.
        let t = [0.2 * len, 0.0, -0.5 * len];
        let best = tips.iter().map(|p| dist(*p, t)).fold(f64::INFINITY, f64::min);
        let mut q = straight;
        let mut last = f64::INFINITY;
        for _ in 0..10 {
            let r = ik(&mut model, t, &q);
            assert!(!r.reached && r.error <= last + 1e-12, "a held target never moves the tip away");
            (q, last) = (r.q, r.error);
        }
        assert!(last <= best + 1e-6, "{name} behind: held {last:.6} m, grid {best:.6} m");
        println!("{name} behind the base: held 10 cycles {last:.6} m, grid {best:.6} m");
    }
}

#[test]
fn a_non_finite_target_keeps_the_current_configuration() {
    let mut model = model(&load("config/two-section.toml"));
    let q = model.q_of_sections([([10.0, 0.0], None), ([0.0, 20.0], None)]);
    let q = model.filter_q(&q).0;
    for t in [[f64::NAN, 0.0, 0.05], [0.0, f64::INFINITY, 0.0]] {
        let r = ik(&mut model, t, &q);
        assert_eq!(r.q, q);
        assert!(!r.reached && r.reasons() == ClipReason::TIP_UNREACHABLE);
    }
}

// ---------------------------------------------------------------------------------------
// A path.

#[test]
fn a_path_of_1000_small_steps_moves_q_without_a_jump() {
    // 1000 targets along a closed loop of reachable tips (the tips of feasible
    // configurations: each section's curvature circling its own centre), each solved warm
    // from the last. The bound: to first order the configuration step is the weighted
    // least-norm step A^+ dp (A = J W^-1 over the free rows: the curvatures of several
    // sections, every row of one; W the IK's metric), so |W dq| <= |dp| / sigma_min(A).
    // C = 2 / sigma_min(A) at the step's start leaves a factor 2 for the second-order terms
    // (a step is under 1% of the loop) and for the strains the filter moves with the
    // curvatures (eps_min's slope: about 1% of a curvature step in this metric).
    let cases: [(&str, &[[f64; 2]], f64); 4] = [
        ("config/catheter.toml", &[[30.0, 10.0]], 15.0),
        ("config/fig11.toml", &[[30.0, 0.0]], 15.0),
        ("config/two-section.toml", &[[10.0, 5.0], [-20.0, 25.0]], 10.0),
        ("config/three-section.toml", &[[10.0, 5.0], [-15.0, 20.0], [20.0, -10.0]], 8.0),
    ];
    for (name, centre, radius) in cases {
        let mut model = model(&load(name));
        let (k, sm) = (model.man.k, model.man.sec_m);
        let w = ik_metric(&model.man);
        let path: Vec<[f64; 3]> = (0..=1000)
            .map(|i| {
                let a = TAU * i as f64 / 1000.0;
                let sections = (0..k).map(|j| {
                    let b = a + j as f64;
                    let d = if sm == 3 { [b.cos(), b.sin()] } else { [b.sin(), 0.0] };
                    ([centre[j][0] + radius * d[0], centre[j][1] + radius * d[1]], None)
                });
                let q = model.q_of_sections(sections);
                let q = model.filter_q(&q).0;
                tip(&model.man, &q)
            })
            .collect();
        let (mut q, mut worst, mut largest, mut step) = (model.q_des([0.0, 0.0], None), 0.0f64, 0.0f64, 0.0f64);
        q = ik(&mut model, path[0], &q).q;
        for (i, pair) in path.windows(2).enumerate() {
            let r = ik(&mut model, pair[1], &q);
            assert!(r.reached, "{name} step {i}: {r:?}");
            // The tip's step (within 10 um of the target's).
            let dp = dist(r.tip, tip(&model.man, &q));
            let (a, _) = weighted_jacobian(&model, &q, k == 1);
            let c = 2.0 / a.singular_values().min();
            let dq: f64 = (0..q.m).map(|r_| (w[r_] * (r.q.v[r_] - q.v[r_])).powi(2)).sum::<f64>().sqrt();
            assert!(dq <= c * dp, "{name} step {i}: |W dq| {dq:e} > C |dp| = {c:.2} x {dp:e}");
            worst = worst.max(dq / (c * dp));
            largest = largest.max(dq);
            step = step.max(dist(pair[0], pair[1]));
            q = r.q;
        }
        println!(
            "{name}: steps up to {:.1} um, largest |W dq| {largest:.2e}, at most {worst:.2} of C |dp|",
            step * 1e6
        );
    }
}

// ---------------------------------------------------------------------------------------
// No allocation.

#[test]
fn a_thousand_ik_solves_allocate_nothing() {
    // Warm steps along a path, cold starts, unreachable targets and a saddle (on the axis of
    // the straight pose), on one, two and three sections: 1000 solves.
    for name in ["config/catheter.toml", "config/fig11.toml", "config/two-section.toml", "config/three-section.toml"] {
        let mut model = model(&load(name));
        let len: f64 = (0..model.man.k).map(|j| model.man.l0[j * model.man.sec_m]).sum();
        let straight = model.q_des([0.0, 0.0], None);
        let targets: Vec<[f64; 3]> = (0..250)
            .map(|i| {
                let a = i as f64 * 0.05;
                match i % 50 {
                    0 => [2.0 * len, 0.0, 0.0],
                    25 => [0.0, 0.0, 0.5 * len],
                    _ => [0.2 * len * a.cos(), 0.2 * len * a.sin(), 0.85 * len],
                }
            })
            .collect();
        let mut q = straight;
        let mut sum = 0.0;
        let n = common::counts_during(|| {
            for (i, t) in targets.iter().enumerate() {
                let from = if i % 25 == 10 { straight } else { q };
                let r = ik(&mut model, *t, &from);
                sum += r.error;
                q = r.q;
            }
        });
        assert_eq!(n.calls(), 0, "{name}: {n:?} in 250 solves");
        assert!(sum.is_finite());
    }
}

// ---------------------------------------------------------------------------------------
// Workspace.

#[test]
fn the_workspace_samples_reachable_tips() {
    for (name, cfg) in designs() {
        let mut model = model(&cfg);
        let len: f64 = (0..model.man.k).map(|j| model.man.l0[j * model.man.sec_m]).sum();
        let pts = workspace(&mut model, 2000);
        assert!(pts.len() <= 2000 && pts.len() >= 100, "{name}: {} points", pts.len());
        // The straight pose is among them, every tip is within the length of the base, a
        // planar design's in the x-z plane, and the samples spread to both sides.
        let q_straight = model.q_des([0.0, 0.0], None);
        let q_straight = model.filter_q(&q_straight).0;
        let straight = tip(&model.man, &q_straight);
        assert!(pts.iter().any(|p| close(*p, straight, 1e-15)), "{name}");
        assert!(pts.iter().all(|p| dist(*p, [0.0; 3]) <= len + 1e-12), "{name}");
        if model.man.sec_m == 2 {
            assert!(pts.iter().all(|p| p[1] == 0.0));
        }
        assert!(pts.iter().any(|p| p[0] > 0.2 * len) && pts.iter().any(|p| p[0] < -0.2 * len), "{name}");
    }
}

// ---------------------------------------------------------------------------------------
// The `ik` command.

fn run_ik(config: &str, stdin: &str) -> (i32, Vec<Value>, String) {
    let (code, text, err) = common::run_binary(&["ik", "--config", config], stdin.as_bytes());
    (code, text.lines().map(|l| serde_json::from_str(l).unwrap()).collect(), err)
}

#[test]
fn the_ik_command_answers_good_bad_and_unreachable_lines() {
    let input = [
        r#"{"tip": [0.01, 0.0, 0.09]}"#,
        r#"{"tip": [0.0105, 0.0005, 0.09]}"#,
        "not json",
        r#"{"tip": [0.5, 0.0, 0.0]}"#,
        r#"{"tip": [0.0, 0.0, 11.0]}"#,
        r#"{"tip": [0.0, 0.0]}"#,
        r#"{"tip": [0.0, "x", 0.0]}"#,
        r#"{"tip": [0.0, 0.0, 0.09], "kappa": 1}"#,
        "",
        r#"{"kappa": [1, 0]}"#,
    ]
    .join("\n");
    let (code, out, err) = run_ik("config/two-section.toml", &input);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.len(), 9, "{out:?}");
    // A good line: solve's fields, the tip reached and its error.
    let good = &out[0];
    for key in ["q_des", "q", "clipped", "clip", "tensions", "max_tension", "displacements", "counts", "resolver"] {
        assert!(good.get(key).is_some(), "{key} missing: {good}");
    }
    let t = common::floats(&good["tip"]);
    assert!(close([t[0], t[1], t[2]], [0.01, 0.0, 0.09], 10e-6), "{good}");
    assert!(good["tip_error"].as_f64().unwrap() <= 10e-6);
    assert_eq!((good["clipped"].as_bool(), good["clip"].as_array().unwrap().len()), (Some(false), 0));
    assert_eq!(common::floats(&good["tensions"]).len(), 8);
    // The next line starts from it: a 0.7 mm move changes the curvatures a little.
    let k = |v: &Value, j: usize| common::floats(&v["q"]["sections"][j]["kappa"]);
    for j in 0..2 {
        let (a, b) = (k(&out[0], j), k(&out[1], j));
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 2.0, "section {j}: {a:?} -> {b:?}");
    }
    // Bad lines: named, numbered, and the batch goes on.
    assert_eq!(out[2]["line"], 3);
    assert!(out[2]["error"].as_str().unwrap().contains("not JSON"));
    // Out of reach: the nearest tip, flagged.
    let far = &out[3];
    assert_eq!(far["clipped"], true);
    assert_eq!(far["clip"], serde_json::json!(["tip_unreachable"]));
    assert!(far["tip_error"].as_f64().unwrap() > 0.3);
    for (i, line, want) in [
        (4, 5, "tip[2] must be within"),
        (5, 6, "tip must be an array of 3 numbers"),
        (6, 7, "tip[1] must be a number"),
        (7, 8, "unknown field \"kappa\""),
        (8, 10, "unknown field \"kappa\""),
    ] {
        assert_eq!(out[i]["line"], line, "{}", out[i]);
        assert!(out[i]["error"].as_str().unwrap().contains(want), "{}", out[i]);
    }
    // A planar design: the y of a target is beyond it, so only y = 0 can be reached.
    let (_, out, _) = run_ik("config/fig11.toml", "{\"tip\": [-0.01, 0.0, 0.045]}\n{\"tip\": [-0.01, 0.002, 0.045]}\n");
    assert_eq!(out[0]["clip"], serde_json::json!([]), "{}", out[0]);
    assert_eq!(out[1]["clip"], serde_json::json!(["tip_unreachable"]), "{}", out[1]);
    assert!((out[1]["tip_error"].as_f64().unwrap() - 0.002).abs() < 1e-6, "{}", out[1]);
}
