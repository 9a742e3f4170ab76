//! The minimax LP (38)-(39): the paper's Fig. 12(b), a spatial design, infeasible commands
//! and many in-place updates of one solver.
//!
//! Fixture: the paper's simulated three-tendon section (Fig. 11): tendons at d = +1 mm, 0,
//! -1 mm from the neutral axis, Kb = 1e-4 N m^2, Ka = 100 N. Planar D column i is
//! [-d_i, 1], w = Km q = [Kb kappa, Ka eps]. Optima are checked against an independent exact
//! value: the LP dual, max w^T lambda subject to sum_i max(0, d_i^T lambda) <= 1, whose
//! optimum lies on a ray where m - 1 of the d_i^T lambda vanish.

use crate::common;

use tendon_teleop::model::lp::{LpError, MinimaxLp};

/// Bending stiffness Kb [N m^2] (paper Fig. 11).
const KB: f64 = 1e-4;
/// Axial stiffness Ka [N] (paper Fig. 11).
const KA: f64 = 100.0;
/// Tendon offsets d [m] (paper Fig. 11).
const D_OFFSETS: [f64; 3] = [1e-3, 0.0, -1e-3];

/// Planar D columns [-d_i, 1] of the paper's three-tendon section.
fn planar_cols() -> Vec<[f64; 3]> {
    D_OFFSETS.iter().map(|&d| [-d, 1.0, 0.0]).collect()
}

/// Spatial D columns [y_i, -x_i, 1] for tendons at radius `r` [m] and angles `deg`.
fn spatial_cols(r: f64, deg: &[f64]) -> Vec<[f64; 3]> {
    deg.iter()
        .map(|a| {
            let (s, c) = a.to_radians().sin_cos();
            [r * s, -r * c, 1.0]
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// D tau for the first `m` rows.
fn d_times(cols: &[[f64; 3]], m: usize, tau: &[f64]) -> Vec<f64> {
    (0..m).map(|r| cols.iter().zip(tau).map(|(c, t)| c[r] * t).sum()).collect()
}

/// Exact z* for a feasible w with floor `lo`, from the LP dual's vertex rays.
fn exact_z(cols: &[[f64; 3]], m: usize, w: &[f64], lo: f64) -> f64 {
    // Shift out the floor: tau = lo + t, t >= 0, D t = w - lo D 1, z = lo + z'.
    let ones = vec![1.0; cols.len()];
    let d1 = d_times(cols, m, &ones);
    let w: Vec<f64> = w.iter().zip(&d1).map(|(wi, di)| wi - lo * di).collect();
    let mut rays: Vec<Vec<f64>> = Vec::new();
    if m == 2 {
        for c in cols {
            rays.push(vec![-c[1], c[0]]);
        }
    } else {
        for (i, a) in cols.iter().enumerate() {
            for b in &cols[i + 1..] {
                rays.push(vec![a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]);
            }
        }
    }
    let mut best = 0.0_f64;
    for ray in rays {
        for sign in [1.0, -1.0] {
            let u: Vec<f64> = ray.iter().map(|v| sign * v).collect();
            let gauge: f64 = cols.iter().map(|c| dot(&c[..m], &u).max(0.0)).sum();
            let scale = u.iter().map(|v| v.abs()).fold(0.0, f64::max);
            if gauge > 1e-12 * scale {
                best = best.max(dot(&w, &u) / gauge);
            }
        }
    }
    lo + best
}

/// Asserts D tau = w to 1e-8 relative to max(|w|, 1), lo <= tau <= z and z = max tau.
fn assert_consistent(cols: &[[f64; 3]], m: usize, w: &[f64], lo: f64, tau: &[f64], z: f64) {
    let dt = d_times(cols, m, tau);
    let wmax = w.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for (a, b) in dt.iter().zip(w) {
        assert!((a - b).abs() <= 1e-8 * wmax.max(1.0), "D tau = {dt:?} but w = {w:?}");
    }
    // The bounds hold exactly (MinimaxLp projects the rounding onto them).
    for &t in tau {
        assert!(t >= lo && t <= z, "tau = {tau:?} outside [{lo}, {z}]");
    }
    assert_eq!(tau.iter().copied().fold(lo, f64::max), z, "z* is the largest tension");
}

#[test]
fn fig12b_max_tension_matches_the_paper() {
    let cols = planar_cols();
    let mut lp = MinimaxLp::new(&cols, 2, 0.0).unwrap();
    let eps = 0.1;
    let f = KA * eps; // axial force F [N]
    for kappa in [0.0, 20.0, 50.0, 80.0, 100.0] {
        let w = [KB * kappa, KA * eps];
        let mut tau = [0.0; 3];
        let z = lp.solve(&w, &mut tau).unwrap();
        // paper Fig. 12(b): M = Kb kappa / (1 mm); max tension (F + M)/3 while M <= F/2,
        // else M (the outer tendon alone carries the moment; the slack ones are at 0).
        let mom = KB * kappa / 1e-3;
        let expect = if mom <= f / 2.0 { (f + mom) / 3.0 } else { mom };
        assert!((z - expect).abs() <= 1e-7 * expect, "kappa = {kappa}: z* = {z}, expected {expect} (tau = {tau:?})");
        let tmax = tau.iter().copied().fold(f64::MIN, f64::max);
        assert!((tmax - expect).abs() <= 1e-7 * expect, "max tau {tmax} vs {expect}");
        assert_consistent(&cols, 2, &w, 0.0, &tau, z);
    }
}

#[test]
fn pretension_floor_raises_every_tension() {
    let cols = planar_cols();
    let lo = 1.0;
    let mut lp = MinimaxLp::new(&cols, 2, lo).unwrap();
    // kappa = 50 1/m, eps = 0.1: tau = (a, 5 - 2a, a + 5) [N] holds w for any a; the floor
    // a >= 1 makes the optimum a = 1, tau = (1, 3, 6), z* = 6 (5 without the floor).
    let w = [KB * 50.0, KA * 0.1];
    let mut tau = [0.0; 3];
    let z = lp.solve(&w, &mut tau).unwrap();
    assert!((z - 6.0).abs() <= 1e-7 * 6.0, "z* = {z}");
    for (t, e) in tau.iter().zip([1.0, 3.0, 6.0]) {
        assert!((t - e).abs() <= 1e-7 * 6.0, "tau = {tau:?}");
    }
    assert!((z - exact_z(&cols, 2, &w, lo)).abs() <= 1e-7 * 6.0);
    assert_consistent(&cols, 2, &w, lo, &tau, z);
}

#[test]
fn spatial_four_tendons() {
    // Four tendons at 90 degree spacing, r = 1 mm.
    let cols = spatial_cols(1e-3, &[0.0, 90.0, 180.0, 270.0]);
    let mut lp = MinimaxLp::new(&cols, 3, 0.0).unwrap();
    let mut tau = [0.0; 4];

    // Pure axial load 10 N: the four share it equally, 2.5 N each.
    let z = lp.solve(&[0.0, 0.0, 10.0], &mut tau).unwrap();
    assert!((z - 2.5).abs() <= 1e-7 * 2.5, "z* = {z}");
    for t in tau {
        assert!((t - 2.5).abs() <= 1e-7, "tau = {tau:?}");
    }

    // Bending about a diagonal plus axial load: compare with the exact dual optimum.
    for w in [[2e-3, 3e-3, 10.0], [-4e-3, 1e-3, 10.0], [0.0, -6e-3, 10.0]] {
        let z = lp.solve(&w, &mut tau).unwrap();
        let expect = exact_z(&cols, 3, &w, 0.0);
        assert!((z - expect).abs() <= 1e-7 * expect, "w = {w:?}: z* = {z} vs {expect}");
        assert_consistent(&cols, 3, &w, 0.0, &tau, z);
    }
}

#[test]
fn spatial_three_tendons_is_the_unique_solution() {
    // n = m: D is square, so tau = D^-1 w and the LP only checks tau >= 0.
    let cols = spatial_cols(1e-3, &[90.0, 210.0, 330.0]);
    let mut lp = MinimaxLp::new(&cols, 3, 0.0).unwrap();
    let tau_true = [1.0, 4.0, 2.5];
    let w = d_times(&cols, 3, &tau_true);
    let mut tau = [0.0; 3];
    let z = lp.solve(&w, &mut tau).unwrap();
    assert!((z - 4.0).abs() <= 1e-7 * 4.0, "z* = {z}");
    for (t, e) in tau.iter().zip(tau_true) {
        assert!((t - e).abs() <= 1e-7 * 4.0, "tau = {tau:?}");
    }
}

#[test]
fn zero_command_gives_the_floor() {
    // w = 0: the only feasible tensions are tau = lo = 0 (a single point, no interior).
    let cols = planar_cols();
    let mut lp = MinimaxLp::new(&cols, 2, 0.0).unwrap();
    let mut tau = [1.0; 3];
    let z = lp.solve(&[0.0, 0.0], &mut tau).unwrap();
    assert!(z.abs() <= 1e-9 && tau.iter().all(|t| t.abs() <= 1e-9), "z* = {z}, tau = {tau:?}");
    // With a 2 N floor, w = D 1 lo = [0, 6] is again a single point: tau = (2, 2, 2).
    let mut lp = MinimaxLp::new(&cols, 2, 2.0).unwrap();
    let z = lp.solve(&[0.0, 6.0], &mut tau).unwrap();
    assert!((z - 2.0).abs() <= 1e-7 * 2.0, "z* = {z}, tau = {tau:?}");
}

#[test]
fn infeasible_commands_are_reported() {
    let cols = planar_cols();
    let mut lp = MinimaxLp::new(&cols, 2, 0.0).unwrap();
    let mut tau = [0.0; 3];
    // Tendons cannot push: a negative axial force needs negative tension.
    assert_eq!(lp.solve(&[0.0, -1.0], &mut tau), Err(LpError::Infeasible));
    // kappa = 200 1/m at eps = 0.1: M = 20 N > F = 10 N, outside the cone D [0, inf)^3.
    assert_eq!(lp.solve(&[KB * 200.0, KA * 0.1], &mut tau), Err(LpError::Infeasible));
    // The same instance recovers on the next feasible command.
    let z = lp.solve(&[0.0, 10.0], &mut tau).unwrap();
    assert!((z - 10.0 / 3.0).abs() <= 1e-7 * 10.0, "z* = {z}");

    // A floor of 4 N per tendon needs at least 12 N of axial force.
    let mut floored = MinimaxLp::new(&cols, 2, 4.0).unwrap();
    assert_eq!(floored.solve(&[0.0, 10.0], &mut tau), Err(LpError::Infeasible));
    // kappa = 80 at eps = 0.1 with a 1 N floor: tau_3 - tau_1 = 8 N and sum 10 N leave
    // the centre tendon at most 0 N.
    let mut floored = MinimaxLp::new(&cols, 2, 1.0).unwrap();
    assert_eq!(floored.solve(&[KB * 80.0, KA * 0.1], &mut tau), Err(LpError::Infeasible));

    let spatial = spatial_cols(1e-3, &[0.0, 90.0, 180.0, 270.0]);
    let mut lp3 = MinimaxLp::new(&spatial, 3, 0.0).unwrap();
    let mut tau4 = [0.0; 4];
    assert_eq!(lp3.solve(&[0.0, 0.0, -5.0], &mut tau4), Err(LpError::Infeasible));
}

#[test]
fn bad_inputs_are_rejected() {
    let cols = planar_cols();
    assert!(matches!(MinimaxLp::new(&cols, 4, 0.0), Err(LpError::Solver(_))));
    assert!(matches!(MinimaxLp::new(&cols[..1], 2, 0.0), Err(LpError::Solver(_))));
    assert!(matches!(MinimaxLp::new(&cols, 2, -1.0), Err(LpError::Solver(_))));
    assert!(matches!(MinimaxLp::new(&cols, 2, f64::NAN), Err(LpError::Solver(_))));
    let nan_cols = [[f64::NAN, 1.0, 0.0], [0.0, 1.0, 0.0]];
    assert!(matches!(MinimaxLp::new(&nan_cols, 2, 0.0), Err(LpError::Solver(_))));
    let mut lp = MinimaxLp::new(&cols, 2, 0.0).unwrap();
    let mut tau = [0.0; 3];
    assert!(matches!(lp.solve(&[0.0, 1.0, 2.0], &mut tau), Err(LpError::Solver(_))));
    assert!(matches!(lp.solve(&[0.0, 1.0], &mut tau[..2]), Err(LpError::Solver(_))));
    assert!(matches!(lp.solve(&[f64::NAN, 1.0], &mut tau), Err(LpError::Solver(_))));
}

#[test]
fn thousand_in_place_updates_stay_exact() {
    // One planar and one spatial instance, each solved 1000 times with a different feasible
    // w = D t (t >= 0 random), every answer checked against the exact dual optimum: a stale
    // b after update_b would give the previous command's z*.
    // xorshift64*: a deterministic stream of uniforms in [0, 1) for the sweep.
    let mut rng = common::XorShift(0x9e37_79b9_7f4a_7c15);
    let planar = [[-1.5e-3, 1.0, 0.0], [-0.5e-3, 1.0, 0.0], [0.5e-3, 1.0, 0.0], [1.5e-3, 1.0, 0.0]];
    let spatial = spatial_cols(2e-3, &[0.0, 72.0, 144.0, 216.0, 288.0]);
    for (cols, m, lo) in [(&planar[..], 2, 0.0), (&spatial[..], 3, 0.5)] {
        let mut lp = MinimaxLp::new(cols, m, lo).unwrap();
        let mut tau = vec![0.0; cols.len()];
        let mut prev = f64::NAN;
        for k in 0..1000 {
            let t: Vec<f64> = cols.iter().map(|_| lo + 10.0 * rng.uniform()).collect();
            let w = d_times(cols, m, &t);
            let z = lp.solve(&w, &mut tau).unwrap();
            let expect = exact_z(cols, m, &w, lo);
            assert!((z - expect).abs() <= 1e-7 * expect, "solve {k}: z* = {z}, exact {expect}, previous {prev}");
            assert_consistent(cols, m, &w, lo, &tau, z);
            prev = z;
        }
    }
}

/// Paper Fig. 12(a): minimum-norm tensions tau_i = -d_i Kb kappa / (2e-6) + Ka eps / 3 [N].
fn fig12a_min_norm(kappa: &[f64], eps: f64) -> Vec<Vec<f64>> {
    D_OFFSETS.iter().map(|&d| kappa.iter().map(|k| -d * KB * k / 2e-6 + KA * eps / 3.0).collect()).collect()
}

/// Asserts every element of `xml` is closed in order (a tag-nesting check, not a parser).
fn assert_tags_balanced(xml: &str) {
    let mut open: Vec<&str> = Vec::new();
    let mut rest = xml;
    while let Some(start) = rest.find('<') {
        let end = start + rest[start..].find('>').expect("unterminated tag");
        let tag = &rest[start + 1..end];
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(open.pop(), Some(name.trim()), "mismatched </{name}>");
        } else if !tag.ends_with('/') && !tag.starts_with('?') && !tag.starts_with('!') {
            open.push(tag.split_whitespace().next().unwrap_or(""));
        }
        rest = &rest[end + 1..];
    }
    assert!(open.is_empty(), "unclosed elements {open:?}");
}

#[test]
fn fig12a_plot_is_a_wellformed_svg() {
    use tendon_teleop::lab::plot::{PlotError, Series, line_plot_svg};
    let kappa: Vec<f64> = (0..=100).map(f64::from).collect();
    let tau = fig12a_min_norm(&kappa, 0.1);
    // paper Fig. 12(a): tendon 1 crosses zero at kappa = 66.7 1/m
    assert!(tau[0][66] > 0.0 && tau[0][67] < 0.0);
    let names = ["tendon 1 (d = +1 mm)", "tendon 2 (d = 0)", "tendon 3 (d = -1 mm)"];
    let series: Vec<Series<'_>> = names.iter().zip(&tau).map(|(name, y)| Series { name, y }).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fig12a.svg");
    let title = "Minimum-norm tensions, eps = 0.1";
    line_plot_svg(&path, title, "curvature kappa [1/m]", "tension tau [N]", &kappa, &series).unwrap();

    let svg = std::fs::read_to_string(&path).unwrap();
    // Keep a copy for inspection when asked (e.g. rsvg-convert it to look at it).
    if let Ok(out) = std::env::var("TENDON_PLOT_OUT") {
        std::fs::write(out, &svg).unwrap();
    }
    let body = svg.trim();
    assert!(body.starts_with("<svg") && body.ends_with("</svg>"), "not an SVG document");
    assert!(body.contains(r#"width="800""#) && body.contains(r#"height="500""#));
    assert_eq!(body.matches("<svg").count(), 1);
    assert_tags_balanced(body);
    // Labels are SVG <text> elements (no font files, no ttf feature).
    let texts: Vec<&str> = body
        .split("<text")
        .skip(1)
        .filter_map(|t| Some(t.split_once('>')?.1.split_once("</text>")?.0.trim()))
        .collect();
    for text in [title, "curvature kappa [1/m]", "tension tau [N]"].iter().chain(&names) {
        assert!(texts.contains(text), "missing text {text:?} in {texts:?}");
    }
    // Tick labels are tidy numbers, with 0 among them.
    assert!(texts.contains(&"0") && texts.contains(&"100"), "{texts:?}");

    // Mismatched lengths are an input error, not a broken file.
    let short = [Series { name: "short", y: &tau[0][..10] }];
    assert!(matches!(line_plot_svg(&path, title, "x", "y", &kappa, &short), Err(PlotError::Input(_))));
}
