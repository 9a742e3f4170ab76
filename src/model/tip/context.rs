//! The fixed data of one solve ([`Ctx`]) with its quadratic model ([`Point`], [`Quad`]),
//! and the strain box every solve keeps to ([`EPS_BOX`]): what `bounds.rs`, `phase.rs`
//! and `ik.rs` share, so none of them imports another for it.

use super::TipJacobian;
use super::kinematics::{Chain, Local, LocalDerivs, local_derivs};
use crate::model::dense::{MatM, Vec3, hypot, norm3_guarded, sub};
use crate::model::{M_MAX, Manipulator, Model, Q, S_MAX};

/// The inverse kinematics keeps every strain within +-EPS_BOX [-]: each section between
/// half and one and a half times its length. The filter alone allows more on an axially
/// soft design (config/fig11.toml, Ka = 100 N: up to n max_tension / Ka = 1.5, a negative
/// arc length), where the paper's linear model has long stopped meaning anything, and
/// commands refuse |eps| >= 1.
pub const EPS_BOX: f64 = 0.5;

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
    pub(super) fn new(model: &Model, target: Vec3, current: &Q, tol: f64) -> Ctx {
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

/// The weights w of the metric |W dq| (W = diag(w)) in which [`ik`](super::ik) measures how near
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
