//! [`FakeControl`], the in-process stand-in for the real-time controller that the server's
//! own tests run against. Built for the crate's tests and with the `test-util` feature
//! (which the integration tests enable); never part of the binary.

use super::control_port::{ControlPort, LoopMetrics, SwapError};
use crate::config::Config;
use crate::model::{Model, Solution};
use crate::wire::{Command, FaultJson, ForwardOutput, LoopJson, QJson, SensorJson, TelemetryJson};
use serde_json::Value;
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FakeState {
    Holding,
    Running,
    Fault,
}

struct FakeInner {
    cfg: Config,
    model: Model,
    state: FakeState,
    last_command: Option<Instant>,
    solution: Solution,
    seq: u64,
    commands: Vec<Command>,
    stops: u64,
    resets: u64,
    /// Each raised fault: its name, drive node id, code and the cycle it was raised in.
    faults: Vec<(&'static str, u8, u32, u64)>,
    fault_count: u64,
    swaps: u64,
}

impl FakeInner {
    /// Running -> holding once no command arrived for `command_timeout_ms`.
    fn update(&mut self) {
        if self.state == FakeState::Running {
            let timeout = Duration::from_millis(u64::from(self.cfg.controller.command_timeout_ms));
            if self.last_command.is_none_or(|t| t.elapsed() >= timeout) {
                self.state = FakeState::Holding;
            }
        }
    }
}

/// The in-process stand-in for the real-time controller, used by the server's own tests
/// (with the `test-util` feature, the integration tests' too).
///
/// It records every command, stop and reset; keeps the safety state machine (holding until
/// a command; running while commands arrive within `command_timeout_ms`; holding on stop or
/// timeout; fault until reset); and produces telemetry whose tensions, displacements and
/// counts are the [`Model`]'s solution of the last command, so they equal `solve`'s. Before
/// the first command it holds the straight pose, `kappa = 0` at the default strain. Its
/// drives count as always enabled, so [`ControlPort::swap_config`] refuses a change of
/// tendon count, node ids or `rate_hz` with [`SwapError::Conflict`].
pub struct FakeControl {
    inner: Mutex<FakeInner>,
    start: Instant,
}

impl FakeControl {
    /// A fake controller for a validated configuration.
    pub fn new(cfg: &Config) -> Result<FakeControl, SwapError> {
        let mut model = Model::from_config(cfg, None).map_err(|e| SwapError::Invalid(e.to_string()))?;
        let q0 = model.q_des([0.0, 0.0], None);
        let solution = model.solve(&q0).map_err(|e| SwapError::Invalid(e.to_string()))?;
        Ok(FakeControl {
            inner: Mutex::new(FakeInner {
                cfg: cfg.clone(),
                model,
                state: FakeState::Holding,
                last_command: None,
                solution,
                seq: 0,
                commands: Vec::new(),
                stops: 0,
                resets: 0,
                faults: Vec::new(),
                fault_count: 0,
                swaps: 0,
            }),
            start: Instant::now(),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FakeInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Every command received, in order.
    pub fn commands(&self) -> Vec<Command> {
        self.lock().commands.clone()
    }

    /// Number of commands received.
    pub fn command_count(&self) -> usize {
        self.lock().commands.len()
    }

    /// Number of stops received.
    pub fn stop_count(&self) -> u64 {
        self.lock().stops
    }

    /// Number of resets received.
    pub fn reset_count(&self) -> u64 {
        self.lock().resets
    }

    /// Number of configurations swapped in.
    pub fn swap_count(&self) -> u64 {
        self.lock().swaps
    }

    /// Raise the fault `name` (`emcy`, `following_error`, ...) of drive `node` with `code`,
    /// as the drive would: the state becomes `fault` until a reset.
    pub fn inject_fault(&self, name: &'static str, node: u8, code: u32) {
        let mut g = self.lock();
        g.state = FakeState::Fault;
        let seq = g.seq;
        g.faults.push((name, node, code, seq));
        g.fault_count += 1;
    }
}

impl ControlPort for FakeControl {
    fn command(&self, c: Command) {
        let seq = c.seq;
        let mut g = self.lock();
        g.commands.push(c);
        if g.state == FakeState::Fault {
            return; // a fault holds until reset, whatever the operator sends
        }
        let q_des = c.q_des(&g.model);
        if let Ok(s) = g.model.solve(&q_des) {
            g.solution = s; // a command the resolver cannot take keeps the last solution, as a hold
        }
        g.seq = seq;
        g.last_command = Some(Instant::now());
        g.state = FakeState::Running;
    }

    fn stop(&self) {
        let mut g = self.lock();
        g.stops += 1;
        if g.state == FakeState::Running {
            g.state = FakeState::Holding;
        }
    }

    fn reset(&self) {
        let mut g = self.lock();
        g.resets += 1;
        if g.state == FakeState::Fault {
            g.state = FakeState::Holding;
            g.faults.clear();
        }
    }

    fn telemetry_json(&self) -> Value {
        let mut g = self.lock();
        g.update();
        let s = g.solution;
        let n = g.cfg.n_tendons();
        let fwd = g.model.man.forward(&s.displacements);
        let msg = TelemetryJson {
            kind: "telemetry",
            t: self.start.elapsed().as_secs_f64(),
            seq: g.seq,
            state: state_name(g.state),
            q_des: QJson::from(&s.q_des),
            q: QJson::from(&s.q),
            clipped: s.reasons.any(),
            tensions: &s.tensions[..],
            displacements: &s.displacements[..],
            counts_cmd: s.counts(),
            counts_actual: s.counts(),
            homing_offsets: &[0; crate::model::N_MAX][..n],
            measured: ForwardOutput { q: QJson::from(&fwd.q), tensions: &fwd.tensions[..], slack: &fwd.slack[..n] },
            faults: g
                .faults
                .iter()
                .map(|&(name, node, code, seq)| FaultJson {
                    name,
                    node,
                    tendon: g.cfg.manipulator.tendons.iter().find(|t| t.node_id == node).map(|t| t.name.as_str()),
                    code,
                    seq,
                    message: format!("node {node}: {name} (injected by the test double)"),
                    kind: None,
                })
                .collect::<Vec<_>>(),
            command_error: None,
            loop_: LoopJson { rate_hz: g.cfg.controller.rate_hz, jitter_p99_us: 0.0, overruns: 0 },
            feedback: g.cfg.controller.feedback.name(),
            q_correction: None,
            sensor: SensorJson {
                state: "none",
                source: None,
                q: None,
                accepted: 0,
                rejected: 0,
                at_limit: false,
                address: None,
            },
            clip: s.reasons.names().collect(),
            tip: crate::model::tip(&g.model.man, &s.q),
            tip_target: None,
            tip_measured: crate::model::tip(&g.model.man, &fwd.q),
            clutch: "engaged",
            tip_clipped: 0,
            ik_calls: 0,
            ik_solving: false,
            lease: None,
            recording: None,
        };
        serde_json::to_value(msg).expect("telemetry serialises")
    }

    fn state(&self) -> &'static str {
        let mut g = self.lock();
        g.update();
        state_name(g.state)
    }

    fn swap_config(&self, cfg: Config) -> Result<(), SwapError> {
        let mut g = self.lock();
        let old = &g.cfg;
        if cfg.n_tendons() != old.n_tendons() {
            return Err(SwapError::Conflict(format!(
                "the tendon count cannot change while the drives are enabled ({} -> {}){RESTART}",
                old.n_tendons(),
                cfg.n_tendons()
            )));
        }
        let ids = |c: &Config| c.manipulator.tendons.iter().map(|t| t.node_id).collect::<Vec<_>>();
        if ids(&cfg) != ids(old) {
            return Err(SwapError::Conflict(format!("node ids cannot change while the drives are enabled{RESTART}")));
        }
        if cfg.shape() != old.shape() {
            return Err(SwapError::Conflict(format!(
                "the sections (their number, where each tendon ends) and planar/spatial cannot change while the \
                 drives are enabled: the operator's commands would change shape{RESTART}"
            )));
        }
        if cfg.controller.rate_hz != old.controller.rate_hz {
            return Err(SwapError::Conflict(format!(
                "controller.rate_hz cannot change while the drives are enabled ({} -> {} Hz){RESTART}",
                old.controller.rate_hz, cfg.controller.rate_hz
            )));
        }
        let mut model = Model::from_config(&cfg, None).map_err(|e| SwapError::Invalid(e.to_string()))?;
        let q_des = model.q_des(g.solution.q_des.kappa(), Some(g.solution.q_des.eps()));
        let solution = model.solve(&q_des).map_err(|e| SwapError::Invalid(e.to_string()))?;
        g.model = model;
        g.solution = solution;
        g.cfg = cfg;
        g.swaps += 1;
        Ok(())
    }

    fn metrics(&self) -> LoopMetrics {
        let g = self.lock();
        LoopMetrics { rate_hz: g.cfg.controller.rate_hz, faults: g.fault_count, ..LoopMetrics::default() }
    }
}

/// What a swap refused for enabled drives tells the user to do (the drives stay enabled
/// until the server shuts down; no request disables them).
const RESTART: &str =
    ", and they stay enabled until the server shuts down: restart the server with the new configuration file";

fn state_name(s: FakeState) -> &'static str {
    match s {
        FakeState::Holding => "holding",
        FakeState::Running => "running",
        FakeState::Fault => "fault",
    }
}
