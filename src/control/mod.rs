//! The control layer: the pure controller step ([`step`]), the safety
//! state machine ([`safety`]), the real-time thread and its loop body ([`rt`]), loop timing
//! ([`stats`]), the telemetry snapshot ([`telemetry`]) and the load-bench probe ([`probe`]).
//! The lock-free slots between the thread and the rest of the program are [`crate::sync`].
//!
//! [`Controller`] is the API the server and the command line use: it owns the real-time
//! thread, takes commands, stop, reset and configuration swaps, and hands out telemetry,
//! all without blocking the thread. Nothing here imports tokio or axum.

pub mod feedback;
pub mod probe;
pub mod rt;
pub mod safety;
pub mod stats;
pub mod step;
pub mod tap;
pub mod telemetry;

pub use probe::Probe;
pub use rt::{ControlCore, Link, Params, Request};
pub use safety::{FaultKind, FaultList, FaultRecord, State};
pub use stats::{LoopStats, Percentiles, WaitMode};
pub use step::Command;
pub use telemetry::Telemetry;

use crate::can::CanBus;
use crate::config::{Config, ConfigError};
use crate::model::{Measured, ResolveError};
use crate::sync::SlotReader;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// Why the controller cannot start or take a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The configuration does not validate.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The model cannot be built for this configuration (e.g. resolver and design do not fit).
    #[error("cannot build the model: {0}")]
    Model(ResolveError),
    /// The change needs the drives disabled: tendon count, node ids or control rate differ;
    /// they stay enabled until shutdown, so it takes a restart with the new file.
    #[error(
        "configuration conflict: {0} cannot change while the controller runs (its drives stay enabled until \
         shutdown): restart with the new configuration file"
    )]
    Conflict(&'static str),
    /// The real-time thread could not be started.
    #[error("cannot start the control thread: {0}")]
    Thread(String),
}

pub use crate::sim::Plant;

/// The running controller: owns the real-time thread (see [`rt`]).
pub struct Controller {
    link: Arc<Link>,
    thread: Option<JoinHandle<LoopStats>>,
    config: Mutex<Config>,
    epoch_ns: u64,
}

impl Controller {
    /// Start the real-time thread for `cfg` on `bus`; telemetry `measured` is forward
    /// kinematics of the drive positions.
    pub fn start(cfg: &Config, bus: Box<dyn CanBus>) -> Result<Controller, ControlError> {
        Self::start_with(cfg, bus, None)
    }

    /// [`Controller::start`] with telemetry `measured` read from a simulated catheter.
    pub fn start_with(
        cfg: &Config,
        bus: Box<dyn CanBus>,
        measured: Option<SlotReader<Measured>>,
    ) -> Result<Controller, ControlError> {
        Self::start_on(cfg, bus, measured, None)
    }

    /// [`Controller::start_with`] with a simulated `plant` stepped after every cycle (the
    /// virtual rig's, [`crate::sim::VirtualRig::plant`]).
    pub fn start_on(
        cfg: &Config,
        bus: Box<dyn CanBus>,
        measured: Option<SlotReader<Measured>>,
        plant: Option<Plant>,
    ) -> Result<Controller, ControlError> {
        Self::start_tapped(cfg, bus, measured, plant, None)
    }

    /// [`Controller::start_on`] with a recording tap in place before the first cycle (a
    /// recorder made for it, already recording, holds every cycle).
    pub fn start_tapped(
        cfg: &Config,
        bus: Box<dyn CanBus>,
        measured: Option<SlotReader<Measured>>,
        plant: Option<Plant>,
        tap: Option<Box<tap::TapProducer>>,
    ) -> Result<Controller, ControlError> {
        let (core, link) = ControlCore::new(cfg, bus, measured)?;
        if let Some(t) = tap {
            let _ = link.tap.put_if_empty(t);
        }
        let epoch_ns =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        let thread = std::thread::Builder::new()
            .name("control-rt".into())
            .spawn(move || rt::run(core, plant))
            .map_err(|e| ControlError::Thread(e.to_string()))?;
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

    /// Post a shape sensor sample (a tracker's q at its time `t` [s]); the real-time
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
        drop(self.link.pending.replace(Box::new(rt::Pending { model, params: Params::of(&cfg) })));
        *cur = cfg;
        Ok(())
    }

    /// Where a recorder puts the producing end of its tap ([`tap::tap`]), once.
    pub fn tap_slot(&self) -> &crate::sync::BoxSlot<tap::TapProducer> {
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
