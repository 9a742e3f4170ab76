//! [`Controller`]: the API the server and the command line use. It owns the real-time
//! thread, takes commands, stop, reset and configuration swaps, and hands out telemetry,
//! all without blocking the thread.

use super::core::ControlCore;
use super::error::ControlError;
use super::link::{Link, Pending};
use super::params::Params;
use super::probe::Probe;
use super::realtime;
use super::request::Request;
use super::stats::{LoopStats, WaitMode};
use super::step::Command;
use super::tap::TapProducer;
use super::telemetry::Telemetry;
use crate::can::CanBus;
use crate::config::Config;
use crate::model::Measured;
use crate::sim::PlantStep;
use crate::sync::{BoxSlot, SlotReader};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// What a controller starts with besides its configuration and bus; the default is none
/// of them (telemetry's `measured` is then forward kinematics of the drive positions).
#[derive(Default)]
pub struct StartOptions {
    /// Telemetry's `measured`, read from a simulated catheter.
    pub measured: Option<SlotReader<Measured>>,
    /// A simulated plant stepped after every cycle on the same clock (the virtual rig's,
    /// [`crate::sim::VirtualRig::plant`]).
    pub plant: Option<PlantStep>,
    /// A recording tap in place before the first cycle (a recorder made for it, already
    /// recording, holds every cycle).
    pub tap: Option<Box<TapProducer>>,
}

/// The running controller: owns the real-time thread, which runs the loop body
/// ([`ControlCore`]) on absolute deadlines ([`realtime`]).
pub struct Controller {
    link: Arc<Link>,
    thread: Option<JoinHandle<LoopStats>>,
    config: Mutex<Config>,
    epoch_ns: u64,
}

impl Controller {
    /// Start the real-time thread for `cfg` on `bus`, with what `options` adds.
    pub fn start(cfg: &Config, bus: Box<dyn CanBus>, options: StartOptions) -> Result<Controller, ControlError> {
        let StartOptions { measured, plant, tap } = options;
        let (core, link) = ControlCore::new(cfg, bus, measured)?;
        if let Some(t) = tap {
            let _ = link.tap.put_if_empty(t);
        }
        let wall_ns =
            || std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        // The wall clock at the cycle clock's zero, read by the thread itself: its real-time
        // set-up (locking memory) takes milliseconds after the spawn.
        let (epoch_tx, epoch_rx) = std::sync::mpsc::sync_channel(1);
        let spawned_ns = wall_ns();
        let thread = std::thread::Builder::new()
            .name("control-rt".into())
            .spawn(move || run(core, plant, epoch_tx))
            .map_err(|e| ControlError::Thread(e.to_string()))?;
        let epoch_ns = epoch_rx.recv_timeout(std::time::Duration::from_secs(5)).unwrap_or(spawned_ns);
        Ok(Controller { link, thread: Some(thread), config: Mutex::new(cfg.clone()), epoch_ns })
    }

    /// Post a command; the latest wins.
    pub fn command(&self, c: Command) {
        self.link.command(c);
    }

    /// The operator's clutch out (`engaged` false: tip deltas move nothing, the target
    /// follows the tip) or in.
    /// Requests apply in the order posted; false (nothing changed) only for a clutch in
    /// that found the request queue full.
    pub fn clutch(&self, engaged: bool) -> bool {
        self.link.request(if engaged { Request::ClutchIn } else { Request::ClutchOut })
    }

    /// Post a shape sensor sample (a tracker's q at its time `t` \[s\]); the real-time
    /// thread's gate accepts or rejects it.
    /// `session` names the sender: each sender's `t` must increase.
    pub fn sensor(&self, q: crate::model::Q, t: f64, session: u64) {
        self.link.post_sensor(q, t, session);
    }

    /// Drop tracker `session`: its samples are ignored and its correction taken away.
    pub fn drop_sensor(&self, session: u64) {
        self.link.drop_sensor(session);
    }

    /// Stop: hold the current targets; the next command after this one resumes.
    pub fn stop(&self) {
        self.link.request(Request::Stop);
    }

    /// Clear a fault: fault reset, re-enable, then hold (ignored unless in `fault`).
    /// False (nothing changed) when the request queue was full.
    pub fn reset(&self) -> bool {
        self.link.request(Request::Reset)
    }

    /// The latest telemetry snapshot.
    pub fn telemetry(&self) -> Telemetry {
        self.link.telemetry()
    }

    /// Every drive's bring-up, identity and NMT state, as last published.
    pub fn drives(&self) -> super::bringup::DrivesReport {
        self.link.drives.read()
    }

    /// The configuration last accepted.
    pub fn config(&self) -> Config {
        self.config.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Swap in `cfg` at the next cycle boundary. The tendon count, node ids and control
    /// rate cannot change while the controller runs ([`ControlError::Conflict`]); the
    /// targets never jump: they are re-anchored where they are and move at the rate limit.
    pub fn swap_config(&self, cfg: Config) -> Result<(), ControlError> {
        cfg.validate()?;
        let mut cur = self.config.lock().unwrap_or_else(|e| e.into_inner());
        if cfg.n_tendons() != cur.n_tendons() {
            return Err(ControlError::Conflict("the number of tendons"));
        }
        if cfg.manipulator.tendons.iter().zip(&cur.manipulator.tendons).any(|(a, b)| a.node_id != b.node_id) {
            return Err(ControlError::Conflict("the drives' node ids"));
        }
        if cfg.controller.rate_hz != cur.controller.rate_hz {
            return Err(ControlError::Conflict("controller.rate_hz"));
        }
        if cfg.shape() != cur.shape() {
            return Err(ControlError::Conflict(
                "the sections (their number, where each tendon ends) or planar/spatial",
            ));
        }
        let model = crate::model::Model::from_config(&cfg, None).map_err(ControlError::Model)?;
        drop(self.link.retired.take());
        drop(self.link.pending.replace(Box::new(Pending { model, params: Params::of(&cfg) })));
        *cur = cfg;
        Ok(())
    }

    /// Where a recorder puts the producing end of its tap ([`super::tap::tap`]), once.
    pub fn tap_slot(&self) -> &BoxSlot<TapProducer> {
        &self.link.tap
    }

    /// The wall clock [ns since the Unix epoch] when the loop's cycle clock was 0 (within
    /// the thread's start-up).
    pub fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    /// Attach a measurement [`Probe`] (load benches); false if one is already attached.
    pub fn attach_probe(&self, probe: Arc<Probe>) -> bool {
        self.link.probe.set(probe).is_ok()
    }

    /// Loop timing: jitter, compute and overrun figures, frames sent and received.
    pub fn loop_stats(&self) -> LoopStats {
        self.telemetry().loop_stats
    }

    /// Hold, disable the drives (0x06, then 0x00), and join the thread.
    pub fn shutdown(self) {
        self.finish();
    }

    /// [`Controller::shutdown`], returning the final loop statistics.
    pub fn finish(mut self) -> LoopStats {
        self.join().unwrap_or_default()
    }

    fn join(&mut self) -> Option<LoopStats> {
        let t = self.thread.take()?;
        self.link.request(Request::Shutdown);
        let stats = t.join().ok();
        drop(self.link.retired.take());
        stats
    }
}

impl Drop for Controller {
    fn drop(&mut self) {
        self.join();
    }
}

/// The real-time thread: run `core` on absolute deadlines until shutdown finishes, the
/// `plant` (if any) stepped after each cycle with the same clock; returns the final stats.
/// The wall clock at the cycle clock's zero goes to `epoch` once.
fn run(mut core: ControlCore, mut plant: Option<PlantStep>, epoch: std::sync::mpsc::SyncSender<u64>) -> LoopStats {
    use realtime::{monotonic_ns, wait_for};
    core.granted(realtime::setup_realtime_thread());
    let t0 = monotonic_ns();
    let _ = epoch.try_send(
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64),
    );
    let mut deadline = t0 + core.params().period_ns;
    loop {
        let margin = core.params().spin_margin_ns;
        core.set_wait_mode(if margin == 0 { WaitMode::Sleep } else { WaitMode::Spin });
        let wake = wait_for(deadline, margin);
        core.cycle(deadline - t0);
        if let Some(p) = plant.as_mut() {
            p(deadline - t0);
        }
        let end = monotonic_ns();
        let period = core.params().period_ns;
        let next = deadline + period;
        core.record_timing(wake.saturating_sub(deadline), end.saturating_sub(wake), end > next);
        if let Some(p) = core.probe() {
            p.cycle(wake.saturating_sub(deadline), end > next);
        }
        if core.finished() {
            break;
        }
        deadline = next;
        while deadline <= end {
            deadline += period;
            core.skipped_cycle();
        }
    }
    core.loop_stats()
}
