//! The input filter of eq. (35) and Fig. 10, generalised.
//!
//! With u = Kb kappa (the bending moment), v = Ka eps (the axial force) and c_i = -p_i
//! (minus the tendon's position), tensions tau >= lo hold q exactly when
//! (u - lo sum c_i, v - n lo) lies in the cone of the columns (c_i, 1) of D. The filter
//! keeps the curvature where that is possible and moves it as little as it can where not
//! (planar: to 0, as eq. (35); spatial: the nearest producible curvature), then clamps the
//! strain between the least (eq. 33, generalised) and the largest feasible value, and with
//! a tension ceiling shortens the curvature along its direction until the resolved
//! tensions fit. Everything is precomputed per design; a command costs O(n) planar.

use super::dense::{cross2, dot2, hypot};
use super::{M_MAX, Manipulator, N_MAX, Q};

/// Why the filter changed a command (bit flags).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClipReason(pub u8);

impl ClipReason {
    /// The curvature magnitude exceeded `max_curvature`.
    pub const MAX_CURVATURE: ClipReason = ClipReason(1);
    /// No tendon lies on the flexion side of the commanded direction (eq. 35, kappa clip).
    pub const DIRECTION: ClipReason = ClipReason(2);
    /// eps was below eps_min(kappa) (eq. 33) and was raised.
    pub const EPS_RAISED: ClipReason = ClipReason(4);
    /// eps was above the largest feasible (no antagonistic pair, eq. 34) and was lowered.
    pub const EPS_LOWERED: ClipReason = ClipReason(8);
    /// The resolved tensions would exceed `max_tension`; the curvature was shortened.
    pub const MAX_TENSION: ClipReason = ClipReason(16);
    /// A task-space target lies beyond the feasible configurations: the tip went to the
    /// nearest point the inverse kinematics found ([`super::tip::ik`]; never set by the filter).
    pub const TIP_UNREACHABLE: ClipReason = ClipReason(32);

    /// True when any flag is set.
    pub fn any(self) -> bool {
        self.0 != 0
    }

    /// True when every flag of `other` is set.
    pub fn contains(self, other: ClipReason) -> bool {
        self.0 & other.0 == other.0
    }

    /// The names of the set flags, for telemetry and the command line.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        const NAMES: [&str; 6] =
            ["max_curvature", "direction", "eps_raised", "eps_lowered", "max_tension", "tip_unreachable"];
        (0..NAMES.len()).filter(move |b| self.0 & (1 << b) != 0).map(|b| NAMES[b])
    }
}

impl std::ops::BitOr for ClipReason {
    type Output = ClipReason;
    fn bitor(self, o: ClipReason) -> ClipReason {
        ClipReason(self.0 | o.0)
    }
}

impl std::ops::BitOrAssign for ClipReason {
    fn bitor_assign(&mut self, o: ClipReason) {
        self.0 |= o.0;
    }
}

/// Limits the filter applies beyond feasibility.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterLimits {
    /// Largest curvature magnitude [1/m]; `None` = unlimited.
    pub max_curvature: Option<f64>,
    /// Pretension floor lo \[N\].
    pub min_tension: f64,
    /// Tension ceiling \[N\]; `None` = unbounded.
    pub max_tension: Option<f64>,
}

impl FilterLimits {
    /// No limits at all: the paper's filter (35) exactly.
    pub const NONE: FilterLimits = FilterLimits { max_curvature: None, min_tension: 0.0, max_tension: None };
}

/// The filter's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Filtered {
    /// q_clip.
    pub q: Q,
    /// Why it differs from q_des (empty when it does not).
    pub reasons: ClipReason,
}

impl Filtered {
    /// True when q_clip differs from q_des.
    pub fn clipped(&self) -> bool {
        self.reasons.any()
    }
}

/// Relative tolerance of the filter's geometric tests.
const TOL: f64 = 1e-12;

/// The filter of one design, precomputed.
#[derive(Clone, Debug)]
pub struct InputFilter {
    m: usize,
    n: usize,
    kb: f64,
    ka: f64,
    limits: FilterLimits,
    /// lo * sum c_i: the moment the pretension alone puts on the section [N m].
    pre_u: [f64; 2],
    /// n lo: the axial force of the pretension alone [N].
    pre_v: f64,
    /// Planar: some c_i > 0, some c_i < 0, extreme c values.
    has_pos: bool,
    has_neg: bool,
    c_max: f64,
    c_min: f64,
    c_min_pos: f64,
    c_max_neg: f64,
    /// The origin lies in conv{c_i}: eps has no upper bound (an antagonistic set exists, eq. 34).
    eps_unbounded: bool,
    /// Spatial: the producible moment cone.
    cone: Cone,
    /// Spatial: vertices of {lambda : lambda . c_i <= 1} (gauge dual) and of {lambda . c_i >= 1}.
    gauge_vertices: [[f64; 2]; N_MAX * (N_MAX - 1) / 2],
    n_gauge: usize,
    anti_vertices: [[f64; 2]; N_MAX * (N_MAX - 1) / 2],
    n_anti: usize,
    scale: f64,
}

/// The cone of producible bending moments of a spatial design.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Cone {
    /// Every direction is producible.
    Plane,
    /// Directions between two edge rays (a half-plane when they are opposite).
    Wedge { a: [f64; 2], b: [f64; 2] },
}

impl InputFilter {
    /// Precompute the filter of `man` with `limits`.
    pub fn new(man: &Manipulator, limits: FilterLimits) -> InputFilter {
        let n = man.n;
        let lo = limits.min_tension;
        let mut c = [[0.0; 2]; N_MAX];
        let mut pre_u = [0.0; 2];
        let mut scale: f64 = 0.0;
        for i in 0..n {
            c[i] = [-man.positions[i][0], -man.positions[i][1]];
            pre_u[0] += lo * c[i][0];
            pre_u[1] += lo * c[i][1];
            scale = scale.max(c[i][0].hypot(c[i][1]));
        }
        let scale = scale.max(f64::MIN_POSITIVE);
        let ctol = TOL * scale;
        let mut f = InputFilter {
            m: man.m,
            n,
            kb: man.km[0],
            ka: man.km[man.m - 1],
            limits,
            pre_u,
            pre_v: n as f64 * lo,
            has_pos: false,
            has_neg: false,
            c_max: f64::NEG_INFINITY,
            c_min: f64::INFINITY,
            c_min_pos: f64::INFINITY,
            c_max_neg: f64::NEG_INFINITY,
            eps_unbounded: false,
            cone: Cone::Plane,
            gauge_vertices: [[0.0; 2]; N_MAX * (N_MAX - 1) / 2],
            n_gauge: 0,
            anti_vertices: [[0.0; 2]; N_MAX * (N_MAX - 1) / 2],
            n_anti: 0,
            scale,
        };
        if man.m == 2 {
            for ci in c[..n].iter().map(|c| c[0]) {
                f.c_max = f.c_max.max(ci);
                f.c_min = f.c_min.min(ci);
                if ci > ctol {
                    f.has_pos = true;
                    f.c_min_pos = f.c_min_pos.min(ci);
                } else if ci < -ctol {
                    f.has_neg = true;
                    f.c_max_neg = f.c_max_neg.max(ci);
                }
            }
            // Eq. (34): a tendon at the centroid or one on each side lets eps rise freely.
            f.eps_unbounded = f.c_min <= ctol && f.c_max >= -ctol;
        } else {
            f.cone = spatial_cone(&c[..n], ctol);
            f.eps_unbounded = origin_in_hull(&c[..n], ctol);
            for i in 0..n {
                for j in i + 1..n {
                    let det = cross2(c[i], c[j]);
                    if det.abs() <= TOL * scale * scale {
                        continue;
                    }
                    // lambda . c_i = 1, lambda . c_j = 1.
                    let lam = [(c[j][1] - c[i][1]) / det, (c[i][0] - c[j][0]) / det];
                    let dots = || c[..n].iter().map(|ck| dot2(lam, *ck));
                    if dots().all(|d| d <= 1.0 + 1e-9) {
                        f.gauge_vertices[f.n_gauge] = lam;
                        f.n_gauge += 1;
                    }
                    if dots().all(|d| d >= 1.0 - 1e-9) {
                        f.anti_vertices[f.n_anti] = lam;
                        f.n_anti += 1;
                    }
                }
            }
        }
        f
    }

    /// The limits this filter applies.
    pub fn limits(&self) -> FilterLimits {
        self.limits
    }

    /// The range [v_min, v_max] of sum tau' over tau' >= 0 with sum c_i tau'_i = u'
    /// (v_max = inf when unbounded); `None` when u' is not producible.
    fn axial_range(&self, u: [f64; 2]) -> Option<(f64, f64)> {
        let un = hypot(u[0], u[1]);
        let tiny = TOL * self.scale * (1.0 + un / self.scale);
        if self.m == 2 {
            let u = u[0];
            if u.abs() <= tiny {
                let vmax = if self.eps_unbounded { f64::INFINITY } else { 0.0 };
                return Some((0.0, vmax));
            }
            if u > 0.0 {
                if !self.has_pos {
                    return None;
                }
                let vmax = if self.eps_unbounded { f64::INFINITY } else { u / self.c_min_pos };
                Some((u / self.c_max, vmax))
            } else {
                if !self.has_neg {
                    return None;
                }
                let vmax = if self.eps_unbounded { f64::INFINITY } else { u / self.c_max_neg };
                Some((u / self.c_min, vmax))
            }
        } else {
            if un <= tiny {
                let vmax = if self.eps_unbounded { f64::INFINITY } else { 0.0 };
                return Some((0.0, vmax));
            }
            if !self.cone_contains(u) {
                return None;
            }
            // Gauge of u with respect to conv{c_i}: max lambda . u over the dual vertices.
            let vmin = self.gauge_vertices[..self.n_gauge].iter().map(|l| dot2(*l, u)).fold(0.0, f64::max);
            let vmax = if self.eps_unbounded {
                f64::INFINITY
            } else {
                self.anti_vertices[..self.n_anti].iter().map(|l| dot2(*l, u)).fold(f64::INFINITY, f64::min)
            };
            Some((vmin, vmax.max(vmin)))
        }
    }

    /// The axial force range [N] (v = sum of tensions) that tensions >= lo can give with
    /// the absolute bending moment `moment` [N m]; `None` when that moment is not producible.
    pub(super) fn axial_force_range(&self, moment: [f64; 2]) -> Option<(f64, f64)> {
        let u = [moment[0] - self.pre_u[0], moment[1] - self.pre_u[1]];
        self.axial_range(u).map(|(a, b)| (a + self.pre_v, b + self.pre_v))
    }

    /// The producible moment nearest `moment` (planar: it, or the pretension's own).
    pub(super) fn nearest_moment(&self, moment: [f64; 2]) -> [f64; 2] {
        let p = self.project_moment([moment[0] - self.pre_u[0], moment[1] - self.pre_u[1]]);
        [p[0] + self.pre_u[0], p[1] + self.pre_u[1]]
    }

    /// The half-planes that bound the producible moments: normals `nv` (the first `count`)
    /// with `nv . (moment - pre) >= 0`, and `pre`, the pretension's own moment.
    pub(super) fn moment_half_planes(&self) -> ([[f64; 2]; 2], usize, [f64; 2]) {
        let mut nv = [[0.0; 2]; 2];
        let mut count = 0;
        if self.m == 2 {
            if self.has_pos != self.has_neg {
                nv[0] = [if self.has_pos { 1.0 } else { -1.0 }, 0.0];
                count = 1;
            }
        } else if let Cone::Wedge { a, b } = self.cone {
            nv[0] = [-a[1], a[0]];
            count = 1;
            if cross2(a, b).abs() > 1e-12 {
                nv[1] = [b[1], -b[0]];
                count = 2;
            }
        }
        (nv, count, self.pre_u)
    }

    fn cone_contains(&self, u: [f64; 2]) -> bool {
        match self.cone {
            Cone::Plane => true,
            Cone::Wedge { a, b } => {
                let un = hypot(u[0], u[1]);
                let tol = 1e-12 * un;
                let ab = cross2(a, b);
                if ab.abs() <= 1e-12 {
                    // Half-plane to the left of a (b = -a).
                    cross2(a, u) >= -tol
                } else {
                    cross2(a, u) >= -tol && cross2(u, b) >= -tol
                }
            }
        }
    }

    /// Euclidean projection of a moment u' onto the producible cone (planar: the half-line).
    fn project_moment(&self, u: [f64; 2]) -> [f64; 2] {
        if self.m == 2 {
            let x = u[0];
            let ok = (x > 0.0 && self.has_pos) || (x < 0.0 && self.has_neg) || x == 0.0;
            return if ok { u } else { [0.0, 0.0] };
        }
        if self.cone_contains(u) {
            return u;
        }
        let Cone::Wedge { a, b } = self.cone else {
            return u;
        };
        let pa = dot2(u, a).max(0.0);
        let pb = dot2(u, b).max(0.0);
        if pa >= pb { [a[0] * pa, a[1] * pa] } else { [b[0] * pb, b[1] * pb] }
    }

    /// Curvature and strain feasibility only (eqs. 33-35, no tension ceiling).
    fn feasible(&self, kappa: [f64; 2], eps: f64, reasons: &mut ClipReason) -> ([f64; 2], f64) {
        let mut u = [self.kb * kappa[0] - self.pre_u[0], self.kb * kappa[1] - self.pre_u[1]];
        let range = match self.axial_range(u) {
            Some(r) => r,
            None => {
                *reasons |= ClipReason::DIRECTION;
                u = self.project_moment(u);
                self.axial_range(u).unwrap_or((0.0, 0.0))
            }
        };
        let kappa = [(u[0] + self.pre_u[0]) / self.kb, (u[1] + self.pre_u[1]) / self.kb];
        let vmin = (range.0 + self.pre_v) / self.ka;
        let vmax = (range.1 + self.pre_v) / self.ka;
        let eps = if !(eps >= vmin) {
            *reasons |= ClipReason::EPS_RAISED;
            vmin
        } else if eps > vmax {
            *reasons |= ClipReason::EPS_LOWERED;
            vmax
        } else {
            eps
        };
        (kappa, eps)
    }

    fn make_q(&self, kappa: [f64; 2], eps: f64) -> Q {
        if self.m == 2 { Q::planar(kappa[0], eps) } else { Q::spatial(kappa[0], kappa[1], eps) }
    }

    /// eps_min and the largest feasible eps at curvature `kappa` (eq. 33 generalised);
    /// `None` when the curvature is not producible.
    pub fn eps_range(&self, kappa: [f64; 2]) -> Option<(f64, f64)> {
        let u = [self.kb * kappa[0] - self.pre_u[0], self.kb * kappa[1] - self.pre_u[1]];
        self.axial_range(u).map(|(a, b)| ((a + self.pre_v) / self.ka, (b + self.pre_v) / self.ka))
    }

    /// Eq. (36): the constant strain eps_min(kappa_max) that makes every curvature up to
    /// `kappa_max`, in every producible direction, feasible.
    pub fn auto_eps(&self, kappa_max: f64) -> f64 {
        let dirs = if self.m == 2 { 2 } else { 720 };
        (0..dirs)
            .filter_map(|k| {
                let a = std::f64::consts::TAU * k as f64 / dirs as f64;
                let dir = if self.m == 2 { [if k == 0 { 1.0 } else { -1.0 }, 0.0] } else { [a.cos(), a.sin()] };
                self.eps_range([dir[0] * kappa_max, dir[1] * kappa_max]).map(|r| r.0)
            })
            .fold(0.0, f64::max)
    }

    /// Filter q_des (eq. 35). `peak` gives the resolver's largest tension at a feasible q;
    /// it is consulted only when a tension ceiling is set.
    pub fn apply(&self, q_des: &Q, mut peak: impl FnMut(&Q) -> f64) -> Filtered {
        let mut reasons = ClipReason::default();
        let mut kappa = q_des.kappa();
        let eps_des = q_des.eps();
        if let Some(kmax) = self.limits.max_curvature {
            let norm = kappa[0].hypot(kappa[1]);
            if norm > kmax {
                reasons |= ClipReason::MAX_CURVATURE;
                kappa = scale_to(kappa, norm, kmax);
            }
        }
        let (k1, e1) = self.feasible(kappa, eps_des, &mut reasons);
        let q1 = self.make_q(k1, e1);
        let Some(hi) = self.limits.max_tension else {
            return Filtered { q: q1, reasons };
        };
        if peak(&q1) <= hi * (1.0 + 1e-12) {
            return Filtered { q: q1, reasons };
        }
        reasons |= ClipReason::MAX_TENSION;
        // The largest tension is convex in q, so at a fixed curvature the strains within
        // the ceiling form an interval. Keep the curvature and clip the strain into that
        // interval when it is not empty; otherwise shorten the curvature along its direction
        // to the largest s in [0, 1] at which some strain fits (bisection, 48 steps), then
        // clip the strain there. A large strain alone never changes the curvature.
        let fit = |s: f64, peak: &mut dyn FnMut(&Q) -> f64| -> Option<(Q, ClipReason)> {
            let k = [k1[0] * s, k1[1] * s];
            let mut r = ClipReason::default();
            let (k, e0) = self.feasible(k, eps_des, &mut r);
            let e = self.fit_eps(k, e0, hi, peak)?;
            if e < e0 {
                r |= ClipReason::EPS_LOWERED;
            } else if e > e0 {
                r |= ClipReason::EPS_RAISED;
            }
            Some((self.make_q(k, e), r))
        };
        if let Some((q, r)) = fit(1.0, &mut peak) {
            return Filtered { q, reasons: reasons | r };
        }
        if let Some(mut best) = fit(0.0, &mut peak) {
            let (mut lo_s, mut hi_s) = (0.0, 1.0);
            for _ in 0..48 {
                let mid = 0.5 * (lo_s + hi_s);
                match fit(mid, &mut peak) {
                    Some(b) => {
                        lo_s = mid;
                        best = b;
                    }
                    None => hi_s = mid,
                }
            }
            return Filtered { q: best.0, reasons: reasons | best.1 };
        }
        // Even the straight pose exceeds the ceiling at every strain (a floor above the
        // ceiling): the straight pose at its least strain.
        let (k, e) = self.feasible([0.0, 0.0], f64::NEG_INFINITY, &mut ClipReason::default());
        Filtered { q: self.make_q(k, e), reasons: reasons | ClipReason::EPS_LOWERED }
    }

    /// The strain nearest `e0` at curvature `kappa` (producible) whose largest tension is
    /// within `hi` [N], or `None` when no strain is. Bounded: at most 40 golden-section steps
    /// for a fitting strain, then 48 bisection steps for the interval's end.
    fn fit_eps(&self, kappa: [f64; 2], e0: f64, hi: f64, peak: &mut dyn FnMut(&Q) -> f64) -> Option<f64> {
        let within = |x: f64| x <= hi * (1.0 + 1e-12);
        let (emin, emax) = self.eps_range(kappa)?;
        // The tensions sum to Ka eps (D's last row is all ones): none above hi needs
        // eps <= n hi / Ka, which bounds the search even where eps is unbounded.
        let emax = emax.min(self.n as f64 * hi / self.ka * (1.0 + 1e-9));
        if !(emax >= emin) {
            return None;
        }
        let e0 = e0.clamp(emin, emax);
        let mut f = |e: f64| peak(&self.make_q(kappa, e));
        if within(f(e0)) {
            return Some(e0);
        }
        let p = golden_fit(emin, emax, hi, &mut f)?;
        // f is convex: within the ceiling between p and the interval's end, above it past that.
        let (mut good, mut bad) = (p, e0);
        for _ in 0..48 {
            let mid = 0.5 * (good + bad);
            if within(f(mid)) { good = mid } else { bad = mid }
        }
        Some(good)
    }
}

/// A point of [a, b] where the convex function f is within `hi`, by golden-section search
/// for its minimum (at most 40 steps); `None` once the secants of convexity prove the
/// minimum above `hi`, or when no such point is found.
fn golden_fit(a: f64, b: f64, hi: f64, f: &mut impl FnMut(f64) -> f64) -> Option<f64> {
    const R: f64 = 0.618_033_988_749_894_8;
    let within = |x: f64| x <= hi * (1.0 + 1e-12);
    // The line through (x0, f0) and (x1, f1) at x: outside [x0, x1] it lies below a convex f.
    let line = |x0: f64, f0: f64, x1: f64, f1: f64, x: f64| f0 + (f1 - f0) / (x1 - x0) * (x - x0);
    let (mut a, mut b) = (a, b);
    let (mut fa, mut fb) = (f(a), f(b));
    if within(fa) {
        return Some(a);
    }
    if within(fb) {
        return Some(b);
    }
    let (mut c, mut d) = (b - R * (b - a), a + R * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..40 {
        if within(fc) {
            return Some(c);
        }
        if within(fd) {
            return Some(d);
        }
        // The minimum lies in [a, d] when fc <= fd, else in [c, b]; below it, f is above
        // the secants extended past their points (NaN from infinite samples proves nothing).
        let bound = if fc <= fd {
            line(c, fc, d, fd, a).min(line(a, fa, c, fc, d).min(fc))
        } else {
            line(d, fd, c, fc, b).min(line(d, fd, b, fb, c).min(fd))
        };
        if bound > hi * (1.0 + 1e-9) {
            return None;
        }
        if fc <= fd {
            (b, fb) = (d, fd);
            (d, fd) = (c, fc);
            c = b - R * (b - a);
            fc = f(c);
        } else {
            (a, fa) = (c, fc);
            (c, fc) = (d, fd);
            d = a + R * (b - a);
            fd = f(d);
        }
    }
    None
}

/// `kappa` of magnitude `norm` scaled to magnitude `kmax`. kappa kmax / norm overflows to
/// inf for |kappa| near f64::MAX / kmax (1e307 at kmax = 100), and the norm itself for
/// components near f64::MAX: then scale the direction, never the product.
pub(super) fn scale_to(kappa: [f64; 2], norm: f64, kmax: f64) -> [f64; 2] {
    let k = [kappa[0] * kmax / norm, kappa[1] * kmax / norm];
    if k[0].is_finite() && k[1].is_finite() {
        return k;
    }
    let big = kappa[0].abs().max(kappa[1].abs());
    let dir = [kappa[0] / big, kappa[1] / big];
    let s = kmax / dir[0].hypot(dir[1]);
    [dir[0] * s, dir[1] * s]
}

/// The cone generated by the nonzero c_i (2-D): the whole plane, or a wedge.
fn spatial_cone(c: &[[f64; 2]], tol: f64) -> Cone {
    let mut angles = [0.0f64; N_MAX];
    let mut k = 0;
    for ci in c {
        if ci[0].hypot(ci[1]) > tol {
            angles[k] = ci[1].atan2(ci[0]);
            k += 1;
        }
    }
    let a = &mut angles[..k];
    a.sort_by(f64::total_cmp);
    if k == 0 {
        return Cone::Plane;
    }
    // The largest angular gap between consecutive generators.
    let mut gap = a[0] + std::f64::consts::TAU - a[k - 1];
    let mut start = a[k - 1];
    let mut end = a[0];
    for w in 0..k.saturating_sub(1) {
        let g = a[w + 1] - a[w];
        if g > gap {
            gap = g;
            start = a[w];
            end = a[w + 1];
        }
    }
    if gap < std::f64::consts::PI - 1e-12 {
        Cone::Plane
    } else {
        // Producible directions run from `end` counter-clockwise to `start`.
        Cone::Wedge { a: [end.cos(), end.sin()], b: [start.cos(), start.sin()] }
    }
}

/// Whether the origin lies in the convex hull of the points (2-D).
fn origin_in_hull(c: &[[f64; 2]], tol: f64) -> bool {
    if c.iter().any(|p| p[0].hypot(p[1]) <= tol) {
        return true;
    }
    // The origin is outside the hull iff all points lie strictly within an open half-plane,
    // i.e. the angular gap between generators exceeds pi.
    !matches!(spatial_cone(c, tol), Cone::Wedge { a, b } if cross2(a, b).abs() > 1e-12 && cross2(a, b) > 0.0)
}

/// This module filters one section (2-D moment geometry); several sections are
/// [`super::coupled`]'s, which asks it section by section.
const _: () = assert!(M_MAX >= 3);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::Resolver;

    /// The Fig. 11 design (tendons at +1, 0, -1 mm, Kb 1e-4 N m^2, Ka 100 N) with its
    /// 100 1/m curvature limit and 50 N ceiling, under minimax.
    fn fig11() -> (Manipulator, InputFilter, Resolver) {
        let cfg = Config::default_config();
        let man = Manipulator::from_config(&cfg);
        let limits = FilterLimits { max_curvature: Some(100.0), min_tension: 0.0, max_tension: Some(50.0) };
        let f = InputFilter::new(&man, limits);
        let r = Resolver::new(crate::config::ResolverKind::Minimax, &man, 0.0).unwrap();
        (man, f, r)
    }

    #[test]
    fn a_huge_finite_curvature_clips_to_max_curvature_without_overflow() {
        let (man, f, mut r) = fig11();
        // kappa 100 / kappa used to be inf for |kappa| > f64::MAX / 100 (1e307): inf in the
        // resolver, then the drives' quick stop.
        for k in [1e307, -1e307, f64::MAX, 1e306] {
            let out = f.apply(&Q::planar(k, 0.1), |q| r.peak(&man, q, 0.0));
            assert_eq!(out.q.v[0], 100f64.copysign(k), "{k:e}: {:?}", out.q);
            assert!(out.reasons.contains(ClipReason::MAX_CURVATURE));
        }
        // Spatial components near f64::MAX, whose norm overflows: the direction is kept.
        let k = scale_to([f64::MAX, -f64::MAX], f64::INFINITY, 100.0);
        let r2 = std::f64::consts::FRAC_1_SQRT_2 * 100.0;
        assert!((k[0] - r2).abs() < 1e-12 && (k[1] + r2).abs() < 1e-12, "{k:?}");
    }

    #[test]
    fn a_strain_past_the_ceiling_lowers_the_strain_not_the_curvature() {
        let (man, f, mut r) = fig11();
        // At kappa 50 the moment Kb kappa = 5e-3 N m needs M = 5 N on the 1 mm tendon;
        // minimax's largest tension is (F + M) / 3 with F = Ka eps, at most 50 N: eps 1.45.
        for eps in [1.6, 4.3e14, 1e300] {
            let out = f.apply(&Q::planar(50.0, eps), |q| r.peak(&man, q, 0.0));
            assert_eq!(out.q.v[0], 50.0, "eps {eps:e}: {:?}", out.q);
            assert!((out.q.eps() - 1.45).abs() < 1e-9, "eps {eps:e}: {:?}", out.q);
            assert!(out.reasons.contains(ClipReason::MAX_TENSION) && out.reasons.contains(ClipReason::EPS_LOWERED));
        }
        // Inside the ceiling nothing changes.
        let out = f.apply(&Q::planar(50.0, 1.4), |q| r.peak(&man, q, 0.0));
        assert_eq!((out.q, out.reasons), (Q::planar(50.0, 1.4), ClipReason::default()));
    }
}
