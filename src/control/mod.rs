//! The control layer (SPEC sections 7, 8): the pure controller step ([`step`]), the safety
//! state machine ([`safety`]), the real-time thread and its loop body ([`rt`]), the
//! lock-free slots between them and the rest of the program ([`slot`]), loop timing
//! ([`stats`]) and the telemetry snapshot ([`telemetry`]).
//!
//! [`Controller`] is the API the server and the command line use: it owns the real-time
//! thread, takes commands, stop, reset and configuration swaps, and hands out telemetry,
//! all without blocking the thread. [`virtual_bench`] builds the simulated drives and
//! catheter on a virtual bus; [`bench_loop`] and [`play`] back the `bench loop` and `play`
//! subcommands. Nothing here imports tokio or axum.

pub mod probe;
pub mod rt;
pub mod safety;
pub mod slot;
pub mod stats;
pub mod step;
pub mod telemetry;

pub use probe::Probe;
pub use rt::{ControlCore, Link, Params};
pub use safety::{FaultKind, FaultList, FaultRecord, State};
pub use stats::{LoopStats, Percentiles, WaitMode};
pub use step::Command;
pub use telemetry::Telemetry;

use crate::can::catheter::{Catheter, MeasuredReader};
use crate::can::{CanBus, LoggedBus, NodeControl, SimHandle, VirtualBus, sim};
use crate::config::{Config, ConfigError};
use crate::model::ResolveError;
use serde_json::{Value, json};
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Why the controller cannot start or take a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The configuration does not validate.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The model cannot be built for this configuration (e.g. resolver and design do not fit).
    #[error("cannot build the model: {0}")]
    Model(ResolveError),
    /// The change needs the drives disabled: tendon count, node ids or control rate differ.
    #[error("configuration conflict: {0} cannot change while the controller runs")]
    Conflict(&'static str),
    /// The real-time thread could not be started.
    #[error("cannot start the control thread: {0}")]
    Thread(String),
}

/// The running controller: owns the real-time thread (see [`rt`]).
pub struct Controller {
    link: Arc<Link>,
    thread: Option<JoinHandle<LoopStats>>,
    config: Mutex<Config>,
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
        measured: Option<MeasuredReader>,
    ) -> Result<Controller, ControlError> {
        let (core, link) = ControlCore::new(cfg, bus, measured)?;
        let thread = std::thread::Builder::new()
            .name("control-rt".into())
            .spawn(move || rt::run(core))
            .map_err(|e| ControlError::Thread(e.to_string()))?;
        Ok(Controller { link, thread: Some(thread), config: Mutex::new(cfg.clone()) })
    }

    /// Post a command; the latest wins.
    pub fn command(&self, c: Command) {
        self.link.command(c);
    }

    /// Stop: hold the current targets; the next command after this one resumes.
    pub fn stop(&self) {
        self.link.request(rt::REQ_STOP);
    }

    /// Clear a fault: fault reset, re-enable, then hold (ignored unless in `fault`).
    pub fn reset(&self) {
        self.link.request(rt::REQ_RESET);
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
        let model = crate::model::Model::from_config(&cfg, None).map_err(ControlError::Model)?;
        drop(self.link.retired.take());
        drop(self.link.pending.replace(Box::new(rt::Pending { model, params: Params::of(&cfg) })));
        *cur = cfg;
        Ok(())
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
        self.link.request(rt::REQ_SHUTDOWN);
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

/// The simulated bench behind a [`virtual_bench`] bus; dropping it stops the simulated drives.
pub struct SimBenchHandle {
    /// Fault injection into the simulated drives, and their positions.
    pub sim: SimHandle,
    /// Fault injection into the controller's own bus node (e.g. `fail_send`).
    pub control: NodeControl,
    /// The simulated catheter's measurements.
    pub measured: MeasuredReader,
    /// The bus itself: attach more nodes (a sniffer) before starting the controller.
    pub bus: VirtualBus,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for SimBenchHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The virtual bench of `cfg`: a [`VirtualBus`] with the simulated drives and catheter on
/// their own thread, and the controller's node (wrapped in a candump `-L` [`LoggedBus`]
/// writing to `log` when given). Fails only when the log file cannot be created.
pub fn virtual_bench(cfg: &Config, log: Option<&Path>) -> std::io::Result<(Box<dyn CanBus>, SimBenchHandle)> {
    let bus = VirtualBus::new();
    // The controller's node first, so it hears the drives' boot-up.
    let node = bus.node();
    let control = node.control();
    let boxed: Box<dyn CanBus> = match log {
        Some(p) => Box::new(LoggedBus::create(node, p, "vcan0")?),
        None => Box::new(node),
    };
    let (catheter, measured) = Catheter::new(cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (thread, sim) = sim::spawn_with(cfg, bus.node(), stop.clone(), Some(catheter.into_hook()));
    Ok((boxed, SimBenchHandle { sim, control, measured, bus, stop, thread: Some(thread) }))
}

/// `bench loop`: the controller on the virtual bench for `seconds` [s], commanded along a
/// slow curvature sweep; one JSON object of loop figures.
pub fn bench_loop(cfg: &Config, seconds: f64) -> Value {
    let run = || -> Result<(LoopStats, u64), String> {
        let (bus, bench) = virtual_bench(cfg, None).map_err(|e| e.to_string())?;
        let ctl = Controller::start_with(cfg, bus, Some(bench.measured.clone())).map_err(|e| e.to_string())?;
        let t0 = Instant::now();
        let mut seq = 0;
        while t0.elapsed().as_secs_f64() < seconds {
            let t = t0.elapsed().as_secs_f64();
            seq += 1;
            let k = 0.5 * cfg.controller.max_curvature * (0.5 * t).sin();
            ctl.command(Command { kappa: [k, 0.0], eps: None, seq });
            std::thread::sleep(Duration::from_millis(20));
        }
        let faults = ctl.telemetry().faults.as_slice().len() as u64;
        Ok((ctl.finish(), faults))
    };
    match run() {
        Ok((s, faults)) => json!({
            "rate_hz": s.rate_hz,
            "cycles": s.cycles,
            "overruns": s.overruns,
            "jitter_us": {"p50": s.jitter.p50, "p99": s.jitter.p99, "p999": s.jitter.p999, "max": s.jitter.max},
            "compute_us": {"p50": s.compute.p50, "p99": s.compute.p99, "max": s.compute.max},
            "mode": s.mode.name(),
            "sched_fifo": s.sched_fifo,
            "mlockall": s.mlockall,
            "frames_sent": s.frames_sent,
            "frames_received": s.frames_received,
            "faults": faults,
        }),
        Err(e) => json!({"error": e}),
    }
}

/// One timed command of a `play` script: `{"t": 0.5, "kappa": 40.0, "eps": 0.1}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptLine {
    /// When to send it, from the start [s].
    pub t: f64,
    /// Curvature [1/m] (planar uses `kappa[0]`).
    pub kappa: [f64; 2],
    /// Axial strain [-], `None` = default.
    pub eps: Option<f64>,
}

/// Parse a `play` script: one JSON object a line (blank lines and `#` comments skipped),
/// times non-decreasing; errors name the line.
pub fn parse_script(text: &str, spatial: bool) -> Result<Vec<ScriptLine>, String> {
    let mut out: Vec<ScriptLine> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |m: String| format!("line {}: {m}", i + 1);
        let obj = match serde_json::from_str::<Value>(line) {
            Ok(Value::Object(o)) => o,
            Ok(_) => return Err(err("expected a JSON object".into())),
            Err(e) => return Err(err(format!("not JSON: {e}"))),
        };
        let t = obj.get("t").and_then(Value::as_f64).filter(|t| t.is_finite() && *t >= 0.0);
        let Some(t) = t else { return Err(err("\"t\" must be a number of seconds >= 0".into())) };
        if out.last().is_some_and(|l| l.t > t) {
            return Err(err("times must not decrease".into()));
        }
        let c = crate::tools::parse_command(&obj, spatial, &["t"]).map_err(err)?;
        out.push(ScriptLine { t, kappa: c.kappa, eps: c.eps });
    }
    Ok(out)
}

/// `play`: send `script`'s commands at their times through a controller on `bus` (the
/// current one repeated so it never times out), and write one telemetry JSON line
/// (SPEC section 6) to `out` at `telemetry_hz`, for `seconds` [s] (default: last t + 1 s).
pub fn play(
    cfg: &Config,
    bus: Box<dyn CanBus>,
    measured: Option<MeasuredReader>,
    script: &[ScriptLine],
    seconds: Option<f64>,
    telemetry_hz: u32,
    mut out: impl Write,
) -> Result<(), PlayError> {
    let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
    let ctl = Controller::start_with(cfg, bus, measured)?;
    let end = seconds.unwrap_or_else(|| script.last().map_or(0.0, |l| l.t) + 1.0);
    let period = 1.0 / f64::from(telemetry_hz.max(1));
    let t0 = Instant::now();
    let mut k = 0u64;
    loop {
        let target = k as f64 * period;
        if target > end {
            break;
        }
        let now = t0.elapsed().as_secs_f64();
        if target > now {
            std::thread::sleep(Duration::from_secs_f64(target - now));
        }
        let t = t0.elapsed().as_secs_f64();
        let current = script.iter().enumerate().rev().find(|(_, l)| l.t <= t);
        if let Some((i, l)) = current {
            ctl.command(Command { kappa: l.kappa, eps: l.eps, seq: i as u64 + 1 });
        }
        let line = ctl.telemetry().to_json(&names);
        writeln!(out, "{line}")?;
        k += 1;
    }
    out.flush()?;
    ctl.shutdown();
    Ok(())
}

/// Why `play` stopped.
#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    /// The controller did not start.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// Writing telemetry failed.
    #[error("cannot write telemetry: {0}")]
    Io(#[from] std::io::Error),
}
