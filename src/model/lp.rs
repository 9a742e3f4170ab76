//! The minimax tension LP of the paper's eqs. (38)-(39), solved with Clarabel.
//!
//! Given the tendon matrix `D` (m x n, m = 2 planar or 3 spatial) and `w = Km q`, find the
//! tensions `tau` that minimise the largest tension `z`:
//!
//! ```text
//! minimise z   subject to   D tau = w,   lo <= tau_i <= z   (i = 1..n)
//! ```
//!
//! over `x = (tau_1, .., tau_n, z)`. In Clarabel's form `A x + s = b`, `s` in a cone:
//!
//! ```text
//! [ D   0 ]         [  w  ]   zero cone (m rows)
//! [ I  -1 ] x + s = [  0  ]   nonnegative cone (n rows: tau_i - z <= 0)
//! [-I   0 ]         [ -lo ]   nonnegative cone (n rows: tau_i >= lo)
//! ```
//!
//! Only `b` depends on the command, so the solver (its KKT structure, factorisation
//! workspace and equilibration) is built once in [`MinimaxLp::new`] and each
//! [`MinimaxLp::solve`] overwrites the first `m` entries of `b` in place with Clarabel's
//! `update_b` (presolve and zero dropping are off, as data updates require).
//!
//! The interior-point answer misses the bounds by rounding (~1e-9 N), so it is put back
//! on `tau_i >= lo` and `z*` is reported as the largest tension: `lo <= tau_i <= z*` holds
//! exactly and `D tau = w` to about 1e-10 relative. Only a fully converged solve counts;
//! Clarabel's reduced-accuracy status is an error.
//!
//! This is the reference the exact `minimax` resolver is tested against, and a fallback:
//! an iterative interior-point method whose run time is bounded only by its iteration
//! limit, so it does not belong in the real-time loop.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};

/// Largest number of tendons the LP accepts.
const MAX_TENDONS: usize = super::N_MAX;

/// Interior-point iteration limit per solve.
const MAX_ITER: u32 = 100;

/// Clarabel solution of the minimax LP (38)-(39), built once and updated in place per command.
pub struct MinimaxLp {
    /// The Clarabel solver holding the equilibrated problem data.
    solver: DefaultSolver<f64>,
    /// Task-space dimension m (2 planar, 3 spatial).
    m: usize,
    /// Number of tendons n.
    n: usize,
    /// Row indices `0..m` of `b` that a command overwrites.
    rows: [usize; super::M_MAX],
    /// Tension floor lo [N].
    lo: f64,
}

/// Why the minimax LP gave no tensions.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LpError {
    /// No tau >= min_tension satisfies D tau = w.
    #[error("minimax LP infeasible: the command cannot be held with tensions >= min_tension")]
    Infeasible,
    /// Bad input, or Clarabel stopped without a solution (iteration limit, numerical error).
    #[error("minimax LP solver failed: {0}")]
    Solver(&'static str),
}

impl std::fmt::Debug for MinimaxLp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MinimaxLp").field("m", &self.m).field("n", &self.n).finish_non_exhaustive()
    }
}

/// Solver settings: tight tolerances, no output, and nothing that forbids data updates.
fn settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(MAX_ITER)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .tol_infeas_abs(1e-10)
        .tol_infeas_rel(1e-10)
        .tol_ktratio(1e-8)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .build()
        .expect("static Clarabel settings are valid")
}

impl MinimaxLp {
    /// `d_cols[i]` is column i of D (first `m` entries used), `lo` the tension floor \[N\].
    pub fn new<C: AsRef<[f64]>>(d_cols: &[C], m: usize, lo: f64) -> Result<Self, LpError> {
        let n = d_cols.len();
        if !(2..=super::M_MAX).contains(&m) || !(2..=MAX_TENDONS).contains(&n) {
            return Err(LpError::Solver("need 2..=12 rows of D and 2..=16 tendons"));
        }
        if !(0.0..=f64::MAX).contains(&lo) {
            return Err(LpError::Solver("tension floor must be finite and >= 0"));
        }
        if d_cols.iter().any(|c| c.as_ref().len() < m) {
            return Err(LpError::Solver("each column of D needs m entries"));
        }
        if !d_cols.iter().flat_map(|c| &c.as_ref()[..m]).all(|v| v.is_finite()) {
            return Err(LpError::Solver("D must be finite"));
        }

        // A in triplets: [D 0; I -1; -I 0], with every entry of D kept (even exact zeros)
        // so the sparsity pattern does not depend on the geometry.
        let nnz = m * n + 3 * n;
        let (mut ri, mut ci, mut vals) = (Vec::with_capacity(nnz), Vec::with_capacity(nnz), Vec::with_capacity(nnz));
        for (j, col) in d_cols.iter().enumerate() {
            for (r, &v) in col.as_ref()[..m].iter().enumerate() {
                ri.push(r);
                ci.push(j);
                vals.push(v);
            }
            // tau_j - z <= 0
            ri.push(m + j);
            ci.push(j);
            vals.push(1.0);
            ri.push(m + j);
            ci.push(n);
            vals.push(-1.0);
            // -tau_j <= -lo
            ri.push(m + n + j);
            ci.push(j);
            vals.push(-1.0);
        }
        let a = CscMatrix::new_from_triplets(m + 2 * n, n + 1, ri, ci, vals);
        let p = CscMatrix::zeros((n + 1, n + 1));
        let mut q = vec![0.0; n + 1];
        q[n] = 1.0;
        let mut b = vec![0.0; m + 2 * n];
        b[m + n..].fill(-lo);
        let cones = [ZeroConeT(m), NonnegativeConeT(2 * n)];

        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings())
            .map_err(|_| LpError::Solver("Clarabel rejected the problem data"))?;
        if !solver.is_data_update_allowed() {
            return Err(LpError::Solver("Clarabel does not allow data updates"));
        }
        Ok(Self { solver, m, n, rows: std::array::from_fn(|r| r), lo })
    }

    /// Solve for w = Km q: writes tau into `tau[..n]` and returns the optimum z* \[N\].
    pub fn solve(&mut self, w: &[f64], tau: &mut [f64]) -> Result<f64, LpError> {
        let (m, n) = (self.m, self.n);
        if w.len() != m || tau.len() < n {
            return Err(LpError::Solver("w must have m entries and tau at least n"));
        }
        if !w.iter().all(|v| v.is_finite()) {
            return Err(LpError::Solver("w must be finite"));
        }
        // Overwrite b[..m] = w in place; Clarabel reapplies its equilibration.
        let update = std::iter::zip(self.rows[..m].iter(), w.iter());
        self.solver.update_b(&update).map_err(|_| LpError::Solver("Clarabel refused the update of b"))?;
        self.solver.solve();

        let sol = &self.solver.solution;
        match sol.status {
            SolverStatus::Solved => {
                // Interior-point iterates miss the bounds by rounding (~1e-9 N): put them
                // back on [lo, inf) and report z* as the largest tension, so that
                // lo <= tau_i <= z* holds exactly.
                let mut z = self.lo;
                for (t, &x) in tau[..n].iter_mut().zip(&sol.x[..n]) {
                    *t = x.max(self.lo);
                    z = z.max(*t);
                }
                Ok(z)
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Err(LpError::Infeasible),
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                Err(LpError::Solver("dual infeasible (unbounded)"))
            }
            SolverStatus::AlmostSolved => Err(LpError::Solver("reduced accuracy only")),
            SolverStatus::MaxIterations => Err(LpError::Solver("iteration limit reached")),
            SolverStatus::MaxTime => Err(LpError::Solver("time limit reached")),
            SolverStatus::NumericalError => Err(LpError::Solver("numerical error")),
            SolverStatus::InsufficientProgress => Err(LpError::Solver("insufficient progress")),
            SolverStatus::Unsolved | SolverStatus::CallbackTerminated => Err(LpError::Solver("no solution")),
        }
    }
}
