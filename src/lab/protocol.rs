//! The identification protocol of the paper (Section II-C, Fig. 6) on the simulated plant:
//! what `identify` runs without `--data`.
//!
//! Through the real controller and virtual bus ([`SimRun`], simulated time), with
//! tendon-space commands: one tendon (the first) pulled, the others let out slack. For each
//! articulating length (60, 70, 80 mm: the section's bending length) and each bend angle
//! (90, 180, 270 degrees), the angle is approached twice:
//! - in **flexion**: from straight, the tendon pulled in small steps until the shape
//!   sensor's bend angle reaches the target;
//! - in **extension**: pulled 30 degrees past it, then let out in small steps until the
//!   angle comes back down to it.
//!
//! At each set point the drive-side tension (the plant's `measured.tensions`) and the
//! sensor's kappa (along the tendon's bend direction) and eps are averaged over half a
//! second. The paper set the angle by eye against a grid; here the sensor does, with its
//! noise.

use super::LabError;
use super::identify::{Direction, Point};
use super::simrun::SimRun;
use crate::config::Config;
use crate::wire::Command;

/// The paper's articulating lengths \[m\].
pub const LENGTHS: [f64; 3] = [0.060, 0.070, 0.080];
/// The paper's bend angles \[deg\].
pub const ANGLES_DEG: [f64; 3] = [90.0, 180.0, 270.0];
/// How far the slack tendons are let out [m].
const SLACK: f64 = 3e-3;
/// The step of the pulled tendon's displacement near the set point [m].
const STEP: f64 = 25e-6;
/// Time each step is held before the sensor is read [s].
const STEP_HOLD_S: f64 = 0.06;
/// Time the set point is held before averaging, and the averaging window [s].
const SETTLE_S: f64 = 0.3;
const AVERAGE_S: f64 = 0.5;
/// The extension approach starts this far past the target [deg].
const OVERSHOOT_DEG: f64 = 30.0;
/// Coarse steps (this many fine ones) bring the angle to within [`NEAR_DEG`] of a target.
const COARSE: f64 = 20.0;
const NEAR_DEG: f64 = 15.0;

/// One experiment's rig: the controller on the plant of one articulating length.
struct Bench {
    run: SimRun,
    n: usize,
    /// Unit vector of the bend the pulled tendon makes (toward it: -position / |position|).
    dir: [f64; 2],
    length: f64,
}

impl Bench {
    fn displacements(&mut self, y0: f64) {
        let mut y = [-SLACK; crate::model::N_MAX];
        y[0] = y0;
        self.run.command(Command::displacements(&y[..self.n], 0));
    }

    /// The sensed bend angle [rad] along the pulled tendon's direction.
    fn angle(&self) -> f64 {
        let q = self.run.telemetry().sensor_q;
        let k = q.kappa();
        (k[0] * self.dir[0] + k[1] * self.dir[1]) * self.length
    }

    /// Hold, then average tension, kappa and eps over the window.
    fn sample(&mut self, direction: Direction, moment_arm: f64) -> Result<Point, LabError> {
        self.run.run(SETTLE_S);
        let (mut t, mut k, mut e, mut n) = (0.0, 0.0, 0.0, 0u32);
        let mut last_seq = 0;
        let cycles = AVERAGE_S / 0.001;
        for _ in 0..cycles as usize {
            self.run.run(0.001);
            let tel = self.run.telemetry();
            let s = tel.measured.sensor;
            if s.seq != last_seq {
                last_seq = s.seq;
                let kv = s.q.kappa();
                k += kv[0] * self.dir[0] + kv[1] * self.dir[1];
                e += s.q.eps();
                t += tel.measured.tensions[0];
                n += 1;
            }
        }
        if n == 0 {
            return Err(LabError::Failed("identify: the shape sensor gave no sample".into()));
        }
        let n = f64::from(n);
        Ok(Point { direction, tension: t / n, moment_arm, kappa: k / n, eps: e / n })
    }
}

/// The protocol's points on the simulated plant of `cfg` (one section; its first tendon
/// pulled), for [`super::identify::fit`].
pub fn identify_on_plant(cfg: &Config) -> Result<Vec<Point>, LabError> {
    if !cfg.manipulator.sections.is_empty() {
        return Err(LabError::Input(
            "identify runs the paper's single-section protocol: give a one-section design, or --data FILE.csv".into(),
        ));
    }
    let p = match cfg.manipulator.tendons[0].position {
        crate::config::Position::Planar(d) => [d, 0.0],
        crate::config::Position::Spatial(xy) => xy,
    };
    let moment_arm = p[0].hypot(p[1]);
    if moment_arm <= 0.0 {
        return Err(LabError::Input(
            "identify pulls the first tendon: it must sit off the centre (manipulator.tendons[0].position)".into(),
        ));
    }
    let dir = [-p[0] / moment_arm, -p[1] / moment_arm];
    let mut points = Vec::new();
    for &length in &LENGTHS {
        let mut c = cfg.clone();
        c.manipulator.bending_length = Some(length);
        c.validate().map_err(|e| LabError::Input(format!("identify at a {} mm length: {e}", length * 1e3)))?;
        let mut bench = Bench { run: SimRun::new(&c)?, n: c.n_tendons(), dir, length };
        for &deg in &ANGLES_DEG {
            let target = deg.to_radians();
            // Flexion: from straight, pull in until the angle reaches the target.
            bench.displacements(0.0);
            bench.run.run(1.0);
            let near = NEAR_DEG.to_radians();
            let y = approach(&mut bench, 0.0, |a| a >= target - near, COARSE * STEP)?;
            let y = approach(&mut bench, y, |a| a >= target, STEP)?;
            points.push(bench.sample(Direction::Flex, moment_arm)?);
            // Extension: past the target, then let out until the angle comes back to it.
            let over = target + OVERSHOOT_DEG.to_radians();
            let y = approach(&mut bench, y, |a| a >= over, COARSE * STEP)?;
            let y = approach(&mut bench, y, |a| a <= target + near, -COARSE * STEP)?;
            approach(&mut bench, y, |a| a <= target, -STEP)?;
            points.push(bench.sample(Direction::Extend, moment_arm)?);
        }
    }
    Ok(points)
}

/// Step the pulled tendon from `y` by `step` [m] at a time until `reached(angle)`; the
/// displacement where it did. Fails past the travel a 40 mm pull allows.
fn approach(bench: &mut Bench, mut y: f64, reached: impl Fn(f64) -> bool, step: f64) -> Result<f64, LabError> {
    for _ in 0..(0.04 / step.abs()) as usize {
        bench.displacements(y);
        bench.run.run(STEP_HOLD_S);
        if let Some((_, e)) = bench.run.telemetry().command_error {
            return Err(LabError::Failed(format!("identify: at {:.2} mm of tendon: {e}", y * 1e3)));
        }
        if reached(bench.angle()) {
            return Ok(y);
        }
        y += step;
    }
    Err(LabError::Failed(format!(
        "identify: the bend angle did not reach its set point within 40 mm of tendon (at {:.1} deg)",
        bench.angle().to_degrees()
    )))
}
