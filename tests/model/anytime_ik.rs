//! The anytime inverse kinematics ([`IkSolve`]): a solve resumed one filter call at a time
//! (a budget of one call, a zero time budget, or an injected clock that runs out) makes
//! the same iterations as one whole solve ([`ik_with`]) and ends at the same answer, bit
//! for bit; each piece leaves a feasible configuration, never farther from the target than
//! the one before, and `tip_unreachable` only once the solve has ended. No wall clock is
//! read: the budgets that run out are deterministic.

use crate::common::XorShift;
use crate::tip_kinematics::{assert_feasible, random_feasible};
use tendon_teleop::config::Config;
use tendon_teleop::model::{ClipReason, IkBudget, IkOptions, IkResult, IkSolve, Model, Q, ik_with, tip};

fn load(path: &str) -> Config {
    Config::load(std::path::Path::new(path)).unwrap()
}

/// One section spatial and planar, two and three sections.
fn designs() -> Vec<(&'static str, Config)> {
    vec![
        ("catheter", crate::common::catheter()),
        ("fig11", crate::common::fig11()),
        ("two-section", load("config/two-section.toml")),
        ("three-section", load("config/three-section.toml")),
    ]
}

/// The whole length of the straight design [m].
fn length(model: &mut Model) -> f64 {
    let straight = model.filter_q(&Q::zeros_sections(model.man.k, model.man.sec_m)).0;
    tip(&model.man, &straight)[2].abs()
}

/// Starts and targets: within reach (the tips of feasible configurations, near and far
/// from the start) and beyond it (twice the length away, and behind the base).
fn cases(model: &mut Model, rng: &mut XorShift, count: usize) -> Vec<(Q, [f64; 3])> {
    let l = length(model);
    (0..count)
        .map(|i| {
            let start = random_feasible(model, rng, 0.5);
            let target = match i % 4 {
                0 | 1 => {
                    let q = random_feasible(model, rng, 0.95);
                    tip(&model.man, &q)
                }
                2 => [1.6 * l, 0.8 * l, 0.8 * l],
                _ => [0.2 * l, -0.1 * l, -0.6 * l],
            };
            (start, target)
        })
        .collect()
}

/// The budgets of the tests, none of them the wall clock's.
#[derive(Clone, Copy)]
enum Budget {
    /// At most this many filter calls a resume.
    Calls(usize),
    /// A time budget of `ns` by a clock that reads `tick` \[ns\] later each time (0: it
    /// stands still).
    Clock {
        ns: u64,
        tick: u64,
    },
    Unbounded,
}

/// Resume `solve` within `budget` until it ends, checking each piece: at most `most`
/// filter calls, a feasible configuration never farther from the target than the last
/// piece's (within the solver's stop, a tenth of its tolerance), no `tip_unreachable` while
/// unfinished. The answer and the number of resumes.
fn run_to_end(model: &mut Model, solve: &mut IkSolve, budget: Budget, most: usize, what: &str) -> (IkResult, usize) {
    let stop = 0.1 * IkOptions::default().tol;
    let mut last = f64::INFINITY;
    let mut t = 0u64;
    for resumes in 1..=200 {
        let r = match budget {
            Budget::Calls(n) => solve.resume(model, IkBudget::Calls(n)),
            Budget::Unbounded => solve.resume(model, IkBudget::Unbounded),
            Budget::Clock { ns, tick } => {
                let mut now = || {
                    t += tick;
                    t
                };
                solve.resume(model, IkBudget::Time { ns, now: &mut now })
            }
        };
        assert!(solve.last_calls() <= most, "{what}: {} filter calls in one resume", solve.last_calls());
        assert_feasible(model, &r.q, what);
        assert!(r.error <= last + stop, "{what}: the piece went away from the target, {last} -> {}", r.error);
        last = r.error;
        if r.finished {
            return (r, resumes);
        }
        assert_eq!(r.reasons(), ClipReason::default(), "{what}: unreachable said before the end");
    }
    panic!("{what}: no end in 200 resumes");
}

fn assert_same(a: &IkResult, b: &IkResult, what: &str) {
    assert_eq!(&a.q.v[..a.q.m], &b.q.v[..b.q.m], "{what}: another configuration");
    assert_eq!((a.error.to_bits(), a.reached, a.iterations), (b.error.to_bits(), b.reached, b.iterations), "{what}");
    assert!(a.finished && b.finished, "{what}");
}

#[test]
fn a_solve_one_filter_call_a_resume_ends_where_a_whole_solve_does_bit_for_bit() {
    let opts = IkOptions::default();
    let mut rng = XorShift(0x5eed_a11e);
    for (name, cfg) in designs() {
        let mut model = Model::from_config(&cfg, None).unwrap();
        let (mut split, mut unreached) = (0, 0);
        for (i, (start, target)) in cases(&mut model, &mut rng, 24).into_iter().enumerate() {
            let what = format!("{name} case {i}");
            let whole = ik_with(&mut model, target, &start, &opts);
            let mut solve = IkSolve::new(&model, target, &start, &opts);
            let (r, resumes) = run_to_end(&mut model, &mut solve, Budget::Calls(1), 1, &what);
            assert_same(&r, &whole, &what);
            // One call a resume: as many resumes as calls (the last may make none).
            assert!(resumes == whole.iterations || resumes == whole.iterations + 1, "{what}: {resumes} resumes");
            split += usize::from(resumes > 1);
            unreached += usize::from(!whole.reached);
            assert_eq!(r.reasons(), whole.reasons(), "{what}");
        }
        // Every case took several pieces, and both kinds of target were among them.
        assert_eq!(split, 24, "{name}");
        assert!(unreached >= 6, "{name}: {unreached} unreached");
    }
}

#[test]
fn a_zero_time_budget_is_one_filter_call_a_resume_and_a_clock_past_the_budget_stops_it() {
    let opts = IkOptions::default();
    let mut rng = XorShift(77);
    for (name, cfg) in designs() {
        let mut model = Model::from_config(&cfg, None).unwrap();
        for (i, (start, target)) in cases(&mut model, &mut rng, 8).into_iter().enumerate() {
            let what = format!("{name} case {i}");
            let whole = ik_with(&mut model, target, &start, &opts);
            // A zero budget: the first call of each resume only. The clock stands still.
            let mut solve = IkSolve::new(&model, target, &start, &opts);
            let (r, _) = run_to_end(&mut model, &mut solve, Budget::Clock { ns: 0, tick: 0 }, 1, &what);
            assert_same(&r, &whole, &what);
            // A clock that reads 1 us later each time, a budget of 5 us: after the first
            // call, calls go on while the time spent plus the longest step (1 us) is under
            // 5 us, i.e. at most 4 calls a resume.
            let mut solve = IkSolve::new(&model, target, &start, &opts);
            let (r, resumes) = run_to_end(&mut model, &mut solve, Budget::Clock { ns: 5000, tick: 1000 }, 4, &what);
            assert_same(&r, &whole, &what);
            assert!(resumes * 4 >= whole.iterations, "{what}");
            // Unbounded: one resume.
            let mut solve = IkSolve::new(&model, target, &start, &opts);
            let (r, resumes) = run_to_end(&mut model, &mut solve, Budget::Unbounded, opts.max_iter, &what);
            assert_same(&r, &whole, &what);
            assert_eq!(resumes, 1, "{what}");
        }
    }
}

#[test]
fn the_cap_of_filter_calls_holds_over_all_the_resumes_of_a_solve() {
    let opts = IkOptions { max_iter: 7, ..IkOptions::default() };
    let mut model = Model::from_config(&load("config/three-section.toml"), None).unwrap();
    let mut rng = XorShift(9);
    for (i, (start, target)) in cases(&mut model, &mut rng, 12).into_iter().enumerate() {
        let what = format!("case {i}");
        let whole = ik_with(&mut model, target, &start, &opts);
        let mut solve = IkSolve::new(&model, target, &start, &opts);
        let (r, _) = run_to_end(&mut model, &mut solve, Budget::Calls(1), 1, &what);
        assert!(r.iterations <= 7, "{what}: {} calls", r.iterations);
        assert_same(&r, &whole, &what);
        // An ended solve resumed again does nothing.
        let again = solve.resume(&mut model, IkBudget::Calls(1));
        assert_eq!((solve.last_calls(), again), (0, r), "{what}");
    }
}
