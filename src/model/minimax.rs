//! Exact minimax tensions, eq. (37), in bounded time, with a least-norm tie-break.
//!
//! The optimum z* - lo is the gauge of w' = Km q - lo D 1 with respect to the zonotope
//! D [0, 1]^n, which is the maximum of lambda . w' over the vertices of the dual region
//! {lambda : sum_i max(0, d_i . lambda) <= 1}. Those vertices depend on D alone, so they are
//! computed once per design (planar: the 2n rays perpendicular to a column; spatial: the
//! rays d_i x d_j), with the tendons each one pins to the ceiling or the floor; a command
//! costs one dot product per vertex. The optimal vertices' pins (complementary slackness)
//! fix most tensions; the rest, the least-norm point of the optimal face, come from a
//! small linear solve, or in degenerate designs (three or more free tendons on one line)
//! from a semismooth Newton iteration on clip(D^T mu, lo, z*) with exact line search.

use super::dense::{cross, dot, norm, solve_small};
use super::{Manipulator, N_MAX, TendonVec};

/// Rows of one section's D (the table is one section's; several are [`super::coupled`]'s).
pub const M3: usize = 3;

/// Most dual vertices: spatial n (n - 1).
const V_MAX: usize = N_MAX * (N_MAX - 1);

/// Precomputed dual geometry of one design.
#[derive(Clone, Debug)]
pub struct MinimaxTable {
    m: usize,
    n: usize,
    d: [[f64; M3]; N_MAX],
    /// Dual vertices lambda_k = r_k / h(r_k).
    vertices: [[f64; M3]; V_MAX],
    /// Tendons with d_i . lambda_k > 0 (at the ceiling when vertex k is optimal).
    hi_mask: [u32; V_MAX],
    /// Tendons with d_i . lambda_k < 0 (at the floor).
    lo_mask: [u32; V_MAX],
    n_vertices: usize,
    /// Rays with h(r) = 0: w' must satisfy r . w' <= 0 to be producible.
    recession: [[f64; M3]; 2 * V_MAX],
    n_recession: usize,
    /// sum_i d_i.
    d_sum: [f64; M3],
    /// sum_i |d_i| and max_i |d_i|: the scales of the rounding tolerances.
    d_norm_sum: f64,
    d_norm_max: f64,
}

/// Why minimax has no answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MinimaxError {
    /// Km q is outside the cone of D: no tau >= lo holds it (the filter prevents this).
    Infeasible,
    /// The least-norm stage did not converge (never seen; reported rather than guessed).
    NotConverged,
}

impl MinimaxTable {
    /// Precompute the dual vertices of `man`'s D.
    pub fn new(man: &Manipulator) -> MinimaxTable {
        let (m, n) = (man.m, man.n);
        let mut t = MinimaxTable {
            m,
            n,
            d: std::array::from_fn(|i| [man.d[i][0], man.d[i][1], man.d[i][2]]),
            vertices: [[0.0; M3]; V_MAX],
            hi_mask: [0; V_MAX],
            lo_mask: [0; V_MAX],
            n_vertices: 0,
            recession: [[0.0; M3]; 2 * V_MAX],
            n_recession: 0,
            d_sum: [0.0; M3],
            d_norm_sum: 0.0,
            d_norm_max: 0.0,
        };
        for col in &t.d[..n] {
            for r in 0..m {
                t.d_sum[r] += col[r];
            }
            t.d_norm_sum += norm(col, m);
            t.d_norm_max = t.d_norm_max.max(norm(col, m));
        }
        let mut rays = [[0.0; M3]; V_MAX];
        let mut n_rays = 0;
        if m == 2 {
            for col in &t.d[..n] {
                // Perpendicular to d_k = (-p, 1): (1, p).
                rays[n_rays] = [col[1], -col[0], 0.0];
                n_rays += 1;
            }
        } else {
            for i in 0..n {
                for j in i + 1..n {
                    let (a, b) = (&t.d[i], &t.d[j]);
                    let r = cross(*a, *b);
                    if norm(&r, 3) > 1e-12 * norm(a, 3) * norm(b, 3) {
                        rays[n_rays] = r;
                        n_rays += 1;
                    }
                }
            }
        }
        for ray in &rays[..n_rays] {
            let rn = norm(ray, m);
            let unit = [ray[0] / rn, ray[1] / rn, ray[2] / rn];
            for sign in [1.0, -1.0] {
                let r = [unit[0] * sign, unit[1] * sign, unit[2] * sign];
                let (mut h, mut hi, mut lo) = (0.0, 0u32, 0u32);
                let mut scale: f64 = 0.0;
                for (i, col) in t.d[..n].iter().enumerate() {
                    let a = dot(col, &r, m);
                    let tol = 1e-10 * norm(col, m);
                    scale = scale.max(norm(col, m));
                    if a > tol {
                        h += a;
                        hi |= 1 << i;
                    } else if a < -tol {
                        lo |= 1 << i;
                    }
                }
                if h <= 1e-12 * scale {
                    if !t.recession[..t.n_recession].iter().any(|q| dot(q, &r, m) > 1.0 - 1e-12) {
                        t.recession[t.n_recession] = r;
                        t.n_recession += 1;
                    }
                    continue;
                }
                let lam = [r[0] / h, r[1] / h, r[2] / h];
                let dup = t.vertices[..t.n_vertices]
                    .iter()
                    .any(|v| (0..m).all(|k| (v[k] - lam[k]).abs() <= 1e-12 * norm(&lam, m)));
                if !dup {
                    t.vertices[t.n_vertices] = lam;
                    t.hi_mask[t.n_vertices] = hi;
                    t.lo_mask[t.n_vertices] = lo;
                    t.n_vertices += 1;
                }
            }
        }
        t
    }

    /// Number of dual vertices (the per-command cost of the optimum).
    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }

    /// The optimum z* = min max tau_i subject to D tau = w, tau >= lo \[N\]. It and the
    /// other forms take the section's own rows of w alone (its m <= 3, the rest zero).
    pub fn optimum(&self, w: &[f64; M3], lo: f64) -> Result<f64, MinimaxError> {
        self.optimum_within(w, lo, 0.0)
    }

    /// [`Self::optimum`] for a load `w` that is a difference of loads of size `extra`
    /// (a coupled section's u_j = w_j - w_(j+1)): rounding is judged against that size too.
    pub fn optimum_within(&self, w: &[f64; M3], lo: f64, extra: f64) -> Result<f64, MinimaxError> {
        self.gauge(w, lo, extra).map(|(_, zs)| lo + zs)
    }

    /// [`Self::optimum_within`] and its gradient dz*/dw: the optimal dual vertex (z* is
    /// piecewise linear in w, the maximum of lambda_k . w' over the vertices; at a tie, one
    /// of them), zero where the floor sets z*.
    pub fn optimum_gradient_within(
        &self,
        w: &[f64; M3],
        lo: f64,
        extra: f64,
    ) -> Result<(f64, [f64; M3]), MinimaxError> {
        let (ws, zs) = self.gauge(w, lo, extra)?;
        let mut grad = [0.0; M3];
        if zs > 0.0 {
            if let Some(v) = self.vertices[..self.n_vertices].iter().find(|v| dot(v, &ws, self.m) >= zs) {
                grad[..self.m].copy_from_slice(&v[..self.m]);
            }
        }
        Ok((lo + zs, grad))
    }

    /// w' = w - lo D 1 and its gauge z* - lo = max over the dual vertices of lambda . w',
    /// after checking that w' lies in the cone of D: r . w' <= 0 on every recession ray, up
    /// to rounding relative to the loads involved (|w| + lo sum |d_i|).
    fn gauge(&self, w: &[f64; M3], lo: f64, extra: f64) -> Result<([f64; M3], f64), MinimaxError> {
        // m a constant in each arm: the dot products unrolled (the same sums).
        if self.m == 2 { self.gauge_in(w, lo, extra, 2) } else { self.gauge_in(w, lo, extra, 3) }
    }

    #[inline(always)]
    fn gauge_in(&self, w: &[f64; M3], lo: f64, extra: f64, m: usize) -> Result<([f64; M3], f64), MinimaxError> {
        // w' = w - lo D 1.
        let mut ws = [0.0; M3];
        for r in 0..m {
            ws[r] = w[r] - lo * self.d_sum[r];
        }
        let scale = norm(w, m) + lo * self.d_norm_sum + extra;
        if self.recession[..self.n_recession].iter().any(|r| dot(r, &ws, m) > 1e-9 * scale) {
            return Err(MinimaxError::Infeasible);
        }
        let zs = self.vertices[..self.n_vertices].iter().map(|v| dot(v, &ws, m)).fold(0.0, f64::max);
        Ok((ws, zs))
    }

    /// The least-norm minimax tensions for w = Km q with floor lo: writes tau, returns z*.
    pub fn solve(&self, w: &[f64; M3], lo: f64, tau: &mut TendonVec) -> Result<f64, MinimaxError> {
        self.solve_within(w, lo, 0.0, tau)
    }

    /// [`Self::solve`] with the rounding scale of [`Self::optimum_within`].
    pub fn solve_within(&self, w: &[f64; M3], lo: f64, extra: f64, tau: &mut TendonVec) -> Result<f64, MinimaxError> {
        let (m, n) = (self.m, self.n);
        let (ws, zs) = self.gauge(w, lo, extra)?;
        let z = lo + zs;
        tau.reset(n, lo);
        let wn = norm(w, m);
        let dscale = self.d_norm_max;
        if zs <= 1e-15 * (wn + lo * dscale + f64::MIN_POSITIVE) / dscale {
            return Ok(z);
        }
        // Pins from every optimal vertex (complementary slackness); should rounding near a
        // tie make two of them disagree, the best vertex's pins alone.
        let tie = 1e-11 * zs;
        let (mut hi, mut lo_m, mut best, mut best_v) = (0u32, 0u32, 0, f64::NEG_INFINITY);
        for k in 0..self.n_vertices {
            let v = dot(&self.vertices[k], &ws, m);
            if v >= zs - tie {
                hi |= self.hi_mask[k];
                lo_m |= self.lo_mask[k];
            }
            if v > best_v {
                (best, best_v) = (k, v);
            }
        }
        if hi & lo_m != 0 {
            (hi, lo_m) = (self.hi_mask[best], self.lo_mask[best]);
        }
        let mut r = *w;
        let mut free = [0usize; N_MAX];
        let mut n_free = 0;
        for i in 0..n {
            let ti = if hi & (1 << i) != 0 {
                z
            } else if lo_m & (1 << i) != 0 {
                lo
            } else {
                free[n_free] = i;
                n_free += 1;
                continue;
            };
            tau[i] = ti;
            for (rr, c) in r.iter_mut().zip(&self.d[i]).take(m) {
                *rr -= c * ti;
            }
        }
        let ok = self.solve_free(&free[..n_free], &r, lo, z, extra, tau);
        if ok { Ok(z) } else { Err(MinimaxError::NotConverged) }
    }

    /// Least-norm tau on the free tendons with D_F tau_F = r, lo <= tau_F <= z.
    fn solve_free(&self, free: &[usize], r: &[f64; M3], lo: f64, z: f64, extra: f64, tau: &mut TendonVec) -> bool {
        let m = self.m;
        let rn = norm(r, m);
        let scale = z.abs().max(lo.abs()) * self.d_norm_max;
        // At least what the gauge let through as rounding (a coupled section's load is a
        // difference of loads of size `extra`; 0 for one section).
        let res_tol = (1e-11 * scale.max(rn)).max(1e-9 * extra);
        if free.is_empty() {
            return rn <= res_tol;
        }
        // Group tendons with identical columns: the least-norm split within a group is equal.
        let mut group_col = [[0.0; M3]; M3];
        let mut group_of = [usize::MAX; N_MAX];
        let mut count = [0usize; M3];
        let mut g = 0;
        for &i in free {
            let c = &self.d[i];
            let found = (0..g).find(|&k| (0..m).all(|r| (group_col[k][r] - c[r]).abs() <= 1e-12 * norm(c, m)));
            match found {
                Some(k) => {
                    group_of[i] = k;
                    count[k] += 1;
                }
                None if g < m => {
                    group_col[g] = *c;
                    group_of[i] = g;
                    count[g] = 1;
                    g += 1;
                }
                None => return self.solve_line(free, r, lo, z, tau),
            }
        }
        // Solve C s = r on the g group columns without squaring their conditioning (the
        // moment rows are ~1e-3 of the axial row, so the columns are nearly parallel).
        let s = match solve_columns(&group_col[..g], r, m) {
            Some(s) => s,
            None => return self.solve_line(free, r, lo, z, tau),
        };
        let mut res = *r;
        for p in 0..g {
            for (rr, c) in res.iter_mut().zip(&group_col[p]).take(m) {
                *rr -= c * s[p];
            }
        }
        if norm(&res, m) > res_tol {
            return false;
        }
        let box_tol = 1e-9 * z.abs().max(1e-300);
        for &i in free {
            let t = s[group_of[i]] / count[group_of[i]] as f64;
            if !(t >= lo - box_tol && t <= z + box_tol) {
                return self.solve_line(free, r, lo, z, tau);
            }
            tau[i] = t.clamp(lo, z);
        }
        true
    }
}

/// The coefficients s with sum_k s_k c_k = r for g <= 3 independent columns c_k
/// (r assumed in their span): projection, cross products, or Cramer's rule.
fn solve_columns(c: &[[f64; M3]], r: &[f64; M3], m: usize) -> Option<[f64; M3]> {
    // a x b of the leading m rows (planar, m = 2: the z component alone).
    let cross_m = |a: &[f64; M3], b: &[f64; M3]| -> [f64; M3] {
        if m == 2 { [a[0] * b[1] - a[1] * b[0], 0.0, 0.0] } else { cross(*a, *b) }
    };
    match c.len() {
        1 => {
            let nn = dot(&c[0], &c[0], m);
            (nn > 0.0).then(|| [dot(&c[0], r, m) / nn, 0.0, 0.0])
        }
        2 => {
            let n = cross_m(&c[0], &c[1]);
            let nn = dot(&n, &n, 3);
            if !(nn > 1e-24 * dot(&c[0], &c[0], m) * dot(&c[1], &c[1], m)) {
                return None;
            }
            Some([dot(&cross_m(r, &c[1]), &n, 3) / nn, dot(&cross_m(&c[0], r), &n, 3) / nn, 0.0])
        }
        3 if m == 3 => {
            let mut a = [[0.0; M3]; M3];
            for (k, col) in c.iter().enumerate() {
                for row in 0..3 {
                    a[row][k] = col[row];
                }
            }
            let det = dot(&c[0], &cross_m(&c[1], &c[2]), 3);
            let scale = norm(&c[0], 3) * norm(&c[1], 3) * norm(&c[2], 3);
            (det.abs() > 1e-12 * scale).then(|| solve_small(&a, r, 3))
        }
        _ => None,
    }
}

impl MinimaxTable {
    /// The free tendons of one optimal face lie on a line of the cross-section (those
    /// perpendicular to the optimal dual vertex). Their least-norm tensions with
    /// sum tau = S, sum t_i tau_i = T (t the coordinate along the line) and lo <= tau <= hi
    /// are tau_i = clip(alpha + beta t_i, lo, hi) (KKT); for each beta, alpha follows from
    /// a sorted breakpoint walk, and g(beta) = sum t_i tau_i - T is monotone and piecewise
    /// linear, so a bracketed regula falsi (Illinois) finds its root exactly, in at most
    /// 200 steps.
    fn solve_line(&self, free: &[usize], r: &[f64; M3], lo: f64, hi: f64, tau: &mut TendonVec) -> bool {
        let m = self.m;
        let k = free.len();
        let pos = |i: usize| -> [f64; 2] { if m == 2 { [-self.d[i][0], 0.0] } else { [-self.d[i][0], -self.d[i][1]] } };
        // The line: from the first free tendon towards the one farthest from it.
        let p0 = pos(free[0]);
        let (mut far, mut far_d) = (p0, 0.0);
        for &i in free {
            let p = pos(i);
            let dd = (p[0] - p0[0]).hypot(p[1] - p0[1]);
            if dd > far_d {
                (far, far_d) = (p, dd);
            }
        }
        let kf = k as f64;
        let slack = 1e-11 * kf * hi.abs().max(lo.abs());
        let r_mom = if m == 2 { [r[0], 0.0] } else { [r[0], r[1]] };
        if !(r[m - 1] >= kf * lo - slack && r[m - 1] <= kf * hi + slack) {
            return false;
        }
        let s_tot = r[m - 1].clamp(kf * lo, kf * hi);
        let mut t = [0.0; N_MAX];
        let e = if far_d > 0.0 { [(far[0] - p0[0]) / far_d, (far[1] - p0[1]) / far_d] } else { [1.0, 0.0] };
        for (j, &i) in free.iter().enumerate() {
            let p = pos(i);
            t[j] = (p[0] - p0[0]) * e[0] + (p[1] - p0[1]) * e[1];
        }
        // Sum tau_i (p0 + t_i e) = -r_mom, so sum t_i tau_i = e . (-r_mom - p0 S).
        let t_tot = -(r_mom[0] + p0[0] * s_tot) * e[0] - (r_mom[1] + p0[1] * s_tot) * e[1];
        let t = &t[..k];
        let clip = |x: f64| x.clamp(lo, hi);
        // alpha(beta): root of sum clip(alpha + beta t_i) = S, exact on its linear piece.
        let alpha_of = |beta: f64| -> f64 {
            let mut bp = [0.0; 2 * N_MAX];
            for j in 0..k {
                bp[2 * j] = lo - beta * t[j];
                bp[2 * j + 1] = hi - beta * t[j];
            }
            let bp = &mut bp[..2 * k];
            bp.sort_by(f64::total_cmp);
            let h = |a: f64| (0..k).map(|j| clip(a + beta * t[j])).sum::<f64>() - s_tot;
            let mut prev = bp[0];
            let mut h_prev = h(prev);
            if h_prev >= 0.0 {
                return prev;
            }
            for &b in bp.iter().skip(1) {
                let hb = h(b);
                if hb >= 0.0 {
                    return if hb > h_prev { prev + (b - prev) * (-h_prev) / (hb - h_prev) } else { b };
                }
                (prev, h_prev) = (b, hb);
            }
            prev
        };
        let g = |beta: f64| {
            let a = alpha_of(beta);
            (0..k).map(|j| t[j] * clip(a + beta * t[j])).sum::<f64>() - t_tot
        };
        let t_span = t.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(f64::MIN_POSITIVE);
        let g_tol = 1e-13 * (t_tot.abs() + t_span * hi.abs() * k as f64);
        let mut beta = 0.0;
        let mut gb = g(0.0);
        if gb.abs() > g_tol && far_d > 0.0 {
            // Bracket the root by doubling, then regula falsi with the Illinois rule.
            let mut step = (hi - lo).abs().max(hi.abs()).max(1e-300) / t_span;
            let dir = if gb < 0.0 { 1.0 } else { -1.0 };
            let (mut a, mut ga) = (0.0, gb);
            let (mut b, mut gbb) = (dir * step, g(dir * step));
            let mut n = 0;
            while gbb.signum() == ga.signum() && gbb.abs() > g_tol && n < 200 {
                (a, ga) = (b, gbb);
                step *= 2.0;
                b = dir * step;
                gbb = g(b);
                n += 1;
            }
            let mut side = 0;
            for _ in 0..200 {
                if gbb.abs() <= g_tol {
                    break;
                }
                let c = if gbb != ga { b - gbb * (b - a) / (gbb - ga) } else { 0.5 * (a + b) };
                let gc = g(c);
                if gc.signum() == gbb.signum() {
                    (b, gbb) = (c, gc);
                    if side == -1 {
                        ga *= 0.5;
                    }
                    side = -1;
                } else {
                    (a, ga) = (b, gbb);
                    (b, gbb) = (c, gc);
                    side = 1;
                }
                if (b - a).abs() <= 1e-15 * b.abs() {
                    break;
                }
            }
            beta = b;
            gb = gbb;
        }
        if !(gb.abs() <= 1e-9 * (t_tot.abs() + t_span * hi.abs() * k as f64)) {
            return false;
        }
        let a = alpha_of(beta);
        for (j, &i) in free.iter().enumerate() {
            tau[i] = clip(a + beta * t[j]);
        }
        true
    }
}
