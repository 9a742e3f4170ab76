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

use super::manipulator::solve_small;
use super::{M_MAX, Manipulator, N_MAX, TendonVec};

/// Most dual vertices: spatial n (n - 1).
const V_MAX: usize = N_MAX * (N_MAX - 1);

/// Precomputed dual geometry of one design.
#[derive(Clone, Debug)]
pub struct MinimaxTable {
    m: usize,
    n: usize,
    d: [[f64; M_MAX]; N_MAX],
    /// Dual vertices lambda_k = r_k / h(r_k).
    vertices: [[f64; M_MAX]; V_MAX],
    /// Tendons with d_i . lambda_k > 0 (at the ceiling when vertex k is optimal).
    hi_mask: [u32; V_MAX],
    /// Tendons with d_i . lambda_k < 0 (at the floor).
    lo_mask: [u32; V_MAX],
    n_vertices: usize,
    /// Rays with h(r) = 0: w' must satisfy r . w' <= 0 to be producible.
    recession: [[f64; M_MAX]; 2 * V_MAX],
    n_recession: usize,
    /// sum_i d_i.
    d_sum: [f64; M_MAX],
}

/// Why minimax has no answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MinimaxError {
    /// Km q is outside the cone of D: no tau >= lo holds it (the filter prevents this).
    Infeasible,
    /// The least-norm stage did not converge (never seen; reported rather than guessed).
    NotConverged,
}

fn dot(a: &[f64; M_MAX], b: &[f64; M_MAX], m: usize) -> f64 {
    (0..m).map(|r| a[r] * b[r]).sum()
}

fn norm(a: &[f64; M_MAX], m: usize) -> f64 {
    dot(a, a, m).sqrt()
}

impl MinimaxTable {
    /// Precompute the dual vertices of `man`'s D.
    pub fn new(man: &Manipulator) -> MinimaxTable {
        let (m, n) = (man.m, man.n);
        let mut t = MinimaxTable {
            m,
            n,
            d: man.d,
            vertices: [[0.0; M_MAX]; V_MAX],
            hi_mask: [0; V_MAX],
            lo_mask: [0; V_MAX],
            n_vertices: 0,
            recession: [[0.0; M_MAX]; 2 * V_MAX],
            n_recession: 0,
            d_sum: [0.0; M_MAX],
        };
        for col in &man.d[..n] {
            for r in 0..m {
                t.d_sum[r] += col[r];
            }
        }
        let mut rays = [[0.0; M_MAX]; V_MAX];
        let mut n_rays = 0;
        if m == 2 {
            for col in &man.d[..n] {
                // Perpendicular to d_k = (-p, 1): (1, p).
                rays[n_rays] = [col[1], -col[0], 0.0];
                n_rays += 1;
            }
        } else {
            for i in 0..n {
                for j in i + 1..n {
                    let (a, b) = (&man.d[i], &man.d[j]);
                    let r = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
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
                for (i, col) in man.d[..n].iter().enumerate() {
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

    /// w' = w - lo D 1.
    fn shifted(&self, w: &[f64; M_MAX], lo: f64) -> [f64; M_MAX] {
        let mut ws = [0.0; M_MAX];
        for r in 0..self.m {
            ws[r] = w[r] - lo * self.d_sum[r];
        }
        ws
    }

    /// The optimum z* = min max tau_i subject to D tau = w, tau >= lo [N].
    pub fn optimum(&self, w: &[f64; M_MAX], lo: f64) -> Result<f64, MinimaxError> {
        let ws = self.shifted(w, lo);
        self.check_feasible(&ws)?;
        let z = self.vertices[..self.n_vertices].iter().map(|v| dot(v, &ws, self.m)).fold(0.0, f64::max);
        Ok(lo + z)
    }

    fn check_feasible(&self, ws: &[f64; M_MAX]) -> Result<(), MinimaxError> {
        let wn = norm(ws, self.m);
        for r in &self.recession[..self.n_recession] {
            if dot(r, ws, self.m) > 1e-9 * wn {
                return Err(MinimaxError::Infeasible);
            }
        }
        Ok(())
    }

    /// The least-norm minimax tensions for w = Km q with floor lo: writes tau, returns z*.
    pub fn solve(&self, w: &[f64; M_MAX], lo: f64, tau: &mut TendonVec) -> Result<f64, MinimaxError> {
        let (m, n) = (self.m, self.n);
        let ws = self.shifted(w, lo);
        self.check_feasible(&ws)?;
        let mut zs = 0.0f64;
        for v in &self.vertices[..self.n_vertices] {
            zs = zs.max(dot(v, &ws, m));
        }
        let z = lo + zs;
        *tau = TendonVec::filled(n, lo);
        let wn = norm(w, m);
        let dscale = self.d[..n].iter().map(|c| norm(c, m)).fold(0.0, f64::max);
        if zs <= 1e-15 * (wn + lo * dscale + f64::MIN_POSITIVE) / dscale {
            return Ok(z);
        }
        // Pins from every optimal vertex (complementary slackness).
        let tie = 1e-11 * zs;
        let (mut hi, mut lo_m) = (0u32, 0u32);
        for k in 0..self.n_vertices {
            if dot(&self.vertices[k], &ws, m) >= zs - tie {
                hi |= self.hi_mask[k];
                lo_m |= self.lo_mask[k];
            }
        }
        if hi & lo_m == 0 {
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
            if self.solve_free(&free[..n_free], &r, lo, z, tau) {
                return Ok(z);
            }
        }
        // Degenerate ties or a face the direct solve cannot split: the general stage.
        let all: [usize; N_MAX] = std::array::from_fn(|i| i);
        if least_norm_box(&self.d, &all[..n], m, w, lo, z, tau) { Ok(z) } else { Err(MinimaxError::NotConverged) }
    }

    /// Least-norm tau on the free tendons with D_F tau_F = r, lo <= tau_F <= z.
    fn solve_free(&self, free: &[usize], r: &[f64; M_MAX], lo: f64, z: f64, tau: &mut TendonVec) -> bool {
        let m = self.m;
        let rn = norm(r, m);
        let scale = z.abs().max(lo.abs()) * self.d[..self.n].iter().map(|c| norm(c, m)).fold(0.0, f64::max);
        let res_tol = 1e-11 * scale.max(rn);
        if free.is_empty() {
            return rn <= res_tol;
        }
        // Group tendons with identical columns: the least-norm split within a group is equal.
        let mut group_col = [[0.0; M_MAX]; M_MAX];
        let mut group_of = [usize::MAX; N_MAX];
        let mut count = [0usize; M_MAX];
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
                None => return false,
            }
        }
        // Normal equations (C^T C) s = C^T r on the g group columns.
        let mut a = [[0.0; M_MAX]; M_MAX];
        let mut b = [0.0; M_MAX];
        for p in 0..g {
            b[p] = dot(&group_col[p], r, m);
            for q in 0..g {
                a[p][q] = dot(&group_col[p], &group_col[q], m);
            }
        }
        let det = match g {
            1 => a[0][0],
            2 => a[0][0] * a[1][1] - a[0][1] * a[1][0],
            _ => {
                a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
                    + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
            }
        };
        let diag: f64 = (0..g).map(|p| a[p][p]).product();
        if !(det.abs() > 1e-9 * diag) {
            return false;
        }
        let s = if g == 1 { [b[0] / a[0][0], 0.0, 0.0] } else { solve_small(&a, &b, g) };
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
                return false;
            }
            tau[i] = t.clamp(lo, z);
        }
        true
    }
}

/// Least-norm tau over `idx` with sum_i d_i tau_i = r and lo <= tau_i <= hi, as
/// tau = clip(D^T mu, lo, hi) for the mu that solves D clip(D^T mu, lo, hi) = r
/// (semismooth Newton with exact line search on the dual; at most 64 steps).
pub(crate) fn least_norm_box(
    d: &[[f64; M_MAX]; N_MAX],
    idx: &[usize],
    m: usize,
    r: &[f64; M_MAX],
    lo: f64,
    hi: f64,
    tau: &mut TendonVec,
) -> bool {
    let mut gram = [[0.0; M_MAX]; M_MAX];
    for &i in idx {
        for p in 0..m {
            for q in 0..m {
                gram[p][q] += d[i][p] * d[i][q];
            }
        }
    }
    let trace: f64 = (0..m).map(|p| gram[p][p]).sum();
    let reg = 1e-12 * trace;
    let scale = norm(r, m) + hi.abs() * trace.sqrt();
    let tol = 1e-13 * scale;
    let clip = |s: f64| s.clamp(lo, hi);
    let mut mu = [0.0; M_MAX];
    let residual = |mu: &[f64; M_MAX]| {
        let mut res = *r;
        for &i in idx {
            let t = clip(dot(&d[i], mu, m));
            for (rr, c) in res.iter_mut().zip(&d[i]).take(m) {
                *rr -= c * t;
            }
        }
        res
    };
    let mut ok = false;
    for _ in 0..64 {
        let res = residual(&mu);
        if norm(&res, m) <= tol {
            ok = true;
            break;
        }
        let mut jac = [[0.0; M_MAX]; M_MAX];
        for &i in idx {
            let s = dot(&d[i], &mu, m);
            if s > lo && s < hi {
                for p in 0..m {
                    for q in 0..m {
                        jac[p][q] += d[i][p] * d[i][q];
                    }
                }
            }
        }
        for (p, row) in jac.iter_mut().enumerate().take(m) {
            row[p] += reg;
        }
        let delta = solve_small(&jac, &res, m);
        // Exact line search: phi'(t) = sum_i a_i clip(s_i + t a_i) - r . delta, increasing in t.
        let mut s = [0.0; N_MAX];
        let mut a = [0.0; N_MAX];
        let mut breaks = [0.0; 2 * N_MAX];
        let mut nb = 0;
        for (k, &i) in idx.iter().enumerate() {
            s[k] = dot(&d[i], &mu, m);
            a[k] = dot(&d[i], &delta, m);
            if a[k] != 0.0 {
                for bound in [lo, hi] {
                    let t = (bound - s[k]) / a[k];
                    if t > 0.0 && t.is_finite() {
                        breaks[nb] = t;
                        nb += 1;
                    }
                }
            }
        }
        breaks[..nb].sort_by(f64::total_cmp);
        let k = idx.len();
        let grad = |t: f64| (0..k).map(|j| a[j] * clip(s[j] + t * a[j])).sum::<f64>() - dot(r, &delta, m);
        let slope = |t0: f64, t1: f64| {
            let tm = 0.5 * (t0 + t1);
            (0..k)
                .filter(|&j| {
                    let v = s[j] + tm * a[j];
                    v > lo && v < hi
                })
                .map(|j| a[j] * a[j])
                .sum::<f64>()
        };
        let mut t0 = 0.0;
        let mut g0 = grad(0.0);
        if g0 >= 0.0 {
            break;
        }
        let mut step = f64::NAN;
        for &tb in &breaks[..nb] {
            let sl = slope(t0, tb);
            let g1 = g0 + sl * (tb - t0);
            if g1 >= 0.0 && sl > 0.0 {
                step = t0 - g0 / sl;
                break;
            }
            t0 = tb;
            g0 = grad(tb);
        }
        if step.is_nan() {
            let sl = slope(t0, t0 + 1.0);
            if sl <= 0.0 {
                break;
            }
            step = t0 - g0 / sl;
        }
        for p in 0..m {
            mu[p] += step * delta[p];
        }
    }
    for &i in idx {
        tau[i] = clip(dot(&d[i], &mu, m));
    }
    ok
}
