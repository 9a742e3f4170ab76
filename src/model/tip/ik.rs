//! The inverse kinematics' settings and result, the fixed data of one solve ([`Ctx`]) with
//! its quadratic model, and the entry points [`ik`] and [`ik_with`]: the start, the cold
//! start, phase A and phase B (`phase.rs` iterates one phase, `step.rs` takes one step).

use super::TipJacobian;
use super::bounds::EPS_BOX;
use super::kinematics::{Chain, Local, LocalDerivs, arc_through, local_derivs};
use super::phase::Run;
use crate::model::dense::{MatM, Vec3, hypot, norm3_guarded, sub};
use crate::model::filter::ClipReason;
use crate::model::{M_MAX, Manipulator, Model, Q, S_MAX};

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

/// The fixed data of one solve.
pub(super) struct Ctx {
    /// The design's arcs.
    pub(super) chain: Chain,
    /// The tip's target [m].
    pub(super) target: Vec3,
    /// The weight of each row of q: kappa_j's [m^2], eps_j's [m].
    pub(super) w: [f64; M_MAX],
    /// The configuration the solution should be nearest: the current curvatures, the
    /// default strains.
    pub(super) q_ref: Q,
    /// The default strain [-].
    pub(super) default_eps: f64,
    /// Each section's curvature limit [1/m] (infinite: none).
    pub(super) kmax: [f64; S_MAX],
    /// The iterate stops once within `stop` of the target with a step below `tol` [m].
    pub(super) stop: f64,
    /// The reach tolerance [m] ([`IkOptions::tol`]).
    pub(super) tol: f64,
}

/// One iterate: a feasible q, its tip and its error.
#[derive(Clone, Copy)]
pub(super) struct Point {
    /// The configuration.
    pub(super) q: Q,
    /// Its tip [m].
    pub(super) tip: Vec3,
    /// The tip's distance from the target [m].
    pub(super) err: f64,
}

/// [`Ctx::quad`]: the quadratic model at one iterate.
#[derive(Clone, Copy)]
pub(super) struct Quad {
    /// G^T G, less the residual curvature for Newton.
    pub(super) h: MatM,
    /// G^T e.
    pub(super) grad: [f64; M_MAX],
    /// The pull toward the reference, W (q_ref - q).
    pub(super) x0: [f64; M_MAX],
    /// The largest diagonal entry of G^T G, the scale of the damping.
    pub(super) big: f64,
    /// With the residual curvature (Newton).
    pub(super) newton: bool,
}

impl Ctx {
    /// The fixed data of a solve of `model` toward `target` from `current`, reached within
    /// `tol` [m].
    fn new(model: &Model, target: Vec3, current: &Q, tol: f64) -> Ctx {
        let chain = Chain::of(&model.man);
        let (k, sm) = (chain.k, chain.sm);
        debug_assert_eq!(current.m, k * sm, "current has the design's dimension");
        let w = ik_metric(&model.man);
        let default_eps = model.default_eps;
        let mut q_ref = *current;
        for j in 0..k {
            q_ref.v[j * sm + sm - 1] = default_eps;
        }
        let mut kmax = [f64::INFINITY; S_MAX];
        match &model.coupled {
            Some(c) => {
                for (j, s) in c.sections().enumerate() {
                    kmax[j] = s.max_curvature.unwrap_or(f64::INFINITY);
                }
            }
            None => kmax[0] = model.filter.limits().max_curvature.unwrap_or(f64::INFINITY),
        }
        Ctx { chain, target, w, q_ref, default_eps, kmax, stop: tol * 0.1, tol }
    }

    /// The dimension of q.
    pub(super) fn m(&self) -> usize {
        self.chain.k * self.chain.sm
    }

    /// The iterate at the feasible q.
    pub(super) fn point(&self, q: Q) -> Point {
        let tip = self.chain.frame(&q).0;
        Point { q, tip, err: norm3_guarded(sub(self.target, tip)) }
    }

    /// With every strain the default one (phase A's request).
    pub(super) fn with_default_eps(&self, mut q: Q) -> Q {
        for j in 0..self.chain.k {
            q.v[j * self.chain.sm + self.chain.sm - 1] = self.default_eps;
        }
        q
    }

    /// `q` with each strain within [`EPS_BOX`] and each section's curvature at most
    /// 1 - 1e-12 of its limit: the filter scales a longer one to the limit, which rounding
    /// may leave an ulp past it (so the filter would clip its own output again); inside by
    /// 1e-12, the answer is a fixed point.
    pub(super) fn clamp(&self, mut q: Q) -> Q {
        let sm = self.chain.sm;
        for j in 0..self.chain.k {
            let o = j * sm;
            q.v[o + sm - 1] = q.v[o + sm - 1].clamp(-EPS_BOX, EPS_BOX);
            let ky = if sm == 3 { q.v[o + 1] } else { 0.0 };
            let n = hypot(q.v[o], ky);
            let lim = self.kmax[j] * (1.0 - 1e-12);
            if n > lim {
                q.v[o] *= lim / n;
                if sm == 3 {
                    q.v[o + 1] *= lim / n;
                }
            }
        }
        q
    }

    /// Row r is a strain.
    pub(super) fn is_eps(&self, r: usize) -> bool {
        r % self.chain.sm == self.chain.sm - 1
    }

    /// The residual curvature S = sum_i e_i d^2 p_i / dq^2 at `at` (e the tip error), by
    /// forward differences of the analytic Jacobian over the free rows: the term
    /// Gauss-Newton leaves out, which matters when the target is far out of reach.
    pub(super) fn residual_curvature(
        &self,
        at: &Point,
        jac: &TipJacobian,
        locals: &[(Local, LocalDerivs); S_MAX],
        free_eps: bool,
    ) -> MatM {
        let m = self.m();
        let e = self.error_vector(at);
        let mut s = [[0.0; M_MAX]; M_MAX];
        // A change of q_c changes only its own section's arc (`locals`: each one's at q).
        for c in (0..m).filter(|&c| free_eps || !self.is_eps(c)) {
            let h = 1e-6 * (1.0 + at.q.v[c].abs());
            let mut qh = at.q;
            qh.v[c] += h;
            let j = c / self.chain.sm;
            let (kx, ky, sj) = self.chain.section(&qh, j);
            let (_, jh) = self.chain.assemble(locals, Some((j, &local_derivs(kx, ky, sj))));
            for r in 0..m {
                s[r][c] = (0..3).map(|i| e[i] * (jh[i][r] - jac[i][r])).sum::<f64>() / h;
            }
        }
        for r in 0..m {
            for c in 0..r {
                let v = 0.5 * (s[r][c] + s[c][r]);
                s[r][c] = v;
                s[c][r] = v;
            }
        }
        s
    }

    /// The tip error target - p, less its y component on a planar design (beyond any q).
    pub(super) fn error_vector(&self, at: &Point) -> Vec3 {
        let mut e = sub(self.target, at.tip);
        if self.chain.sm == 2 {
            e[1] = 0.0;
        }
        e
    }

    /// The quadratic model of |e|^2 / 2 at `at` in the weighted coordinates over the free
    /// rows: G^T G less the residual curvature `s` (Newton) or not (Gauss-Newton), the
    /// gradient G^T e and the pull toward the reference (G the weighted Jacobian).
    pub(super) fn quad(&self, at: &Point, jac: &TipJacobian, s: Option<&MatM>, free_eps: bool) -> Quad {
        let m = self.m();
        let e = self.error_vector(at);
        let free = |r: usize| free_eps || !self.is_eps(r);
        let mut gw = [[0.0; M_MAX]; 3];
        let mut x0 = [0.0; M_MAX];
        for r in (0..m).filter(|&r| free(r)) {
            for i in 0..3 {
                gw[i][r] = jac[i][r] / self.w[r];
            }
            x0[r] = self.w[r] * (self.q_ref.v[r] - at.q.v[r]);
        }
        let mut h = [[0.0; M_MAX]; M_MAX];
        let mut grad = [0.0; M_MAX];
        let mut big: f64 = 0.0;
        for r in 0..m {
            grad[r] = (0..3).map(|i| gw[i][r] * e[i]).sum();
            for c in 0..m {
                h[r][c] = (0..3).map(|i| gw[i][r] * gw[i][c]).sum::<f64>();
                if let Some(s) = s {
                    if free(r) && free(c) {
                        h[r][c] -= s[r][c] / (self.w[r] * self.w[c]);
                    }
                }
            }
            big = big.max((0..3).map(|i| gw[i][r] * gw[i][r]).sum::<f64>());
        }
        Quad { h, grad, x0, big, newton: s.is_some() }
    }
}

/// The weights w of the metric |W dq| (W = diag(w)) in which [`ik`] measures how near
/// two configurations are, and its trust region: per section, lb_j (lb_j / 2 + the bending
/// length beyond section j) [m^2] for each curvature row and lb_j \[m\] for the strain row,
/// so a unit of each moves the tip by about a metre near the straight pose.
pub fn ik_metric(man: &Manipulator) -> [f64; M_MAX] {
    let chain = Chain::of(man);
    let (k, sm) = (chain.k, chain.sm);
    let mut w = [0.0; M_MAX];
    for j in 0..k {
        let beyond: f64 = chain.lb[j + 1..k].iter().sum();
        for c in 0..sm - 1 {
            w[j * sm + c] = chain.lb[j] * (0.5 * chain.lb[j] + beyond);
        }
        w[j * sm + sm - 1] = chain.lb[j];
    }
    w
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
