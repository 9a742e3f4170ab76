//! The loop body's part in the bring-up of the drives: it hands each drive's boot-up and
//! SDO answers to its [`DriveBringUp`](crate::control::bringup::DriveBringUp), polls
//! their timeouts, and gives the safety machine the drives once every one is brought up;
//! it publishes what `GET /api/drives` shows. Nothing here allocates.

use super::ControlCore;
use crate::can::CanFrame;
use crate::control::bringup::{DriveBringUp, DrivesReport, Outcome};
use crate::control::safety::{BringUp, Detail, FaultKind};
use crate::control::tap::EventKind;

impl ControlCore {
    /// A frame for the bring-up of the drive it comes from (its boot-up, its SDO answers).
    pub(super) fn bring_frame(&mut self, f: &CanFrame, now_ns: u64) {
        let node = (f.id & 0x7F) as u8;
        let Some(i) = self.nodes[..self.n].iter().position(|&x| x == node) else { return };
        let mut out = Outbox::default();
        self.bring[i].on_frame(f, &self.plans[i], now_ns, &mut |g| out.push(g));
        self.flush(&out);
    }

    fn flush(&mut self, out: &Outbox) {
        for f in out.frames() {
            if !self.send(f) {
                break;
            }
        }
    }

    /// The bring-up of the drives while the machine waits in init: begun on entering init,
    /// polled for timeouts, and when every drive is done, handed to the safety machine;
    /// a drive refused is `enable_failed` with the step that refused it.
    pub(super) fn drive_bring_up(&mut self, now_ns: u64, seq: u64) {
        if !self.safety.bringing_up() {
            self.bringing = false;
            return;
        }
        if !self.bringing {
            self.bringing = true;
            for i in 0..self.n {
                let mut out = Outbox::default();
                self.bring[i].start(&self.plans[i], now_ns, &mut |g| out.push(g));
                self.flush(&out);
            }
        }
        let mut done = true;
        for i in 0..self.n {
            let mut out = Outbox::default();
            self.bring[i].poll(&self.plans[i], now_ns, &mut |g| out.push(g));
            self.flush(&out);
            match self.bring[i].outcome() {
                Outcome::Done => {}
                Outcome::Failed(why) => {
                    done = false;
                    let (node, code) = (self.nodes[i], why.code());
                    self.safety.raise_with(FaultKind::EnableFailed, node, code, Detail::BringUp(why), seq, now_ns);
                }
                Outcome::Working | Outcome::Idle => done = false,
            }
        }
        if done {
            // With `homing = "offset"`, the pose at the first enable is the straight pose:
            // each offset is the position there less the counts of the straight pose's
            // displacement, so a straight command moves nothing. (A drive brought up again
            // after a reboot keeps its offset: its pose then is no straight pose.)
            let straight =
                (self.homing_from_position.iter().any(|&h| h) && !self.homed).then(|| self.straight_displacements());
            self.homed = true;
            for i in 0..self.n {
                let (sw, pos) = (self.bring[i].statusword, self.bring[i].position);
                if !self.safety.drive(i).ready {
                    if let (Some(y), true) = (&straight, self.homing_from_position[i]) {
                        self.model.man.homing[i] = 0;
                        let c = self.model.man.try_count(i, y[i]).unwrap_or(0);
                        self.model.man.homing[i] = pos.saturating_sub(c);
                    }
                    self.safety.brought_up(i, sw, pos, now_ns);
                    let (node, identity, homing_offset) =
                        (self.nodes[i], self.bring[i].identity, self.model.man.homing[i]);
                    if let Some(tap) = self.tap.as_deref_mut() {
                        tap.event(seq, EventKind::DriveUp { node, identity, position: pos, homing_offset });
                    }
                }
            }
        }
    }

    /// The displacement of each tendon in the straight pose (the command of no curvature at
    /// the default strain) \[m\]; zero where the model cannot resolve it.
    fn straight_displacements(&mut self) -> [f64; crate::model::N_MAX] {
        let q = self.model.q_des([0.0, 0.0], None);
        let mut y = [0.0; crate::model::N_MAX];
        if let Ok(s) = self.model.solve(&q) {
            for (o, v) in y.iter_mut().zip(s.displacements.iter()) {
                *o = *v;
            }
        }
        y
    }

    /// Publish every drive's bring-up, identity and NMT state when any of it changed
    /// (checked every 16 ms or every cycle when slower: a copy of a fixed array, no
    /// allocation), so `GET /api/drives` is never older than the telemetry beside it by
    /// more than that.
    pub(super) fn publish_drives(&mut self) {
        let every = u64::from((self.params.rate_hz / 64).max(1));
        if self.seq % every != 1 % every {
            return;
        }
        let mut r = DrivesReport { n: self.n, ..DrivesReport::default() };
        for i in 0..self.n {
            let b = &self.bring[i];
            let d = &mut r.drives[i];
            d.node = self.nodes[i];
            d.outcome = b.outcome();
            d.step = b.step() as u16;
            d.identity = b.identity;
            d.nmt = self.safety.drive(i).nmt;
            d.homing_offset = self.model.man.homing[i];
            d.position_at_bring_up = b.position;
        }
        if r != self.report {
            self.report = r;
            self.link.drives.write(&r);
        }
    }

    /// The bring-up of each drive as it stands (identity, step, outcome), tendon order.
    pub fn bring_ups(&self) -> &[DriveBringUp] {
        &self.bring[..self.n]
    }

    /// The safety machine's enabling and shutdown steps; which frames they ask for this
    /// cycle: (NMT start, the SDO of the mode of operation). A drive set enabled now has
    /// its targets rebased on where it is.
    pub(super) fn bring_up(&mut self, now_ns: u64, seq: u64) -> (bool, bool) {
        let (mut nmt, mut sdo) = (false, false);
        let enabled_now = self.safety.advance(now_ns, seq, |r| match r {
            BringUp::NmtStart => nmt = true,
            BringUp::SdoCsp => sdo = true,
        });
        if enabled_now {
            let a = self.actual();
            self.step.rebase(&self.model, &a[..self.n]);
            self.fb.clear();
            self.q_goal = None;
            if self.was_fault {
                // After a fault only a command sent after the reset moves the catheter.
                self.ignore_upto = self.seen_version;
                self.was_fault = false;
            }
        }
        (nmt, sdo)
    }
}

/// Frames a bring-up step wants sent, held until its borrow of the core ends (a fixed
/// array: no allocation).
#[derive(Default)]
struct Outbox {
    frames: [CanFrame; 4],
    len: usize,
}

impl Outbox {
    fn push(&mut self, f: CanFrame) {
        if self.len < self.frames.len() {
            self.frames[self.len] = f;
            self.len += 1;
        }
    }

    fn frames(&self) -> &[CanFrame] {
        &self.frames[..self.len]
    }
}
