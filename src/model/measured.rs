//! What the manipulator measures: drive positions \[counts\] turned into tendon displacements
//! (eqs. 28-29 inverted) and solved by forward kinematics with slack ([`Manipulator::forward`]).
//! One [`Measured`] shape and one way to build it ([`Manipulator::measure`]), used by the
//! simulated catheter and by the controller when no catheter reports. Allocates nothing.

use super::{Manipulator, N_MAX, Q, TendonVec};

/// One measurement of the section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    /// Beam configuration q from forward kinematics.
    pub q: Q,
    /// Tendon tensions \[N\], zero on slack tendons.
    pub tensions: TendonVec,
    /// Which tendons are slack: no tension and short of taut by more than 2 encoder counts.
    pub slack: [bool; N_MAX],
    /// Tendon displacements y the drives impose \[m\].
    pub displacements: TendonVec,
    /// Drive positions the measurement came from \[counts\].
    pub counts: [i32; N_MAX],
    /// Measurements taken so far (0 = nothing measured yet).
    pub updates: u64,
    /// The shape sensor's latest sample (`seq` 0: none yet).
    pub sensor: SensorSample,
}

/// One sample of a shape sensor (the simulated one, or a tracker over WebSocket): the
/// configuration it measured, when, and its number.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSample {
    /// The measured configuration.
    pub q: Q,
    /// When it was taken \[s\] (the sender's clock).
    pub t: f64,
    /// Samples so far from this source (0 = none).
    pub seq: u64,
}

impl SensorSample {
    /// No sample yet, of `k` sections of `sec_m` rows.
    pub fn none(k: usize, sec_m: usize) -> SensorSample {
        SensorSample { q: Q::zeros_sections(k, sec_m), t: 0.0, seq: 0 }
    }
}

impl Measured {
    /// The slack flags of the n tendons.
    pub fn slack(&self) -> &[bool] {
        &self.slack[..self.tensions.len()]
    }

    /// The straight, unloaded manipulator of `k` sections and `n` tendons (before the first measurement).
    pub fn rest(k: usize, sec_m: usize, n: usize) -> Measured {
        Measured {
            q: Q::zeros_sections(k, sec_m),
            tensions: TendonVec::zeros(n),
            slack: [false; N_MAX],
            displacements: TendonVec::zeros(n),
            counts: [0; N_MAX],
            updates: 0,
            sensor: SensorSample::none(k, sec_m),
        }
    }
}

impl Manipulator {
    /// Measure the section for drive positions `counts` \[counts\] in tendon order (missing
    /// drives read as 0); `updates` is the measurement's number.
    pub fn measure(&self, counts: &[i32], updates: u64) -> Measured {
        let n = self.n.min(counts.len());
        let mut y = TendonVec::zeros(self.n);
        let mut c = [0i32; N_MAX];
        for i in 0..n {
            y[i] = self.displacement_of_count(i, counts[i]);
            c[i] = counts[i];
        }
        let f = self.forward(&y);
        Measured {
            q: f.q,
            tensions: f.tensions,
            slack: self.measured_slack(&f),
            displacements: y,
            counts: c,
            updates,
            sensor: SensorSample::none(self.k, self.sec_m),
        }
    }
}
