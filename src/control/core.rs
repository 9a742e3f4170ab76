//! The loop body of the controller ([`ControlCore`]).
//!
//! [`ControlCore::cycle`] is one whole control cycle: take a pending configuration at the
//! cycle boundary, drain every received frame (`try_recv` until empty), update the drive
//! states and the safety machine, take the operator's requests and newest command, run the
//! pure step, then send SYNC and one RPDO1 (controlword + target) per drive, and publish
//! telemetry. The real-time thread (`realtime.rs`) calls it on absolute deadlines.
//!
//! What a cycle must never do: allocate, free, lock a mutex, block, or wait on the network.
//! What it shares with the rest of the program goes through [`Link`].

use super::bringup::{DriveBringUp, DrivesReport, Plan};
use super::error::ControlError;
use super::feedback::{OuterLoop, SensorSource};
use super::link::Link;
use super::params::Params;
use super::probe::Probe;
use super::realtime::{RtGrant, monotonic_ns};
use super::request::{Posted, REQUEST_QUEUE, Request};
use super::safety::{Detail, FaultKind, RunChange, Safety, State};
use super::stats::{Histogram, LoopStats, WaitMode};
use super::step::{Command, StepState, step};
use super::tap::{EventKind, TapProducer};
use super::telemetry::Telemetry;
use crate::can::bus::buses_of;
use crate::can::cia402::{self, NmtCommand, NmtState, SdoValue};
use crate::can::{BusError, CanBus, CanFrame, DecodeError, Direction};
use crate::config::Config;
use crate::model::{Measured, Model, N_MAX, Q, ResolveError, SensorSample};
use crate::sync::{RingConsumer, SlotReader};
use crate::wire::Goal;
use std::sync::Arc;
use std::sync::atomic::Ordering;

mod bring;
mod task;

/// Most frames one cycle takes from the bus; the rest wait for the next cycle.
pub const MAX_RX_PER_CYCLE: usize = 512;

/// Cycles in a row the transmit queue may stay full before that is a `bus_error`.
pub const TX_FULL_CYCLES: u32 = 10;

/// The most requests one cycle takes: the queue's, then each safe request once more.
const TAKEN_MAX: usize = REQUEST_QUEUE + Request::ALL.len();

/// Cycles between recomputations of the published loop percentiles.
const STATS_EVERY: u64 = 100;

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
    fb: OuterLoop,
    /// The operator's filtered q that feedback corrects toward (None: no curvature command
    /// being followed, e.g. a tendon-space one).
    q_goal: Option<Q>,
    /// The simulated sensor's last sample number taken, and the WebSocket slot's version.
    sim_sensor_seen: u64,
    ws_sensor_seen: u64,
    /// Where the last accepted sample came from.
    sensor_source: SensorSource,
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
    /// The inverse kinematics' solve under way, the budget stopped it (None: none), and
    /// the operator seq of its tip command.
    ik: Option<crate::model::IkSolve>,
    ik_seq: u64,
    /// Filter calls the inverse kinematics made this cycle.
    ik_calls: u32,
    /// Replay's split of the next cycle's solve: the filter calls the recorded cycle made
    /// (None: the whole solve), else (not replaying) the budget.
    ik_split: Option<Option<usize>>,
    /// The operator's clutch is out: tip deltas move nothing.
    clutch_out: bool,
    /// Tip deltas clipped to `max_tip_step`.
    tip_clipped: u64,
    /// The bring-up of each drive by SDO, and what it writes.
    bring: [DriveBringUp; N_MAX],
    /// Each drive's bring-up plan, tendon order.
    plans: [Plan; N_MAX],
    /// The bring-up of the drives is under way (the machine is in init).
    bringing: bool,
    /// The master's node id, and when its next heartbeat is due [ns].
    master_node: u8,
    master_heartbeat_at: u64,
    /// Consecutive cycles whose sends found the transmit queue full.
    tx_full_cycles: u32,
    tx_full_now: bool,
    /// Per drive, `homing = "offset"`: the position read at the first bring-up gives its
    /// homing offset.
    homing_from_position: [bool; N_MAX],
    /// The drives have been brought up once (homed with `"offset"`).
    homed: bool,
    /// The drives' report as last published.
    report: DrivesReport,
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
        let (link, requests) = Link::new(telemetry, SensorSample::none(model.man.k, model.man.sec_m));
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
            fb: OuterLoop::new(k, sec_m),
            q_goal: None,
            sim_sensor_seen: 0,
            ws_sensor_seen: 0,
            sensor_source: SensorSource::None,
            ws_session: 0,
            ws_last_t: f64::NEG_INFINITY,
            settled: false,
            ws_heard_ns: None,
            tip_target: None,
            tip_nearest: None,
            tip_reasons: Default::default(),
            ik: None,
            ik_seq: 0,
            ik_calls: 0,
            ik_split: None,
            clutch_out: false,
            tip_clipped: 0,
            bring: std::array::from_fn(|i| DriveBringUp::new(nodes[i])),
            plans: std::array::from_fn(|i| if i < n { Plan::for_drive(cfg, i) } else { Plan::of(cfg) }),
            bringing: false,
            master_node: cfg.can.master_node_id,
            master_heartbeat_at: 0,
            tx_full_cycles: 0,
            tx_full_now: false,
            homing_from_position: std::array::from_fn(|i| {
                i < n && cfg.drive_params(i).homing == crate::config::Homing::Offset
            }),
            homed: false,
            report: DrivesReport::default(),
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
            Err(BusError::TxQueueFull) => {
                // A queue full for a moment is no fault; one that stays full is.
                self.tx_full_now = true;
                if self.tx_full_cycles >= TX_FULL_CYCLES {
                    let e = BusError::TxQueueFull;
                    self.safety.raise_with(FaultKind::BusError, 0, 0, Detail::Bus(e), self.seq, self.now_ns);
                }
                false
            }
            Err(e) => {
                let code = e.to_bits() as u32;
                self.safety.raise_with(FaultKind::BusError, 0, code, Detail::Bus(e), self.seq, self.now_ns);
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
        for i in 0..self.n {
            if self.homing_from_position[i] {
                // The offsets found at enable stay (the new configuration's are the file's).
                self.model.man.homing[i] = p.model.man.homing[i];
            }
        }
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
        // A solve under way starts again under the new model, from its best so far.
        self.ik_restart();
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
                            self.sensor_source = SensorSource::Tracker;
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
                self.sensor_source = SensorSource::Simulated;
            }
        }
    }

    /// A command resolved: a curvature command is the new goal feedback corrects toward
    /// (the correction carried over, applied at once); a tendon-space one turns it off.
    fn goal_changed(&mut self, c: &Command) {
        if matches!(c.goal, Goal::Tendons(_)) {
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

    /// One cycle of the outer loop: integrate the newest accepted sample into the
    /// correction and resolve the corrected goal, once the targets have `settled` on the
    /// goal (while they still move at the rate limit the error is the motion's, not the
    /// model's: integrating it would wind up); with feedback off, drop any correction.
    fn feedback_cycle(&mut self, now_ns: u64, settled: bool) {
        let p = self.params.feedback;
        let Some(goal) = self.q_goal else { return };
        if p.mode == crate::config::FeedbackMode::Off {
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
        self.ik_calls = 0;
        let seq = self.seq;
        if self.tap.is_none() {
            self.tap = self.link.tap.take();
        }
        if let Some(tap) = self.tap.as_deref_mut() {
            tap.begin();
        }
        self.take_pending();
        // The requests posted since the last cycle, in order (a fixed array: no allocation).
        let mut taken = [Posted { request: Request::Stop, after_version: 0 }; TAKEN_MAX];
        let n_taken = self.take_requests(&mut taken);
        // 1. Drain the bus.
        self.drain_bus(now_ns, seq);
        self.read_sensors(now_ns);
        // 2. Checks, operator requests, the newest command.
        self.safety.check(&self.step.counts[..self.n], now_ns, seq);
        let read = self.read_command(now_ns, seq);
        let (mut fresh, clutch_for_command) = self.apply_requests(&taken[..n_taken], read, now_ns, seq);
        // 3. Bring-up by SDO, enabling and shutdown steps.
        self.tx_full_cycles = if self.tx_full_now { self.tx_full_cycles + 1 } else { 0 };
        self.tx_full_now = false;
        self.drive_bring_up(now_ns, seq);
        let (nmt, sdo) = self.bring_up(now_ns, seq);
        // 4. Hold, run, or follow the drives.
        let have_new = self.cmd.is_some() && self.seen_version > self.ignore_upto;
        match self.safety.follow_commands(have_new, now_ns, seq) {
            RunChange::Started => fresh = true,
            RunChange::Held => {
                self.step.hold();
                self.ik = None;
            }
            RunChange::Unchanged => {}
        }
        let applied = self.move_targets(fresh, clutch_for_command, now_ns);
        // 5. Encode and send.
        self.send_frames(nmt, sdo, applied, seq);
        // 6. Telemetry.
        self.publish(now_ns);
        self.publish_drives();
        self.ik_split = None;
    }

    /// Take the requests posted since the last cycle into `taken`, in order, then the safe
    /// ones that found the queue full (never lost); how many.
    fn take_requests(&mut self, taken: &mut [Posted; TAKEN_MAX]) -> usize {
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
        let overflow = self.link.overflow.swap(0, Ordering::AcqRel);
        for r in Request::ALL {
            if overflow & r.bit() != 0 {
                taken[n_taken] = Posted { request: r, after_version: u64::MAX };
                n_taken += 1;
            }
        }
        n_taken
    }

    /// Every frame received since the last cycle (at most [`MAX_RX_PER_CYCLE`]) into the
    /// safety machine.
    fn drain_bus(&mut self, now_ns: u64, seq: u64) {
        for _ in 0..MAX_RX_PER_CYCLE {
            match self.bus.try_recv_on() {
                Ok(Some((bus, f))) => {
                    if let Some(tap) = self.tap.as_deref_mut() {
                        tap.frame(seq, bus, Direction::Rx, &f);
                    }
                    self.frames_received += 1;
                    if self.bringing {
                        self.bring_frame(&f, now_ns);
                    }
                    match cia402::decode(&f) {
                        Ok(m) => self.safety.on_message(&m, now_ns, seq),
                        Err(DecodeError::WrongLength { id, len, .. })
                            if id & !0x7F == cia402::TPDO1_BASE && self.safety.configured() =>
                        {
                            let node = (id & 0x7F) as u8;
                            if self.nodes[..self.n].contains(&node) {
                                self.safety.raise(FaultKind::PdoLength, node, u32::from(len), seq, now_ns);
                            }
                        }
                        Err(_) => {}
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    let code = e.to_bits() as u32;
                    self.safety.raise_with(FaultKind::BusError, 0, code, Detail::Bus(e), seq, now_ns);
                    break;
                }
            }
        }
    }

    /// The operator's newest command, if one came since the last cycle: its slot version.
    fn read_command(&mut self, now_ns: u64, seq: u64) -> Option<u64> {
        let version = self.link.command.version();
        if version == self.seen_version {
            return None;
        }
        let c = self.link.command.try_read()?;
        if let Some(tap) = self.tap.as_deref_mut() {
            tap.command(seq, &c);
        }
        self.cmd = Some(c);
        self.seen_version = version;
        self.safety.command_arrived(now_ns);
        Some(version)
    }

    /// Apply the requests `taken` in the order posted, among the command `read` this cycle
    /// (if any). Returns whether that command is fresh (posted after every stop) and the
    /// clutch as it stood when it was sent, the one it meets (a delta sent before a clutch
    /// out moves).
    fn apply_requests(&mut self, taken: &[Posted], read: Option<u64>, now_ns: u64, seq: u64) -> (bool, bool) {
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
                    self.ik = None;
                    if self.safety.stop(now_ns, seq) == RunChange::Held {
                        self.step.hold();
                    }
                }
            }
            if before_command {
                clutch_for_command = self.clutch_out;
            }
        }
        match read {
            Some(_) => (self.seen_version > self.ignore_upto, clutch_for_command),
            None => (false, self.clutch_out),
        }
    }

    /// Move the targets as the state says: toward the command (`fresh`: a new one to take;
    /// a tip command through the inverse kinematics, `clutch_out` as it met it), hold, or
    /// follow the drives. Returns the operator seq applied this cycle (resolved and moved
    /// toward), for the probe.
    fn move_targets(&mut self, fresh: bool, clutch_out: bool, now_ns: u64) -> Option<u64> {
        let mut applied: Option<u64> = None;
        match self.safety.state() {
            State::Running => {
                let c = if fresh { self.cmd } else { None };
                let operator = c.is_some();
                // A tip command becomes the configuration the inverse kinematics finds (or
                // nothing, a delta with the clutch out); any other command ends task space.
                // With no new command, a solve under way goes on: its best so far.
                let c = match c {
                    Some(c) if matches!(c.goal, Goal::Tip(_) | Goal::TipDelta(_)) => self.task_command(&c, clutch_out),
                    Some(c) => {
                        self.tip_target = None;
                        self.tip_nearest = None;
                        self.tip_reasons = Default::default();
                        self.ik = None;
                        Some(c)
                    }
                    None => self.ik_goes_on(),
                };
                let out = step(&mut self.model, &mut self.step, c.as_ref(), self.params.max_step);
                if out.error.is_none() && operator {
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
                self.ik = None;
                let out = step(&mut self.model, &mut self.step, None, self.params.max_step);
                self.after_step(None, out.error);
                self.settled = out.settled;
            }
            _ => {
                self.ik = None;
                self.settled = false;
            }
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
        applied
    }

    /// The cycle's frames: NMT start and the mode SDO when the bring-up asks, then SYNC and
    /// one RPDO1 (controlword + target) per drive while the safety machine gives a
    /// controlword. A send that fails stops the rest (the bus error is raised).
    fn send_frames(&mut self, nmt: bool, sdo: bool, applied: Option<u64>, seq: u64) {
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
        // Last in the cycle (after SYNC and the RPDO1s): the master's own heartbeat, which
        // every drive consumes (0x1016).
        if self.now_ns >= self.master_heartbeat_at {
            let period = u64::from(self.params.limits().heartbeat_ms) * 1_000_000;
            self.master_heartbeat_at = self.now_ns + period.max(1_000_000);
            self.send(&cia402::heartbeat(self.master_node, NmtState::Operational));
        }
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
        t.homing_offsets = self.model.man.homing;
        for i in 0..n {
            let d = self.safety.drive(i);
            t.counts_actual[i] = d.position;
            t.statuswords[i] = d.statusword;
        }
        t.faults = *self.safety.faults();
        t.command_seq = self.cmd.map_or(0, |c| c.seq);
        t.tip = crate::model::tip(&self.model.man, &t.q);
        t.tip_measured = crate::model::tip(&self.model.man, &t.measured.q);
        // With the clutch out the target follows the tip, once no solve is under way
        // (one for a delta sent before the clutch went out ends first).
        if self.clutch_out && self.tip_target.is_some() && self.ik.as_ref().is_none_or(|s| s.finished()) {
            // The tip is within reach of itself: an ended solve's answer is let go.
            self.tip_target = Some(t.tip);
            self.tip_nearest = None;
            self.tip_reasons = Default::default();
            self.ik = None;
        }
        t.tip_target = self.tip_target;
        t.ik_calls = self.ik_calls;
        t.ik_solving = self.ik.as_ref().is_some_and(|s| !s.finished());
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

    /// What the operating system granted the thread that runs this core (for telemetry).
    pub fn granted(&mut self, grant: RtGrant) {
        self.sched_fifo = grant.sched_fifo;
        self.mlockall = grant.mlockall;
    }

    /// How the thread waits for each deadline (for telemetry).
    pub fn set_wait_mode(&mut self, mode: WaitMode) {
        self.mode = mode;
    }

    /// The measurement probe attached to the link, if any (load benches).
    pub fn probe(&self) -> Option<&Arc<Probe>> {
        self.link.probe.get()
    }

    /// Count a deadline missed whole: the thread skips that cycle.
    pub fn skipped_cycle(&mut self) {
        self.skipped += 1;
    }

    /// Count one cycle's timing: wake-up jitter and compute time \[ns\], and whether it overran.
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
