//! The inverse kinematics' settings and result, the anytime solve [`IkSolve`] (the start,
//! the cold start, phase A and phase B, each resumable where a budget stopped it) and the
//! entry points [`ik`] and [`ik_with`] (`context.rs` holds the fixed data of one solve,
//! `phase.rs` iterates one phase, `step.rs` takes one step).

use super::context::{Ctx, Point};
use super::kinematics::arc_through;
use super::phase::{IkBudget, Pace, Progress, Run, Search};
use crate::model::dense::Vec3;
use crate::model::filter::ClipReason;
use crate::model::{Model, Q};

/// The settings of [`ik_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// Most filter calls (the start, the cold-start candidate and the trial steps) of one
    /// solve, in all the resumes it takes ([`IkSolve::resume`]): the bound on its work [-].
    pub max_iter: usize,
    /// A tip within this distance of the target has reached it \[m\].
    pub tol: f64,
}

impl Default for IkOptions {
    /// 20 filter calls; reached within 10 um.
    fn default() -> Self {
        IkOptions { max_iter: 20, tol: 10e-6 }
    }
}

/// What [`ik`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkResult {
    /// The configuration, feasible (the input filter leaves it unchanged).
    pub q: Q,
    /// Its tip \[m\].
    pub tip: Vec3,
    /// The distance from the tip to the target \[m\].
    pub error: f64,
    /// The tip is within [`IkOptions::tol`] of the target.
    pub reached: bool,
    /// The strains were free variables (phase B): always for one section (at a fixed
    /// strain its tip lies on a thin shell), and for several when their curvatures alone,
    /// at the filter's strains of the default, did not reach.
    pub strains_freed: bool,
    /// Filter calls made (at most [`IkOptions::max_iter`]): the start, the cold-start
    /// candidate and each trial step, in all the resumes so far.
    pub iterations: usize,
    /// The solve has ended: the answer is final. False: the best configuration so far of
    /// a solve the budget stopped ([`IkSolve::resume`]), feasible, its tip nearer the
    /// target than the start's.
    pub finished: bool,
}

impl IkResult {
    /// [`ClipReason::TIP_UNREACHABLE`] when the solve has ended without reaching the
    /// target, else nothing (an unfinished solve may still reach it).
    pub fn reasons(&self) -> ClipReason {
        if self.reached || !self.finished { ClipReason::default() } else { ClipReason::TIP_UNREACHABLE }
    }
}

/// A start for a far target (planar: toward its projection on the x-z plane): the arc
/// from the base through the target ([`arc_through`]), its own length for one section;
/// with several, each section at its curvature and the default strain. (The design's own
/// length bent uniformly, or alternately as an S, at the best of sampled curvatures, led
/// into a wrong basin more often.)
fn cold_start(ctx: &Ctx) -> Option<Q> {
    let (k, sm) = (ctx.chain.k, ctx.chain.sm);
    let t = ctx.target;
    let (kx, ky, s) = arc_through(if sm == 2 { [t[0], 0.0, t[2]] } else { t })?;
    let eps = if k == 1 { 1.0 - s / ctx.chain.lb[0] } else { ctx.default_eps };
    let mut c = Q::zeros_sections(k, sm);
    for j in 0..k {
        let o = j * sm;
        c.v[o] = kx;
        if sm == 3 {
            c.v[o + 1] = ky;
        }
        c.v[o + sm - 1] = eps;
    }
    Some(c)
}

/// The inverse kinematics with [`IkOptions::default`]: see [`ik_with`].
pub fn ik(model: &mut Model, target: Vec3, current: &Q) -> IkResult {
    ik_with(model, target, current, &IkOptions::default())
}

/// The feasible configuration whose tip is nearest `target` \[m\] and, of several, the one
/// nearest `current` (the module doc's T5), warm-started from `current`. Bounded: at most
/// `opts.max_iter` filter calls, no allocation. An unreachable target gives the nearest
/// tip the iteration finds with `reached` false (report it as
/// [`ClipReason::TIP_UNREACHABLE`]); a non-finite target gives `current` (filtered),
/// unreached. The whole solve at once: [`IkSolve`] resumed with [`IkBudget::Unbounded`].
pub fn ik_with(model: &mut Model, target: Vec3, current: &Q, opts: &IkOptions) -> IkResult {
    let mut solve = IkSolve::new(model, target, current, opts);
    solve.resume(model, IkBudget::Unbounded)
}

/// Where a solve stands between two resumes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// The start is filtered next.
    Start,
    /// The cold-start candidate is offered next (a far target).
    Cold,
    /// Phase A (several sections), begun or not.
    PhaseA,
    /// Phase A has ended: phase B, or the end.
    Between,
    /// Phase B, begun or not.
    PhaseB,
    /// The solve has ended.
    Done,
}

/// One inverse kinematics solve that runs in pieces: the anytime form of [`ik_with`].
///
/// Each [`IkSolve::resume`] goes on from where the last one stopped and stops once its
/// budget ([`IkBudget`]) is spent, checked before each filter call but the first of the
/// resume; what it keeps between resumes is the whole iterate (the best point, the phase's
/// trust region, damping, working set of bounds and linearisation, the filter calls made),
/// so the pieces together make exactly the iterations one [`ik_with`] makes, and the same
/// answer. Between resumes [`IkSolve::result`] is the best feasible configuration so far.
/// [`IkOptions::max_iter`] caps the filter calls of the whole solve, over all its resumes.
/// Fixed-size: no allocation.
pub struct IkSolve {
    s: Progress,
    /// The configuration the solve started from (phase B may start there).
    current: Q,
    /// Phase A's start: the current one with the filter's strains of the default.
    start: Q,
    finite: bool,
    stage: Stage,
    /// The phase under way, once begun.
    search: Option<Search>,
    /// Phase B was entered (or there is one section).
    freed: bool,
    /// Filter calls of the last resume.
    last_calls: usize,
}

impl IkSolve {
    /// A solve of `model` toward `target` \[m\] from `current`, nothing done yet (the first
    /// [`IkSolve::resume`] filters the start).
    pub fn new(model: &Model, target: Vec3, current: &Q, opts: &IkOptions) -> IkSolve {
        let ctx = Ctx::new(model, target, current, opts.tol);
        let k = ctx.chain.k;
        let finite = target.iter().all(|v| v.is_finite());
        // Several sections start at the filter's strains of the default (phase A's).
        let start = ctx.clamp(if k > 1 && finite { ctx.with_default_eps(*current) } else { *current });
        // `best` is the filtered start, set at the first resume.
        let best = Point { q: start, tip: [0.0; 3], err: f64::INFINITY };
        let s = Progress { ctx, best, calls: 0, max_calls: opts.max_iter.max(1), last_peak: None };
        let freed = k == 1 && finite;
        IkSolve { s, current: *current, start, finite, stage: Stage::Start, search: None, freed, last_calls: 0 }
    }

    /// The target \[m\].
    pub fn target(&self) -> Vec3 {
        self.s.ctx.target
    }

    /// The solve has ended.
    pub fn finished(&self) -> bool {
        self.stage == Stage::Done
    }

    /// Filter calls the last [`IkSolve::resume`] made.
    pub fn last_calls(&self) -> usize {
        self.last_calls
    }

    /// The answer so far: the best feasible configuration found, final once
    /// [`IkResult::finished`]. Before the first resume, the start as given (unfiltered).
    pub fn result(&self) -> IkResult {
        let b = self.s.best;
        let error = if self.finite { b.err } else { f64::INFINITY };
        IkResult {
            q: b.q,
            tip: b.tip,
            error,
            reached: error <= self.s.ctx.tol,
            strains_freed: self.freed,
            iterations: self.s.calls,
            finished: self.finished(),
        }
    }

    /// Go on with the solve within `budget` (at least one filter call, unless it has
    /// ended): where it stopped, the next resume goes on. The answer so far.
    pub fn resume(&mut self, model: &mut Model, budget: IkBudget<'_>) -> IkResult {
        let from = self.s.calls;
        let mut pace = Pace::new(budget, from);
        let mut run = Run { model, s: &mut self.s, pace: &mut pace };
        let tol = run.s.ctx.tol;
        let (k, max_calls) = (run.s.ctx.chain.k, run.s.max_calls);
        while self.stage != Stage::Done {
            match self.stage {
                Stage::Start => {
                    let (q0, _) = run.filter(&self.start);
                    run.s.best = run.s.ctx.point(q0);
                    self.stage = if self.finite { Stage::Cold } else { Stage::Done };
                }
                Stage::Cold => {
                    // A far target (a cold start): a start from the target's shape, if that
                    // is nearer.
                    let length = run.s.ctx.chain.length(&run.s.best.q);
                    if run.s.best.err > 0.05 * length && run.s.calls < max_calls {
                        if let Some(c) = cold_start(&run.s.ctx) {
                            if !run.may_call() {
                                break;
                            }
                            run.offer(&c);
                        }
                    }
                    self.stage = if k > 1 { Stage::PhaseA } else { Stage::Between };
                }
                Stage::PhaseA | Stage::PhaseB => {
                    let free_eps = self.stage == Stage::PhaseB;
                    // Phase A (several sections) may use all but a third of the calls.
                    let limit = if free_eps { max_calls } else { max_calls - max_calls / 3 };
                    let st = self.search.get_or_insert_with(|| run.begin(free_eps, limit));
                    if !run.phase(st) {
                        break;
                    }
                    self.search = None;
                    self.stage = if free_eps { Stage::Done } else { Stage::Between };
                }
                Stage::Between => {
                    self.freed = k == 1 || run.s.best.err > tol;
                    if !(self.freed && run.s.best.err > tol) {
                        self.stage = Stage::Done;
                        continue;
                    }
                    // Phase B from the better of phase A's end and the current configuration
                    // as it is (its strains perhaps freed by the last solve): a held target
                    // never moves away.
                    if k > 1 && run.s.calls < max_calls {
                        if !run.may_call() {
                            break;
                        }
                        run.offer(&self.current);
                    }
                    self.stage = Stage::PhaseB;
                }
                Stage::Done => {}
            }
        }
        self.last_calls = self.s.calls - from;
        self.result()
    }

    /// [`IkSolve::resume`] for about `budget` of the monotonic clock ([`std::time::Instant`]).
    pub fn resume_for(&mut self, model: &mut Model, budget: std::time::Duration) -> IkResult {
        let t0 = std::time::Instant::now();
        let mut now = || t0.elapsed().as_nanos() as u64;
        let ns = u64::try_from(budget.as_nanos()).unwrap_or(u64::MAX);
        self.resume(model, IkBudget::Time { ns, now: &mut now })
    }
}
