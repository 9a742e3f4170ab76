//! The simulated catheter (SPEC section 7): the physical section that the simulated drives
//! pull on. After every bench step it takes every drive's position actual [counts], turns
//! it into tendon displacements y ([`Manipulator::displacement_of_count`]), solves forward
//! kinematics honestly about slack ([`Manipulator::forward`]), and publishes the measured
//! q, tensions and slack flags through a lock-free single slot ([`MeasuredReader`]).
//!
//! The catheter is built once from the bench's configuration and never changes: a
//! controller configuration swapped later does not change the physics. An update
//! allocates nothing.

use super::sim::CatheterHook;
use crate::config::Config;
use crate::control::slot::SeqLock;
use crate::model::{Manipulator, N_MAX, Q, TendonVec};
use std::sync::Arc;

/// One measurement of the simulated catheter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    /// Beam configuration q from forward kinematics.
    pub q: Q,
    /// Tendon tensions [N], zero on slack tendons.
    pub tensions: TendonVec,
    /// Which tendons are slack: no tension and short of taut by more than 2 encoder counts.
    pub slack: [bool; N_MAX],
    /// Tendon displacements y the drives impose [m].
    pub displacements: TendonVec,
    /// Drive positions the measurement came from [counts].
    pub counts: [i32; N_MAX],
    /// Bench steps measured so far (0 = nothing measured yet).
    pub updates: u64,
}

impl Measured {
    /// The slack flags of the n tendons.
    pub fn slack(&self) -> &[bool] {
        &self.slack[..self.tensions.len()]
    }

    /// The straight, unloaded section of `n` tendons (before the first measurement).
    pub fn rest(m: usize, n: usize) -> Measured {
        Measured {
            q: Q { m, v: [0.0; 3] },
            tensions: TendonVec::zeros(n),
            slack: [false; N_MAX],
            displacements: TendonVec::zeros(n),
            counts: [0; N_MAX],
            updates: 0,
        }
    }
}

/// The simulated catheter: drive counts -> displacements -> forward kinematics with slack.
pub struct Catheter {
    man: Manipulator,
    slot: Arc<SeqLock<Measured>>,
    updates: u64,
}

/// Reads the simulated catheter's latest measurement from any thread, lock-free.
#[derive(Clone)]
pub struct MeasuredReader {
    slot: Arc<SeqLock<Measured>>,
}

impl MeasuredReader {
    /// The latest measurement (retries while a write overlaps; not for the real-time thread).
    pub fn read(&self) -> Measured {
        self.slot.read()
    }

    /// The latest measurement, or `None` if a write overlapped (real-time safe: never waits).
    pub fn try_read(&self) -> Option<Measured> {
        self.slot.try_read()
    }
}

impl Catheter {
    /// The catheter of `cfg`'s manipulator, and a reader of its measurements.
    pub fn new(cfg: &Config) -> (Catheter, MeasuredReader) {
        let man = Manipulator::from_config(cfg);
        let slot = Arc::new(SeqLock::new(Measured::rest(man.m, man.n)));
        (Catheter { man, slot: slot.clone(), updates: 0 }, MeasuredReader { slot })
    }

    /// Measure the section for drive positions `counts` [counts], in tendon order, and publish.
    pub fn update(&mut self, counts: &[i32]) -> Measured {
        let n = self.man.n.min(counts.len());
        let mut y = TendonVec::zeros(self.man.n);
        let mut c = [0i32; N_MAX];
        for i in 0..n {
            y[i] = self.man.displacement_of_count(i, counts[i]);
            c[i] = counts[i];
        }
        let f = self.man.forward(&y);
        self.updates += 1;
        let m = Measured {
            q: f.q,
            tensions: f.tensions,
            slack: self.man.measured_slack(&f),
            displacements: y,
            counts: c,
            updates: self.updates,
        };
        self.slot.write(&m);
        m
    }

    /// The bench hook ([`CatheterHook`]) that updates this catheter after every step.
    pub fn into_hook(mut self) -> CatheterHook {
        Box::new(move |counts: &[i32]| {
            self.update(counts);
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn home_position_is_straight_and_a_pulled_flexor_bends_positive() {
        let cfg = Config::default_config();
        let (mut cat, reader) = Catheter::new(&cfg);
        assert_eq!(reader.read().updates, 0);
        let m = cat.update(&[0, 0, 0]);
        assert!(m.q.v[0].abs() < 1e-12 && m.q.eps().abs() < 1e-12);
        // Flexor (tendon 2, d = -1 mm) pulled in 1 mm: kappa > 0 (SPEC section 2). The centre
        // tendon goes slack; the extensor (d = +1 mm) lies on the neutral axis of eq. (19),
        // x_na = (Kb / Ka) / d = 1 mm, so it neither stretches nor slackens: taut at 0 N.
        let c = (1e-3 * cfg.drive_params(2).counts_per_metre()).round() as i32;
        let m = cat.update(&[0, 0, c]);
        assert!(m.q.v[0] > 0.0, "{m:?}");
        assert_eq!(m.tensions[0], 0.0);
        assert_eq!(m.slack(), &[false, true, false]);
        assert_eq!(reader.read(), m);
    }
}
