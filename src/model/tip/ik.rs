//! The inverse kinematics' settings and result and the entry points [`ik`] and [`ik_with`]:
//! the start, the cold start, phase A and phase B (`context.rs` holds the fixed data of one
//! solve, `phase.rs` iterates one phase, `step.rs` takes one step).

use super::context::{Ctx, Point};
use super::kinematics::arc_through;
use super::phase::Run;
use crate::model::dense::Vec3;
use crate::model::filter::ClipReason;
use crate::model::{Model, Q};

/// The settings of [`ik_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// Most filter calls (trial steps and the cold-start candidate) per solve: the bound
    /// on its time [-].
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
    /// candidate and each trial step.
    pub iterations: usize,
}

impl IkResult {
    /// [`ClipReason::TIP_UNREACHABLE`] when the target was not reached, else nothing.
    pub fn reasons(&self) -> ClipReason {
        if self.reached { ClipReason::default() } else { ClipReason::TIP_UNREACHABLE }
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
/// unreached.
pub fn ik_with(model: &mut Model, target: Vec3, current: &Q, opts: &IkOptions) -> IkResult {
    let ctx = Ctx::new(model, target, current, opts.tol);
    let (chain, k) = (ctx.chain, ctx.chain.k);
    let max_calls = opts.max_iter.max(1);
    let finite = target.iter().all(|v| v.is_finite());
    // Several sections start at the filter's strains of the default (phase A's).
    let start = ctx.clamp(if k > 1 && finite { ctx.with_default_eps(*current) } else { *current });
    // `best` is the filtered start, set at once below.
    let unset = Point { q: start, tip: [0.0; 3], err: f64::INFINITY };
    let mut run = Run { model, best: unset, ctx, calls: 0, max_calls, last_peak: None };
    let (q0, _) = run.filter(&start);
    run.best = run.ctx.point(q0);
    if !finite {
        let b = run.best;
        return IkResult {
            q: b.q,
            tip: b.tip,
            error: f64::INFINITY,
            reached: false,
            strains_freed: false,
            iterations: 1,
        };
    }
    // A far target (a cold start): a start from the target's shape, if that is nearer.
    let length = chain.length(&q0);
    if run.best.err > 0.05 * length && run.calls < max_calls {
        if let Some(c) = cold_start(&run.ctx) {
            run.offer(&c);
        }
    }
    // Phase A (several sections) may use all but a third of the calls.
    if k > 1 {
        run.phase(false, max_calls - max_calls / 3);
    }
    let freed = k == 1 || run.best.err > opts.tol;
    if freed && run.best.err > opts.tol {
        // Phase B from the better of phase A's end and the current configuration as it is
        // (its strains perhaps freed by the last solve): a held target never moves away.
        if k > 1 && run.calls < max_calls {
            run.offer(current);
        }
        run.phase(true, max_calls);
    }
    let b = run.best;
    IkResult {
        q: b.q,
        tip: b.tip,
        error: b.err,
        reached: b.err <= opts.tol,
        strains_freed: freed,
        iterations: run.calls,
    }
}
