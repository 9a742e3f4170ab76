//! Task-space kinematics of the tip: forward kinematics, its Jacobian, the inverse
//! kinematics the control thread runs, and a sampled workspace.
//!
//! # Conventions
//!
//! The base frame has z along the straight manipulator; x and y are the axes in which the
//! tendon positions `[x, y]` are given. Section j (base first) is a circular arc (the
//! paper's constant curvature, Section II-A) of length s_j = lb_j (1 - eps_j), eps
//! compression positive (eq. 25's strain), whose curvature vector k_j = (kappa_x, kappa_y)_j
//! is given in its own base frame. The frames chain base to tip without twist: section j's
//! base frame is section j-1's tip frame. A section bends toward the tendons that carry its
//! moment, i.e. toward u = -k / |k| in its cross-section (a positive kappa_x moves the tip
//! toward -x; [`Manipulator::d_max_towards`] uses the same rule). Planar designs
//! (q = [kappa, eps] per section) bend in the x-z plane with the same sign rule.
//!
//! For one section, with kappa = |k| and theta = kappa s:
//!
//! ```text
//!   p = u (1 - cos theta) / kappa + z sin theta / kappa                      (T1)
//!   R = exp([w]x),  w = s (kappa_y, -kappa_x, 0) = theta (z x u)             (T2)
//! ```
//!
//! i.e. the tip frame is the base frame rotated about z x u by theta (Rodrigues:
//! R = I + A [w]x + B [w]x^2 with A = sin theta / theta and B = (1 - cos theta) / theta^2),
//! and p = s (B w_y, -B w_x, A). A and B and their derivatives are evaluated as functions
//! of t = theta^2, by Taylor series below t = 1/4, so nothing divides by kappa and every
//! derivative is continuous through the straight pose. The whole chain is
//! p = p_1 + R_1 (p_2 + R_2 (p_3 + ...)) (T3), and its Jacobian (T4) is
//! dp/dq_j = R_1 ... R_(j-1) (dp_j/dq_j + dR_j/dq_j r_j), r_j the tip in section j's tip frame.
//!
//! # Inverse kinematics
//!
//! [`ik`] takes, among the feasible configurations (those the input filter (35) leaves
//! unchanged, [`Model::filter_q`]), the one whose tip is nearest the target and, where
//! several reach it, the one nearest the current configuration. It is a trust-region
//! Levenberg-Marquardt iteration on the tip error e, warm-started from the current
//! configuration, with the filter as the projection after every trial step. In the
//! weighted coordinates x = W q of [`ik_metric`] (a unit of each row moves the tip about a
//! metre), with G = J W^-1 and P the projector onto the free rows less the normals of the
//! bounds the step would push past, a step solves
//!
//! ```text
//!   (P (G^T G - S_w) P + mu P + (I - P)) dx = P G^T e + mu x0                 (T5)
//! ```
//!
//! With S = 0 this is damped least squares, dx = x0 + G^T (G G^T + mu)^-1 (e - G x0) on the
//! free rows: the least-norm step, plus x0, the pull toward the reference (the current
//! curvatures, the default strains) in the null space of G, so a reached target converges
//! to the reaching configuration nearest the current one (to first order; the pull is
//! capped at the tip error, so it never drives a step). A step is kept only when it brings
//! the tip nearer (mu shrinks, the trust radius grows), else retried with more damping and
//! a quarter of the radius; the radius starts at four times the tip error.
//!
//! Bounds: at each point the iteration asks which are active and takes each one's exact
//! outward normal: a section's curvature at its limit (radial), a strain at the least or
//! largest of its range (with several sections that range moves with both sections'
//! curvatures and the next section's strain: [`super::coupled`]'s step 3), and the tension
//! ceiling (the gradient of the resolver's largest tension: the optimal dual vertex of
//! exact minimax in closed form, else forward differences). The strain range and the
//! minimax optimum are piecewise linear in q, so forward differences give the gradient of
//! the piece. A bound met by a rejected trial is respected by the retry when it holds near
//! the current point too (within 1e-5, as one cut by the step just kept: a step may end a
//! hair inside a bound whose normal changes across it), else the retry stops short of it.
//!
//! Out of reach the iteration slides along the boundary toward the nearest reachable tip,
//! with the boundary's shape in the step: a section's curvature limit is a circle, whose
//! curvature enters the matrix as the Lagrangian's lambda d^2 g (lambda the gradient's push
//! against the bound), so a tangent step that the filter scales back onto the circle lands
//! where it aimed. A bound met twice in a row from the same point joins the working set
//! (first if its linearisation puts it within the step's reach, then at any distance: the
//! filter may fold a step onto a bound) and stays while the steps are cut by it; a bound of
//! the working set met on another piece (past a kink of the ceiling or a strain range) adds
//! that piece's normal. A working set that leaves no step is the optimum when a step within
//! the tolerance met its bounds; else the retry goes back to the bounds before, at a tenth
//! of the step. It stops once its step or its gain is below 1e-3 of the tolerance (10 nm),
//! or the Newton model (below) expects the whole step to gain under 1e-2 of it.
//!
//! Far out of reach (the error above 100 tolerances and Gauss-Newton gaining under 20 % a
//! step), S_w is the residual's curvature, S = sum_i e_i d^2 p_i / dq^2 (forward differences
//! of the analytic Jacobian, no filter calls), which Gauss-Newton leaves out: Newton's
//! step; at a saddle (no gradient: a target on the axis of the straight pose) the step
//! follows the most negative curvature.
//!
//! Strains are kept as the filter makes of the default strain while the curvatures alone
//! can reach (phase A, two or more sections: they reach a volume); only when they cannot
//! does the iteration free the strains too (phase B; always for one section, whose tip at
//! a fixed strain lies on a thin shell). Phase B starts from the better of phase A's end
//! and the current configuration, so a held target never moves the tip away. A target
//! more than 5 % of the length away (a cold start) is also tried from the arc through it.
//! Everything is fixed-size: no allocation, at most [`IkOptions::max_iter`] filter calls.
//!
//! It is a local method. From a cold start, a target behind the base (a long curl away)
//! takes several solves, each warm-started from the last (a held target, as the control
//! thread does), and one deep inside the workspace that needs an S of several sections may
//! end in a local optimum; along a path, where the control thread works, it follows.

use super::coupled::Coupled;
use super::filter::{ClipReason, InputFilter};
use super::{M_MAX, Manipulator, Model, Q, S_MAX};
use std::f64::consts::TAU;

/// A point or vector in the base frame [m].
pub type Vec3 = [f64; 3];

/// A rotation, row-major: `r[i][c]` is component i (in the base frame) of the rotated
/// frame's axis c.
pub type Mat3 = [[f64; 3]; 3];

/// The tip Jacobian dp/dq [m per unit of q]: 3 rows (x, y, z), the first m columns used,
/// one per row of q (kappa [1/m] and eps [-] columns, section by section, base first).
pub type TipJacobian = [[f64; M_MAX]; 3];

/// The arc lengths and layout of a design: what the kinematics needs of a [`Manipulator`].
#[derive(Clone, Copy, Debug)]
struct Chain {
    k: usize,
    sm: usize,
    lb: [f64; S_MAX],
}

impl Chain {
    fn of(man: &Manipulator) -> Chain {
        let mut lb = [0.0; S_MAX];
        for (j, l) in lb.iter_mut().enumerate().take(man.k) {
            *l = man.l0[j * man.sec_m];
        }
        Chain { k: man.k, sm: man.sec_m, lb }
    }

    /// Section j's curvature vector and arc length s_j = lb_j (1 - eps_j).
    fn section(&self, q: &Q, j: usize) -> (f64, f64, f64) {
        let o = j * self.sm;
        let ky = if self.sm == 3 { q.v[o + 1] } else { 0.0 };
        (q.v[o], ky, self.lb[j] * (1.0 - q.v[o + self.sm - 1]))
    }

    fn frame(&self, q: &Q) -> (Vec3, Mat3) {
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

    fn jacobian(&self, q: &Q) -> (Vec3, TipJacobian) {
        self.assemble(&self.locals(q), None)
    }

    /// Each section's arc and its derivatives at q.
    fn locals(&self, q: &Q) -> [(Local, LocalDerivs); S_MAX] {
        let mut out = [(Local::default(), LocalDerivs::default()); S_MAX];
        for (j, o) in out.iter_mut().enumerate().take(self.k) {
            let (kx, ky, s) = self.section(q, j);
            *o = local_derivs(kx, ky, s);
        }
        out
    }

    /// The tip and its Jacobian from each section's arc (section j's replaced by `other`'s
    /// second when given: the others are the same when only section j's q changes).
    fn assemble(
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
    fn length(&self, q: &Q) -> f64 {
        (0..self.k).map(|j| self.section(q, j).2).sum()
    }
}

/// The tip position p(q) [m] in the base frame (T1, T3).
pub fn tip(man: &Manipulator, q: &Q) -> Vec3 {
    Chain::of(man).frame(q).0
}

/// The tip position [m] and the tip frame's orientation (T2, T3): column c of the matrix is
/// the tip frame's axis c in the base frame (column 2 the tangent at the tip).
pub fn tip_frame(man: &Manipulator, q: &Q) -> (Vec3, Mat3) {
    Chain::of(man).frame(q)
}

/// The tip position [m] and the Jacobian dp/dq (T4), analytic.
pub fn tip_jacobian(man: &Manipulator, q: &Q) -> (Vec3, TipJacobian) {
    Chain::of(man).jacobian(q)
}

// ---------------------------------------------------------------------------------------
// One arc.

const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// One section's tip position and frame in its base frame.
#[derive(Clone, Copy, Debug, Default)]
struct Local {
    p: Vec3,
    r: Mat3,
}

/// Derivatives of [`Local`] with respect to kappa_x, kappa_y and s.
#[derive(Clone, Copy, Debug, Default)]
struct LocalDerivs {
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
fn local(kx: f64, ky: f64, s: f64) -> Local {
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
fn local_derivs(kx: f64, ky: f64, s: f64) -> (Local, LocalDerivs) {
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
fn arc_through(p: Vec3) -> Option<(f64, f64, f64)> {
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

// ---------------------------------------------------------------------------------------
// Small dense algebra.

fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// The Euclidean length of `a`, finite for every finite `a` (the sum of squares overflows
/// past 1.3e154 m: then it is taken on `a` scaled by its largest component).
fn norm(a: Vec3) -> f64 {
    let s = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
    if s.is_finite() {
        return s.sqrt();
    }
    let m = a[0].abs().max(a[1].abs()).max(a[2].abs());
    if !m.is_finite() {
        return m;
    }
    let (x, y, z) = (a[0] / m, a[1] / m, a[2] / m);
    m * (x * x + y * y + z * z).sqrt()
}

fn mul_v(r: &Mat3, v: Vec3) -> Vec3 {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

/// r^T v.
fn mul_tv(r: &Mat3, v: Vec3) -> Vec3 {
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

fn mul_m(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// a b for the leading m x m blocks.
fn mul_n(a: &[[f64; M_MAX]; M_MAX], b: &[[f64; M_MAX]; M_MAX], m: usize) -> [[f64; M_MAX]; M_MAX] {
    let mut c = [[0.0; M_MAX]; M_MAX];
    for i in 0..m {
        for k in 0..m {
            if a[i][k] != 0.0 {
                for j in 0..m {
                    c[i][j] += a[i][k] * b[k][j];
                }
            }
        }
    }
    c
}

/// P H P for symmetric P and H (leading m x m blocks): H P, then P of it on and above
/// the diagonal, mirrored.
fn project(p: &[[f64; M_MAX]; M_MAX], h: &[[f64; M_MAX]; M_MAX], m: usize) -> [[f64; M_MAX]; M_MAX] {
    let t = mul_n(h, p, m);
    let mut c = [[0.0; M_MAX]; M_MAX];
    for i in 0..m {
        for j in i..m {
            let v: f64 = (0..m).map(|k| p[i][k] * t[k][j]).sum();
            c[i][j] = v;
            c[j][i] = v;
        }
    }
    c
}

/// a v for the leading m x m block.
fn mul_nv(a: &[[f64; M_MAX]; M_MAX], v: &[f64; M_MAX], m: usize) -> [f64; M_MAX] {
    let mut y = [0.0; M_MAX];
    for i in 0..m {
        y[i] = (0..m).map(|k| a[i][k] * v[k]).sum();
    }
    y
}

/// Solve the symmetric positive definite m x m system a x = b (Cholesky). When a is not
/// numerically positive definite: the first pivot that fails (its value s) and the vector
/// u = (-B^-1 b, 1, 0...) of the leading block [[B, b], [b^T, c]] where it failed, so
/// u^T a u = s: the witness that a is not positive definite.
fn solve_spd(mut a: [[f64; M_MAX]; M_MAX], b: &[f64; M_MAX], m: usize) -> Result<[f64; M_MAX], (f64, [f64; M_MAX])> {
    // In place: L overwrites the lower triangle of a as it is computed (each entry read
    // before it is written).
    let l = &mut a;
    for i in 0..m {
        for j in 0..=i {
            let s = l[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if !(s > 1e-14 * l[i][i].abs()) {
                    // Row i of L so far is L_B^-1 b; B^-1 b = L_B^-T of it.
                    let mut u = [0.0; M_MAX];
                    for r in (0..i).rev() {
                        u[r] = (l[i][r] - (r + 1..i).map(|k| l[k][r] * u[k]).sum::<f64>()) / l[r][r];
                    }
                    for v in &mut u[..i] {
                        *v = -*v;
                    }
                    u[i] = 1.0;
                    return Err((s, u));
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; M_MAX];
    for i in 0..m {
        y[i] = (b[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0; M_MAX];
    for i in (0..m).rev() {
        x[i] = (y[i] - (i + 1..m).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    Ok(x)
}

/// The unit eigenvector of the most negative eigenvalue of the symmetric m x m block of
/// `a`, or `None` when none is below -1e-9 of the largest (fixed-size, no allocation).
fn most_negative_curvature(a: &[[f64; M_MAX]; M_MAX], m: usize) -> Option<[f64; M_MAX]> {
    let mat = nalgebra::SMatrix::<f64, M_MAX, M_MAX>::from_fn(|r, c| if r < m && c < m { a[r][c] } else { 0.0 });
    let eig = nalgebra::SymmetricEigen::new(mat);
    let top = eig.eigenvalues.iter().fold(0.0f64, |t, v| t.max(v.abs()));
    let (i, lam) = eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    if !(*lam < -1e-9 * top) {
        return None;
    }
    let mut v = [0.0; M_MAX];
    for r in 0..m {
        v[r] = eig.eigenvectors[(r, i)];
    }
    Some(v)
}

// ---------------------------------------------------------------------------------------
// Inverse kinematics.

/// The settings of [`ik_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// Most filter calls (trial steps and the cold-start candidate) per solve: the bound
    /// on its time [-].
    pub max_iter: usize,
    /// A tip within this distance of the target has reached it [m].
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
    /// Its tip [m].
    pub tip: Vec3,
    /// The distance from the tip to the target [m].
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

/// The inverse kinematics keeps every strain within +-EPS_BOX [-]: each section between
/// half and one and a half times its length. The filter alone allows more on an axially
/// soft design (config/fig11.toml, Ka = 100 N: up to n max_tension / Ka = 1.5, a negative
/// arc length), where the paper's linear model has long stopped meaning anything, and
/// commands refuse |eps| >= 1.
pub const EPS_BOX: f64 = 0.5;

/// Most constraint normals one step respects: a curvature and a strain bound per section,
/// the tension ceiling, and another piece of one past a kink ([`OTHER_PIECE`]; more where there
/// are fewer sections).
const NC_MAX: usize = 2 * S_MAX + 2;

/// Outward normals of bounds, in the weighted coordinates (unit length, zero outside the
/// free rows), each with the bound it belongs to.
#[derive(Clone, Copy)]
struct Normals {
    n: usize,
    v: [[f64; M_MAX]; NC_MAX],
    id: [usize; NC_MAX],
}

/// The bound ids of [`Normals`]: the ceiling, then each section's curvature, then its strain.
const CEILING: usize = 0;

/// A bound's id plus this: its normal at a trial point beyond a kink (the tension ceiling
/// and the strain ranges are piecewise linear in q: past a kink another piece holds).
const OTHER_PIECE: usize = 64;

/// A set of bound ids (as in [`Normals`]).
#[derive(Clone, Copy, PartialEq)]
struct Ids {
    n: usize,
    id: [usize; NC_MAX],
}

impl Ids {
    const NONE: Ids = Ids { n: 0, id: [0; NC_MAX] };

    fn has(&self, id: usize) -> bool {
        self.id[..self.n].contains(&id)
    }

    /// Add `id` (once; nothing when full).
    fn add(&mut self, id: usize) {
        if !self.has(id) && self.n < NC_MAX {
            self.id[self.n] = id;
            self.n += 1;
        }
    }

    /// The ids of `self` that are also in `o`.
    fn and(&self, o: &Ids) -> Ids {
        let mut out = Ids::NONE;
        for &id in &self.id[..self.n] {
            if o.has(id) {
                out.add(id);
            }
        }
        out
    }

    /// The ids of `self` and of `o`.
    fn or(&self, o: &Ids) -> Ids {
        let mut out = *self;
        for &id in &o.id[..o.n] {
            out.add(id);
        }
        out
    }

    /// The same set as `o`.
    fn same(&self, o: &Ids) -> bool {
        self.n == o.n && o.id[..o.n].iter().all(|&id| self.has(id))
    }
}

impl Normals {
    const NONE: Normals = Normals { n: 0, v: [[0.0; M_MAX]; NC_MAX], id: [0; NC_MAX] };

    /// Add the direction `v` of bound `id` (normalised), replacing an older one of the same
    /// bound; nothing when `v` is zero.
    fn put(&mut self, id: usize, v: &[f64; M_MAX], m: usize) {
        let len = v[..m].iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(len > 0.0) {
            return;
        }
        let i = match self.id[..self.n].iter().position(|&x| x == id) {
            Some(i) => i,
            None if self.n < NC_MAX => {
                self.n += 1;
                self.n - 1
            }
            None => return,
        };
        for r in 0..M_MAX {
            self.v[i][r] = if r < m { v[r] / len } else { 0.0 };
        }
        self.id[i] = id;
    }

    /// Add (or replace with) every bound of `o`.
    fn merge(&mut self, o: &Normals, m: usize) {
        for i in 0..o.n {
            self.put(o.id[i], &o.v[i], m);
        }
    }

    /// Add, for each bound of `met` (normals at another point) also in `self` with a
    /// normal of another direction, that normal as [`OTHER_PIECE`] + its id.
    fn add_other_pieces(&mut self, met: &Normals, m: usize) {
        for i in 0..met.n {
            if let Some(a) = self.id[..self.n].iter().position(|&x| x == met.id[i]) {
                let dot: f64 = (0..m).map(|r| self.v[a][r] * met.v[i][r]).sum();
                if dot < 0.999 {
                    self.put(OTHER_PIECE + met.id[i], &met.v[i], m);
                }
            }
        }
    }

    /// `self` with [`Normals::add_other_pieces`] of `met`, when that adds one.
    fn with_other_pieces(&self, met: &Normals, m: usize) -> Option<Normals> {
        let mut more = *self;
        more.add_other_pieces(met, m);
        self.lacks_any_of(&more).then_some(more)
    }

    /// `o` holds a bound that `self` does not.
    fn lacks_any_of(&self, o: &Normals) -> bool {
        (0..o.n).any(|i| !self.id[..self.n].contains(&o.id[i]))
    }

    fn ids(&self) -> Ids {
        Ids { n: self.n, id: self.id }
    }
}

/// The fixed data of one solve.
struct Ctx {
    chain: Chain,
    target: Vec3,
    /// The weight of each row of q: kappa_j's [m^2], eps_j's [m].
    w: [f64; M_MAX],
    /// The configuration the solution should be nearest: the current curvatures, the
    /// default strains.
    q_ref: Q,
    default_eps: f64,
    /// Each section's curvature limit [1/m] (infinite: none).
    kmax: [f64; S_MAX],
    /// The iterate stops once within `stop` of the target with a step below `tol` [m].
    stop: f64,
    tol: f64,
}

/// One iterate: a feasible q, its tip and its error.
#[derive(Clone, Copy)]
struct Point {
    q: Q,
    tip: Vec3,
    err: f64,
}

/// [`Ctx::quad`]: the quadratic model at one iterate.
#[derive(Clone, Copy)]
struct Quad {
    h: [[f64; M_MAX]; M_MAX],
    grad: [f64; M_MAX],
    x0: [f64; M_MAX],
    big: f64,
    newton: bool,
}

impl Ctx {
    fn m(&self) -> usize {
        self.chain.k * self.chain.sm
    }

    fn point(&self, q: Q) -> Point {
        let tip = self.chain.frame(&q).0;
        Point { q, tip, err: norm(sub(self.target, tip)) }
    }

    /// With every strain the default one (phase A's request).
    fn with_default_eps(&self, mut q: Q) -> Q {
        for j in 0..self.chain.k {
            q.v[j * self.chain.sm + self.chain.sm - 1] = self.default_eps;
        }
        q
    }

    /// `q` with each strain within [`EPS_BOX`] and each section's curvature at most
    /// 1 - 1e-12 of its limit: the filter scales a longer one to the limit, which rounding
    /// may leave an ulp past it (so the filter would clip its own output again); inside by
    /// 1e-12, the answer is a fixed point.
    fn clamp(&self, mut q: Q) -> Q {
        let sm = self.chain.sm;
        for j in 0..self.chain.k {
            let o = j * sm;
            q.v[o + sm - 1] = q.v[o + sm - 1].clamp(-EPS_BOX, EPS_BOX);
            let ky = if sm == 3 { q.v[o + 1] } else { 0.0 };
            let n = super::hypot(q.v[o], ky);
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
    fn is_eps(&self, r: usize) -> bool {
        r % self.chain.sm == self.chain.sm - 1
    }

    /// The residual curvature S = sum_i e_i d^2 p_i / dq^2 at `at` (e the tip error), by
    /// forward differences of the analytic Jacobian over the free rows: the term
    /// Gauss-Newton leaves out, which matters when the target is far out of reach.
    fn residual_curvature(
        &self,
        at: &Point,
        jac: &TipJacobian,
        locals: &[(Local, LocalDerivs); S_MAX],
        free_eps: bool,
    ) -> [[f64; M_MAX]; M_MAX] {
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
    fn error_vector(&self, at: &Point) -> Vec3 {
        let mut e = sub(self.target, at.tip);
        if self.chain.sm == 2 {
            e[1] = 0.0;
        }
        e
    }

    /// The quadratic model of |e|^2 / 2 at `at` in the weighted coordinates over the free
    /// rows: G^T G less the residual curvature `s` (Newton) or not (Gauss-Newton), the
    /// gradient G^T e and the pull toward the reference (G the weighted Jacobian).
    fn quad(&self, at: &Point, jac: &TipJacobian, s: Option<&[[f64; M_MAX]; M_MAX]>, free_eps: bool) -> Quad {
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

    /// The step (T5) from `at`, in the free rows (the strains only with `free_eps`),
    /// orthogonal to the normals `cut`, limited to `radius`: the change of q, the step's
    /// weighted length and (Newton only, else infinite) the model's gain. With `s` (the
    /// residual curvature) a Newton step, else damped least squares. Where the matrix is
    /// not positive definite mu grows until it is, and at a saddle (no gradient, negative
    /// curvature) the step follows the most negative curvature.
    #[allow(clippy::too_many_arguments)]
    fn step(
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
        let free = |r: usize| free_eps || !self.is_eps(r);
        // The projector P onto the free rows less the (orthonormal) normals.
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
        let Quad { ref h, grad, x0, big, newton } = *quad;
        // H, with the curvature along the circles of the curvature limits cut (a copy only
        // then).
        let mut bent: Option<[[f64; M_MAX]; M_MAX]> = None;
        // A section's curvature limit is a circle in (kappa_x, kappa_y): the step along it
        // sees its curvature, the Lagrangian's lambda d^2 g (lambda the gradient's push
        // against the bound, 1/R the circle's curvature in the weighted coordinates), so a
        // tangent step that the filter scales back onto the circle lands where it aimed.
        if self.chain.sm == 3 {
            for &id in &cut.id[..cut.n] {
                if !(1..=S_MAX).contains(&id) {
                    continue;
                }
                let o = (id - 1) * 3;
                let (kx, ky) = (at.q.v[o], at.q.v[o + 1]);
                let kn = super::hypot(kx, ky);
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
        let pull = x0[..m].iter().map(|v| v * v).sum::<f64>().sqrt();
        let cap = (0.5 * radius).min(norm(e).max(self.tol));
        if pull > cap {
            for v in &mut x0[..m] {
                *v *= cap / pull;
            }
        }
        let big = big.max(1e-300);
        let mut mu = rho * big;
        let mut x = None;
        // The model is convex at the damping asked for (else its gain means nothing).
        let mut convex = false;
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
                Ok(v) => {
                    x = Some(v);
                    convex = tries == 0;
                    break;
                }
                Err((piv, u)) => {
                    // u^T a u = piv and raising mu by d adds d u^T P u to it: every rung of
                    // the ladder below mu - piv / u^T P u fails too, so it is skipped (the
                    // same mu as climbing it, in fewer factorisations).
                    let upu: f64 = (0..m).map(|r| u[r] * (0..m).map(|c| p[r][c] * u[c]).sum::<f64>()).sum();
                    let need = if upu > 0.0 && piv < 0.0 { mu - 0.5 * piv / upu } else { 0.0 };
                    mu = (mu * 10.0).max(1e-12 * big);
                    while mu < need {
                        mu = (mu * 10.0).max(1e-12 * big);
                    }
                }
            }
        }
        let mut x = x.unwrap_or([0.0; M_MAX]);
        let gn = grad[..m].iter().map(|v| v * v).sum::<f64>().sqrt();
        if newton && gn <= 1e-9 * norm(e) * big.sqrt() {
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
        let len = x[..m].iter().map(|v| v * v).sum::<f64>().sqrt();
        let shrink = if len > radius { radius / len } else { 1.0 };
        let mut dq = [0.0; M_MAX];
        for r in 0..m {
            dq[r] = x[r] * shrink / self.w[r];
        }
        (dq, len * shrink, gain)
    }

    /// The outward normals (in the weighted coordinates, over the free rows) of the bounds
    /// active at the feasible q, each the gradient of its bound g(q) <= 0: a section's
    /// curvature at its limit (radial), with free strains a strain at the least or largest
    /// of its range (`strains(q, j)`; with several sections the range moves with the
    /// curvatures and the next section's strain), and the tension ceiling `hi` (the
    /// gradient of the largest tension: `ceiling(q, true)`, the resolver's closed form, else
    /// forward differences of `ceiling(q, false)`, computed only near the ceiling). The
    /// strain bounds and the minimax optimum are piecewise linear in q, so forward
    /// differences give the gradient of the piece.
    ///
    /// A bound counts as active within 1e-9 of its limit (relative), or within 1e-5 when
    /// it is in `keep` (cut by the step just kept, or met by a rejected trial: such a step
    /// may end a hair inside a bound whose normal changes across it, and the next would
    /// meet it again at once).
    #[allow(clippy::too_many_arguments)]
    fn active_at(
        &self,
        q: &Q,
        free_eps: bool,
        keep: &Ids,
        loose: f64,
        reach: f64,
        skip: &Ids,
        hi: Option<f64>,
        mut ceiling: impl FnMut(&Q, bool) -> (f64, Option<[f64; M_MAX]>),
        strains: impl Fn(&Q, usize) -> (f64, f64),
    ) -> Normals {
        let (k, sm, m) = (self.chain.k, self.chain.sm, self.m());
        let band = |id: usize| if keep.has(id) { loose } else { 1e-9 };
        let free = |r: usize| free_eps || !self.is_eps(r);
        // A bound of `keep` counts only within `reach` (weighted) of q, by its linearisation.
        let within = |id: usize, g: f64, grad: &[f64; M_MAX]| {
            !reach.is_finite() || !keep.has(id) || -g <= reach * grad[..m].iter().map(|v| v * v).sum::<f64>().sqrt()
        };
        let mut out = Normals::NONE;
        // The gradient of g at q by forward differences from its value `base` there.
        let gradient = |g: &mut dyn FnMut(&Q) -> f64, base: f64| -> Option<[f64; M_MAX]> {
            let mut grad = [0.0; M_MAX];
            for r in (0..m).filter(|&r| free(r)) {
                let h = 1e-7 * (1.0 + q.v[r].abs());
                let mut qh = *q;
                qh.v[r] += h;
                grad[r] = (g(&qh) - base) / h / self.w[r];
            }
            grad[..m].iter().all(|v| v.is_finite()).then_some(grad)
        };
        for j in 0..k {
            let o = j * sm;
            let ky = if sm == 3 { q.v[o + 1] } else { 0.0 };
            let n = super::hypot(q.v[o], ky);
            if n > 0.0 && !skip.has(1 + j) && n >= self.kmax[j] * (1.0 - band(1 + j)) {
                let mut v = [0.0; M_MAX];
                v[o] = q.v[o] / n / self.w[o];
                if sm == 3 {
                    v[o + 1] = ky / n / self.w[o + 1];
                }
                if within(1 + j, n - self.kmax[j], &v) {
                    out.put(1 + j, &v, m);
                }
            }
            if free_eps && !skip.has(1 + S_MAX + j) {
                let e = o + sm - 1;
                let (lo, up) = strains(q, j);
                let b = band(1 + S_MAX + j);
                let at_lo = q.v[e] <= lo + b * (1e-3 + lo.abs());
                let at_up = up.is_finite() && q.v[e] >= up - b * (1e-3 + up.abs());
                // Within the band of both (a loose band, or a range of a point): the nearer.
                let at_lo = at_lo && !(at_up && up - q.v[e] < q.v[e] - lo);
                if at_lo || at_up {
                    let mut g = |x: &Q| {
                        let (lo, up) = strains(x, j);
                        if at_lo { lo - x.v[e] } else { x.v[e] - up }
                    };
                    let base = g(q);
                    if let Some(grad) = gradient(&mut g, base) {
                        if within(1 + S_MAX + j, base, &grad) {
                            out.put(1 + S_MAX + j, &grad, m);
                        }
                    }
                }
            }
        }
        if let Some(hi) = hi.filter(|_| !skip.has(CEILING)) {
            let top = ceiling(q, false).0;
            if top >= hi * (1.0 - band(CEILING)) {
                let grad = match ceiling(q, true) {
                    (_, Some(g)) => {
                        let mut grad = [0.0; M_MAX];
                        for r in (0..m).filter(|&r| free(r)) {
                            grad[r] = g[r] / self.w[r];
                        }
                        Some(grad)
                    }
                    (_, None) => gradient(&mut |x: &Q| ceiling(x, false).0, top),
                };
                if let Some(grad) = grad {
                    if within(CEILING, top - hi, &grad) {
                        out.put(CEILING, &grad, m);
                    }
                }
            }
        }
        out
    }
}

/// Section j's strain range [-] at q as the filter bounds it: the axial force its own
/// tendons can hold at its own moment M_j = Kb_j kappa_j - Kb_(j+1) kappa_(j+1), plus the
/// next section's Ka_(j+1) eps_(j+1), over Ka_j ([`super::coupled`]'s step 3; one
/// section: eq. 33 generalised), within [`EPS_BOX`].
fn strain_range(man: &Manipulator, filter: &InputFilter, coupled: Option<&Coupled>, q: &Q, j: usize) -> (f64, f64) {
    let (k, sm) = (man.k, man.sec_m);
    let section = |i: usize| -> (&InputFilter, f64, f64) {
        match coupled {
            Some(c) => {
                let v = c.sections().nth(i).expect("a section of the design");
                (v.filter, v.man.km[0], v.man.km[v.man.m - 1])
            }
            None => (filter, man.km[0], man.km[man.m - 1]),
        }
    };
    let (f, kb, ka) = section(j);
    let kj = q.section(j, sm).kappa();
    let mut moment = [kb * kj[0], kb * kj[1]];
    let mut next = 0.0;
    if j + 1 < k {
        let (_, kb1, ka1) = section(j + 1);
        let k1 = q.section(j + 1, sm).kappa();
        moment[0] -= kb1 * k1[0];
        moment[1] -= kb1 * k1[1];
        next = ka1 * q.v[(j + 1) * sm + sm - 1];
    }
    let (lo, hi) =
        f.axial_force_range(moment).or_else(|| f.axial_force_range(f.nearest_moment(moment))).unwrap_or((0.0, 0.0));
    // Within the inverse kinematics' own box (unless the filter demands more).
    let lo = ((lo + next) / ka).max(-EPS_BOX);
    (lo, ((hi + next) / ka).min(EPS_BOX).max(lo))
}

/// The tip's linearisation at one iterate: its Jacobian, and the residual curvature once
/// Newton needs it.
struct Linear {
    q: Q,
    jac: TipJacobian,
    /// Each section's arc and its derivatives at q.
    locals: [(Local, LocalDerivs); S_MAX],
    s: Option<[[f64; M_MAX]; M_MAX]>,
    /// The quadratic model at q, Newton's or Gauss-Newton's.
    quad: Option<Quad>,
}

/// The running state of one solve.
struct Run<'a> {
    model: &'a mut Model,
    ctx: Ctx,
    best: Point,
    calls: usize,
    max_calls: usize,
    /// The last largest tension the filter computed, and where.
    last_peak: Option<(Q, f64)>,
}

impl Run<'_> {
    fn filter(&mut self, q: &Q) -> (Q, ClipReason) {
        self.calls += 1;
        // Keeping the last largest tension the filter computed (at its answer, unless the
        // ceiling cut the command), which the bounds then reuse.
        let mut last = self.last_peak;
        let f = self.model.filter_q_seen(q, |x, v| last = Some((*x, v)));
        self.last_peak = last;
        f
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
        let last = self.last_peak;
        let ceiling = |x: &Q, grad: bool| match grad.then(|| resolver.peak_gradient(man, x, *min_tension)).flatten() {
            Some((top, g)) => (top, Some(g)),
            None => match last {
                Some((lq, v)) if !grad && lq == *x => (v, None),
                _ => (resolver.peak(man, x, *min_tension), None),
            },
        };
        let strains = |x: &Q, j: usize| strain_range(man, filter, coupled, x, j);
        self.ctx.active_at(q, free_eps, keep, loose, reach, skip, hi, ceiling, strains)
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

    /// Levenberg-Marquardt from `self.best` with the strains fixed at the filter's of the
    /// default (phase A) or free (phase B), until the target is reached to `ctx.stop` with
    /// a step below `ctx.tol`, the iteration stalls (phase A) or cannot go on, or `limit`
    /// filter calls have been made in all.
    fn phase(&mut self, free_eps: bool, limit: usize) {
        let limit = limit.min(self.max_calls);
        let m = self.ctx.m();
        let length = self.ctx.chain.length(&self.best.q).max(1e-9);
        // The metric makes a unit step move the tip about a metre, so a first step longer
        // than a few times the error is suspect: the trust radius starts at 4 errors.
        let (mut rho, mut radius) = (1e-6, (4.0 * self.best.err).min(0.5 * length).max(self.ctx.tol));
        // The bounds active at the current point (after a rejected trial, also those it met
        // that are within the loose band here).
        let start = self.best.q;
        let mut every = Ids::NONE;
        every.add(CEILING);
        for j in 0..self.ctx.chain.k {
            every.add(1 + j);
            every.add(1 + S_MAX + j);
        }
        let mut active = self.active_within(&start, free_eps, &every, f64::INFINITY, self.ctx.tol, &Ids::NONE);
        // The error before each of the last calls, to tell a stall.
        let mut history = [f64::INFINITY; 2];
        let mut newton = false;
        let mut lin: Option<Linear> = None;
        // Trials refused in a row for meeting a bound far from the iterate.
        let mut far_refusals = 0;
        // Bounds made active that way, kept so while each step is cut by them.
        let mut forced = Ids::NONE;
        // When bounds were just made active so: the bounds before and the length of the
        // step refused, to go back to if they leave no step (their linearisation may say
        // more than the bounds do); and the point and the set where that happened (that set
        // is not tried there again, unless the step refused is within the tolerance).
        let mut prior: Option<(Normals, f64)> = None;
        let mut tried: Option<(Q, Ids)> = None;
        while self.calls < limit {
            let at = self.best;
            // The linearisation at `at`, kept across refused trials (they retry from the same
            // point).
            if lin.as_ref().is_none_or(|l: &Linear| l.q != at.q) {
                let locals = self.ctx.chain.locals(&at.q);
                let (_, jac) = self.ctx.chain.assemble(&locals, None);
                lin = Some(Linear { q: at.q, jac, locals, s: None, quad: None });
            }
            let l = lin.as_mut().expect("just set");
            // Newton once Gauss-Newton is seen to crawl with the tip far from the target (a
            // large residual: the target is likely out of reach, and the residual's
            // curvature, which Gauss-Newton leaves out, matters), or finds no step at all.
            let far = at.err > 100.0 * self.ctx.tol;
            if newton && far && l.s.is_none() {
                l.s = Some(self.ctx.residual_curvature(&at, &l.jac, &l.locals, free_eps));
            }
            let s = if newton && far { l.s.as_ref() } else { None };
            if l.quad.is_none_or(|qd| qd.newton != s.is_some()) {
                l.quad = Some(self.ctx.quad(&at, &l.jac, s, free_eps));
            }
            let quad = l.quad.as_ref().expect("just set");
            // The step, orthogonal to each bound it would push past (orthonormalised).
            let mut cut = Normals::NONE;
            let mut used = [false; NC_MAX];
            let (dq, len, gain) = loop {
                let (dq, len, gain) = self.ctx.step(&at, quad, free_eps, &cut, rho, radius);
                let mut more = false;
                for (i, n) in active.v[..active.n].iter().enumerate() {
                    let out: f64 = (0..m).map(|r| dq[r] * self.ctx.w[r] * n[r]).sum();
                    if !used[i] && out > 1e-12 * len {
                        used[i] = true;
                        // Gram-Schmidt against the normals already cut.
                        let mut v = *n;
                        for c in &cut.v[..cut.n] {
                            let d: f64 = (0..m).map(|r| v[r] * c[r]).sum();
                            for r in 0..m {
                                v[r] -= d * c[r];
                            }
                        }
                        if v[..m].iter().map(|x| x * x).sum::<f64>() > 1e-6 {
                            cut.put(active.id[i], &v, m);
                            more = true;
                        }
                    }
                }
                if !more {
                    break (dq, len, gain);
                }
            };
            if at.err <= self.ctx.stop && len <= self.ctx.tol {
                return;
            }
            // Settled out of reach: the step has shrunk below 1e-3 tolerance (10 nm), or the
            // Newton model, which knows the residual's curvature, expects the whole step to
            // bring the tip nearer by under 1e-1 tolerance (1 um).
            let out = at.err > self.ctx.tol;
            let settled = out && (len <= 1e-3 * self.ctx.tol || (s.is_some() && gain < 1e-1 * self.ctx.tol * at.err));
            if settled || !(len > 1e-15 * length) {
                if let Some((before, refused)) = prior.take() {
                    // The bounds met leave no step. Met by a step within the tolerance,
                    // they hold here: settled. Else back to the bounds before, a tenth of
                    // the step.
                    if out && refused <= self.ctx.tol {
                        return;
                    }
                    tried = Some((at.q, active.ids()));
                    (active, radius, forced) = (before, (0.1 * refused).min(self.ctx.tol), Ids::NONE);
                    continue;
                }
            }
            if settled {
                return;
            }
            if !(len > 1e-15 * length) {
                if far && !newton {
                    newton = true;
                    continue;
                }
                return;
            }
            let mut trial = at.q;
            for r in 0..m {
                trial.v[r] += dq[r];
            }
            if !free_eps {
                trial = self.ctx.with_default_eps(trial);
            }
            let (q, _) = self.filter(&self.ctx.clamp(trial));
            // The bounds this step was cut by (their ids).
            let mut kept = Ids::NONE;
            for (i, used) in used.iter().enumerate().take(active.n) {
                if *used {
                    kept.add(active.id[i]);
                }
            }
            let met = self.active_at(&q, free_eps, &kept);
            let p = self.ctx.point(q);
            // Two calls that took the error down by less than a tenth: a stall (below).
            let before = history[0];
            history = [history[1], at.err];
            if p.err < at.err || (p.err <= self.ctx.stop && at.err <= self.ctx.stop) {
                newton |= far && p.err > 0.8 * at.err;
                // Settled out of reach: a step under the tolerance that gained under 1e-2 of
                // it (0.1 um), the nearest tip found to that.
                let settled = p.err > self.ctx.tol && len <= self.ctx.tol && at.err - p.err <= 1e-2 * self.ctx.tol;
                self.best = p;
                active = met;
                far_refusals = 0;
                prior = None;
                forced = forced.and(&kept);
                if forced.n > 0 {
                    let more = self.active_within(&p.q, free_eps, &forced, f64::INFINITY, radius, &met.ids());
                    active.merge(&more, m);
                }
                // The other bounds that cut the step, where the filter left the point within
                // the tolerance of them (the next step would meet them again at once).
                let mut rest = Ids::NONE;
                for &id in &kept.id[..kept.n] {
                    if !forced.has(id) && !active.ids().has(id) {
                        rest.add(id);
                    }
                }
                if rest.n > 0 {
                    let more = self.active_within(&p.q, free_eps, &rest, f64::INFINITY, self.ctx.tol, &active.ids());
                    active.merge(&more, m);
                }
                rho = (rho * 0.1).max(1e-12);
                radius = (radius * 2.0).min(length);
                if settled {
                    return;
                }
            } else if let Some(more) = self.bounds_met_near(&at.q, free_eps, &active, &met) {
                // Bounds met on the way that hold near here too: the retry respects them, at
                // the same damping.
                active = more;
            } else if active.lacks_any_of(&met) {
                // A bound met far from here: the retry stops short of it. A second time,
                // the bound is nearer than the step's length (or the direction the filter
                // folds the step into is uphill at first order, which no shorter step
                // mends): the retry respects it as if it were active.
                far_refusals += 1;
                let mut widened = None;
                if far_refusals >= 2 {
                    let keep = active.ids().or(&met.ids());
                    // Within the step's reach by their linearisation; from the third time on
                    // at any distance (the filter may fold the step onto a bound its own
                    // linearisation puts farther).
                    let reach = if far_refusals == 2 { len } else { f64::INFINITY };
                    let mut all = active;
                    all.merge(&self.active_within(&at.q, free_eps, &keep, f64::INFINITY, reach, &active.ids()), m);
                    all.add_other_pieces(&met, m);
                    let again = tried.as_ref().is_some_and(|(q, t)| *q == at.q && t.same(&all.ids()));
                    widened = (active.lacks_any_of(&all) && (!again || len <= self.ctx.tol)).then_some(all);
                }
                match widened {
                    Some(all) => {
                        forced = forced.or(&all.ids());
                        prior = Some((active, len));
                        active = all;
                        far_refusals = 0;
                    }
                    None => radius = 0.5 * len,
                }
            } else if let Some(more) = prior.is_none().then(|| active.with_other_pieces(&met, m)).flatten() {
                // The trial met a bound of the working set on another piece: the retry
                // respects both pieces, at the same damping.
                prior = Some((active, len));
                active = more;
            } else {
                rho *= 10.0;
                radius = 0.25 * radius.min(len);
                if rho > 1e4 {
                    return;
                }
            }
            // Phase A hands a stall to phase B; phase B goes on to the cap.
            if !free_eps && self.best.err > 0.9 * before && self.best.err > self.ctx.stop {
                return;
            }
        }
    }
}

/// The weights w of the metric |W dq| (W = diag(w)) in which [`ik`] measures how near
/// two configurations are, and its trust region: per section, lb_j (lb_j / 2 + the bending
/// length beyond section j) [m^2] for each curvature row and lb_j [m] for the strain row,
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

/// The feasible configuration whose tip is nearest `target` [m] and, of several, the one
/// nearest `current` (the module doc's T5), warm-started from `current`. Bounded: at most
/// `opts.max_iter` filter calls, no allocation. An unreachable target gives the nearest
/// tip the iteration finds with `reached` false (report it as
/// [`ClipReason::TIP_UNREACHABLE`]); a non-finite target gives `current` (filtered),
/// unreached.
pub fn ik_with(model: &mut Model, target: Vec3, current: &Q, opts: &IkOptions) -> IkResult {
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
    let ctx = Ctx { chain, target, w, q_ref, default_eps, kmax, stop: opts.tol * 0.1, tol: opts.tol };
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
            let (cq, _) = run.filter(&run.ctx.clamp(c));
            let cp = run.ctx.point(cq);
            if cp.err < run.best.err {
                run.best = cp;
            }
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
            let (qc, _) = run.filter(&run.ctx.clamp(*current));
            let pc = run.ctx.point(qc);
            if pc.err < run.best.err {
                run.best = pc;
            }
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

// ---------------------------------------------------------------------------------------
// Workspace.

/// Sampled reachable tip positions [m], for plotting (`GET /api/workspace`): each
/// section's curvature on a grid over its curvature limit (a square grid clipped to the
/// disk |kappa| <= max_curvature; planar: the interval), every combination of the
/// sections' grids, each at the default strain and passed through the input filter, so
/// every tip is reachable. About `samples` points, at most `samples` (at least one
/// curvature per section: the straight pose). A section without a curvature limit is
/// sampled up to one full turn (kappa = 2 pi / lb).
pub fn workspace(model: &mut Model, samples: usize) -> Vec<[f64; 3]> {
    let chain = Chain::of(&model.man);
    let (k, sm) = (chain.k, chain.sm);
    let kmax: Vec<f64> =
        model.sections().iter().enumerate().map(|(j, s)| s.max_curvature.unwrap_or(TAU / chain.lb[j])).collect();
    // Points per section n with n^k <= samples; a grid of g per axis gives about
    // (pi/4) g^2 points in the disk (planar: g points).
    let per = (samples.max(1) as f64).powf(1.0 / k as f64).floor().max(1.0);
    let grids: Vec<Vec<[f64; 2]>> = (0..k)
        .map(|j| {
            let km = kmax[j];
            let mut pts = Vec::new();
            if sm == 2 {
                // Odd, so the straight pose is among them.
                let g = (per as usize - 1) | 1;
                for i in 0..g {
                    let x = if g == 1 { 0.0 } else { -km + 2.0 * km * i as f64 / (g - 1) as f64 };
                    pts.push([x, 0.0]);
                }
            } else {
                // The largest odd g (the straight pose on the grid) whose disk holds at
                // most `per` points.
                let in_disk = |g: usize| -> Vec<[f64; 2]> {
                    if g <= 1 {
                        return vec![[0.0, 0.0]];
                    }
                    let h = 2.0 * km / (g - 1) as f64;
                    let mut v = Vec::new();
                    for a in 0..g {
                        for b in 0..g {
                            let (x, y) = (-km + h * a as f64, -km + h * b as f64);
                            if x.hypot(y) <= km * (1.0 + 1e-12) {
                                v.push([x, y]);
                            }
                        }
                    }
                    v
                };
                let mut g = ((per * 4.0 / std::f64::consts::PI).sqrt().ceil() as usize + 2) | 1;
                while g > 1 && in_disk(g).len() > per as usize {
                    g -= 2;
                }
                pts = in_disk(g);
                if pts.is_empty() {
                    pts.push([0.0, 0.0]);
                }
            }
            pts
        })
        .collect();
    let total: usize = grids.iter().map(Vec::len).product();
    let mut out = Vec::with_capacity(total);
    let mut idx = vec![0usize; k];
    for _ in 0..total {
        let sections = (0..k).map(|j| (grids[j][idx[j]], None));
        let q = model.q_of_sections(sections);
        let (q, _) = model.filter_q(&q);
        out.push(chain.frame(&q).0);
        for j in 0..k {
            idx[j] += 1;
            if idx[j] < grids[j].len() {
                break;
            }
            idx[j] = 0;
        }
    }
    out
}
