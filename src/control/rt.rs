//! The real-time control thread and its loop body.
//!
//! [`ControlCore::cycle`] is one whole control cycle: take a pending configuration at the
//! cycle boundary, drain every received frame (`try_recv` until empty), update the drive
//! states and the safety machine, run the pure step, then send SYNC and one RPDO1
//! (controlword + target) per drive, and publish telemetry. [`run`] calls it on absolute
//! `CLOCK_MONOTONIC` deadlines (`clock_nanosleep` with `TIMER_ABSTIME`, timer slack 1 ns,
//! optionally a spin on the clock for the last `spin_margin_us`), under SCHED_FIFO and
//! `mlockall` when the system grants them.
//!
//! What a cycle must never do: allocate, free, lock a mutex, block, or wait on the network.
//! Commands arrive and telemetry leaves through single-slot seqlocks ([`SeqLock`]); the
//! operator's requests (stop, reset, clutch, shutdown) through a bounded ring, in the order
//! posted, each marked with the command version it followed (the producers take turns on a
//! mutex the real-time thread never touches); a new
//! configuration arrives built and boxed through a [`BoxSlot`] and the old one leaves the
//! same way, to be freed by the thread that swapped it in.

use super::ControlError;
use super::feedback::{Feedback, FeedbackParams};
use super::probe::Probe;
use super::safety::{BringUp, FaultKind, Limits, RunChange, Safety, State};
use super::stats::{Histogram, LoopStats, WaitMode};
use super::step::{Command, StepState, step};
use super::tap::{EventKind, TapProducer};
use super::telemetry::Telemetry;
use crate::can::bus::buses_of;
use crate::can::cia402::{self, NmtCommand, SdoValue};
use crate::can::{CanBus, CanFrame, Direction};
use crate::config::Config;
use crate::model::{Measured, Model, N_MAX, Q, ResolveError, SensorSample};
use crate::sync::{BoxSlot, RingConsumer, RingProducer, SeqLock, SlotReader, ring};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, OnceLock};

/// A request to the control thread. Requests are applied in the order they were posted
/// (a bounded queue, not a set of bits: a clutch bounced out, in and out ends out), and each
/// in its place among the operator's commands: one posted after a command applies after it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Quick stop: hold where the targets are; commands sent before it are dropped.
    Stop,
    /// Clear a fault: fault reset, re-enable, then hold.
    Reset,
    /// Shut down: hold, disable the drives, end the thread.
    Shutdown,
    /// The operator's clutch out: tip deltas move nothing, the target follows the tip.
    ClutchOut,
    /// The operator's clutch in again: deltas move the target from where the tip is.
    ClutchIn,
}

impl Request {
    /// Every request, in the order of [`Request::bit`].
    pub const ALL: [Request; 5] =
        [Request::Stop, Request::Reset, Request::Shutdown, Request::ClutchOut, Request::ClutchIn];

    /// The name on the wire and in a recording's `/event` channel.
    pub fn name(self) -> &'static str {
        match self {
            Request::Stop => "stop",
            Request::Reset => "reset",
            Request::Shutdown => "shutdown",
            Request::ClutchOut => "clutch_out",
            Request::ClutchIn => "clutch_in",
        }
    }

    /// The request of this name.
    pub fn from_name(name: &str) -> Option<Request> {
        Request::ALL.into_iter().find(|r| r.name() == name)
    }

    /// True for the requests that only ever make the catheter move less (stop, shutdown,
    /// clutch out): when the queue is full they are kept anyway (see [`Link::request`]).
    pub fn is_safe(self) -> bool {
        matches!(self, Request::Stop | Request::Shutdown | Request::ClutchOut)
    }

    fn bit(self) -> u32 {
        1 << self as u32
    }
}

/// A request as posted: what, and the command slot's version at the time (the commands
/// up to that version were posted before it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Posted {
    /// The request.
    pub request: Request,
    /// [`SeqLock::version`] of the command slot when it was posted.
    pub after_version: u64,
}

/// Requests the queue holds between two cycles; a cycle takes them all.
pub const REQUEST_QUEUE: usize = 64;

/// Most frames one cycle takes from the bus; the rest wait for the next cycle.
pub const MAX_RX_PER_CYCLE: usize = 512;

/// Cycles between recomputations of the published loop percentiles.
const STATS_EVERY: u64 = 100;

/// The settings of a configuration that may change while the drives are enabled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Control period [ns].
    pub period_ns: u64,
    /// Largest target move per cycle: `max_tendon_speed` / `rate_hz` [m].
    pub max_step: f64,
    /// No command for this long: hold [ns].
    pub command_timeout_ns: u64,
    /// Spin this long before each deadline [ns]; 0 = pure sleep.
    pub spin_margin_ns: u64,
    /// Heartbeat period [ms].
    pub heartbeat_ms: u32,
    /// Following error limit [counts].
    pub following_error_limit: u32,
    /// Control rate [Hz].
    pub rate_hz: u32,
    /// The outer loop on the shape sensor.
    pub feedback: FeedbackParams,
    /// Scale of a master device's tip deltas [-].
    pub motion_scale: f64,
    /// Largest scaled tip delta per command [m].
    pub max_tip_step: f64,
}

impl Params {
    /// The swappable settings of `cfg`.
    pub fn of(cfg: &Config) -> Params {
        let c = &cfg.controller;
        let rate = c.rate_hz.max(1);
        Params {
            period_ns: 1_000_000_000 / u64::from(rate),
            max_step: c.max_tendon_speed / f64::from(rate),
            command_timeout_ns: u64::from(c.command_timeout_ms) * 1_000_000,
            spin_margin_ns: u64::from(c.spin_margin_us) * 1000,
            heartbeat_ms: cfg.drive.heartbeat_ms,
            following_error_limit: cfg.drive.following_error_limit,
            rate_hz: rate,
            feedback: FeedbackParams::of(cfg),
            motion_scale: c.motion_scale,
            max_tip_step: c.max_tip_step,
        }
    }

    /// The limits the safety machine applies.
    pub fn limits(&self) -> Limits {
        Limits {
            heartbeat_ms: self.heartbeat_ms,
            following_error_limit: self.following_error_limit,
            command_timeout_ns: self.command_timeout_ns,
        }
    }
}

/// A configuration built off the real-time thread, waiting for a cycle boundary.
pub struct Pending {
    /// The new model.
    pub model: Model,
    /// Its settings.
    pub params: Params,
}

/// What the real-time thread shares with everything else: lock-free single slots only.
pub struct Link {
    /// Latest operator command (latest wins).
    pub command: SeqLock<Command>,
    /// Pending requests in the order posted (producers take turns on the mutex; the
    /// real-time thread holds the consuming end and never locks).
    requests: std::sync::Mutex<RingProducer<Posted>>,
    /// The safe requests ([`Request::is_safe`]) posted while the queue was full, as bits:
    /// applied after the queue's, never lost.
    overflow: AtomicU32,
    /// Latest telemetry snapshot.
    pub telemetry: SeqLock<Telemetry>,
    /// A configuration waiting to be applied.
    pub pending: BoxSlot<Pending>,
    /// The configuration a swap replaced, to be freed off the real-time thread.
    pub retired: BoxSlot<Pending>,
    /// An optional measurement probe (load benches): set once, never removed.
    pub probe: OnceLock<Arc<Probe>>,
    /// The recording tap's producing end, put here once by a recorder and taken by the
    /// real-time thread at its next cycle (kept in its box: nothing is freed there).
    pub tap: BoxSlot<TapProducer>,
    /// The latest sample of a shape sensor client (a tracker over WebSocket).
    sensor: SeqLock<TrackerSample>,
    /// Serialises the writers of `sensor` (only they lock).
    sensor_writer: std::sync::Mutex<u64>,
    /// The tracker session the operator dropped (0: none): its samples are ignored.
    sensor_dropped: std::sync::atomic::AtomicU64,
}

/// A tracker's sample as posted: its q, its time, and the session it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TrackerSample {
    sample: SensorSample,
    /// The sending session (a new one restarts the check that `t` increases).
    session: u64,
}

impl Link {
    /// Post a command (latest wins).
    pub fn command(&self, c: Command) {
        self.command.write(&c);
    }

    /// Post a request; it applies at the next cycle after everything posted before it.
    /// False only when the queue is full and the request is not a safe one (a reset or a
    /// clutch in: the caller says so); stop, shutdown and clutch out are never refused.
    pub fn request(&self, r: Request) -> bool {
        let mut q = self.requests.lock().unwrap_or_else(|e| e.into_inner());
        // The version is read under the lock, so the queue's order is the versions' order.
        if q.push(&Posted { request: r, after_version: self.command.version() }) {
            return true;
        }
        drop(q);
        if r.is_safe() {
            self.overflow.fetch_or(r.bit(), Ordering::AcqRel);
        }
        r.is_safe()
    }

    /// Post a shape sensor sample `q` taken at the sender's time `t` [s] (off the real-time
    /// thread; writers queue on a mutex, the controller reads lock-free).
    /// `session` names the sender (each sender's `t` must increase; see [`ControlCore`]).
    pub fn post_sensor(&self, q: Q, t: f64, session: u64) {
        let mut n = self.sensor_writer.lock().unwrap_or_else(|e| e.into_inner());
        *n += 1;
        self.sensor.write(&TrackerSample { sample: SensorSample { q, t, seq: *n }, session });
    }

    /// The operator dropped tracker `session`: its samples are ignored from the next cycle
    /// and the correction they built is taken away (the targets move back at the rate limit).
    pub fn drop_sensor(&self, session: u64) {
        self.sensor_dropped.store(session, Ordering::Release);
    }

    /// Latest telemetry.
    pub fn telemetry(&self) -> Telemetry {
        self.telemetry.read()
    }
}

/// The whole loop body of the controller; see the module documentation.
pub struct ControlCore {
    bus: Box<dyn CanBus>,
    link: Arc<Link>,
    /// The consuming end of the link's request queue.
    requests: RingConsumer<Posted>,
    model: Model,
    params: Params,
    nodes: [u8; N_MAX],
    n: usize,
    safety: Safety,
    step: StepState,
    measured: Option<SlotReader<Measured>>,
    /// Command slot version last read.
    seen_version: u64,
    /// Commands up to this version are ignored (after a stop or a fault).
    ignore_upto: u64,
    cmd: Option<Command>,
    was_fault: bool,
    seq: u64,
    now_ns: u64,
    frames_sent: u64,
    frames_received: u64,
    telemetry: Telemetry,
    jitter: Histogram,
    compute: Histogram,
    overruns: u64,
    skipped: u64,
    mode: WaitMode,
    sched_fifo: bool,
    mlockall: bool,
    /// The recording tap, once a recorder installed it.
    tap: Option<Box<TapProducer>>,
    /// State and fault count of the previous cycle (for the tap's events).
    last_state: State,
    faults_seen: usize,
    /// The outer loop's state.
    fb: Feedback,
    /// The operator's filtered q that feedback corrects toward (None: no curvature command
    /// being followed, e.g. a tendon-space one).
    q_goal: Option<Q>,
    /// The simulated sensor's last sample number taken, and the WebSocket slot's version.
    sim_sensor_seen: u64,
    ws_sensor_seen: u64,
    /// Where the last accepted sample came from: 1 simulated, 2 WebSocket.
    sensor_source: u8,
    /// When a WebSocket tracker's sample last arrived [ns].
    ws_heard_ns: Option<u64>,
    /// The tracker session heard last, and its last sample's time [s, the sender's clock].
    ws_session: u64,
    ws_last_t: f64,
    /// The targets reached the goal at the last cycle (the model's prediction is the goal).
    settled: bool,
    /// The task-space target of the tip commands being followed [m] (None: none).
    tip_target: Option<[f64; 3]>,
    /// The nearest reachable tip the inverse kinematics found for a target out of reach
    /// (None: the target was reached): the next delta adds to it, so the target never
    /// winds up beyond the workspace.
    tip_nearest: Option<[f64; 3]>,
    /// Whether the last tip target was out of reach.
    tip_reasons: crate::model::ClipReason,
    /// The operator's clutch is out: tip deltas move nothing.
    clutch_out: bool,
    /// Tip deltas clipped to `max_tip_step`.
    tip_clipped: u64,
}

impl ControlCore {
    /// The loop body for `cfg` on `bus`; `measured` reads a simulated catheter for telemetry
    /// (else the measurement is forward kinematics of the drive positions).
    pub fn new(
        cfg: &Config,
        bus: Box<dyn CanBus>,
        measured: Option<SlotReader<Measured>>,
    ) -> Result<(ControlCore, Arc<Link>), ControlError> {
        cfg.validate()?;
        let model = Model::from_config(cfg, None).map_err(ControlError::Model)?;
        let params = Params::of(cfg);
        let n = cfg.n_tendons();
        let mut nodes = [0u8; N_MAX];
        for (o, t) in nodes.iter_mut().zip(&cfg.manipulator.tendons) {
            *o = t.node_id;
        }
        let mut telemetry = Telemetry::initial(model.man.k, model.man.sec_m, n, params.rate_hz);
        telemetry.nodes = nodes;
        let home: [i32; N_MAX] = std::array::from_fn(|i| if i < n { cfg.drive_params(i).homing_offset } else { 0 });
        let step = StepState::at_counts(&model, &home[..n]);
        let (producer, requests) = ring(REQUEST_QUEUE);
        let link = Arc::new(Link {
            command: SeqLock::new(Command::new([0.0; 2], None, 0)),
            requests: std::sync::Mutex::new(producer),
            overflow: AtomicU32::new(0),
            telemetry: SeqLock::new(telemetry),
            pending: BoxSlot::default(),
            retired: BoxSlot::default(),
            probe: OnceLock::new(),
            tap: BoxSlot::default(),
            sensor: SeqLock::new(TrackerSample {
                sample: SensorSample::none(model.man.k, model.man.sec_m),
                session: 0,
            }),
            sensor_writer: std::sync::Mutex::new(0),
            sensor_dropped: std::sync::atomic::AtomicU64::new(0),
        });
        let safety = Safety::new(&nodes[..n], params.limits(), 0);
        let (k, sec_m) = (model.man.k, model.man.sec_m);
        let core = ControlCore {
            bus,
            link: link.clone(),
            requests,
            model,
            params,
            nodes,
            n,
            safety,
            step,
            measured,
            seen_version: 0,
            ignore_upto: 0,
            cmd: None,
            was_fault: false,
            seq: 0,
            now_ns: 0,
            frames_sent: 0,
            frames_received: 0,
            telemetry,
            jitter: Histogram::default(),
            compute: Histogram::default(),
            overruns: 0,
            skipped: 0,
            mode: WaitMode::Sleep,
            sched_fifo: false,
            mlockall: false,
            tap: None,
            last_state: State::Init,
            faults_seen: 0,
            fb: Feedback::new(k, sec_m),
            q_goal: None,
            sim_sensor_seen: 0,
            ws_sensor_seen: 0,
            sensor_source: 0,
            ws_session: 0,
            ws_last_t: f64::NEG_INFINITY,
            settled: false,
            ws_heard_ns: None,
            tip_target: None,
            tip_nearest: None,
            tip_reasons: Default::default(),
            clutch_out: false,
            tip_clipped: 0,
        };
        Ok((core, link))
    }

    /// True once shutdown has disabled the drives: the thread may end.
    pub fn finished(&self) -> bool {
        self.safety.finished()
    }

    /// The swappable settings in force.
    pub fn params(&self) -> Params {
        self.params
    }

    /// True unless a recording tap's rings are near full (a replay writing its run waits
    /// on this; the real-time loop never asks).
    pub fn tap_has_room(&self) -> bool {
        self.tap.as_deref().is_none_or(TapProducer::has_room)
    }

    /// The latest snapshot this core built.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    fn send(&mut self, f: &CanFrame) -> bool {
        match self.bus.send(f) {
            Ok(()) => {
                let mask = self.bus.route(f).max(1);
                self.frames_sent += u64::from(mask.count_ones()); // a SYNC counts once per bus
                if let Some(tap) = self.tap.as_deref_mut().filter(|t| t.on) {
                    for b in buses_of(mask) {
                        tap.frame(self.seq, b, Direction::Tx, f);
                    }
                }
                true
            }
            Err(e) => {
                self.safety.raise(FaultKind::BusError, 0, e.to_bits() as u32, self.seq, self.now_ns);
                false
            }
        }
    }

    fn actual(&self) -> [i32; N_MAX] {
        let mut a = self.step.counts;
        for i in 0..self.n {
            let d = self.safety.drive(i);
            if d.has_tpdo {
                a[i] = d.position;
            }
        }
        a
    }

    /// Take a configuration waiting in the pending slot (only when the retired slot is free,
    /// so nothing is freed here); the targets stay exactly where they are.
    fn take_pending(&mut self) {
        if !self.link.retired.is_empty() {
            return;
        }
        let Some(mut p) = self.link.pending.take() else { return };
        if let Some(tap) = self.tap.as_deref_mut() {
            tap.event(self.seq, EventKind::ConfigApplied);
        }
        std::mem::swap(&mut self.model, &mut p.model);
        self.params = p.params;
        self.safety.set_limits(p.params.limits());
        let counts = self.step.counts;
        let solution = self.step.solution;
        self.step.rebase(&self.model, &counts[..self.n]);
        self.step.solution = solution;
        // The box now holds the old model: hand it back to be freed elsewhere. Only this
        // thread fills the retired slot and it was empty above, so the Err arm never runs
        // (it would leak rather than free on the real-time thread).
        if let Err(p) = self.link.retired.put_if_empty(p) {
            std::mem::forget(p);
        }
        if self.safety.state() == State::Running {
            if let Some(c) = self.cmd {
                let out = step(&mut self.model, &mut self.step, Some(&c), 0.0);
                self.after_step(Some(&c), out.error);
                if out.error.is_none() {
                    // The new model's goal, with feedback's correction carried over.
                    self.goal_changed(&c);
                }
            }
        }
    }

    /// After a step: a command that resolved clears the reported error; one the model could
    /// not take holds (the step kept the targets) and is reported in telemetry, no fault; a
    /// motor target beyond i32 is the `target_overflow` fault (targets held, never saturated).
    fn after_step(&mut self, command: Option<&Command>, error: Option<ResolveError>) {
        match error {
            Some(ResolveError::TargetOverflow(i)) => {
                let node = self.nodes.get(usize::from(i)).copied().unwrap_or(0);
                self.safety.raise(FaultKind::TargetOverflow, node, 0, self.seq, self.now_ns);
                self.telemetry.command_error = command.map(|c| (c.seq, ResolveError::TargetOverflow(i)));
            }
            Some(e) => self.telemetry.command_error = Some((command.map_or(0, |c| c.seq), e)),
            None if command.is_some() => self.telemetry.command_error = None,
            None => {}
        }
    }

    /// Take the shape sensors' new samples (the simulated catheter's, a WebSocket
    /// tracker's) through the gate; true in `self.fresh_sample` when one was accepted.
    fn read_sensors(&mut self, now_ns: u64) {
        let p = self.params.feedback;
        if let Some(r) = &self.measured {
            if let Some(m) = r.try_read() {
                self.telemetry.measured = m;
            }
        }
        // The model's prediction, once the targets have settled on the goal (while they
        // move, the catheter lags the goal by the motion: not judged so).
        let predicted = self.step.solution.filter(|_| self.settled).map(|s| s.q);
        let dropped = self.link.sensor_dropped.load(Ordering::Acquire);
        if dropped != 0 && dropped == self.ws_session && self.ws_heard_ns.is_some() {
            // The operator dropped the tracker: forget it and take its correction away.
            self.ws_heard_ns = None;
            self.fb.forget();
            let zero = self.fb.c;
            self.resolve_corrected(&zero);
        }
        // A tracker over WebSocket takes precedence over the simulated sensor: while one
        // was heard within the timeout, the simulated samples are not offered (two sources
        // in one gate would judge each other's noise as jumps).
        let v = self.link.sensor.version();
        if v != self.ws_sensor_seen {
            if let Some(ws) = self.link.sensor.try_read() {
                self.ws_sensor_seen = v;
                if ws.sample.seq != 0 && ws.session != dropped {
                    if ws.session != self.ws_session {
                        self.ws_session = ws.session;
                        self.ws_last_t = f64::NEG_INFINITY;
                    }
                    self.ws_heard_ns = Some(now_ns);
                    if ws.sample.t <= self.ws_last_t {
                        // Replayed or reordered: its time must increase.
                        self.fb.reject();
                    } else {
                        self.ws_last_t = ws.sample.t;
                        if self.fb.offer(&p, &ws.sample.q, now_ns, predicted.as_ref()) {
                            self.sensor_source = 2;
                        }
                    }
                }
            }
        }
        let tracker = self.ws_heard_ns.is_some_and(|t| now_ns.saturating_sub(t) <= p.timeout_ns);
        let sim = self.telemetry.measured.sensor;
        if sim.seq != 0 && sim.seq != self.sim_sensor_seen {
            self.sim_sensor_seen = sim.seq;
            if !tracker && self.fb.offer(&p, &sim.q, now_ns, predicted.as_ref()) {
                self.sensor_source = 1;
            }
        }
    }

    /// A command resolved: a curvature command is the new goal feedback corrects toward
    /// (the correction carried over, applied at once); a tendon-space one turns it off.
    fn goal_changed(&mut self, c: &Command) {
        if c.tendon.is_some() {
            self.q_goal = None;
            self.fb.clear();
            return;
        }
        let Some(s) = self.step.solution else { return };
        self.q_goal = Some(s.q);
        if self.fb.c.as_slice().iter().any(|v| *v != 0.0) {
            let c = self.fb.c;
            if !self.resolve_corrected(&c) {
                self.fb.clear();
            }
        }
    }

    /// The configuration command for tip command `c`: the target (absolute, or the current
    /// target plus the scaled delta, clipped to `max_tip_step`), then the inverse
    /// kinematics from the configuration being driven to. None for a delta while the clutch
    /// is out (nothing moves).
    fn task_command(&mut self, c: &Command, clutch_out: bool) -> Option<Command> {
        let t = c.tip?;
        // Before any command the drives are at home: straight and unstrained (what telemetry shows).
        let here = match self.step.solution {
            Some(s) => s.q,
            None => Q::zeros_sections(self.model.man.k, self.model.man.sec_m),
        };
        let target = match t {
            crate::wire::TipCommand::At(p) => p,
            crate::wire::TipCommand::Delta(d) => {
                if clutch_out {
                    return None;
                }
                // Out of reach, the target is pulled back to the nearest reachable tip
                // before the delta adds: reversing a delta answers at once.
                let base =
                    self.tip_nearest.or(self.tip_target).unwrap_or_else(|| crate::model::tip(&self.model.man, &here));
                let mut step = d.map(|v| v * self.params.motion_scale);
                let norm = step.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm > self.params.max_tip_step {
                    step = step.map(|v| v * self.params.max_tip_step / norm);
                    self.tip_clipped += 1;
                }
                [base[0] + step[0], base[1] + step[1], base[2] + step[2]]
            }
        };
        if !target.iter().all(|v| v.is_finite()) {
            return Some(*c); // the step refuses it and reports
        }
        let r = crate::model::ik(&mut self.model, target, &here);
        self.tip_target = Some(target);
        self.tip_nearest = (!r.reached).then_some(r.tip);
        self.tip_reasons = r.reasons();
        let sm = self.model.man.sec_m;
        let mut parts = [crate::wire::SectionCommand::default(); crate::model::S_MAX];
        for (j, part) in parts.iter_mut().enumerate().take(self.model.man.k) {
            let q = r.q.section(j, sm);
            *part = crate::wire::SectionCommand { kappa: q.kappa(), eps: Some(q.eps()) };
        }
        Some(Command::of_sections(&parts[..self.model.man.k], c.seq))
    }

    /// One cycle of the outer loop: integrate the newest accepted sample into the
    /// correction and resolve the corrected goal, once the targets have `settled` on the
    /// goal (while they still move at the rate limit the error is the motion's, not the
    /// model's: integrating it would wind up); with feedback off, drop any correction.
    fn feedback_cycle(&mut self, now_ns: u64, settled: bool) {
        let p = self.params.feedback;
        let Some(goal) = self.q_goal else { return };
        if p.mode == crate::config::Feedback::Off {
            if self.fb.c.as_slice().iter().any(|v| *v != 0.0) {
                self.fb.clear();
                let zero = self.fb.c;
                self.resolve_corrected(&zero);
            }
            return;
        }
        let Some((last, at)) = self.fb.last else { return };
        if !settled {
            // While the targets move, the filter follows the raw samples, so it does not
            // carry the motion's lag into the integral once they settle.
            self.fb.filtered = last;
        }
        if at != now_ns {
            return; // no sample accepted this cycle
        }
        match self.fb.propose(&p, &goal, now_ns).filter(|_| settled) {
            Some(c) => {
                let ok = self.resolve_corrected(&c);
                self.fb.accept(ok.then_some(c));
            }
            None => self.fb.accept(None),
        }
    }

    /// Resolve the goal plus correction `c` and head there; false (nothing changed) when
    /// the corrected q does not resolve or the filter clips it (anti-windup).
    fn resolve_corrected(&mut self, c: &Q) -> bool {
        let (Some(goal), Some(prev)) = (self.q_goal, self.step.solution) else { return false };
        let mut q = goal;
        for i in 0..q.m {
            q.v[i] += c.v[i];
        }
        match self.model.solve(&q) {
            Ok(mut s) if !s.reasons.any() || c.as_slice().iter().all(|v| *v == 0.0) => {
                s.q_des = prev.q_des;
                self.step.goal = s.displacements;
                self.step.solution = Some(s);
                true
            }
            _ => false,
        }
    }

    /// One control cycle at `now_ns` [ns since the controller started].
    pub fn cycle(&mut self, now_ns: u64) {
        self.seq += 1;
        self.now_ns = now_ns;
        let seq = self.seq;
        if self.tap.is_none() {
            self.tap = self.link.tap.take();
        }
        if let Some(tap) = self.tap.as_deref_mut() {
            tap.begin();
        }
        self.take_pending();
        // The requests posted since the last cycle, in order (a fixed array: no allocation).
        let mut taken = [Posted { request: Request::Stop, after_version: 0 }; REQUEST_QUEUE + Request::ALL.len()];
        let mut n_taken = 0;
        while n_taken < REQUEST_QUEUE {
            match self.requests.pop() {
                Some(p) => {
                    taken[n_taken] = p;
                    n_taken += 1;
                }
                None => break,
            }
        }
        // Safe requests that found the queue full, after the queue's (never lost).
        let overflow = self.link.overflow.swap(0, Ordering::AcqRel);
        for r in Request::ALL {
            if overflow & r.bit() != 0 {
                taken[n_taken] = Posted { request: r, after_version: u64::MAX };
                n_taken += 1;
            }
        }
        let taken = &taken[..n_taken];

        // 1. Drain the bus.
        for _ in 0..MAX_RX_PER_CYCLE {
            match self.bus.try_recv_on() {
                Ok(Some((bus, f))) => {
                    if let Some(tap) = self.tap.as_deref_mut() {
                        tap.frame(seq, bus, Direction::Rx, &f);
                    }
                    self.frames_received += 1;
                    if let Ok(m) = cia402::decode(&f) {
                        self.safety.on_message(&m, now_ns, seq);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    self.safety.raise(FaultKind::BusError, 0, e.to_bits() as u32, seq, now_ns);
                    break;
                }
            }
        }
        self.read_sensors(now_ns);
        // 2. Checks, operator requests, the newest command.
        self.safety.check(&self.step.counts[..self.n], now_ns, seq);
        let version = self.link.command.version();
        let mut fresh = false;
        let mut read = None;
        if version != self.seen_version {
            if let Some(c) = self.link.command.try_read() {
                if let Some(tap) = self.tap.as_deref_mut() {
                    tap.command(seq, &c);
                }
                self.cmd = Some(c);
                self.seen_version = version;
                self.safety.command_arrived(now_ns);
                read = Some(version);
            }
        }
        // The requests in the order posted; the clutch as it stood when this cycle's command
        // was sent is the one that command meets (a delta sent before a clutch out moves).
        let mut clutch_for_command = self.clutch_out;
        for p in taken {
            let before_command = read.is_some_and(|v| p.after_version < v);
            if let Some(tap) = self.tap.as_deref_mut() {
                tap.event(seq, EventKind::Request(p.request, before_command));
            }
            match p.request {
                Request::Shutdown => self.safety.shutdown(now_ns, seq),
                Request::Reset => self.safety.reset(now_ns, seq),
                Request::ClutchOut => self.clutch_out = true,
                Request::ClutchIn => self.clutch_out = false,
                Request::Stop => {
                    // Commands posted before the stop never move the catheter.
                    self.ignore_upto = self.ignore_upto.max(p.after_version);
                    if self.safety.stop(now_ns, seq) == RunChange::Held {
                        self.step.hold();
                    }
                }
            }
            if before_command {
                clutch_for_command = self.clutch_out;
            }
        }
        if read.is_some() {
            fresh = self.seen_version > self.ignore_upto;
        } else {
            clutch_for_command = self.clutch_out;
        }
        // 3. Enabling and shutdown steps.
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
        // 4. Hold, run, or follow the drives.
        let have_new = self.cmd.is_some() && self.seen_version > self.ignore_upto;
        match self.safety.follow_commands(have_new, now_ns, seq) {
            RunChange::Started => fresh = true,
            RunChange::Held => self.step.hold(),
            RunChange::Unchanged => {}
        }
        // The operator seq this cycle applied (resolved and moved toward), for the probe.
        let mut applied: Option<u64> = None;
        match self.safety.state() {
            State::Running => {
                let c = if fresh { self.cmd } else { None };
                // A tip command becomes the configuration the inverse kinematics finds (or
                // nothing, a delta with the clutch out); any other command ends task space.
                let c = match c {
                    Some(c) if c.tip.is_some() => self.task_command(&c, clutch_for_command),
                    Some(c) => {
                        self.tip_target = None;
                        self.tip_nearest = None;
                        self.tip_reasons = Default::default();
                        Some(c)
                    }
                    None => None,
                };
                let out = step(&mut self.model, &mut self.step, c.as_ref(), self.params.max_step);
                if out.error.is_none() {
                    applied = c.map(|c| c.seq);
                }
                self.after_step(c.as_ref(), out.error);
                if let Some(c) = c.filter(|_| out.error.is_none()) {
                    self.goal_changed(&c);
                }
                self.feedback_cycle(now_ns, out.settled);
                self.settled = out.settled;
            }
            State::Holding => {
                let out = step(&mut self.model, &mut self.step, None, self.params.max_step);
                self.after_step(None, out.error);
                self.settled = out.settled;
            }
            _ => self.settled = false,
        }
        if self.safety.targets_follow_drives() {
            // Targets held at the drives' current positions.
            let a = self.actual();
            let solution = self.step.solution;
            self.step.rebase(&self.model, &a[..self.n]);
            self.step.solution = solution;
        }
        if self.safety.state() == State::Fault {
            self.was_fault = true;
        }
        // 5. Encode and send.
        let n = self.n;
        if nmt {
            for i in 0..n {
                if !self.send(&cia402::nmt(NmtCommand::Start, self.nodes[i])) {
                    break;
                }
            }
        }
        if sdo {
            for i in 0..n {
                let f = cia402::sdo_download(
                    self.nodes[i],
                    cia402::OD_MODES_OF_OPERATION,
                    0,
                    SdoValue::I8(cia402::MODE_CSP),
                );
                if !self.send(&f) {
                    break;
                }
            }
        }
        if let Some(cw) = self.safety.controlword() {
            if self.send(&cia402::sync()) {
                for i in 0..n {
                    if !self.send(&cia402::rpdo1(self.nodes[i], cw, self.step.counts[i])) {
                        break;
                    }
                    if i == 0 {
                        if let (Some(s), Some(p)) = (applied, self.link.probe.get()) {
                            p.applied(s, seq, monotonic_ns());
                        }
                    }
                }
            }
        }
        // 6. Telemetry.
        self.publish(now_ns);
    }

    fn publish(&mut self, now_ns: u64) {
        let n = self.n;
        let t = &mut self.telemetry;
        t.t = now_ns as f64 * 1e-9;
        t.seq = self.seq;
        t.state = self.safety.state();
        if let Some(s) = &self.step.solution {
            t.q_des = s.q_des;
            t.q = s.q;
            t.clipped = s.reasons.any();
            t.reasons = s.reasons;
            t.tensions = s.tensions;
        }
        t.displacements = self.step.y_cmd;
        t.counts_cmd = self.step.counts;
        for i in 0..n {
            let d = self.safety.drive(i);
            t.counts_actual[i] = d.position;
            t.statuswords[i] = d.statusword;
        }
        t.faults = *self.safety.faults();
        t.command_seq = self.cmd.map_or(0, |c| c.seq);
        t.tip = crate::model::tip(&self.model.man, &t.q);
        t.tip_measured = crate::model::tip(&self.model.man, &t.measured.q);
        if self.clutch_out && self.tip_target.is_some() {
            self.tip_target = Some(t.tip);
            self.tip_nearest = None;
        }
        t.tip_target = self.tip_target;
        t.reasons |= self.tip_reasons;
        t.clipped = t.reasons.any();
        t.clutch_out = self.clutch_out;
        t.tip_clipped = self.tip_clipped;
        t.feedback = self.params.feedback.mode;
        t.q_correction = self.fb.c;
        t.sensor_state = self.fb.sensor_state(&self.params.feedback, now_ns);
        if let Some((q, _)) = self.fb.last {
            t.sensor_q = q;
        }
        t.sensor_counts = (self.fb.accepted, self.fb.rejected);
        t.sensor_source = self.sensor_source;
        t.correction_at_limit = self.fb.at_limit(&self.params.feedback);
        match &self.measured {
            Some(_) => {} // read at the cycle's start (read_sensors)
            None => {
                if self.safety.drives().iter().all(|d| d.has_tpdo) {
                    t.measured = self.model.man.measure(&t.counts_actual[..n], t.measured.updates + 1);
                }
            }
        }
        t.loop_stats.cycles = self.seq;
        t.loop_stats.overruns = self.overruns;
        t.loop_stats.skipped = self.skipped;
        t.loop_stats.frames_sent = self.frames_sent;
        t.loop_stats.frames_received = self.frames_received;
        t.loop_stats.rate_hz = self.params.rate_hz;
        t.loop_stats.mode = self.mode;
        t.loop_stats.sched_fifo = self.sched_fifo;
        t.loop_stats.mlockall = self.mlockall;
        if self.seq % STATS_EVERY == 0 {
            t.loop_stats.jitter = self.jitter.percentiles();
            t.loop_stats.compute = self.compute.percentiles();
        }
        self.link.telemetry.write(&self.telemetry);
        self.tap_cycle(now_ns);
    }

    /// The cycle's events (state change, new faults) and record, to a recording tap.
    fn tap_cycle(&mut self, now_ns: u64) {
        let Some(tap) = self.tap.as_deref_mut() else { return };
        let t = &self.telemetry;
        if t.state != self.last_state {
            tap.event(self.seq, EventKind::State { from: self.last_state, to: t.state });
            self.last_state = t.state;
        }
        let n = t.faults.iter().count();
        if n < self.faults_seen {
            self.faults_seen = 0; // cleared by a reset
        }
        for f in t.faults.iter().skip(self.faults_seen) {
            tap.event(self.seq, EventKind::Fault(*f));
        }
        self.faults_seen = n;
        tap.cycle(now_ns, t);
    }

    /// Count one cycle's timing: wake-up jitter and compute time [ns], and whether it overran.
    pub fn record_timing(&mut self, jitter_ns: u64, compute_ns: u64, overrun: bool) {
        self.jitter.record(jitter_ns);
        self.compute.record(compute_ns);
        self.overruns += u64::from(overrun);
    }

    /// The full timing summary now (percentiles computed afresh).
    pub fn loop_stats(&self) -> LoopStats {
        LoopStats {
            jitter: self.jitter.percentiles(),
            compute: self.compute.percentiles(),
            cycles: self.seq,
            overruns: self.overruns,
            skipped: self.skipped,
            frames_sent: self.frames_sent,
            frames_received: self.frames_received,
            ..self.telemetry.loop_stats
        }
    }
}

/// CLOCK_MONOTONIC now [ns].
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until the absolute CLOCK_MONOTONIC time `t_ns` [ns] (`clock_nanosleep`, `TIMER_ABSTIME`).
pub fn sleep_until(t_ns: u64) {
    let ts = libc::timespec { tv_sec: (t_ns / 1_000_000_000) as libc::time_t, tv_nsec: (t_ns % 1_000_000_000) as _ };
    loop {
        // SAFETY: a plain system call on a valid timespec; no remainder is needed with TIMER_ABSTIME.
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            return;
        }
    }
}

/// Wait for `deadline_ns`: pure sleep when `margin_ns` is 0, else sleep to `margin_ns`
/// before it and spin on the clock. Returns the wake-up time [ns].
pub fn wait_for(deadline_ns: u64, margin_ns: u64) -> u64 {
    if margin_ns == 0 {
        sleep_until(deadline_ns);
        return monotonic_ns();
    }
    let now = monotonic_ns();
    if deadline_ns > now + margin_ns {
        sleep_until(deadline_ns - margin_ns);
    }
    loop {
        let now = monotonic_ns();
        if now >= deadline_ns {
            return now;
        }
        std::hint::spin_loop();
    }
}

/// What the operating system granted the real-time thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtGrant {
    /// SCHED_FIFO was granted.
    pub sched_fifo: bool,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) succeeded.
    pub mlockall: bool,
}

static WARNED: AtomicBool = AtomicBool::new(false);

/// Ask for timer slack 1 ns, SCHED_FIFO and locked memory; say once per process what was refused.
pub fn setup_realtime_thread() -> RtGrant {
    // SAFETY: prctl, sched_setscheduler and mlockall take plain values and only change
    // this thread's / process's scheduling and paging attributes.
    let (fifo, mlock) = unsafe {
        libc::prctl(
            libc::PR_SET_TIMERSLACK,
            1 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        );
        let p = libc::sched_param { sched_priority: 50 };
        let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0;
        let fifo_err = std::io::Error::last_os_error();
        let mlock = libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0;
        let mlock_err = std::io::Error::last_os_error();
        if (!fifo || !mlock) && !WARNED.swap(true, Ordering::Relaxed) {
            let f = if fifo { "granted".to_string() } else { format!("refused ({fifo_err})") };
            let m = if mlock { "granted".to_string() } else { format!("refused ({mlock_err})") };
            eprintln!(
                "tendon-teleop: control thread runs on without full real-time support: SCHED_FIFO {f}, mlockall {m}"
            );
        }
        (fifo, mlock)
    };
    RtGrant { sched_fifo: fifo, mlockall: mlock }
}

/// The real-time thread: run `core` on absolute deadlines until shutdown finishes, the
/// `plant` (if any) stepped after each cycle with the same clock; returns the final stats.
pub fn run(mut core: ControlCore, mut plant: Option<super::Plant>) -> LoopStats {
    let grant = setup_realtime_thread();
    core.sched_fifo = grant.sched_fifo;
    core.mlockall = grant.mlockall;
    let t0 = monotonic_ns();
    let mut deadline = t0 + core.params.period_ns;
    loop {
        let margin = core.params.spin_margin_ns;
        core.mode = if margin == 0 { WaitMode::Sleep } else { WaitMode::Spin };
        let wake = wait_for(deadline, margin);
        core.cycle(deadline - t0);
        if let Some(p) = plant.as_mut() {
            p(deadline - t0);
        }
        let end = monotonic_ns();
        let period = core.params.period_ns;
        let next = deadline + period;
        core.record_timing(wake.saturating_sub(deadline), end.saturating_sub(wake), end > next);
        if let Some(p) = core.link.probe.get() {
            p.cycle(wake.saturating_sub(deadline), end > next);
        }
        if core.finished() {
            break;
        }
        deadline = next;
        while deadline <= end {
            deadline += period;
            core.skipped += 1;
        }
    }
    core.loop_stats()
}
