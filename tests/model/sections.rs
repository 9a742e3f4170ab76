//! Several coupled sections: a two-section planar design worked by hand, the one-section
//! list against the scalar form bit for bit, and proptest over random coupled designs
//! against the clarabel LP (minimax's optimum) and a clarabel QP (its least-norm point).

use crate::common;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};
use proptest::prelude::*;
use tendon_teleop::config::{AxialStrain, ManipulatorConfig, Position, ResolverKind, SectionConfig, TendonConfig};
use tendon_teleop::model::filter::FilterLimits;
use tendon_teleop::model::lp::MinimaxLp;
use tendon_teleop::model::{Manipulator, Model, Q};

fn tendon(i: usize, position: Position, section: u8) -> TendonConfig {
    let mut t = TendonConfig::new(format!("t{i}"), position, 1.0e5, 1.0, i as u8 + 1);
    t.section = Some(section);
    t
}

/// Proximal: Kb 2e-3 N m^2, Ka 3000 N; distal: the paper's Kb 4.58e-4, Ka 2281.
/// Tendons a, b end in section 1 at +-1.5 mm; c, e in section 2 at +-1.2 mm.
fn two_by_two() -> ManipulatorConfig {
    let sections = vec![SectionConfig::new(2e-3, 3000.0, 0.05, 0.05), SectionConfig::new(4.58e-4, 2281.0, 0.04, 0.04)];
    let tendons = vec![
        tendon(0, Position::Planar(1.5e-3), 1),
        tendon(1, Position::Planar(-1.5e-3), 1),
        tendon(2, Position::Planar(1.2e-3), 2),
        tendon(3, Position::Planar(-1.2e-3), 2),
    ];
    ManipulatorConfig::coupled(sections, tendons)
}

fn model(mc: &ManipulatorConfig, kind: ResolverKind, limits: FilterLimits) -> Model {
    Model::new(Manipulator::from_manipulator(mc), limits, kind, AxialStrain::Value(0.0)).unwrap()
}

/// D is square (4 x 4): rows (kappa_1, eps_1, kappa_2, eps_2), columns a, b, c, e:
///
///   [-r1  r1  -r2  r2]       c and e end in section 2, so they also load section 1;
///   [  1   1    1   1]       a and b load section 1 only.
///   [  0   0  -r2  r2]
///   [  0   0    1   1]
///
/// Section 2 alone: Kb2 k2 = r2 (te - tc), Ka2 e2 = tc + te, so
/// tc = (Ka2 e2 - Kb2 k2 / r2) / 2 and te = (Ka2 e2 + Kb2 k2 / r2) / 2. Section 1 carries
/// the rest, M = Kb1 k1 - Kb2 k2 and V = Ka1 e1 - Ka2 e2: ta = (V - M / r1) / 2, tb = (V + M / r1) / 2.
/// At k1 = 10, e1 = 0.01, k2 = 20, e2 = 0.006: M = 0.01084 N m, V = 16.314 N, and
/// ta = 4.543667, tb = 11.770333, tc = 3.026333, te = 10.659667 N.
#[test]
fn two_planar_sections_of_two_tendons_by_hand() {
    let want = [4.543666666666667, 11.770333333333333, 3.026333333333333, 10.659666666666666];
    let q = Q { k: 2, ..Q::from_slice(&[10.0, 0.01, 20.0, 0.006]) };
    for kind in [ResolverKind::Unique, ResolverKind::MinNorm, ResolverKind::Minimax, ResolverKind::MinimaxLp] {
        let mut m = model(&two_by_two(), kind, FilterLimits::NONE);
        assert_eq!((m.man.k, m.man.m, m.man.n), (2, 4, 4));
        let s = m.solve(&q).unwrap();
        assert_eq!(s.q, q, "{kind:?}: feasible as commanded, nothing clipped");
        for (i, (t, w)) in s.tensions.iter().zip(want).enumerate() {
            let tol = if kind == ResolverKind::MinimaxLp { 1e-6 } else { 1e-9 };
            assert!((t - w).abs() <= tol * w, "{kind:?} tendon {i}: {t} vs {w}");
        }
        // D tau = Km q, row by row.
        let back = m.man.q_of_tensions(&s.tensions);
        for r in 0..4 {
            assert!((back.v[r] - q.v[r]).abs() <= 1e-9 * q.v[r].abs(), "{kind:?} row {r}: {back:?}");
        }
    }
    // The distal tendons run through the proximal section: their displacement includes its
    // bending and compression, y = D^T L0 q + Lt Kt^-1 tau.
    let mut m = model(&two_by_two(), ResolverKind::Unique, FilterLimits::NONE);
    let s = m.solve(&q).unwrap();
    let y_c = -1.2e-3 * 0.05 * 10.0 + 0.05 * 0.01 + (-1.2e-3 * 0.04 * 20.0 + 0.04 * 0.006) + s.tensions[2] / 1e5;
    assert!((s.displacements[2] - y_c).abs() <= 1e-15, "{} vs {y_c}", s.displacements[2]);
    let y_a = 1.5e-3 * -0.05 * 10.0 + 0.05 * 0.01 + s.tensions[0] / 1e5;
    assert!((s.displacements[0] - y_a).abs() <= 1e-15, "{} vs {y_a}", s.displacements[0]);
    // Forward kinematics takes the displacements back to q.
    let f = m.man.forward(&s.displacements);
    for r in 0..4 {
        assert!((f.q.v[r] - q.v[r]).abs() <= 1e-9 * q.v[r].abs(), "forward row {r}: {:?}", f.q);
    }
}

/// The filter raises strains tip first to the least the design can hold: eps_2 to where
/// tc = 0 (Ka2 e2 = Kb2 k2 / r2), then eps_1 to where ta = 0 given eps_2.
#[test]
fn strains_are_raised_tip_first() {
    let mut m = model(&two_by_two(), ResolverKind::Minimax, FilterLimits::NONE);
    let s = m.solve(&Q { k: 2, ..Q::from_slice(&[10.0, 0.0, 20.0, 0.0]) }).unwrap();
    let e2 = 4.58e-4 * 20.0 / 1.2e-3 / 2281.0;
    let e1 = ((2e-3 * 10.0 - 4.58e-4 * 20.0) / 1.5e-3 + 2281.0 * e2) / 3000.0;
    assert!((s.q.v[3] - e2).abs() <= 1e-12, "{:?} vs {e2}", s.q);
    assert!((s.q.v[1] - e1).abs() <= 1e-12, "{:?} vs {e1}", s.q);
    assert!(s.reasons.contains(tendon_teleop::model::ClipReason::EPS_RAISED));
    assert!(s.tensions[0].abs() <= 1e-9 && s.tensions[2].abs() <= 1e-9, "{:?}", s.tensions);
}

/// Two sections whose tendons all lie on one side (each bends one way only) and a command
/// bent the other way: the filter goes to the apex of what they can produce, straight and
/// unstrained, and nearly straight commands (curvatures of 1e-14 to 1e-9 1/m) stay feasible
/// too. Found by proptest: the projection's rounding of the far command (1e-12 1/m) and a
/// moment zeroed while its axial force was not left loads outside the cone, `Infeasible`.
#[test]
fn one_sided_sections_near_straight_stay_feasible() {
    let sections = vec![
        SectionConfig::new(1.0335907917904933e-4, 2023.2096901764946, 0.056358098009218, 0.056358098009218),
        SectionConfig::new(3.079492047861308e-3, 5752.962095084611, 0.07223589847757851, 0.07223589847757851),
    ];
    let tendons = vec![
        tendon(0, Position::Planar(-2.21305711191377e-3), 1),
        tendon(1, Position::Planar(-1.3911972350581744e-3), 1),
        tendon(2, Position::Planar(-1.1804909335645577e-3), 2),
        tendon(3, Position::Planar(-1.3263577955101673e-3), 2),
    ];
    let mc = ManipulatorConfig::coupled(sections, tendons);
    let mut m = model(&mc, ResolverKind::Minimax, FilterLimits::NONE);
    let far = Q {
        k: 2,
        ..Q::from_slice(&[-41.29503787893915, 0.018113780686494413, -17.265564304046688, 0.009570312599882677])
    };
    let s = m.solve(&far).expect("the apex is feasible");
    assert!(s.q.as_slice().iter().all(|v| v.abs() <= 1e-20), "{:?}", s.q);
    assert!(s.tensions.iter().all(|&t| t == 0.0), "{:?}", s.tensions);
    let mut checked = 0;
    for k2 in [1e-14, 4.547e-13, 1e-12, 3e-12, 1e-11, 1e-10, 1e-9, 1.0] {
        for k1 in [0.0, 1e-11, 1e-9, 1.0, 50.0] {
            for (e1, e2) in [(0.0, 0.0096), (0.02, 0.0), (0.01, 0.01)] {
                let q = Q { k: 2, ..Q::from_slice(&[k1, e1, k2, e2]) };
                let s = m.solve(&q).unwrap_or_else(|e| panic!("{e:?} at {q:?}"));
                let w = m.man.km_q(&s.q);
                let back = m.man.d_tau(&s.tensions);
                let big = w[..4].iter().fold(0.0f64, |a, v| a.max(v.abs()));
                for r in 0..4 {
                    assert!((back[r] - w[r]).abs() <= 1e-9 * big + 1e-12, "row {r} at {q:?}: {back:?} vs {w:?}");
                }
                assert!(s.tensions.iter().all(|&t| t >= -1e-12), "{:?} at {q:?}", s.tensions);
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 120);
}

/// A list of one section is the scalar form: the same numbers, bit for bit, for every
/// resolver, the filter and forward kinematics.
#[test]
fn one_section_list_is_the_scalar_form_bit_for_bit() {
    let tendons = |spatial: bool| -> Vec<TendonConfig> {
        let pos = |a: f64| {
            if spatial {
                Position::Spatial([1.5e-3 * a.cos(), 1.5e-3 * a.sin()])
            } else {
                Position::Planar(1.5e-3 * a.cos())
            }
        };
        (0..4).map(|i| TendonConfig::new(format!("t{i}"), pos(i as f64 * 1.9), 1e5, 1.0, i as u8 + 1)).collect()
    };
    for spatial in [false, true] {
        let scalar = ManipulatorConfig::single(4.58e-4, 2281.0, 0.05, 0.05, tendons(spatial));
        let list = ManipulatorConfig::coupled(vec![SectionConfig::new(4.58e-4, 2281.0, 0.05, 0.05)], tendons(spatial));
        let limits = FilterLimits { max_curvature: Some(80.0), min_tension: 0.5, max_tension: Some(30.0) };
        for kind in [ResolverKind::MinNorm, ResolverKind::Minimax, ResolverKind::MinimaxLp] {
            let (mut a, mut b) = (model(&scalar, kind, limits), model(&list, kind, limits));
            for k in 0..60 {
                let t = k as f64 * 0.37;
                let q = if spatial {
                    Q::spatial(90.0 * t.cos(), 70.0 * (1.3 * t).sin(), 0.01 * t.sin())
                } else {
                    Q::planar(120.0 * t.sin(), 0.02 * (0.7 * t).cos())
                };
                let (sa, sb) = (a.solve(&q).unwrap(), b.solve(&q).unwrap());
                assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "{kind:?} spatial={spatial} at {q:?}");
                let (fa, fb) = (a.man.forward(&sa.displacements), b.man.forward(&sb.displacements));
                assert_eq!(format!("{fa:?}"), format!("{fb:?}"));
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Random coupled designs.

#[derive(Debug, Clone)]
struct Design {
    mc: ManipulatorConfig,
    lo: f64,
    q: Vec<f64>,
}

fn design() -> impl Strategy<Value = Design> {
    (2usize..=4, any::<bool>(), any::<bool>(), 0u64..u64::MAX, prop::bool::weighted(0.3)).prop_map(
        |(k, spatial, snap, seed, floored)| {
            // A small deterministic generator from the seed keeps shrinking meaningful.
            let mut s = seed | 1;
            let mut next = move || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64
            };
            let sm = if spatial { 3 } else { 2 };
            let max_per = (16 / k).min(5);
            let mut sections = Vec::new();
            let mut tendons = Vec::new();
            for j in 0..k {
                let kb = 10f64.powf(-4.0 + 1.5 * next());
                let ka = 10f64.powf(2.5 + 1.5 * next());
                let l = 0.02 + 0.08 * next();
                sections.push(SectionConfig::new(kb, ka, l, l));
                let per = sm + ((next() * (max_per - sm + 1) as f64) as usize).min(max_per - sm);
                let r = 0.5e-3 + 2e-3 * next();
                let offset = next() * std::f64::consts::TAU;
                loop {
                    let mut these = Vec::new();
                    for a in 0..per {
                        let mut ang = offset + a as f64 * std::f64::consts::TAU / per as f64 + 0.6 * (next() - 0.5);
                        let mut rad = r * (0.3 + 0.7 * next());
                        if snap {
                            // Snapped to a 45-degree grid and two radii: equal, opposite and
                            // collinear tendons occur.
                            ang = (ang / std::f64::consts::FRAC_PI_4).round() * std::f64::consts::FRAC_PI_4;
                            rad = if next() < 0.5 { r } else { 0.5 * r };
                        }
                        let pos = if spatial {
                            Position::Spatial([rad * ang.cos(), rad * ang.sin()])
                        } else {
                            Position::Planar(
                                if next() < 0.5 { rad } else { -rad } * if snap { 1.0 } else { ang.cos().signum() },
                            )
                        };
                        these.push(pos);
                    }
                    let pts: Vec<[f64; 2]> = these
                        .iter()
                        .map(|p| match p {
                            Position::Planar(d) => [*d, 0.0],
                            Position::Spatial(p) => *p,
                        })
                        .collect();
                    // Tendons of a section are either at one place (snapped) or at least
                    // 2 % of the radius apart: 10 nm apart is no catheter, only a near-singular D.
                    let apart = pts.iter().enumerate().all(|(a, p)| {
                        pts[..a].iter().all(|o| {
                            let dist = (p[0] - o[0]).hypot(p[1] - o[1]);
                            dist == 0.0 || dist > 0.02 * r
                        })
                    });
                    if apart && tendon_teleop::model::rank::full_row_rank(&pts, spatial) {
                        for p in these {
                            let i = tendons.len();
                            tendons.push(tendon(i, p, j as u8 + 1));
                        }
                        break;
                    }
                }
            }
            let lo = if floored { 0.5 * next() } else { 0.0 };
            let q =
                (0..k * sm).map(|r| if r % sm == sm - 1 { 0.02 * next() } else { 150.0 * (next() - 0.5) }).collect();
            Design { mc: ManipulatorConfig::coupled(sections, tendons), lo, q }
        },
    )
}

/// The least-norm tau with D tau = w and lo <= tau <= hi, by clarabel's QP.
fn qp_least_norm(man: &Manipulator, w: &[f64], lo: f64, hi: f64) -> Option<Vec<f64>> {
    let (m, n) = (man.m, man.n);
    let p = CscMatrix::from(
        &(0..n).map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect()).collect::<Vec<Vec<f64>>>(),
    );
    let mut rows: Vec<Vec<f64>> = (0..m).map(|r| (0..n).map(|i| man.d[i][r]).collect()).collect();
    for i in 0..n {
        rows.push((0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect());
    }
    for i in 0..n {
        rows.push((0..n).map(|j| if i == j { -1.0 } else { 0.0 }).collect());
    }
    let a = CscMatrix::from(&rows);
    let mut b = w.to_vec();
    b.extend(std::iter::repeat_n(hi, n));
    b.extend(std::iter::repeat_n(-lo, n));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .unwrap();
    let mut s =
        DefaultSolver::new(&p, &vec![0.0; n], &a, &b, &[ZeroConeT(m), NonnegativeConeT(2 * n)], settings).ok()?;
    s.solve();
    matches!(s.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved).then(|| s.solution.x[..n].to_vec())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    /// After the filter: minimax = the LP's optimum, its tensions hold Km q (D tau = Km q)
    /// within the floor and the optimum, and they are the least-norm such point (the QP).
    #[test]
    fn coupled_minimax_is_the_lp_optimum_and_its_least_norm_point(d in design()) {
        let limits = FilterLimits { max_curvature: None, min_tension: d.lo, max_tension: None };
        let mut mm = model(&d.mc, ResolverKind::Minimax, limits);
        let man = mm.man.clone();
        let s = mm.solve(&Q::from_slice(&d.q)).unwrap();
        let w = man.km_q(&s.q);
        let mut lp = MinimaxLp::new(&man.d[..man.n], man.m, d.lo).unwrap();
        let mut tau_lp = vec![0.0; man.n];
        let z_lp = match lp.solve(&w[..man.m], &mut tau_lp) {
            Ok(z) => z,
            // The reference itself could not reach its accuracy on this design: no verdict.
            // (2 of the 3000 cases when this was written.)
            Err(tendon_teleop::model::lp::LpError::Solver("reduced accuracy only")) => return Ok(()),
            Err(e) => panic!("the LP says {e} where minimax found {}", s.max_tension),
        };
        let scale = w[..man.m].iter().fold(0.0f64, |a, v| a.max(v.abs())) * 1e3 + 1.0 + d.lo;
        prop_assert!((s.max_tension - z_lp).abs() <= 1e-6 * scale, "minimax {} vs LP {z_lp}", s.max_tension);
        let back = man.d_tau(&s.tensions);
        for r in 0..man.m {
            prop_assert!((back[r] - w[r]).abs() <= 1e-8 * (w[r].abs() + scale * 1e-3), "row {r}: {} vs {}", back[r], w[r]);
        }
        for &t in s.tensions.iter() {
            prop_assert!(t >= d.lo - 1e-9 * scale && t <= s.max_tension + 1e-9 * scale);
        }
        if let Some(qp) = qp_least_norm(&man, &w[..man.m], d.lo, s.max_tension) {
            let ours: f64 = s.tensions.iter().map(|t| t * t).sum::<f64>().sqrt();
            let theirs: f64 = qp.iter().map(|t| t * t).sum::<f64>().sqrt();
            prop_assert!(ours <= theirs + 1e-5 * scale, "norm {ours} vs the QP's {theirs}");
            for (a, b) in s.tensions.iter().zip(&qp) {
                prop_assert!((a - b).abs() <= 1e-4 * scale, "{:?} vs {qp:?}", s.tensions);
            }
        }
    }

    /// The filter's strains are the least it can hold, tip first: lowering the tip
    /// section's strain a little makes the filtered configuration infeasible, unless the
    /// commanded strain was kept. And forward(inverse(q)) = q.
    #[test]
    fn coupled_filter_strains_are_minimal_and_round_trip(d in design()) {
        let mut q = d.q.clone();
        let sm = if matches!(d.mc.tendons[0].position, Position::Spatial(_)) { 3 } else { 2 };
        let k = d.mc.sections.len();
        for j in 0..k {
            q[j * sm + sm - 1] = -1.0; // below anything holdable: the filter raises each
        }
        let mut mm = model(&d.mc, ResolverKind::Minimax, FilterLimits::NONE);
        let s = mm.solve(&Q::from_slice(&q)).unwrap();
        let tip = k * sm - 1;
        let lowered = |rel: f64| {
            let mut l = s.q;
            l.v[tip] -= rel * (l.v[tip].abs() + 1e-3);
            l
        };
        // By the LP, a little lower (beyond its own feasibility tolerance).
        let w = mm.man.km_q(&lowered(1e-4));
        let mut lp = MinimaxLp::new(&mm.man.d[..mm.man.n], mm.man.m, 0.0).unwrap();
        let mut tau = vec![0.0; mm.man.n];
        prop_assert!(lp.solve(&w[..mm.man.m], &mut tau).is_err(), "the tip's strain could be lower: {:?}", s.q);
        // (Minimax itself judges a load outside the cone against a rounding allowance of
        // 1e-9 of the loads, which in the strain direction is about 1e-6 of the strain.)
        let f = mm.man.forward(&s.displacements);
        // Relative to the largest curvature, or strain, of the configuration.
        let big = |strain: bool| (0..mm.man.m).filter(|r| (r % sm == sm - 1) == strain).map(|r| s.q.v[r].abs()).fold(0.0, f64::max);
        for r in 0..mm.man.m {
            let strain = r % sm == sm - 1;
            let tol = 1e-6 * (big(strain) + if strain { 1e-4 } else { 1e-2 });
            prop_assert!((f.q.v[r] - s.q.v[r]).abs() <= tol, "row {r}: {:?} vs {:?}", f.q, s.q);
        }
    }

    /// With a tension ceiling the filtered command's tensions stay within it, and where the
    /// filter shortened the curvatures, a little more curvature would have exceeded it.
    #[test]
    fn coupled_filter_keeps_the_ceiling(d in design(), ceiling in 5.0..60.0f64) {
        let limits = FilterLimits { max_curvature: None, min_tension: d.lo, max_tension: Some(ceiling) };
        let mut mm = model(&d.mc, ResolverKind::Minimax, limits);
        let s = mm.solve(&Q::from_slice(&d.q)).unwrap();
        let rest = mm.solve(&Q::zeros_sections(mm.man.k, mm.man.sec_m)).unwrap();
        if s.max_tension > ceiling * (1.0 + 1e-9) {
            // Over the ceiling only as the filter's last resort: the floor on one-sided
            // sections needs more than the ceiling even straight (a configuration refuses
            // such a ceiling), and so do the command's curvatures at their least strains:
            // that straight pose. (Where the straight pose is over the ceiling, a curved
            // command at lower strains may still be within it: one-sided tendons at their
            // floor bend a section.)
            prop_assert!(rest.max_tension > ceiling * (1.0 + 1e-9), "{} over {ceiling}, straight within", s.max_tension);
            prop_assert_eq!(s.q, rest.q);
            return Ok(());
        }
        prop_assert!(s.max_tension <= ceiling * (1.0 + 1e-9), "{} over the ceiling {ceiling}", s.max_tension);
        let sm = if matches!(d.mc.tendons[0].position, Position::Spatial(_)) { 3 } else { 2 };
        let bent = (0..s.q.m).any(|r| r % sm != sm - 1 && s.q.v[r] != 0.0);
        if s.reasons.contains(tendon_teleop::model::ClipReason::MAX_TENSION) && bent {
            // Shortened (not the straight fallback): shortened only as far as the ceiling.
            prop_assert!(s.max_tension >= ceiling * (1.0 - 1e-6), "{} well below {ceiling}: {:?}", s.max_tension, s.q);
        }
    }

    /// Forward kinematics with slack on coupled designs = brute force over slack sets.
    #[test]
    fn coupled_forward_is_the_brute_force_lcp(d in design(), ys in prop::collection::vec(-1e-3..2e-3f64, 16)) {
        let man = Manipulator::from_manipulator(&d.mc);
        if man.n > 10 {
            return Ok(()); // 2^n taut sets: the brute force stays small
        }
        let y = &ys[..man.n];
        let f = man.forward(y);
        // Brute force: the one taut set whose solution is complementary.
        let mut found = None;
        for set in 0u32..(1 << man.n) {
            let idx: Vec<usize> = (0..man.n).filter(|i| set & (1 << i) != 0).collect();
            let a = nalgebra::DMatrix::from_fn(idx.len(), idx.len(), |r, c| man.cm[idx[r]][idx[c]]);
            let b = nalgebra::DVector::from_fn(idx.len(), |r, _| y[idx[r]]);
            let x = if idx.is_empty() { nalgebra::DVector::zeros(0) } else { a.lu().solve(&b).unwrap() };
            let mut tau = vec![0.0; man.n];
            for (r, &i) in idx.iter().enumerate() {
                tau[i] = x[r];
            }
            let ok = (0..man.n).all(|i| {
                let g: f64 = (0..man.n).map(|j| man.cm[i][j] * tau[j]).sum::<f64>() - y[i];
                tau[i] >= -1e-12 && g >= -1e-12 * 1e-3
            });
            if ok {
                found = Some(tau);
                break;
            }
        }
        let tau = found.expect("the LCP has a solution");
        for i in 0..man.n {
            prop_assert!((f.tensions[i] - tau[i]).abs() <= 1e-6 * (1.0 + tau[i].abs()), "{:?} vs {tau:?}", f.tensions);
        }
    }
}

/// The exact minimax resolvers' closed-form gradient of the peak tension (the inverse
/// kinematics' ceiling normal) is a subgradient of the peak: z*(q) is convex and piecewise
/// linear in q (a gauge of Km q, per section, then the largest), so along any direction d its
/// slope lies between the one-sided difference quotients, and equals both on a piece.
#[test]
fn the_minimax_peak_gradient_is_a_subgradient_of_the_peak() {
    for file in ["config/catheter.toml", "config/two-section.toml", "config/three-section.toml"] {
        let cfg = tendon_teleop::Config::load(std::path::Path::new(file)).unwrap();
        let mut model = Model::from_config(&cfg, Some(ResolverKind::Minimax)).unwrap();
        let qs = tendon_teleop::cli::bench::commands(&model, cfg.controller.max_curvature, 300);
        let mut rng = common::XorShift(0x2545_F491_4F6C_DD1D);
        let (lo, sm) = (model.min_tension, model.man.sec_m);
        let (mut on_a_piece, mut checked) = (0, 0);
        for q in &qs {
            let q = model.filter_q(q).0;
            let Some((z, g)) = model.resolver.peak_gradient(&model.man, &q, lo) else {
                continue;
            };
            assert!(
                (z - model.resolver.peak(&model.man, &q, lo)).abs() <= 1e-12 * z.abs().max(1.0),
                "{file}: the value is peak's"
            );
            let mut d = Q::zeros_sections(model.man.k, sm);
            for r in 0..model.man.m {
                d.v[r] = (rng.uniform() - 0.5) * if r % sm == sm - 1 { 1e-3 } else { 10.0 };
            }
            let h = 1e-6;
            let mut at = |s: f64| {
                let mut x = q;
                for r in 0..model.man.m {
                    x.v[r] += s * d.v[r];
                }
                model.resolver.peak(&model.man, &x, lo)
            };
            let (up, down) = (at(h), at(-h));
            if !(up.is_finite() && down.is_finite()) {
                continue;
            }
            let (right, left) = ((up - z) / h, (z - down) / h);
            let slope: f64 = (0..model.man.m).map(|r| g[r] * d.v[r]).sum();
            let tol = 1e-6 * (1.0 + left.abs() + right.abs());
            assert!(
                left - tol <= slope && slope <= right + tol,
                "{file} at {:?}: slope {slope} outside [{left}, {right}]",
                &q.v[..model.man.m]
            );
            checked += 1;
            on_a_piece += usize::from((right - left).abs() <= tol && slope.abs() > 1e-3);
        }
        assert!(checked >= 250 && on_a_piece >= 200, "{file}: {checked} checked, {on_a_piece} on a piece with a slope");
        println!("{file}: {checked} checked, {on_a_piece} on one piece");
    }
}
