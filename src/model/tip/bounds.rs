//! The bounds the inverse kinematics respects: the outward normals of the
//! active bounds and their ids ([`Normals`], [`Ids`]), a section's strain range as the
//! filter bounds it, and which bounds are active at a point ([`Ctx::active_at`]).

use super::context::{Ctx, EPS_BOX};
use crate::model::coupled::Coupled;
use crate::model::dense::{dot, hypot, norm};
use crate::model::filter::InputFilter;
use crate::model::{M_MAX, Manipulator, Q, S_MAX};

/// Most constraint normals one step respects: a curvature and a strain bound per section,
/// the tension ceiling, and another piece of one past a kink ([`OTHER_PIECE`]; more where there
/// are fewer sections).
pub(super) const NC_MAX: usize = 2 * S_MAX + 2;

/// Outward normals of bounds, in the weighted coordinates (unit length, zero outside the
/// free rows), each with the bound it belongs to.
#[derive(Clone, Copy)]
pub(super) struct Normals {
    /// How many.
    pub(super) n: usize,
    /// The normals (the first `n`).
    pub(super) v: [[f64; M_MAX]; NC_MAX],
    /// Their bounds' ids.
    pub(super) id: [usize; NC_MAX],
}

/// The bound ids of [`Normals`]: the ceiling, then each section's curvature, then its strain.
pub(super) const CEILING: usize = 0;

/// A bound's id plus this: its normal at a trial point beyond a kink (the tension ceiling
/// and the strain ranges are piecewise linear in q: past a kink another piece holds).
pub(super) const OTHER_PIECE: usize = 64;

/// A set of bound ids (as in [`Normals`]).
#[derive(Clone, Copy, PartialEq)]
pub(super) struct Ids {
    /// How many.
    pub(super) n: usize,
    /// The ids (the first `n`).
    pub(super) id: [usize; NC_MAX],
}

impl Ids {
    pub(super) const NONE: Ids = Ids { n: 0, id: [0; NC_MAX] };

    pub(super) fn has(&self, id: usize) -> bool {
        self.id[..self.n].contains(&id)
    }

    /// Add `id` (once; nothing when full).
    pub(super) fn add(&mut self, id: usize) {
        if !self.has(id) && self.n < NC_MAX {
            self.id[self.n] = id;
            self.n += 1;
        }
    }

    /// The ids of `self` that are also in `o`.
    pub(super) fn and(&self, o: &Ids) -> Ids {
        let mut out = Ids::NONE;
        for &id in &self.id[..self.n] {
            if o.has(id) {
                out.add(id);
            }
        }
        out
    }

    /// The ids of `self` and of `o`.
    pub(super) fn or(&self, o: &Ids) -> Ids {
        let mut out = *self;
        for &id in &o.id[..o.n] {
            out.add(id);
        }
        out
    }

    /// The same set as `o`.
    pub(super) fn same(&self, o: &Ids) -> bool {
        self.n == o.n && o.id[..o.n].iter().all(|&id| self.has(id))
    }
}

impl Normals {
    pub(super) const NONE: Normals = Normals { n: 0, v: [[0.0; M_MAX]; NC_MAX], id: [0; NC_MAX] };

    /// Add the direction `v` of bound `id` (normalised), replacing an older one of the same
    /// bound; nothing when `v` is zero.
    pub(super) fn put(&mut self, id: usize, v: &[f64; M_MAX], m: usize) {
        let len = norm(v, m);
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
    pub(super) fn merge(&mut self, o: &Normals, m: usize) {
        for i in 0..o.n {
            self.put(o.id[i], &o.v[i], m);
        }
    }

    /// Add, for each bound of `met` (normals at another point) also in `self` with a
    /// normal of another direction, that normal as [`OTHER_PIECE`] + its id.
    pub(super) fn add_other_pieces(&mut self, met: &Normals, m: usize) {
        for i in 0..met.n {
            if let Some(a) = self.id[..self.n].iter().position(|&x| x == met.id[i]) {
                if dot(&self.v[a], &met.v[i], m) < 0.999 {
                    self.put(OTHER_PIECE + met.id[i], &met.v[i], m);
                }
            }
        }
    }

    /// `self` with [`Normals::add_other_pieces`] of `met`, when that adds one.
    pub(super) fn with_other_pieces(&self, met: &Normals, m: usize) -> Option<Normals> {
        let mut more = *self;
        more.add_other_pieces(met, m);
        self.lacks_any_of(&more).then_some(more)
    }

    /// `o` holds a bound that `self` does not.
    pub(super) fn lacks_any_of(&self, o: &Normals) -> bool {
        (0..o.n).any(|i| !self.id[..self.n].contains(&o.id[i]))
    }

    /// The ids of the bounds.
    pub(super) fn ids(&self) -> Ids {
        Ids { n: self.n, id: self.id }
    }
}

/// Section j's strain range [-] at q as the filter bounds it: the axial force its own
/// tendons can hold at its own moment M_j = Kb_j kappa_j - Kb_(j+1) kappa_(j+1), plus the
/// next section's Ka_(j+1) eps_(j+1), over Ka_j ([`crate::model::coupled`]'s step 3; one
/// section: eq. 33 generalised), within [`EPS_BOX`].
pub(super) fn strain_range(
    man: &Manipulator,
    filter: &InputFilter,
    coupled: Option<&Coupled>,
    q: &Q,
    j: usize,
) -> (f64, f64) {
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

/// How near its limit a bound counts as active ([`Ctx::active_at`]): within 1e-9
/// (relative), or `loose` for the bounds of `keep`, which count only within `reach`
/// (weighted) of q by their linearisation.
struct Nearness<'a> {
    keep: &'a Ids,
    loose: f64,
    reach: f64,
}

impl Nearness<'_> {
    /// The band of bound `id` (relative).
    fn band(&self, id: usize) -> f64 {
        if self.keep.has(id) { self.loose } else { 1e-9 }
    }

    /// Bound `id` at g(q) = `g` with the gradient `grad` counts: by its linearisation
    /// within `reach` of q, when it is in `keep`.
    fn within(&self, id: usize, g: f64, grad: &[f64; M_MAX], m: usize) -> bool {
        !self.reach.is_finite() || !self.keep.has(id) || -g <= self.reach * norm(grad, m)
    }
}

impl Ctx {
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
    pub(super) fn active_at(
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
        let m = self.m();
        let near = Nearness { keep, loose, reach };
        let mut out = Normals::NONE;
        for j in 0..self.chain.k {
            if !skip.has(1 + j) {
                if let Some(v) = self.curvature_normal(q, j, &near) {
                    out.put(1 + j, &v, m);
                }
            }
            if free_eps && !skip.has(1 + S_MAX + j) {
                if let Some(grad) = self.strain_normal(q, j, &near, &strains) {
                    out.put(1 + S_MAX + j, &grad, m);
                }
            }
        }
        if let Some(hi) = hi.filter(|_| !skip.has(CEILING)) {
            if let Some(grad) = self.ceiling_normal(q, free_eps, hi, &near, &mut ceiling) {
                out.put(CEILING, &grad, m);
            }
        }
        out
    }

    /// Section j's curvature bound (id 1 + j) at q, when active: its radial normal.
    fn curvature_normal(&self, q: &Q, j: usize, near: &Nearness) -> Option<[f64; M_MAX]> {
        let (sm, m) = (self.chain.sm, self.m());
        let o = j * sm;
        let ky = if sm == 3 { q.v[o + 1] } else { 0.0 };
        let n = hypot(q.v[o], ky);
        if !(n > 0.0 && n >= self.kmax[j] * (1.0 - near.band(1 + j))) {
            return None;
        }
        let mut v = [0.0; M_MAX];
        v[o] = q.v[o] / n / self.w[o];
        if sm == 3 {
            v[o + 1] = ky / n / self.w[o + 1];
        }
        near.within(1 + j, n - self.kmax[j], &v, m).then_some(v)
    }

    /// Section j's strain bound (id 1 + [`S_MAX`] + j) at q, when its strain is at the least
    /// or the largest of its range `strains(q, j)`: the gradient of that end less the
    /// strain, by forward differences over the rows the range reads.
    fn strain_normal(
        &self,
        q: &Q,
        j: usize,
        near: &Nearness,
        strains: &impl Fn(&Q, usize) -> (f64, f64),
    ) -> Option<[f64; M_MAX]> {
        let (sm, m) = (self.chain.sm, self.m());
        let e = j * sm + sm - 1;
        let (lo, up) = strains(q, j);
        let b = near.band(1 + S_MAX + j);
        let at_lo = q.v[e] <= lo + b * (1e-3 + lo.abs());
        let at_up = up.is_finite() && q.v[e] >= up - b * (1e-3 + up.abs());
        // Within the band of both (a loose band, or a range of a point): the nearer.
        let at_lo = at_lo && !(at_up && up - q.v[e] < q.v[e] - lo);
        if !(at_lo || at_up) {
            return None;
        }
        let mut g = |x: &Q| {
            let (lo, up) = strains(x, j);
            if at_lo { lo - x.v[e] } else { x.v[e] - up }
        };
        let base = if at_lo { lo - q.v[e] } else { q.v[e] - up };
        // The range reads section j's curvature and section j + 1's row alone: every other
        // row of the gradient is zero.
        let grad = self.gradient(q, true, j * sm..((j + 2) * sm).min(m), &mut g, base)?;
        near.within(1 + S_MAX + j, base, &grad, m).then_some(grad)
    }

    /// The tension ceiling `hi` (id [`CEILING`]) at q, when the largest tension is at it:
    /// the gradient of the largest tension, the resolver's closed form where it has one,
    /// else by forward differences.
    fn ceiling_normal(
        &self,
        q: &Q,
        free_eps: bool,
        hi: f64,
        near: &Nearness,
        ceiling: &mut impl FnMut(&Q, bool) -> (f64, Option<[f64; M_MAX]>),
    ) -> Option<[f64; M_MAX]> {
        let m = self.m();
        let free = |r: usize| free_eps || !self.is_eps(r);
        let top = ceiling(q, false).0;
        if !(top >= hi * (1.0 - near.band(CEILING))) {
            return None;
        }
        let grad = match ceiling(q, true) {
            (_, Some(g)) => {
                let mut grad = [0.0; M_MAX];
                for r in (0..m).filter(|&r| free(r)) {
                    grad[r] = g[r] / self.w[r];
                }
                grad
            }
            (_, None) => self.gradient(q, free_eps, 0..m, &mut |x: &Q| ceiling(x, false).0, top)?,
        };
        near.within(CEILING, top - hi, &grad, m).then_some(grad)
    }

    /// The gradient of g at q over the free rows of `rows` (the others zero: g does not
    /// read them), in the weighted coordinates, by forward differences from its value
    /// `base` there; `None` when not finite.
    fn gradient(
        &self,
        q: &Q,
        free_eps: bool,
        rows: std::ops::Range<usize>,
        g: &mut dyn FnMut(&Q) -> f64,
        base: f64,
    ) -> Option<[f64; M_MAX]> {
        let m = self.m();
        let free = |r: usize| free_eps || !self.is_eps(r);
        let mut grad = [0.0; M_MAX];
        for r in rows.filter(|&r| free(r)) {
            let h = 1e-7 * (1.0 + q.v[r].abs());
            let mut qh = *q;
            qh.v[r] += h;
            grad[r] = (g(&qh) - base) / h / self.w[r];
        }
        grad[..m].iter().all(|v| v.is_finite()).then_some(grad)
    }
}
