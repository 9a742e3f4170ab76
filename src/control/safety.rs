//! The safety state machine (SPEC sections 7, 8): what the drives are told each cycle.
//!
//! ```text
//! init -> enabling (NMT start, SDO 0x6060 = 8, controlword 0x06 -> 0x07 -> 0x0F,
//!         every statusword operation enabled) -> holding <-> running
//! any fault -> fault (controlword 0x02, quick stop, to every drive; targets held)
//! fault --operator reset--> enabling (0x80 fault reset, 0x06 -> 0x07 -> 0x0F) -> holding
//! shutdown -> stopped (hold, then 0x06, then 0x00)
//! ```
//!
//! Faults, named in telemetry: `heartbeat_lost` (a drive silent for 3 heartbeat periods;
//! TPDO1, heartbeat, EMCY and SDO answers all count as signs of life), `emcy` (code other
//! than 0x0000), `drive_fault` (statusword fault bit), `following_error` (statusword bit 13,
//! or |target - actual| beyond the limit), `bus_error`, `solve_error`, and `enable_failed`
//! (an SDO abort or a drive that does not reach the state asked for in time).
//!
//! Plain state, fed with decoded messages and the time; no clock, no bus, no allocation.

use crate::can::cia402::{self, DriveState, Message, SdoResponse};
use crate::model::N_MAX;

/// The controller's state as telemetry names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum State {
    /// Waiting for every drive to show a sign of life.
    Init,
    /// Bringing the drives to operation enabled (also after a reset).
    Enabling,
    /// Enabled, targets held (no command yet, command timed out, or stop).
    Holding,
    /// Enabled, following commands.
    Running,
    /// A fault: every drive told to quick stop, targets held; only a reset resumes.
    Fault,
    /// Shut down: drives disabled.
    Stopped,
}

impl State {
    /// `"init"`, `"enabling"`, `"holding"`, `"running"`, `"fault"` or `"stopped"`.
    pub fn name(self) -> &'static str {
        match self {
            State::Init => "init",
            State::Enabling => "enabling",
            State::Holding => "holding",
            State::Running => "running",
            State::Fault => "fault",
            State::Stopped => "stopped",
        }
    }

    /// True when the drives follow targets (holding or running).
    pub fn enabled(self) -> bool {
        matches!(self, State::Holding | State::Running)
    }
}

/// What went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// A drive silent for 3 heartbeat periods.
    HeartbeatLost,
    /// An EMCY with a code other than 0x0000.
    Emcy,
    /// A statusword with the fault bit (0x0008).
    DriveFault,
    /// Statusword bit 13, or |target - actual| beyond `drive.following_error_limit`.
    FollowingError,
    /// A CAN send or receive error.
    BusError,
    /// The resolver had no tensions for a command.
    SolveError,
    /// An SDO abort, or a drive that did not reach the requested state in time.
    EnableFailed,
}

impl FaultKind {
    /// The fault's name in telemetry.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::HeartbeatLost => "heartbeat_lost",
            FaultKind::Emcy => "emcy",
            FaultKind::DriveFault => "drive_fault",
            FaultKind::FollowingError => "following_error",
            FaultKind::BusError => "bus_error",
            FaultKind::SolveError => "solve_error",
            FaultKind::EnableFailed => "enable_failed",
        }
    }
}

/// One fault as telemetry reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FaultRecord {
    /// What went wrong.
    pub kind: FaultKind,
    /// The drive's node id, 0 when no drive is concerned.
    pub node: u8,
    /// Detail: EMCY code, statusword, SDO abort code, following error [counts], or bus error word.
    pub code: u32,
    /// Cycle (telemetry `seq`) in which it was detected.
    pub seq: u64,
}

impl FaultRecord {
    /// The fault's name in telemetry (`"heartbeat_lost"`, ...).
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }
}

/// Most fault records kept (the first ones; later repeats of a kind and node are not added).
pub const MAX_FAULTS: usize = 8;

/// A fixed-capacity list of distinct faults (by kind and node), oldest first.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct FaultList {
    len: usize,
    items: [FaultRecord; MAX_FAULTS],
}

impl Default for FaultList {
    fn default() -> Self {
        let none = FaultRecord { kind: FaultKind::BusError, node: 0, code: 0, seq: 0 };
        FaultList { len: 0, items: [none; MAX_FAULTS] }
    }
}

impl std::fmt::Debug for FaultList {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl FaultList {
    /// Add a fault unless one of that kind and node is listed or the list is full.
    pub fn push(&mut self, r: FaultRecord) {
        if self.len < MAX_FAULTS && !self.iter().any(|f| f.kind == r.kind && f.node == r.node) {
            self.items[self.len] = r;
            self.len += 1;
        }
    }

    /// The faults, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &FaultRecord> {
        self.items[..self.len].iter()
    }

    /// As a slice.
    pub fn as_slice(&self) -> &[FaultRecord] {
        &self.items[..self.len]
    }

    /// True when no fault is listed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forget every fault.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The first fault of `kind`, if any.
    pub fn find(&self, kind: FaultKind) -> Option<&FaultRecord> {
        self.iter().find(|f| f.kind == kind)
    }
}

/// What the master knows of one drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DriveTrack {
    /// CANopen node id.
    pub node: u8,
    /// Latest statusword (TPDO1).
    pub statusword: u16,
    /// Latest position actual [counts] (TPDO1).
    pub position: i32,
    /// A TPDO1 has been received.
    pub has_tpdo: bool,
    /// Cycle in which the latest TPDO1 was received.
    pub tpdo_seq: u64,
    /// A sign of life has been seen since start.
    pub alive: bool,
    /// Time of the latest sign of life [ns].
    pub last_life_ns: u64,
    /// The drive acknowledged mode of operation 8 (CSP).
    pub csp: bool,
}

impl DriveTrack {
    /// The drive state its latest statusword reports.
    pub fn state(&self) -> Option<DriveState> {
        if self.has_tpdo { DriveState::from_statusword(self.statusword) } else { None }
    }
}

/// The steps of enabling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for a sign of life from every drive.
    WaitLife,
    /// Sending NMT start.
    Nmt,
    /// Waiting for every SDO 0x6060 = 8 answer.
    Sdo,
    /// Controlword 0x80 (fault reset) until every drive is switch on disabled.
    FaultReset,
    /// Controlword 0x06 until every drive is ready to switch on.
    Shutdown,
    /// Controlword 0x07 until every drive is switched on.
    SwitchOn,
    /// Controlword 0x0F until every drive is operation enabled.
    Enable,
    /// Shutting down: holding before disabling.
    StopHold,
    /// Shutting down: controlword 0x06.
    StopShutdown,
    /// Shutting down: controlword 0x00.
    StopDisable,
    /// Shut down, nothing more to send.
    Done,
}

/// How long one enabling step may take before `enable_failed` [ns].
pub const PHASE_TIMEOUT_NS: u64 = 500_000_000;
/// How long an SDO answer may take before the request is sent again [ns].
pub const SDO_RETRY_NS: u64 = 100_000_000;
/// Cycles to hold before disabling at shutdown.
pub const STOP_HOLD_CYCLES: u64 = 10;

/// One frame the machine wants sent this cycle besides SYNC and RPDO1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// NMT start to every drive.
    NmtStart,
    /// SDO 0x6060 = 8 to every drive.
    SdoCsp,
}

/// The safety state machine.
#[derive(Clone, Debug)]
pub struct Safety {
    /// Current state.
    pub state: State,
    /// Enabling or shutdown step.
    pub phase: Phase,
    /// When the current phase began [ns].
    pub phase_since_ns: u64,
    /// Cycle the current phase began.
    pub phase_since_seq: u64,
    /// The drives, in tendon order.
    pub drives: [DriveTrack; N_MAX],
    /// Number of drives.
    pub n: usize,
    /// Faults since the last successful enable.
    pub faults: FaultList,
    /// Silence that is a lost heartbeat: 3 heartbeat periods [ns].
    pub heartbeat_timeout_ns: u64,
    /// Following error limit [counts].
    pub following_error_limit: u32,
    sdo_tries: u32,
    sdo_sent_ns: u64,
    /// NMT start and CSP mode are done and no drive has rebooted since.
    configured: bool,
    /// Enabling after an operator reset (passes through fault reset).
    resetting: bool,
    /// The state before shutdown began.
    pub before_stop: State,
}

impl Safety {
    /// A machine for drives `nodes` (tendon order), starting at time `now_ns` [ns].
    pub fn new(nodes: &[u8], heartbeat_ms: u32, following_error_limit: u32, now_ns: u64) -> Safety {
        let none = DriveTrack {
            node: 0,
            statusword: 0,
            position: 0,
            has_tpdo: false,
            tpdo_seq: 0,
            alive: false,
            last_life_ns: now_ns,
            csp: false,
        };
        let mut drives = [none; N_MAX];
        for (d, &node) in drives.iter_mut().zip(nodes) {
            d.node = node;
        }
        Safety {
            state: State::Init,
            phase: Phase::WaitLife,
            phase_since_ns: now_ns,
            phase_since_seq: 0,
            drives,
            n: nodes.len(),
            faults: FaultList::default(),
            heartbeat_timeout_ns: 3 * u64::from(heartbeat_ms) * 1_000_000,
            following_error_limit,
            sdo_tries: 0,
            sdo_sent_ns: 0,
            configured: false,
            resetting: false,
            before_stop: State::Init,
        }
    }

    /// Apply new limits (a configuration swap).
    pub fn set_limits(&mut self, heartbeat_ms: u32, following_error_limit: u32) {
        self.heartbeat_timeout_ns = 3 * u64::from(heartbeat_ms) * 1_000_000;
        self.following_error_limit = following_error_limit;
    }

    fn index(&self, node: u8) -> Option<usize> {
        self.drives[..self.n].iter().position(|d| d.node == node)
    }

    fn go(&mut self, state: State, phase: Phase, now_ns: u64, seq: u64) {
        self.state = state;
        self.phase = phase;
        self.phase_since_ns = now_ns;
        self.phase_since_seq = seq;
    }

    /// Record a fault and enter `fault` (from any state but `stopped`).
    pub fn raise(&mut self, kind: FaultKind, node: u8, code: u32, seq: u64, now_ns: u64) {
        if self.state == State::Stopped {
            return;
        }
        self.faults.push(FaultRecord { kind, node, code, seq });
        if self.state != State::Fault {
            self.go(State::Fault, Phase::Done, now_ns, seq);
        }
    }

    /// Feed one decoded frame received at `now_ns` in cycle `seq`.
    pub fn on_message(&mut self, msg: &Message, now_ns: u64, seq: u64) {
        let node = match *msg {
            Message::Tpdo1 { node, .. }
            | Message::Heartbeat { node, .. }
            | Message::Emcy { node, .. }
            | Message::SdoResponse { node, .. } => node,
            _ => return,
        };
        let Some(i) = self.index(node) else { return };
        let d = &mut self.drives[i];
        d.alive = true;
        d.last_life_ns = now_ns;
        match *msg {
            Message::Tpdo1 { statusword, position, .. } => {
                d.statusword = statusword;
                d.position = position;
                d.has_tpdo = true;
                d.tpdo_seq = seq;
                // A drive in fault is expected while a fault reset is under way, and ignored when stopped.
                let resetting = self.state == State::Enabling && self.phase == Phase::FaultReset;
                let watching = !(matches!(self.state, State::Stopped | State::Init) || resetting);
                if watching {
                    if cia402::statusword_following_error(statusword) {
                        self.raise(FaultKind::FollowingError, node, u32::from(statusword), seq, now_ns);
                    } else if cia402::statusword_fault(statusword) {
                        self.raise(FaultKind::DriveFault, node, u32::from(statusword), seq, now_ns);
                    }
                }
            }
            // 0x8611 is the drive reporting its following error: named as such.
            // A drive that reports any NMT state but operational after start-up has rebooted
            // or been stopped: it no longer follows targets, so that is a drive fault.
            Message::Heartbeat { state, .. } if self.configured && state != cia402::NmtState::Operational => {
                self.configured = false;
                self.raise(FaultKind::DriveFault, node, 0x1_0000 | state as u32, seq, now_ns);
            }
            Message::Emcy { emcy, .. } if emcy.code == cia402::EMCY_FOLLOWING_ERROR => {
                self.raise(FaultKind::FollowingError, node, u32::from(emcy.code), seq, now_ns);
            }
            Message::Emcy { emcy, .. } if !emcy.is_reset() => {
                self.raise(FaultKind::Emcy, node, u32::from(emcy.code), seq, now_ns);
            }
            Message::SdoResponse { response, .. } => match response {
                SdoResponse::DownloadAck { index: cia402::OD_MODES_OF_OPERATION, sub: 0 } => d.csp = true,
                SdoResponse::Abort { index: cia402::OD_MODES_OF_OPERATION, code, .. } => {
                    self.raise(FaultKind::EnableFailed, node, code, seq, now_ns);
                }
                _ => {}
            },
            _ => {}
        }
    }

    /// Per-cycle checks: lost heartbeats always; when enabled, following error of every
    /// position that arrived this cycle against `targets` [counts] (a stale position of a
    /// silent drive is no evidence: its silence is reported as `heartbeat_lost`).
    pub fn check(&mut self, targets: &[i32], now_ns: u64, seq: u64) {
        if self.state == State::Stopped {
            return;
        }
        for i in 0..self.n {
            let d = self.drives[i];
            if now_ns.saturating_sub(d.last_life_ns) > self.heartbeat_timeout_ns {
                self.raise(FaultKind::HeartbeatLost, d.node, 0, seq, now_ns);
            }
            if self.state.enabled() && d.has_tpdo && d.tpdo_seq == seq {
                let e = (i64::from(targets[i]) - i64::from(d.position)).unsigned_abs();
                if e > u64::from(self.following_error_limit) {
                    self.raise(FaultKind::FollowingError, d.node, e.min(u64::from(u32::MAX)) as u32, seq, now_ns);
                }
            }
        }
    }

    /// Operator reset: from `fault` back through enabling (fault reset 0x80, then
    /// 0x06 -> 0x07 -> 0x0F; first NMT start and CSP mode again if the drives were never
    /// configured or one rebooted); ignored in any other state.
    pub fn reset(&mut self, now_ns: u64, seq: u64) {
        if self.state == State::Fault {
            self.resetting = true;
            if self.configured {
                self.go(State::Enabling, Phase::FaultReset, now_ns, seq);
            } else {
                for d in &mut self.drives[..self.n] {
                    d.csp = false;
                }
                self.go(State::Init, Phase::WaitLife, now_ns, seq);
            }
        }
    }

    /// Shutdown: hold, then disable.
    pub fn shutdown(&mut self, now_ns: u64, seq: u64) {
        if self.state == State::Stopped {
            return;
        }
        self.before_stop = self.state;
        let sending = !(matches!(self.state, State::Init)
            || (self.state == State::Enabling && matches!(self.phase, Phase::Nmt | Phase::Sdo | Phase::WaitLife)));
        self.go(State::Stopped, if sending { Phase::StopHold } else { Phase::Done }, now_ns, seq);
    }

    fn all(&self, want: DriveState) -> bool {
        self.drives[..self.n].iter().all(|d| d.state() == Some(want))
    }

    fn first_not(&self, want: DriveState) -> &DriveTrack {
        self.drives[..self.n].iter().find(|d| d.state() != Some(want)).unwrap_or(&self.drives[0])
    }

    /// Advance enabling and shutdown by time and drive states; `send` gets the one-shot
    /// requests (NMT start, SDO) of this cycle. Returns true when the drives just became
    /// operation enabled (the caller re-anchors the targets).
    pub fn advance(&mut self, now_ns: u64, seq: u64, mut send: impl FnMut(Request)) -> bool {
        let elapsed = now_ns.saturating_sub(self.phase_since_ns);
        let timed_out = elapsed > PHASE_TIMEOUT_NS;
        let step = |s: &mut Safety, want: DriveState, next: Phase| {
            if s.all(want) {
                s.go(State::Enabling, next, now_ns, seq);
            } else if timed_out {
                let d = *s.first_not(want);
                s.raise(FaultKind::EnableFailed, d.node, u32::from(d.statusword), seq, now_ns);
            }
        };
        match (self.state, self.phase) {
            (State::Init, _) if self.drives[..self.n].iter().all(|d| d.alive) => {
                self.go(State::Enabling, Phase::Nmt, now_ns, seq);
            }
            (State::Enabling, Phase::Nmt) => {
                send(Request::NmtStart);
                self.sdo_tries = 0;
                self.sdo_sent_ns = now_ns;
                self.go(State::Enabling, Phase::Sdo, now_ns, seq);
                return false;
            }
            (State::Enabling, Phase::Sdo) => {
                if self.drives[..self.n].iter().all(|d| d.csp) {
                    self.configured = true;
                    let next = if self.resetting { Phase::FaultReset } else { Phase::Shutdown };
                    self.go(State::Enabling, next, now_ns, seq);
                } else if seq == self.phase_since_seq + 1 || now_ns.saturating_sub(self.sdo_sent_ns) > SDO_RETRY_NS {
                    if self.sdo_tries >= 3 {
                        let d = *self.drives[..self.n].iter().find(|d| !d.csp).unwrap_or(&self.drives[0]);
                        self.raise(FaultKind::EnableFailed, d.node, 0, seq, now_ns);
                    } else {
                        if self.sdo_tries > 0 {
                            send(Request::NmtStart);
                        }
                        send(Request::SdoCsp);
                        self.sdo_tries += 1;
                        self.sdo_sent_ns = now_ns;
                    }
                }
            }
            (State::Enabling, Phase::FaultReset) => step(self, DriveState::SwitchOnDisabled, Phase::Shutdown),
            (State::Enabling, Phase::Shutdown) => step(self, DriveState::ReadyToSwitchOn, Phase::SwitchOn),
            (State::Enabling, Phase::SwitchOn) => step(self, DriveState::SwitchedOn, Phase::Enable),
            (State::Enabling, Phase::Enable) => {
                if self.all(DriveState::OperationEnabled) {
                    self.faults.clear();
                    self.resetting = false;
                    self.go(State::Holding, Phase::Done, now_ns, seq);
                    return true;
                }
                step(self, DriveState::OperationEnabled, Phase::Enable);
            }
            (State::Stopped, Phase::StopHold) if seq >= self.phase_since_seq + STOP_HOLD_CYCLES => {
                self.go(State::Stopped, Phase::StopShutdown, now_ns, seq);
            }
            (State::Stopped, Phase::StopShutdown) => {
                let ok = self.drives[..self.n].iter().all(|d| {
                    matches!(
                        d.state(),
                        Some(DriveState::ReadyToSwitchOn | DriveState::SwitchOnDisabled | DriveState::Fault)
                    )
                });
                if ok || elapsed > PHASE_TIMEOUT_NS / 5 {
                    self.go(State::Stopped, Phase::StopDisable, now_ns, seq);
                }
            }
            (State::Stopped, Phase::StopDisable) => {
                let ok = self.drives[..self.n]
                    .iter()
                    .all(|d| matches!(d.state(), Some(DriveState::SwitchOnDisabled | DriveState::Fault)));
                if (ok && seq > self.phase_since_seq + 2) || elapsed > PHASE_TIMEOUT_NS / 5 {
                    self.go(State::Stopped, Phase::Done, now_ns, seq);
                }
            }
            _ => {}
        }
        false
    }

    /// The controlword of this cycle's RPDO1s, or `None` when no SYNC / RPDO1 is sent.
    pub fn controlword(&self) -> Option<u16> {
        Some(match (self.state, self.phase) {
            (State::Init, _) => return None,
            (State::Enabling, Phase::WaitLife | Phase::Nmt | Phase::Sdo) => return None,
            (State::Enabling, Phase::FaultReset) => cia402::CW_FAULT_RESET,
            (State::Enabling, Phase::Shutdown) => cia402::CW_SHUTDOWN,
            (State::Enabling, Phase::SwitchOn) => cia402::CW_SWITCH_ON,
            (State::Enabling, _) => cia402::CW_ENABLE_OPERATION,
            (State::Holding | State::Running, _) => cia402::CW_ENABLE_OPERATION,
            (State::Fault, _) => cia402::CW_QUICK_STOP,
            (State::Stopped, Phase::StopHold) => {
                if self.before_stop == State::Fault {
                    cia402::CW_QUICK_STOP
                } else {
                    cia402::CW_ENABLE_OPERATION
                }
            }
            (State::Stopped, Phase::StopShutdown) => cia402::CW_SHUTDOWN,
            (State::Stopped, Phase::StopDisable) => cia402::CW_DISABLE_VOLTAGE,
            (State::Stopped, _) => return None,
        })
    }

    /// True once shutdown has finished.
    pub fn finished(&self) -> bool {
        self.state == State::Stopped && self.phase == Phase::Done
    }
}
