//! Pure mechanics of one manipulator section (paper sections III-IV).
//!
//! Everything here takes and returns plain, fixed-size data: no clock, no I/O, no
//! allocation on the per-command path. The pipeline of one command is
//! [`filter`] (eq. 35) -> a resolver of [`resolve`] (D-dagger, eqs. 27, 37) ->
//! [`Manipulator::displacements`] (eqs. 28-29) -> [`Manipulator::counts`];
//! [`forward`] inverts it honestly, with slack tendons.

pub mod filter;
pub mod forward;
pub mod lp;
pub mod manipulator;
pub mod measured;
pub mod minimax;
pub mod pipeline;
pub mod rank;
pub mod resolve;

pub use filter::{ClipReason, FilterLimits, Filtered};
pub use forward::Forward;
pub use manipulator::Manipulator;
pub use measured::Measured;
pub use pipeline::{Model, Solution};
pub use resolve::{ResolveError, Resolved, Resolver};

/// Largest configuration dimension m (planar 2, spatial 3).
pub const M_MAX: usize = 3;
/// Largest tendon count n.
pub const N_MAX: usize = crate::config::MAX_TENDONS;

/// A fixed-capacity vector of per-tendon values (tensions [N], displacements [m], ...).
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

/// Beam configuration q (eq. 25): planar [kappa, eps], spatial [kappa_x, kappa_y, eps].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Q {
    /// Dimension m (2 planar, 3 spatial).
    pub m: usize,
    /// The components; only the first `m` are used.
    pub v: [f64; M_MAX],
}

impl Q {
    /// Planar q = [kappa [1/m], eps [-]].
    pub fn planar(kappa: f64, eps: f64) -> Q {
        Q { m: 2, v: [kappa, eps, 0.0] }
    }

    /// Spatial q = [kappa_x, kappa_y [1/m], eps [-]].
    pub fn spatial(kx: f64, ky: f64, eps: f64) -> Q {
        Q { m: 3, v: [kx, ky, eps] }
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
