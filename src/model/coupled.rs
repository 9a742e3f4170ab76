//! Several coupled sections (the paper's section V, "mechanical couplings among sections").
//!
//! A tendon that ends at the tip of section s_i runs through, and loads, sections 1..=s_i,
//! so row block j of D tau = Km q sums the tensions of every tendon ending in section j or
//! beyond. Subtracting block j+1 from block j, an invertible map of the loads, leaves
//!
//!   G_j tau_j = u_j,   u_j = w_j - w_(j+1)  (u_k = w_k),   w = Km q,
//!
//! where G_j holds the columns of the tendons that end in section j and tau_j their
//! tensions: each section's own tendons carry the difference between its load and the next
//! section's. The sections decouple, and every question reduces to one-section questions
//! that [`MinimaxTable`] and [`InputFilter`] answer exactly:
//!
//! - Minimax: z* = max_j z_j*, where z_j* is the optimum of section j's own subproblem
//!   (a gauge over its dual vertices, bounded time). The least-norm point among the optima
//!   is, section by section, the least-norm tau_j with G_j tau_j = u_j and lo <= tau_j <= z*:
//!   the section's own least-norm minimax where z_j* = z*, else a box-constrained
//!   least-norm solve: in closed form when the section has one tendon more than rows (its
//!   solutions a line, `line_least_norm`), else `box_least_norm`, a semismooth Newton
//!   iteration on the dual, in at most 3 unknowns, with exact line search.
//! - The filter, generalising (35), section by section from the loads u_j: (1) each
//!   section's curvature magnitude is limited; (2) curvatures that no tau >= lo can produce
//!   are moved to the nearest producible curvature vector (Euclidean in all the sections'
//!   curvatures at once: a projection onto a polyhedron of at most 8 half-spaces, by
//!   enumerating active sets); (3) strains are clamped tip first into the range the
//!   section's own tendons can hold, given the strain of the section after it; (4) with a
//!   tension ceiling, the strains are lowered towards the least ones as far as needed, and
//!   only where even those exceed it are all curvatures shortened together along their
//!   direction.
//!
//! For one section this is not used: the one-section filter and resolvers are exactly
//! the paper's, bit for bit.

use super::dense::{dot, dot2, hypot, mul_nv, norm};
use super::filter::{ClipReason, FilterLimits, Filtered, InputFilter, scale_to};
use super::minimax::{M3, MinimaxError, MinimaxTable};
use super::{M_MAX, Manipulator, N_MAX, Q, S_MAX, TendonVec};

/// One section's own subproblem.
#[derive(Clone, Debug)]
struct Part {
    /// The section alone: the tendons that end in it, its Km_j and L0_j.
    man: Manipulator,
    /// Their indices in the whole design.
    own: [usize; N_MAX],
    /// Exact minimax of the subproblem.
    table: MinimaxTable,
    /// Producible moments and strain ranges of the subproblem (floor `min_tension`).
    filter: InputFilter,
    /// Kb_j and Ka_j.
    kb: f64,
    ka: f64,
    /// The section's curvature limit [1/m].
    kmax: Option<f64>,
    /// A unit vector spanning the null space of G_j when it is one-dimensional (one tendon
    /// more than the section has rows, the usual design), else `None`.
    null: Option<TendonVec>,
}

/// Everything a coupled design precomputes: built once per design, no allocation after.
#[derive(Clone, Debug)]
pub struct Coupled {
    k: usize,
    sec_m: usize,
    limits: FilterLimits,
    parts: Vec<Part>,
}

/// One section of a design as the tools show it: the section alone (the tendons that end
/// in it), its filter (the floor `min_tension`, no ceiling) and its curvature limit. With
/// several sections, what it can hold is what it holds with the sections beyond it straight
/// and unstrained (its own moment is then Kb_j kappa_j).
#[derive(Clone, Copy)]
pub struct SectionView<'a> {
    /// The section alone.
    pub man: &'a Manipulator,
    /// Its producible moments and strain ranges.
    pub filter: &'a InputFilter,
    /// Its curvature limit [1/m].
    pub max_curvature: Option<f64>,
}

/// Most half-space constraints of the curvature projection: two per section.
const C_MAX: usize = 2 * S_MAX;
/// Most curvature unknowns: two per section.
const X_MAX: usize = 2 * S_MAX;

impl Coupled {
    /// Precompute `man` (k >= 1 sections) with the filter `limits` and each section's own
    /// curvature limit `kmax[j]` (`None`: `limits.max_curvature`).
    pub fn new(man: &Manipulator, limits: FilterLimits, kmax: &[Option<f64>]) -> Coupled {
        let parts = (0..man.k)
            .map(|j| {
                let (sec, own) = man.section_alone(j);
                let lim = FilterLimits { max_curvature: None, min_tension: limits.min_tension, max_tension: None };
                Part {
                    table: MinimaxTable::new(&sec),
                    filter: InputFilter::new(&sec, lim),
                    kb: sec.km[0],
                    ka: sec.km[sec.m - 1],
                    kmax: kmax.get(j).copied().flatten().or(limits.max_curvature),
                    null: null_line(&sec),
                    man: sec,
                    own,
                }
            })
            .collect();
        Coupled { k: man.k, sec_m: man.sec_m, limits, parts }
    }

    /// Each section, base first, as [`SectionView`].
    pub fn sections(&self) -> impl Iterator<Item = SectionView<'_>> {
        self.parts.iter().map(|p| SectionView { man: &p.man, filter: &p.filter, max_curvature: p.kmax })
    }

    /// The decoupled loads u_j = w_j - w_(j+1) of q, each in its section's first rows, and
    /// the size of the loads they are differences of (|w|). A component within rounding of
    /// the largest load of its kind (moments, axial forces) is zero, and so is a section's
    /// whole load when every component of it is below 1e-12: a filtered configuration on a
    /// section's boundary (its own tendons slack, say) stays on it. (Never one component
    /// alone for its size: a section whose tendons all lie on one side holds an axial force
    /// only with its moment, and a nearly straight command has both tiny.)
    fn loads(&self, man: &Manipulator, q: &Q) -> ([[f64; M3]; S_MAX], [f64; S_MAX]) {
        let (sm, k) = (self.sec_m, self.k);
        let mut w = [0.0; M_MAX];
        let mut big = [0.0f64; 2];
        for r in 0..man.m {
            w[r] = man.km[r] * q.v[r];
            let kind = usize::from(r % sm == sm - 1);
            big[kind] = big[kind].max(w[r].abs());
        }
        let mut u = [[0.0; M3]; S_MAX];
        let mut size = [0.0; S_MAX];
        for (j, uj) in u.iter_mut().enumerate().take(k) {
            for r in 0..sm {
                let (a, b) = (w[j * sm + r], if j + 1 < k { w[(j + 1) * sm + r] } else { 0.0 });
                let d = a - b;
                uj[r] = if d.abs() <= 1e-12 * big[usize::from(r == sm - 1)] { 0.0 } else { d };
                size[j] += a * a + b * b;
            }
            // Below 1e-12 (N, N m) a load is nothing a tendon could carry (1e-9 N at a 1 mm
            // arm) and only rounding of the filter's boundary.
            if uj[..sm].iter().all(|v| v.abs() <= 1e-12) {
                uj[..sm].fill(0.0);
            }
            // The loads u_j is the difference of, plus an absolute floor: minimax allows
            // 1e-9 of this for rounding, and the floor makes that 1e-12 (N, N m), the size
            // zeroed above, so that a nearly straight pose (every load near zero) is not
            // judged against its own rounding.
            size[j] = size[j].sqrt() + 1e-3;
        }
        (u, size)
    }

    /// The minimax optimum z* = max_j z_j* for q, with floor `lo` \[N\].
    pub fn optimum(&self, man: &Manipulator, q: &Q, lo: f64) -> Result<f64, MinimaxError> {
        let (u, size) = self.loads(man, q);
        let mut z = lo;
        for (j, p) in self.parts.iter().enumerate() {
            z = z.max(p.table.optimum_within(&u[j], lo, size[j])?);
        }
        Ok(z)
    }

    /// [`Self::optimum`] and its gradient dz*/dq: the largest section's optimal dual vertex
    /// lambda through its load u_j = w_j - w_(j+1), w = Km q (zero where the floor sets z*).
    pub fn optimum_gradient(&self, man: &Manipulator, q: &Q, lo: f64) -> Result<(f64, [f64; M_MAX]), MinimaxError> {
        let (u, size) = self.loads(man, q);
        let sm = self.sec_m;
        let mut z = lo;
        let mut grad = [0.0; M_MAX];
        for (j, p) in self.parts.iter().enumerate() {
            let (zj, lambda) = p.table.optimum_gradient_within(&u[j], lo, size[j])?;
            if zj > z {
                z = zj;
                grad = [0.0; M_MAX];
                for r in 0..sm {
                    grad[j * sm + r] = lambda[r] * man.km[j * sm + r];
                    if j + 1 < self.k {
                        grad[(j + 1) * sm + r] = -lambda[r] * man.km[(j + 1) * sm + r];
                    }
                }
            }
        }
        Ok((z, grad))
    }

    /// The least-norm minimax tensions for q with floor `lo`: writes tau, returns z*.
    pub fn solve(&self, man: &Manipulator, q: &Q, lo: f64, tau: &mut TendonVec) -> Result<f64, MinimaxError> {
        let (u, size) = self.loads(man, q);
        let mut zs = [0.0; S_MAX];
        let mut z = lo;
        for (j, p) in self.parts.iter().enumerate() {
            zs[j] = p.table.optimum_within(&u[j], lo, size[j])?;
            z = z.max(zs[j]);
        }
        tau.reset(man.n, 0.0);
        for (j, p) in self.parts.iter().enumerate() {
            let mut t = TendonVec::zeros(p.man.n);
            // The section's own least-norm minimax where it sets the optimum, or where its
            // own tendons can hold u_j in one way only (the box solve then has no interior
            // to work in and stops short): the same point, its tensions within z*.
            let sets = zs[j] >= z - 1e-12 * z.abs();
            let boxed = !sets
                && match &p.null {
                    Some(nu) => line_least_norm(&p.man, nu, &widen(&u[j]), lo, z, &mut t),
                    None => box_least_norm(&p.man, &widen(&u[j]), lo, z, &mut t),
                };
            if !boxed {
                p.table.solve_within(&u[j], lo, size[j], &mut t)?;
            }
            for (a, &v) in t.iter().enumerate() {
                tau[p.own[a]] = v;
            }
        }
        Ok(z)
    }

    /// Section j's curvature vector and strain in q.
    fn split(&self, q: &Q, j: usize) -> ([f64; 2], f64) {
        let s = q.section(j, self.sec_m);
        (s.kappa(), s.eps())
    }

    fn join(&self, kappa: &[[f64; 2]; S_MAX], eps: &[f64; S_MAX]) -> Q {
        let mut q = Q::zeros_sections(self.k, self.sec_m);
        for j in 0..self.k {
            let s = if self.sec_m == 2 {
                Q::planar(kappa[j][0], eps[j])
            } else {
                Q::spatial(kappa[j][0], kappa[j][1], eps[j])
            };
            q.set_section(j, &s);
        }
        q
    }

    /// Section j's own bending moment for the curvatures `kappa`: Kb_j kappa_j - Kb_(j+1) kappa_(j+1).
    fn moment(&self, kappa: &[[f64; 2]; S_MAX], j: usize) -> [f64; 2] {
        let p = &self.parts[j];
        let mut m = [p.kb * kappa[j][0], p.kb * kappa[j][1]];
        if j + 1 < self.k {
            let n = &self.parts[j + 1];
            m[0] -= n.kb * kappa[j + 1][0];
            m[1] -= n.kb * kappa[j + 1][1];
        }
        m
    }

    /// The filter's steps 1-4 on q_des; `peak` gives the resolver's largest tension at a
    /// feasible q, consulted only with a tension ceiling.
    pub fn filter(&self, q_des: &Q, mut peak: impl FnMut(&Q) -> f64) -> Filtered {
        let mut reasons = ClipReason::default();
        let mut kappa = [[0.0; 2]; S_MAX];
        let mut eps_des = [0.0; S_MAX];
        for j in 0..self.k {
            let (kj, ej) = self.split(q_des, j);
            kappa[j] = kj;
            eps_des[j] = ej;
            // 1. The section's curvature magnitude.
            if let Some(kmax) = self.parts[j].kmax {
                let kn = hypot(kj[0], kj[1]);
                if kn > kmax {
                    reasons |= ClipReason::MAX_CURVATURE;
                    kappa[j] = scale_to(kj, kn, kmax);
                }
            }
        }
        let kappa = self.producible(kappa, &mut reasons);
        let q1 = self.strains(&kappa, &eps_des, &mut reasons);
        let Some(hi) = self.limits.max_tension else {
            return Filtered { q: q1, reasons };
        };
        let p1 = peak(&q1);
        if p1 <= hi * (1.0 + 1e-12) {
            return Filtered { q: q1, reasons };
        }
        reasons |= ClipReason::MAX_TENSION;
        // 4. The ceiling. As with one section, a strain alone never straightens it: first
        // the strains move from the commanded ones towards the least ones (a segment of
        // feasible strains: their constraints are linear) as far as the ceiling needs; only
        // when the least strains exceed it too are all curvatures shortened together along
        // their direction, at the least strains. The peak along either path is continuous,
        // so the largest parameter within the ceiling is the root `largest_within` brackets.
        let mut rl = ClipReason::default();
        let ql = self.strains(&kappa, &[f64::NEG_INFINITY; S_MAX], &mut rl);
        let gl = peak(&ql) - hi;
        if gl <= hi * 1e-12 {
            let mix = |t: f64| {
                let mut q = ql;
                for j in 0..self.k {
                    let r = j * self.sec_m + self.sec_m - 1;
                    q.v[r] = ql.v[r] + t * (q1.v[r] - ql.v[r]);
                }
                q
            };
            let g1 = p1 - hi;
            let t = largest_within(|t| peak(&mix(t)) - hi, gl, g1, hi);
            return Filtered { q: mix(t), reasons: reasons | ClipReason::EPS_LOWERED };
        }
        let at = |s: f64, r: &mut ClipReason| {
            let mut ks = kappa;
            for kj in ks.iter_mut().take(self.k) {
                *kj = [kj[0] * s, kj[1] * s];
            }
            let ks = self.producible(ks, r);
            self.strains(&ks, &[f64::NEG_INFINITY; S_MAX], r)
        };
        let mut r0 = ClipReason::default();
        let q0 = at(0.0, &mut r0);
        let g0 = peak(&q0) - hi;
        if g0 > hi * 1e-12 {
            // Even the straightest producible pose (straight, unless the pretension alone
            // bends a section) at its least strains exceeds the ceiling: that pose.
            return Filtered { q: q0, reasons: reasons | r0 | ClipReason::EPS_LOWERED };
        }
        let s = largest_within(|s| peak(&at(s, &mut ClipReason::default())) - hi, g0, gl, hi);
        let mut r = ClipReason::default();
        let q = at(s, &mut r);
        Filtered { q, reasons: reasons | r | ClipReason::EPS_LOWERED }
    }

    /// Step 3: the strains, tip first, each clamped into the range its section's own
    /// tendons can hold given the next section's strain: Ka_j eps_j - Ka_(j+1) eps_(j+1)
    /// must lie in the axial force range of section j's moment.
    fn strains(&self, kappa: &[[f64; 2]; S_MAX], eps_des: &[f64; S_MAX], reasons: &mut ClipReason) -> Q {
        let mut eps = [0.0; S_MAX];
        for j in (0..self.k).rev() {
            let p = &self.parts[j];
            let m = self.moment(kappa, j);
            let (vlo, vhi) = p
                .filter
                .axial_force_range(m)
                .or_else(|| p.filter.axial_force_range(p.filter.nearest_moment(m)))
                .unwrap_or((0.0, 0.0));
            let next = if j + 1 < self.k { self.parts[j + 1].ka * eps[j + 1] } else { 0.0 };
            let (emin, emax) = ((vlo + next) / p.ka, (vhi + next) / p.ka);
            eps[j] = if !(eps_des[j] >= emin) {
                if eps_des[j].is_finite() {
                    *reasons |= ClipReason::EPS_RAISED;
                }
                emin
            } else if eps_des[j] > emax {
                *reasons |= ClipReason::EPS_LOWERED;
                emax
            } else {
                eps_des[j]
            };
        }
        self.join(kappa, &eps)
    }

    /// Step 2: `kappa` when every section's own moment is producible, else the nearest
    /// curvature vector (Euclidean over all sections) at which each is.
    fn producible(&self, kappa: [[f64; 2]; S_MAX], reasons: &mut ClipReason) -> [[f64; 2]; S_MAX] {
        if (0..self.k).all(|j| self.parts[j].filter.axial_force_range(self.moment(&kappa, j)).is_some()) {
            return kappa;
        }
        *reasons |= ClipReason::DIRECTION;
        // Unknowns x: the curvature components (planar one per section, spatial two).
        let dk = self.sec_m - 1;
        let nx = self.k * dk;
        let mut x0 = [0.0; X_MAX];
        for j in 0..self.k {
            x0[j * dk..(j + 1) * dk].copy_from_slice(&kappa[j][..dk]);
        }
        // Constraints a . x >= b: nv . (Kb_j kappa_j - Kb_(j+1) kappa_(j+1) - pre_j) >= 0.
        let mut a = [[0.0; X_MAX]; C_MAX];
        let mut b = [0.0; C_MAX];
        let mut nc = 0;
        for j in 0..self.k {
            let (nv, count, pre) = self.parts[j].filter.moment_half_planes();
            for v in &nv[..count] {
                for c in 0..dk {
                    a[nc][j * dk + c] = v[c] * self.parts[j].kb;
                    if j + 1 < self.k {
                        a[nc][(j + 1) * dk + c] = -v[c] * self.parts[j + 1].kb;
                    }
                }
                b[nc] = dot2(*v, pre);
                nc += 1;
            }
        }
        let x = project_polyhedron(&a[..nc], &b[..nc], &x0[..nx]);
        let mut out = [[0.0; 2]; S_MAX];
        for j in 0..self.k {
            out[j][..dk].copy_from_slice(&x[j * dk..(j + 1) * dk]);
        }
        out
    }
}

/// The largest x in [0, 1] with g(x) <= 0 for a continuous g with g(0) = `g0` <= 0 < g(1)
/// = `g1` (within `hi` 1e-12): regula falsi with the Illinois rule, always keeping the end
/// within, at most 48 evaluations (bisection's count; it takes about 10), stopping once
/// g(x) is within 1e-9 `hi` of 0.
fn largest_within(mut g: impl FnMut(f64) -> f64, g0: f64, g1: f64, hi: f64) -> f64 {
    let (mut a, mut ga, mut b, mut gb) = (0.0, g0, 1.0, g1);
    let mut side = 0;
    for _ in 0..48 {
        if b - a <= 1e-12 {
            break;
        }
        let mut c = if gb != ga { b - gb * (b - a) / (gb - ga) } else { 0.5 * (a + b) };
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        let gc = g(c);
        if gc <= hi * 1e-12 {
            (a, ga) = (c, gc);
            if side == 1 {
                gb *= 0.5;
            }
            side = 1;
            if gc >= -hi * 1e-9 {
                break;
            }
        } else {
            (b, gb) = (c, gc);
            if side == -1 {
                ga *= 0.5;
            }
            side = -1;
        }
    }
    a
}

/// The Euclidean projection of `x0` onto {x : a_c . x >= b_c for every c} (a nonempty
/// polyhedron of at most [`C_MAX`] half-spaces in at most [`X_MAX`] unknowns): the KKT
/// point of every active set is tried (at most 2^8), the nearest feasible one with
/// nonnegative multipliers is the projection.
fn project_polyhedron(a: &[[f64; X_MAX]], b: &[f64], x0: &[f64]) -> [f64; X_MAX] {
    let (nc, nx) = (a.len(), x0.len());
    let dot = |u: &[f64; X_MAX], v: &[f64]| -> f64 { (0..nx).map(|i| u[i] * v[i]).sum() };
    let scale = |c: usize| {
        (0..nx).map(|i| a[c][i].abs()).fold(0.0, f64::max) * (1.0 + x0.iter().fold(0.0f64, |m, v| m.max(v.abs())))
    };
    let feasible = |x: &[f64; X_MAX]| (0..nc).all(|c| dot(&a[c], &x[..nx]) >= b[c] - 1e-9 * (scale(c) + b[c].abs()));
    let active = |mask: u32| {
        let mut s = [0; C_MAX];
        let mut n = 0;
        for c in 0..nc {
            if mask & (1 << c) != 0 {
                s[n] = c;
                n += 1;
            }
        }
        (s, n)
    };
    // The step from x onto the affine set {A_S y = b_S}: (A_S A_S^T) mu = b_S - A_S x,
    // then x + A_S^T mu (x and mu unchanged when A_S A_S^T is singular).
    let onto = |set: &[usize], x: &mut [f64; X_MAX]| -> Option<[f64; C_MAX]> {
        let ns = set.len();
        let mut g = [[0.0; C_MAX + 1]; C_MAX];
        for r in 0..ns {
            for c in 0..ns {
                g[r][c] = dot(&a[set[r]], &a[set[c]][..nx]);
            }
            g[r][ns] = b[set[r]] - dot(&a[set[r]], &x[..nx]);
        }
        let mu = gauss(&mut g, ns)?;
        for r in 0..ns {
            for i in 0..nx {
                x[i] += a[set[r]][i] * mu[r];
            }
        }
        Some(mu)
    };
    let mut best = [0.0; X_MAX];
    let mut best_mask = 0;
    let mut best_d = f64::INFINITY;
    for mask in 1u32..(1 << nc) {
        let (set, ns) = active(mask);
        if ns > nx {
            continue;
        }
        let mut x = [0.0; X_MAX];
        x[..nx].copy_from_slice(x0);
        let Some(mu) = onto(&set[..ns], &mut x) else { continue };
        if mu[..ns].iter().any(|&m| m < -1e-12 * (1.0 + m.abs())) {
            continue;
        }
        if !feasible(&x) {
            continue;
        }
        let d: f64 = (0..nx).map(|i| (x[i] - x0[i]).powi(2)).sum();
        if d < best_d {
            (best, best_mask, best_d) = (x, mask, d);
        }
    }
    // One step of refinement: x0 + A_S^T mu holds the active constraints to the rounding
    // of x0, which near the apex of the cone (every moment nearly zero, x far smaller than
    // x0) is far larger than x; from x they hold to the rounding of x itself (at the apex,
    // zero), so a section left with no moment is left with none.
    if best_mask != 0 {
        let (set, ns) = active(best_mask);
        let _ = onto(&set[..ns], &mut best);
    }
    best
}

/// Solve the n x n system in the augmented matrix `g` (column n the right-hand side) by
/// Gaussian elimination with partial pivoting; `None` when it is singular.
fn gauss(g: &mut [[f64; C_MAX + 1]; C_MAX], n: usize) -> Option<[f64; C_MAX]> {
    let big = (0..n).flat_map(|r| (0..n).map(move |c| (r, c))).map(|(r, c)| g[r][c].abs()).fold(0.0, f64::max);
    for col in 0..n {
        let piv = (col..n).max_by(|&p, &q| g[p][col].abs().total_cmp(&g[q][col].abs()))?;
        if !(g[piv][col].abs() > 1e-12 * big) {
            return None;
        }
        g.swap(col, piv);
        for r in 0..n {
            if r != col {
                let f = g[r][col] / g[col][col];
                for c in col..=n {
                    g[r][c] -= f * g[col][c];
                }
            }
        }
    }
    let mut x = [0.0; C_MAX];
    for r in 0..n {
        x[r] = g[r][n] / g[r][r];
    }
    Some(x)
}

/// A unit vector spanning D's null space when it is one-dimensional (n = m + 1): the
/// largest projection of a unit vector e_i onto it, (I - D^T (D D^T)^-1 D) e_i, normalised.
/// Built once per design.
fn null_line(man: &Manipulator) -> Option<TendonVec> {
    let (m, n) = (man.m, man.n);
    if n != m + 1 {
        return None;
    }
    let mut best = TendonVec::zeros(n);
    let mut best_norm = 0.0;
    for i in 0..n {
        // lambda = (D D^T)^-1 d_i; v = e_i - D^T lambda.
        let lam = mul_nv(&man.ddt_inv, &man.d[i], m);
        let mut v = TendonVec::zeros(n);
        for (a, va) in v.iter_mut().enumerate() {
            *va = if a == i { 1.0 } else { 0.0 } - dot(&man.d[a], &lam, m);
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > best_norm {
            best_norm = norm;
            best = v;
        }
    }
    (best_norm > 1e-9).then(|| {
        for x in best.iter_mut() {
            *x /= best_norm;
        }
        best
    })
}

/// A section's load (its own rows) in the rows of the largest design.
fn widen(u: &[f64; M3]) -> [f64; M_MAX] {
    std::array::from_fn(|r| if r < M3 { u[r] } else { 0.0 })
}

/// [`box_least_norm`] in closed form when D's null space is the line of the unit vector
/// `nu`: every tau with D tau = u is tau0 + t nu, tau0 = D^T (D D^T)^-1 u the least-norm one
/// (orthogonal to nu), so |tau|^2 = |tau0|^2 + t^2 and the least-norm point in the box is t
/// = 0 clamped into the interval of t the box allows. False when that interval is empty.
fn line_least_norm(man: &Manipulator, nu: &TendonVec, u: &[f64; M_MAX], lo: f64, hi: f64, tau: &mut TendonVec) -> bool {
    let (m, n) = (man.m, man.n);
    let lam = mul_nv(&man.ddt_inv, u, m);
    // Rounding of the tensions' size: a box just wide enough still holds its point, and a
    // component of the unit nu this small is a zero (two tendons at one position leave the
    // others' components at 1e-17, which would otherwise pin t).
    let slack = 1e-12 * (hi.abs() + lo.abs() + 1.0);
    let (mut tmin, mut tmax) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut t0 = TendonVec::zeros(n);
    for i in 0..n {
        t0[i] = dot(&man.d[i], &lam, m);
        let v = nu[i];
        if v > 1e-12 {
            tmin = tmin.max((lo - t0[i]) / v);
            tmax = tmax.min((hi - t0[i]) / v);
        } else if v < -1e-12 {
            tmin = tmin.max((hi - t0[i]) / v);
            tmax = tmax.min((lo - t0[i]) / v);
        } else if !(t0[i] >= lo - slack && t0[i] <= hi + slack) {
            return false;
        }
    }
    if !(tmin <= tmax + slack) {
        return false;
    }
    let t = if tmin > 0.0 {
        tmin
    } else if tmax < 0.0 {
        tmax
    } else {
        0.0
    };
    *tau = TendonVec::zeros(n);
    for i in 0..n {
        tau[i] = (t0[i] + t * nu[i]).clamp(lo, hi);
    }
    true
}

/// The least-norm tau with D tau = u and lo <= tau <= hi for a one-section `man` (m <= 3),
/// when that box is not tight (hi above the section's own minimax optimum). By the KKT
/// conditions tau = clip(D^T lambda, lo, hi) where lambda maximises the concave, piecewise
/// quadratic dual u . lambda - sum_i psi(d_i . lambda) (psi' = clip); its gradient is the
/// residual u - D tau(lambda). Semismooth Newton from the unconstrained least-norm
/// multiplier, each step (D_F D_F^T, over the tendons strictly inside the box, regularised
/// when they do not span) followed by an exact line search along the piecewise-linear
/// derivative: at most 64 steps; false when the residual is not small by then.
fn box_least_norm(man: &Manipulator, u: &[f64; M_MAX], lo: f64, hi: f64, tau: &mut TendonVec) -> bool {
    let (m, n) = (man.m, man.n);
    let dmax = man.d[..n].iter().map(|c| norm(c, m)).fold(0.0, f64::max);
    let tol = 1e-11 * (norm(u, m) + n as f64 * hi.abs().max(lo.abs()) * dmax).max(f64::MIN_POSITIVE);
    let mut lam = mul_nv(&man.ddt_inv, u, m);
    *tau = TendonVec::zeros(n);
    // tau(lambda), the residual and the Hessian of the free tendons.
    let eval = |lam: &[f64; M_MAX], tau: &mut TendonVec| -> ([f64; M_MAX], [[f64; 3]; 3]) {
        let mut res = *u;
        let mut h = [[0.0; 3]; 3];
        for i in 0..n {
            let c = &man.d[i];
            let s = dot(c, lam, m);
            let t = s.clamp(lo, hi);
            tau[i] = t;
            for r in 0..m {
                res[r] -= c[r] * t;
            }
            if s > lo && s < hi {
                for r in 0..m {
                    for q in 0..m {
                        h[r][q] += c[r] * c[q];
                    }
                }
            }
        }
        (res, h)
    };
    for _ in 0..64 {
        let (res, h) = eval(&lam, tau);
        if norm(&res, m) <= tol {
            return true;
        }
        // Newton direction (H + mu I) delta = res.
        let trace = (0..m).map(|r| h[r][r]).sum::<f64>();
        let mu = 1e-10 * trace.max(dmax * dmax) + f64::MIN_POSITIVE;
        let mut g = [[0.0; C_MAX + 1]; C_MAX];
        for r in 0..m {
            for q in 0..m {
                g[r][q] = h[r][q] + if r == q { mu } else { 0.0 };
            }
            g[r][m] = res[r];
        }
        let Some(delta) = gauss(&mut g, m) else { return false };
        let mut dl = [0.0; M_MAX];
        dl[..m].copy_from_slice(&delta[..m]);
        // phi(a) = delta . residual(lambda + a delta): decreasing, piecewise linear in a.
        let phi = |a: f64| -> f64 {
            let mut l = lam;
            for r in 0..m {
                l[r] += a * dl[r];
            }
            let mut t = TendonVec::zeros(n);
            let (r, _) = eval(&l, &mut t);
            dot(&dl, &r, m)
        };
        let mut bp = [0.0; 2 * N_MAX];
        let mut nb = 0;
        for c in &man.d[..n] {
            let (s, gd) = (dot(c, &lam, m), dot(c, &dl, m));
            if gd != 0.0 {
                for bound in [lo, hi] {
                    let a = (bound - s) / gd;
                    if a > 0.0 {
                        bp[nb] = a;
                        nb += 1;
                    }
                }
            }
        }
        let bp = &mut bp[..nb];
        bp.sort_by(f64::total_cmp);
        let (mut a_prev, mut p_prev) = (0.0, phi(0.0));
        if !(p_prev > 0.0) {
            return false;
        }
        let mut step = None;
        for &a in bp.iter() {
            let p = phi(a);
            if p <= 0.0 {
                step = Some(a_prev + (a - a_prev) * p_prev / (p_prev - p));
                break;
            }
            (a_prev, p_prev) = (a, p);
        }
        let step = match step {
            Some(s) => s,
            None => {
                // Past the last breakpoint phi is linear: its slope from one more sample.
                let a1 = a_prev + 1.0;
                let p1 = phi(a1);
                if !(p1 < p_prev) {
                    return false;
                }
                a_prev + p_prev / (p_prev - p1)
            }
        };
        for r in 0..m {
            lam[r] += step * dl[r];
        }
    }
    let (res, _) = eval(&lam, tau);
    norm(&res, m) <= tol
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form on a line agrees with the Newton iteration wherever the box has room:
    /// on the spatial catheter, and on a planar section with two tendons at one position
    /// (its null vector has a component of rounding size, which must not pin the line).
    #[test]
    fn the_line_is_the_newton_iterations_point() {
        use crate::config::{Config, Position};
        let catheter = Config::load(std::path::Path::new("config/catheter.toml")).unwrap();
        let twin_again = || {
            let mut twin = Config::default_config();
            for (t, d) in twin.manipulator.tendons.iter_mut().zip([
                0.0012542610672664643,
                -0.0012542610672664643,
                -0.0012542610672664643,
            ]) {
                t.position = Position::Planar(d);
            }
            twin
        };
        for cfg in [catheter, twin_again()] {
            let man = Manipulator::from_config(&cfg);
            let nu = null_line(&man).expect("one tendon more than rows");
            let mut state = 7u64;
            let mut next = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64
            };
            let mut compared = 0;
            for _ in 0..2000 {
                let mut u = [0.0; M_MAX];
                for r in 0..man.m - 1 {
                    u[r] = (2.0 * next() - 1.0) * 0.02;
                }
                u[man.m - 1] = next() * 120.0;
                let lo = 0.5;
                let hi = lo + next() * 120.0;
                let (mut a, mut b) = (TendonVec::zeros(man.n), TendonVec::zeros(man.n));
                let ok_a = line_least_norm(&man, &nu, &u, lo, hi, &mut a);
                let ok_b = box_least_norm(&man, &u, lo, hi, &mut b);
                if ok_a && ok_b {
                    compared += 1;
                    for i in 0..man.n {
                        assert!((a[i] - b[i]).abs() <= 1e-6 * (1.0 + b[i].abs()), "{u:?} [{lo}, {hi}]: {a:?} vs {b:?}");
                    }
                }
            }
            assert!(compared > 100, "{compared}");
        }
        // Found by tests/model/sections.rs: the lone tendon exactly at the floor (a filtered
        // load on the boundary), where the rounding component of nu pinned t far off zero.
        let man = Manipulator::from_config(&twin_again());
        let nu = null_line(&man).unwrap();
        let mut u = [0.0; M_MAX];
        (u[0], u[1]) = (0.14862085558141255, 119.05285573985915);
        let (lo, hi) = (0.2800478856904423, 118.41028946759815);
        let (mut a, mut b) = (TendonVec::zeros(3), TendonVec::zeros(3));
        let (ra, rb) = (line_least_norm(&man, &nu, &u, lo, hi, &mut a), box_least_norm(&man, &u, lo, hi, &mut b));
        assert!(ra && rb, "{ra} {a:?}, {rb} {b:?}, {nu:?}");
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() <= 1e-9 * (1.0 + b[i].abs()), "{a:?} vs {b:?}");
        }
    }
}
