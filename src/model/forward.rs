//! Forward kinematics y -> (q, tau), honest about slack.
//!
//! A tendon cannot push, so the tensions solve the linear complementarity problem
//! tau >= 0, Cm tau - y >= 0, tau . (Cm tau - y) = 0 (eq. 29 with the inequality of eq. 20).
//! Cm is symmetric positive definite, so the solution is unique; block principal pivoting
//! (Judice and Pires) with Murty's single-pivot fallback finds it in finitely many steps.
//! Then q = Km^-1 D tau (eq. 27).

use super::{Manipulator, N_MAX, Q, TendonVec};

/// The slack-aware solution of forward kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forward {
    /// Beam configuration q.
    pub q: Q,
    /// Tendon tensions \[N\], zero on slack tendons.
    pub tensions: TendonVec,
    /// Which tendons are slack (tension exactly zero).
    pub slack: [bool; N_MAX],
    /// Slack length of each tendon, Cm tau - y \[m\]: zero on taut tendons, >= 0 on slack ones.
    pub gap: TendonVec,
    /// Pivoting steps taken.
    pub iterations: u32,
}

impl Forward {
    /// The slack flags of the n tendons.
    pub fn slack(&self) -> &[bool] {
        &self.slack[..self.tensions.len()]
    }
}

/// Cholesky solve of the principal submatrix of `a` on `set` (SPD): a_SS x_S = b_S.
fn solve_principal(a: &[[f64; N_MAX]; N_MAX], set: &[usize], b: &[f64], x: &mut [f64; N_MAX]) {
    let k = set.len();
    let mut l = [[0.0; N_MAX]; N_MAX];
    for i in 0..k {
        for j in 0..=i {
            let mut s = a[set[i]][set[j]];
            for p in 0..j {
                s -= l[i][p] * l[j][p];
            }
            if i == j {
                l[i][i] = s.max(f64::MIN_POSITIVE).sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut z = [0.0; N_MAX];
    for i in 0..k {
        let mut s = b[set[i]];
        for p in 0..i {
            s -= l[i][p] * z[p];
        }
        z[i] = s / l[i][i];
    }
    for i in (0..k).rev() {
        let mut s = z[i];
        for p in i + 1..k {
            s -= l[p][i] * x[set[p]];
        }
        x[set[i]] = s / l[i][i];
    }
}

impl Manipulator {
    /// Forward kinematics with slack: the unique tau of the LCP, q = Km^-1 D tau.
    pub fn forward(&self, y: &[f64]) -> Forward {
        let n = self.n;
        assert_eq!(y.len(), n, "one displacement per tendon");
        let ymax = y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut in_f = [false; N_MAX];
        for i in 0..n {
            in_f[i] = y[i] > 0.0;
        }
        let mut x;
        let mut best = usize::MAX;
        let mut patience = 3;
        let mut iterations = 0;
        let cmax = (0..n).map(|i| self.cm[i][i]).fold(0.0, f64::max);
        loop {
            iterations += 1;
            let mut set = [0usize; N_MAX];
            let mut k = 0;
            for i in 0..n {
                if in_f[i] {
                    set[k] = i;
                    k += 1;
                }
            }
            x = [0.0; N_MAX];
            solve_principal(&self.cm, &set[..k], y, &mut x);
            let tau_tol = 1e-13 * ymax / cmax.max(f64::MIN_POSITIVE);
            let w_tol = 1e-13 * ymax;
            let mut bad = [false; N_MAX];
            let mut n_bad = 0;
            let mut last_bad = 0;
            for i in 0..n {
                let violated = if in_f[i] {
                    x[i] < -tau_tol
                } else {
                    let w: f64 = (0..n).map(|j| self.cm[i][j] * x[j]).sum::<f64>() - y[i];
                    w < -w_tol
                };
                if violated {
                    bad[i] = true;
                    n_bad += 1;
                    last_bad = i;
                }
            }
            if n_bad == 0 || iterations > 64 + 4 * n as u32 {
                break;
            }
            if n_bad < best {
                best = n_bad;
                patience = 3;
            } else {
                patience -= 1;
            }
            if patience > 0 {
                for i in 0..n {
                    if bad[i] {
                        in_f[i] = !in_f[i];
                    }
                }
            } else {
                in_f[last_bad] = !in_f[last_bad];
            }
        }
        let mut tensions = TendonVec::zeros(n);
        let mut slack = [false; N_MAX];
        for i in 0..n {
            if in_f[i] && x[i] > 0.0 {
                tensions[i] = x[i];
            } else {
                slack[i] = true;
            }
        }
        let mut gap = self.cm_tau(&tensions);
        for i in 0..n {
            gap[i] = if slack[i] { (gap[i] - y[i]).max(0.0) } else { 0.0 };
        }
        Forward { q: self.q_of_tensions(&tensions), tensions, slack, gap, iterations }
    }

    /// Slack as a drive can see it: no tension and a displacement short of taut by more
    /// than 2 encoder counts. A tendon exactly taut at zero tension (minimax's extensor past
    /// M = F/2) is not slack; one that a drive left loose (min-norm's negative tension) is.
    pub fn measured_slack(&self, f: &Forward) -> [bool; N_MAX] {
        let mut out = [false; N_MAX];
        for i in 0..self.n {
            out[i] = f.slack[i] && f.gap[i] > 2.0 / self.counts_per_m[i].abs();
        }
        out
    }
}
