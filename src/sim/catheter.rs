//! The simulated catheter: the physical section that the simulated drives
//! pull on. After every rig step it takes every drive's position actual [counts], measures
//! the section ([`Manipulator::measure`]: displacements, then forward kinematics honest about
//! slack) and publishes the measured
//! q, tensions and slack flags through a lock-free single slot ([`MeasuredReader`]).
//!
//! The catheter is built once from the rig's configuration and never changes: a
//! controller configuration swapped later does not change the physics. An update
//! allocates nothing.

use super::rig::CatheterHook;
use crate::config::Config;
use crate::model::{Manipulator, Measured};
use crate::sync::{SeqLock, SlotReader};
use std::sync::Arc;

/// The simulated catheter: drive counts -> displacements -> forward kinematics with slack.
pub struct Catheter {
    man: Manipulator,
    slot: Arc<SeqLock<Measured>>,
    updates: u64,
}

/// Reads the simulated catheter's latest measurement from any thread, lock-free.
pub type MeasuredReader = SlotReader<Measured>;

impl Catheter {
    /// The catheter of `cfg`'s manipulator, and a reader of its measurements.
    pub fn new(cfg: &Config) -> (Catheter, MeasuredReader) {
        let man = Manipulator::from_config(cfg);
        let slot = Arc::new(SeqLock::new(Measured::rest(man.k, man.sec_m, man.n)));
        (Catheter { man, slot: slot.clone(), updates: 0 }, SlotReader::new(slot))
    }

    /// Measure the section for drive positions `counts` [counts], in tendon order, and publish.
    pub fn update(&mut self, counts: &[i32]) -> Measured {
        self.updates += 1;
        let m = self.man.measure(counts, self.updates);
        self.slot.write(&m);
        m
    }

    /// The rig hook ([`CatheterHook`]) that updates this catheter after every step.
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
        // Flexor (tendon 2, d = -1 mm) pulled in 1 mm: kappa > 0. The centre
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
