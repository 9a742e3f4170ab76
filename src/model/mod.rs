//! Pure mechanics of a tendon-driven manipulator (paper sections III-V): one section, or
//! several coupled ones ([`coupled`]).
//!
//! Everything here takes and returns plain, fixed-size data: no clock, no I/O, no
//! allocation on the per-command path. The pipeline of one command is
//! [`filter`] (eq. 35) -> a resolver of [`resolve`] (D-dagger, eqs. 27, 37) ->
//! [`Manipulator::displacements`] (eqs. 28-29) -> [`Manipulator::counts`];
//! [`forward`] inverts it honestly, with slack tendons. [`tip`](mod@tip) is the task space: the tip
//! of the chained arcs, its Jacobian, and the inverse kinematics over feasible q. The small
//! dense algebra they share (vectors, rotations, the leading blocks of fixed-size matrices)
//! is one module, `dense`.

pub mod coupled;
pub(crate) mod dense;
pub mod filter;
pub mod forward;
pub mod lp;
pub mod manipulator;
pub mod measured;
pub mod minimax;
pub mod pipeline;
pub mod rank;
pub mod resolve;
pub mod tip;

pub use filter::{ClipReason, FilterLimits, Filtered};
pub use forward::Forward;
pub use manipulator::Manipulator;
pub use measured::{Measured, SensorSample};
pub use pipeline::{Model, Solution};
pub use resolve::{ResolveError, Resolved, Resolver};
pub use tip::{
    IkBudget, IkOptions, IkResult, IkSolve, backbone, ik, ik_metric, ik_with, section_frames, tip, tip_frame,
    tip_jacobian, workspace,
};

/// Largest number of sections k.
pub const S_MAX: usize = crate::config::MAX_SECTIONS;
/// Largest configuration dimension m (k sections of planar 2 or spatial 3 rows).
pub const M_MAX: usize = 3 * S_MAX;
/// Largest tendon count n.
pub const N_MAX: usize = crate::config::MAX_TENDONS;

/// A fixed-capacity vector of per-tendon values (tensions \[N\], displacements \[m\], ...).
#[derive(Clone, Copy, PartialEq)]
pub struct TendonVec {
    len: usize,
    data: [f64; N_MAX],
}

impl TendonVec {
    /// `n` zeros.
    pub fn zeros(n: usize) -> Self {
        assert!(n <= N_MAX, "at most {N_MAX} tendons");
        TendonVec { len: n, data: [0.0; N_MAX] }
    }

    /// Copy of a slice of at most `N_MAX` values.
    pub fn from_slice(v: &[f64]) -> Self {
        let mut t = Self::zeros(v.len());
        t.data[..v.len()].copy_from_slice(v);
        t
    }

    /// Make this `n` copies of `x` in place (a fresh [`TendonVec`] is a copy of all
    /// `N_MAX` slots); the slots past `n` stay zero.
    pub fn reset(&mut self, n: usize, x: f64) {
        assert!(n <= N_MAX, "at most {N_MAX} tendons");
        if n < self.len {
            self.data[n..self.len].fill(0.0);
        }
        self.len = n;
        self.data[..n].fill(x);
    }

    /// `n` copies of `x`.
    pub fn filled(n: usize, x: f64) -> Self {
        let mut t = Self::zeros(n);
        t.data[..n].fill(x);
        t
    }

    /// Largest element (-inf when empty).
    pub fn max(&self) -> f64 {
        self.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Smallest element (+inf when empty).
    pub fn min(&self) -> f64 {
        self.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

impl std::ops::Deref for TendonVec {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.data[..self.len]
    }
}

impl std::ops::DerefMut for TendonVec {
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.data[..self.len]
    }
}

impl std::fmt::Debug for TendonVec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

/// Beam configuration q (eq. 25): planar [kappa, eps], spatial [kappa_x, kappa_y, eps];
/// with several sections, the sections' configurations stacked base first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Q {
    /// Dimension m (2 planar, 3 spatial; k times that with k sections).
    pub m: usize,
    /// Number of sections k (m / k rows each).
    pub k: usize,
    /// The components; only the first `m` are used.
    pub v: [f64; M_MAX],
}

impl Q {
    /// Planar q = [kappa [1/m], eps [-]].
    pub fn planar(kappa: f64, eps: f64) -> Q {
        Q::from_slice(&[kappa, eps])
    }

    /// Spatial q = [kappa_x, kappa_y [1/m], eps [-]].
    pub fn spatial(kx: f64, ky: f64, eps: f64) -> Q {
        Q::from_slice(&[kx, ky, eps])
    }

    /// q of dimension m, all zero.
    pub fn zeros(m: usize) -> Q {
        assert!(m <= M_MAX, "at most {M_MAX} components");
        Q { m, k: 1, v: [0.0; M_MAX] }
    }

    /// q of `k` sections of `sec_m` components each, all zero.
    pub fn zeros_sections(k: usize, sec_m: usize) -> Q {
        Q { k, ..Q::zeros(k * sec_m) }
    }

    /// Rows per section (2 planar, 3 spatial).
    pub fn sec_m(&self) -> usize {
        self.m / self.k.max(1)
    }

    /// q with the components `v` (at most [`M_MAX`]).
    pub fn from_slice(v: &[f64]) -> Q {
        let mut q = Q::zeros(v.len());
        q.v[..v.len()].copy_from_slice(v);
        q
    }

    /// Section `j`'s (0-based) configuration, of `sec_m` components.
    pub fn section(&self, j: usize, sec_m: usize) -> Q {
        Q::from_slice(&self.v[j * sec_m..(j + 1) * sec_m])
    }

    /// Set section `j`'s configuration.
    pub fn set_section(&mut self, j: usize, s: &Q) {
        self.v[j * s.m..(j + 1) * s.m].copy_from_slice(s.as_slice());
    }

    /// Axial strain eps [-], compression positive.
    pub fn eps(&self) -> f64 {
        self.v[self.m - 1]
    }

    /// Curvature vector [1/m] (planar: [kappa, 0]).
    pub fn kappa(&self) -> [f64; 2] {
        if self.m == 2 { [self.v[0], 0.0] } else { [self.v[0], self.v[1]] }
    }

    /// Curvature magnitude [1/m].
    pub fn kappa_norm(&self) -> f64 {
        let k = self.kappa();
        k[0].hypot(k[1])
    }

    /// The components as a slice of length m.
    pub fn as_slice(&self) -> &[f64] {
        &self.v[..self.m]
    }
}

#[cfg(test)]
mod tests {
    use super::TendonVec;

    /// A reset vector equals a fresh one of the same values, growing or shrinking (the
    /// slots past its length are zeroed, so equality sees only its values).
    #[test]
    fn reset_equals_a_fresh_vector() {
        let mut t = TendonVec::filled(5, 7.0);
        t.reset(3, 2.0);
        assert_eq!(t, TendonVec::filled(3, 2.0));
        t.reset(6, -1.0);
        assert_eq!(t, TendonVec::filled(6, -1.0));
        t.reset(0, 1.0);
        assert_eq!(t, TendonVec::zeros(0));
    }
}
