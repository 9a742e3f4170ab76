//! The imperfect plant: a simulated catheter that is not the model driving it.
//!
//! - **Stiffness error.** The plant's Ka and Kb (per section) and Kt (per tendon) are the
//!   configuration's, each scaled by 1 + e u with u uniform in [-1, 1] from `simulation.seed`
//!   and e = `simulation.stiffness_error`.
//! - **Conduit friction**, lumped at the middle of each tendon's conduit. The tendon runs
//!   from its drive through a proximal half (compliance c = lt / (2 Kt)) to a friction
//!   point, and from there through the distal half, the shaft and the section to its
//!   termination: the model's compliance less c (`Cm - c I`, still symmetric positive
//!   definite). The friction point moves (the tendon slides in its conduit) only when the
//!   drive-side tension tau_d leaves the band that the capstan law and Coulomb friction
//!   allow around the section-side tension tau_s:
//!   `tau_s e^(-mu theta) - F <= tau_d <= tau_s e^(mu theta) + F`, with theta the tendon's
//!   wrap angle (the bend of every section it runs through plus `simulation.shaft_bend`)
//!   and F = `simulation.friction`. Pulled in, it slides with tau_d at the top of the band
//!   (the section sees less than the drive pulls); let out, at the bottom (the section
//!   sees more); in between it sticks where it last was. Approached in flexion and in
//!   extension, one pose then has two tensions: the two lines of the paper's Fig. 6.
//! - **Shape sensor** (an EM tracker's stand-in, [`ShapeSensor`]): the true q plus seeded
//!   Gaussian noise at `simulation.sensor_hz`.
//!
//! Quasi-static and deterministic: each step solves the equilibrium for the drives' new
//! positions from the previous state with a bounded active-set iteration (at most
//! [`MAX_ITERATIONS`] forward solves, each itself bounded). No allocation.

use crate::config::Config;
use crate::model::{Manipulator, N_MAX, Q, SensorSample, TendonVec};

/// Most active-set iterations per step (each one forward solve with slack and one small
/// linear solve). A step that needs more resumes from where it stopped at the next step.
pub const MAX_ITERATIONS: usize = 8;

/// splitmix64: a small, fast, seedable generator (deterministic noise, no dependency).
#[derive(Clone, Copy, Debug)]
pub struct SplitMix(u64);

impl SplitMix {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> SplitMix {
        SplitMix(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The plant's stiffnesses: the configuration's with `simulation.stiffness_error` applied.
pub fn plant_config(cfg: &Config) -> Config {
    let e = cfg.simulation.stiffness_error;
    let mut rng = SplitMix::new(cfg.simulation.seed);
    let mut factor = || 1.0 + e * (2.0 * rng.uniform() - 1.0);
    let mut c = cfg.clone();
    let m = &mut c.manipulator;
    if m.sections.is_empty() {
        m.axial_stiffness = m.axial_stiffness.map(|v| v * factor());
        m.bending_stiffness = m.bending_stiffness.map(|v| v * factor());
    } else {
        for s in &mut m.sections {
            s.axial_stiffness *= factor();
            s.bending_stiffness *= factor();
        }
    }
    for t in &mut m.tendons {
        t.stiffness *= factor();
    }
    c
}

/// How a tendon moves in its conduit during a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Stick,
    In,
    Out,
}

/// One step's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantState {
    /// The true configuration.
    pub q: Q,
    /// Drive-side tensions \[N\] (what a force sensor at the drive reads).
    pub tau_drive: TendonVec,
    /// Section-side tensions \[N\] (what loads the section).
    pub tau_section: TendonVec,
    /// Drive-side slack: the drive let out more than the tendon at the friction point.
    pub slack: [bool; N_MAX],
    /// Friction-point displacements \[m\].
    pub p: TendonVec,
    /// Iterations the step took.
    pub iterations: usize,
}

/// The catheter with conduit friction (see the module documentation).
#[derive(Clone, Debug)]
pub struct ConduitPlant {
    /// The plant's whole mechanics (stiffness error applied).
    man: Manipulator,
    /// Friction point to termination: the plant's Cm less the proximal compliance.
    distal: Manipulator,
    /// Proximal compliance of each tendon, drive to friction point [m/N].
    c: [f64; N_MAX],
    friction: f64,
    mu: f64,
    shaft_bend: f64,
    /// Bending length of each section [m].
    lb: [f64; crate::model::S_MAX],
    state: PlantState,
}

impl ConduitPlant {
    /// The plant of `cfg` (its `[simulation]`), straight and unloaded.
    pub fn new(cfg: &Config) -> ConduitPlant {
        let pc = plant_config(cfg);
        let man = Manipulator::from_config(&pc);
        let mut dc = pc.clone();
        for t in &mut dc.manipulator.tendons {
            t.stiffness *= 2.0;
        }
        let distal = Manipulator::from_config(&dc);
        let mut c = [0.0; N_MAX];
        for i in 0..man.n {
            c[i] = 0.5 * man.lt_kt[i];
        }
        let mut lb = [0.0; crate::model::S_MAX];
        for (j, l) in lb.iter_mut().enumerate().take(man.k) {
            *l = man.l0[j * man.sec_m];
        }
        let n = man.n;
        let state = PlantState {
            q: Q::zeros_sections(man.k, man.sec_m),
            tau_drive: TendonVec::zeros(n),
            tau_section: TendonVec::zeros(n),
            slack: [false; N_MAX],
            p: TendonVec::zeros(n),
            iterations: 0,
        };
        ConduitPlant {
            man,
            distal,
            c,
            friction: cfg.simulation.friction,
            mu: cfg.simulation.capstan_mu,
            shaft_bend: cfg.simulation.shaft_bend,
            lb,
            state,
        }
    }

    /// The plant's mechanics (its stiffnesses, not the model's).
    pub fn manipulator(&self) -> &Manipulator {
        &self.man
    }

    /// The latest state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Tendon `i`'s wrap angle at configuration `q`: the bend of every section it runs
    /// through plus the shaft's [rad].
    fn wrap(&self, q: &Q, i: usize) -> f64 {
        let m = &self.man;
        let mut theta = self.shaft_bend;
        for j in 0..=m.section[i].min(m.k - 1) {
            theta += q.section(j, m.sec_m).kappa_norm() * self.lb[j];
        }
        theta
    }

    /// Move to drive displacements `y` \[m\] (tendon order): the new quasi-static equilibrium.
    pub fn step(&mut self, y: &[f64]) -> &PlantState {
        let n = self.man.n;
        let p0 = self.state.p;
        let mut p = p0;
        // Capstan factors from the last configuration (the wrap changes slowly).
        let mut up = [1.0; N_MAX];
        let mut down = [1.0; N_MAX];
        for i in 0..n {
            let e = (self.mu * self.wrap(&self.state.q, i)).exp();
            up[i] = e;
            down[i] = 1.0 / e;
        }
        let fr = self.friction;
        let mut mode = [Mode::Stick; N_MAX];
        let mut fwd = self.distal.forward(&p[..n]);
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            // Which tendons leave their band, or slid the wrong way; how far the sliding
            // ones are off their band's edge.
            let mut changed = false;
            let mut residual = 0.0f64;
            for i in 0..n {
                let tau_d = ((y[i] - p[i]) / self.c[i]).max(0.0);
                let ts = fwd.tensions[i];
                let hi = up[i] * ts + fr;
                let lo = down[i] * ts - fr;
                let tol = 1e-9 * (1.0 + hi.abs());
                // A sliding tendon keeps sliding (its equation holds it on the band's edge)
                // unless it slid against its direction; a sticking one slides once it
                // leaves the band.
                let want = match mode[i] {
                    Mode::In if p[i] < p0[i] => Mode::Stick,
                    Mode::Out if p[i] > p0[i] => Mode::Stick,
                    Mode::Stick if tau_d > hi + tol => Mode::In,
                    Mode::Stick if tau_d < lo - tol => Mode::Out,
                    m => m,
                };
                if want != mode[i] {
                    if want == Mode::Stick {
                        p[i] = p0[i];
                    }
                    mode[i] = want;
                    changed = true;
                }
                let r = match mode[i] {
                    Mode::In => tau_d - hi,
                    Mode::Out if tau_d > 0.0 || lo > 0.0 => tau_d - lo,
                    _ => 0.0,
                };
                residual = residual.max(r.abs() / (1.0 + hi.abs()));
            }
            if !changed && residual <= 1e-9 {
                break;
            }
            if !self.solve_sliding(y, &mode, &up, &down, &fwd.tensions, &mut p) && !changed {
                break;
            }
            fwd = self.distal.forward(&p[..n]);
        }
        let mut st = PlantState {
            q: fwd.q,
            tau_drive: TendonVec::zeros(n),
            tau_section: fwd.tensions,
            slack: [false; N_MAX],
            p,
            iterations,
        };
        for i in 0..n {
            let stretch = y[i] - p[i];
            st.tau_drive[i] = (stretch / self.c[i]).max(0.0);
            st.slack[i] = stretch < -2.0 / self.man.counts_per_m[i].abs();
        }
        self.state = st;
        &self.state
    }

    /// Solve the sliding tendons' friction-point displacements with the others held, the
    /// distal slack set of `tensions` kept: for each sliding i,
    /// tau_d,i = a_i tau_s,i + b_i, tau_d,i = (y_i - p_i) / c_i (0 when the drive is slack),
    /// tau_s = (Cm'_TT)^-1 p_T on the taut set T. False when nothing slides.
    fn solve_sliding(
        &self,
        y: &[f64],
        mode: &[Mode; N_MAX],
        up: &[f64; N_MAX],
        down: &[f64; N_MAX],
        tensions: &TendonVec,
        p: &mut TendonVec,
    ) -> bool {
        let n = self.man.n;
        // Taut distal set T and H = (Cm'_TT)^-1.
        let mut t_idx = [0usize; N_MAX];
        let mut nt = 0;
        let mut in_t = [usize::MAX; N_MAX];
        for i in 0..n {
            if tensions[i] > 0.0 {
                in_t[i] = nt;
                t_idx[nt] = i;
                nt += 1;
            }
        }
        // The sliding tendons with an equation: a tendon slack on both sides has none
        // (nothing pulls it either way) and stays where it is.
        let mut s_idx = [0usize; N_MAX];
        let mut ns = 0;
        for i in 0..n {
            let drive_taut = mode[i] == Mode::In || y[i] > p[i];
            if mode[i] != Mode::Stick && (drive_taut || in_t[i] != usize::MAX) {
                s_idx[ns] = i;
                ns += 1;
            }
        }
        if ns == 0 {
            return false;
        }
        let mut h = [[0.0; N_MAX]; N_MAX];
        for a in 0..nt {
            for b in 0..nt {
                h[a][b] = self.distal.cm[t_idx[a]][t_idx[b]];
            }
        }
        if !invert(&mut h, nt) {
            return false;
        }
        let hij = |i: usize, j: usize| -> f64 {
            if in_t[i] == usize::MAX || in_t[j] == usize::MAX { 0.0 } else { h[in_t[i]][in_t[j]] }
        };
        let mut a = [[0.0; N_MAX + 1]; N_MAX];
        let fr = self.friction;
        for (r, &i) in s_idx[..ns].iter().enumerate() {
            let (gain, offset) = if mode[i] == Mode::In { (up[i], fr) } else { (down[i], -fr) };
            let drive_taut = mode[i] == Mode::In || y[i] > p[i];
            let mut rhs = -offset;
            if drive_taut {
                a[r][r] += 1.0 / self.c[i];
                rhs += y[i] / self.c[i];
            }
            for j in 0..n {
                let hv = hij(i, j);
                if hv == 0.0 {
                    continue;
                }
                match s_idx[..ns].iter().position(|&k| k == j) {
                    Some(col) => a[r][col] += gain * hv,
                    None => rhs -= gain * hv * p[j],
                }
            }
            a[r][N_MAX] = rhs;
        }
        let mut x = [0.0; N_MAX];
        if !gauss(&mut a, ns, &mut x) {
            return false;
        }
        for (r, &i) in s_idx[..ns].iter().enumerate() {
            if x[r].is_finite() {
                p[i] = x[r];
            }
        }
        true
    }
}

/// Invert the leading `k` x `k` block of `a` in place (Gauss-Jordan, partial pivoting);
/// false when singular.
fn invert(a: &mut [[f64; N_MAX]; N_MAX], k: usize) -> bool {
    let mut inv = [[0.0; N_MAX]; N_MAX];
    for (i, row) in inv.iter_mut().enumerate().take(k) {
        row[i] = 1.0;
    }
    for col in 0..k {
        let piv = (col..k).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs())).unwrap_or(col);
        if a[piv][col].abs() < 1e-300 {
            return false;
        }
        a.swap(col, piv);
        inv.swap(col, piv);
        let d = a[col][col];
        for j in 0..k {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for r in 0..k {
            if r != col {
                let f = a[r][col];
                if f != 0.0 {
                    for j in 0..k {
                        a[r][j] -= f * a[col][j];
                        inv[r][j] -= f * inv[col][j];
                    }
                }
            }
        }
    }
    *a = inv;
    true
}

/// Solve the `k` x `k` system whose augmented matrix is `a` (right-hand side in column
/// [`N_MAX`]) by elimination with partial pivoting; false when singular.
fn gauss(a: &mut [[f64; N_MAX + 1]; N_MAX], k: usize, x: &mut [f64; N_MAX]) -> bool {
    for col in 0..k {
        let piv = (col..k).max_by(|&r, &s| a[r][col].abs().total_cmp(&a[s][col].abs())).unwrap_or(col);
        if a[piv][col].abs() < 1e-300 {
            return false;
        }
        a.swap(col, piv);
        for r in col + 1..k {
            let f = a[r][col] / a[col][col];
            if f != 0.0 {
                for j in col..k {
                    a[r][j] -= f * a[col][j];
                }
                a[r][N_MAX] -= f * a[col][N_MAX];
            }
        }
    }
    for r in (0..k).rev() {
        let mut s = a[r][N_MAX];
        for j in r + 1..k {
            s -= a[r][j] * x[j];
        }
        x[r] = s / a[r][r];
    }
    true
}

/// The simulated shape sensor: the true q plus seeded Gaussian noise, sampled when the
/// plant's clock crosses each 1 / `sensor_hz` boundary (so deterministic in the cycle index).
#[derive(Clone, Debug)]
pub struct ShapeSensor {
    hz: f64,
    noise: [f64; 2],
    rng: SplitMix,
    /// Index of the last sampling period, `floor(t hz)`.
    last_tick: i64,
    samples: u64,
}

impl ShapeSensor {
    /// The sensor of `cfg`'s `[simulation]`.
    pub fn new(cfg: &Config) -> ShapeSensor {
        let s = &cfg.simulation;
        ShapeSensor {
            hz: s.sensor_hz,
            noise: s.sensor_noise,
            rng: SplitMix::new(s.seed ^ 0x5EED_5E05),
            last_tick: -1,
            samples: 0,
        }
    }

    /// At plant time `t` \[s\] with true configuration `q`: a new sample when a sampling
    /// boundary was crossed since the last call.
    pub fn sample(&mut self, t: f64, q: &Q) -> Option<SensorSample> {
        let tick = (t * self.hz).floor() as i64;
        if tick <= self.last_tick {
            return None;
        }
        self.last_tick = tick;
        self.samples += 1;
        let mut m = *q;
        let sec_m = q.sec_m();
        for i in 0..q.m {
            let sigma = if i % sec_m == sec_m - 1 { self.noise[1] } else { self.noise[0] };
            if sigma > 0.0 {
                m.v[i] += sigma * self.rng.normal();
            }
        }
        Some(SensorSample { q: m, t, seq: self.samples })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bench() -> Config {
        let mut cfg = Config::from_toml_str(include_str!("../../config/catheter.toml")).unwrap();
        cfg.simulation.friction = 0.2;
        cfg.simulation.capstan_mu = 0.05;
        cfg.simulation.shaft_bend = std::f64::consts::FRAC_PI_2;
        cfg
    }

    #[test]
    fn without_friction_the_plant_is_the_model() {
        let cfg = Config::from_toml_str(include_str!("../../config/catheter.toml")).unwrap();
        let mut plant = ConduitPlant::new(&cfg);
        let man = Manipulator::from_config(&cfg);
        for y in [[2e-3, 0.0, -1e-3, 0.0], [4e-3, 1e-3, 0.5e-3, 1e-3], [0.0, 0.0, 0.0, 0.0]] {
            let want = man.forward(&y);
            let got = plant.step(&y);
            for r in 0..3 {
                assert!((got.q.v[r] - want.q.v[r]).abs() < 1e-9 * (1.0 + want.q.v[r].abs()), "{got:?} {want:?}");
            }
            for i in 0..4 {
                assert!((got.tau_drive[i] - want.tensions[i]).abs() < 1e-7, "{got:?} {want:?}");
            }
        }
    }

    #[test]
    fn flexion_and_extension_give_two_tensions_for_one_pose() {
        // One tendon (east) pulled, the others let out: approach the same displacement from
        // below and from above; the same drive displacement bends less when pulled in
        // (the section sees less than the drive) and the drive-side tension is higher.
        let cfg = bench();
        let mut plant = ConduitPlant::new(&cfg);
        let y_at = |v: f64| [v, -2e-3, -2e-3, -2e-3];
        let target = 6e-3;
        let mut flex = None;
        for k in 0..=600 {
            let s = plant.step(&y_at(target * f64::from(k) / 600.0));
            flex = Some(*s);
        }
        for k in 0..=300 {
            plant.step(&y_at(target + 3e-3 * f64::from(k) / 300.0));
        }
        let mut ext = None;
        for k in 0..=300 {
            let s = plant.step(&y_at(target + 3e-3 - 3e-3 * f64::from(k) / 300.0));
            ext = Some(*s);
        }
        let (f, e) = (flex.unwrap(), ext.unwrap());
        assert!(f.q.v[0].abs() < e.q.v[0].abs(), "flexion bends less: {} vs {}", f.q.v[0], e.q.v[0]);
        // Drive-side tension above the section's in flexion, below in extension.
        assert!(f.tau_drive[0] > f.tau_section[0] && e.tau_drive[0] < e.tau_section[0], "{f:?} {e:?}");
        // A tendon let out and then pulled a little sticks: inside the band nothing slides.
        let p = plant.state().p[0];
        plant.step(&y_at(target + 1e-5));
        assert_eq!(plant.state().p[0], p);
    }

    #[test]
    fn sensor_samples_at_its_rate_with_seeded_noise() {
        let cfg = bench();
        let mut a = ShapeSensor::new(&cfg);
        let mut b = ShapeSensor::new(&cfg);
        let q = Q::spatial(10.0, 0.0, 0.01);
        let mut n = 0;
        for c in 0..500 {
            let t = f64::from(c) / 500.0;
            let (sa, sb) = (a.sample(t, &q), b.sample(t, &q));
            assert_eq!(sa, sb);
            n += usize::from(sa.is_some());
        }
        assert_eq!(n, 40);
    }
}
