//! One trust-region step (T5) of the inverse kinematics from an iterate: the projector onto
//! the free rows less the normals of the bounds cut, the curvature of the curvature limits'
//! circles, the capped pull toward the reference, the damped solve and, at a saddle, the
//! most negative curvature.

use super::bounds::Normals;
use super::context::{Ctx, Point, Quad};
use crate::model::dense::{
    MatM, by_dim, dot, hypot, most_negative_curvature, mul_nv, norm, norm3_guarded, project, solve_spd,
};
use crate::model::{M_MAX, S_MAX};

impl Ctx {
    /// The step (T5) from `at`, in the free rows (the strains only with `free_eps`),
    /// orthogonal to the normals `cut`, limited to `radius`: the change of q, the step's
    /// weighted length and (Newton only, else infinite) the model's gain. With `s` (the
    /// residual curvature) a Newton step, else damped least squares. Where the matrix is
    /// not positive definite mu grows until it is, and at a saddle (no gradient, negative
    /// curvature) the step follows the most negative curvature.
    pub(super) fn step(
        &self,
        at: &Point,
        quad: &Quad,
        free_eps: bool,
        cut: &Normals,
        rho: f64,
        radius: f64,
    ) -> ([f64; M_MAX], f64, f64) {
        let m = self.m();
        let e = self.error_vector(at);
        let p = self.projector(free_eps, cut);
        let Quad { ref h, grad, x0, big, newton } = *quad;
        // H, with the curvature along the circles of the curvature limits cut (a copy only
        // then).
        let bent = self.bend_along_limits(at, h, &grad, cut);
        // Without normals P is the free rows' diagonal, which H, the gradient and the pull
        // already keep to: the products would return them unchanged.
        let plain = cut.n == 0;
        let h = bent.as_ref().unwrap_or(h);
        let projected;
        let ph = if plain {
            h
        } else {
            projected = project(&p, h, m);
            &projected
        };
        let grad = if plain { grad } else { mul_nv(&p, &grad, m) };
        let mut x0 = if plain { x0 } else { mul_nv(&p, &x0, m) };
        // The pull is a secondary goal: no longer than the tip error (or the tolerance) and
        // half the trust radius, so it never drives the step.
        let pull = norm(&x0, m);
        let cap = (0.5 * radius).min(norm3_guarded(e).max(self.tol));
        if pull > cap {
            for v in &mut x0[..m] {
                *v *= cap / pull;
            }
        }
        let big = big.max(1e-300);
        // m a constant per design: the solve's loops unrolled (the same sums).
        let (x, mut convex) = by_dim!(solve_damped(ph, &p, &grad, &x0, plain, rho * big, big), m);
        let mut x = x.unwrap_or([0.0; M_MAX]);
        let gn = norm(&grad, m);
        if newton && gn <= 1e-9 * norm3_guarded(e) * big.sqrt() {
            // A saddle: follow the most negative curvature of P H P, if any.
            if let Some(v) = most_negative_curvature(ph, m) {
                for r in 0..m {
                    x[r] = radius * v[r];
                }
                convex = false;
            }
        }
        let x = if plain { x } else { mul_nv(&p, &x, m) };
        // The Newton model's decrease of |e|^2 / 2 over the whole step, before the trust
        // radius (only Newton's is used).
        let gain = if convex && newton {
            let hx = mul_nv(ph, &x, m);
            (0..m).map(|r| x[r] * (grad[r] - 0.5 * hx[r])).sum::<f64>()
        } else {
            f64::INFINITY
        };
        let len = norm(&x, m);
        let shrink = if len > radius { radius / len } else { 1.0 };
        let mut dq = [0.0; M_MAX];
        for r in 0..m {
            dq[r] = x[r] * shrink / self.w[r];
        }
        (dq, len * shrink, gain)
    }

    /// The projector P onto the free rows less the (orthonormal) normals `cut`.
    fn projector(&self, free_eps: bool, cut: &Normals) -> MatM {
        let m = self.m();
        let free = |r: usize| free_eps || !self.is_eps(r);
        let mut p = [[0.0; M_MAX]; M_MAX];
        for r in (0..m).filter(|&r| free(r)) {
            p[r][r] = 1.0;
        }
        for n in &cut.v[..cut.n] {
            for r in 0..m {
                for c in 0..m {
                    p[r][c] -= n[r] * n[c];
                }
            }
        }
        p
    }

    /// H with the curvature of each curvature limit of `cut` that the gradient `grad`
    /// pushes against, or `None` when there is none (planar, or no such limit).
    ///
    /// A section's curvature limit is a circle in (kappa_x, kappa_y): the step along it
    /// sees its curvature, the Lagrangian's lambda d^2 g (lambda the gradient's push
    /// against the bound, 1/R the circle's curvature in the weighted coordinates), so a
    /// tangent step that the filter scales back onto the circle lands where it aimed.
    fn bend_along_limits(&self, at: &Point, h: &MatM, grad: &[f64; M_MAX], cut: &Normals) -> Option<MatM> {
        let mut bent: Option<MatM> = None;
        if self.chain.sm == 3 {
            for &id in &cut.id[..cut.n] {
                if !(1..=S_MAX).contains(&id) {
                    continue;
                }
                let o = (id - 1) * 3;
                let (kx, ky) = (at.q.v[o], at.q.v[o + 1]);
                let kn = hypot(kx, ky);
                let big_r = self.w[o] * kn;
                if !(big_r > 0.0) {
                    continue;
                }
                let nv = [kx / kn, ky / kn];
                let lambda = grad[o] * nv[0] + grad[o + 1] * nv[1];
                if lambda > 0.0 {
                    let h = bent.get_or_insert(*h);
                    for a in 0..2 {
                        for b in 0..2 {
                            let i = if a == b { 1.0 } else { 0.0 };
                            h[o + a][o + b] += lambda / big_r * (i - nv[a] * nv[b]);
                        }
                    }
                }
            }
        }
        bent
    }
}

/// Solve (P H P + mu P + (I - P)) x = P g + mu x0 (T5; `ph` is P H P, `grad` and `x0`
/// already projected) from mu = `mu0` up, by factors of ten (at least 1e-12 `big`) until
/// the matrix is positive definite, at most 40 factorisations: the solution (`None` when
/// none was) and whether the first mu gave it (the model is convex at the damping asked
/// for; else its gain means nothing). With `plain`, P is diagonal (no normals).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn solve_damped(
    ph: &MatM,
    p: &MatM,
    grad: &[f64; M_MAX],
    x0: &[f64; M_MAX],
    plain: bool,
    mu0: f64,
    big: f64,
    m: usize,
) -> (Option<[f64; M_MAX]>, bool) {
    let mut mu = mu0;
    for tries in 0..40 {
        let mut a = *ph;
        let mut rhs = [0.0; M_MAX];
        for r in 0..m {
            // mu P + (I - P): on the diagonal alone when P is (no normals).
            if plain {
                a[r][r] += mu * p[r][r] + (1.0 - p[r][r]);
            } else {
                for c in 0..m {
                    let i = if r == c { 1.0 } else { 0.0 };
                    a[r][c] += mu * p[r][c] + (i - p[r][c]);
                }
            }
            rhs[r] = grad[r] + mu * x0[r];
        }
        match solve_spd(a, &rhs, m) {
            Ok(v) => return (Some(v), tries == 0),
            Err((piv, u)) => {
                // u^T a u = piv and raising mu by d adds d u^T P u to it: every rung of
                // the ladder below mu - piv / u^T P u fails too, so it is skipped (the
                // same mu as climbing it, in fewer factorisations).
                let upu = dot(&u, &mul_nv(p, &u, m), m);
                let need = if upu > 0.0 && piv < 0.0 { mu - 0.5 * piv / upu } else { 0.0 };
                mu = (mu * 10.0).max(1e-12 * big);
                while mu < need {
                    mu = (mu * 10.0).max(1e-12 * big);
                }
            }
        }
    }
    (None, false)
}
