//! The simulated catheter: the physical section that the simulated drives
//! pull on. After every rig step it takes every drive's position actual \[counts\], measures
//! the section ([`Manipulator::measure`]: displacements, then forward kinematics honest about
//! slack) and publishes the measured
//! q, tensions and slack flags through a lock-free single slot ([`MeasuredReader`]).
//!
//! The catheter is built once from the rig's configuration and never changes: a
//! controller configuration swapped later does not change the physics. An update
//! allocates nothing.

use super::plant::{ConduitPlant, ShapeSensor};
use super::rig::CatheterHook;
use crate::config::Config;
use crate::model::{Manipulator, Measured};
use crate::sync::{SeqLock, SlotReader};
use std::sync::Arc;

/// The physics behind the catheter.
enum Physics {
    /// The model itself (no `[simulation]` non-ideality): forward kinematics with slack.
    Model(Box<Manipulator>),
    /// The imperfect plant: conduit friction and a stiffness error.
    Conduit(Box<ConduitPlant>),
}

/// The simulated catheter: drive counts -> displacements -> the plant's configuration, and
/// its shape sensor.
pub struct Catheter {
    /// The configuration's mechanics: drive counts to displacements.
    man: Manipulator,
    physics: Physics,
    sensor: ShapeSensor,
    slot: Arc<SeqLock<Measured>>,
    last: Measured,
    updates: u64,
}

/// Reads the simulated catheter's latest measurement from any thread, lock-free.
pub type MeasuredReader = SlotReader<Measured>;

impl Catheter {
    /// The catheter of `cfg`'s manipulator and `[simulation]`, and a reader of its measurements.
    pub fn new(cfg: &Config) -> (Catheter, MeasuredReader) {
        let man = Manipulator::from_config(cfg);
        let physics = if cfg.simulation.friction != 0.0 || cfg.simulation.capstan_mu != 0.0 {
            Physics::Conduit(Box::new(ConduitPlant::new(cfg)))
        } else if cfg.simulation.stiffness_error != 0.0 {
            Physics::Model(Box::new(Manipulator::from_config(&super::plant::plant_config(cfg))))
        } else {
            Physics::Model(Box::new(man.clone()))
        };
        let rest = Measured::rest(man.k, man.sec_m, man.n);
        let slot = Arc::new(SeqLock::new(rest));
        let sensor = ShapeSensor::new(cfg);
        (Catheter { man, physics, sensor, slot: slot.clone(), last: rest, updates: 0 }, SlotReader::new(slot))
    }

    /// Measure the catheter for drive positions `counts` \[counts\], in tendon order, at plant
    /// time `t` \[s\] (the sensor samples on its own clock), and publish.
    pub fn update(&mut self, counts: &[i32], t: f64) -> Measured {
        self.updates += 1;
        let sensor = self.last.sensor;
        let mut m = match &mut self.physics {
            Physics::Model(plant) => plant.measure(counts, self.updates),
            Physics::Conduit(plant) => {
                let base = self.man.measure(counts, self.updates);
                let s = plant.step(&base.displacements[..self.man.n]);
                Measured { q: s.q, tensions: s.tau_drive, slack: s.slack, ..base }
            }
        };
        m.sensor = self.sensor.sample(t, &m.q).unwrap_or(sensor);
        self.last = m;
        self.slot.write(&m);
        m
    }

    /// The rig hook ([`CatheterHook`]) that updates this catheter after every step.
    pub fn into_hook(mut self) -> CatheterHook {
        Box::new(move |counts: &[i32], t: f64| {
            self.update(counts, t);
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
        let m = cat.update(&[0, 0, 0], 0.0);
        assert!(m.q.v[0].abs() < 1e-12 && m.q.eps().abs() < 1e-12);
        // Flexor (tendon 2, d = -1 mm) pulled in 1 mm: kappa > 0. The centre
        // tendon goes slack; the extensor (d = +1 mm) lies on the neutral axis of eq. (19),
        // x_na = (Kb / Ka) / d = 1 mm, so it neither stretches nor slackens: taut at 0 N.
        let c = (1e-3 * cfg.drive_params(2).counts_per_metre()).round() as i32;
        let m = cat.update(&[0, 0, c], 0.001);
        assert!(m.q.v[0] > 0.0, "{m:?}");
        assert_eq!(m.tensions[0], 0.0);
        assert_eq!(m.slack(), &[false, true, false]);
        assert_eq!(reader.read(), m);
        assert_eq!(m.sensor.seq, 1, "the sensor's first sample");
    }
}
