//! The running state of one solve ([`Run`]) and the iteration of one phase: linearise at
//! the iterate, take the step within the working set of bounds, stop or retry where it
//! settles, try it through the filter, then keep it (the trust region grows) or refuse it
//! (the working set, the radius or the damping changes).

use super::TipJacobian;
use super::bounds::{CEILING, Ids, NC_MAX, Normals, OTHER_PIECE, strain_range};
use super::context::{Ctx, Point, Quad};
use super::kinematics::{Local, LocalDerivs};
use crate::model::dense::{MatM, dot};
use crate::model::filter::ClipReason;
use crate::model::{M_MAX, Model, Q, S_MAX};

/// The tip's linearisation at one iterate: its Jacobian, and the residual curvature once
/// Newton needs it.
struct Linear {
    q: Q,
    jac: TipJacobian,
    /// Each section's arc and its derivatives at q.
    locals: [(Local, LocalDerivs); S_MAX],
    s: Option<MatM>,
    /// The quadratic model at q, Newton's or Gauss-Newton's.
    quad: Option<Quad>,
}

/// The state of one solve that lasts from one resume to the next ([`super::IkSolve`]).
pub(super) struct Progress {
    /// The solve's fixed data.
    pub(super) ctx: Ctx,
    /// The nearest feasible iterate so far.
    pub(super) best: Point,
    /// Filter calls made, in all the resumes.
    pub(super) calls: usize,
    /// The most filter calls of the solve.
    pub(super) max_calls: usize,
    /// The last largest tension the filter computed, and where.
    pub(super) last_peak: Option<(Q, f64)>,
}

/// How much of the solve one resume may do ([`super::IkSolve::resume`]).
pub enum IkBudget<'c> {
    /// To the end: [`super::ik_with`].
    Unbounded,
    /// About `ns` nanoseconds by the clock `now` \[ns\]: a filter call past the first
    /// starts only while the time spent, plus the longest iteration of this resume so far,
    /// is under `ns`. Zero: one filter call a resume.
    Time {
        /// The budget \[ns\].
        ns: u64,
        /// A monotonic clock \[ns\].
        now: &'c mut dyn FnMut() -> u64,
    },
    /// At most this many filter calls (at least one): a recorded run's split, replayed.
    Calls(usize),
}

/// One resume's budget as it is spent.
pub(super) struct Pace<'c> {
    budget: IkBudget<'c>,
    /// The solve's filter calls when the resume began.
    from: usize,
    /// When it began, when the last filter call was allowed, and the longest time between
    /// two such decisions \[ns\].
    began: u64,
    last: u64,
    longest: u64,
}

impl<'c> Pace<'c> {
    /// A resume's pace from `calls` filter calls made before it.
    pub(super) fn new(mut budget: IkBudget<'c>, calls: usize) -> Pace<'c> {
        let began = match &mut budget {
            IkBudget::Time { now, .. } => now(),
            _ => 0,
        };
        Pace { budget, from: calls, began, last: began, longest: 0 }
    }

    /// Whether the next filter call may be made, `calls` made so far by the solve: always
    /// the first of the resume; then while the budget lasts.
    fn go(&mut self, calls: usize) -> bool {
        if calls <= self.from {
            return true;
        }
        match &mut self.budget {
            IkBudget::Unbounded => true,
            IkBudget::Calls(n) => calls - self.from < *n,
            IkBudget::Time { ns, now } => {
                let t = now();
                self.longest = self.longest.max(t.saturating_sub(self.last));
                self.last = t;
                t.saturating_sub(self.began).saturating_add(self.longest) < *ns
            }
        }
    }
}

/// The running state of one solve within one resume.
pub(super) struct Run<'a, 'c> {
    /// The design, whose filter and resolver the solve calls.
    pub(super) model: &'a mut Model,
    /// The state that outlasts the resume.
    pub(super) s: &'a mut Progress,
    /// The resume's budget.
    pub(super) pace: &'a mut Pace<'c>,
}

/// The working state of one phase ([`Run::phase`]), kept from one resume to the next.
pub(super) struct Search {
    free_eps: bool,
    /// The filter calls of the solve at which the phase stops.
    limit: usize,
    m: usize,
    /// The whole length at the phase's start (at least 1 nm) [m].
    length: f64,
    /// The damping, relative to the model's scale.
    rho: f64,
    /// The trust radius (weighted).
    radius: f64,
    /// The working set: the bounds active at the current point (after a rejected trial,
    /// also those it met that are within the loose band here).
    active: Normals,
    /// The error before each of the last calls, to tell a stall.
    history: [f64; 2],
    /// Newton's model once Gauss-Newton crawls far from the target (or finds no step).
    newton: bool,
    lin: Option<Linear>,
    /// Trials refused in a row for meeting a bound far from the iterate.
    far_refusals: usize,
    /// Bounds made active that way, kept so while each step is cut by them.
    forced: Ids,
    /// When bounds were just made active so: the bounds before and the length of the step
    /// refused, to go back to if they leave no step (their linearisation may say more than
    /// the bounds do).
    prior: Option<(Normals, f64)>,
    /// The point and the set where that happened (that set is not tried there again,
    /// unless the step refused is within the tolerance).
    tried: Option<(Q, Ids)>,
}

/// What follows a step's length and gain ([`Search::settle`]).
enum Next {
    /// The phase ends.
    Stop,
    /// The same point again, with another working set or model.
    Again,
    /// Try the step.
    Trial,
}

impl Run<'_, '_> {
    /// The input filter of the model at q (one call counted).
    pub(super) fn filter(&mut self, q: &Q) -> (Q, ClipReason) {
        self.s.calls += 1;
        // Keeping the last largest tension the filter computed (at its answer, unless the
        // ceiling cut the command), which the bounds then reuse.
        let mut last = self.s.last_peak;
        let f = self.model.filter_q_seen(q, |x, v| last = Some((*x, v)));
        self.s.last_peak = last;
        f
    }

    /// The budget of the resume allows the next filter call.
    pub(super) fn may_call(&mut self) -> bool {
        self.pace.go(self.s.calls)
    }

    /// `q` clamped ([`Ctx::clamp`]) and filtered becomes the best iterate when its tip is
    /// nearer the target.
    pub(super) fn offer(&mut self, q: &Q) {
        let (fq, _) = self.filter(&self.s.ctx.clamp(*q));
        let p = self.s.ctx.point(fq);
        if p.err < self.s.best.err {
            self.s.best = p;
        }
    }

    /// The bounds active at the feasible `q` ([`Ctx::active_at`] with the model's filter
    /// and resolver).
    fn active_at(&mut self, q: &Q, free_eps: bool, keep: &Ids) -> Normals {
        self.active_within(q, free_eps, keep, 1e-5, f64::INFINITY, &Ids::NONE)
    }

    /// [`Run::active_at`] with the bounds of `keep` active within `loose` (relative) of
    /// their limits and, by their linearisation, within `reach` (weighted) of q; the
    /// bounds of `skip` (known already) left out.
    #[allow(clippy::too_many_arguments)]
    fn active_within(&mut self, q: &Q, free_eps: bool, keep: &Ids, loose: f64, reach: f64, skip: &Ids) -> Normals {
        let Model { man, resolver, min_tension, filter, coupled, .. } = &mut *self.model;
        let (man, filter, coupled) = (&*man, &*filter, coupled.as_deref());
        let hi = filter.limits().max_tension;
        // The largest tension at q and, when asked, its gradient in closed form where the
        // resolver has one.
        let last = self.s.last_peak;
        let ceiling = |x: &Q, grad: bool| match grad.then(|| resolver.peak_gradient(man, x, *min_tension)).flatten() {
            Some((top, g)) => (top, Some(g)),
            None => match last {
                Some((lq, v)) if !grad && lq == *x => (v, None),
                _ => (resolver.peak(man, x, *min_tension), None),
            },
        };
        let strains = |x: &Q, j: usize| strain_range(man, filter, coupled, x, j);
        self.s.ctx.active_at(q, free_eps, keep, loose, reach, skip, hi, ceiling, strains)
    }

    /// After a rejected trial that met the bounds `met`: the bounds active at `q` with
    /// those of `active` and `met` in the loose band ([`Ctx::active_at`]), when that adds
    /// one to `active` (a bound met far from `q` does not hold the retry back).
    fn bounds_met_near(&mut self, q: &Q, free_eps: bool, active: &Normals, met: &Normals) -> Option<Normals> {
        if !active.lacks_any_of(met) {
            return None;
        }
        let near = self.active_at(q, free_eps, &active.ids().or(&met.ids()));
        active.lacks_any_of(&near).then_some(near)
    }

    /// Levenberg-Marquardt from `self.s.best` with the strains fixed at the filter's of the
    /// default (phase A) or free (phase B), until the target is reached to `ctx.stop` with
    /// a step below `ctx.tol`, the iteration stalls (phase A) or cannot go on, or `limit`
    /// filter calls have been made in all (the phase's `st`, from [`Run::begin`]). True when
    /// the phase has ended, false when the resume's budget stopped it before a trial (the
    /// next resume goes on from `st` and `self.s.best` as if it had not stopped).
    pub(super) fn phase(&mut self, st: &mut Search) -> bool {
        let free_eps = st.free_eps;
        while self.s.calls < st.limit {
            let at = self.s.best;
            // Newton once Gauss-Newton is seen to crawl with the tip far from the target (a
            // large residual: the target is likely out of reach, and the residual's
            // curvature, which Gauss-Newton leaves out, matters), or finds no step at all.
            let far = at.err > 100.0 * self.s.ctx.tol;
            let newton = st.newton && far;
            let quad = linearise(&self.s.ctx, &mut st.lin, &at, newton, free_eps);
            let (dq, len, gain, used) = self.s.ctx.step_within(&at, quad, free_eps, &st.active, st.rho, st.radius);
            match st.settle(&self.s.ctx, &at, len, gain, newton, far) {
                Next::Stop => return true,
                Next::Again => continue,
                Next::Trial => {}
            }
            // The step is taken again, the same, at the next resume.
            if !self.may_call() {
                return false;
            }
            let (p, kept, met) = self.trial(st, &at, &dq, &used);
            // Two calls that took the error down by less than a tenth: a stall (below).
            let before = st.history[0];
            st.history = [st.history[1], at.err];
            let stop = if p.err < at.err || (p.err <= self.s.ctx.stop && at.err <= self.s.ctx.stop) {
                self.accept(st, &at, p, &kept, &met, len, far)
            } else {
                self.refuse(st, &at, &met, len)
            };
            if stop {
                return true;
            }
            // Phase A hands a stall to phase B; phase B goes on to the cap.
            if !free_eps && self.s.best.err > 0.9 * before && self.s.best.err > self.s.ctx.stop {
                return true;
            }
        }
        true
    }

    /// A phase's start from `self.s.best`: the trust region and the bounds active there.
    pub(super) fn begin(&mut self, free_eps: bool, limit: usize) -> Search {
        let limit = limit.min(self.s.max_calls);
        let m = self.s.ctx.m();
        let length = self.s.ctx.chain.length(&self.s.best.q).max(1e-9);
        // The metric makes a unit step move the tip about a metre, so a first step longer
        // than a few times the error is suspect: the trust radius starts at 4 errors.
        let (rho, radius) = (1e-6, (4.0 * self.s.best.err).min(0.5 * length).max(self.s.ctx.tol));
        let start = self.s.best.q;
        let mut every = Ids::NONE;
        every.add(CEILING);
        for j in 0..self.s.ctx.chain.k {
            every.add(1 + j);
            every.add(1 + S_MAX + j);
        }
        let active = self.active_within(&start, free_eps, &every, f64::INFINITY, self.s.ctx.tol, &Ids::NONE);
        Search {
            free_eps,
            limit,
            m,
            length,
            rho,
            radius,
            active,
            history: [f64::INFINITY; 2],
            newton: false,
            lin: None,
            far_refusals: 0,
            forced: Ids::NONE,
            prior: None,
            tried: None,
        }
    }

    /// The step `dq` from `at` through the filter: the point it gives, the bounds that cut
    /// the step (`used` of the working set) and the bounds active at the point with those
    /// in the loose band.
    fn trial(&mut self, st: &Search, at: &Point, dq: &[f64; M_MAX], used: &[bool; NC_MAX]) -> (Point, Ids, Normals) {
        let mut trial = at.q;
        for r in 0..st.m {
            trial.v[r] += dq[r];
        }
        if !st.free_eps {
            trial = self.s.ctx.with_default_eps(trial);
        }
        let (q, _) = self.filter(&self.s.ctx.clamp(trial));
        // The bounds this step was cut by (their ids).
        let mut kept = Ids::NONE;
        for (i, used) in used.iter().enumerate().take(st.active.n) {
            if *used {
                kept.add(st.active.id[i]);
            }
        }
        let met = self.active_at(&q, st.free_eps, &kept);
        let p = self.s.ctx.point(q);
        (p, kept, met)
    }

    /// Keep the trial point `p` (nearer the target than `at`, or both within the stop):
    /// the working set becomes the bounds met there, with those forced and those that cut
    /// the step (`kept`) where they still hold; the damping shrinks, the radius grows.
    /// True when the phase has settled out of reach.
    #[allow(clippy::too_many_arguments)]
    fn accept(
        &mut self,
        st: &mut Search,
        at: &Point,
        p: Point,
        kept: &Ids,
        met: &Normals,
        len: f64,
        far: bool,
    ) -> bool {
        let (free_eps, m) = (st.free_eps, st.m);
        st.newton |= far && p.err > 0.8 * at.err;
        // Settled out of reach: a step under the tolerance that gained under 1e-2 of
        // it (0.1 um), the nearest tip found to that.
        let settled = p.err > self.s.ctx.tol && len <= self.s.ctx.tol && at.err - p.err <= 1e-2 * self.s.ctx.tol;
        self.s.best = p;
        let before = st.active;
        st.active = *met;
        // Another piece of a bound that cut this step, whose bound still holds here: the
        // kink is near, and the next step respects both pieces (else it crosses the kink
        // again, to be refused).
        let holds = met.ids();
        for i in 0..before.n {
            let id = before.id[i];
            if id >= OTHER_PIECE && kept.has(id) && holds.has(id - OTHER_PIECE) {
                st.active.put(id, &before.v[i], m);
            }
        }
        st.far_refusals = 0;
        st.prior = None;
        st.forced = st.forced.and(kept);
        if st.forced.n > 0 {
            let more = self.active_within(&p.q, free_eps, &st.forced, f64::INFINITY, st.radius, &met.ids());
            st.active.merge(&more, m);
        }
        // The other bounds that cut the step, where the filter left the point within
        // the tolerance of them (the next step would meet them again at once).
        let mut rest = Ids::NONE;
        for &id in &kept.id[..kept.n] {
            if !st.forced.has(id) && !st.active.ids().has(id) {
                rest.add(id);
            }
        }
        if rest.n > 0 {
            let more = self.active_within(&p.q, free_eps, &rest, f64::INFINITY, self.s.ctx.tol, &st.active.ids());
            st.active.merge(&more, m);
        }
        st.rho = (st.rho * 0.1).max(1e-12);
        st.radius = (st.radius * 2.0).min(st.length);
        settled
    }

    /// Refuse the trial from `at` that met the bounds `met`: the retry respects the bounds
    /// met that hold near `at`, stops short of (or, met again, respects) one met far from
    /// it, respects another piece of a bound of the working set, or else damps more on a
    /// quarter of the radius. True when the damping has run out.
    fn refuse(&mut self, st: &mut Search, at: &Point, met: &Normals, len: f64) -> bool {
        let m = st.m;
        if let Some(more) = self.bounds_met_near(&at.q, st.free_eps, &st.active, met) {
            // Bounds met on the way that hold near here too: the retry respects them, at
            // the same damping.
            st.active = more;
        } else if st.active.lacks_any_of(met) {
            self.refused_far(st, at, met, len);
        } else if let Some(more) = st.prior.is_none().then(|| st.active.with_other_pieces(met, m)).flatten() {
            // The trial met a bound of the working set on another piece: the retry
            // respects both pieces, at the same damping.
            st.prior = Some((st.active, len));
            st.active = more;
        } else {
            st.rho *= 10.0;
            st.radius = 0.25 * st.radius.min(len);
            if st.rho > 1e4 {
                return true;
            }
        }
        false
    }

    /// A trial refused for a bound met far from `at`: the retry stops short of it. A
    /// second time, the bound is nearer than the step's length (or the direction the filter
    /// folds the step into is uphill at first order, which no shorter step mends): the
    /// retry respects it as if it were active.
    fn refused_far(&mut self, st: &mut Search, at: &Point, met: &Normals, len: f64) {
        let m = st.m;
        st.far_refusals += 1;
        let mut widened = None;
        if st.far_refusals >= 2 {
            let keep = st.active.ids().or(&met.ids());
            // Within the step's reach by their linearisation; from the third time on
            // at any distance (the filter may fold the step onto a bound its own
            // linearisation puts farther).
            let reach = if st.far_refusals == 2 { len } else { f64::INFINITY };
            let mut all = st.active;
            all.merge(&self.active_within(&at.q, st.free_eps, &keep, f64::INFINITY, reach, &st.active.ids()), m);
            all.add_other_pieces(met, m);
            let again = st.tried.as_ref().is_some_and(|(q, t)| *q == at.q && t.same(&all.ids()));
            widened = (st.active.lacks_any_of(&all) && (!again || len <= self.s.ctx.tol)).then_some(all);
        }
        match widened {
            Some(all) => {
                st.forced = st.forced.or(&all.ids());
                st.prior = Some((st.active, len));
                st.active = all;
                st.far_refusals = 0;
            }
            None => st.radius = 0.5 * len,
        }
    }
}

impl Search {
    /// What the step from `at` of weighted length `len` and model gain `gain` leads to:
    /// the target reached, or settled out of reach (the step below 1e-3 tolerance, or
    /// Newton's model, `newton`, expecting too little), or no step at all. Where the bounds
    /// just made active leave no step, back to the bounds before, at a tenth of the step.
    fn settle(&mut self, ctx: &Ctx, at: &Point, len: f64, gain: f64, newton: bool, far: bool) -> Next {
        if at.err <= ctx.stop && len <= ctx.tol {
            return Next::Stop;
        }
        // Settled out of reach: the step has shrunk below 1e-3 tolerance (10 nm), or the
        // Newton model, which knows the residual's curvature, expects the whole step to
        // bring the tip nearer by under 1e-1 tolerance (1 um).
        let out = at.err > ctx.tol;
        let settled = out && (len <= 1e-3 * ctx.tol || (newton && gain < 1e-1 * ctx.tol * at.err));
        if settled || !(len > 1e-15 * self.length) {
            if let Some((before, refused)) = self.prior.take() {
                // The bounds met leave no step. Met by a step within the tolerance,
                // they hold here: settled. Else back to the bounds before, a tenth of
                // the step.
                if out && refused <= ctx.tol {
                    return Next::Stop;
                }
                self.tried = Some((at.q, self.active.ids()));
                (self.active, self.radius, self.forced) = (before, (0.1 * refused).min(ctx.tol), Ids::NONE);
                return Next::Again;
            }
        }
        if settled {
            return Next::Stop;
        }
        if !(len > 1e-15 * self.length) {
            if far && !self.newton {
                self.newton = true;
                return Next::Again;
            }
            return Next::Stop;
        }
        Next::Trial
    }
}

/// The quadratic model at `at` (Newton's with `newton`, else Gauss-Newton's), from the
/// linearisation `lin`, which is kept across refused trials (they retry from the same
/// point) and renewed when the point moves.
fn linearise<'a>(ctx: &Ctx, lin: &'a mut Option<Linear>, at: &Point, newton: bool, free_eps: bool) -> &'a Quad {
    if lin.as_ref().is_none_or(|l: &Linear| l.q != at.q) {
        let locals = ctx.chain.locals(&at.q);
        let (_, jac) = ctx.chain.assemble(&locals, None);
        *lin = Some(Linear { q: at.q, jac, locals, s: None, quad: None });
    }
    let l = lin.as_mut().expect("just set");
    if newton && l.s.is_none() {
        l.s = Some(ctx.residual_curvature(at, &l.jac, &l.locals, free_eps));
    }
    let s = if newton { l.s.as_ref() } else { None };
    if l.quad.is_none_or(|qd| qd.newton != s.is_some()) {
        l.quad = Some(ctx.quad(at, &l.jac, s, free_eps));
    }
    l.quad.as_ref().expect("just set")
}

impl Ctx {
    /// The step ([`Ctx::step`]) from `at`, orthogonal to each bound of the working set
    /// `active` it would push past (orthonormalised, Gram-Schmidt, in the order of
    /// `active`): the change of q, its weighted length, the model's gain and which bounds
    /// of `active` cut it.
    fn step_within(
        &self,
        at: &Point,
        quad: &Quad,
        free_eps: bool,
        active: &Normals,
        rho: f64,
        radius: f64,
    ) -> ([f64; M_MAX], f64, f64, [bool; NC_MAX]) {
        let m = self.m();
        let mut cut = Normals::NONE;
        let mut used = [false; NC_MAX];
        loop {
            let (dq, len, gain) = self.step(at, quad, free_eps, &cut, rho, radius);
            let mut more = false;
            for (i, n) in active.v[..active.n].iter().enumerate() {
                let out: f64 = (0..m).map(|r| dq[r] * self.w[r] * n[r]).sum();
                if !used[i] && out > 1e-12 * len {
                    used[i] = true;
                    // Gram-Schmidt against the normals already cut.
                    let mut v = *n;
                    for c in &cut.v[..cut.n] {
                        let d = dot(&v, c, m);
                        for r in 0..m {
                            v[r] -= d * c[r];
                        }
                    }
                    if dot(&v, &v, m) > 1e-6 {
                        cut.put(active.id[i], &v, m);
                        more = true;
                    }
                }
            }
            if !more {
                return (dq, len, gain, used);
            }
        }
    }
}
