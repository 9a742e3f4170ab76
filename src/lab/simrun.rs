//! The real controller on the virtual rig in simulated time, as fast as the machine goes:
//! the control core ([`ControlCore::cycle`]) and the simulated drives and catheter step in
//! lockstep on one thread, with the cycle clock only (what `replay` does). `track` and
//! `identify` run their experiments with it: the same controller, bus protocol and plant
//! as `serve`, deterministic, and minutes of catheter time in seconds (each solve of the
//! inverse kinematics runs whole in its cycle, unless [`SimRun::set_ik_split`] splits them).

use super::LabError;
use crate::config::{CanBackend, Config};
use crate::control::safety::State;
use crate::control::telemetry::Telemetry;
use crate::control::{ControlCore, Link};
use crate::sim::{PlantStep, virtual_rig};
use crate::wire::Command;
use std::sync::Arc;

/// Re-send the current command this often, so it never times out [s].
const RESEND_S: f64 = 0.1;

/// The controller and plant of one configuration in simulated time.
pub struct SimRun {
    core: ControlCore,
    link: Arc<Link>,
    plant: PlantStep,
    period_ns: u64,
    now_ns: u64,
    command: Option<Command>,
    seq: u64,
    last_sent_ns: u64,
    /// The filter calls the inverse kinematics may make a cycle (None: each solve whole).
    ik_split: Option<usize>,
}

impl SimRun {
    /// The controller of `cfg` on its virtual rig (whatever `can.backend` says), enabled
    /// and holding at home.
    pub fn new(cfg: &Config) -> Result<SimRun, LabError> {
        let mut cfg = cfg.clone();
        cfg.can.backend = CanBackend::Virtual;
        let (bus, mut rig) = virtual_rig(&cfg, None).map_err(|e| LabError::failed("the virtual rig", e))?;
        let plant = rig.plant().ok_or_else(|| LabError::Failed("the virtual rig has no plant".into()))?;
        let (core, link) = ControlCore::new(&cfg, bus, Some(rig.measured.clone()))
            .map_err(|e| LabError::failed("the controller", e))?;
        let period_ns = 1_000_000_000 / u64::from(cfg.controller.rate_hz.max(1));
        let mut run =
            SimRun { core, link, plant, period_ns, now_ns: 0, command: None, seq: 0, last_sent_ns: 0, ik_split: None };
        // Enabling takes a few cycles of NMT, SDO and the CiA 402 state machine.
        for _ in 0..10_000 {
            run.cycle();
            if matches!(run.telemetry().state, State::Holding | State::Running) {
                return Ok(run);
            }
        }
        Err(LabError::Failed(format!("the drives did not enable: {}", run.telemetry().state.name())))
    }

    fn cycle(&mut self) {
        self.now_ns += self.period_ns;
        // A tip delta is incremental: sent once (the controller holds after the timeout).
        if let Some(c) = self.command.filter(|c| !c.is_tip_delta()) {
            if self.now_ns.saturating_sub(self.last_sent_ns) as f64 * 1e-9 >= RESEND_S {
                self.link.command(c);
                self.last_sent_ns = self.now_ns;
            }
        }
        self.core.set_ik_split(self.ik_split);
        self.core.cycle(self.now_ns);
        (self.plant)(self.now_ns);
    }

    /// The inverse kinematics makes at most `calls` filter calls a cycle, a solve going on
    /// at the next cycle where they run out (None, the default: each solve whole in its
    /// cycle). Simulated time has no wall clock for `controller.ik_budget_us`: a run here
    /// is deterministic, and this is how it splits its solves as a budget would.
    pub fn set_ik_split(&mut self, calls: Option<usize>) {
        self.ik_split = calls;
    }

    /// Command `c` from now on (re-sent so it never times out; a tip delta is sent once).
    pub fn command(&mut self, mut c: Command) {
        self.seq += 1;
        c.seq = self.seq;
        self.command = Some(c);
        self.link.command(c);
        self.last_sent_ns = self.now_ns;
    }

    /// Run for `seconds` \[s\] of simulated time.
    pub fn run(&mut self, seconds: f64) {
        let cycles = (seconds.max(0.0) * 1e9 / self.period_ns as f64).round() as u64;
        for _ in 0..cycles {
            self.cycle();
        }
    }

    /// Run until `done` holds for the latest telemetry, at most `seconds` \[s\]; true when it did.
    pub fn run_until(&mut self, seconds: f64, mut done: impl FnMut(&Telemetry) -> bool) -> bool {
        let cycles = (seconds.max(0.0) * 1e9 / self.period_ns as f64).round() as u64;
        for _ in 0..cycles {
            self.cycle();
            if done(self.core.telemetry()) {
                return true;
            }
        }
        false
    }

    /// Post a request (stop, reset, clutch) for the next cycle; false when the queue was
    /// full and it was not a safe one.
    pub fn request(&self, r: crate::control::Request) -> bool {
        self.link.request(r)
    }

    /// The latest telemetry snapshot.
    pub fn telemetry(&self) -> &Telemetry {
        self.core.telemetry()
    }

    /// Simulated time since the start \[s\].
    pub fn t(&self) -> f64 {
        self.now_ns as f64 * 1e-9
    }
}
