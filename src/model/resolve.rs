//! Tension resolvers, the D-dagger of eq. (30): each returns tau with D tau = Km q.
//!
//! `min-norm` is the paper's first simulation (Section IV-B) and may go negative;
//! `minimax` is eq. (37) solved exactly (see [`super::minimax`]); `minimax-lp` is the
//! same problem as the LP (38)-(39) in clarabel; `unique` inverts a square D.

use super::dense::{dot, invert_small, mul_nv};
use super::minimax::{M3, MinimaxError, MinimaxTable};
use super::{M_MAX, Manipulator, Q, TendonVec};
use crate::config::ResolverKind;

/// Why a command has no solution: the resolver has no tensions, or the result cannot be
/// represented (`Copy`: it crosses the hot path).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ResolveError {
    /// A value on the way (filtered q, tensions, displacements) is not finite.
    #[error("the command overflows the model (a non-finite value)")]
    NotFinite,
    /// Tendon `.0`'s (from 0) motor target does not fit the drive's 32-bit range.
    #[error("the motor target of tendon {0} does not fit the drive's 32-bit range")]
    TargetOverflow(u8),
    /// No tau >= min_tension holds this q (the input filter prevents it).
    #[error("no tensions >= min_tension hold this configuration")]
    Infeasible,
    /// An iterative stage did not converge.
    #[error("the resolver did not converge")]
    NotConverged,
    /// The clarabel LP failed.
    #[error("minimax LP failed: {0}")]
    Lp(&'static str),
    /// A tendon-space command would pull tendon `.0` (from 0) past `controller.max_tension`
    /// by the model's forward kinematics.
    #[error("the displacements would pull tendon {0} above controller.max_tension")]
    OverTension(u8),
    /// The resolver does not fit the design (e.g. `unique` with n != m).
    #[error("resolver does not fit this design: {0}")]
    Design(&'static str),
}

impl From<MinimaxError> for ResolveError {
    fn from(e: MinimaxError) -> Self {
        match e {
            MinimaxError::Infeasible => ResolveError::Infeasible,
            MinimaxError::NotConverged => ResolveError::NotConverged,
        }
    }
}

impl From<super::lp::LpError> for ResolveError {
    fn from(e: super::lp::LpError) -> Self {
        match e {
            super::lp::LpError::Infeasible => ResolveError::Infeasible,
            super::lp::LpError::Solver(s) => ResolveError::Lp(s),
        }
    }
}

/// Tensions chosen by a resolver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolved {
    /// tau \[N\].
    pub tensions: TendonVec,
    /// max_i tau_i \[N\] (for minimax: the optimum z*).
    pub max_tension: f64,
}

/// A resolver with everything it precomputes for one design.
pub enum Resolver {
    /// tau = D^T (D D^T)^-1 Km q.
    MinNorm,
    /// Exact minimax, least-norm tie-break.
    Minimax(Box<MinimaxTable>),
    /// Exact minimax of several coupled sections, least-norm tie-break.
    CoupledMinimax(Box<super::coupled::Coupled>),
    /// The LP (38)-(39) in clarabel, built once, updated in place.
    MinimaxLp(Box<super::lp::MinimaxLp>),
    /// tau = D^-1 Km q, D square: D^-1, computed once.
    Unique(Box<[[f64; M_MAX]; M_MAX]>),
}

impl Resolver {
    /// Build resolver `kind` for `man` with pretension floor `lo` \[N\].
    pub fn new(kind: ResolverKind, man: &Manipulator, lo: f64) -> Result<Resolver, ResolveError> {
        Ok(match kind {
            ResolverKind::MinNorm => Resolver::MinNorm,
            ResolverKind::Minimax if man.k > 1 => {
                let limits = super::FilterLimits { max_curvature: None, min_tension: lo, max_tension: None };
                Resolver::CoupledMinimax(Box::new(super::coupled::Coupled::new(man, limits, &[])))
            }
            ResolverKind::Minimax => Resolver::Minimax(Box::new(MinimaxTable::new(man))),
            ResolverKind::MinimaxLp => {
                Resolver::MinimaxLp(Box::new(super::lp::MinimaxLp::new(&man.d[..man.n], man.m, lo)?))
            }
            ResolverKind::Unique => {
                if man.n != man.m {
                    return Err(ResolveError::Design(
                        "unique needs exactly as many tendons as rows of D: 2 per planar section, 3 per spatial one",
                    ));
                }
                let mut dm = [[0.0; M_MAX]; M_MAX];
                for (j, col) in man.d[..man.n].iter().enumerate() {
                    for r in 0..man.m {
                        dm[r][j] = col[r];
                    }
                }
                // Its inverse, once (solving per command did the same arithmetic every time).
                Resolver::Unique(Box::new(invert_small(&dm, man.m)))
            }
        })
    }

    /// Which resolver this is.
    pub fn kind(&self) -> ResolverKind {
        match self {
            Resolver::MinNorm => ResolverKind::MinNorm,
            Resolver::Minimax(_) | Resolver::CoupledMinimax(_) => ResolverKind::Minimax,
            Resolver::MinimaxLp(_) => ResolverKind::MinimaxLp,
            Resolver::Unique(_) => ResolverKind::Unique,
        }
    }

    /// Tensions for q with floor `lo` \[N\] (ignored by `min-norm` and `unique`, which cannot honour it).
    pub fn resolve(&mut self, man: &Manipulator, q: &Q, lo: f64) -> Result<Resolved, ResolveError> {
        let mut tau = TendonVec::zeros(man.n);
        let z = self.resolve_into(man, q, lo, &mut tau)?;
        Ok(Resolved { tensions: tau, max_tension: z })
    }

    /// [`Self::resolve`] into `tau` (n values, written in place: a [`Resolved`] is a copy of
    /// every slot of the largest design); returns the largest tension \[N\]. On an error
    /// `tau` holds no tensions of q.
    pub fn resolve_into(
        &mut self,
        man: &Manipulator,
        q: &Q,
        lo: f64,
        tau: &mut TendonVec,
    ) -> Result<f64, ResolveError> {
        // The minimax resolvers set every tension themselves (one section from its own
        // rows of Km q); the others fill n zeros from Km q.
        Ok(match self {
            Resolver::Minimax(table) => table.solve(&own_rows(man, q), lo, tau)?,
            Resolver::CoupledMinimax(c) => c.solve(man, q, lo, tau)?,
            Resolver::MinNorm => {
                let nu = mul_nv(&man.ddt_inv, &man.km_q(q), man.m);
                tau.reset(man.n, 0.0);
                for (t, col) in tau.iter_mut().zip(&man.d[..man.n]) {
                    *t = dot(col, &nu, man.m);
                }
                tau.max()
            }
            Resolver::MinimaxLp(lp) => {
                tau.reset(man.n, 0.0);
                lp.solve(&man.km_q(q)[..man.m], tau)?
            }
            Resolver::Unique(dm) => {
                let x = mul_nv(dm, &man.km_q(q), man.m);
                tau.reset(man.n, 0.0);
                tau.copy_from_slice(&x[..man.n]);
                tau.max()
            }
        })
    }

    /// [`Self::peak`] and its gradient with respect to q, for the exact minimax resolvers
    /// (one section or several); `None` for the others, and where q has no tensions.
    pub fn peak_gradient(&self, man: &Manipulator, q: &Q, lo: f64) -> Option<(f64, [f64; M_MAX])> {
        match self {
            Resolver::Minimax(table) => {
                let (z, lambda) = table.optimum_gradient_within(&own_rows(man, q), lo, 0.0).ok()?;
                let mut grad = [0.0; M_MAX];
                for r in 0..man.m {
                    grad[r] = lambda[r] * man.km[r];
                }
                Some((z, grad))
            }
            Resolver::CoupledMinimax(c) => c.optimum_gradient(man, q, lo).ok(),
            _ => None,
        }
    }

    /// The largest tension this resolver would give q (for the filter's ceiling) \[N\];
    /// +inf when it has none.
    pub fn peak(&mut self, man: &Manipulator, q: &Q, lo: f64) -> f64 {
        match self {
            Resolver::Minimax(table) => {
                return table.optimum(&own_rows(man, q), lo).unwrap_or(f64::INFINITY);
            }
            Resolver::CoupledMinimax(c) => return c.optimum(man, q, lo).unwrap_or(f64::INFINITY),
            _ => {}
        }
        self.resolve(man, q, lo).map(|r| r.max_tension).unwrap_or(f64::INFINITY)
    }
}

/// w = Km q of a one-section design: its own rows alone (m <= 3), not the largest design's.
fn own_rows(man: &Manipulator, q: &Q) -> [f64; M3] {
    std::array::from_fn(|r| if r < man.m { man.km[r] * q.v[r] } else { 0.0 })
}
