//! The forward kinematics of the chained arcs: one arc (T1, T2) and its derivatives, the
//! chain base to tip (T3) and its Jacobian (T4), and the public [`tip`], [`tip_frame`] and
//! [`tip_jacobian`] (the module doc of [`super`] has the equations).

use super::TipJacobian;
use crate::model::dense::{IDENTITY, Mat3, Vec3, add, mul_m, mul_tv, mul_v, scale, sub};
use crate::model::{M_MAX, Manipulator, Q, S_MAX};

/// The arc lengths and layout of a design: what the kinematics needs of a [`Manipulator`].
#[derive(Clone, Copy, Debug)]
pub(super) struct Chain {
    /// Number of sections k.
    pub(super) k: usize,
    /// Rows per section (2 planar, 3 spatial).
    pub(super) sm: usize,
    /// Each section's bending length lb_j [m].
    pub(super) lb: [f64; S_MAX],
}

impl Chain {
    /// The chain of `man`.
    pub(super) fn of(man: &Manipulator) -> Chain {
        let mut lb = [0.0; S_MAX];
        for (j, l) in lb.iter_mut().enumerate().take(man.k) {
            *l = man.l0[j * man.sec_m];
        }
        Chain { k: man.k, sm: man.sec_m, lb }
    }

    /// Section j's curvature vector and arc length s_j = lb_j (1 - eps_j).
    pub(super) fn section(&self, q: &Q, j: usize) -> (f64, f64, f64) {
        let o = j * self.sm;
        let ky = if self.sm == 3 { q.v[o + 1] } else { 0.0 };
        (q.v[o], ky, self.lb[j] * (1.0 - q.v[o + self.sm - 1]))
    }

    /// The tip and the tip frame at q (T2, T3).
    pub(super) fn frame(&self, q: &Q) -> (Vec3, Mat3) {
        let mut p = [0.0; 3];
        let mut r = IDENTITY;
        for j in 0..self.k {
            let (kx, ky, s) = self.section(q, j);
            let a = local(kx, ky, s);
            p = add(p, mul_v(&r, a.p));
            r = mul_m(&r, &a.r);
        }
        (p, r)
    }

    /// The tip and its Jacobian at q (T4).
    pub(super) fn jacobian(&self, q: &Q) -> (Vec3, TipJacobian) {
        self.assemble(&self.locals(q), None)
    }

    /// Each section's arc and its derivatives at q.
    pub(super) fn locals(&self, q: &Q) -> [(Local, LocalDerivs); S_MAX] {
        let mut out = [(Local::default(), LocalDerivs::default()); S_MAX];
        for (j, o) in out.iter_mut().enumerate().take(self.k) {
            let (kx, ky, s) = self.section(q, j);
            *o = local_derivs(kx, ky, s);
        }
        out
    }

    /// The tip and its Jacobian from each section's arc (section j's replaced by `other`'s
    /// second when given: the others are the same when only section j's q changes).
    pub(super) fn assemble(
        &self,
        locals: &[(Local, LocalDerivs); S_MAX],
        other: Option<(usize, &(Local, LocalDerivs))>,
    ) -> (Vec3, TipJacobian) {
        let at = |j: usize| match other {
            Some((i, o)) if i == j => o,
            _ => &locals[j],
        };
        let mut jac = [[0.0; M_MAX]; 3];
        let mut rpre = [IDENTITY; S_MAX + 1];
        let mut ppre = [[0.0; 3]; S_MAX + 1];
        for j in 0..self.k {
            let a = &at(j).0;
            ppre[j + 1] = add(ppre[j], mul_v(&rpre[j], a.p));
            rpre[j + 1] = mul_m(&rpre[j], &a.r);
        }
        let tip = ppre[self.k];
        for j in 0..self.k {
            let d = &at(j).1;
            // The tip in section j's tip frame.
            let rj = mul_tv(&rpre[j + 1], sub(tip, ppre[j + 1]));
            let mut cols = [[0.0; 3]; 3];
            for (c, col) in cols.iter_mut().enumerate() {
                *col = mul_v(&rpre[j], add(d.dp[c], mul_v(&d.dr[c], rj)));
            }
            let o = j * self.sm;
            let eps_col = scale(cols[2], -self.lb[j]);
            let used: &[Vec3] = if self.sm == 3 { &[cols[0], cols[1], eps_col] } else { &[cols[0], eps_col] };
            for (c, col) in used.iter().enumerate() {
                for i in 0..3 {
                    jac[i][o + c] = col[i];
                }
            }
        }
        (tip, jac)
    }

    /// The whole length at the strains of `q` [m].
    pub(super) fn length(&self, q: &Q) -> f64 {
        (0..self.k).map(|j| self.section(q, j).2).sum()
    }
}

/// The tip position p(q) \[m\] in the base frame (T1, T3).
pub fn tip(man: &Manipulator, q: &Q) -> Vec3 {
    Chain::of(man).frame(q).0
}

/// The tip position \[m\] and the tip frame's orientation (T2, T3): column c of the matrix is
/// the tip frame's axis c in the base frame (column 2 the tangent at the tip).
pub fn tip_frame(man: &Manipulator, q: &Q) -> (Vec3, Mat3) {
    Chain::of(man).frame(q)
}

/// The tip position \[m\] and the Jacobian dp/dq (T4), analytic.
pub fn tip_jacobian(man: &Manipulator, q: &Q) -> (Vec3, TipJacobian) {
    Chain::of(man).jacobian(q)
}

// ---------------------------------------------------------------------------------------
// One arc.

/// One section's tip position and frame in its base frame.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Local {
    pub(super) p: Vec3,
    pub(super) r: Mat3,
}

/// Derivatives of [`Local`] with respect to kappa_x, kappa_y and s.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct LocalDerivs {
    dp: [Vec3; 3],
    dr: [Mat3; 3],
}

/// A(t) = sin(theta)/theta, B(t) = (1 - cos theta)/theta^2 of t = theta^2, and dA/dt, dB/dt.
fn arc_coeffs(t: f64) -> [f64; 4] {
    if t < 0.25 {
        // Taylor series in t: A = sum (-t)^n / (2n+1)!, B = sum (-t)^n / (2n+2)!; the first
        // term left out is below 1e-17 at t = 1/4.
        const FA: [f64; 8] = [1.0, 6.0, 120.0, 5040.0, 362880.0, 39916800.0, 6227020800.0, 1307674368000.0];
        const FB: [f64; 8] = [2.0, 24.0, 720.0, 40320.0, 3628800.0, 479001600.0, 87178291200.0, 20922789888000.0];
        let (mut a, mut b, mut da, mut db) = (0.0, 0.0, 0.0, 0.0);
        for n in (0..8).rev() {
            let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
            a = a * t + sign / FA[n];
            b = b * t + sign / FB[n];
            if n >= 1 {
                da = da * t + sign * n as f64 / FA[n];
                db = db * t + sign * n as f64 / FB[n];
            }
        }
        [a, b, da, db]
    } else {
        let th = t.sqrt();
        // From the half angle: sin theta = 2 sin(theta/2) cos(theta/2) and 1 - cos theta =
        // 2 sin^2(theta/2) without cancellation.
        let (h, hc) = (0.5 * th).sin_cos();
        let (s, omc) = (2.0 * h * hc, 2.0 * h * h);
        let c = 1.0 - omc;
        [s / th, omc / t, (th * c - s) / (2.0 * th * t), (th * s - 2.0 * omc) / (2.0 * t * t)]
    }
}

/// (T1, T2) of one arc: curvature (kx, ky) [1/m], length s [m].
pub(super) fn local(kx: f64, ky: f64, s: f64) -> Local {
    let (a, b) = (s * ky, -s * kx);
    let t = a * a + b * b;
    let [ca, cb, _, _] = arc_coeffs(t);
    local_of(a, b, t, ca, cb, s)
}

/// [`local`] from the rotation vector (a, b), t = a^2 + b^2 and A(t), B(t).
fn local_of(a: f64, b: f64, t: f64, ca: f64, cb: f64, s: f64) -> Local {
    Local {
        p: [s * cb * b, -s * cb * a, s * ca],
        r: [
            [1.0 - cb * b * b, cb * a * b, ca * b],
            [cb * a * b, 1.0 - cb * a * a, -ca * a],
            [-ca * b, ca * a, 1.0 - cb * t],
        ],
    }
}

/// [`local`] and its derivatives with respect to kx, ky and s.
pub(super) fn local_derivs(kx: f64, ky: f64, s: f64) -> (Local, LocalDerivs) {
    let (a, b) = (s * ky, -s * kx);
    let t = a * a + b * b;
    let [ca, cb, da, db] = arc_coeffs(t);
    let l = local_of(a, b, t, ca, cb, s);
    // With respect to the rotation vector's components a = s ky and b = -s kx.
    let pa = [2.0 * a * db * b, -(2.0 * a * db * a + cb), 2.0 * a * da];
    let pb = [2.0 * b * db * b + cb, -2.0 * b * db * a, 2.0 * b * da];
    let r01a = 2.0 * a * db * a * b + cb * b;
    let r02a = 2.0 * a * da * b;
    let ra = [
        [-2.0 * a * db * b * b, r01a, r02a],
        [r01a, -2.0 * a * db * a * a - 2.0 * cb * a, -2.0 * a * da * a - ca],
        [-r02a, 2.0 * a * da * a + ca, -2.0 * a * db * t - 2.0 * a * cb],
    ];
    let r01b = 2.0 * b * db * a * b + cb * a;
    let r02b = 2.0 * b * da * b + ca;
    let rb = [
        [-2.0 * b * db * b * b - 2.0 * cb * b, r01b, r02b],
        [r01b, -2.0 * b * db * a * a, -2.0 * b * da * a],
        [-r02b, 2.0 * b * da * a, -2.0 * b * db * t - 2.0 * b * cb],
    ];
    let unit_p = [cb * b, -cb * a, ca];
    let mut d = LocalDerivs::default();
    for i in 0..3 {
        d.dp[0][i] = -s * s * pb[i];
        d.dp[1][i] = s * s * pa[i];
        d.dp[2][i] = unit_p[i] + s * (ky * pa[i] - kx * pb[i]);
        for c in 0..3 {
            d.dr[0][i][c] = -s * rb[i][c];
            d.dr[1][i][c] = s * ra[i][c];
            d.dr[2][i][c] = ky * ra[i][c] - kx * rb[i][c];
        }
    }
    (l, d)
}

/// The one arc from the origin, tangent to z, through `p`: its curvature vector (T1's
/// -kappa u) and length, or `None` when no such arc exists (p on or behind the base axis).
pub(super) fn arc_through(p: Vec3) -> Option<(f64, f64, f64)> {
    let r = p[0].hypot(p[1]);
    let d2 = r * r + p[2] * p[2];
    if !(r > 1e-12 * d2.sqrt()) {
        return (p[2] > 0.0).then_some((0.0, 0.0, p[2]));
    }
    // The circle through the origin tangent to z: (r - 1/kappa)^2 + z^2 = 1/kappa^2, and
    // theta = 2 atan2(r, z) in [0, 2 pi).
    let kappa = 2.0 * r / d2;
    let s = d2 * r.atan2(p[2]) / r;
    Some((-kappa * p[0] / r, -kappa * p[1] / r, s))
}
