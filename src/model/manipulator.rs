//! The linear mechanics of a manipulator (paper section III, eqs. 26-30): the stiffness
//! matrix Km, the moment-arm matrix D, the lengths L0 and Lt Kt^-1, the compliance Cm,
//! the forward kinematics matrix A and the motor counts. Whether a tendon layout gives D
//! full row rank is [`super::rank`].
//!
//! D is stored as general m x n columns with a diagonal Km. With k coupled sections
//! (paper section V) q stacks the sections' configurations base first, m = k m_s (m_s = 2
//! planar, 3 spatial), Km and L0 are block diagonal, and a tendon that ends in section
//! s_i has its column [-x_i, -y_i, 1] in the rows of sections 1..=s_i and zeros below the
//! tip of its own: it runs through, and loads, every section before its own.

use super::dense::invert_small;
use super::{M_MAX, N_MAX, Q, S_MAX, TendonVec};
use crate::config::{Config, ManipulatorConfig, Position};

/// A manipulator's mechanics, built once from the configuration.
#[derive(Clone, Debug)]
pub struct Manipulator {
    /// Configuration dimension m = k m_s.
    pub m: usize,
    /// Tendon count n.
    pub n: usize,
    /// Number of sections k (1 for the one-section form).
    pub k: usize,
    /// Rows per section m_s: 2 planar, 3 spatial.
    pub sec_m: usize,
    /// The 0-based section where each tendon ends.
    pub section: [usize; N_MAX],
    /// Column i of D (eq. 26): planar [-d_i, 1], spatial [-x_i, -y_i, 1].
    pub d: [[f64; M_MAX]; N_MAX],
    /// Tendon positions in the cross-section (planar: [d_i, 0]) \[m\].
    pub positions: [[f64; 2]; N_MAX],
    /// Diagonal of Km: planar (Kb, Ka), spatial (Kb, Kb, Ka) [N m^2, N].
    pub km: [f64; M_MAX],
    /// Diagonal of L0: planar (lb, la), spatial (lb, lb, la) \[m\].
    pub l0: [f64; M_MAX],
    /// Diagonal of Lt Kt^-1: lt_i / Kt_i [m/N].
    pub lt_kt: [f64; N_MAX],
    /// Compliance Cm = D^T L0 Km^-1 D + Lt Kt^-1 (eq. 29) [m/N], symmetric positive definite.
    pub cm: [[f64; N_MAX]; N_MAX],
    /// (D D^T)^-1, for the minimum-norm resolver.
    pub ddt_inv: [[f64; M_MAX]; M_MAX],
    /// Motor counts per metre of tendon pulled, direction included [counts/m].
    pub counts_per_m: [f64; N_MAX],
    /// Homing offset of each drive \[counts\].
    pub homing: [i32; N_MAX],
}

impl Manipulator {
    /// Build from a validated configuration.
    pub fn from_config(cfg: &Config) -> Manipulator {
        let mut man = Self::from_manipulator(&cfg.manipulator);
        for i in 0..man.n {
            let p = cfg.drive_params(i);
            man.counts_per_m[i] = p.counts_per_metre();
            man.homing[i] = p.homing_offset;
        }
        man
    }

    /// Build the mechanics alone (no drives: counts are 1 per metre) from `[manipulator]`.
    pub fn from_manipulator(mc: &ManipulatorConfig) -> Manipulator {
        let spatial = matches!(mc.tendons.first().map(|t| t.position), Some(Position::Spatial(_)));
        let sec_m = if spatial { 3 } else { 2 };
        let sections = mc.section_configs();
        let k = sections.len();
        assert!(k <= S_MAX, "at most {S_MAX} sections");
        let n = mc.tendons.len();
        assert!(n <= N_MAX, "at most {N_MAX} tendons");
        let mut man = Manipulator::empty(k, sec_m, n);
        for (i, t) in mc.tendons.iter().enumerate() {
            let p = match t.position {
                Position::Planar(d) => [d, 0.0],
                Position::Spatial(p) => p,
            };
            man.positions[i] = p;
            let own = mc.section_of(i) - 1;
            man.section[i] = own;
            let col: &[f64] = if spatial { &[-p[0], -p[1], 1.0] } else { &[-p[0], 1.0] };
            for j in 0..=own {
                man.d[i][j * sec_m..(j + 1) * sec_m].copy_from_slice(col);
            }
            man.lt_kt[i] = t.length / t.stiffness;
        }
        for (j, sec) in sections.iter().enumerate() {
            let rows = j * sec_m..(j + 1) * sec_m;
            for r in rows.start..rows.end - 1 {
                man.km[r] = sec.bending_stiffness;
                man.l0[r] = sec.bending_length;
            }
            man.km[rows.end - 1] = sec.axial_stiffness;
            man.l0[rows.end - 1] = sec.axial_length;
        }
        man.derive();
        man
    }

    /// `k` sections of `sec_m` rows and `n` tendons, every value zero (counts 1 per metre).
    fn empty(k: usize, sec_m: usize, n: usize) -> Manipulator {
        Manipulator {
            m: k * sec_m,
            n,
            k,
            sec_m,
            section: [0; N_MAX],
            d: [[0.0; M_MAX]; N_MAX],
            positions: [[0.0; 2]; N_MAX],
            km: [0.0; M_MAX],
            l0: [0.0; M_MAX],
            lt_kt: [0.0; N_MAX],
            cm: [[0.0; N_MAX]; N_MAX],
            ddt_inv: [[0.0; M_MAX]; M_MAX],
            counts_per_m: [1.0; N_MAX],
            homing: [0; N_MAX],
        }
    }

    /// Section `j` (0-based) alone, as a one-section manipulator of the tendons that end
    /// in it (its own Km_j, L0_j; D_j their columns), with their indices in `self`: the
    /// subproblem a coupled design decouples into (see [`super::coupled`]).
    pub fn section_alone(&self, j: usize) -> (Manipulator, [usize; N_MAX]) {
        let sm = self.sec_m;
        let mut own = [0usize; N_MAX];
        let mut man = Manipulator::empty(1, sm, 0);
        for i in (0..self.n).filter(|&i| self.section[i] == j) {
            let a = man.n;
            own[a] = i;
            man.d[a][..sm].copy_from_slice(&self.d[i][j * sm..(j + 1) * sm]);
            man.positions[a] = self.positions[i];
            man.lt_kt[a] = self.lt_kt[i];
            man.n += 1;
        }
        man.km[..sm].copy_from_slice(&self.km[j * sm..(j + 1) * sm]);
        man.l0[..sm].copy_from_slice(&self.l0[j * sm..(j + 1) * sm]);
        man.derive();
        (man, own)
    }

    /// Cm (eq. 29) and (D D^T)^-1 from D, Km, L0 and Lt Kt^-1.
    fn derive(&mut self) {
        let (m, n) = (self.m, self.n);
        let man = self;
        for i in 0..n {
            for j in 0..n {
                let mut c = 0.0;
                for r in 0..m {
                    c += man.d[i][r] * man.l0[r] / man.km[r] * man.d[j][r];
                }
                if i == j {
                    c += man.lt_kt[i];
                }
                man.cm[i][j] = c;
            }
        }
        let mut ddt = [[0.0; M_MAX]; M_MAX];
        for col in &man.d[..n] {
            for r in 0..m {
                for s in 0..m {
                    ddt[r][s] += col[r] * col[s];
                }
            }
        }
        man.ddt_inv = invert_small(&ddt, m);
    }

    /// Km q: the beam loads [N m, N] that the tendons must supply (eq. 27).
    pub fn km_q(&self, q: &Q) -> [f64; M_MAX] {
        let mut w = [0.0; M_MAX];
        for (r, w) in w.iter_mut().enumerate().take(self.m) {
            *w = self.km[r] * q.v[r];
        }
        w
    }

    /// D tau [N m, N].
    pub fn d_tau(&self, tau: &[f64]) -> [f64; M_MAX] {
        let mut w = [0.0; M_MAX];
        for (col, t) in self.d[..self.n].iter().zip(tau) {
            for r in 0..self.m {
                w[r] += col[r] * t;
            }
        }
        w
    }

    /// q = Km^-1 D tau (eq. 27).
    pub fn q_of_tensions(&self, tau: &[f64]) -> Q {
        let w = self.d_tau(tau);
        let mut q = Q::zeros_sections(self.k, self.sec_m);
        for r in 0..self.m {
            q.v[r] = w[r] / self.km[r];
        }
        q
    }

    /// Tendon displacements y = D^T L0 q + Lt Kt^-1 tau (eq. 28) \[m\], positive = pulled in.
    pub fn displacements(&self, q: &Q, tau: &[f64]) -> TendonVec {
        let mut y = TendonVec::zeros(self.n);
        self.displacements_into(q, tau, &mut y);
        y
    }

    /// [`Self::displacements`] into `y` (of n values).
    pub fn displacements_into(&self, q: &Q, tau: &[f64], y: &mut [f64]) {
        for (i, y) in y.iter_mut().enumerate().take(self.n) {
            let mut s = self.lt_kt[i] * tau[i];
            for r in 0..self.m {
                s += self.d[i][r] * self.l0[r] * q.v[r];
            }
            *y = s;
        }
    }

    /// y = Cm tau (eq. 29) \[m\].
    pub fn cm_tau(&self, tau: &[f64]) -> TendonVec {
        let mut y = TendonVec::zeros(self.n);
        for i in 0..self.n {
            y[i] = (0..self.n).map(|j| self.cm[i][j] * tau[j]).sum();
        }
        y
    }

    /// Motor target of tendon i \[counts\], saturated at the i32 range (for display and tests;
    /// the control path uses [`Self::try_count`] and [`Self::counts`], which never saturate).
    pub fn count(&self, i: usize, y: f64) -> i32 {
        let c = (y * self.counts_per_m[i]).round();
        (c.clamp(i32::MIN as f64, i32::MAX as f64) as i32).saturating_add(self.homing[i])
    }

    /// Motor target of tendon i \[counts\]: round(direction y_i gear counts_per_rev / (2 pi r))
    /// + homing; `None` when that is not finite or does not fit the drive's i32.
    pub fn try_count(&self, i: usize, y: f64) -> Option<i32> {
        let c = (y * self.counts_per_m[i]).round() + f64::from(self.homing[i]);
        (f64::from(i32::MIN)..=f64::from(i32::MAX)).contains(&c).then_some(c as i32)
    }

    /// Motor targets of every tendon \[counts\]; `Err(i)` names the first tendon whose target
    /// cannot be represented, and `out` is then left unchanged.
    pub fn counts(&self, y: &[f64], out: &mut [i32]) -> Result<(), usize> {
        let mut c = [0i32; N_MAX];
        for (i, y) in y.iter().enumerate().take(out.len()) {
            c[i] = self.try_count(i, *y).ok_or(i)?;
        }
        let n = out.len();
        out.copy_from_slice(&c[..n]);
        Ok(())
    }

    /// Tendon displacement that a drive position corresponds to \[m\] (inverse of [`Self::count`]).
    pub fn displacement_of_count(&self, i: usize, counts: i32) -> f64 {
        f64::from(counts.wrapping_sub(self.homing[i])) / self.counts_per_m[i]
    }

    /// Largest moment arm on the flexion side of curvature direction `dir` \[m\] (eq. 33's d_max),
    /// or `None` when no tendon lies on that side.
    pub fn d_max_towards(&self, dir: [f64; 2]) -> Option<f64> {
        // A tensioned tendon at position p bends the section towards -p ... so a curvature
        // direction k is helped by tendons with p . k < 0 (planar: d kappa < 0).
        let norm = dir[0].hypot(dir[1]);
        let mut best: Option<f64> = None;
        for p in &self.positions[..self.n] {
            let arm = -(p[0] * dir[0] + p[1] * dir[1]) / norm;
            if arm > 0.0 && best.is_none_or(|b| arm > b) {
                best = Some(arm);
            }
        }
        best
    }

    /// Neutral axis under one tendon at moment arm d (eq. 19): x_na = (Kb / Ka) / d \[m\].
    pub fn neutral_axis(&self, d: f64) -> f64 {
        (self.km[0] / self.km[self.m - 1]) / d
    }

    /// Slope of eq. (33) for a single flexor at arm d_max: d eps_min / d kappa = (Kb / Ka) / d_max \[m\].
    pub fn eps_min_slope(&self, d_max: f64) -> f64 {
        (self.km[0] / self.km[self.m - 1]) / d_max
    }

    /// The forward kinematics matrix A = Km^-1 D Cm^-1 (eq. 30), row-major m x n (ignores slack).
    pub fn a_matrix(&self) -> Vec<Vec<f64>> {
        let n = self.n;
        let cm = nalgebra::DMatrix::from_fn(n, n, |i, j| self.cm[i][j]);
        let cm_inv = cm.try_inverse().expect("Cm is symmetric positive definite");
        (0..self.m)
            .map(|r| (0..n).map(|j| (0..n).map(|k| self.d[k][r] * cm_inv[(k, j)]).sum::<f64>() / self.km[r]).collect())
            .collect()
    }
}
